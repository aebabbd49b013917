"""Counts of rejected messages per source key and per reason, with a log bounded in total.

Every receiver of a process shares one `Rejections`. A rejection is counted under its reason ("malformed",
"out_of_range:pose.x", "stamp_future", "foreign_epoch", ...) and its source key; a reason is logged at most
once per `log_every` s whatever the keys, with the count since its last line, so 600 junk keys make one line,
not 600. At most `max_keys` keys are counted by name (the rest under "(other keys)"): a peer inventing keys
cannot grow the table. `snapshot()` is what the status queryables show.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable

log = logging.getLogger(__name__)

OTHER_KEYS = "(other keys)"


class Rejections:
    def __init__(self, log_every: float = 10.0, max_keys: int = 64,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.log_every = log_every
        self.max_keys = max_keys
        self._clock = clock
        self._lock = threading.Lock()
        self._by_reason: Counter[str] = Counter()
        self._by_key: Counter[str] = Counter()
        self._logged_at: dict[str, float] = {}
        self._unlogged: Counter[str] = Counter()

    def count(self, key: str, reason: str, detail: str = "") -> None:
        """One rejection of a message from `key` for `reason`; `detail` goes into the log line."""
        now = self._clock()
        with self._lock:
            self._by_reason[reason] += 1
            if key not in self._by_key and len(self._by_key) >= self.max_keys:
                key = OTHER_KEYS
            self._by_key[key] += 1
            last = self._logged_at.get(reason)
            if last is not None and now - last < self.log_every:
                self._unlogged[reason] += 1
                return
            self._logged_at[reason] = now
            more = self._unlogged.pop(reason, 0)
        log.warning("message rejected reason=%s key=%s %s%s", reason, key, detail,
                    f" (+{more} more for this reason in the last {self.log_every:.0f} s)" if more else "")

    def snapshot(self) -> dict[str, dict[str, int]]:
        with self._lock:
            return {"by_reason": dict(self._by_reason), "by_key": dict(self._by_key)}

    def summary(self) -> str:
        """One short line for a shutdown log: the total and the counts per reason."""
        with self._lock:
            reasons = ", ".join(f"{r}={n}" for r, n in self._by_reason.most_common())
            return f"rejected={sum(self._by_reason.values())}" + (f" ({reasons})" if reasons else "")
