import math

import numpy as np
import pytest

from msgs.geometry import Pose2D
from msgs.messages import TargetStatus
from onboard.clusters import Cluster
from onboard.target_tracker import TargetTracker, TrackerConfig, circle_center

CFG = TrackerConfig()
SENSOR = np.zeros(2)


def arc(centre, radius=0.25, n=12, noise=0.0, rng=None):
    """The half of a circle facing the sensor at the origin, as lidar returns."""
    c = np.asarray(centre, dtype=np.float64)
    facing = math.atan2(-c[1], -c[0])
    a = facing + np.linspace(-1.3, 1.3, n)
    pts = c + radius * np.stack([np.cos(a), np.sin(a)], axis=-1)
    if noise:
        pts += rng.normal(0, noise, pts.shape)
    return Cluster(pts, pts.mean(axis=0), float(np.linalg.norm(pts[-1] - pts[0])), 0, n - 1)


def test_circle_fit_finds_the_centre_behind_the_visible_arc():
    c = circle_center(arc([3.0, 1.0]).points, 0.25, SENSOR)
    np.testing.assert_allclose(c, [3.0, 1.0], atol=1e-6)


def test_track_converges_on_a_walking_target_and_learns_its_velocity():
    rng = np.random.default_rng(0)
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.3, 0.2]))
    est = None
    for k in range(60):
        t = 0.1 * k
        pos = np.array([2.0 + 0.4 * t, 0.0])
        est = trk.step([arc(pos, noise=0.01, rng=rng), arc([1.0, -2.0])], SENSOR, t)
    assert est.status is TargetStatus.TRACKING
    assert np.hypot(est.x - pos[0], est.y - pos[1]) < 0.03
    assert est.vx == pytest.approx(0.4, abs=0.05) and abs(est.vy) < 0.05


def test_coasting_reports_occluded_with_growing_covariance_then_lost():
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.0, 0.0]))
    for k in range(20):
        trk.step([arc([2.0 + 0.03 * k, 0.0])], SENSOR, 0.1 * k)
    traces = []
    for k in range(20, 20 + int(CFG.lost_timeout / 0.1) + 3):
        est = trk.step([], SENSOR, 0.1 * k)
        traces.append(np.trace(est.covariance[:2, :2]))
        unseen = 0.1 * k - 1.9
        if abs(unseen - CFG.lost_timeout) > 0.05:  # away from the boundary's float rounding
            assert est.status is (TargetStatus.OCCLUDED if unseen < CFG.lost_timeout else TargetStatus.LOST)
    assert np.all(np.diff(traces) > 0)
    assert est.x > 2.57 + 0.2  # it kept moving along its last velocity


def test_a_pedestrian_far_from_the_prediction_is_not_taken_for_the_target():
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.0, 0.0]))
    for k in range(10):
        trk.step([arc([2.0, 0.0])], SENSOR, 0.1 * k)
    est = trk.step([arc([2.0, 1.5])], SENSOR, 1.0)
    assert est.status is TargetStatus.OCCLUDED and abs(est.y) < 0.05


def test_a_pedestrian_seen_beside_the_target_keeps_its_identity_while_the_target_is_hidden():
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    for k in range(10):  # both in view: the pedestrian 0.75 m away is known not to be the target
        trk.step([arc([3.0, 0.0]), arc([3.0, 0.75])], SENSOR, 0.1 * k)
    for k in range(10, 25):  # the target is hidden for 1.5 s; its gate grows past the pedestrian
        est = trk.step([arc([3.0, 0.75])], SENSOR, 0.1 * k)
        assert est.status is TargetStatus.OCCLUDED and abs(est.y) < 0.05
    # and comes back: re-acquired once it has shown the target's shape and moved as the target did
    k, est = _first_tracking(trk, [arc([3.05, 0.1]), arc([3.0, 0.75])], 2.5)
    assert k in SETTLING and np.hypot(est.x - 3.05, est.y - 0.1) < 0.05


