"""The planner's fast paths give the numbers of the plain computations they replace, to the last bit."""

import numpy as np
from filterpy.common import Q_discrete_white_noise
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from fleet.assignment import segments_cross, uncross
from fleet.fusion import FusionConfig, _measurements
from fleet.target_map import TargetMap, TargetMapConfig
from fleet.visibility import ScanProfiles
from msgs.messages import TargetEstimate, TargetStatus


def reference_uncross(robots, points, assignment, tol=1e-9):
    """uncross as a pass over all pairs per swap (the definition the incremental tables follow)."""
    out = assignment.copy()
    who = np.flatnonzero(out >= 0)
    i, j = np.triu_indices(len(who), k=1)
    i, j = who[i], who[j]
    for _ in range(len(who) * len(who) + 1):
        a0, a1, b0, b1 = robots[i], points[out[i]], robots[j], points[out[j]]
        crossing = segments_cross(a0, a1, b0, b1)
        if not crossing.any():
            break
        change = 2.0 * ((points[out[i]] - points[out[j]]) * (robots[i] - robots[j])).sum(axis=1)
        k, fewest = None, int(crossing.sum())
        for c in np.flatnonzero(np.abs(change) <= tol):
            trial = out.copy()
            trial[i[c]], trial[j[c]] = trial[j[c]], trial[i[c]]
            n = int(segments_cross(robots[i], points[trial[i]], robots[j], points[trial[j]]).sum())
            if n < fewest:
                k, fewest = int(c), n
        if k is None:
            gain = (np.linalg.norm(a1 - a0, axis=1) + np.linalg.norm(b1 - b0, axis=1)
                    - np.linalg.norm(b1 - a0, axis=1) - np.linalg.norm(a1 - b0, axis=1))
            gain = np.where(crossing, gain, -np.inf)
            k = int(np.argmax(gain))
            if gain[k] < -tol:
                break
        out[i[k]], out[j[k]] = out[j[k]], out[i[k]]
    return out


lattice = st.integers(-2, 2).map(float)  # ties, collinear paths and free swaps galore
anywhere = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([lattice, anywhere]).flatmap(
    lambda c: st.tuples(st.lists(st.tuples(c, c), min_size=1, max_size=12),
                        st.lists(st.tuples(c, c), min_size=1, max_size=12))),
       st.randoms(use_true_random=False))
def test_uncross_makes_the_swaps_of_a_pass_over_all_pairs(data, rnd):
    robots, points = (np.array(d, dtype=float) for d in data)
    start = np.full(len(robots), -1)
    taken = rnd.sample(range(len(points)), min(len(robots), len(points)))
    start[rnd.sample(range(len(robots)), len(taken))] = taken
    assert np.array_equal(uncross(robots, points, start), reference_uncross(robots, points, start))


def test_robot_bodies_are_cleared_from_the_map_as_a_query_of_every_point_would():
    rng = np.random.default_rng(0)
    robots = rng.uniform(-4.0, 4.0, (30, 2))
    points = np.concatenate([rng.uniform(-6.0, 6.0, (2000, 2)), robots[rng.integers(0, 30, 1000)]
                             + rng.normal(0.0, 0.3, (1000, 2))])
    tmap = TargetMap(TargetMapConfig())
    tmap.add(0.0, points, robots, 0.2, np.zeros(2), 0.3)
    frame = tmap._frames[-1]
    d_target = np.hypot(*points.T)
    expected = points[(d_target > 0.3 + 0.15) & (d_target < tmap._keep_radius)]
    d_robot, _ = cKDTree(robots).query(expected, distance_upper_bound=0.2 + 0.15)
    expected = expected[~np.isfinite(d_robot)]
    assert 0 < len(frame.x) < len(points)
    assert np.array_equal(np.stack([frame.x, frame.y], axis=1), expected)


def test_whether_a_place_was_seen_free_does_not_depend_on_the_places_asked_with_it():
    rng = np.random.default_rng(1)
    origins = rng.uniform(-5.0, 5.0, (40, 2))
    scans = [o + rng.uniform(0.5, 4.0, (120, 1)) * rng.normal(size=(120, 2)) for o in origins]
    profiles = ScanProfiles.from_scans(origins, scans)
    xy = rng.uniform(-8.0, 8.0, (3000, 2))
    together = profiles.seen_free(xy)
    assert together.any() and not together.all()
    assert all(profiles.seen_free(xy[k:k + 1])[0] == together[k] for k in range(0, 3000, 7))


def test_estimates_carried_to_now_together_are_carried_as_one_at_a_time():
    rng = np.random.default_rng(2)
    now, cfg = 5.0, FusionConfig()
    estimates = []
    for _ in range(25):
        cov = rng.normal(size=(4, 4))
        cov = 0.01 * cov @ cov.T + 0.01 * np.eye(4)
        estimates.append(TargetEstimate(now - float(rng.choice([0.0, 0.04, 0.13])), *rng.normal(size=4), cov,
                                        TargetStatus.TRACKING))
    z, R = _measurements(estimates, now, cfg)
    for e, zk, Rk in zip(estimates, z, R, strict=True):
        dt = now - e.stamp
        F = np.eye(4)
        F[0, 2] = F[1, 3] = dt
        Q = Q_discrete_white_noise(2, dt, cfg.accel_std ** 2, block_size=2, order_by_dim=False) if dt else 0.0
        cov = 0.5 * (e.covariance + e.covariance.T)
        assert np.array_equal(zk, F @ np.array([e.x, e.y, e.vx, e.vy]))
        assert np.array_equal(Rk, F @ cov @ F.T + Q)
