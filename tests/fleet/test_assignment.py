"""Formation points to robots: minimum squared distance, no crossing paths, hysteresis."""

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.assignment import AssignmentConfig, assign, keep_bonus, segments_cross

coords = st.floats(-5.0, 5.0, allow_nan=False, allow_infinity=False)
point_sets = st.integers(2, 7).flatmap(
    lambda n: st.tuples(st.lists(st.tuples(coords, coords), min_size=n, max_size=n),
                        st.lists(st.tuples(coords, coords), min_size=n, max_size=n),
                        st.lists(st.floats(0.0, 3.0), min_size=n * n, max_size=n * n)))


def squared_length(robots, points, which):
    return float(((points[which] - robots) ** 2).sum())


@settings(max_examples=300, deadline=None)
@given(point_sets)
def test_no_two_paths_cross_when_swapping_them_would_cost_no_more(data):
    robots, points, bonus = (np.array(d, dtype=float) for d in data)
    n = len(robots)
    # A large arbitrary bonus (as from hysteresis) pulls the matching away from the shortest one.
    which = assign(robots, points, bonus.reshape(n, n))
    assert sorted(which) == list(range(n))
    for i, j in itertools.combinations(range(n), 2):
        a0, a1, b0, b1 = robots[i], points[which[i]], robots[j], points[which[j]]
        if segments_cross(a0[None], a1[None], b0[None], b1[None])[0]:
            kept = np.hypot(*(a1 - a0)) + np.hypot(*(b1 - b0))
            swapped = np.hypot(*(b1 - a0)) + np.hypot(*(a1 - b0))
            assert swapped > kept + 1e-9


@settings(max_examples=100, deadline=None)
@given(point_sets)
def test_without_a_bonus_a_unique_minimum_of_the_squared_distance_that_crosses_no_paths_is_taken(data):
    robots, points, _ = (np.array(d, dtype=float) for d in data)
    which = assign(robots, points)
    perms = sorted((squared_length(robots, points, np.array(p)), p)
                   for p in itertools.permutations(range(len(robots))))
    (least, best), (second, _) = perms[0], perms[1]
    best = np.array(best)
    i, j = np.triu_indices(len(robots), k=1)
    # Where the minimum is not unique, a crossing optimum may take two swaps to leave: see the test below.
    crossed = segments_cross(robots[i], points[best[i]], robots[j], points[best[j]]).any()
    if second > least + 1e-6 and not crossed:
        assert squared_length(robots, points, which) <= least + 1e-9


def test_of_two_squared_minima_the_one_without_crossing_paths_is_taken():
    # Found by hypothesis: linear_sum_assignment returns the optimum (0, 3, 1, 2), whose paths from robots 2
    # and 3 cross; swapping those two costs 0.5 m^2, swapping robots 1 and 2 (0, 1, 3, 2) costs nothing.
    robots = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.5, 0.25]])
    points = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 2.0], [0.0, 0.0]])
    which = assign(robots, points)
    assert squared_length(robots, points, which) == 5.3125
    i, j = np.triu_indices(4, k=1)
    assert not segments_cross(robots[i], points[which[i]], robots[j], points[which[j]]).any()


def test_crossing_paths_from_a_slot_bonus_are_uncrossed():
    robots = np.array([[0.0, 0.0], [0.0, 1.0]])
    points = np.array([[2.0, 0.0], [2.0, 1.0]])
    # Robot 0's last slot is point 1: the bonus alone would make the two paths cross.
    slots = [points[1], points[0]]
    which = assign(robots, points, keep_bonus(slots, points, AssignmentConfig(keep_bonus=1.0)))
    assert list(which) == [0, 1]


def test_in_a_file_the_front_robot_takes_the_front_point_whatever_the_slots_were():
    robots = np.array([[-3.0, 0.0], [-2.0, 0.0], [-1.0, 0.0]])
    points = np.array([[0.5, 0.0], [1.0, 0.0], [1.5, 0.0]])
    # Last plan gave the robot at the back the front point: every assignment has the same total distance,
    # so a distance cost would let the bonus keep that.
    slots = [points[2], points[1], points[0]]
    which = assign(robots, points, keep_bonus(slots, points, AssignmentConfig(keep_bonus=0.5)))
    assert list(which) == [0, 1, 2]


def test_a_robot_keeps_its_slot_unless_another_is_much_shorter():
    robots = np.array([[0.0, 0.0], [3.0, 0.0]])
    points = np.array([[1.45, 1.0], [1.55, -1.0]])
    slots = [points[1], points[0]]  # the robots hold the far points, their paths do not cross
    cfg = AssignmentConfig(keep_bonus=0.5, keep_radius=0.3)
    assert list(assign(robots, points, keep_bonus(slots, points, cfg))) == [1, 0]
    assert list(assign(robots, points)) == [0, 1]


def test_more_robots_than_points_leaves_the_farthest_without_one():
    robots = np.array([[0.0, 0.0], [10.0, 0.0], [0.5, 0.0]])
    which = assign(robots, np.array([[1.0, 0.0], [0.0, 1.0]]))
    assert which[1] == -1 and sorted(which[[0, 2]]) == [0, 1]
