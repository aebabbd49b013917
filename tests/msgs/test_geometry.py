import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from msgs import Pose2D, wrap_angle

coord = st.floats(-100, 100, allow_nan=False)
angle = st.floats(-10, 10, allow_nan=False)
poses = st.builds(Pose2D, coord, coord, angle)


def close(a: Pose2D, b: Pose2D, tol=1e-9) -> bool:
    return (abs(a.x - b.x) < tol and abs(a.y - b.y) < tol
            and abs(wrap_angle(a.theta - b.theta)) < tol)


@given(poses)
def test_pose_composed_with_its_inverse_is_identity(p):
    assert close(p.compose(p.inverse()), Pose2D(), 1e-7)
    assert close(p.inverse().compose(p), Pose2D(), 1e-7)


@given(poses, poses, poses)
def test_composition_is_associative(a, b, c):
    assert close(a.compose(b).compose(c), a.compose(b.compose(c)), 1e-6)


@given(poses, poses)
def test_apply_agrees_with_compose(a, b):
    via_compose = a.compose(b)
    via_apply = a.apply(np.array([[b.x, b.y]]))[0]
    assert np.allclose(via_apply, [via_compose.x, via_compose.y], atol=1e-7)


@given(poses, poses)
def test_between_recovers_the_relative_pose(a, b):
    assert close(a.compose(a.between(b)), b, 1e-6)


@given(poses, st.lists(st.tuples(coord, coord), min_size=1, max_size=20))
def test_apply_preserves_distances(p, pts):
    pts = np.array(pts)
    out = p.apply(pts)
    assert np.allclose(np.linalg.norm(out - out[0], axis=1), np.linalg.norm(pts - pts[0], axis=1), atol=1e-7)


def test_quarter_turn_maps_x_axis_to_y_axis():
    p = Pose2D(1.0, 2.0, math.pi / 2)
    assert np.allclose(p.apply(np.array([[1.0, 0.0]])), [[1.0, 3.0]])


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi <= w < math.pi
    assert abs(math.sin(w) - math.sin(a)) < 1e-6 and abs(math.cos(w) - math.cos(a)) < 1e-6
