"""Typed errors shared by every package. Bad input is rejected with one of these, never a bare crash."""


class DecodeError(ValueError):
    """A payload from a wire, a serial port or a file is malformed (length, type, range or finiteness)."""


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or outside its allowed range.

    The message names the dotted key and, for a range, the allowed interval."""
