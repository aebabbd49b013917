from dataclasses import dataclass

import pytest

from msgs import ConfigError, keys
from msgs.config import from_mapping, param


def test_keys_are_built_under_the_fleet_and_parse_back():
    k = keys.report("lab", "r1")
    assert k == "sf/lab/robot/r1/report"
    assert keys.robot_id_from_key(k) == "r1"
    assert keys.robot_id_from_key(keys.robot_alive("lab", "r_2")) == "r_2"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "r 1", "x" * 65, "$*"])
def test_wildcards_and_separators_are_refused_in_ids(bad):
    with pytest.raises(ValueError):
        keys.report("lab", bad)


@dataclass(frozen=True)
class Inner:
    gain: float = param(1.0, "a gain", "1/s", lo=0.0, hi=10.0)


@dataclass(frozen=True)
class Outer:
    name: str = param("r1", "robot id")
    count: int = param(3, "frames", lo=1, hi=8)
    offset: tuple[float, float] = param((0.0, 0.0), "mount offset", "m")
    mode: str = param("potential", "mode", choices=("potential", "fixed"))
    inner: Inner = param(Inner(), "nested table")


def test_valid_mapping_builds_the_dataclass():
    cfg = from_mapping(Outer, {"count": 5, "offset": [0.1, -0.2], "inner": {"gain": 2}})
    assert cfg.count == 5 and cfg.offset == (0.1, -0.2) and cfg.inner.gain == 2.0


@pytest.mark.parametrize("mapping,match", [
    ({"count": 9}, r"count: 9 is outside the allowed range \[1, 8\]"),
    ({"count": 2.5}, "count: expected an integer"),
    ({"inner": {"gain": -1}}, r"inner.gain: -1.0 1/s is outside"),
    ({"colour": "red"}, "unknown key"),
    ({"mode": "swarm"}, "not one of"),
    ({"offset": [1.0]}, "expected 2 values"),
    ({"inner": {"gain": float("nan")}}, "finite"),
])
def test_bad_values_name_the_key_and_the_range(mapping, match):
    with pytest.raises(ConfigError, match=match):
        from_mapping(Outer, mapping)
