"""The PettingZoo environment: the library's API and seed tests, the spaces' bounds, the
values it reports against the Rust environment's own."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

import uavnes


def test_parallel_api():
    with warnings.catch_warnings():
        # A PettingZoo warning means a part of the API is off: fail on it.
        warnings.simplefilter("error")
        parallel_api_test(uavnes.parallel_env(), num_cycles=1000)


def test_parallel_seed():
    parallel_seed_test(lambda: uavnes.parallel_env(overrides={"uav.count": 4}), num_cycles=300)


def test_agents_spaces_and_truncation_at_t():
    env = uavnes.parallel_env(overrides={"uav.count": 4, "episode.steps": 30})
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2", "uav_3"]
    a = env.action_space("uav_0")
    assert a.low.tolist() == [-20.0, -20.0, 0.0] and a.high.tolist() == [20.0, 20.0, 1.0]
    obs, _ = env.reset(seed=1)
    steps = 0
    while env.agents:
        obs, rewards, terminated, truncated, infos = env.step(
            {ag: env.action_space(ag).sample() for ag in env.agents}
        )
        steps += 1
        assert not any(terminated.values())
        assert all(truncated.values()) == (steps == 30)
    assert steps == 30
    with pytest.raises(ValueError, match="reset first"):
        env.step({ag: np.zeros(3, np.float32) for ag in env.possible_agents})


@pytest.mark.parametrize("policy", ["random", "knn", "greedy"])
def test_observations_stay_inside_their_space(policy):
    env = uavnes.parallel_env(overrides={"cells.outage_probability": 1.0})
    space = env.observation_space("uav_0")
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    pol = {"random": uavnes.baselines.random, "knn": uavnes.baselines.knn_fixed,
           "greedy": uavnes.baselines.greedy}[policy](env)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        while env.agents:
            for agent, o in obs.items():
                assert o.dtype == np.float32 and space.contains(o), (agent, o)
            obs, *_ = env.step(pol(obs))


def test_rewards_are_eq19_and_infos_the_fleet_figures():
    env = uavnes.parallel_env()
    knn = uavnes.baselines.knn_fixed(env)
    obs, infos = env.reset(seed=4)
    assert set(infos["uav_0"]) == {"cell_states"}
    for _ in range(20):
        obs, rewards, _, _, infos = env.step(knn(obs))
    i0 = infos["uav_0"]
    # C(t) = Σ_i C_i (eq. 17); the mean of the r_i is the step's mean reward.
    assert i0["coverage"] == pytest.approx(sum(infos[a]["coverage_i"] for a in env.possible_agents))
    assert np.mean(list(rewards.values())) == pytest.approx(i0["mean_reward"])
    assert 0 <= i0["covered_users"] <= i0["sleeping_users"]
    assert i0["uav_energy_j"] > 0 and i0["all_on_energy_j"] >= i0["gbs_energy_j"] > 0
    assert set(np.unique(i0["cell_states"])) <= {-1, 0, 1}
    assert env.state().shape == env.state_space.shape


def test_a_seeded_reset_starts_the_stream_and_unseeded_resets_continue_it():
    def first_obs(env, **kw):
        return env.reset(**kw)[0]["uav_0"].copy()

    a, b = uavnes.parallel_env(), uavnes.parallel_env(seed=7)
    assert np.array_equal(first_obs(a, seed=7), first_obs(b))
    assert np.array_equal(first_obs(a), first_obs(b))  # both at episode 1 of stream 7
    assert not np.array_equal(first_obs(a, seed=7), first_obs(a))
