"""`follow-onboard check` against emulated hardware: a healthy robot passes, a broken one fails loudly."""

import argparse
import io

import numpy as np
import pytest

from msgs.errors import ConfigError
from onboard.check import add_arguments, load_tables, run
from sim_hil.devices.odrive_emulator import OdrivePair
from sim_hil.devices.rplidar_emulator import RplidarEmulator
from sim_hil.devices.slcan_adapter import SlcanOdrive


def walls(angles, now):
    return np.full(len(angles), 2.0)


def check(tmp_path, toml: str) -> tuple[int, str]:
    path = tmp_path / "robot.toml"
    path.write_text(toml)
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    out = io.StringIO()
    return run(parser.parse_args(["--config", str(path)]), out=out), out.getvalue()


def robot_toml(lidar_port, can_channel):
    return (
        f'[lidar]\nmodel = "rplidar_a1"\nport = "{lidar_port}"\n\n'
        f'[motors]\ninterface = "slcan"\nchannel = "{can_channel}"\n\n[policy]\nmodel = "x.onnx"\n'
    )


def test_check_passes_on_healthy_hardware(tmp_path):
    with RplidarEmulator(walls) as lidar, SlcanOdrive(OdrivePair()) as can_adapter:
        rc, out = check(tmp_path, robot_toml(lidar.path, can_adapter.path))
    assert rc == 0, out
    assert "FAIL" not in out and "360/360 beams" not in out  # A1 at 10 Hz fills 200 of 360 beams
    assert "200/360 beams" in out and "nearest 2.000 m" in out and "state IDLE" in out


def test_check_fails_on_lidar_health_error_and_missing_axis(tmp_path):
    with RplidarEmulator(walls) as lidar, SlcanOdrive(OdrivePair(node_ids=(0, 5))) as can_adapter:
        lidar.set_health(2, 0x8001)
        rc, out = check(tmp_path, robot_toml(lidar.path, can_adapter.path))
    assert rc == 1
    assert "FAIL  lidar health             ERROR (error code 32769)" in out
    assert "FAIL  axis right (node 1)" in out and "no heartbeat" in out


def test_check_reports_absent_devices(tmp_path):
    rc, out = check(tmp_path, robot_toml(tmp_path / "nope", tmp_path / "nocan"))
    assert rc == 1 and "FAIL  lidar port" in out and "FAIL  can channel" in out


def test_config_tables_are_validated_with_the_key_named(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[lidar]\nmodel = "rplidar_a9"\n')
    with pytest.raises(ConfigError, match="lidar.model"):
        load_tables(path)
    path.write_text("[motors]\nleft_sign = 2\n")
    with pytest.raises(ConfigError, match="motors.left_sign"):
        load_tables(path)
