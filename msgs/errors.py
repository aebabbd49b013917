"""Typed errors shared by every package. Bad input is rejected with one of these, never a bare crash."""


class DecodeError(ValueError):
    """A payload from a wire, a serial port or a file is malformed (length, type, range or finiteness).

    `field`: the field at fault (None where no field is, e.g. a short header); `reason`: a short code a
    receiver counts rejections by ("malformed", "wrong_type", "out_of_range", "stamp_future", ...)."""

    def __init__(self, message: str, field: str | None = None, reason: str = "malformed") -> None:
        super().__init__(message)
        self.field = field
        self.reason = reason


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or outside its allowed range.

    The message names the dotted key and, for a range, the allowed interval."""
