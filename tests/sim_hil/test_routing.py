"""sim_hil.world.routing and the walkers' routes in the world: through doors and round corners, goals drawn
reachable, and no change where the goal is in plain sight."""

import numpy as np
import pytest

from sim_hil.scenarios import load_scenario, parse_scenario
from sim_hil.world import World
from sim_hil.world.geometry import Rectangle, Segment, StaticMap
from sim_hil.world.routing import Router, line_clear

DOOR = (3.5, 4.5)  # y range of the 1 m doorway in the wall x = 8 between two 8 m rooms


def two_rooms(pedestrians: dict, target: dict | None = None) -> dict:
    return {
        "name": "two-rooms",
        "duration": 60.0,
        "bounds": [0.0, 0.0, 16.0, 8.0],
        "shapes": [
            {"type": "rectangle", "center": [8.0, 4.0], "size": [16.0, 8.0]},
            {"type": "segment", "points": [[8.0, 0.0], [8.0, DOOR[0]]]},
            {"type": "segment", "points": [[8.0, DOOR[1]], [8.0, 8.0]]},
        ],
        "robots": [{"pose": [0.6, 0.6, 0.0]}],
        "target": target or {"start": [15.4, 0.6, 0.0]},
        "pedestrians": pedestrians,
    }


def test_a_route_to_the_other_room_goes_through_the_door_clear_of_the_walls():
    static = StaticMap.from_shapes([Rectangle((8.0, 4.0), (16.0, 8.0)), Segment((8.0, 0.0), (8.0, DOOR[0])),
                                    Segment((8.0, DOOR[1]), (8.0, 8.0))])
    router = Router(static, 0.25, (-0.5, -0.5, 16.5, 8.5))
    start, goal = np.array([2.0, 6.5]), np.array([14.0, 6.5])
    path = router.route(start, goal)
    assert np.array_equal(path[-1], goal) and len(path) >= 2
    line = np.concatenate([start[None], path])
    for p, q in zip(line[:-1], line[1:], strict=True):
        assert line_clear(p[0], p[1], q[0], q[1], static.segments, len(static.segments), static.circles, 0.25)
    crossing = [(p, q) for p, q in zip(line[:-1], line[1:], strict=True) if (p[0] - 8.0) * (q[0] - 8.0) <= 0]
    assert len(crossing) == 1
    (p, q), = crossing
    y = p[1] + (q[1] - p[1]) * (8.0 - p[0]) / (q[0] - p[0])
    assert DOOR[0] + 0.25 < y < DOOR[1] - 0.25
    # the straight line is blocked, a room's far corner is reachable, a point outside the building is not
    assert router.reachable(start, goal) and not router.reachable(start, (17.0, 4.0))
    assert router.route(start, (16.3, 4.0)) is None


def test_pedestrian_whose_goal_is_in_the_other_room_walks_through_the_door_and_reaches_it():
    # spawned in the top left of room A, goals in the top right of room B: the straight line hits the wall
    sc = parse_scenario(two_rooms({"count": 1, "spawn_regions": [[1.0, 6.0, 2.0, 7.0]],
                                   "goal_regions": [[14.0, 6.0, 15.0, 7.0]], "speed": [0.8, 0.8]}))
    w = World(sc, seed=3)
    goal = w.batch.agent_goal[0, 1].copy()
    track = [w.pedestrian_positions[0].copy()]
    for _ in range(sc.steps):
        w.step(np.zeros((1, 2)))
        track.append(w.pedestrian_positions[0].copy())
        if np.hypot(*(track[-1] - goal)) < 0.3:
            break
    track = np.array(track)
    assert np.hypot(*(track[-1] - goal)) < 0.3, "never reached its goal"
    # it crossed the dividing wall once, inside the doorway
    side = np.sign(track[:, 0] - 8.0)
    k = np.nonzero(side[1:] != side[:-1])[0]
    assert len(k) == 1 and DOOR[0] < track[k[0], 1] < DOOR[1]
    # about as long as the shortest way round the jamb, not a wander: 12.3 m
    assert np.sum(np.hypot(*np.diff(track, axis=0).T)) < 14.0


@pytest.mark.parametrize("seed", range(3))
def test_random_goals_are_drawn_reachable(seed):
    # a sealed 4 m x 4 m box fills a sixth of the goal region: no walker may be sent inside it
    data = {
        "name": "sealed",
        "bounds": [-5.0, -5.0, 5.0, 5.0],
        "shapes": [{"type": "rectangle", "center": [0.0, 0.0], "size": [10.0, 10.0]},
                   {"type": "rectangle", "center": [1.0, 1.0], "size": [4.0, 4.0]}],
        "robots": [{"pose": [-4.4, -4.4, 0.0]}],
        "target": {"start": [-3.0, -4.0, 0.0], "after_last": "random", "speed": 0.4},
        "pedestrians": {"count": 12, "spawn_regions": [[-4.5, -4.5, 4.5, -1.5]],
                        "goal_regions": [[-4.5, -4.5, 4.5, 4.5]], "speed": [1.0, 1.2]},
    }
    w = World(parse_scenario(data), seed=seed)
    goals = [w.batch.agent_goal[0].copy()]
    for _ in range(400):
        w.step(np.zeros((1, 2)))
        goals.append(w.batch.agent_goal[0].copy())
    goals = np.unique(np.concatenate(goals), axis=0)
    inside = (np.abs(goals[:, 0] - 1.0) < 2.0) & (np.abs(goals[:, 1] - 1.0) < 2.0)
    assert len(goals) > 30  # goals were drawn again and again
    assert not inside.any()


@pytest.mark.parametrize("name", ["passing", "crossing", "corridor", "circle"])
def test_walkers_with_their_goal_in_sight_walk_straight_at_it(name):
    w = World(load_scenario(name), seed=1)
    for _ in range(50):
        w.step(np.zeros((w.n_robots, 2)))
        steer = w.batch._steer()
        real = w.batch.agent_radius > 0
        assert np.array_equal(steer[real], w.batch.agent_goal[real])