def test_a_body_cut_in_two_clusters_by_a_dropped_return_is_one_candidate():
    whole = arc([2.0, 1.0], n=14)
    halves = [
        Cluster(p, p.mean(axis=0), float(np.linalg.norm(p[-1] - p[0])), 0, len(p) - 1)
        for p in (whole.points[:7], whole.points[8:])
    ]
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.0, 1.0]))
    cands = trk.candidates(halves, SENSOR)
    assert cands.shape == (1, 2)
    np.testing.assert_allclose(cands[0], [2.0, 1.0], atol=0.01)


def test_an_object_of_another_size_is_not_the_target():
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.0, 0.0]))
    est = trk.step([arc([2.0, 0.0], radius=0.4, n=20)], SENSOR, 0.0)
    assert est is None  # nothing target-sized near the hint: no track starts


def test_fleet_estimate_corrects_the_track_and_reseeds_a_lost_one():
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.0, 0.0]))
    trk.step([arc([2.0, 0.0])], SENSOR, 0.0)
    trk.step([], SENSOR, 1.0)
    before = trk.kf.P[0, 0]
    assert trk.update_external(np.array([2.05, 0.0]), np.eye(2) * 0.01, 1.0)
    assert trk.kf.P[0, 0] < before
    assert not trk.update_external(np.array([9.0, 9.0]), np.eye(2) * 0.01, 1.0)  # outside the gate
    trk.step([], SENSOR, 10.0)
    assert trk.status(10.0) is TargetStatus.LOST
    trk.update_external(np.array([5.0, 0.0]), np.eye(2) * 0.01, 10.0)
    est = trk.step([arc([5.1, 0.0])], SENSOR, 10.1)
    assert est.status is TargetStatus.TRACKING and abs(est.x - 5.1) < 0.05


def test_a_fleet_estimate_stamped_after_the_scan_leaves_a_seen_target_tracking():
    trk = TargetTracker(CFG)
    trk.designate(np.array([2.0, 0.0]))
    trk.step([arc([2.0, 0.0])], SENSOR, 0.0)
    trk.step([arc([2.0, 0.0])], SENSOR, 0.1)
    # the plan's estimate, made 60 ms after the scan's first beam, reaches the robot before the next scan
    assert trk.update_external(np.array([2.0, 0.0]), np.eye(2) * 0.01, 0.16)
    assert trk.status(0.17) is TargetStatus.TRACKING
    assert trk.estimate(0.17).status is TargetStatus.TRACKING
    trk.step([], SENSOR, 0.2)  # the next scan misses it
    assert trk.status(0.2) is TargetStatus.OCCLUDED


# --- in the simulated world ------------------------------------------------------------------------------


def _episode(sim, name, seed, seconds):
    from sim_hil.scenarios import load_scenario
    from sim_hil.world import World

    core_for, scan_points_fleet = sim
    world = World(load_scenario(name), seed=seed, n_robots=1)
    core = core_for(world, target_hint=tuple(float(x) for x in world.target_pose[:2]))
    err, visible = [], []
    for _ in range(int(round(seconds / world.dt))):
        out = core.step(world.scan(0), world.wheel_state(0), None, None, world.time)
        truth = Pose2D(*world.robot_poses[0]).inverse().apply(world.target_pose[:2])[0]
        est = out.report.target
        if est is None:
            err.append(math.inf)
        else:  # both in the robot's own frame: tracker error, not odometry drift
            mine = out.report.pose.inverse().apply(np.array([est.x, est.y]))[0]
            err.append(float(np.hypot(*(mine - truth))))
        hits = np.hypot(*(scan_points_fleet(world) - world.target_pose[:2]).T) < world.target_radius + 0.05
        visible.append(int(hits.sum()) >= 3)
        world.step(np.array([[out.v, out.w]]))
    return np.array(err), np.array(visible)


