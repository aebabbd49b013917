"""Target fusion: robots' target estimates (fleet frame) into one Kalman track."""

import math

import numpy as np
from filterpy.kalman import KalmanFilter

from fleet.fusion import FusionConfig, TargetFusion, _combine
from msgs.messages import TargetEstimate, TargetStatus


def truth(t):
    """A target walking a curve at about 0.4 m/s."""
    return np.array([0.4 * t, 1.5 * math.sin(0.2 * t), 0.4, 0.3 * math.cos(0.2 * t)])


def noisy(rng, t, std, status=TargetStatus.TRACKING, state=None):
    s = truth(t) if state is None else state
    z = s + rng.normal(0.0, [std, std, 2 * std, 2 * std])
    return TargetEstimate(t, *z, np.diag([std**2, std**2, (2 * std) ** 2, (2 * std) ** 2]), status)


def test_with_one_robot_occluded_the_fused_target_stays_within_15_cm():
    rng = np.random.default_rng(0)
    fusion = TargetFusion(FusionConfig())
    worst = 0.0
    stale = truth(0.0)
    for k in range(300):
        t = 0.1 * k
        # Robot 2 lost sight at t = 5 s and only extrapolates its last measurement, straight on.
        if t >= 5.0:
            stale = stale + np.array([0.1 * stale[2], 0.1 * stale[3], 0.0, 0.0])
            occluded = noisy(rng, t, 0.01, TargetStatus.OCCLUDED, state=stale)
        else:
            stale = truth(t)
            occluded = noisy(rng, t, 0.08)
        out = fusion.step([noisy(rng, t, 0.08), noisy(rng, t, 0.12), occluded], t)
        assert out.status is TargetStatus.TRACKING
        if t >= 1.0:
            worst = max(worst, float(np.hypot(*(out.position - truth(t)[:2]))))
    assert worst <= 0.15


def test_a_robot_tracking_the_wrong_person_is_gated_out():
    rng = np.random.default_rng(1)
    fusion = TargetFusion(FusionConfig())
    for k in range(100):
        t = 0.1 * k
        wrong = noisy(rng, t, 0.05, state=truth(t) + np.array([2.0, 0.0, 0.0, 0.0]))
        out = fusion.step([noisy(rng, t, 0.1), wrong] if k >= 10 else [noisy(rng, t, 0.1)], t)
    assert np.hypot(*(out.position - truth(t)[:2])) < 0.2


def test_nothing_seen_gives_no_track_then_occluded_then_lost_then_a_fresh_start():
    cfg = FusionConfig(lost_timeout=1.0)
    fusion = TargetFusion(cfg)
    rng = np.random.default_rng(2)
    assert fusion.step([], 0.0) is None
    assert fusion.step([noisy(rng, 0.0, 0.05, TargetStatus.OCCLUDED)], 0.0) is None
    assert fusion.step([noisy(rng, 0.1, 0.05)], 0.1).status is TargetStatus.TRACKING
    coasting = fusion.step([], 0.6)
    assert coasting.status is TargetStatus.OCCLUDED
    assert abs(coasting.x - truth(0.6)[0]) < 0.2  # predicted on at the last velocity
    assert fusion.step([], 1.2).status is TargetStatus.LOST
    far = TargetEstimate(1.3, 20.0, 20.0, 0.0, 0.0, np.eye(4) * 0.01, TargetStatus.TRACKING)
    restarted = fusion.step([far], 1.3)
    assert restarted.status is TargetStatus.TRACKING and abs(restarted.x - 20.0) < 1e-6


def test_heading_follows_the_walk_and_is_kept_while_the_target_stands():
    fusion = TargetFusion(FusionConfig())
    cov = np.diag([0.01, 0.01, 0.01, 0.01])
    for k in range(20):
        fusion.step([TargetEstimate(0.1 * k, 0.0, 0.03 * k, 0.0, 0.3, cov, TargetStatus.TRACKING)], 0.1 * k)
    assert abs(fusion.heading - math.pi / 2) < 0.1
    for k in range(20, 60):
        fusion.step([TargetEstimate(0.1 * k, 0.0, 0.6, 0.0, 0.0, cov, TargetStatus.TRACKING)], 0.1 * k)
    assert abs(fusion.heading - math.pi / 2) < 0.1


def test_one_combined_update_equals_the_sequence_of_single_updates():
    rng = np.random.default_rng(3)
    z = rng.normal(size=(3, 4))
    A = rng.normal(size=(3, 4, 4))
    R = A @ A.transpose(0, 2, 1) + 0.1 * np.eye(4)
    seq = KalmanFilter(dim_x=4, dim_z=4)
    seq.H, seq.x, seq.P = np.eye(4), np.zeros((4, 1)), np.eye(4) * 2.0
    one = KalmanFilter(dim_x=4, dim_z=4)
    one.H, one.x, one.P = np.eye(4), np.zeros((4, 1)), np.eye(4) * 2.0
    for zi, Ri in zip(z, R, strict=True):
        seq.update(zi.reshape(4, 1), R=Ri)
    zc, Rc = _combine(z, R)
    one.update(zc.reshape(4, 1), R=Rc)
    np.testing.assert_allclose(one.x, seq.x, atol=1e-9)
    np.testing.assert_allclose(one.P, seq.P, atol=1e-9)


def test_malformed_estimates_are_ignored():
    fusion = TargetFusion(FusionConfig())
    bad_cov = TargetEstimate(0.0, 1.0, 1.0, 0.0, 0.0, -np.eye(4), TargetStatus.TRACKING)
    nan = TargetEstimate(0.0, math.nan, 1.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING)
    wrong_frame = TargetEstimate(0.0, 1.0, 1.0, 0.0, 0.0, np.eye(4), TargetStatus.TRACKING, frame_id="odom")
    assert fusion.step([bad_cov, nan, wrong_frame, None], 0.0) is None
