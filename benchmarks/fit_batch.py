"""Wall time of the system-identification fit against the number of candidates
per batch, and against simulating one candidate at a time.

The recording is the synthetic one of the tests (30 s, 15 fps, 1 mm marker
noise, 5 dropped frames, seed 0); every fit starts from the nominal
paper_robot. For each CMA-ES population size the fit runs with the candidates
of a generation simulated in one ``rollout_models`` batch; for the default size
it also runs with each candidate simulated by itself, one after the other.

    python benchmarks/fit_batch.py --out benchmarks/fit_batch.md
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import softsnake as ss
from softsnake.tools import fit_model
from softsnake.tools.fit import Parametrisation
from softsnake.tools.synthetic import example_truth, identification_schedule, synthesize


def throughput(models, sched, one_at_a_time: bool, threads: int | None) -> float:
    """Simulated 30 s rollouts per second at the fit's coarse step."""
    t0 = time.perf_counter()
    if one_at_a_time:
        for m in models:
            ss.rollout(m, sched, 30.0, dt=0.01, record_dt=1 / 15)
    else:
        ss.rollout_models(models, sched, 30.0, dt=0.01, record_dt=1 / 15, num_threads=threads)
    return len(models) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--popsizes", default="4,8,16,32")
    ap.add_argument("--threads", type=int, default=None, help="threads of a batch (default: all cores)")
    ap.add_argument("--out", help="write the table as markdown here")
    args = ap.parse_args()
    truth = example_truth()
    sched = identification_schedule(5, 30.0)
    rec = synthesize(truth, sched, 30.0, seed=0)
    tv = Parametrisation(truth).values_by_name()
    rows = []

    def run(popsize: int, one: bool) -> None:
        res = fit_model(
            rec,
            sched,
            ss.SnakeModel.paper_robot(),
            popsize=popsize,
            seed=1,
            num_threads=args.threads,
            one_at_a_time=one,
        )
        err = {n: 100 * abs(res.values[n] / tv[n] - 1) for n in ("mu_t", "mu_n", "tau1", "tau2")}
        off = max(abs(res.values[f"segment_offset[{j}]"] - tv[f"segment_offset[{j}]"]) for j in range(4))
        rows.append(
            (
                popsize,
                "one at a time" if one else "batch",
                res.evaluations,
                res.batches,
                res.wall_seconds,
                res.sim_seconds,
                max(err["mu_t"], err["mu_n"]),
                max(err["tau1"], err["tau2"]),
                off,
                100 * res.residuals["com_error_max_frac"],
                100 * res.residuals["shape_rms_frac"],
            )
        )
        print(rows[-1], flush=True)

    for p in [int(x) for x in args.popsizes.split(",")]:
        run(p, False)
    run(16, True)
    models = [ss.SnakeModel.paper_robot().replace(mu_n=0.6 + 0.002 * i) for i in range(32)]
    tp_batch = throughput(models, sched, False, args.threads)
    tp_one = throughput(models, sched, True, None)
    lines = [
        f"Fit wall time against candidates per batch ({os.cpu_count()} cores, "
        f"threads {args.threads or 'all'}; `python benchmarks/fit_batch.py`)",
        "",
        "| CMA-ES candidates per batch | simulation | simulations | batches | wall (s) | simulating (s) "
        "| friction error (%) | tau error (%) | offset error (1/m) | CoM error (% of distance) | shape RMS (% body) |",
        "| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for r in rows:
        lines.append(
            f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.1f} | {r[5]:.1f} | {r[6]:.2f} | {r[7]:.2f} "
            f"| {r[8]:.3f} | {r[9]:.3f} | {r[10]:.3f} |"
        )
    lines += [
        "",
        f"30 s rollouts at dt = 10 ms: {tp_batch:.1f}/s in one batch of 32, {tp_one:.1f}/s one at a time "
        f"({tp_batch / tp_one:.2f} x).",
    ]
    one = next(r for r in rows if r[1] != "batch")
    same = next(r for r in rows if r[1] == "batch" and r[0] == one[0])
    lines.append(
        f"The fit (population {one[0]}): {same[4]:.1f} s batched against {one[4]:.1f} s one at a time "
        f"({one[4] / same[4]:.2f} x)."
    )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
