"""Which places a robot's scan saw to be free: a missing return opens no window through a wall."""

import math

import numpy as np

from fleet.visibility import ScanProfiles


def wall_scan(distance: float, spacing_deg: float, dropped: int | None = None) -> np.ndarray:
    """A robot at the origin facing a straight wall at x = distance, one return every `spacing_deg` degrees
    across +-60 degrees (a report's decimated scan), the return `dropped` missing."""
    angles = np.radians(np.arange(-60.0, 60.0 + 1e-9, spacing_deg))
    keep = np.ones(len(angles), dtype=bool)
    if dropped is not None:
        keep[dropped] = False
    r = distance / np.cos(angles[keep])
    return np.stack([r * np.cos(angles[keep]), r * np.sin(angles[keep])], axis=-1)


def behind(distance: float, angle_deg: float, beyond: float = 1.0) -> np.ndarray:
    a = math.radians(angle_deg)
    r = (distance + beyond) / math.cos(a)
    return np.array([[r * math.cos(a), r * math.sin(a)]])


def test_space_before_a_wall_is_seen_and_space_behind_it_is_not():
    prof = ScanProfiles.from_scans(np.zeros((1, 2)), [wall_scan(2.0, 4.0)])
    assert prof.seen_free(np.array([[1.5, 0.0], [1.0, 0.5]])).all()
    assert not prof.seen_free(behind(2.0, 0.0)).any()


def test_one_dropped_return_in_a_decimated_scan_opens_no_window_through_the_wall():
    # Returns every 4 degrees into 2-degree bins: every other bin is empty. With the dropped return at 0
    # degrees, the bins from -3 to +3 degrees hold nothing; their reach must still come from the returns
    # at +-4 degrees.
    scan = wall_scan(2.0, 4.0, dropped=15)
    prof = ScanProfiles.from_scans(np.zeros((1, 2)), [scan])
    for angle in (-2.0, -1.0, 0.0, 1.0, 2.0):
        assert not prof.seen_free(behind(2.0, angle)).any(), angle


def test_a_direction_with_no_return_at_all_is_open_space():
    prof = ScanProfiles.from_scans(np.zeros((1, 2)), [wall_scan(2.0, 4.0)])
    assert prof.seen_free(np.array([[-5.0, 0.0]])).all()  # behind the robot: the scan has no return there
