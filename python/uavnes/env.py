"""The environment as a PettingZoo ``ParallelEnv``: agents ``uav_0 .. uav_{N-1}``, each
observing the paper's o_i (eq. 24) and acting with (v_x, v_y) in m/s and its transmit power P
in W; rewards r_i of eq. 19; every agent is truncated together at T (there is no terminal
state).
"""

from __future__ import annotations

import os
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv as _ParallelEnv

from . import _uavnes


def config_args(config, overrides) -> tuple[str | None, dict | None]:
    """A config file and overrides as the Rust side takes them (a path string, a plain dict)."""
    if overrides is not None and not isinstance(overrides, Mapping):
        raise ValueError("overrides must be a mapping of config keys to values")
    return (os.fspath(config) if config is not None else None,
            dict(overrides) if overrides else None)


def _core(config, preset, overrides) -> _uavnes.Env:
    path, over = config_args(config, overrides)
    return _uavnes.Env(path, preset, over)


class ParallelEnv(_ParallelEnv):
    """One environment.

    ``config``: a TOML file merged over the embedded default scenario; ``preset``: a named
    overlay (``paper``); ``overrides``: ``{"uav.count": 4, ...}``, as ``--set`` on the command
    line. A bad key or value raises ``ValueError`` with the CLI's message.

    Seeds: ``reset(seed=s)`` starts the stream of episodes of seed ``s`` (its episode 0; each
    later ``reset()`` without a seed takes the stream's next episode). ``seed`` here is the
    stream used before any seeded reset.
    """

    metadata = {"name": "uavnes_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        config: str | os.PathLike | None = None,
        overrides: Mapping[str, Any] | None = None,
        seed: int = 0,
        preset: str | None = None,
    ):
        self._env = _core(config, preset, overrides)
        n = self._env.n_agents
        self.possible_agents = [f"uav_{i}" for i in range(n)]
        self.agents: list[str] = []
        self.render_mode = None
        lo, hi = self._env.observation_bounds()
        obs_space = spaces.Box(lo, hi, dtype=np.float32)
        a_lo, a_hi = self._env.action_bounds()
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {
            a: spaces.Box(np.array(a_lo, np.float32), np.array(a_hi, np.float32), dtype=np.float32)
            for a in self.possible_agents
        }
        self.state_space = spaces.Box(-np.inf, np.inf, (self._env.state_len,), np.float32)
        self._seed = _seed(seed)
        self._k = 0
        self._actions = np.zeros((n, 3), np.float32)

    # -- PettingZoo API -------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._act_spaces[agent]

    @property
    def max_steps(self) -> int:
        """T, the steps of an episode."""
        return self._env.max_steps

    @property
    def episode_seed(self) -> int:
        """The seed of the episode the next ``reset()`` (without a seed) starts."""
        return _uavnes.episode_seed(self._seed, self._k)

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._seed, self._k = _seed(seed), 0
        obs = self._env.reset(self.episode_seed)
        self._k += 1
        self.agents = list(self.possible_agents)
        infos = {a: {"cell_states": self._env.cell_states()} for a in self.agents}
        return self._split(obs), infos

    def step(self, actions: Mapping[str, Any]):
        if not self.agents:
            raise ValueError("step after the episode ended: reset first")
        for i, a in enumerate(self.possible_agents):
            if a not in actions:
                raise ValueError(f"no action for agent {a}")
            self._actions[i] = np.asarray(actions[a], dtype=np.float32).reshape(3)
        obs, rewards, done = self._env.step(self._actions)
        info = self._env.info()
        per_uav = info.pop("coverage_per_uav")
        agents = self.possible_agents
        infos = {a: dict(info, coverage_i=float(per_uav[i])) for i, a in enumerate(agents)}
        out = (
            self._split(obs),
            {a: float(rewards[i]) for i, a in enumerate(agents)},
            {a: False for a in agents},
            {a: bool(done) for a in agents},
            infos,
        )
        if done:
            self.agents = []
        return out

    def state(self) -> np.ndarray:
        """The global state s (users, cells, UAVs): the centralised critics' input."""
        return self._env.state()

    def render(self):
        return None

    def close(self):
        pass

    # -- beyond PettingZoo ----------------------------------------------------------------

    @property
    def core(self) -> _uavnes.Env:
        """The Rust environment (what ``uavnes.baselines`` act on)."""
        return self._env

    @property
    def config_toml(self) -> str:
        """The effective configuration."""
        return self._env.config_toml

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        return {a: obs[i] for i, a in enumerate(self.possible_agents)}


def _seed(seed: int) -> int:
    seed = int(seed)
    if not 0 <= seed < 2**64:
        raise ValueError(f"seed must be in [0, 2^64), got {seed}")
    return seed


def parallel_env(
    config: str | os.PathLike | None = None,
    overrides: Mapping[str, Any] | None = None,
    seed: int = 0,
    preset: str | None = None,
) -> ParallelEnv:
    """The environment as a PettingZoo ``ParallelEnv`` (see :class:`ParallelEnv`)."""
    return ParallelEnv(config=config, overrides=overrides, seed=seed, preset=preset)
