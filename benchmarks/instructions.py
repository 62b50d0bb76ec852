"""Instructions per environment step, softsnake against Gymnasium's MuJoCo
Swimmer-v5, counted by valgrind's callgrind: a figure that, unlike wall time,
does not depend on what else the machine is doing.

    python benchmarks/instructions.py [--out benchmarks/instructions.md]

Each env runs twice in its own Python process under callgrind, with K1 and K2
steps (random actions; Swimmer-v5 with frame_skip = 5, one env through its
Python API; softsnake a BatchEnv of 64 snakes on one thread, default scene);
the difference of the two totals over the difference of the steps is the cost
of one step, start-up excluded. A second table counts the default scene with
`actuator = "compliant"` and its ratio to the default (kinematic) scene's.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from report import publish

N_SNAKES = 64


def run_steps(mode: str, k: int) -> None:
    if mode == "swimmer":
        import gymnasium as gym

        env = gym.make("Swimmer-v5", frame_skip=5)
        env.reset(seed=0)
        env.action_space.seed(0)
        acts = [env.action_space.sample() for _ in range(64)]
        for i in range(k):
            env.step(acts[i % 64])
        return
    import softsnake._core as core

    overrides = {"actuator": "compliant"} if mode == "compliant" else None
    b = core.BatchEnv(N_SNAKES, seed=0, num_threads=1, overrides=overrides)
    a = b.action_dim
    b.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 2, (64, N_SNAKES, a)).astype(np.uint8)
    for i in range(k):
        b.step(acts[i % 64])


def count(mode: str, k: int) -> int:
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={tmp}/cg.out", sys.executable, __file__,
             "--run", mode, str(k)],
            capture_output=True,
            text=True,
            check=True,
            # one thread everywhere: callgrind counts every thread's instructions,
            # and an idle BLAS pool's spinning would add a varying amount
            env={
                **os.environ,
                "SOFTSNAKE_NUM_THREADS": "1",
                "OPENBLAS_NUM_THREADS": "1",
                "OMP_NUM_THREADS": "1",
                "MKL_NUM_THREADS": "1",
                "PYTHONHASHSEED": "0",
            },
        )
    m = re.search(r"I\s+refs:\s+([\d,]+)", out.stderr)
    if m is None:
        raise RuntimeError(f"no instruction count in callgrind's output:\n{out.stderr[-2000:]}")
    return int(m.group(1).replace(",", ""))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", nargs=2, metavar=("MODE", "K"), help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args()
    if args.run:
        run_steps(args.run[0], int(args.run[1]))
        return 0
    rows = []
    modes = [("swimmer", (200, 1200), 1), ("softsnake", (20, 120), N_SNAKES), ("compliant", (20, 120), N_SNAKES)]
    for mode, (k1, k2), per in modes:
        c1, c2 = count(mode, k1), count(mode, k2)
        rows.append((mode, (c2 - c1) / ((k2 - k1) * per)))
    swim = rows[0][1]
    lines = [
        "Instructions per environment step (valgrind callgrind; control period 0.05 s, random actions):",
        "",
        "| env | instructions per env-step | Swimmer-v5 / this |",
        "| --- | ---: | ---: |",
        f"| Swimmer-v5 (MuJoCo, frame_skip 5, one env, Python API) | {swim:,.0f} | 1.0 |",
        f"| softsnake (BatchEnv of {N_SNAKES}, one thread, default scene) | {rows[1][1]:,.0f}"
        f" | {swim / rows[1][1]:.1f} |",
    ]
    lines += [
        "",
        "| scene | instructions per env-step | / default scene |",
        "| --- | ---: | ---: |",
        f"| default scene (kinematic) | {rows[1][1]:,.0f} | 1.00 |",
        f'| default scene, `actuator = "compliant"` | {rows[2][1]:,.0f} | {rows[2][1] / rows[1][1]:.2f} |',
    ]
    return publish("\n".join(lines), args.out)


if __name__ == "__main__":
    raise SystemExit(main())
