"""The paper's baselines (sec. V) as policies of a Python user's own loop: each is bound to the
environment it is given and, called after that environment's ``reset`` or ``step``, returns the
fleet's actions for its current state as a PettingZoo action dict. They read the whole
environment (QoS-Aware Greedy searches the current channel), not only o_i, as in the paper.

    env = uavnes.parallel_env()
    knn = uavnes.baselines.knn_fixed(env)
    obs, _ = env.reset(seed=3)
    while env.agents:
        obs, rewards, _, _, infos = env.step(knn(obs))

Their own randomness (Random's draws, k-means++ restarts) is seeded from each episode's seed.
``uavnes.evaluate`` runs them on the CLI's evaluation episodes with the CLI's seeds.
"""

from __future__ import annotations

import numpy as np

from . import _uavnes

__all__ = ["Baseline", "knn_fixed", "greedy", "random"]


class Baseline:
    """A baseline bound to ``env`` (a ``uavnes.ParallelEnv``)."""

    def __init__(self, name: str, env):
        core = getattr(env, "core", env)
        self._b = _uavnes.Baseline(name, core)
        self.env = env
        self.name = self._b.name
        self._agents = [f"uav_{i}" for i in range(core.n_agents)]

    def act_batch(self, observations=None) -> np.ndarray:
        """The fleet's actions as one float32 array (N × 3: v_x, v_y m/s, P W)."""
        return self._b.act()

    def __call__(self, observations=None) -> dict[str, np.ndarray]:
        a = self._b.act()
        return {agent: a[i] for i, agent in enumerate(self._agents)}

    def __repr__(self) -> str:
        return f"Baseline({self.name!r})"


def knn_fixed(env) -> Baseline:
    """KNN-Fixed: k-means of the users that need a UAV, each UAV matched to a centre by the
    cheapest assignment, flying there and hovering (re-clustered when a cell changes state)."""
    return Baseline("knn", env)


def greedy(env) -> Baseline:
    """QoS-Aware Greedy: every step each UAV in turn takes the move and power, among hover and
    a few headings at v_max, that covers the most users on the current channel."""
    return Baseline("greedy", env)


def random(env) -> Baseline:
    """Random: uniform actions within the limits."""
    return Baseline("random", env)
