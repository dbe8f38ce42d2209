"""MAPPO on uavnes, CleanRL-style: one file, read top to bottom.

A shared Gaussian actor on each UAV's own o_i (decentralised execution) and a centralised value
V(s, i) on the global state and the agent's id (centralised training), trained with PPO's
clipped objective and GAE (Yu et al. 2022, "The Surprising Effectiveness of PPO in Cooperative
Multi-Agent Games"). Rollouts come from `uavnes.VecEnv`: every env runs whole episodes of T
steps in lockstep, so a rollout of T steps ends every episode and nothing is bootstrapped
across a time limit. At the end the policy (its mean action, no noise) is evaluated with our
baselines on the CLI's evaluation episodes.

Why a CleanRL-style script rather than BenchMARL or TorchRL: it needs nothing beyond PyTorch
(BenchMARL adds TorchRL, TensorDict and Hydra, whose releases are pinned to PyTorch's), so it
installs wherever torch does, and the whole algorithm reads in one file. Over seven seeds at
400 000 env steps it reaches 58.0 ± 1.8 % coverage, 0.170 reward per step (docs/experiments.md,
§9.2): above MADDPG's reward, at the same coverage.

    pip install ./python torch
    python python/examples/mappo.py --env-steps 400000
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from torch import nn

import uavnes

p = argparse.ArgumentParser()
p.add_argument("--env-steps", type=int, default=400_000, help="environment steps in all")
p.add_argument("--num-envs", type=int, default=16)
p.add_argument("--seed", type=int, default=1)
p.add_argument("--eval-episodes", type=int, default=15)
p.add_argument("--out", help="also write the evaluation's rows here (JSON)")
args = p.parse_args()

# Hyperparameters, each named once.
gamma = 0.99  # γ, discount
gae_lambda = 0.95  # λ of GAE
lr = 3e-4  # Adam step size of actor and value
epochs = 4  # PPO epochs per rollout
minibatches = 8
clip_eps = 0.2  # ε of the clipped ratio
vf_coef = 0.5  # weight of the value loss
max_grad_norm = 0.5
hidden = 64

torch.manual_seed(args.seed)
np.random.seed(args.seed)
envs = uavnes.VecEnv(args.num_envs, seed=args.seed, state=True)
E, N, T = envs.num_envs, envs.n_agents, envs.max_steps
obs_len, state_len = envs.obs_len, envs.state_len
lo, hi = uavnes.parallel_env().action_space("uav_0").low, uavnes.parallel_env().action_space("uav_0").high
a_scale, a_shift = torch.tensor((hi - lo) / 2), torch.tensor((hi + lo) / 2)


def mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, hidden), nn.Tanh(), nn.Linear(hidden, hidden), nn.Tanh(),
                         nn.Linear(hidden, n_out))


actor = mlp(obs_len, 3)  # mean of a ∈ [−1, 1]³ (then mapped onto the action box)
log_std = nn.Parameter(torch.full((3,), -0.5))
critic = mlp(state_len + N, 1)  # V(s, one-hot i)
params = list(actor.parameters()) + [log_std] + list(critic.parameters())
opt = torch.optim.Adam(params, lr=lr, eps=1e-5)
eye = torch.eye(N)


def value(state: torch.Tensor) -> torch.Tensor:
    """V(s, i) for every agent: (..., |s|) -> (..., N)."""
    s = state.unsqueeze(-2).expand(*state.shape[:-1], N, state_len)
    ids = eye.expand(*state.shape[:-1], N, N)
    return critic(torch.cat([s, ids], -1)).squeeze(-1)


iterations = max(1, args.env_steps // (E * T))
print(f"MAPPO: {iterations} rollouts of {E} envs × {T} steps, {N} UAVs")
start = time.time()
obs = torch.from_numpy(envs.reset().copy())
state = torch.from_numpy(envs.state.copy())
for it in range(iterations):
    b_obs = torch.zeros(T, E, N, obs_len)
    b_state = torch.zeros(T, E, state_len)
    b_act = torch.zeros(T, E, N, 3)
    b_logp = torch.zeros(T, E, N)
    b_rew = torch.zeros(T, E, N)
    b_val = torch.zeros(T, E, N)
    for t in range(T):
        with torch.no_grad():
            dist = torch.distributions.Normal(actor(obs), log_std.exp())
            a = dist.sample()
            b_obs[t], b_state[t], b_act[t] = obs, state, a
            b_logp[t], b_val[t] = dist.log_prob(a).sum(-1), value(state)
        env_a = (a.clamp(-1, 1) * a_scale + a_shift).numpy().astype(np.float32)
        o, r, truncated = envs.step(env_a)
        b_rew[t] = torch.from_numpy(r).float()
        obs, state = torch.from_numpy(o.copy()), torch.from_numpy(envs.state.copy())
    assert truncated.all(), "the rollout ends every episode"
    # GAE over the episode; V after the last step is 0 (the episode ended).
    adv = torch.zeros(T, E, N)
    last = torch.zeros(E, N)
    for t in reversed(range(T)):
        next_v = b_val[t + 1] if t + 1 < T else torch.zeros(E, N)
        delta = b_rew[t] + gamma * next_v - b_val[t]
        last = delta + gamma * gae_lambda * last
        adv[t] = last
    ret = adv + b_val
    # Flatten (t, env) into samples; every sample carries all N agents.
    f_obs, f_state = b_obs.reshape(-1, N, obs_len), b_state.reshape(-1, state_len)
    f_act, f_logp = b_act.reshape(-1, N, 3), b_logp.reshape(-1, N)
    f_adv, f_ret = adv.reshape(-1, N), ret.reshape(-1, N)
    n = f_obs.shape[0]
    for _ in range(epochs):
        for idx in torch.randperm(n).chunk(minibatches):
            dist = torch.distributions.Normal(actor(f_obs[idx]), log_std.exp())
            logp = dist.log_prob(f_act[idx]).sum(-1)
            ratio = (logp - f_logp[idx]).exp()
            mb_adv = f_adv[idx]
            mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
            pg = -torch.min(ratio * mb_adv, ratio.clamp(1 - clip_eps, 1 + clip_eps) * mb_adv).mean()
            v_loss = 0.5 * (value(f_state[idx]) - f_ret[idx]).pow(2).mean()
            opt.zero_grad()
            (pg + vf_coef * v_loss).backward()
            nn.utils.clip_grad_norm_(params, max_grad_norm)
            opt.step()
    if it % max(1, iterations // 10) == 0 or it == iterations - 1:
        steps = (it + 1) * E * T
        print(f"rollout {it + 1}/{iterations}: {steps} env-steps, reward/step "
              f"{b_rew.mean():.4f}, {steps / (time.time() - start):.0f} env-steps/s")


class MeanPolicy:
    """Decentralised execution: μ(o_i), no noise, mapped onto the action box."""

    name = "mappo"

    @torch.no_grad()
    def act_batch(self, o: np.ndarray) -> np.ndarray:
        a = actor(torch.from_numpy(o)).clamp(-1, 1) * a_scale + a_shift
        return a.numpy().astype(np.float32)


# Evaluated on the run seed's evaluation episodes, as `uavnes train --seed S` evaluates.
evaluation = uavnes.evaluate(MeanPolicy(), episodes=args.eval_episodes, seed=args.seed)
print(evaluation)
if args.out:
    with open(args.out, "w") as f:
        json.dump(evaluation.rows, f, indent=1)
