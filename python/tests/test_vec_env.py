"""VecEnv against the single environment, step by step and bit for bit, across episode ends."""

from __future__ import annotations

import numpy as np
import pytest

import uavnes

OVERRIDES = {"episode.steps": 25}


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_vec_env_equals_single_envs(threads):
    e, seed = 5, 11
    v = uavnes.VecEnv(e, seed=seed, overrides=OVERRIDES, threads=threads, state=True)
    singles = [uavnes.parallel_env(overrides=OVERRIDES) for _ in range(e)]
    agents = singles[0].possible_agents
    obs = v.reset()
    single_obs = [s.reset(seed=seed + i)[0] for i, s in enumerate(singles)]
    rng = np.random.default_rng(0)
    lo, hi = singles[0].action_space("uav_0").low, singles[0].action_space("uav_0").high
    for t in range(60):  # two episode ends
        actions = rng.uniform(lo, hi, size=(e, v.n_agents, 3)).astype(np.float32)
        for i, s in enumerate(singles):
            assert np.array_equal(obs[i], np.stack([single_obs[i][a] for a in agents]))
            assert np.array_equal(v.state[i], s.state())
        obs, rewards, truncated = v.step(actions)
        for i, s in enumerate(singles):
            o, r, _, tr, _ = s.step({a: actions[i, k] for k, a in enumerate(agents)})
            assert np.array_equal(rewards[i], np.array([r[a] for a in agents]))
            assert truncated[i] == tr["uav_0"] == ((t + 1) % 25 == 0)
            single_obs[i] = s.reset()[0] if tr["uav_0"] else o


def test_arrays_are_written_in_place():
    v = uavnes.VecEnv(3)
    obs = v.reset()
    ids = (id(obs), id(v.rewards), id(v.truncated))
    out = v.step()
    assert (id(out[0]), id(out[1]), id(out[2])) == ids
    assert out[0].flags.c_contiguous and out[0].dtype == np.float32
