"""The SIL's child processes: each in its own group, none left behind by close()."""

import sys

from sim_hil.sil.supervisor import Supervisor


def test_close_stops_every_child_and_records_how(tmp_path):
    sup = Supervisor(tmp_path)
    child = sup.spawn("sleeper", [sys.executable, "-c", "import time; time.sleep(30)"])
    assert child.alive
    sup.close()
    assert not child.alive and child.returncode is not None and (tmp_path / "sleeper.log").exists()
