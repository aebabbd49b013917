"""Ray casting against analytic answers, for the numpy reference and the fast kernel alike."""

import math

import numpy as np
import pytest

from sim_hil.world.raycast import cast_rays, scan_batch

MM = 1e-3


def kernel_rays(origin, angles, segments, circles, range_max=10.0):
    """The fast kernel, one sensor at `origin` heading 0, beams at `angles` (evenly spaced)."""
    angles = np.asarray(angles, dtype=np.float64)
    inc = angles[1] - angles[0] if len(angles) > 1 else 1.0
    segs = np.asarray(segments, dtype=np.float64).reshape(1, -1, 4)
    circ = np.asarray(circles, dtype=np.float64).reshape(1, -1, 3)
    pose = np.array([[[origin[0], origin[1], 0.0]]])
    out = scan_batch(
        pose,
        segs,
        np.array([segs.shape[1]]),
        circ,
        np.array([circ.shape[1]]),
        np.full((1, circ.shape[1]), -1),
        angles[0],
        inc,
        len(angles),
        range_max,
    )
    return out[0, 0].astype(np.float64)


def both(origin, angles, segments, circles, range_max=10.0):
    segs = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    circ = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    ref = cast_rays(np.tile(origin, (len(angles), 1)), np.asarray(angles), segs, circ, range_max)
    return ref, kernel_rays(origin, angles, segs, circ, range_max)


@pytest.mark.parametrize("which", [0, 1])
def test_wall_at_known_distance_reads_d_over_cos(which):
    angles = np.linspace(-1.2, 1.2, 97)
    ranges = both((0.0, 0.0), angles, [(3.0, -20.0, 3.0, 20.0)], [])[which]
    np.testing.assert_allclose(ranges, 3.0 / np.cos(angles), atol=MM)


@pytest.mark.parametrize("which", [0, 1])
def test_wall_behind_or_beyond_range_gives_no_return(which):
    angles = np.linspace(-1.0, 1.0, 11)
    behind = both((0.0, 0.0), angles, [(-3.0, -5.0, -3.0, 5.0)], [])[which]
    far = both((0.0, 0.0), angles, [(12.0, -50.0, 12.0, 50.0)], [], range_max=10.0)[which]
    assert np.all(np.isinf(behind)) and np.all(np.isinf(far))


@pytest.mark.parametrize("which", [0, 1])
def test_circle_tangent_beam_grazes_at_sqrt_d2_minus_r2(which):
    d, r = 5.0, 1.0
    tangent = math.asin(r / d)
    inside, outside = tangent - 1e-9, tangent + 1e-6
    ranges = both((0.0, 0.0), [inside, outside], [], [(d, 0.0, r)])[which]
    assert ranges[0] == pytest.approx(math.sqrt(d * d - r * r), abs=MM)
    assert math.isinf(ranges[1])


@pytest.mark.parametrize("which", [0, 1])
def test_circle_head_on_reads_d_minus_r(which):
    ranges = both((1.0, 2.0), [0.0, 0.01], [], [(5.0, 2.0, 0.5)])[which]
    assert ranges[0] == pytest.approx(3.5, abs=MM)
    # 0.01 rad off the axis the ray enters the circle a little later: d cos a - sqrt(r^2 - d^2 sin^2 a).
    expected = 4.0 * math.cos(0.01) - math.sqrt(0.25 - (4.0 * math.sin(0.01)) ** 2)
    assert ranges[1] == pytest.approx(expected, abs=MM)


@pytest.mark.parametrize("which", [0, 1])
def test_beam_through_a_gap_reaches_the_back_wall(which):
    # A wall at x = 4 with a 1 m gap around y = 0, and a back wall at x = 8.
    segments = [(4.0, -5.0, 4.0, -0.5), (4.0, 0.5, 4.0, 5.0), (8.0, -20.0, 8.0, 20.0)]
    angles = np.linspace(-0.5, 0.5, 201)
    ranges = both((0.0, 0.0), angles, segments, [])[which]
    edge = math.atan2(0.5, 4.0)
    through = np.abs(angles) < edge - 1e-3
    blocked = np.abs(angles) > edge + 1e-3
    np.testing.assert_allclose(ranges[through], 8.0 / np.cos(angles[through]), atol=MM)
    np.testing.assert_allclose(ranges[blocked], 4.0 / np.cos(angles[blocked]), atol=MM)
    assert through.sum() > 20 and blocked.sum() > 20


def test_full_circle_kernel_wraps_the_seam_behind_the_sensor():
    # A wall right behind the sensor straddles the +-pi seam of a 360-beam scan.
    beams = 360
    inc = 2 * math.pi / beams
    angles = -math.pi + inc * np.arange(beams)
    ranges = kernel_rays((0.0, 0.0), angles, [(-2.0, -1.0, -2.0, 1.0)], [])
    behind = np.abs(np.abs(angles) - math.pi) < math.atan2(1.0, 2.0) - 1e-3
    np.testing.assert_allclose(ranges[behind], 2.0 / np.abs(np.cos(angles[behind])), atol=MM)
    assert np.all(np.isinf(ranges[np.abs(angles) < 1.5]))


def test_kernel_matches_reference_on_random_scenes():
    rng = np.random.default_rng(7)
    beams = 360
    inc = 2 * math.pi / beams
    for _ in range(20):
        segs = rng.uniform(-6, 6, (15, 4))
        circ = np.column_stack([rng.uniform(-6, 6, (8, 2)), rng.uniform(0.1, 0.8, 8)])
        x, y, th = rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)
        angles = th - math.pi + inc * np.arange(beams)
        keep = np.linalg.norm(circ[:, :2] - (x, y), axis=1) > circ[:, 2]
        ref = cast_rays(np.tile((x, y), (beams, 1)), angles, segs, circ[keep], 8.0)
        fast = scan_batch(
            np.array([[[x, y, th]]]),
            segs[None],
            np.array([15]),
            circ[None],
            np.array([8]),
            np.full((1, 8), -1),
            -math.pi,
            inc,
            beams,
            8.0,
        )[0, 0]
        np.testing.assert_array_equal(np.isinf(ref), np.isinf(fast))
        np.testing.assert_allclose(fast[np.isfinite(fast)], ref[np.isfinite(ref)], atol=1e-5)


def test_a_lidar_ignores_its_own_body_but_sees_another_robot():
    circ = np.array([[[0.0, 0.0, 0.2], [3.0, 0.0, 0.2]]])
    owner = np.array([[0, 1]])
    poses = np.array([[[0.0, 0.0, 0.0], [3.0, 0.0, math.pi]]])
    out = scan_batch(
        poses,
        np.zeros((1, 0, 4)),
        np.array([0]),
        circ,
        np.array([2]),
        owner,
        -math.pi,
        2 * math.pi / 360,
        360,
        10.0,
    )
    assert out[0, 0, 180] == pytest.approx(2.8, abs=MM)  # beam 180 points along +x
    assert out[0, 1, 180] == pytest.approx(2.8, abs=MM)
    assert np.isinf(out[0, 0, 0])  # nothing behind robot 0: it does not see itself
