"""Assemble lidar samples into one LaserScan per revolution on a fixed angle grid. Pure: the caller passes
`now`.

Both supported lidar families turn clockwise seen from above and report angles in degrees clockwise from their
zero mark (Slamtec protocol spec, LDROBOT LD06/LD19 manuals); the drivers convert to REP-103
(counter-clockwise
radians) before calling `push`.
"""

from __future__ import annotations

import math

import numpy as np

from msgs.messages import LaserScan

TWO_PI = 2.0 * math.pi


class RevolutionAssembler:
    """Bins samples into `beams` cells starting at -pi; a bin keeps its nearest return; empty bins are inf."""

    def __init__(self, beams: int, range_min: float, range_max: float, frame_id: str = "laser"):
        self.beams = beams
        self.range_min = range_min
        self.range_max = range_max
        self.frame_id = frame_id
        self.increment = TWO_PI / beams
        self._ranges = np.full(beams, np.inf, dtype=np.float32)
        self._stamp: float | None = None
        self._last_scan_time = 0.1
        self._count = 0

    def push(self, angle: float, distance: float, start: bool, now: float) -> LaserScan | None:
        """Add one sample (angle CCW rad, distance m; inf/0 invalid). `start` marks a revolution's first
        sample.

        Returns the finished previous revolution when `start` closes it, else None. The first, partial
        revolution after (re)connecting is dropped: a scan is only ever a full turn.
        """
        scan = None
        if start:
            if self._stamp is not None and self._count > 0:
                scan_time = now - self._stamp
                if 0.0 < scan_time < 1.0:
                    self._last_scan_time = scan_time
                scan = LaserScan(
                    stamp=self._stamp,
                    angle_min=-math.pi,
                    angle_increment=self.increment,
                    range_min=self.range_min,
                    range_max=self.range_max,
                    ranges=self._ranges,
                    time_increment=self._last_scan_time / self.beams,
                    scan_time=self._last_scan_time,
                    frame_id=self.frame_id,
                )
            self._ranges = np.full(self.beams, np.inf, dtype=np.float32)
            self._stamp = now
            self._count = 0
        if self._stamp is None:
            return scan
        self._count += 1
        if not (self.range_min <= distance <= self.range_max):
            return scan
        i = int(round(((angle + math.pi) % TWO_PI) / self.increment)) % self.beams
        if distance < self._ranges[i]:
            self._ranges[i] = distance
        return scan

    def reset(self) -> None:
        """Forget the revolution in progress (after a loss of sync or of the device)."""
        self._stamp = None
        self._count = 0
        self._ranges = np.full(self.beams, np.inf, dtype=np.float32)