def _judge(err, visible, dt=0.1):
    """(re-acquired after every occlusion of <= 2 s and kept identity, list of occlusion lengths in s)."""
    ok = True
    lengths = []
    k = 0
    while k < len(visible):
        if visible[k]:
            k += 1
            continue
        start = k
        while k < len(visible) and not visible[k]:
            k += 1
        if start == 0 or k == len(visible):
            continue
        length = (k - start) * dt
        lengths.append(length)
        if length <= 2.0:
            after = err[k : k + int(1.0 / dt)]
            ok &= bool(np.any(after < 0.5))
    ok &= bool(err[-1] < 0.5)  # identity: at the end it still follows the target, not someone else
    return ok, lengths


@pytest.mark.slow
@pytest.mark.parametrize("name", ["crossing", "crowd"])
def test_track_rmse_while_visible(sim, name):
    errs = []
    for seed in range(5):
        err, visible = _episode(sim, name, seed, 15.0)
        errs.append(err[visible & np.isfinite(err)])
    rmse = float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))
    print(f"{name}: RMSE while visible {rmse:.3f} m over 5 x 15 s")
    assert rmse <= 0.10


@pytest.mark.long
def test_reacquires_after_occlusion_and_keeps_identity_in_95_percent_of_50_episodes(sim):
    results, occlusions, occluded = [], [], []
    for seed in range(50):
        name = "crossing" if seed % 2 else "crowd"
        ok, lengths = _judge(*_episode(sim, name, 100 + seed, 15.0))
        results.append(ok)
        occlusions += lengths
        if lengths:
            occluded.append(ok)
    rate = float(np.mean(results))
    print(
        f"success {rate:.2%} ({sum(occluded)} of {len(occluded)} episodes with occlusions), "
        f"{len(occlusions)} occlusions, longest {max(occlusions, default=0):.1f} s"
    )
    assert len(occluded) >= 10, "the episodes must contain occlusions to test anything"
    assert rate >= 0.95


# A body first seen in a coasting track's gate is taken from the scan its velocity estimate has settled
# (settled_speed_std: the fifth at 10 Hz), not on its first two, whose velocity is still unknown.
SETTLING = range(2, 6)


def _first_tracking(trk, clusters, t0, allies=None, scans=10):
    """Step the same clusters from t0 at 10 Hz: (index of the first scan that reports TRACKING or None, the
    estimate then or at the end)."""
    for k in range(scans):
        est = trk.step(clusters, SENSOR, t0 + 0.1 * k, allies)
        if est.status is TargetStatus.TRACKING:
            return k, est
    return None, est


def _coasting_track(seconds):
    """A track on a target standing at (3, 0), then hidden for `seconds` (no returns)."""
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    for k in range(10):
        trk.step([arc([3.0, 0.0])], SENSOR, 0.1 * k)
    steps = int(round(seconds / 0.1))
    for k in range(10, 10 + steps):
        trk.step([], SENSOR, 0.1 * k)
    return trk, 0.1 * (10 + steps)


def test_a_robot_sized_body_near_a_coasting_track_is_not_taken():
    # a robot of the formation (radius 0.2 m) comes into view 0.4 m from the hidden target's prediction, seen
    # with 5 returns only: too few for the radius check a visible track makes, but a coasting track makes it
    trk, t = _coasting_track(2.0)
    for k in range(20):
        est = trk.step([arc([3.1, 0.4], radius=0.2, n=5)], SENSOR, t + 0.1 * k)
        assert est.status is not TargetStatus.TRACKING
        assert np.hypot(est.x - 3.0, est.y) < 0.05


def test_the_target_coming_out_near_the_prediction_is_taken_back():
    trk, t = _coasting_track(4.0)  # LOST by now, still coasting
    assert trk.status(t) is TargetStatus.LOST
    k, est = _first_tracking(trk, [arc([3.3, 0.3])], t)  # appears 0.42 m off the prediction
    assert k in SETTLING and np.hypot(est.x - 3.3, est.y - 0.3) < 0.05


