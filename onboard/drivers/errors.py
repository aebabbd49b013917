"""The driver error family. Everything a driver raises is a DriverError; bad bytes never escape as anything
else."""


class DriverError(Exception):
    """Base of every error a hardware driver raises."""


class DeviceUnavailable(DriverError):
    """The port or bus cannot be opened, or the device vanished (unplugged, EIO, bus gone)."""


class DriverTimeout(DriverError):
    """The device did not answer a request within its timeout."""


class ProtocolError(DriverError):
    """The device answered with bytes that do not fit the protocol (bad descriptor, bad checksum, bad
    length)."""


class DeviceFault(DriverError):
    """The device reports a fault of its own (lidar health ERROR, axis error, bus-off)."""
