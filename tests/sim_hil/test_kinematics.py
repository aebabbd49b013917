"""Differential-drive limits and exact arcs."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_hil.world.kinematics import integrate_arc, limit_velocity
from sim_hil.world.specs import RobotSpec

SPEC = RobotSpec()
DT = 0.1
commands = st.lists(
    st.tuples(
        st.floats(allow_nan=True, allow_infinity=True, width=32),
        st.floats(allow_nan=True, allow_infinity=True, width=32),
    ),
    min_size=1,
    max_size=60,
)


@settings(max_examples=200, deadline=None)
@given(commands)
def test_velocities_never_exceed_speed_or_acceleration_limits(seq):
    current = np.zeros(2)
    for cmd in seq:
        new = limit_velocity(np.array(cmd), current, SPEC.v_max, SPEC.w_max, SPEC.a_max, SPEC.alpha_max, DT)
        assert 0.0 <= new[0] <= SPEC.v_max
        assert -SPEC.w_max <= new[1] <= SPEC.w_max
        assert abs(new[0] - current[0]) <= SPEC.a_max * DT + 1e-12
        assert abs(new[1] - current[1]) <= SPEC.alpha_max * DT + 1e-12
        current = new


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 0.7), st.floats(-1.5, 1.5), st.floats(-math.pi, math.pi))
def test_arc_matches_fine_numerical_integration(v, w, th):
    pose = np.array([1.0, -2.0, th])
    exact = integrate_arc(pose, np.array([v, w]), DT)
    n = 2000
    x, y, a = pose
    h = DT / n
    for _ in range(n):  # midpoint rule, second order: error ~ h^2
        am = a + 0.5 * w * h
        x, y, a = x + v * h * math.cos(am), y + v * h * math.sin(am), a + w * h
    assert abs(exact[0] - x) < 1e-9 and abs(exact[1] - y) < 1e-9
    assert abs(math.remainder(exact[2] - a, 2 * math.pi)) < 1e-9


def test_constant_turn_drives_a_circle_of_radius_v_over_w():
    v, w = 0.5, 1.0
    pose = np.zeros(3)
    pts = []
    for _ in range(63):  # 6.3 s: just over one lap of 2 pi / w
        pose = integrate_arc(pose, np.array([v, w]), DT)
        pts.append(pose[:2])
    centre = np.array([0.0, v / w])
    np.testing.assert_allclose(np.linalg.norm(np.array(pts) - centre, axis=1), v / w, atol=1e-12)


def test_turning_in_place_keeps_position():
    pose = integrate_arc(np.array([2.0, 3.0, 0.3]), np.array([0.0, 1.5]), DT)
    np.testing.assert_allclose(pose, [2.0, 3.0, 0.45], atol=1e-15)