def test_a_robot_of_the_fleet_where_the_hidden_target_should_be_is_not_taken():
    # the SIL's occlusion test: a robot of the formation, searching, drove onto the lost target's prediction
    # and a coasting track took it (its arc passes the strict shape check in 5-24 % of scans); here its arc
    # has the target's very shape, so only the plan's robot_positions tell it apart
    ally = np.array([3.3, 0.3])
    for allies, taken in ((None, True), (np.array([[0.0, 0.0], [3.25, 0.35]]), False)):
        trk, t = _coasting_track(4.0)
        for k in range(5):
            est = trk.step([arc(ally)], SENSOR, t + 0.1 * k, allies)
        assert bool(est.status is TargetStatus.TRACKING and np.hypot(*(est.position - ally)) < 0.05) is taken
    k, est = _first_tracking(trk, [arc(ally), arc([2.9, -0.3])], t + 0.5, allies)  # the target comes out
    assert k in SETTLING and np.hypot(est.x - 2.9, est.y + 0.3) < 0.05


def test_a_designation_never_takes_a_robot_of_the_fleet():
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    est = trk.step([arc([3.1, 0.1]), arc([3.0, -0.6])], SENSOR, 0.0, np.array([[3.1, 0.15]]))
    assert est is not None and np.hypot(est.x - 3.0, est.y + 0.6) < 0.05


def test_a_body_coming_out_in_the_gate_but_moving_unlike_the_target_is_not_taken():
    # the hidden target stood still; a pedestrian of its shape appears 0.4 m off the prediction and crosses
    # the gate at 0.8 m/s: as the fast fleet's crowd showed, pedestrians walk through a hidden target's gate
    trk, t = _coasting_track(2.0)
    for k in range(9):
        est = trk.step([arc([3.0, -0.4 + 0.08 * k])], SENSOR, t + 0.1 * k)
        assert est.status is not TargetStatus.TRACKING and abs(est.y) < 0.05


def test_a_lost_track_leaves_a_body_seen_beside_the_target_to_its_own_track():
    # a pedestrian walks past the standing target at 0.4 m/s, seen beside it; the target goes out of view,
    # then the pedestrian; when the target's track is LOST the pedestrian comes back, turned round, nearer
    # the target's prediction than its own but beside the target's spot (0.56 m, more than two target radii,
    # from it): a known object, it is not taken (the likelihood would take it: the lost track's wide gate
    # costs less than the pedestrian's 1.2 m miss)
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    for k in range(10):
        trk.step([arc([3.0, 0.0]), arc([2.6 + 0.04 * k, 0.75])], SENSOR, 0.1 * k)
    for k in range(10, 20):
        trk.step([arc([2.6 + 0.04 * k, 0.75])], SENSOR, 0.1 * k)
    for k in range(20, 42):
        trk.step([], SENSOR, 0.1 * k)
    assert trk.status(4.1) is TargetStatus.LOST
    for k in range(42, 52):
        est = trk.step([arc([3.1, 0.55])], SENSOR, 0.1 * k)
        assert est.status is not TargetStatus.TRACKING and abs(est.y) < 0.05


def test_a_known_pedestrian_out_of_view_does_not_take_the_target_coming_out_on_its_spot():
    # a pedestrian seen beside the standing target walks towards the target's spot at 0.3 m/s; the target
    # goes out of view, then the pedestrian, 0.45 m from the spot. When the track is LOST the target comes
    # out where it stood, 0.31 m from the pedestrian's prediction, inside its gate: the pedestrian's track
    # would take it, and a known object's body is never the target's (the SIL's occlusion: three robots'
    # out-of-view tracks took the target coming out 0.07-0.16 m from their predictions,
    # docs/decisions/0002-lost-track-own-spot.md). On the target's spot and nearer the target's prediction
    # than its own, the body gets a track of its own instead
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    for k in range(10):
        trk.step([arc([3.0, 0.0]), arc([3.3, 1.2 - 0.03 * k])], SENSOR, 0.1 * k)
    for k in range(10, 26):
        trk.step([arc([3.3, 1.2 - 0.03 * k])], SENSOR, 0.1 * k)
    for k in range(26, 42):
        trk.step([], SENSOR, 0.1 * k)
    assert trk.status(4.1) is TargetStatus.LOST and len(trk.distractors) == 1
    k, est = _first_tracking(trk, [arc([3.0, 0.0])], 4.2)
    assert k in SETTLING and np.hypot(est.x - 3.0, est.y) < 0.05


