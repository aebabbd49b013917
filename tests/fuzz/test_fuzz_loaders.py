"""The config and scenario loaders under random tables and random files: they return a config or raise
ConfigError (ScenarioError is one), never anything else.

Random input alone stops at the first key, so most examples start from a shipped file (systemd/*.example.toml,
sim_hil/scenarios/*.toml) and change it: one value replaced by any TOML value (datetimes and huge integers
included, which tomllib produces), a key dropped or an unknown one added, or a few bytes of the file changed.
"""

import datetime
import tempfile
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fleet.fleet_config import CoordinatorConfig
from fleet.fleet_config import load as load_coordinator_config
from msgs.config import from_mapping, load_toml
from msgs.errors import ConfigError
from msgs.zenoh_session import ZenohSettings
from onboard.robot_config import RobotConfig, load_robot_config
from sim_hil.scenarios.loader import SHIPPED, ScenarioError, load_scenario, parse_scenario
from sim_hil.scenarios.model import Scenario

ROOT = Path(__file__).resolve().parents[2]
ROBOT_EXAMPLE = ROOT / "systemd" / "robot.example.toml"
FLEET_EXAMPLE = ROOT / "systemd" / "fleet.example.toml"
SCENARIOS = sorted(SHIPPED.glob("*.toml"))
SCENARIO_BASES = [p.read_text() for p in SCENARIOS]

scalars = st.one_of(
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.sampled_from((10**400, -(10**400))),  # tomllib parses integers of any size (up to 4300 digits)
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
    st.datetimes(), st.dates(), st.times(),
    st.datetimes(timezones=st.just(datetime.UTC)),
)
toml_values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                              st.dictionaries(st.text(max_size=8), inner,
                                                                              max_size=4)),
                           max_leaves=12)


def paths(data, prefix=()):
    """Every (path, value) in a nested TOML table, tables and arrays included."""
    yield prefix, data
    if isinstance(data, dict):
        for k, v in data.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            yield from paths(v, (*prefix, i))


@st.composite
def mutated(draw, source: str) -> dict:
    """The table parsed from `source` with 1-3 edits: a value replaced, a key dropped, or an unknown key
    added. Parsed afresh every time, so edits never leak between examples and tomllib's types stay exact."""
    data = tomllib.loads(source)
    for _ in range(draw(st.integers(1, 3))):
        path, value = draw(st.sampled_from(list(paths(data))))
        edit = draw(st.sampled_from(("replace", "drop", "add") if path else ("add",)))
        parent = data
        for step in path[:-1]:
            parent = parent[step]
        if edit == "replace":
            parent[path[-1]] = draw(toml_values)
        elif edit == "drop":
            del parent[path[-1]]
        elif isinstance(value, dict):
            value[draw(st.text(min_size=1, max_size=8))] = draw(toml_values)
        else:
            parent[path[-1]] = draw(st.dictionaries(st.text(max_size=8), toml_values, max_size=3))
    return data


@st.composite
def mutated_file(draw, path: Path) -> bytes:
    """The file's bytes with 1-4 bytes replaced, inserted or deleted."""
    raw = bytearray(path.read_bytes())
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(raw) - 1))
        op = draw(st.sampled_from(("replace", "insert", "delete")))
        if op == "replace":
            raw[i] = draw(st.integers(0, 255))
        elif op == "insert":
            raw[i:i] = draw(st.binary(min_size=1, max_size=4))
        else:
            del raw[i]
    return bytes(raw)


def returns_or_raises_config_error(load, *args, expect: type):
    try:
        result = load(*args)
    except ConfigError:
        return None
    assert isinstance(result, expect)
    return result


# -- configs -------------------------------------------------------------------------------------------------

ROBOT_BASE = ROBOT_EXAMPLE.read_text()
FLEET_BASE = FLEET_EXAMPLE.read_text()


def test_the_shipped_examples_load_unchanged():
    assert from_mapping(RobotConfig, tomllib.loads(ROBOT_BASE)).fleet == "hall"
    assert isinstance(from_mapping(CoordinatorConfig, tomllib.loads(FLEET_BASE)), CoordinatorConfig)
    assert all(isinstance(parse_scenario(tomllib.loads(text)), Scenario) for text in SCENARIO_BASES)


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_from_mapping_over_mutated_config_tables_raises_only_config_error(data):
    cls, base = data.draw(st.sampled_from(((RobotConfig, ROBOT_BASE), (CoordinatorConfig, FLEET_BASE))))
    table = data.draw(mutated(base))
    returns_or_raises_config_error(from_mapping, cls, table, expect=cls)


