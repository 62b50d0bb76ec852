"""The long stability soak and the largest stable step of each solver.

    python benchmarks/soak.py [--cases 400] [--long-seconds 600] [--out benchmarks/soak.md]
    python benchmarks/soak.py --skip-proptest --skip-long      # only the step search
    python benchmarks/soak.py --only-fuzz --fuzz-cases 5000 --fuzz-examples 150 --out benchmarks/soak_fuzz.md

1. The stress properties of ``tests/stress.rs`` with ``PROPTEST_CASES=--cases`` (random
   models and gaits over the whole valid parameter space; the optimised test profile):
   cases, solver steps and failures per property.
2. Long runs: every scenario of the work-precision benchmark for ``--long-seconds`` of
   motion with the default solver and step and with the implicit solver at 50 ms, with
   both friction laws: finite, and the kinetic energy never above the first 30 s's
   maximum by more than 1 % (the gait is periodic; friction only dissipates).
3. The largest stable step per solver (euler, rk4, implicit) and scenario: a scan up a
   log grid of dt in [50 us, 100 ms] to the first unstable step, then bisection. Stable
   means over 30 s: finite (no ``SimulationError``), energy-bounded (the largest kinetic
   energy, sampled every 0.1 s over 30 s and every step over the first 3 s, within 50 %
   of the converged motion's sampled alike) and not chattering: in the first 3 s,
   recorded every step, the CoM velocity and the heading rate flip the sign of their
   increments on at most 25 % more of the steps than the converged motion sampled at
   the same interval (a smooth motion flips only at its extrema, a friction chatter on
   almost every step).
4. The fuzz and fault suite at a larger size: the mutation fuzzing of every preset
   (``tests/fuzz.rs`` with ``PROPTEST_CASES=--fuzz-cases``) and the property tests
   over the Python API and the round trips (``tests/python/test_fuzz_*.py`` with
   ``SOFTSNAKE_FUZZ_EXAMPLES=--fuzz-examples``, random instead of CI's fixed examples).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

import softsnake as ss

sys.path.insert(0, str(Path(__file__).resolve().parent))
from work_precision import LAWS, scenarios  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DT_LO, DT_HI = 5e-5, 0.1
CHATTER_WINDOW = 3.0
CHATTER_FRACTION = 0.25
ENERGY_FACTOR = 1.5


def run_proptest(cases: int) -> tuple[list[tuple[str, int, int, int, int]], int, float]:
    env = dict(os.environ, PROPTEST_CASES=str(cases))
    t0 = time.perf_counter()
    p = subprocess.run(["cargo", "test", "--test", "stress", "--", "--nocapture", "--test-threads", "2"],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    rows = []
    pat = r"stress (\w+): (\d+) cases, (\d+) steps, (\d+) failures, (\d+) uncertified Coulomb steps"
    for m in re.finditer(pat, p.stdout):
        rows.append((m.group(1), int(m.group(2)), int(m.group(3)), int(m.group(4)), int(m.group(5))))
    for m in re.finditer(r"stress (\w+): 1 failure after (\d+) passing cases", p.stdout + p.stderr):
        rows.append((m.group(1), int(m.group(2)) + 1, 0, 1, 0))
    if p.returncode != 0:
        print(p.stdout[-4000:], p.stderr[-4000:], sep="\n")
    return rows, p.returncode, wall


def run_fuzz(cases: int, examples: int) -> list[tuple[str, str, int, int, float]]:
    """(suite, size, passed, failed, wall s) of the Rust mutation fuzzing and the Python property tests."""
    rows = []
    env = dict(os.environ, PROPTEST_CASES=str(cases))
    t0 = time.perf_counter()
    p = subprocess.run(["cargo", "test", "--test", "fuzz", "--", "--test-threads", "2"],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    passed, failed = len(re.findall(r"^test \w+ \.\.\. ok$", p.stdout, re.M)), len(
        re.findall(r"^test \w+ \.\.\. FAILED$", p.stdout, re.M))
    if p.returncode != 0:
        print(p.stdout[-4000:], p.stderr[-4000:], sep="\n")
        failed = max(failed, 1)
    rows.append(("tests/fuzz.rs (preset mutation fuzzing)", f"PROPTEST_CASES={cases}", passed, failed,
                 time.perf_counter() - t0))
    env = dict(os.environ, SOFTSNAKE_FUZZ_EXAMPLES=str(examples))
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                        "tests/python/test_fuzz_api.py", "tests/python/test_fuzz_roundtrip.py"],
                       cwd=ROOT, env=env, capture_output=True, text=True)
    counts = {k: int(n) for n, k in re.findall(r"(\d+) (passed|failed|xfailed|error)", p.stdout)}
    if p.returncode != 0:
        print(p.stdout[-4000:], p.stderr[-4000:], sep="\n")
    rows.append(("tests/python/test_fuzz_*.py (API properties, round trips)", f"SOFTSNAKE_FUZZ_EXAMPLES={examples}",
                 counts.get("passed", 0) + counts.get("xfailed", 0),
                 counts.get("failed", 0) + counts.get("error", 0) + int(p.returncode not in (0,) and not counts),
                 time.perf_counter() - t0))
    return rows


def chatter_fraction(tr) -> float:
    """Fraction of steps on which a velocity's increment flips sign (the worst series)."""
    worst = 0.0
    for series in (tr.com_vel[:, 0], tr.com_vel[:, 1], tr.heading_rate):
        d = np.diff(series)
        scale = np.max(np.abs(d)) if d.size else 0.0
        if scale == 0.0:
            continue
        d = np.where(np.abs(d) < 1e-9 * scale, 0.0, d)  # round-off is not a flip
        flips = np.count_nonzero(d[1:] * d[:-1] < 0.0)
        worst = max(worst, flips / max(1, d.size - 1))
    return worst


