"""``uavnes eval`` from Python: a policy and our baselines on the same evaluation episodes
(common random numbers; seeds of the run seed, disjoint from training), in the CLI's table.

A policy is any callable ``policy(observations) -> actions`` over PettingZoo dicts (agent ->
o_i, agent -> (v_x, v_y, P)); if it has ``act_batch(obs)`` (float32 N × |o_i| -> N × 3) that
is used instead, and ``reset(seed)`` is called at each episode's start when it has one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from . import _uavnes
from .baselines import Baseline
from .env import _core

__all__ = ["evaluate", "Evaluation"]


@dataclass
class Evaluation:
    """The table (``str(evaluation)`` is what ``uavnes eval`` prints) and its figures."""

    table: str
    rows: list[dict] = field(default_factory=list)

    def __getitem__(self, policy: str) -> dict:
        for r in self.rows:
            if r["policy"] == policy:
                return r
        raise KeyError(policy)

    def __str__(self) -> str:
        return self.table


class _ArrayPolicy:
    """A dict policy seen as N × |o_i| -> N × 3 arrays, the form the Rust evaluation calls."""

    def __init__(self, policy, n_agents: int):
        self.policy = policy
        self.agents = [f"uav_{i}" for i in range(n_agents)]
        self.batch = getattr(policy, "act_batch", None)

    def reset(self, seed: int):
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.batch is not None:
            a = self.batch(obs)
        else:
            out = self.policy({agent: obs[i] for i, agent in enumerate(self.agents)})
            a = [out[agent] for agent in self.agents]
        return np.ascontiguousarray(np.asarray(a, dtype=np.float32).reshape(len(self.agents), 3))


def _core_of(env, config, overrides, preset, checkpoint_run):
    if checkpoint_run is not None:
        if config is not None or preset is not None:
            raise ValueError("with checkpoint the run's own config is used")
        return _uavnes.Env.from_toml(checkpoint_run["config_toml"])
    if env is not None:
        if config is not None or overrides or preset is not None:
            raise ValueError("give env or a config, not both")
        return _uavnes.Env.from_toml(getattr(env, "core", env).config_toml)
    return _core(config, preset, overrides)


def evaluate(
    policy: Callable | str | Sequence | None = None,
    episodes: int | None = None,
    seed: int | None = None,
    *,
    name: str | None = None,
    env=None,
    config: str | os.PathLike | None = None,
    overrides: Mapping[str, Any] | None = None,
    preset: str | None = None,
    checkpoint: str | os.PathLike | None = None,
    baselines: bool = True,
) -> Evaluation:
    """Evaluates ``policy`` (first row, named ``name``) and, with ``baselines``, Random,
    KNN-Fixed, QoS-Aware Greedy and All-Cell-ON, on evaluation episodes ``0..episodes`` of
    ``seed``: the numbers ``uavnes eval --episodes E --seed S`` prints for the same config.

    ``policy`` may also be a baseline's name, a :class:`uavnes.baselines.Baseline` (evaluated
    as ours is), ``"maddpg"`` with ``checkpoint`` (the trained run, in Rust), or a list of
    these. The config is ``env``'s (or a baseline's env's), else the run's with
    ``checkpoint``, else ``config``/``preset``/``overrides`` over the default scenario.
    ``episodes`` defaults to the config's ``train.eval_episodes``; ``seed`` to the run's seed
    with ``checkpoint``, else 1.
    """
    run = _uavnes.load_run(os.fspath(checkpoint)) if checkpoint is not None else None
    policies = list(policy) if isinstance(policy, (list, tuple)) else ([] if policy is None else [policy])
    if env is None:
        bound = [p.env for p in policies if isinstance(p, Baseline)]
        env = bound[0] if bound else None
    core = _core_of(env, config, overrides, preset, run)
    if episodes is None:
        episodes = core.eval_episodes
    if seed is None:
        seed = run["run_seed"] if run is not None else 1
    entries: list = []
    for i, p in enumerate(policies):
        if isinstance(p, str):
            entries.append(p)
        elif isinstance(p, Baseline):
            entries.append(p.name)
        elif callable(p) or hasattr(p, "act_batch"):
            label = name if (name and i == 0) else getattr(p, "name", None) or f"policy{i}"
            entries.append((str(label), _ArrayPolicy(p, core.n_agents)))
        else:
            raise ValueError(f"not a policy: {p!r} (a callable, a baseline or a name)")
    if baselines:
        entries += [b for b in _uavnes.BASELINES if b not in entries]
    text, rows = _uavnes.evaluate(entries, int(episodes), int(seed), core, os.fspath(checkpoint) if checkpoint else None)
    return Evaluation(text, rows)