@settings(max_examples=400, deadline=None)
@given(st.dictionaries(st.sampled_from(["mode", "listen", "connect", "multicast_scouting", "config_file",
                                        "lease", "keep_alive", "connect_retry_max", "bogus"]),
                       toml_values, max_size=5))
def test_from_mapping_over_random_zenoh_tables_raises_only_config_error(table):
    returns_or_raises_config_error(from_mapping, ZenohSettings, table, expect=ZenohSettings)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.text(max_size=10), toml_values, max_size=6))
def test_from_mapping_over_random_tables_raises_only_config_error(table):
    for cls in (RobotConfig, CoordinatorConfig):
        returns_or_raises_config_error(from_mapping, cls, table, expect=cls)


@pytest.fixture(scope="module")
def scratch():
    with tempfile.TemporaryDirectory() as d:
        yield Path(d) / "config.toml"


HUGE_INT = b"fleet = 1" + b"0" * 5000  # tomllib raises a bare ValueError past int()'s 4300-digit limit
NOT_UTF8 = b"fleet = \"caf\xe9\"\n"  # Latin-1, as an editor on a misconfigured machine might save it
config_files = st.one_of(st.binary(max_size=300), mutated_file(ROBOT_EXAMPLE), mutated_file(FLEET_EXAMPLE))


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(config_files, st.just(HUGE_INT)))
def test_load_toml_over_random_or_mutated_bytes_raises_only_config_error(scratch, raw):
    scratch.write_bytes(raw)
    returns_or_raises_config_error(load_toml, RobotConfig, scratch, expect=RobotConfig)
    returns_or_raises_config_error(load_toml, CoordinatorConfig, scratch, expect=CoordinatorConfig)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.text(max_size=200).map(str.encode), config_files, st.just(NOT_UTF8), st.just(HUGE_INT)))
def test_process_config_loaders_over_random_or_mutated_bytes_raise_only_config_error(scratch, raw):
    scratch.write_bytes(raw)
    returns_or_raises_config_error(load_robot_config, scratch, expect=RobotConfig)
    returns_or_raises_config_error(load_coordinator_config, scratch, expect=CoordinatorConfig)


bad_files = pytest.mark.parametrize("raw", [NOT_UTF8, HUGE_INT], ids=["not-utf8", "huge-int"])


@bad_files
def test_robot_config_file_that_is_not_toml_raises_config_error(scratch, raw):
    scratch.write_bytes(raw)
    with pytest.raises(ConfigError):
        load_robot_config(scratch)


@bad_files
def test_coordinator_config_file_that_is_not_toml_raises_config_error(scratch, raw):
    scratch.write_bytes(raw)
    with pytest.raises(ConfigError):
        load_coordinator_config(scratch)


# -- scenarios -----------------------------------------------------------------------------------------------

@settings(max_examples=400, deadline=None)
@given(st.data())
def test_parse_scenario_over_mutated_shipped_scenarios_raises_only_scenario_or_config_error(data):
    table = data.draw(mutated(data.draw(st.sampled_from(SCENARIO_BASES))))
    returns_or_raises_config_error(parse_scenario, table, expect=Scenario)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["name", "duration", "dt", "bounds", "shapes", "robots", "robot",
                                        "target", "pedestrians", "scripted_robots", "random_movers",
                                        "success", "other"]), toml_values, max_size=8)
       )
def test_parse_scenario_over_random_tables_raises_only_scenario_or_config_error(table):
    returns_or_raises_config_error(parse_scenario, table, expect=Scenario)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.one_of(st.binary(max_size=300), st.text(max_size=200).map(str.encode), st.just(NOT_UTF8),
                 st.just(HUGE_INT), *(mutated_file(p) for p in SCENARIOS)))
def test_scenario_files_of_random_or_mutated_bytes_raise_only_scenario_error(scratch, raw):
    scratch = scratch.with_name("scenario.toml")
    scratch.write_bytes(raw)
    try:
        scenario = load_scenario(scratch)
    except ScenarioError:
        return
    except ConfigError as exc:  # from a nested config table ([robot]): still the documented family
        assert not isinstance(exc, ScenarioError)
        return
    assert isinstance(scenario, Scenario)


@bad_files
def test_scenario_file_that_is_not_toml_raises_scenario_error(scratch, raw):
    scratch = scratch.with_name("scenario.toml")
    scratch.write_bytes(raw)
    with pytest.raises(ScenarioError):
        load_scenario(scratch)


def test_scenario_number_too_large_for_a_float_raises_scenario_error():
    table = tomllib.loads(SCENARIO_BASES[0])
    table["duration"] = 10**400
    with pytest.raises(ScenarioError):
        parse_scenario(table)
