"""The zenoh key space, all under `sf/<fleet>/`. Ids are plain tokens so no key ever contains a wildcard.

    sf/<fleet>/robot/<id>/report      RobotReport, published by robot <id> every cycle
    sf/<fleet>/plan                   FormationPlan, published by the coordinator
    sf/<fleet>/cmd                    FleetCommand, published by the coordinator CLI
    sf/<fleet>/alive/robot/<id>       liveliness token of robot <id>
    sf/<fleet>/alive/coordinator      liveliness token of the coordinator
    sf/<fleet>/status/robot/<id>      queryable: the robot's status as JSON
    sf/<fleet>/status/coordinator     queryable: the coordinator's status as JSON
"""

from __future__ import annotations

import re

_TOKEN = re.compile(r"^[A-Za-z0-9_\-]{1,64}$")
ROOT = "sf"


def check_token(name: str, what: str = "id") -> str:
    if not isinstance(name, str) or not _TOKEN.match(name):
        raise ValueError(f"{what} {name!r} must be 1-64 characters of [A-Za-z0-9_-]")
    return name


def report(fleet: str, robot_id: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/robot/{check_token(robot_id)}/report"


def all_reports(fleet: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/robot/*/report"


def plan(fleet: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/plan"


def command(fleet: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/cmd"


def robot_alive(fleet: str, robot_id: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/alive/robot/{check_token(robot_id)}"


def all_robots_alive(fleet: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/alive/robot/*"


def coordinator_alive(fleet: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/alive/coordinator"


def robot_status(fleet: str, robot_id: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/status/robot/{check_token(robot_id)}"


def coordinator_status(fleet: str) -> str:
    return f"{ROOT}/{check_token(fleet, 'fleet')}/status/coordinator"


def robot_id_from_key(key: str) -> str:
    """The <id> in sf/<fleet>/robot/<id>/report or sf/<fleet>/alive/robot/<id>."""
    parts = str(key).split("/")
    if len(parts) >= 4 and parts[2] == "robot":
        return check_token(parts[3])
    if len(parts) >= 5 and parts[2] == "alive" and parts[3] == "robot":
        return check_token(parts[4])
    raise ValueError(f"not a robot key: {key!r}")