def test_a_known_pedestrian_out_of_view_does_not_take_the_target_coming_out_far_from_it():
    # a pedestrian 2 m from the standing target comes into view in the target's last scan, is seen for 0.3 s
    # more, then goes out of view too; when the track is LOST the target comes out where it stood, 2 m from
    # the pedestrian's prediction, inside its gate (wide: three scans did not settle its velocity). A known
    # object, the body would be its for good: the fast fleet's crowd lost the target so (seed 256)
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    for k in range(10):
        trk.step([arc([3.0, 0.0])], SENSOR, 0.1 * k)
    trk.step([arc([3.0, 0.0]), arc([3.0, 2.0])], SENSOR, 1.0)
    for k in range(11, 14):
        trk.step([arc([3.0, 2.0])], SENSOR, 0.1 * k)
    for k in range(14, 42):
        trk.step([], SENSOR, 0.1 * k)
    assert trk.status(4.1) is TargetStatus.LOST
    k, est = _first_tracking(trk, [arc([3.0, 0.0])], 4.2)
    assert k in SETTLING and np.hypot(est.x - 3.0, est.y) < 0.05


def test_the_target_coming_out_in_front_of_an_uncertain_prediction_is_taken_back():
    # after 4 s hidden the prediction's std is metres: a body coming out 0.8 m in front of it, on the line of
    # sight, is not a pedestrian covering the target (fast fleet, crowd seed 245)
    trk, t = _coasting_track(4.0)
    k, est = _first_tracking(trk, [arc([2.2, 0.0])], t)
    assert k in SETTLING and np.hypot(est.x - 2.2, est.y) < 0.05


def test_a_body_that_walks_into_a_coasting_gate_from_outside_is_not_taken():
    # first seen while the target was hidden, but 1.5 m off its prediction: it walked in, it did not come out
    trk, t = _coasting_track(1.0)
    for k in range(12):
        est = trk.step([arc([3.0, 1.5 - 0.1 * k])], SENSOR, t + 0.1 * k)
        assert est.status is not TargetStatus.TRACKING and abs(est.y) < 0.05


def test_a_lost_track_redesignated_by_the_fleet_skips_a_known_body_in_view():
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    for k in range(10):  # the pedestrian at (3, 0.7) is seen beside the target
        trk.step([arc([3.0, 0.0]), arc([3.0, 0.7])], SENSOR, 0.1 * k)
    for k in range(10, 45):  # the target hidden until the track is LOST
        trk.step([arc([3.0, 0.7])], SENSOR, 0.1 * k)
    assert trk.status(4.4) is TargetStatus.LOST
    # nearer the pedestrian than the target, and uncertain enough (0.2 m) to reach the target 0.8 m away
    trk.update_external(np.array([3.0, 0.6]), np.eye(2) * 0.04, 4.4)
    est = trk.step([arc([3.0, 0.7]), arc([3.1, -0.2])], SENSOR, 4.5)
    assert est.status is TargetStatus.TRACKING and np.hypot(est.x - 3.1, est.y + 0.2) < 0.05


def test_a_redesignation_on_a_precise_fleet_estimate_takes_no_body_far_from_it():
    """The fleet's estimate (3 cm std) says the target is at (3, 0); the robot does not see it there, only a
    pedestrian 0.7 m away: it waits instead of taking the pedestrian (in the fast fleet's crowd, 59 of 361
    re-designations took someone 0.5-1 m from the estimate, and started most of the fleet's wrong tracks),
    and takes the target once it is seen where the estimate says."""
    trk = TargetTracker(CFG)
    trk.update_external(np.array([3.0, 0.0]), np.eye(2) * 0.03**2, 0.0)
    for k in range(1, 5):
        assert trk.step([arc([3.0, 0.7])], SENSOR, 0.1 * k) is None
    est = trk.step([arc([3.0, 0.7]), arc([3.05, 0.05])], SENSOR, 0.5)
    assert est.status is TargetStatus.TRACKING and np.hypot(est.x - 3.05, est.y - 0.05) < 0.05
    # a predicted estimate (the fleet's OCCLUDED) seeds nothing: no robot measured the target there
    guess = TargetTracker(CFG)
    guess.update_external(np.array([3.0, 0.0]), np.eye(2) * 0.03**2, 0.0, measured=False)
    assert guess.step([arc([3.05, 0.05])], SENSOR, 0.1) is None
    # an operator's hint is rough: it takes the nearest body within designate_radius (1 m)
    rough = TargetTracker(CFG)
    rough.designate(np.array([3.0, 0.0]))
    est = rough.step([arc([3.0, 0.7])], SENSOR, 0.1)
    assert est.status is TargetStatus.TRACKING and np.hypot(est.x - 3.0, est.y - 0.7) < 0.05


