"""The shipped systemd units, networkd file and zenoh configs: verified, hardened, and still able to run us.

`systemd-analyze verify` insists that ExecStart's binary exists. The units point at /opt/socialfollow/venv
(docs/deploy.md), which a test machine lacks, so the units are copied to a temporary folder with only that
prefix rewritten to this venv's console scripts; every other line is checked as shipped.
"""

import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import zenoh

from msgs.zenoh_session import ZenohSettings, zenoh_config

UNITS = Path(__file__).resolve().parents[2] / "systemd"
SERVICES = {"follow-onboard@.service": "follow-onboard@r1.service",
            "follow-fleet.service": "follow-fleet.service"}
SHIPPED_PREFIX = "/opt/socialfollow/venv/bin/"
MAX_EXPOSURE = 3.0

analyze = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(analyze is None, reason="systemd-analyze is not installed")


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """Sections -> key -> every value (systemd keys repeat: DeviceAllow=, SystemCallFilter=)."""
    sections: dict[str, dict[str, list[str]]] = {}
    current = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            current = sections.setdefault(line.strip("[]"), {})
            continue
        key, _, value = line.partition("=")
        current.setdefault(key, []).append(value)
    return sections


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> dict[str, Path]:
    """The services as they would be installed, ExecStart pointing at this venv; template instantiated r1."""
    scripts = Path(sys.executable).parent
    out = tmp_path_factory.mktemp("units")
    paths = {}
    for shipped, name in SERVICES.items():
        text = (UNITS / shipped).read_text()
        assert SHIPPED_PREFIX in text
        (out / name).write_text(text.replace(SHIPPED_PREFIX, f"{scripts}/"))
        paths[shipped] = out / name
    return paths


@needs_analyze
def test_verify_passes_on_every_unit_without_a_warning(installed):
    result = subprocess.run([analyze, "verify", *map(str, installed.values())], capture_output=True,
                            text=True, cwd=next(iter(installed.values())).parent, timeout=120)
    ours = [line for line in (result.stdout + result.stderr).splitlines()
            if any(p.name in line or str(p.parent) in line for p in installed.values())]
    assert result.returncode == 0, result.stderr
    assert ours == []  # unknown keys and bad values are only warnings: none allowed


@needs_analyze
@pytest.mark.parametrize("shipped", list(SERVICES))
def test_security_exposure_is_at_most_three(installed, shipped):
    result = subprocess.run([analyze, "security", "--offline=yes", "--no-pager", str(installed[shipped])],
                            capture_output=True, text=True, timeout=120)
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", result.stdout + result.stderr)
    assert match, result.stdout + result.stderr
    exposure = float(match.group(1))
    print(f"{shipped}: exposure {exposure}")
    assert exposure <= MAX_EXPOSURE


@pytest.mark.parametrize("shipped, command", [
    ("follow-onboard@.service", "follow-onboard run --config /etc/socialfollow/%i.toml"),
    ("follow-fleet.service", "follow-fleet run --config /etc/socialfollow/fleet.toml"),
])
def test_services_notify_are_watched_restart_and_run_unprivileged(shipped, command):
    unit = parse_unit(UNITS / shipped)
    service = unit["Service"]
    assert service["ExecStart"] == [SHIPPED_PREFIX + command]
    assert service["Type"] == ["notify"] and service["Restart"] == ["on-failure"]
    assert 0 < float(service["WatchdogSec"][0]) <= 5
    assert int(unit["Unit"]["StartLimitBurst"][0]) >= 1 and int(unit["Unit"]["StartLimitIntervalSec"][0]) > 0
    assert service["User"] == ["socialfollow"] and service["NoNewPrivileges"] == ["yes"]
    assert service["ProtectSystem"] == ["strict"] and service["CapabilityBoundingSet"] == [""]
    assert service["MemoryDenyWriteExecute"] == ["yes"]


def test_onboard_reaches_its_devices_by_group_and_the_motor_bus_by_af_can():
    service = parse_unit(UNITS / "follow-onboard@.service")["Service"]
    assert service["SupplementaryGroups"] == ["dialout"]
    assert {"char-ttyUSB rw", "char-ttyACM rw"} <= set(service["DeviceAllow"])
    families = service["RestrictAddressFamilies"][0].split()
    assert {"AF_CAN", "AF_INET", "AF_INET6", "AF_UNIX", "AF_NETLINK"} == set(families)
    assert "PrivateNetwork" not in service  # SocketCAN interfaces live in the host's network namespace


