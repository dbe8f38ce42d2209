"""Environment steps per second from Python: the PettingZoo path (one env, dict actions) and
VecEnv (1, 16, 64 envs; 1 and 2 threads), random actions drawn beforehand so that only the
environment and the crossing into Rust are timed. Compare with `cargo bench -p uavnes-envsim`
(env/step and vec_env/step_16: the Rust step without Python) on the same machine.

    python python/bench/env_speed.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import uavnes


def timed(fn, seconds: float) -> float:
    """Calls of fn per second over about `seconds` (after a warm-up of a tenth of it)."""
    end = time.perf_counter() + seconds / 10
    while time.perf_counter() < end:
        fn()
    n, start = 0, time.perf_counter()
    end = start + seconds
    while (now := time.perf_counter()) < end:
        for _ in range(100):
            fn()
        n += 100
    return n / (now - start)


def parallel_env_rate(seconds: float) -> float:
    env = uavnes.parallel_env()
    env.reset(seed=0)
    space = env.action_space("uav_0")
    rng = np.random.default_rng(0)
    pool = [
        {a: rng.uniform(space.low, space.high).astype(np.float32) for a in env.possible_agents}
        for _ in range(256)
    ]
    i = 0

    def step():
        nonlocal i
        env.step(pool[i % 256])
        i += 1
        if not env.agents:
            env.reset()

    return timed(step, seconds)


def vec_env_rate(num_envs: int, threads: int, seconds: float) -> float:
    v = uavnes.VecEnv(num_envs, threads=threads)
    v.reset()
    rng = np.random.default_rng(0)
    lo = np.array([-20, -20, 0], np.float32)
    hi = np.array([20, 20, 1], np.float32)
    pool = rng.uniform(lo, hi, size=(16, num_envs, v.n_agents, 3)).astype(np.float32)
    i = 0

    def step():
        nonlocal i
        v.step(pool[i % 16])
        i += 1

    return timed(step, seconds) * num_envs


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args()
    print(f"{'path':<32} {'env-steps/s':>12}")
    print(f"{'parallel_env (PettingZoo)':<32} {parallel_env_rate(args.seconds):>12,.0f}")
    for e in (1, 16, 64):
        for t in (1, 2):
            if e == 1 and t == 2:
                continue
            r = vec_env_rate(e, t, args.seconds)
            print(f"{f'VecEnv {e} envs, {t} thread(s)':<32} {r:>12,.0f}")


if __name__ == "__main__":
    main()
