"""The learner's MADDPG update in PyTorch, for `cargo bench -p uavnes-learner --bench maddpg`
to be read beside: the same sizes (N = 3, actor 45-64-64-3 with a tanh head, critic
144-128-128-1 on the joint observations and all actions), the same steps per update (target
actors and critics, N clipped critic steps on the PER-weighted TD loss, N actor steps through
the just-updated critics, Polyak targets, priorities), random batches, float32 on the CPU.

    python python/bench/maddpg_update_torch.py [--threads 1] [--seconds 3]
"""

from __future__ import annotations

import argparse
import copy
import time

import torch
from torch import nn

N, OBS, ACT, HID_A, HID_C = 3, 45, 3, 64, 128
X = N * OBS + N * ACT  # the critic's input: o_1..o_N, a_1..a_N
gamma, tau = 0.95, 0.01


def mlp(sizes, head):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        layers.append(nn.ReLU() if i < len(sizes) - 2 else head)
    return nn.Sequential(*layers)


actors = [mlp([OBS, HID_A, HID_A, ACT], nn.Tanh()) for _ in range(N)]
critics = [mlp([X, HID_C, HID_C, 1], nn.Identity()) for _ in range(N)]
t_actors = [copy.deepcopy(a) for a in actors]
t_critics = [copy.deepcopy(c) for c in critics]
a_opt = [torch.optim.Adam(a.parameters(), lr=1e-4) for a in actors]
c_opt = [torch.optim.Adam(c.parameters(), lr=1e-3) for c in critics]


def update(obs, act, rew, next_obs, w):
    """obs, next_obs: B × N × OBS; act: B × N × 3; rew: B × N; w: B."""
    b = obs.shape[0]
    flat_obs, flat_next = obs.reshape(b, -1), next_obs.reshape(b, -1)
    with torch.no_grad():
        a_next = torch.cat([t_actors[j](next_obs[:, j]) for j in range(N)], -1)
        x_next = torch.cat([flat_next, a_next], -1)
    x = torch.cat([flat_obs, act.reshape(b, -1)], -1)
    td = []
    for i in range(N):
        with torch.no_grad():
            y = rew[:, i] + gamma * t_critics[i](x_next).squeeze(-1)
        delta = critics[i](x).squeeze(-1) - y
        loss = (w * delta.pow(2)).mean()
        c_opt[i].zero_grad()
        loss.backward()
        nn.utils.clip_grad_norm_(critics[i].parameters(), 1.0)
        c_opt[i].step()
        td.append(delta.detach().abs())
        a_i = actors[i](obs[:, i])
        acts = [act[:, j] if j != i else a_i for j in range(N)]
        x_pi = torch.cat([flat_obs] + acts, -1)
        for p in critics[i].parameters():
            p.requires_grad_(False)
        actor_loss = -critics[i](x_pi).mean()
        a_opt[i].zero_grad()
        actor_loss.backward()
        for p in critics[i].parameters():
            p.requires_grad_(True)
        nn.utils.clip_grad_norm_(actors[i].parameters(), 0.5)
        a_opt[i].step()
    with torch.no_grad():
        for net, tgt in zip(actors + critics, t_actors + t_critics):
            for p, q in zip(net.parameters(), tgt.parameters()):
                q.lerp_(p, tau)
        return torch.stack(td).max(0).values + 1e-6


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"PyTorch {torch.__version__}, {torch.get_num_threads()} thread(s)")
    for b in (128, 256, 1024):
        batch = (torch.rand(b, N, OBS) * 2 - 1, torch.rand(b, N, ACT) * 2 - 1, torch.rand(b, N),
                 torch.rand(b, N, OBS) * 2 - 1, torch.ones(b))
        for _ in range(10):
            update(*batch)
        n, start = 0, time.perf_counter()
        while time.perf_counter() - start < args.seconds:
            update(*batch)
            n += 1
        ms = (time.perf_counter() - start) / n * 1e3
        print(f"batch {b}: {ms:.2f} ms/update ({n} updates)")


if __name__ == "__main__":
    main()
