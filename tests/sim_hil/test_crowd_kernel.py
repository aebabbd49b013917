"""sim_hil.world.crowd: the compiled social-force step is the numpy reference, bit for bit, on random dense
crowds (padded agents, walls, pillars and bodies; sidestep on and off; 1, 3 and 5 projection sweeps)."""

import numpy as np
import pytest

from sim_hil.world import crowd


@pytest.mark.parametrize("trial", range(40))
def test_the_compiled_step_is_the_numpy_reference_bit_for_bit(trial):
    rng = np.random.default_rng(trial)
    b, a, c, k, s = (int(rng.integers(lo, hi)) for lo, hi in ((1, 5), (1, 14), (0, 4), (0, 5), (0, 120)))
    half = rng.uniform(1.5, 6.0)
    pos = rng.uniform(-half, half, (b, a, 2))
    vel = np.zeros((b, a, 2)) if trial % 5 == 0 else rng.uniform(-1, 1, (b, a, 2))
    goal = rng.uniform(-half, half, (b, a, 2))
    v_pref, radius = rng.uniform(0, 1.5, (b, a)), rng.uniform(0.1, 0.4, (b, a))
    radius[rng.random((b, a)) < 0.2] = 0.0  # padding: no agent in that slot
    pos[radius == 0] = 1e6
    segments = rng.uniform(-half, half, (b, s, 4))
    segments[:, s // 2:][rng.random((b, s - s // 2)) < 0.3] = 1e6  # padding segments
    pillars = np.concatenate([rng.uniform(-half, half, (b, c, 2)), rng.uniform(0, 0.5, (b, c, 1))], -1)
    bodies = np.concatenate([rng.uniform(-half, half, (b, k, 2)), rng.uniform(0, 0.3, (b, k, 1))], -1)
    p = crowd.SocialForceParams(sidestep=(0.5, 0.0)[trial % 2], projection_iterations=(3, 1, 5)[trial % 3])
    fast = crowd.social_force_step(pos, vel, goal, v_pref, radius, segments, pillars, bodies, 0.1, p)
    ref = crowd.social_force_step_numpy(pos, vel, goal, v_pref, radius, segments, pillars, bodies, 0.1, p)
    for x, y in zip(fast, ref, strict=True):
        assert np.array_equal(x, y), float(np.abs(x - y).max())
