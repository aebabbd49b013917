"""The key tables of docs/configuration.md, generated from the config dataclasses by msgs.config.describe, so
the page cannot drift from the code: `follow-fleet config-docs --update docs/configuration.md` rewrites the
part between the markers, and a test checks that the page is current."""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any

from msgs.config import describe

BEGIN = "<!-- BEGIN GENERATED: follow-fleet config-docs -->"
END = "<!-- END GENERATED -->"


def _meta(cls: type, dotted: str) -> dict[str, Any]:
    """The param() metadata of the field `dotted` (e.g. "core.field.comfort_max") of `cls`."""
    head, _, rest = dotted.partition(".")
    field = {f.name: f for f in dataclasses.fields(cls)}[head]
    if rest:
        return _meta(typing.get_type_hints(cls)[head], rest)
    return dict(field.metadata)


def _value(v: Any) -> str:
    """A value as it is written in TOML."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "inf" if math.isinf(v) else f"{v:.6g}"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _allowed(meta: dict[str, Any]) -> str:
    if meta.get("choices") is not None:
        return ", ".join(_value(c) for c in meta["choices"])
    lo, hi = meta.get("lo"), meta.get("hi")
    if lo is None and hi is None:
        return ""
    return f"[{'-inf' if lo is None else _value(lo)}, {'inf' if hi is None else _value(hi)}]"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table(cls: type) -> str:
    """One markdown table row per key of `cls`: key, type, unit, default, allowed values, meaning."""
    lines = ["| key | type | unit | default | allowed | meaning |", "|---|---|---|---|---|---|"]
    for key, kind, unit, default, doc in describe(cls):
        meta = _meta(cls, key)
        kind = "array" if kind == "tuple" else kind  # a TOML array, whatever the Python type
        lines.append(f"| `{key}` | {kind} | {_cell(unit) or '-'} | `{_cell(_value(default))}` | "
                     f"{_cell(_allowed(meta)) or '-'} | {_cell(doc)} |")
    return "\n".join(lines)


def generated() -> str:
    """The generated part of docs/configuration.md (between and including the markers)."""
    from fleet.fleet_config import CoordinatorConfig
    from onboard.robot_config import RobotConfig

    return "\n".join([
        BEGIN,
        "",
        "### robot.toml: `onboard.robot_config.RobotConfig`",
        "",
        table(RobotConfig),
        "",
        "### fleet.toml: `fleet.fleet_config.CoordinatorConfig`",
        "",
        table(CoordinatorConfig),
        "",
        END,
    ])


def update(path: str | Path) -> bool:
    """Rewrite the generated part of the page at `path`; True if it changed."""
    path = Path(path)
    text = path.read_text()
    start, end = text.index(BEGIN), text.index(END) + len(END)
    new = text[:start] + generated() + text[end:]
    if new != text:
        path.write_text(new)
    return new != text
