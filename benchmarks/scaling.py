"""Scaling: cost per step against the number of links N, and throughput against batch
size and thread count (parallel efficiency).

    python benchmarks/scaling.py [--out benchmarks] [--seconds 1.0]

1. Cost per step (wall time / solver steps of one rollout on one thread, the best of
   five) for N = 5 to 64 links (paper_simulation with n_links = N, the Eq. 21 gait with
   one wave per body), implicit (tanh and exact Coulomb, dt 1 ms) and rk4 (dt 0.1 ms).
   A least-squares fit ``cost = a + b N`` and the exponent of a log-log fit (1: linear).
2. ``rollout_many``: 64 rollouts of 10 s (the valve gait, implicit, 1 ms) on 1 and 2
   threads, and ``softsnake._core.BatchEnv`` (the environment core: one 50 ms implicit
   step per control period) against batch size on 1 and 2 threads. Parallel
   efficiency = rate on 2 threads / (2 x rate on 1 thread).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import softsnake as ss

sys.path.insert(0, str(Path(__file__).resolve().parent))
from throughput import softsnake_rate  # noqa: E402

NS = [5, 8, 12, 16, 24, 32, 48, 64]
SOLVERS = [("implicit", "tanh", 1e-3), ("implicit", "coulomb", 1e-3), ("rk4", "tanh", 1e-4)]


def cost_per_step(n: int, solver: str, law: str, dt: float, duration: float) -> float:
    model = ss.SnakeModel.paper_simulation().replace(n_links=n, friction=law)
    best = np.inf
    for _ in range(5):
        t0 = time.perf_counter()
        tr = ss.rollout(model, ss.Serpentine(), duration=duration, dt=dt, solver=solver, record_dt=duration)
        best = min(best, (time.perf_counter() - t0) / tr.steps)
    return best


def fit(ns: list[int], costs: list[float]) -> dict:
    b, a = np.polyfit(ns, costs, 1)
    exponent = np.polyfit(np.log(ns), np.log(costs), 1)[0]
    pred = a + b * np.asarray(ns)
    return {"a": float(a), "b": float(b), "exponent": float(exponent),
            "max_rel_residual": float(np.max(np.abs(pred - costs) / costs))}


def rollout_many_rate(threads: int, count: int = 64, duration: float = 10.0) -> float:
    model = ss.SnakeModel.paper_simulation()
    gaits = [ss.SquareWaveValves(frequency=0.3 + 0.02 * i) for i in range(count)]
    best = np.inf
    for _ in range(2):
        t0 = time.perf_counter()
        ss.rollout_many(model, gaits, duration=duration, num_threads=threads)
        best = min(best, time.perf_counter() - t0)
    return count * duration / best  # simulated seconds per wall second


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    p.add_argument("--seconds", type=float, default=1.0, help="measuring time per BatchEnv cell")
    p.add_argument("--duration", type=float, default=2.0, help="simulated seconds per N-scaling rollout")
    args = p.parse_args(argv)
    t_start = time.perf_counter()
    load = os.getloadavg()[0]
    out: dict = {"n_scaling": {}, "fits": {}, "rollout_many": {}, "batch": []}
    for solver, law, dt in SOLVERS:
        key = f"{solver} {law} dt {dt * 1e3:g} ms"
        costs = [cost_per_step(n, solver, law, dt, args.duration) for n in NS]
        out["n_scaling"][key] = costs
        out["fits"][key] = fit(NS, costs)
        print(key, [f"{c * 1e6:.2f}" for c in costs], flush=True)
    for threads in (1, 2):
        out["rollout_many"][threads] = rollout_many_rate(threads)
    for n in (1, 8, 64, 512, 4096):
        r1 = softsnake_rate(n, 1, args.seconds)
        r2 = softsnake_rate(n, 2, args.seconds)
        out["batch"].append({"num_envs": n, "rate1": r1, "rate2": r2, "efficiency": r2 / (2 * r1)})
        print(out["batch"][-1], flush=True)
    wall = time.perf_counter() - t_start
    out["meta"] = {"machine": f"{platform.machine()}, {os.cpu_count()} cores", "load_average_at_start": load,
                   "wall": wall}
    lines = ["# Scaling", "", f"`python benchmarks/scaling.py`: {out['meta']['machine']}, load average "
             f"{load:.1f} when it started (the machine is shared: the 2-thread figures are pessimistic), "
             f"{wall:.0f} s.", "", "## Cost per step against the number of links N (one thread)", "",
             "| N | " + " | ".join(f"{k} (us)" for k in out["n_scaling"]) + " |",
             "| ---: | " + " | ".join("---:" for _ in out["n_scaling"]) + " |"]
    for i, n in enumerate(NS):
        lines.append(f"| {n} | " + " | ".join(f"{c[i] * 1e6:.2f}" for c in out["n_scaling"].values()) + " |")
    lines += ["", "| solver | fit a + b N: a (us) | b (us per link) | worst residual | log-log exponent |",
              "| --- | ---: | ---: | ---: | ---: |"]
    for k, f in out["fits"].items():
        lines.append(f"| {k} | {f['a'] * 1e6:.2f} | {f['b'] * 1e6:.3f} | {100 * f['max_rel_residual']:.0f} % "
                     f"| {f['exponent']:.2f} |")
    rm = out["rollout_many"]
    lines += ["", "## Batches: rollout_many and the environment core", "",
              f"`rollout_many`, 64 valve-gait rollouts of 10 s (implicit, 1 ms): {rm[1]:,.0f} simulated s per s on "
              f"1 thread, {rm[2]:,.0f} on 2 (parallel efficiency {100 * rm[2] / (2 * rm[1]):.0f} %).", "",
              "`BatchEnv` (the straight scene: one 50 ms implicit step per 0.05 s control period, random valves):", "",
              "| batch | env-steps/s, 1 thread | 2 threads | parallel efficiency |", "| ---: | ---: | ---: | ---: |"]
    for r in out["batch"]:
        lines.append(f"| {r['num_envs']} | {r['rate1']:,.0f} | {r['rate2']:,.0f} | {100 * r['efficiency']:.0f} % |")
    text = "\n".join(lines) + "\n"
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "scaling.md").write_text(text)
    (args.out / "scaling.json").write_text(json.dumps(out, indent=1) + "\n")
    plot(out, args.out / "scaling.png")
    return 0


def plot(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for i, (k, costs) in enumerate(out["n_scaling"].items()):
        f = out["fits"][k]
        a1.plot(NS, np.asarray(costs) * 1e6, "o", color=f"C{i}", label=f"{k} (exponent {f['exponent']:.2f})")
        a1.plot(NS, (f["a"] + f["b"] * np.asarray(NS)) * 1e6, "-", color=f"C{i}", lw=0.8)
    a1.set_xlabel("links N")
    a1.set_ylabel("wall time per step (us)")
    a1.set_title("cost per step against N (lines: least-squares a + b N)")
    a1.legend(fontsize=7)
    a1.grid(alpha=0.3)
    b = out["batch"]
    x = [r["num_envs"] for r in b]
    a2.semilogx(x, [r["rate1"] for r in b], "o-", label="1 thread")
    a2.semilogx(x, [r["rate2"] for r in b], "s-", label="2 threads")
    a2.set_xlabel("batch size")
    a2.set_ylabel("env-steps per second")
    a2.set_title("BatchEnv throughput")
    a2.legend()
    a2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
