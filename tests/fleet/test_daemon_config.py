"""fleet.toml: the example loads, flags override it with the same checks, the promises between timing keys
are enforced, and docs/configuration.md lists every key as the code has it."""

from pathlib import Path

import pytest

from fleet import config_docs
from fleet.fleet_config import CoordinatorConfig, load, operator_settings
from msgs.config import describe
from msgs.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "systemd" / "fleet.example.toml"


def test_the_example_config_loads_and_the_operator_reaches_it_on_loopback():
    cfg = load(EXAMPLE)
    assert cfg.fleet == "hall" and cfg.core.mode == "potential" and cfg.plan_rate == 5.0
    assert cfg.zenoh.listen == ("tls/0.0.0.0:7447",) and not cfg.zenoh.multicast_scouting
    assert cfg.zenoh.config_file.endswith("zenoh-coordinator-tls.json5") and not cfg.zenoh.insecure
    op = operator_settings(cfg)
    assert op.connect == ("tls/127.0.0.1:7447",) and op.listen == ()


def test_flags_override_the_file_and_are_checked_like_it(tmp_path):
    cfg = load(EXAMPLE, mode="fixed", plan_rate=8.0, listen=["tcp/127.0.0.1:9000"], fleet="yard")
    assert (cfg.core.mode, cfg.plan_rate, cfg.fleet) == ("fixed", 8.0, "yard")
    assert cfg.zenoh.listen == ("tcp/127.0.0.1:9000",)
    assert cfg.core.field.comfort_distance == 1.2  # the rest of [core] stays the file's
    with pytest.raises(ConfigError, match=r"plan_rate: 50.0 Hz is outside the allowed range \[5.0, 10.0\]"):
        load(EXAMPLE, plan_rate=50.0)
    with pytest.raises(ConfigError, match=r"core.mode: 'circle' is not one of"):
        load(EXAMPLE, mode="circle")


@pytest.mark.parametrize("text, message", [
    ('robot_lease = 0.5\n', "robot_lease: 0.5 s is shorter than zenoh.lease 1.0 s"),
    ('robot_lease = 0.4\n[zenoh]\nlease = 0.2\n', "shorter than core.max_report_age 0.5 s"),
    ('fleet = "a/b"\n', "fleet: fleet 'a/b' must be"),
    ('plan_rte = 5.0\n', "unknown key(s): plan_rte"),
    ('[core.field]\ncomfort_max = "far"\n', "core.field.comfort_max: expected a finite number"),
])
def test_a_bad_fleet_toml_is_refused_naming_the_key(tmp_path, text, message):
    path = tmp_path / "fleet.toml"
    listen = '' if "[zenoh]" in text else '[zenoh]\nlisten = ["tcp/127.0.0.1:7447"]\n'
    path.write_text(text.replace("[zenoh]\n", '[zenoh]\nlisten = ["tcp/127.0.0.1:7447"]\n') + listen)
    with pytest.raises(ConfigError) as err:
        load(path)
    assert message in str(err.value)


def test_a_coordinator_that_nobody_can_reach_is_refused():
    with pytest.raises(ConfigError, match="zenoh.listen: the coordinator needs an endpoint"):
        load(None)


def test_every_key_has_a_meaning_and_the_configuration_page_is_current():
    from onboard.robot_config import RobotConfig

    for cls in (CoordinatorConfig, RobotConfig):
        undocumented = [key for key, _, _, _, doc in describe(cls) if not doc.strip()]
        assert not undocumented, f"{cls.__name__}: keys without a doc: {undocumented}"
    page = (ROOT / "docs" / "configuration.md").read_text()
    assert config_docs.generated() in page, "run: follow-fleet config-docs --update docs/configuration.md"
