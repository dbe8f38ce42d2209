"""Trained actors in PyTorch: the decentralised actors μ_i of a run (the paper's MADDPG), built
from the run's safetensors checkpoint as read and checked by the Rust learner, and their
export to ONNX.

    actors = uavnes.torch.load_actors("runs/main")     # N modules: o_i -> tanh action
    policy = uavnes.torch.ActorPolicy(actors)            # PettingZoo actions, physical units
    print(uavnes.evaluate(policy, checkpoint="runs/main", name="maddpg-torch"))
"""

from __future__ import annotations

import os
import warnings
from typing import Sequence

import numpy as np
import torch
from torch import nn

from . import _uavnes

__all__ = ["Actor", "ActorPolicy", "load_actors", "export_onnx"]


class Actor(nn.Module):
    """μ_i: o_i -> a ∈ (−1, 1)³ through ReLU hidden layers and a tanh head (the Rust actor's
    layers and order). ``limits`` maps a onto (v_x, v_y) m/s and P W (eq. 26)."""

    def __init__(self, sizes: Sequence[int], v_max_mps: float, p_max_w: float):
        super().__init__()
        layers: list[nn.Module] = []
        for l in range(len(sizes) - 1):
            layers.append(nn.Linear(sizes[l], sizes[l + 1]))
            layers.append(nn.ReLU() if l < len(sizes) - 2 else nn.Tanh())
        self.net = nn.Sequential(*layers)
        self.v_max_mps = float(v_max_mps)
        self.p_max_w = float(p_max_w)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)

    def physical(self, a: torch.Tensor) -> torch.Tensor:
        """Eq. 26: (a_x v_max, a_y v_max, (a_P + 1)/2 P_max)."""
        scale = a.new_tensor([self.v_max_mps, self.v_max_mps, self.p_max_w / 2])
        shift = a.new_tensor([0.0, 0.0, self.p_max_w / 2])
        return a * scale + shift


def load_actors(run_dir: str | os.PathLike) -> list[Actor]:
    """The run's N actors, in evaluation mode, float32 on the CPU."""
    run = _uavnes.load_run(os.fspath(run_dir))
    core = _uavnes.Env.from_toml(run["config_toml"])
    (v_lo, _, _), (v_hi, _, p_hi) = core.action_bounds()
    actors = []
    for layers in run["actors"]:
        a = Actor(run["sizes"], v_hi, p_hi)
        linears = [m for m in a.net if isinstance(m, nn.Linear)]
        with torch.no_grad():
            for lin, (w, b) in zip(linears, layers):
                lin.weight.copy_(torch.from_numpy(np.asarray(w)))
                lin.bias.copy_(torch.from_numpy(np.asarray(b)))
        actors.append(a.eval())
    return actors


class ActorPolicy:
    """Decentralised execution: UAV i acts on its own o_i with μ_i, deterministically (no
    exploration noise), in physical units; a policy for ``env.step`` and ``uavnes.evaluate``."""

    def __init__(self, actors: Sequence[Actor], name: str = "maddpg-torch"):
        self.actors = list(actors)
        self.name = name
        self.agents = [f"uav_{i}" for i in range(len(self.actors))]

    @torch.no_grad()
    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        rows = [m.physical(m(x[i : i + 1]))[0] for i, m in enumerate(self.actors)]
        return torch.stack(rows).numpy()

    def __call__(self, observations: dict) -> dict:
        obs = np.stack([observations[a] for a in self.agents])
        a = self.act_batch(obs)
        return {agent: a[i] for i, agent in enumerate(self.agents)}


def export_onnx(run_dir: str | os.PathLike, out_dir: str | os.PathLike) -> list[str]:
    """Writes ``actor_<i>.onnx`` per UAV into ``out_dir``: input ``obs`` (batch × |o_i|,
    float32), output ``action`` (batch × 3, the tanh action a of eq. 26). Returns the paths."""
    actors = load_actors(run_dir)
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for i, a in enumerate(actors):
        path = os.path.join(os.fspath(out_dir), f"actor_{i}.onnx")
        x = torch.zeros(1, a.net[0].in_features)
        with warnings.catch_warnings():
            # The TorchScript exporter on purpose: it needs no onnxscript, and an MLP needs
            # nothing the newer one adds.
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                a,
                (x,),
                path,
                input_names=["obs"],
                output_names=["action"],
                dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}},
                dynamo=False,
            )
        paths.append(path)
    return paths
