from __future__ import annotations

import numpy as np
from pettingzoo.test import parallel_api_test

from flymimic.flies.world.env import FlyParallelEnv


def test_parallel_env_passes_the_pettingzoo_api_test():
    parallel_api_test(FlyParallelEnv(n_flies=2, max_steps=30), num_cycles=40)


def test_env_observation_is_each_flys_perception_and_seeded():
    env = FlyParallelEnv(n_flies=2, max_steps=5)
    obs, _ = env.reset(seed=3)
    obs2, _ = FlyParallelEnv(n_flies=2, max_steps=5).reset(seed=3)
    assert set(obs) == {"fly_0", "fly_1"} and obs["fly_0"].shape == (151,)
    np.testing.assert_array_equal(obs["fly_0"], obs2["fly_0"])
    act = {a: np.zeros(9, np.float32) for a in env.agents}
    act["fly_0"][1] = 1.0
    for _ in range(5):
        obs, rew, term, trunc, info = env.step(act)
    assert all(trunc.values()) and env.agents == []
    assert info["fly_0"]["actual_action"][1] in (np.float32(1.0),) or info["fly_0"]["clipped"]


def test_the_package_offers_pettingzoos_parallel_env_constructor():
    import flymimic.flies

    env = flymimic.flies.parallel_env(n_flies=3, max_steps=5)
    obs, _ = env.reset(seed=1)
    assert isinstance(env, FlyParallelEnv) and sorted(obs) == ["fly_0", "fly_1", "fly_2"]
