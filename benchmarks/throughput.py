"""Environment throughput: env-steps/s of the softsnake batch against batch size and
thread count, beside Gymnasium's MuJoCo Swimmer-v5 (a planar swimming snake) at the
same control period, all in one run.

    python benchmarks/throughput.py [--seconds 2] [--out benchmarks/throughput.md]

Random actions; one control period is 0.05 s of simulated time for both (Swimmer-v5
with frame_skip = 5, its 0.01 s timestep times 5; softsnake with its default physics,
one 50 ms implicit step per control period). Swimmer-v5 runs one environment in one
process (its usual use, and what a vector of them costs per core). The last rows
step the Stable-Baselines3 VecEnv (`softsnake.sb3.SoftSnakeVecEnv`, the infos
included): what PPO sees. "2 spin" is two threads with `spin_wait` (helpers that
spin between steps instead of sleeping).

A second table times the SB3 VecEnv's step (step_async + step_wait) when other
work runs between steps, as a learner's policy does in training: about 300 us of
numpy matrix products per step, the environment's time per step with one thread,
two threads of rayon's pool (its workers fall asleep in the gap and must be woken)
and two spinning threads.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np
from report import publish

import softsnake._core as core


def _rate(step, num_envs: int, action_dim: int, seconds: float) -> float:
    """Environment steps per second of ``step`` with random valve actions, for ``seconds``."""
    actions = np.random.default_rng(0).integers(0, 2, (64, num_envs, action_dim)).astype(np.uint8)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step(actions[steps % 64])
        steps += 1
    return steps * num_envs / (time.perf_counter() - t0)


def softsnake_rate(num_envs: int, num_threads: int | None, seconds: float, spin: bool = False) -> float:
    b = core.BatchEnv(num_envs, seed=0, num_threads=num_threads)
    b.spin_wait = spin
    a = b.action_dim
    b.reset(seed=0)
    return _rate(b.step, num_envs, a, seconds)


def sb3_rate(num_envs: int, num_threads: int | None, seconds: float, spin: bool = False) -> float:
    from softsnake.sb3 import SoftSnakeVecEnv

    env = SoftSnakeVecEnv(num_envs=num_envs, seed=0, num_threads=num_threads, spin_wait=spin)
    env.reset()
    return _rate(env.step, num_envs, env.action_space.shape[0], seconds)


def sb3_step_with_gap(num_threads: int, spin: bool, info_terms: bool, steps: int = 2000) -> float:
    """Mean time (us) of the VecEnv's step with ~300 us of other work between steps."""
    from softsnake.sb3 import SoftSnakeVecEnv

    env = SoftSnakeVecEnv(num_envs=32, seed=0, num_threads=num_threads, spin_wait=spin, info_reward_terms=info_terms)
    env.reset()
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 2, (64, 32, env.action_space.shape[0]))
    w = rng.standard_normal((128, 128))
    x = rng.standard_normal((32, 128))
    # calibrate the stand-in for the policy to about 300 us
    t0 = time.perf_counter()
    for _ in range(50):
        x = np.tanh(x @ w) * 0.5
    per = (time.perf_counter() - t0) / 50
    reps = max(1, int(round(300e-6 / per)))
    total = 0.0
    for k in range(steps):
        for _ in range(reps):
            x = np.tanh(x @ w) * 0.5
        t0 = time.perf_counter()
        env.step(actions[k % 64])
        total += time.perf_counter() - t0
    return total / steps * 1e6


def swimmer_rate(seconds: float) -> float | None:
    try:
        import gymnasium as gym

        env = gym.make("Swimmer-v5", frame_skip=5)
    except Exception as e:  # mujoco not installed
        print(f"Swimmer-v5 unavailable: {e}")
        return None
    env.reset(seed=0)
    env.action_space.seed(0)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=2.0, help="measuring time per cell")
    p.add_argument("--out", type=Path, default=None, help="write the table (Markdown) here")
    args = p.parse_args()
    cores = os.cpu_count() or 1
    swim = swimmer_rate(args.seconds)
    rows = []
    variants = [(1, False), (2, False), (2, True)]
    for n in [1, 8, 64, 512, 4096]:
        for threads, spin in variants:
            if threads > cores:
                continue
            rate = softsnake_rate(n, threads, args.seconds, spin)
            rows.append(("softsnake (straight, N = 5)", n, threads, spin, rate))
    for n in [32]:
        for threads, spin in variants:
            if threads <= cores:
                rate = sb3_rate(n, threads, args.seconds, spin)
                rows.append(("SoftSnakeVecEnv (SB3, straight)", n, threads, spin, rate))
    gap_rows = []
    for threads, spin in variants:
        if threads <= cores:
            for info_terms in [True, False]:
                gap_rows.append((threads, spin, info_terms, sb3_step_with_gap(threads, spin, info_terms)))
    lines = [
        f"Machine: {platform.processor() or platform.machine()}, {cores} cores (load average"
        f" {os.getloadavg()[0]:.1f} at the end); random actions; control period 0.05 s; softsnake physics_dt 0.05 s.",
        "",
        "| env | batch | threads | env-steps/s | per thread | x Swimmer-v5 per core |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    if swim is not None:
        lines.append(f"| Swimmer-v5 (MuJoCo, frame_skip 5) | 1 | 1 | {swim:,.0f} | {swim:,.0f} | 1.0 |")
    for name, n, threads, spin, r in rows:
        ratio = f"{r / threads / swim:.1f}" if swim else "n/a"
        t = f"{threads} spin" if spin else str(threads)
        lines.append(f"| {name} | {n} | {t} | {r:,.0f} | {r / threads:,.0f} | {ratio} |")
    lines += [
        "",
        "SB3 VecEnv of 32 snakes with about 300 us of other work (numpy) between steps:",
        "",
        "| threads | reward_terms in infos | us per VecEnv step | us per snake |",
        "| ---: | --- | ---: | ---: |",
    ]
    for threads, spin, info_terms, us in gap_rows:
        t = f"{threads} spin" if spin else str(threads)
        lines.append(f"| {t} | {'yes' if info_terms else 'no'} | {us:.1f} | {us / 32:.2f} |")
    return publish("\n".join(lines), args.out)


if __name__ == "__main__":
    raise SystemExit(main())
