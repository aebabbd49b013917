"""Typed, validated configuration from TOML into frozen dataclasses.

Every process config is a frozen dataclass whose fields carry metadata made by `param(...)`: a doc string,
a unit and an allowed range. `from_mapping` rejects unknown keys, wrong types and out-of-range values with a
`ConfigError` that names the dotted key and the allowed range. Nested dataclasses are TOML tables.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import tomllib
import typing
from pathlib import Path
from typing import Any, TypeVar

from msgs.errors import ConfigError

T = TypeVar("T")


def param(default: Any, doc: str, unit: str = "", lo: float | None = None, hi: float | None = None,
          choices: tuple | None = None) -> Any:
    """A config field: `x: float = param(0.5, "what it is", "m", lo=0.0)`."""
    meta = {"doc": doc, "unit": unit, "lo": lo, "hi": hi, "choices": choices}
    if dataclasses.is_dataclass(default) or isinstance(default, list | dict):
        return dataclasses.field(default_factory=lambda: default, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _coerce(key: str, kind: Any, value: Any) -> Any:
    origin = typing.get_origin(kind)
    if dataclasses.is_dataclass(kind):
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
        return from_mapping(kind, value, prefix=key)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected an array, got {type(value).__name__}")
        args = typing.get_args(kind)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f"{key}[{i}]", args[0], v) for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(f"{key}[{i}]", a, v) for i, (a, v) in enumerate(zip(args, value, strict=True)))
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if kind is float:
        # A TOML integer has no size limit: one too large for a float is as bad as inf.
        if (isinstance(value, bool) or not isinstance(value, int | float)
                or (isinstance(value, int) and abs(value) > sys.float_info.max) or not math.isfinite(value)):
            raise ConfigError(f"{key}: expected a finite number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    return value


def _check_range(key: str, meta: Any, value: Any) -> None:
    lo, hi, choices = meta.get("lo"), meta.get("hi"), meta.get("choices")
    unit = f" {meta.get('unit')}" if meta.get("unit") else ""
    if choices is not None and value not in choices:
        raise ConfigError(f"{key}: {value!r} is not one of {list(choices)}")
    values = value if isinstance(value, tuple) else (value,)
    for v in values:
        if isinstance(v, int | float) and not isinstance(v, bool):
            if (lo is not None and v < lo) or (hi is not None and v > hi):
                lo_s = "-inf" if lo is None else lo
                hi_s = "inf" if hi is None else hi
                raise ConfigError(f"{key}: {v}{unit} is outside the allowed range [{lo_s}, {hi_s}]")


def from_mapping(cls: type[T], mapping: dict, prefix: str = "") -> T:
    """Build the dataclass `cls` from a parsed TOML table, validating every key."""
    if not isinstance(mapping, dict):
        # e.g. `[[robot]]` (an array of tables) where `[robot]` (one table) was meant
        what = f"[{prefix}]" if prefix else "the document"
        raise ConfigError(f"{what} must be a table, not {type(mapping).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        where = f" in [{prefix}]" if prefix else ""
        raise ConfigError(
            f"unknown key(s){where}: {', '.join(unknown)} (allowed: {', '.join(sorted(fields))})"
        )
    kwargs = {}
    for name, value in mapping.items():
        key = f"{prefix}.{name}" if prefix else name
        coerced = _coerce(key, hints[name], value)
        _check_range(key, fields[name].metadata, coerced)
        kwargs[name] = coerced
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{prefix or cls.__name__}: {exc}") from exc


def load_toml(cls: type[T], path: str | Path) -> T:
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError as exc:
        raise ConfigError(f"config file not found: {path}") from exc
    except ValueError as exc:  # TOMLDecodeError, UnicodeDecodeError (TOML is UTF-8), ints of over 4300 digits
        raise ConfigError(f"{path}: invalid TOML: {exc}") from exc
    return from_mapping(cls, data)


def replace_checked(cfg: T, **overrides: Any) -> T:
    """`dataclasses.replace` with the same validation (for CLI flags that override file values)."""
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    hints = typing.get_type_hints(type(cfg))
    merged = {name: getattr(cfg, name) for name in fields}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(f"unknown key: {key}")
        coerced = _coerce(key, hints[key], value)
        _check_range(key, fields[key].metadata, coerced)
        merged[key] = coerced
    return type(cfg)(**merged)


def describe(cls: type) -> list[tuple[str, str, str, Any, str]]:
    """(key, type, unit, default, doc) rows for docs/configuration.md."""
    rows = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if dataclasses.is_dataclass(hints[f.name]):
            for sub in describe(hints[f.name]):
                rows.append((f"{f.name}.{sub[0]}", *sub[1:]))
        else:
            rows.append((f.name, getattr(hints[f.name], "__name__", str(hints[f.name])),
                         f.metadata.get("unit", ""), default, f.metadata.get("doc", "")))
    return rows