def max_ke(model, gait, dt: float, solver: str, duration: float = 30.0) -> float:
    tr = ss.rollout(model, gait, duration=duration, dt=dt, solver=solver, record_dt=0.1)
    return float(np.max(tr.kinetic_energy))


def stable(model, gait, dt: float, solver: str, ke_ref: float, duration: float = 30.0) -> tuple[bool, str]:
    try:
        ke = max_ke(model, gait, dt, solver, duration)
        if not ke <= ENERGY_FACTOR * ke_ref:
            return False, f"energy {ke / ke_ref:.2g} x the converged"
        window = ss.rollout(model, gait, duration=CHATTER_WINDOW, dt=dt, solver=solver, record_dt=dt)
    except ss.SimulationError as e:
        return False, f"non-finite ({str(e)[:40]})"
    # the converged motion sampled at the same interval: its energy, and its flips at its own extrema
    smooth = ss.rollout(model, gait, duration=CHATTER_WINDOW, dt=min(dt, 1e-4), solver="implicit", record_dt=dt)
    ke_w, ke_s = float(np.max(window.kinetic_energy)), float(np.max(smooth.kinetic_energy))
    if not ke_w <= ENERGY_FACTOR * ke_s:
        return False, f"energy {ke_w / ke_s:.2g} x the converged (every step)"
    c, c_smooth = chatter_fraction(window), chatter_fraction(smooth)
    if c - c_smooth > CHATTER_FRACTION:
        return False, f"chatters ({100 * c:.0f} % of steps flip, converged {100 * c_smooth:.0f} %)"
    return True, ""


def largest_stable_step(model, gait, solver: str, ke_ref: float, iters: int) -> tuple[float, float, str]:
    """(largest stable dt found, smallest unstable dt, why that one fails): a scan up a
    log grid to the first unstable step, then bisection between it and the last stable one,
    so every step below the one reported was found stable."""
    grid = np.geomspace(DT_LO, DT_HI, 13)
    lo = 0.0
    for dt in grid:
        ok, why = stable(model, gait, float(dt), solver, ke_ref)
        if not ok:
            hi, why_hi = float(dt), why
            break
        lo = float(dt)
    else:
        return DT_HI, math.inf, ""
    if lo == 0.0:
        return 0.0, hi, why_hi
    for _ in range(iters):
        mid = math.sqrt(lo * hi)
        ok, why = stable(model, gait, mid, solver, ke_ref)
        if ok:
            lo = mid
        else:
            hi, why_hi = mid, why
    return lo, hi, why_hi


def step_search(iters: int, threads: int) -> list[dict]:
    jobs = []
    for name, (model, gait) in scenarios().items():
        for law, solvers in (("tanh 1e-3", ("euler", "rk4", "implicit")), ("coulomb", ("implicit",))):
            m = model.replace(**LAWS[law])
            for solver in solvers:
                jobs.append((name, law, solver, m, gait))

    def one(job):
        name, law, solver, m, gait = job
        ke_ref = max_ke(m, gait, 1e-4, "implicit")
        lo, hi, why = largest_stable_step(m, gait, solver, ke_ref, iters)
        return {"scenario": name, "law": law, "solver": solver, "stable": lo, "unstable": hi, "why": why}

    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(one, jobs))


def long_runs(seconds: float, threads: int) -> list[dict]:
    jobs = []
    for name, (model, gait) in scenarios().items():
        for law in ("tanh 1e-3", "coulomb"):
            for dt in (1e-3, 5e-2):
                jobs.append((name, law, dt, model.replace(**LAWS[law]), gait))

    def one(job):
        name, law, dt, m, gait = job
        row = {"scenario": name, "law": law, "dt": dt, "seconds": seconds}
        t0 = time.perf_counter()
        try:
            tr = ss.rollout(m, gait, duration=seconds, dt=dt, record_dt=0.1)
        except ss.SimulationError as e:
            row.update(steps=0, ok=False, why=str(e)[:60])
            return row
        ke = tr.kinetic_energy
        first = float(np.max(ke[tr.t <= 30.0]))
        finite = all(np.all(np.isfinite(a)) for a in (tr.com, tr.com_vel, tr.heading, tr.links))
        ok = finite and float(np.max(ke)) <= 1.01 * first
        row.update(steps=int(tr.steps), ok=bool(ok), ke_ratio=float(np.max(ke)) / first,
                   wall=time.perf_counter() - t0, why="" if ok else "energy or non-finite")
        return row

    with ThreadPoolExecutor(threads) as pool:
        return list(pool.map(one, jobs))


