"""Which formation plans a robot follows: the newest sequence of the current coordinator epoch.

A plan is refused (and the reason returned, for the rejection counts) when it is stamped more than
`max_skew` s ahead of this robot's clock or more than `max_age` s behind it; when it repeats or goes back on
the current epoch's sequence; when its sequence runs ahead faster than a coordinator can plan
(`SEQ_RATE_MAX` per second, plus `SEQ_SLACK`: a forged plan with the current epoch and seq 2**32-1 would
otherwise freeze out every real one); and when it comes from another epoch while the current one is alive.
A new epoch (a restarted coordinator) is taken from a fresh plan once the current epoch has sent nothing
acceptable for `max_age` s, so two coordinators, or a forger, cannot take turns steering a robot.
"""

from __future__ import annotations

from msgs.messages import FormationPlan

SEQ_RATE_MAX = 20.0  # plans per second: twice the fastest plan rate a coordinator accepts (10 Hz)
SEQ_SLACK = 10


class PlanGate:
    def __init__(self, max_skew: float, max_age: float) -> None:
        self.max_skew = max_skew
        self.max_age = max_age
        self.epoch: int | None = None
        self.seq: int | None = None
        self._accepted_at: float | None = None  # this robot's clock, at the last accepted plan

    def offer(self, plan: FormationPlan, now: float) -> str | None:
        """None if `plan` is to be followed (and it becomes the current one), else the reason it is not."""
        age = now - plan.stamp
        if age < -self.max_skew:
            return "plan_future"
        if age > self.max_age:
            return "plan_stale"
        if self.epoch is not None and plan.epoch == self.epoch:
            if plan.seq <= self.seq:
                return "plan_old_seq"
            if plan.seq - self.seq > SEQ_SLACK + SEQ_RATE_MAX * (now - self._accepted_at):
                return "plan_seq_jump"
        elif self._accepted_at is not None and now - self._accepted_at <= self.max_age:
            return "plan_foreign_epoch"
        self.epoch, self.seq, self._accepted_at = plan.epoch, plan.seq, now
        return None