def test_can_network_sets_a_valid_bitrate_and_restarts_after_bus_off():
    """No offline checker exists for .network files (systemd-analyze verify takes units only): the keys
    are checked against systemd.network(5) here."""
    net = parse_unit(UNITS / "80-can0.network")
    assert net["Match"]["Name"] == ["can0"]
    assert int(net["CAN"]["BitRate"][0]) in (500_000, 1_000_000)
    restart = net["CAN"]["RestartSec"][0]
    assert re.fullmatch(r"\d+(ms|s)", restart) and int(re.match(r"\d+", restart).group()) > 0
    assert set(net["CAN"]) <= {"BitRate", "RestartSec", "SamplePoint", "BusErrorReporting", "TripleSampling"}


def test_zenoh_examples_parse_and_keep_the_liveness_contract():
    peer = zenoh.Config.from_file(str(UNITS / "zenoh-peer.json5"))
    router = zenoh.Config.from_file(str(UNITS / "zenoh-router.json5"))
    assert peer.get_json("mode") == '"peer"' and router.get_json("mode") == '"router"'
    for cfg in (peer, router):
        assert cfg.get_json("scouting/multicast/enabled") == "false"
        assert int(cfg.get_json("transport/link/tx/lease")) <= 2000
    # The session layer accepts the file as its base.
    merged = zenoh_config(ZenohSettings(config_file=str(UNITS / "zenoh-peer.json5")))
    assert "192.168.1.10:7447" in merged.get_json("connect/endpoints")


MDWE_PROBE = textwrap.dedent("""
    import ctypes, mmap, sys
    libc = ctypes.CDLL(None, use_errno=True)
    PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN = 65, 1
    if libc.prctl(PR_SET_MDWE, PR_MDWE_REFUSE_EXEC_GAIN, 0, 0, 0) != 0:
        print("unsupported"); sys.exit(0)
    try:
        mmap.mmap(-1, 4096, prot=mmap.PROT_READ | mmap.PROT_WRITE | mmap.PROT_EXEC)
        print("not enforced"); sys.exit(0)
    except OSError:
        pass
    import numpy as np, scipy.ndimage, scipy.optimize, onnxruntime as ort, can
    from msgs.zenoh_session import ZenohSettings, open_session
    session = ort.InferenceSession(sys.argv[1], providers=["CPUExecutionProvider"])
    y = session.run(None, {"x": np.arange(4, dtype=np.float32)[None]})[0]
    assert y.tolist() == [[6.0, 6.0]], y
    assert scipy.ndimage.distance_transform_edt(np.ones((5, 5)))[2, 2] > 0
    scipy.optimize.linear_sum_assignment(np.eye(3))
    can.Bus(interface="virtual", channel="mdwe").shutdown()
    z = open_session(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    z.put("sf/mdwe/probe", b"x")
    z.close()
    # the daemons' own code paths: an onboard cycle over the shipped crowd replay (heading correction
    # included) and coordinator plans for 3 and 30 robots
    import onboard.daemon, fleet.daemon
    from onboard.bench import run_replay
    from onboard.replay import SHIPPED_REPLAY
    from fleet.bench import bench_size
    run_replay(SHIPPED_REPLAY, iterations=50, warmup=0)
    bench_size(3, 2, 0)
    bench_size(30, 2, 0)
    print("ok")
""")


def test_the_stack_runs_without_writable_executable_memory(tmp_path):
    """MemoryDenyWriteExecute=yes would kill a JIT (numba: PermissionError at import; decision record 0008).
    The kernel's own PR_SET_MDWE (Linux >= 6.3) enforces the same rule on a child that loads every native
    library the daemons use, exercises them, and runs the onboard cycle and the coordinator's plan."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    weights = numpy_helper.from_array(np.ones((4, 2), np.float32), "W")
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "W"], ["y"])], "probe",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 4])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 2])], [weights])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    path = tmp_path / "probe.onnx"
    onnx.save(model, path)
    result = subprocess.run([sys.executable, "-c", MDWE_PROBE, str(path)], capture_output=True, text=True,
                            timeout=120, cwd=UNITS.parent)
    if result.stdout.strip() in ("unsupported", "not enforced"):
        pytest.skip(f"PR_SET_MDWE {result.stdout.strip()} on this kernel")
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr
