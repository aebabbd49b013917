"""Heading correction from the lidar: the match finds the rotation the odometry got wrong, in a room and in a
corridor, and refuses a scan that does not fit."""

import math

import numpy as np
import pytest

from onboard.scan_match import ScanMatchConfig, ScanMatcher


def scan_of(segments, pose, beams=360, max_range=10.0):
    """Odom-frame returns, in beam order, of a lidar at `pose` (x, y, theta) among wall `segments` (S, 4)."""
    x, y, th = pose
    a = th + np.arange(beams) * 2.0 * math.pi / beams
    d = np.stack([np.cos(a), np.sin(a)], axis=-1)
    best = np.full(beams, np.inf)
    for x0, y0, x1, y1 in segments:
        e = np.array([x1 - x0, y1 - y0])
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((x0 - x) * (-e[1]) - (y0 - y) * (-e[0])) / den
            u = (d[:, 0] * (y0 - y) - d[:, 1] * (x0 - x)) / den
        hit = (t > 0) & (u >= 0) & (u <= 1)
        best = np.where(hit & (t < best), t, best)
    ok = best <= max_range
    return np.stack([x + best[ok] * d[ok, 0], y + best[ok] * d[ok, 1]], axis=-1)


ROOM = np.array([[-4, -3, 6, -3], [6, -3, 6, 3], [6, 3, -4, 3], [-4, 3, -4, -3], [1, 1, 2, 1.5]], dtype=float)
CORRIDOR = np.array([[-10, -0.8, 10, -0.8], [-10, 0.8, 10, 0.8]], dtype=float)


def seen_with_heading_error(segments, true_pose, error):
    """The scan at `true_pose` as odometry that believes the heading is off by `error` puts it in odom."""
    x, y, th = true_pose
    pts = scan_of(segments, true_pose) - [x, y]
    c, s = math.cos(error), math.sin(error)
    return pts @ np.array([[c, s], [-s, c]]) + [x, y], np.array([x, y, th + error])


@pytest.mark.parametrize("segments", [ROOM, CORRIDOR], ids=["room", "corridor"])
@pytest.mark.parametrize("error_deg", [-2.0, 0.7, 2.5])
def test_the_match_turns_the_heading_back_by_the_odometry_error(segments, error_deg):
    m = ScanMatcher(ScanMatchConfig())
    assert m.correct(scan_of(segments, (0.0, 0.0, 0.0)), np.zeros(3)) is None  # the first scan: keyframe
    # 0.5 m on along x (in the corridor, a shift no wall pins down), the heading believed off by error_deg
    points, believed = seen_with_heading_error(segments, (0.5, 0.1, 0.3), math.radians(error_deg))
    match = m.correct(points, believed)
    assert match is not None
    assert math.degrees(match.rotation) == pytest.approx(-error_deg, abs=0.05)


def test_a_scan_that_fits_nothing_leaves_the_odometry_alone():
    m = ScanMatcher(ScanMatchConfig())
    m.correct(scan_of(ROOM, (0.0, 0.0, 0.0)), np.zeros(3))
    rng = np.random.default_rng(0)
    clutter = rng.uniform(-4.0, 4.0, (300, 2))  # a scan of something else entirely
    assert m.correct(clutter, np.zeros(3)) is None
    assert m.rejected == 1


def test_people_who_moved_since_the_keyframe_do_not_pull_on_the_heading():
    rng = np.random.default_rng(1)
    people = rng.uniform(-2.5, 2.5, (8, 2))
    m = ScanMatcher(ScanMatchConfig())

    def with_people(walls_scan, at):
        rings = [p + 0.25 * np.stack([np.cos(a), np.sin(a)], -1) for p in at
                 for a in [np.linspace(0, 2 * math.pi, 12, endpoint=False)]]
        return np.concatenate([walls_scan] + rings)

    m.correct(with_people(scan_of(ROOM, (0.0, 0.0, 0.0)), people), np.zeros(3))
    points, believed = seen_with_heading_error(ROOM, (0.4, 0.0, 0.0), math.radians(1.5))
    match = m.correct(with_people(points, people + rng.normal(0.0, 0.15, people.shape)), believed)
    assert match is not None
    assert math.degrees(match.rotation) == pytest.approx(-1.5, abs=0.15)


def test_returns_that_are_not_numbers_are_left_out_of_the_match():
    m = ScanMatcher(ScanMatchConfig())
    m.correct(scan_of(ROOM, (0.0, 0.0, 0.0)), np.zeros(3))
    points, believed = seen_with_heading_error(ROOM, (0.3, 0.0, 0.0), math.radians(1.0))
    points[::7] = np.nan
    points[3] = np.inf
    match = m.correct(points, believed)
    assert match is not None and math.isfinite(match.rotation)
    assert math.degrees(match.rotation) == pytest.approx(-1.0, abs=0.05)


def test_what_one_match_leaves_of_a_large_heading_error_the_next_scans_take_up():
    # the odometry is turned by every accepted match, so the next scan starts from the corrected heading
    m = ScanMatcher(ScanMatchConfig(iterations=1))
    m.correct(scan_of(ROOM, (0.0, 0.0, 0.0)), np.zeros(3))
    error = math.radians(2.0)
    for x in (0.3, 0.35, 0.4, 0.45):
        points, believed = seen_with_heading_error(ROOM, (x, 0.0, 0.0), error)
        match = m.correct(points, believed)
        assert match is not None
        error += match.rotation
    assert abs(math.degrees(error)) < 0.01


def test_a_scan_that_becomes_the_keyframe_is_matched_with_the_keyframe_iterations():
    # its match's error is handed on to every later match, so it gets the longer fit
    few = ScanMatchConfig(iterations=1, keyframe_iterations=4)
    for x, like in ((0.5, ScanMatchConfig(iterations=1)), (2.2, ScanMatchConfig(iterations=4))):
        fast, ref = ScanMatcher(few), ScanMatcher(like)
        for m in (fast, ref):
            m.correct(scan_of(ROOM, (0.0, 0.0, 0.0)), np.zeros(3))
        points, believed = seen_with_heading_error(ROOM, (x, 0.0, 0.0), math.radians(1.5))
        assert fast.correct(points, believed).rotation == ref.correct(points, believed).rotation
