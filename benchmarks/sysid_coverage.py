"""How often the fit's reported uncertainties cover the true values, and how well
it recovers the parameters, over populations of synthetic recordings.

Populations (each fit starts from the nominal paper_robot, fit seed 1, defaults):

- ``noise``: one snake (``synthetic.example_truth``), recordings that differ only
  in the seed of their marker noise and dropped frames;
- ``truths``: different true snakes (``synthetic.random_truth``) of the fit's own
  model class, one recording each;
- ``richer``: true snakes richer than the fit's model (tubing drag, left/right
  asymmetry, per-link friction spread: ``random_truth(richer=True)``);
- ``richer+tests``: the same richer snakes with a step test of every segment
  (``synthesize_step_test``: the right chamber, pulses at 2, 5, 2, 5 psi, 60
  fps, 0.75 1/m) and a pull test (10 readings per direction, 1.5 % scatter)
  added to the fit;
- ``richer+both``: the same with a step test of each chamber of every segment
  (one pulse at 2 and one at 5 psi each), the same pull test.

For every fitted value the error against the truth is divided by the reported
sd (``sd``: the correlated-residual sandwich of ``fit.uncertainty``; ``sd_white``:
the plain ``(J^T W J)^-1``, for comparison) and the share within 1 and 2 sd is
counted (a Gaussian's: 68 % and 95 %). The richer snakes have no true value of
the friction factors inside the fit's model: their truth is taken as the factor
that gives the same total pull force along and across (``pull_force``), what a
spring scale would read, and their curvature offsets none (the asymmetry shifts
a pressurised segment's mean curvature, which the fitted offsets take up): the
coverage of the richer snakes leaves the offsets out.

    python benchmarks/sysid_coverage.py --out benchmarks/sysid_coverage      # 36 min on 2 shared cores
    python benchmarks/sysid_coverage.py --quick --out /tmp/cov              # a smoke run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

import softsnake as ss
from softsnake.tools import fit_model
from softsnake.tools.experiments import pull_force
from softsnake.tools.fit import Parametrisation
from softsnake.tools.synthetic import (
    example_truth,
    identification_schedule,
    random_truth,
    synthesize,
    synthesize_pull_test,
    synthesize_step_test,
)

POPULATIONS = ("noise", "truths", "richer", "richer+tests", "richer+both")
#: the parameters whose recovery the tables list one by one
KEY = ("mu_t", "mu_n", "tau1", "tau2", "kappa_max", "p_sat")


def schedule_for(duration: float) -> ss.ValveSchedule:
    """``identification_schedule``'s three blocks, their starts scaled to ``duration`` (30 s: the default)."""
    f = (duration - 2.0) / 28.0
    return identification_schedule(5, duration, ((2.0, 0.5, 3.75), (2.0 + 10 * f, 0.8, 5.0), (2.0 + 19 * f, 0.35, 3.0)))


def true_values(truth: ss.SnakeModel) -> dict[str, float]:
    """The truth in the fit's parameters (``Parametrisation.truth_values``: relative
    gains and phase scales); the friction factors as the pull forces they give
    over the snake's weight (the same as the fields for a uniform snake without
    tubing drag)."""
    tv = Parametrisation(ss.SnakeModel.paper_robot()).truth_values(truth)
    w = truth.n_links * truth.mass * truth.gravity
    tv["mu_t"] = pull_force(truth, "along") / w
    tv["mu_n"] = pull_force(truth, "across") / w
    return tv


def truth_of(population: str, k: int) -> tuple[ss.SnakeModel, int]:
    """The k-th true snake of a population and the seed of its recording's noise."""
    if population == "noise":
        return example_truth(), k
    rng = np.random.default_rng(1000 + k)
    return random_truth(rng, richer=population.startswith("richer")), 0


