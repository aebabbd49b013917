"""Coverage-guided fuzzing (atheris, libFuzzer) of every parser that reads bytes from outside the process.

    .venv/bin/python fuzz/fuzz_parsers.py TARGET [libFuzzer flags, e.g. -runs=200000 -max_total_time=60]

TARGET is one of the names in TARGETS. Each target lets through only the error its parser documents
(DecodeError, ProtocolError, ConfigError/ScenarioError); anything else is a crash that libFuzzer reports with
the input that caused it (saved as crash-<hash> in the working directory). The hypothesis tests in
tests/fuzz/ cover the same parsers in CI; this is the longer, open-ended run for before a release.
"""

import math
import sys
import tempfile
from pathlib import Path

import atheris

with atheris.instrument_imports():
    import can

    from fleet.fleet_config import CoordinatorConfig
    from msgs import wire
    from msgs.config import load_toml
    from msgs.errors import ConfigError, DecodeError
    from onboard.drivers import ldlidar_protocol as ld
    from onboard.drivers import odrive_protocol as op
    from onboard.drivers import rplidar_protocol as rp
    from onboard.drivers.config import MotorDriverConfig
    from onboard.drivers.errors import ProtocolError
    from onboard.drivers.odrive_can import OdriveCanMotors
    from onboard.robot_config import RobotConfig
    from sim_hil.scenarios.loader import load_scenario

_SCRATCH = Path(tempfile.mkdtemp(prefix="sf-fuzz-"))


def fuzz_wire(data: bytes) -> None:
    try:
        message = wire.decode(data)
    except DecodeError:
        return
    assert wire.encode(message) == data, "a decoded message does not encode back to its bytes"


def fuzz_rplidar(data: bytes) -> None:
    for decode, size in ((rp.decode_node, rp.NODE_SIZE), (rp.decode_descriptor, rp.DESCRIPTOR_SIZE),
                         (rp.decode_info, rp.INFO_SIZE), (rp.decode_health, rp.HEALTH_SIZE)):
        try:
            decode(data[:size])
        except ProtocolError:
            pass
    for node in rp.NodeParser().feed(data):
        assert 0.0 <= node.angle_deg < 360.0


def fuzz_ldlidar(data: bytes) -> None:
    try:
        ld.decode_packet(data[: ld.PACKET_SIZE])
    except ProtocolError:
        pass
    for packet in ld.LdPacketParser().feed(data):
        assert len(packet.distances_mm) == ld.POINTS


def fuzz_odrive(data: bytes) -> None:
    fdp = atheris.FuzzedDataProvider(data)
    firmware = "0.5" if fdp.ConsumeBool() else "0.6"
    motors = OdriveCanMotors(MotorDriverConfig(interface="virtual", firmware=firmware), clock=lambda: 0.0)
    while fdp.remaining_bytes():
        arbitration_id = fdp.ConsumeIntInRange(0, 0x7FF)
        payload = fdp.ConsumeBytes(fdp.ConsumeIntInRange(0, 8))
        for decode in (lambda d: op.decode_heartbeat(d, firmware), op.decode_encoder_estimates):
            try:
                decode(payload)
            except ProtocolError:
                pass
        motors._handle(can.Message(arbitration_id=arbitration_id, data=payload, is_extended_id=False,
                                   is_error_frame=fdp.ConsumeIntInRange(0, 15) == 0))
    state = motors.wheel_state()
    assert all(math.isfinite(v) for v in (state.left_position, state.right_position, state.left_velocity,
                                           state.right_velocity))


def _file(data: bytes, name: str) -> Path:
    path = _SCRATCH / name
    path.write_bytes(data)
    return path


def fuzz_config(data: bytes) -> None:
    path = _file(data, "config.toml")
    for cls in (RobotConfig, CoordinatorConfig):
        try:
            load_toml(cls, path)
        except ConfigError:
            pass


def fuzz_scenario(data: bytes) -> None:
    try:
        load_scenario(_file(data, "scenario.toml"))
    except ConfigError:  # ScenarioError is one
        pass


TARGETS = {
    "wire": fuzz_wire,
    "rplidar": fuzz_rplidar,
    "ldlidar": fuzz_ldlidar,
    "odrive": fuzz_odrive,
    "config": fuzz_config,
    "scenario": fuzz_scenario,
}


def main(argv: list[str]) -> None:
    if len(argv) < 2 or argv[1] not in TARGETS:
        sys.exit(f"usage: {argv[0]} {{{','.join(TARGETS)}}} [libFuzzer flags]")
    target = TARGETS[argv[1]]
    atheris.Setup([argv[0], *argv[2:]], target)
    atheris.Fuzz()


if __name__ == "__main__":
    main(sys.argv)
