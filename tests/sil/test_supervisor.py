"""The SIL's child processes: niceness below the harness, and a stop that leaves nothing behind."""

import os
import sys

from sim_hil.sil.supervisor import CHILD_NICE, Supervisor


def test_children_run_below_the_emulated_devices_and_stop_on_close(tmp_path):
    sup = Supervisor(tmp_path)
    script = "import time; time.sleep(30)"
    child = sup.spawn("sleeper", [sys.executable, "-c", script])
    try:
        harness = os.getpriority(os.PRIO_PROCESS, 0)
        assert os.getpriority(os.PRIO_PROCESS, child.proc.pid) == min(19, harness + CHILD_NICE)
    finally:
        sup.close()
    assert not child.alive