def fmt_dt(dt: float) -> str:
    if dt == math.inf:
        return "-"
    return f"{dt * 1e3:.3g} ms"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", type=int, default=400, help="PROPTEST_CASES for tests/stress.rs")
    p.add_argument("--long-seconds", type=float, default=600.0)
    p.add_argument("--iters", type=int, default=4, help="bisection steps after the scan (grid ratio 1.88)")
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--skip-proptest", action="store_true")
    p.add_argument("--skip-long", action="store_true")
    p.add_argument("--skip-steps", action="store_true")
    p.add_argument("--fuzz-cases", type=int, default=4096, help="PROPTEST_CASES for tests/fuzz.rs")
    p.add_argument("--fuzz-examples", type=int, default=300, help="SOFTSNAKE_FUZZ_EXAMPLES for the property tests")
    p.add_argument("--skip-fuzz", action="store_true")
    p.add_argument("--only-fuzz", action="store_true", help="the fuzz section alone")
    p.add_argument("--out", type=Path, default=None, help="write the tables (Markdown) here")
    args = p.parse_args(argv)
    lines = ["# Stability soak", "", f"`python benchmarks/soak.py {' '.join(argv or sys.argv[1:])}`".replace(" `", "`"),
             ""]
    failures = 0
    if args.only_fuzz:
        args.skip_proptest = args.skip_long = args.skip_steps = True
    if not args.skip_proptest:
        rows, rc, wall = run_proptest(args.cases)
        lines += [f"## Stress properties (`PROPTEST_CASES={args.cases} cargo test --test stress`, "
                  f"{wall:.0f} s)", "", "| property | cases | solver steps | failures | uncertified Coulomb steps |",
                  "| --- | ---: | ---: | ---: | ---: |"]
        for name, c, s, f, u in rows:
            lines.append(f"| {name} | {c} | {s:,} | {f} | {u:,} |")
            failures += f
        lines.append(f"| total | {sum(r[1] for r in rows)} | {sum(r[2] for r in rows):,} "
                     f"| {sum(r[3] for r in rows)} | {sum(r[4] for r in rows):,} |")
        if rc != 0 and not any(r[3] for r in rows):
            failures += 1
            lines.append(f"\ncargo test exited with {rc}")
        lines.append("")
        print("\n".join(lines), flush=True)
    if not args.skip_long:
        t0 = time.perf_counter()
        rows = long_runs(args.long_seconds, args.threads)
        lines += [f"## Long runs ({args.long_seconds:g} s of motion each, {time.perf_counter() - t0:.0f} s)", "",
                  "| scenario | law | implicit dt | steps | max KE / max KE of the first 30 s | ok |",
                  "| --- | --- | ---: | ---: | ---: | --- |"]
        for r in rows:
            lines.append(f"| {r['scenario']} | {r['law']} | {fmt_dt(r['dt'])} | {r['steps']:,} "
                         f"| {r.get('ke_ratio', math.nan):.4f} | {'yes' if r['ok'] else 'NO: ' + r['why']} |")
            failures += 0 if r["ok"] else 1
        lines += [f"\nLong runs: {sum(r['steps'] for r in rows):,} steps, "
                  f"{sum(not r['ok'] for r in rows)} failures.", ""]
        print("\n".join(lines[-len(rows) - 6:]), flush=True)
    if not args.skip_steps:
        t0 = time.perf_counter()
        rows = step_search(args.iters, args.threads)
        lines += [f"## Largest stable step over 30 s (scan and bisection in [{DT_LO * 1e3:g} ms, {DT_HI * 1e3:g} ms], "
                  f"{time.perf_counter() - t0:.0f} s)", "",
                  "| scenario | law | solver | largest stable | smallest unstable | why it fails |",
                  "| --- | --- | --- | ---: | ---: | --- |"]
        for r in rows:
            stable_txt = f">= {fmt_dt(r['stable'])} (search end)" if r["unstable"] == math.inf else fmt_dt(r["stable"])
            lines.append(f"| {r['scenario']} | {r['law']} | {r['solver']} | {stable_txt} | {fmt_dt(r['unstable'])} "
                         f"| {r['why']} |")
        lines.append("")
    if not args.skip_fuzz:
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
        rows = run_fuzz(args.fuzz_cases, args.fuzz_examples)
        lines += [f"## Fuzz and fault suite ({sum(r[4] for r in rows):.0f} s, {os.cpu_count()} CPUs, "
                  f"load average {load:.1f} at the start)", "",
                  "| suite | size | tests passed | tests failed | wall |", "| --- | --- | ---: | ---: | ---: |"]
        for name, size, ok, bad, wall in rows:
            lines.append(f"| {name} | `{size}` | {ok} | {bad} | {wall:.0f} s |")
            failures += bad
        lines.append("")
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    print(f"failures: {failures}")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
