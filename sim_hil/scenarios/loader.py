"""Scenario TOML files -> `Scenario`, with errors that name the key (format: docs/scenarios.md)."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from msgs.config import from_mapping
from msgs.errors import ConfigError
from msgs.geometry import Pose2D
from sim_hil.scenarios.model import (
    AFTER_LAST,
    SUCCESS_KINDS,
    PedestrianSpec,
    RandomMovers,
    Region,
    Scenario,
    ScriptedRobot,
    SuccessSpec,
    TargetSpec,
)
from sim_hil.world.geometry import Circle, Polygon, Polyline, Rectangle, Segment
from sim_hil.world.specs import RobotSpec

SHIPPED = Path(__file__).resolve().parent
HARD = SHIPPED / "hard"  # the hard suite: `follow-sim eval --table hard`
TARGET_SPEED_MAX = 0.4  # m/s, the paper's target speed range [0, 0.4]


class ScenarioError(ConfigError):
    """A scenario file is missing, malformed, or has a value outside its allowed range."""


def shipped_names() -> list[str]:
    return sorted(p.stem for p in SHIPPED.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name ("crossing") or any .toml file by path."""
    text = str(name_or_path)
    path = Path(text) if text.endswith(".toml") or "/" in text else SHIPPED / f"{text}.toml"
    if not path.is_file():
        raise ScenarioError(f"no scenario {text!r}: not a file, and not one of {shipped_names()}")
    try:
        data = tomllib.loads(path.read_text())
    except ValueError as exc:  # TOMLDecodeError, non-UTF-8 bytes, integers past the 4300-digit limit
        raise ScenarioError(f"{path}: invalid TOML: {exc}") from exc
    try:
        return parse_scenario(data, default_name=path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from exc


class _Table:
    """Reads one TOML table; every key must be known and every value checked."""

    def __init__(self, data: Any, where: str):
        if not isinstance(data, dict):
            raise ScenarioError(f"{where}: expected a table")
        self.data, self.where, self.used = data, where, set()

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def get(self, name: str, default: Any = ...) -> Any:
        self.used.add(name)
        if name not in self.data:
            if default is ...:
                raise ScenarioError(f"{self.key(name)}: missing")
            return default
        return self.data[name]

    def number(self, name: str, default: Any = ..., lo: float = -math.inf, hi: float = math.inf) -> float:
        value = self.get(name, default)
        if not _finite_number(value):
            raise ScenarioError(f"{self.key(name)}: expected a number, got {str(value)[:40]!r}")
        if not lo <= value <= hi:
            raise ScenarioError(f"{self.key(name)}: {value} is outside the allowed range [{lo}, {hi}]")
        return float(value)

    def integer(self, name: str, default: Any = ..., lo: int = 0, hi: int = 10_000) -> int:
        value = self.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
            raise ScenarioError(f"{self.key(name)}: expected an integer in [{lo}, {hi}], got {value!r}")
        return value

    def vector(self, name: str, n: int, default: Any = ...) -> tuple[float, ...]:
        value = self.get(name, default)
        return _vector(value, n, self.key(name))

    def points(self, name: str, default: Any = ..., at_least: int = 0) -> tuple[tuple[float, float], ...]:
        value = self.get(name, default)
        if not isinstance(value, list) or len(value) < at_least:
            raise ScenarioError(f"{self.key(name)}: expected a list of at least {at_least} [x, y] points")
        return tuple(_vector(p, 2, f"{self.key(name)}[{i}]") for i, p in enumerate(value))

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            raise ScenarioError(f"unknown key(s) in [{self.where or 'top level'}]: {', '.join(unknown)}")


def _finite_number(value: Any) -> bool:
    # a TOML integer too large for a float makes math.isfinite raise OverflowError: reject it first
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return (abs(value) < 1e300) if isinstance(value, int) else math.isfinite(value)


def _vector(value: Any, n: int, key: str) -> tuple[float, ...]:
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(_finite_number(v) for v in value)
    ):
        raise ScenarioError(f"{key}: expected {n} numbers, got {str(value)[:60]!r}")
    return tuple(float(v) for v in value)


def _region(value: Any, key: str) -> Region:
    xmin, ymin, xmax, ymax = _vector(value, 4, key)
    if xmax <= xmin or ymax <= ymin:
        raise ScenarioError(f"{key}: a region is [xmin, ymin, xmax, ymax] with xmin < xmax and ymin < ymax")
    return Region(xmin, ymin, xmax, ymax)


def _regions(t: _Table, name: str) -> tuple[Region, ...]:
    value = t.get(name, [])
    if not isinstance(value, list):
        raise ScenarioError(f"{t.key(name)}: expected a list of [xmin, ymin, xmax, ymax]")
    return tuple(_region(v, f"{t.key(name)}[{i}]") for i, v in enumerate(value))


def _shape(data: Any, where: str):
    t = _Table(data, where)
    kind = t.get("type")
    if kind == "segment":
        a, b = t.points("points", at_least=2)[:2]
        shape = Segment(a, b)
    elif kind == "polyline":
        shape = Polyline(t.points("points", at_least=2))
    elif kind == "polygon":
        shape = Polygon(t.points("points", at_least=3))
    elif kind == "rectangle":
        size = t.vector("size", 2)
        if min(size) <= 0:
            raise ScenarioError(f"{t.key('size')}: both sides must be > 0")
        shape = Rectangle(t.vector("center", 2), size, t.number("angle", 0.0))
    elif kind == "circle":
        wall = t.get("wall", False)
        if not isinstance(wall, bool):
            raise ScenarioError(f"{t.key('wall')}: expected true or false")
        shape = Circle(t.vector("center", 2), t.number("radius", lo=1e-3), wall)
    else:
        raise ScenarioError(
            f"{t.key('type')}: {kind!r} is not one of segment, polyline, polygon, rectangle, circle"
        )
    t.done()
    return shape