def run_one(population: str, k: int, duration: float, fit_kw: dict) -> dict:
    """One fit of the population: its errors, sds and residuals."""
    truth, noise_seed = truth_of(population, k)
    sched = schedule_for(duration)
    rec = synthesize(truth, sched, duration, seed=noise_seed)
    extra = {}
    if population.endswith("+tests"):
        extra = dict(
            steps=[synthesize_step_test(truth, segment=j, seed=10 * k + j) for j in range(1, truth.n_links)],
            pull=synthesize_pull_test(truth, seed=k),
        )
    elif population.endswith("+both"):
        extra = dict(
            steps=[
                synthesize_step_test(truth, segment=j, chamber=c, pressures=(2.0, 5.0), seed=10 * k + 2 * j + i)
                for j in range(1, truth.n_links)
                for i, c in enumerate(("right", "left"))
            ],
            pull=synthesize_pull_test(truth, seed=k),
        )
    res = fit_model(rec, sched, ss.SnakeModel.paper_robot(), seed=1, **fit_kw, **extra)
    tv = true_values(truth)
    return {
        "population": population,
        "k": k,
        "names": res.names,
        "value": res.values,
        "true": {n: tv[n] for n in res.names},
        "sd": res.sd,
        "sd_white": res.sd_white,
        "residuals": res.residuals,
        "weak": [desc for _, desc, _ in res.weak_directions()],
        "wall_seconds": res.wall_seconds,
    }


def compared(run: dict) -> list[str]:
    """The fitted values that have a true counterpart: all, except the offsets of a
    richer snake (the left/right asymmetry shifts the mean curvature of a
    pressurised segment, which the fit's offsets take up)."""
    rich = run["population"].startswith("richer")
    return [n for n in run["names"] if not (rich and "offset" in n)]


def coverage(runs: list[dict], sd_key: str, names=None) -> dict[str, float]:
    """The share of |error| / sd within 1 and 2 over the runs (and parameters ``names``, default all)."""
    z = []
    for r in runs:
        for n in names or compared(r):
            sd = r[sd_key][n]
            z.append(abs(r["value"][n] - r["true"][n]) / sd if sd > 0 else math.inf)
    z = np.array(z)
    return {"n": int(z.size), "within_1sd": float(np.mean(z <= 1)), "within_2sd": float(np.mean(z <= 2))}


def recovery(runs: list[dict]) -> dict[str, dict[str, float]]:
    """Median and largest error of each key parameter (relative), of the offsets (1/m), and the path residuals."""
    out: dict[str, dict[str, float]] = {}
    for n in KEY:
        e = np.array([abs(r["value"][n] / r["true"][n] - 1) for r in runs])
        out[n] = {"median": float(np.median(e)), "max": float(e.max())}
    off = np.array([max(abs(r["value"][n] - r["true"][n]) for n in r["names"] if "offset" in n) for r in runs])
    out["segment_offset"] = {"median": float(np.median(off)), "max": float(off.max())}
    for key in ("com_error_max_frac", "shape_rms_frac"):
        v = np.array([r["residuals"][key] for r in runs])
        out[key] = {"median": float(np.median(v)), "max": float(v.max())}
    return out


def summarise(runs: list[dict]) -> dict:
    out = {}
    for pop in POPULATIONS:
        rs = [r for r in runs if r["population"] == pop]
        if not rs:
            continue
        out[pop] = {
            "fits": len(rs),
            "coverage": {
                "sd": coverage(rs, "sd"),
                "sd_white": coverage(rs, "sd_white"),
                "sd_key": coverage(rs, "sd", KEY),
                "sd_white_key": coverage(rs, "sd_white", KEY),
            },
            "recovery": recovery(rs),
            "warned_friction_scale": float(np.mean([any("friction scale" in w for w in r["weak"]) for r in rs])),
            "warned_tau": float(np.mean([any("tau1 against tau2" in w for w in r["weak"]) for r in rs])),
        }
    return out


