"""The [ros2] table: off by default, and a value ROS 2 could not use is refused at load, naming its key."""

import pytest

from fleet.fleet_config import CoordinatorConfig
from msgs.config import from_mapping
from msgs.errors import ConfigError
from onboard.robot_config import RobotConfig, load_robot_config


def test_the_face_is_off_unless_asked_for():
    assert not load_robot_config(None).ros2.enabled
    cfg = from_mapping(CoordinatorConfig, {"zenoh": {"listen": ["tcp/127.0.0.1:7447"]}})
    assert not cfg.ros2.enabled and cfg.ros2.record == "foxglove"


@pytest.mark.parametrize(("table", "key"), [
    ({"enabled": True, "namespace": "r1"}, "ros2.namespace"),
    ({"enabled": True, "namespace": "/r1/"}, "ros2.namespace"),
    ({"enabled": True, "domain_id": 233}, "ros2.domain_id"),
    ({"enabled": True, "target_topic": "/target pose"}, "ros2.target_topic"),
    ({"enabled": True, "target_max_age": 0.0}, "ros2.target_max_age"),
])
def test_a_robots_bad_ros2_value_is_refused_naming_the_key(table, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        from_mapping(RobotConfig, {"ros2": table})


def test_a_robot_id_that_is_no_ros_name_needs_an_explicit_namespace():
    with pytest.raises(ConfigError, match=r"ros2\.namespace"):
        from_mapping(RobotConfig, {"core": {"robot_id": "robot-1"}, "ros2": {"enabled": True}})
    cfg = from_mapping(RobotConfig, {"core": {"robot_id": "robot-1"},
                                     "ros2": {"enabled": True, "namespace": "/robot_1"}})
    assert cfg.ros2.namespace == "/robot_1"


def test_the_recording_schemas_are_one_of_three():
    with pytest.raises(ConfigError, match=r"ros2\.record"):
        from_mapping(CoordinatorConfig, {"zenoh": {"listen": ["tcp/127.0.0.1:7447"]},
                                         "ros2": {"record": "ros1"}})


def test_without_the_ros2_extra_turning_the_face_on_fails_at_load_naming_the_key(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "rosbags" else real(name))
    with pytest.raises(ConfigError, match=r"ros2\.enabled: .*rosbags"):
        from_mapping(RobotConfig, {"ros2": {"enabled": True}})
    assert not from_mapping(RobotConfig, {"ros2": {"enabled": False}}).ros2.enabled