def scan_of(circles, increment=0.0174533, noise=0.0, rng=None):
    """One cluster: the returns of the beams (from the sensor at the origin, `increment` rad apart: 1 degree)
    that hit the circles [(x, y, r)], each at the nearest hit, in beam order (the bodies touch: one
    segment)."""
    hits = []
    for a in np.arange(-math.pi, math.pi, increment):
        u = np.array([math.cos(a), math.sin(a)])
        best = math.inf
        for x, y, r in circles:
            b = u @ np.array([x, y])
            disc = b * b - (x * x + y * y - r * r)
            if disc >= 0.0 and b - math.sqrt(disc) > 0.0:
                best = min(best, b - math.sqrt(disc))
        if math.isfinite(best):
            hits.append(best * u)
    pts = np.array(hits)
    if noise:
        pts += rng.normal(0.0, noise, pts.shape)
    return Cluster(pts, pts.mean(axis=0), float(np.linalg.norm(pts[-1] - pts[0])), 0, len(pts) - 1)


def test_two_bodies_touching_in_one_segment_are_two_candidates():
    """A person touching the target (centres 0.48 m apart) merges with it into one segment 0.7 m wide; a
    single circle fitted to it took the contact's returns of the other body and failed the shape checks, and
    neither body was a candidate (fast fleet, crowd seed 37). Both are, each where it is."""
    rng = np.random.default_rng(1)
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    trk.step([arc([3.0, 0.0])], SENSOR, 0.0)
    merged = scan_of([(3.0, 0.0, 0.25), (3.1, 0.47, 0.25)], noise=0.01, rng=rng)
    cands = trk.candidates([merged], SENSOR)
    assert len(cands) == 2
    for centre in ([3.0, 0.0], [3.1, 0.47]):
        assert np.hypot(*(cands - centre).T).min() < 0.04, cands


@pytest.mark.parametrize("seed", range(4))
def test_the_target_keeps_its_track_while_a_passer_by_brushes_past_it(seed):
    """A pedestrian walks past the standing target at 0.5 m/s, touching it (one segment) for 0.8 s: the track
    stays on the target and sees it in at least 3 of 4 of the touching scans. Before the split, it saw it in
    1-2 of the 8 and, with seed 1, the pedestrian took it and led it 1 m off."""
    rng = np.random.default_rng(seed)
    trk = TargetTracker(CFG)
    trk.designate(np.array([3.0, 0.0]))
    seen_touching = []
    for k in range(40):
        ped = (2.0 + 0.05 * k, 0.47)
        bodies = [(3.0, 0.0, 0.25), (*ped, 0.25)]
        touching = math.hypot(ped[0] - 3.0, ped[1]) < 0.52
        segments = [bodies] if touching else [bodies[:1], bodies[1:]]
        clusters = [scan_of(b, noise=0.01, rng=rng) for b in segments]
        est = trk.step(clusters, SENSOR, 0.1 * k)
        assert math.hypot(est.x - 3.0, est.y) < 0.05, (k, est.x, est.y)
        if touching:
            seen_touching.append(est.status is TargetStatus.TRACKING)
    assert len(seen_touching) >= 6 and np.mean(seen_touching) >= 0.75, seen_touching