def markdown(summary: dict, meta: dict) -> str:
    lines = [
        "# Coverage of the fit's uncertainties and recovery over populations",
        "",
        f"Written by `python benchmarks/sysid_coverage.py {meta['args']}` ({meta['duration']:.0f} s recordings, "
        f"15 fps, 1 mm marker noise, 5 dropped frames; {meta['wall_minutes']:.0f} min wall on {meta['cpus']} cores).",
        "",
        "## Coverage: the share of true values within the reported sd",
        "",
        "| population | fits | values | within 1 sd | within 2 sd | plain (J^T W J)^-1: within 1 sd | within 2 sd |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for pop, s in summary.items():
        c, w = s["coverage"]["sd"], s["coverage"]["sd_white"]
        lines.append(
            f"| {pop} | {s['fits']} | {c['n']} | {100 * c['within_1sd']:.0f} % | {100 * c['within_2sd']:.0f} % | "
            f"{100 * w['within_1sd']:.0f} % | {100 * w['within_2sd']:.0f} % |"
        )
    lines += [
        "",
        "A Gaussian's: 68 % and 95 %. Only the friction factors, time constants and saturation:",
        "",
        "| population | values | within 1 sd | within 2 sd | plain: within 1 sd | within 2 sd |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for pop, s in summary.items():
        c, w = s["coverage"]["sd_key"], s["coverage"]["sd_white_key"]
        lines.append(
            f"| {pop} | {c['n']} | {100 * c['within_1sd']:.0f} % | {100 * c['within_2sd']:.0f} % | "
            f"{100 * w['within_1sd']:.0f} % | {100 * w['within_2sd']:.0f} % |"
        )
    lines += [
        "",
        "## Recovery: median and largest error over each population",
        "",
        "| population | " + " | ".join(KEY) + " | offsets (1/m) | CoM path (% of distance) | shape RMS (% of body) |",
        "| --- | " + " | ".join("---:" for _ in KEY) + " | ---: | ---: | ---: |",
    ]
    for pop, s in summary.items():
        rc = s["recovery"]
        cells = [f"{100 * rc[n]['median']:.1f} / {100 * rc[n]['max']:.1f} %" for n in KEY]
        cells.append(f"{rc['segment_offset']['median']:.2f} / {rc['segment_offset']['max']:.2f}")
        for key in ("com_error_max_frac", "shape_rms_frac"):
            cells.append(f"{100 * rc[key]['median']:.2f} / {100 * rc[key]['max']:.2f}")
        lines.append(f"| {pop} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "## Warnings: the share of fits that named a weak direction",
        "",
        "| population | the friction scale | tau1 against tau2 |",
        "| --- | ---: | ---: |",
    ]
    for pop, s in summary.items():
        lines.append(f"| {pop} | {100 * s['warned_friction_scale']:.0f} % | {100 * s['warned_tau']:.0f} % |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fits", type=int, default=10, help="fits per population (default 10)")
    ap.add_argument("--duration", type=float, default=30.0, help="recording length, s (default 30)")
    ap.add_argument("--populations", default=",".join(POPULATIONS))
    ap.add_argument("--quick", action="store_true", help="2 fits per population of 8 s recordings, a short fit")
    ap.add_argument("--out", required=True, help="output prefix: writes PREFIX.json and PREFIX.md")
    ap.add_argument("--summarise", action="store_true", help="only rewrite the tables from PREFIX.json's fits")
    ap.add_argument("--append", action="store_true", help="add the populations' fits to those of PREFIX.json")
    args = ap.parse_args(argv)
    fits, duration, fit_kw = args.fits, args.duration, {}
    if args.quick:
        fits, duration = 2, 8.0
        fit_kw = dict(popsize=6, max_generations=3, polish=3, refine=1)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if args.summarise:  # the tables again from the fits of an earlier run
        old = json.loads(out.with_suffix(".json").read_text())
        runs, meta = old["runs"], old["meta"]
        for r in runs:  # the truths again, in this version's coordinates
            tv = true_values(truth_of(r["population"], r["k"])[0])
            r["true"] = {n: tv[n] for n in r["names"]}
    else:
        t0 = time.perf_counter()
        runs, earlier = [], None
        if args.append:
            earlier = json.loads(out.with_suffix(".json").read_text())
            runs = earlier["runs"]
        for pop in args.populations.split(","):
            for k in range(fits):
                runs.append(run_one(pop, k, duration, fit_kw))
                print(pop, k, f"{runs[-1]['wall_seconds']:.0f} s", flush=True)
                out.with_suffix(".json").write_text(json.dumps({"runs": runs}, indent=1))
        meta = {
            "args": " ".join(sys.argv[1:] if argv is None else argv),
            "duration": duration,
            "wall_minutes": (time.perf_counter() - t0) / 60,
            "cpus": os.cpu_count(),
        }
        if earlier is not None:
            meta["args"] = earlier["meta"]["args"] + "; then " + meta["args"]
            meta["wall_minutes"] += earlier["meta"]["wall_minutes"]
    summary = summarise(runs)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "summary": summary, "runs": runs}, indent=1))
    out.with_suffix(".md").write_text(markdown(summary, meta))
    print(out.with_suffix(".md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
