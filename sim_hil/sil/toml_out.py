"""Nested plain data -> TOML text, for the configs the SIL writes into its run folder.

The standard library reads TOML (tomllib) but does not write it, and these files hold only strings, booleans,
numbers, arrays of those and tables, so a few lines suffice instead of another dependency.
"""

from __future__ import annotations

import json
import math
from typing import Any


def _value(key: str, v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"{key}: TOML configs here hold finite numbers only, got {v}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(key, x) for x in v) + "]"
    raise TypeError(f"{key}: cannot write {type(v).__name__} to TOML")


def dumps(data: dict[str, Any], _prefix: str = "") -> str:
    lines = [f"{k} = {_value(k, v)}" for k, v in data.items() if not isinstance(v, dict)]
    for k, v in data.items():
        if isinstance(v, dict):
            name = f"{_prefix}.{k}" if _prefix else k
            lines += ["", f"[{name}]", dumps(v, name).rstrip("\n")]
    return "\n".join(lines).strip("\n") + "\n"
