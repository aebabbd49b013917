"""`follow-onboard run` refuses to start without mutual TLS and an access-control list
(msgs.transport_security) unless the config says `insecure = true`; the shipped TLS files pass the check."""

import logging
from pathlib import Path

from msgs.transport_security import require_secure
from msgs.zenoh_session import ZenohSettings
from onboard import cli

ROOT = Path(__file__).resolve().parents[2]


def test_a_plain_tcp_robot_refuses_to_start_and_says_how_to_fix_it(tmp_path, caplog):
    config = tmp_path / "robot.toml"
    config.write_text('[core]\nrobot_id = "r1"\n[zenoh]\nconnect = ["tcp/127.0.0.1:7447"]\n')
    with caplog.at_level(logging.ERROR):
        assert cli.main(["run", "--config", str(config)]) == 2
    text = caplog.text
    assert "refuses to start without mutual TLS and access control" in text and "insecure = true" in text


def test_the_shipped_tls_files_pass_and_insecure_is_explicit():
    for role in ("robot", "coordinator", "operator"):
        tls = ROOT / "systemd" / "tls" / f"zenoh-{role}-tls.json5"
        require_secure(ZenohSettings(config_file=str(tls), connect=("tls/127.0.0.1:7447",)), "x", role)
    require_secure(ZenohSettings(connect=("tcp/127.0.0.1:7447",), insecure=True), "x", "robot")
