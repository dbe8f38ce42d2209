"""Many environments stepped together in Rust, with the GIL released: actions are read from,
and observations, global states, rewards and truncations written into, arrays this object
preallocates once (no array is made per step).

Env ``e`` of a ``VecEnv`` seeded ``s`` runs the episodes of ``parallel_env`` reset with seed
``s + e`` (gymnasium's convention for vector envs). An env whose episode reaches T starts its
next episode in the same step: ``truncated[e]`` says so, and ``obs[e]`` is then the new
episode's first observation. ``threads > 1`` keeps that many threads (the caller's included)
for the object's life; they take blocks of envs from one queue at each step.
"""

from __future__ import annotations

import os
from typing import Any, Mapping

import numpy as np

from . import _uavnes
from .env import config_args


class VecEnv:
    def __init__(
        self,
        num_envs: int,
        seed: int = 0,
        config: str | os.PathLike | None = None,
        overrides: Mapping[str, Any] | None = None,
        preset: str | None = None,
        threads: int = 1,
        state: bool = False,
    ):
        path, over = config_args(config, overrides)
        self._v = _uavnes.VecEnv(int(num_envs), int(seed), path, preset, over, int(threads))
        e, n = self._v.num_envs, self._v.n_agents
        self.num_envs, self.n_agents = e, n
        self.obs_len, self.state_len, self.max_steps = self._v.obs_len, self._v.state_len, self._v.max_steps
        self.obs = np.zeros((e, n, self.obs_len), np.float32)
        """Observations, num_envs × N × |o_i| (written in place by reset and step)."""
        self.rewards = np.zeros((e, n), np.float64)
        """Rewards r_i of eq. 19, num_envs × N."""
        self.truncated = np.zeros(e, np.bool_)
        """Whether each env's episode ended at the last step (it has started the next)."""
        self.state = np.zeros((e, self.state_len), np.float32) if state else None
        """Global states, num_envs × |s|, when asked for with ``state=True``."""
        self.actions = np.zeros((e, n, 3), np.float32)
        """An action buffer the caller may fill in place (num_envs × N × 3: v_x, v_y m/s, P W)."""

    def reset(self) -> np.ndarray:
        """Starts every env's next episode; returns ``self.obs``."""
        self._v.reset(self.obs, self.state)
        return self.obs

    def step(self, actions: np.ndarray | None = None):
        """Steps every env with ``actions`` (default ``self.actions``; float32, C-contiguous,
        num_envs × N × 3). Returns ``(obs, rewards, truncated)``, the object's own arrays."""
        a = self.actions if actions is None else actions
        self._v.step(a, self.obs, self.rewards, self.truncated, self.state)
        return self.obs, self.rewards, self.truncated
