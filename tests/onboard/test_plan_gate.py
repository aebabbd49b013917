"""onboard.plan_gate: the newest sequence of the current epoch; a new epoch once the current one is quiet."""

import numpy as np
import pytest

from msgs.messages import FormationPlan, TargetEstimate, TargetStatus
from onboard.plan_gate import PlanGate

EPOCH, OTHER = 0xA5A5, 0x5A5A


def plan(stamp: float, seq: int, epoch: int = EPOCH) -> FormationPlan:
    target = TargetEstimate(stamp, 2.0, 0.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING)
    return FormationPlan(stamp, seq, "potential", target, ("r0",), np.array([[1.0, 0.0]]), epoch=epoch)


@pytest.fixture
def gate():
    g = PlanGate(max_skew=0.5, max_age=1.0)
    assert g.offer(plan(100.0, 1), 100.0) is None
    return g


def test_sequences_of_the_epoch_count_up(gate):
    assert gate.offer(plan(100.2, 2), 100.2) is None
    assert gate.offer(plan(100.1, 2), 100.3) == "plan_old_seq"  # a repeat
    assert gate.offer(plan(100.3, 1), 100.3) == "plan_old_seq"  # going back
    assert gate.offer(plan(100.4, 3), 100.4) is None and gate.seq == 3


def test_a_plan_outside_the_clock_window_is_refused_whatever_its_sequence(gate):
    assert gate.offer(plan(100.0 + 3600.0, 2), 100.1) == "plan_future"
    assert gate.offer(plan(98.5, 2), 100.1) == "plan_stale"
    assert gate.offer(plan(100.55, 2), 100.1) is None  # within the skew tolerance


def test_a_forged_jump_in_the_sequence_cannot_freeze_out_the_real_plans(gate):
    assert gate.offer(plan(100.2, 2**32 - 1), 100.2) == "plan_seq_jump"
    assert gate.offer(plan(100.2, 2), 100.2) is None
    assert gate.offer(plan(110.0, 2 + 150), 110.0) is None  # 10 s without plans (a link down): 200 allowed


def test_another_epoch_waits_until_the_current_one_is_quiet(gate):
    assert gate.offer(plan(100.2, 1, OTHER), 100.2) == "plan_foreign_epoch"  # a second coordinator, a forger
    assert gate.offer(plan(100.3, 2), 100.3) is None
    # the coordinator restarts: its first plans come while the old epoch's last is under max_age old
    assert gate.offer(plan(101.0, 1, OTHER), 101.0) == "plan_foreign_epoch"
    assert gate.offer(plan(101.4, 2, OTHER), 101.4) is None  # 1.1 s after the old epoch's last plan
    assert (gate.epoch, gate.seq) == (OTHER, 2)
    assert gate.offer(plan(101.5, 99), 101.5) == "plan_foreign_epoch"  # the old epoch does not come back


def test_a_new_epoch_is_taken_only_from_a_fresh_plan(gate):
    assert gate.offer(plan(95.0, 1, OTHER), 105.0) == "plan_stale"
    assert gate.epoch == EPOCH
