"""Speed-up of the distributed sweep (softsnake.sweep) on this machine: the paper's
Fig. 17 grid (56 x 31 rollouts of 30 s, implicit, dt = 10 ms) in one process on 1
and 2 threads and as Ray tasks on a local Ray instance of 1 and 2 workers (one
CPU, one thread per task), every result checked bit for bit against the
1-thread run; then the per-rollout cost and what the grid at ten times the
resolution (551 x 301) would take on k machines.

    python benchmarks/ray_sweep.py                  # the Fig. 17 grid, chunks of 64
    python benchmarks/ray_sweep.py --scale 2 --chunk-size 128

One local Ray instance of 2 CPUs runs both Ray cases (1 worker: each task holds
both CPUs and runs one thread, so one task runs at a time; 2 workers: one CPU
each). Its workers are warmed up first (process start, ``import softsnake``), so
the times are those of the sweep itself. The runs alternate for ``--repeats``
rounds and the minimum of each is quoted: the machine may be shared, so compare
the ratios of one run, not absolute times across runs.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import ray

from softsnake import ray_util
from softsnake import sweep as sw


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scale", type=int, default=1, help="Fig. 17 grid resolution factor")
    p.add_argument("--chunk-size", type=int, default=64)
    p.add_argument("--repeats", type=int, default=3, help="rounds over all runs; the minimum of each is quoted")
    p.add_argument("--machines", type=int, nargs="+", default=[1, 4, 16, 64])
    args = p.parse_args(argv)
    axes = sw.fig17_axes(args.scale)
    points = sw.grid({k: [float(v) for v in vals] for k, vals in axes.items()})
    n = len(points)
    settings = sw.Settings()
    tasks = -(-n // args.chunk_size)
    print(f"grid {len(axes['frequency'])} x {len(axes['pressure'])} = {n} rollouts, {settings}")
    print(f"load average before: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    ray_util.init(num_cpus=2)
    # warm up both workers (process start, import softsnake)
    sw.sweep(points[:2], settings=sw.Settings(duration=1.0, transient=0.0), chunk_size=1, use_ray=True)
    runs = {
        "one process, rollout_many on 1 thread": lambda: sw.sweep(
            points, settings=settings, chunk_size=n, num_threads=1
        ),
        "one process, rollout_many on 2 threads": lambda: sw.sweep(
            points, settings=settings, chunk_size=n, num_threads=2
        ),
        # a task that holds both CPUs and runs 1 thread: one worker at a time
        f"Ray, 1 worker, {tasks} tasks of {args.chunk_size}": lambda: sw.sweep(
            points, settings=settings, chunk_size=args.chunk_size, use_ray=True, cpus_per_task=2, num_threads=1
        ),
        f"Ray, 2 workers, {tasks} tasks of {args.chunk_size}": lambda: sw.sweep(
            points, settings=settings, chunk_size=args.chunk_size, use_ray=True, cpus_per_task=1
        ),
    }
    times: dict[str, list[float]] = {k: [] for k in runs}
    same: dict[str, bool] = dict.fromkeys(runs, True)
    ref = None
    for _ in range(args.repeats):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            got = fn()
            times[name].append(time.perf_counter() - t0)
            ref = got if ref is None else ref
            same[name] &= bool(np.array_equal(got.view(np.uint64), ref.view(np.uint64)))
    ray.shutdown()
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print()
    names = list(runs)
    best = {k: min(v) for k, v in times.items()}
    t1 = best[names[0]]
    print(
        f"| run | wall (s), min of {args.repeats} | all rounds (s) | speed-up over 1 thread | ms per rollout "
        "| bit-identical |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    for name in names:
        t = best[name]
        rounds = ", ".join(f"{x:.1f}" for x in times[name])
        print(f"| {name} | {t:.2f} | {rounds} | {t1 / t:.2f} | {1e3 * t / n:.2f} | {'yes' if same[name] else 'NO'} |")
    ray1, ray2 = best[names[2]], best[names[3]]
    cost = ray1 / n  # one rollout as part of a Ray task, on one core, task overhead included
    big = sw.fig17_axes(10)
    nbig = len(big["frequency"]) * len(big["pressure"])
    print()
    print(f"per-rollout cost: {1e3 * t1 / n:.2f} ms on one thread in one process, {1e3 * cost:.2f} ms as a Ray task")
    print(f"speed-up of 2 Ray workers over 1: {ray1 / ray2:.2f} (parallel efficiency {50 * ray1 / ray2:.0f} %)")
    print(
        f"the 10x grid ({len(big['frequency'])} x {len(big['pressure'])} = {nbig} rollouts) is "
        f"{nbig * cost / 3600:.2f} core-hours; the chunks are independent (a task sends its points and "
        "returns 4 floats per point), so k machines of c free cores take about:"
    )
    print()
    print("| machines k | cores each c | wall time |")
    print("| --- | --- | --- |")
    for k in args.machines:
        for c in (2, 16):
            sec = nbig * cost / (k * c)
            print(f"| {k} | {c} | {sec / 60:.1f} min |" if sec >= 60 else f"| {k} | {c} | {sec:.0f} s |")
    return 0 if all(same.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
