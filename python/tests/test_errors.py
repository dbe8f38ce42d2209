"""Bad input raises ValueError with a one-line message (the CLI's, for a config), and never
takes the interpreter down."""

from __future__ import annotations

import numpy as np
import pytest

import uavnes
from conftest import run_cli


@pytest.mark.parametrize(
    "key, value, cli_value",
    [("uav.count", "abc", "abc"), ("nope.x", 1, "1"), ("uav.v_max_mps", -3.0, "-3.0"),
     ("episode.steps", 0, "0")],
)
def test_a_bad_config_says_what_the_cli_says(cli, key, value, cli_value):
    with pytest.raises(ValueError) as e:
        uavnes.parallel_env(overrides={key: value})
    message = str(e.value)
    assert "\n" not in message and message.startswith("configuration refused: ")
    p = run_cli(cli, "config", "show", "--set", f"{key}={cli_value}")
    assert p.returncode != 0
    assert p.stderr.strip() == f"uavnes: error: {message}"


def test_bad_values_and_files():
    with pytest.raises(ValueError, match="must be a bool, int, float or str"):
        uavnes.parallel_env(overrides={"uav.count": [3]})
    with pytest.raises(ValueError, match="no-such.toml"):
        uavnes.parallel_env(config="no-such.toml")
    with pytest.raises(ValueError, match="preset"):
        uavnes.parallel_env(preset="no-such-preset")
    with pytest.raises(ValueError, match="seed"):
        uavnes.parallel_env(seed=-1)
    with pytest.raises(ValueError, match="num_envs"):
        uavnes.VecEnv(0)


def test_bad_actions():
    env = uavnes.parallel_env()
    with pytest.raises(ValueError, match="before the first reset"):
        env.core.step(np.zeros((3, 3), np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="no action for agent uav_2"):
        env.step({"uav_0": np.zeros(3), "uav_1": np.zeros(3)})
    with pytest.raises(ValueError):
        env.step({a: np.zeros(4) for a in env.possible_agents})
    with pytest.raises(ValueError, match=r"expected shape \[3, 3\]"):
        env.core.step(np.zeros((2, 3), np.float32))
    # Non-finite actions are the environment's to clip (eq. 1: NaN velocity is 0).
    env.step({a: np.full(3, np.nan, np.float32) for a in env.possible_agents})


def test_bad_vec_env_arrays():
    v = uavnes.VecEnv(2)
    with pytest.raises(ValueError, match="before the first reset"):
        v.step()
    v.reset()
    with pytest.raises(ValueError, match="actions: expected shape"):
        v.step(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(ValueError, match="contiguous"):
        v.step(np.zeros((2, 3, 6), np.float32)[:, :, ::2])
    with pytest.raises(TypeError):
        v.step(np.zeros((2, 3, 3), np.float64))


def test_bad_policies_and_runs(tmp_path):
    with pytest.raises(ValueError, match="unknown policy `nope`"):
        uavnes.evaluate("nope", episodes=1)
    with pytest.raises(ValueError, match="needs a trained run"):
        uavnes.evaluate("maddpg", episodes=1)
    with pytest.raises(ValueError, match="must return a float32 array of shape \\(3, 3\\)|cannot reshape"):
        uavnes.evaluate(lambda obs: {a: np.zeros(2) for a in obs}, episodes=1, baselines=False)

    class Boom(Exception):
        pass

    def boom(obs):
        raise Boom("the policy failed")

    with pytest.raises(Boom, match="the policy failed"):
        uavnes.evaluate(boom, episodes=2, baselines=False)
    with pytest.raises(ValueError, match="does not exist"):
        uavnes._uavnes.load_run(str(tmp_path / "missing"))
    (tmp_path / "run").mkdir()
    with pytest.raises(ValueError, match="not a run directory"):
        uavnes._uavnes.load_run(str(tmp_path / "run"))