def parse_scenario(data: dict, default_name: str = "scenario") -> Scenario:
    top = _Table(data, "")
    name = top.get("name", default_name)
    description = top.get("description", "")
    duration = top.number("duration", 30.0, lo=0.1)
    dt = top.number("dt", 0.1, lo=1e-3, hi=1.0)
    bounds = _region(top.get("bounds"), "bounds")
    shapes_raw = top.get("shapes", [])
    if not isinstance(shapes_raw, list):
        raise ScenarioError("shapes: expected an array of tables ([[shapes]])")
    shapes = tuple(_shape(s, f"shapes[{i}]") for i, s in enumerate(shapes_raw))

    robots_raw = top.get("robots", [])
    if not isinstance(robots_raw, list) or not robots_raw:
        raise ScenarioError("robots: expected at least one [[robots]] table with a pose")
    robots = []
    for i, r in enumerate(robots_raw):
        rt = _Table(r, f"robots[{i}]")
        robots.append(Pose2D(*rt.vector("pose", 3)))
        rt.done()

    robot_spec = RobotSpec()
    if "robot" in data:
        top.used.add("robot")
        robot_spec = from_mapping(RobotSpec, data["robot"], prefix="robot")

    tt = _Table(top.get("target"), "target")
    after_last = tt.get("after_last", "stop")
    if after_last not in AFTER_LAST:
        raise ScenarioError(f"target.after_last: {after_last!r} is not one of {list(AFTER_LAST)}")
    goal_region = tt.get("goal_region", None)
    target = TargetSpec(
        start=Pose2D(*tt.vector("start", 3)),
        goals=tt.points("goals", []),
        speed=tt.number("speed", 0.3, lo=0.0, hi=TARGET_SPEED_MAX),
        radius=tt.number("radius", 0.25, lo=0.01),
        after_last=after_last,
        goal_region=None if goal_region is None else _region(goal_region, "target.goal_region"),
    )
    tt.done()

    pedestrians = PedestrianSpec()
    if "pedestrians" in data:
        pt = _Table(top.get("pedestrians"), "pedestrians")
        count = pt.integer("count", 0)
        spawn = _regions(pt, "spawn_regions")
        if count and not spawn:
            raise ScenarioError("pedestrians.spawn_regions: needed when count > 0")
        speed = pt.vector("speed", 2, [0.5, 1.2])
        if not 0.0 <= speed[0] <= speed[1]:
            raise ScenarioError("pedestrians.speed: expected [low, high] with 0 <= low <= high")
        pedestrians = PedestrianSpec(
            count, spawn, _regions(pt, "goal_regions"), speed, pt.number("radius", 0.25, lo=0.01)
        )
        pt.done()

    scripted = []
    raw = top.get("scripted_robots", [])
    if not isinstance(raw, list):
        raise ScenarioError("scripted_robots: expected an array of tables ([[scripted_robots]])")
    for i, s in enumerate(raw):
        st = _Table(s, f"scripted_robots[{i}]")
        scripted.append(
            ScriptedRobot(
                st.vector("start", 2),
                st.points("waypoints", at_least=1),
                st.number("speed", 0.5, lo=0.0, hi=5.0),
                st.number("delay", 0.0, lo=0.0),
                st.number("radius", robot_spec.radius, lo=0.01),
            )
        )
        st.done()

    movers = RandomMovers()
    if "random_movers" in data:
        mt = _Table(top.get("random_movers"), "random_movers")
        speed = mt.vector("speed", 2, [0.3, 0.6])
        delay = mt.vector("delay", 2, [0.0, 5.0])
        if not (0 <= speed[0] <= speed[1] and 0 <= delay[0] <= delay[1]):
            raise ScenarioError("random_movers.speed / delay: expected [low, high] with 0 <= low <= high")
        movers = RandomMovers(
            mt.integer("count", 0, hi=100),
            mt.vector("center", 2),
            mt.number("radius", lo=0.1),
            mt.number("spread", 1.0, lo=0.0),
            speed,
            delay,
            mt.number("body_radius", robot_spec.radius, lo=0.01),
        )
        mt.done()

    success = SuccessSpec()
    if "success" in data:
        kt = _Table(top.get("success"), "success")
        kind = kt.get("kind", "follow")
        if kind not in SUCCESS_KINDS:
            raise ScenarioError(f"success.kind: {kind!r} is not one of {list(SUCCESS_KINDS)}")
        success = SuccessSpec(
            kind, kt.number("catch_distance", 1.0, lo=0.0), kt.number("max_lost_time", 3.0, lo=0.0)
        )
        kt.done()
    top.done()
    return Scenario(
        name=name,
        shapes=shapes,
        robots=tuple(robots),
        target=target,
        bounds=bounds,
        duration=duration,
        dt=dt,
        description=description,
        robot_spec=robot_spec,
        pedestrians=pedestrians,
        scripted_robots=tuple(scripted),
        random_movers=movers,
        success=success,
    )
