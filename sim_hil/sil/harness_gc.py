"""The harness's garbage collector, kept out of the emulators' way, and measured.

A collection holds the GIL for as long as it takes to walk every tracked object. In a pytest process that has
imported torch and run the suite's first 300 tests, that is 500,000 objects and 180-210 ms for a full
(generation 2) collection on the 2-core development machine, idle; longer beside the fleet's processes.
During it no emulator thread sends a byte, yet an emulated ODrive sends a heartbeat every 100 ms and the
robot declares it lost after 250 ms: the SIL e-stop test failed in 2 of 3 fresh-clone CI runs with both axes'
`heartbeat lost` and never alone, where the process holds a tenth of the objects.

So a run first collects and then freezes (`gc.freeze`) what exists: later collections walk only what the run
itself allocates. The run keeps what it records (trajectories, plans, the bus log) to the end, so it freezes
again every `REFREEZE_S`: in a 30 min soak without that, the longest pause grew to 0.11 s and the emulators'
longest gap to 0.14 s. `stop()` gives the frozen objects back to the collector.
"""

from __future__ import annotations

import gc
import time

REFREEZE_S = 30.0  # s between two freezes during a run


class HarnessGc:
    """While started: the world before the run frozen, and every collection's wall time measured."""

    def __init__(self) -> None:
        self.collections = 0
        self.longest_s = 0.0
        self.longest_full_s = 0.0
        self.frozen = 0  # objects in the permanent generation after the last freeze
        self._frozen_at = 0.0  # time.monotonic() of the last freeze
        self._began = 0.0

    def start(self) -> None:
        if self._on_gc not in gc.callbacks:
            self.refreeze()
            gc.callbacks.append(self._on_gc)

    def tick(self) -> None:
        """Call from the run's own loop: refreezes every REFREEZE_S."""
        if self._on_gc in gc.callbacks and time.monotonic() - self._frozen_at >= REFREEZE_S:
            self.refreeze()

    def refreeze(self) -> None:
        """Collect what was made since the last freeze (a small heap: a short pause) and freeze the rest."""
        gc.collect()
        gc.freeze()
        self.frozen = gc.get_freeze_count()
        self._frozen_at = time.monotonic()

    def stop(self) -> None:
        if self._on_gc in gc.callbacks:
            gc.callbacks.remove(self._on_gc)
            gc.unfreeze()

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._began = time.perf_counter()
            return
        took = time.perf_counter() - self._began
        self.collections += 1
        self.longest_s = max(self.longest_s, took)
        if info.get("generation") == 2:
            self.longest_full_s = max(self.longest_full_s, took)
