"""Work-precision benchmark: wall time per simulated second against the error after 30 s,
for every solver, step size (dopri5: tolerance) and friction law, in four scenarios.

    python benchmarks/work_precision.py [--out benchmarks] [--threads 2]
    python benchmarks/work_precision.py --quick --out /tmp/wp     # a smoke run (CI)

Errors are measured against a converged reference of the SAME friction law (so the
time-step error is separated from the regularisation error):

- ``com``: CoM position error after 30 s (m);
- ``heading``: heading (mean link angle) error after 30 s (rad);
- ``path``: RMS over the records (every 0.1 s) of the CoM position error (m);
- ``shape``: RMS over the records (every 0.1 s) and the links of the difference in
  link-centre positions in the CoM frame rotated to zero mean heading (the body shape
  of the paper's Figs. 13-14), m. With prescribed curvatures (the Serpentine gait) the
  shape is the gait's at every instant and this error is round-off; with the valve gait
  it measures the integration of the actuator dynamics.

References: dopri5 at rtol 1e-11 for the tanh law (eps 1e-3, 1e-4), the implicit solver
at dt 10 us for exact Coulomb; each is checked against a second, looser reference and
that difference is reported as the reference's uncertainty. Separately: the error of
the regularisation itself (tanh at eps 1e-3, 1e-4, 1e-5 against exact Coulomb, all
converged), and the cost and error of the simplified model (l1 = 0) against the
complete one (l1 > 0) for the paper's robot.

Wall times come from one run: rollouts run on a pool of ``--threads`` threads (each
rollout on one thread, GIL released), so each time is a one-core time on a machine
whose other core is busy.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

import softsnake as ss

RECORD_DT = 0.1


@dataclass(frozen=True)
class Run:
    """One rollout: a scenario, a friction law, a solver and its step (or tolerance)."""

    scenario: str
    law: str
    solver: str
    dt: float
    rtol: float = 1e-6
    role: str = "sweep"  # sweep | reference | check | regularisation | model

    def label(self) -> str:
        knob = f"rtol {self.rtol:g}" if self.solver == "dopri5" else f"dt {self.dt:g}"
        return f"{self.scenario}/{self.law}/{self.solver} {knob}"

    def cost_hint(self) -> float:
        per_step = {"euler": 1.0, "rk4": 4.0, "implicit": 2.0}.get(self.solver, 1.0)
        if self.solver == "dopri5":
            return 1e6 * (1.0 + math.log10(1.0 / self.rtol)) * (10.0 if self.law == "tanh 1e-4" else 1.0)
        stiff = {"tanh 1e-5": 10.0, "coulomb": 1.5}.get(self.law, 1.0)
        return per_step * stiff / self.dt


@dataclass
class Result:
    run: Run
    wall_per_sim_s: float = math.nan
    steps: int = 0
    failed: str = ""
    com_end: list = field(default_factory=list)
    heading_end: float = math.nan
    distance: float = math.nan
    errors: dict = field(default_factory=dict)


def scenarios() -> dict:
    sim = ss.SnakeModel.paper_simulation()
    return {
        "straight": (sim, ss.Serpentine()),  # Eq. 21, Figs. 6-7
        "circling": (sim, ss.Serpentine(bias=2.0)),  # a curvature bias: radius 0.48 m
        "complete": (ss.SnakeModel.paper_robot(), ss.Serpentine()),  # l1 > 0, Table 2
        "valves": (sim, ss.SquareWaveValves(frequency=1.5, pressure=5.0)),  # Fig. 17's corner
    }


LAWS = {
    "tanh 1e-3": {"friction": "tanh", "friction_eps": 1e-3},
    "tanh 1e-4": {"friction": "tanh", "friction_eps": 1e-4},
    "tanh 1e-5": {"friction": "tanh", "friction_eps": 1e-5},
    "coulomb": {"friction": "coulomb"},
}

IMPLICIT_DTS = [5e-2, 2e-2, 1e-2, 5e-3, 2e-3, 1e-3, 5e-4, 2e-4, 1e-4]
FULL_SWEEPS = {
    "tanh 1e-3": {
        "euler": [2e-4, 1e-4, 5e-5, 2e-5, 1e-5],
        "rk4": [5e-4, 2e-4, 1e-4, 5e-5],
        "dopri5": [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9],
        "implicit": IMPLICIT_DTS,
    },
    "tanh 1e-4": {
        "euler": [2e-5, 1e-5],
        "rk4": [5e-5, 2.5e-5],
        "dopri5": [1e-4, 1e-6, 1e-8],
        "implicit": IMPLICIT_DTS,
    },
    "coulomb": {"implicit": IMPLICIT_DTS},
}
# (law, solver, dt, rtol) of the reference and of its looser check
FULL_REFERENCES = {
    "tanh 1e-3": (("dopri5", 1e-2, 1e-11), ("dopri5", 1e-2, 1e-10)),
    "tanh 1e-4": (("dopri5", 1e-2, 1e-11), ("dopri5", 1e-2, 1e-10)),
    "tanh 1e-5": (("implicit", 2e-4, 0.0), ("implicit", 4e-4, 0.0)),
    "coulomb": (("implicit", 1e-5, 0.0), ("implicit", 2e-5, 0.0)),
}

QUICK_SWEEPS = {
    "tanh 1e-3": {"rk4": [1e-4], "dopri5": [1e-4, 1e-6], "implicit": [1e-2, 2e-3, 1e-3]},
    "coulomb": {"implicit": [1e-2, 1e-3]},
}
QUICK_REFERENCES = {
    "tanh 1e-3": (("dopri5", 1e-2, 1e-10), ("dopri5", 1e-2, 1e-9)),
    "coulomb": (("implicit", 1e-4, 0.0), ("implicit", 2e-4, 0.0)),
}


def body_shape(tr) -> np.ndarray:
    """Link centres in the CoM frame rotated to zero mean heading, (T, N, 2)."""
    rel = tr.links - tr.com[:, None, :]
    c, s = np.cos(tr.heading)[:, None], np.sin(tr.heading)[:, None]
    return np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], axis=-1)


def compare(tr, ref) -> dict:
    d = body_shape(tr) - body_shape(ref)
    return {
        "com": float(np.linalg.norm(tr.com[-1] - ref.com[-1])),
        "path": float(np.sqrt(np.mean(np.sum((tr.com - ref.com) ** 2, axis=-1)))),
        "heading": float(abs(tr.heading[-1] - ref.heading[-1])),
        "shape": float(np.sqrt(np.mean(np.sum(d * d, axis=-1)))),
    }


class Bench:
    def __init__(self, duration: float, threads: int, scenario_names: list[str]):
        self.duration = duration
        self.threads = threads
        all_scen = scenarios()
        self.scen = {k: all_scen[k] for k in scenario_names}
        self.trajs: dict = {}

    def model(self, run: Run):
        model, gait = self.scen[run.scenario]
        if run.role == "model":
            return simplified_of(model, gait) if run.law == "simplified" else (model, gait)
        return model.replace(**LAWS[run.law]), gait

    def one(self, run: Run) -> Result:
        model, gait = self.model(run)
        res = Result(run)
        best, spent, reps = math.inf, 0.0, 0
        while reps == 0 or (spent < 0.3 and reps < 5):  # cheap runs: the best of a few repeats
            t0 = time.perf_counter()
            try:
                tr = ss.rollout(model, gait, duration=self.duration, dt=run.dt, solver=run.solver,
                                record_dt=RECORD_DT, rtol=run.rtol, atol=run.rtol * 1e-3)
            except ss.SimulationError as e:
                res.failed = str(e)
                return res
            wall = time.perf_counter() - t0
            best, spent, reps = min(best, wall), spent + wall, reps + 1
        res.wall_per_sim_s = best / self.duration
        res.steps = int(tr.steps)
        res.com_end = tr.com[-1].tolist()
        res.heading_end = float(tr.heading[-1])
        res.distance = float(np.linalg.norm(tr.com[-1]))
        self.trajs[run] = tr
        return res

    def run_all(self, runs: list[Run]) -> list[Result]:
        order = sorted(runs, key=lambda r: -r.cost_hint())  # longest first: balances the pool
        with ThreadPoolExecutor(self.threads) as pool:
            results = list(pool.map(self.one, order))
        for r in results:
            tag = f"FAILED ({r.failed[:60]})" if r.failed else f"{r.wall_per_sim_s * 1e3:9.2f} ms/s"
            print(f"  {r.run.label():55s} {tag}", flush=True)
        return results


def simplified_of(model, gait):
    """The paper's simplified model of the same snake: point links (l1 = 0), each segment
    the full link pitch 2 l1 + l2, so the body length, the inertia and the angles between
    links (l2 kappa) are the complete model's."""
    pitch = 2 * model.l1 + model.l2
    simple = model.replace(l1=0.0, l2=pitch, inertia=model.inertia)
    return simple, ss.Serpentine(amplitude=gait.amplitude * model.l2 / pitch, omega=gait.omega)


def build_runs(sweeps: dict, refs: dict, scen: list[str], model_cmp: bool) -> list[Run]:
    runs = []
    for s in scen:
        for law, (ref, check) in refs.items():
            for role, (solver, dt, rtol) in (("reference", ref), ("check", check)):
                runs.append(Run(s, law, solver, dt, rtol or 1e-6, role))
        for law, by_solver in sweeps.items():
            for solver, knobs in by_solver.items():
                for k in knobs:
                    if solver == "dopri5":
                        runs.append(Run(s, law, solver, 1e-2, k))
                    else:
                        runs.append(Run(s, law, solver, k))
    if model_cmp and "complete" in scen:
        for law in ("complete", "simplified"):
            runs.append(Run("complete", law, "dopri5", 1e-2, 1e-11, "model"))
            runs.append(Run("complete", law, "implicit", 1e-3, 1e-6, "model"))
    return runs


def analyse(bench: Bench, results: list[Result], refs: dict) -> dict:
    by_run = {r.run: r for r in results}
    out = {"references": [], "sweeps": [], "regularisation": [], "model": []}
    ref_of = {}
    for s in bench.scen:
        for law, (ref, check) in refs.items():
            rr = Run(s, law, ref[0], ref[1], ref[2] or 1e-6, "reference")
            cr = Run(s, law, check[0], check[1], check[2] or 1e-6, "check")
            if rr not in bench.trajs:
                continue
            ref_of[(s, law)] = bench.trajs[rr]
            unc = compare(bench.trajs[cr], bench.trajs[rr]) if cr in bench.trajs else {}
            out["references"].append({"scenario": s, "law": law, "reference": rr.label(), "check": cr.label(),
                                      "uncertainty": unc, "distance": by_run[rr].distance,
                                      "wall_per_sim_s": by_run[rr].wall_per_sim_s})
    for r in results:
        if r.run.role != "sweep":
            continue
        row = asdict(r)
        row["run"] = asdict(r.run)
        ref = ref_of.get((r.run.scenario, r.run.law))
        if not r.failed and ref is not None:
            row["errors"] = compare(bench.trajs[r.run], ref)
        out["sweeps"].append(row)
    for s in bench.scen:
        if (s, "coulomb") not in ref_of:
            continue
        exact = ref_of[(s, "coulomb")]
        for law in ("tanh 1e-3", "tanh 1e-4", "tanh 1e-5"):
            if (s, law) in ref_of:
                e = compare(ref_of[(s, law)], exact)
                out["regularisation"].append({"scenario": s, "law": law, "errors": e,
                                              "distance": float(np.linalg.norm(exact.com[-1]))})
    model_runs = {(r.run.law, r.run.solver): r for r in results if r.run.role == "model"}
    if model_runs:
        c_ref = bench.trajs[model_runs[("complete", "dopri5")].run]
        s_ref = bench.trajs[model_runs[("simplified", "dopri5")].run]
        out["model"] = {
            "errors_simplified_vs_complete": compare(s_ref, c_ref),
            "distance_complete": float(np.linalg.norm(c_ref.com[-1])),
            "distance_simplified": float(np.linalg.norm(s_ref.com[-1])),
            "wall_per_sim_s": {f"{law} {solver}": model_runs[(law, solver)].wall_per_sim_s
                               for (law, solver) in model_runs},
        }
    return out


def coarseness(run: dict) -> float:
    """The step, or for dopri5 the tolerance: larger is cheaper and less accurate."""
    return run["rtol"] if run["solver"] == "dopri5" else run["dt"]


def sweep_rows(out: dict) -> list[dict]:
    """The sweep rows in table order: scenario, law, solver, then coarsest first."""
    scen = list(dict.fromkeys(row["run"]["scenario"] for row in out["sweeps"]))
    laws, solvers = list(LAWS), ["euler", "rk4", "dopri5", "implicit"]
    return sorted(out["sweeps"], key=lambda r: (scen.index(r["run"]["scenario"]), laws.index(r["run"]["law"]),
                                                solvers.index(r["run"]["solver"]), -coarseness(r["run"])))


def knees(out: dict, tol: float = 1e-3) -> list[dict]:
    """Per scenario, law and solver: the coarsest run whose CoM error after 30 s is below tol
    and stays below it at every finer step (or tighter tolerance) of the sweep."""
    groups: dict = {}
    for row in sweep_rows(out):
        run = row["run"]
        groups.setdefault((run["scenario"], run["law"], run["solver"]), []).append(row)
    best = []
    for rows in groups.values():  # coarsest first
        ok = [not r["failed"] and r["errors"].get("com", math.inf) < tol for r in rows]
        for i in range(len(rows)):
            if all(ok[i:]):
                best.append(rows[i])
                break
    return best


def knob(run: dict) -> str:
    return f"rtol {run['rtol']:g}" if run["solver"] == "dopri5" else f"{run['dt'] * 1e3:g} ms"


def fmt_e(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.2g}"


def markdown(out: dict, meta: dict) -> str:
    lines = [
        "# Work-precision benchmark",
        "",
        f"`{meta['command']}`: {meta['machine']}, {meta['threads']} threads, {meta['duration']:g} s of motion per "
        f"rollout, total wall time {meta['wall']:.0f} s. Wall times are per simulated second, one rollout per "
        "thread, from this one run on a machine shared with other work: compare them within the table.",
        "",
        "Errors after the run against a converged reference of the same friction law: CoM (mm), heading (deg), "
        "RMS over the run of the CoM position (mm), RMS body shape in the CoM frame with zero mean heading "
        "(mm; the measure of the paper's Figs. 13-14).",
        "",
        "## References",
        "",
        "| scenario | law | reference | distance (mm) | its uncertainty: CoM (mm) | heading (deg) | shape (mm) |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: |",
    ]
    for r in out["references"]:
        u = r["uncertainty"]
        lines.append(f"| {r['scenario']} | {r['law']} | {r['reference'].split('/')[-1]} | {r['distance'] * 1e3:.1f} "
                     f"| {fmt_e(u.get('com', math.nan) * 1e3)} | {fmt_e(math.degrees(u.get('heading', math.nan)))} "
                     f"| {fmt_e(u.get('shape', math.nan) * 1e3)} |")
    lines += ["", "(uncertainty: the reference against the same solver at twice its step or ten times its "
              "tolerance.)", "", "## Time-step error", ""]
    for s in dict.fromkeys(row["run"]["scenario"] for row in out["sweeps"]):
        lines += [f"### {s}", "", "| law | solver | step | ms per sim. s | steps | CoM (mm) | heading (deg) "
                  "| CoM path RMS (mm) | shape (mm) |", "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: "
                  "| ---: |"]
        for row in sweep_rows(out):
            run = row["run"]
            if run["scenario"] != s:
                continue
            if row["failed"]:
                lines.append(f"| {run['law']} | {run['solver']} | {knob(run)} | failed | | | | | |")
                continue
            e = row["errors"]
            lines.append(f"| {run['law']} | {run['solver']} | {knob(run)} | {row['wall_per_sim_s'] * 1e3:.2f} "
                         f"| {row['steps']} | {fmt_e(e.get('com', math.nan) * 1e3)} "
                         f"| {fmt_e(math.degrees(e.get('heading', math.nan)))} "
                         f"| {fmt_e(e.get('path', math.nan) * 1e3)} | {fmt_e(e.get('shape', math.nan) * 1e3)} |")
        lines.append("")
    for tol in (1e-3, 1e-4):
        lines += [f"## The coarsest step (tolerance) of each solver with a CoM error under {tol * 1e3:g} mm at it "
                  "and at every finer one", "",
                  "| scenario | law | solver | step | ms per sim. s | CoM (mm) |",
                  "| --- | --- | --- | ---: | ---: | ---: |"]
        for row in knees(out, tol):
            run = row["run"]
            lines.append(f"| {run['scenario']} | {run['law']} | {run['solver']} | {knob(run)} "
                         f"| {row['wall_per_sim_s'] * 1e3:.2f} | {row['errors']['com'] * 1e3:.3g} |")
        lines.append("")
    if out["regularisation"]:
        lines += ["## Regularisation error: converged tanh against converged exact Coulomb", "",
                  "| scenario | eps (m/s) | CoM (mm) | % of distance | heading (deg) | CoM path RMS (mm) |",
                  "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for r in out["regularisation"]:
            e = r["errors"]
            lines.append(f"| {r['scenario']} | {r['law'].split()[1]} | {e['com'] * 1e3:.3g} "
                         f"| {100 * e['com'] / r['distance']:.2g} | {math.degrees(e['heading']):.2g} "
                         f"| {e['path'] * 1e3:.2g} |")
    if out["model"]:
        m = out["model"]
        e = m["errors_simplified_vs_complete"]
        w = m["wall_per_sim_s"]
        lines += ["", "## Simplified (l1 = 0) against complete (l1 > 0) model", "",
                  "The paper's robot (`paper_robot`, Table 2) and its simplified model: point links, each segment "
                  "the full pitch 2 l1 + l2 (same body length, inertia and angles between links). Both converged "
                  "(dopri5 rtol 1e-11), tanh eps 1e-3.", "",
                  "| | complete | simplified |", "| --- | ---: | ---: |",
                  f"| distance after the run (mm) | {m['distance_complete'] * 1e3:.1f} "
                  f"| {m['distance_simplified'] * 1e3:.1f} |",
                  f"| ms per sim. s, implicit 1 ms | {w['complete implicit'] * 1e3:.2f} "
                  f"| {w['simplified implicit'] * 1e3:.2f} |",
                  f"| ms per sim. s, dopri5 rtol 1e-11 | {w['complete dopri5'] * 1e3:.2f} "
                  f"| {w['simplified dopri5'] * 1e3:.2f} |", "",
                  f"Simplified against complete: CoM {e['com'] * 1e3:.1f} mm "
                  f"({100 * e['com'] / m['distance_complete']:.1f} % of the distance), heading "
                  f"{math.degrees(e['heading']):.2f} deg, shape RMS {e['shape'] * 1e3:.2f} mm."]
    return "\n".join(lines) + "\n"


#: the rows of docs/benchmarks.md's summary table: (law, solver, step in s or dopri5's rtol)
SUMMARY_ROWS = [("tanh 1e-3", "euler", 1e-4), ("tanh 1e-3", "euler", 2e-4), ("tanh 1e-3", "rk4", 2e-4),
                ("tanh 1e-3", "dopri5", 1e-6)]
SUMMARY_ROWS += [("tanh 1e-3", "implicit", dt) for dt in (1e-4, 1e-3, 5e-3, 1e-2, 2e-2, 5e-2)]
SUMMARY_ROWS += [("coulomb", "implicit", dt) for dt in (1e-4, 1e-3, 1e-2, 5e-2)]


def summary_table(out: dict) -> str:
    """docs/benchmarks.md's table: per row of SUMMARY_ROWS and scenario, the wall time per
    simulated second (ms) and the CoM error after the run (mm) (``python
    scripts/check_claims.py --write`` puts it there)."""
    def fig(x: float) -> str:
        return f"{x:.1e}".replace("e-0", "e-") if x < 1e-3 else f"{x:.2g}"

    scen = list(dict.fromkeys(row["run"]["scenario"] for row in out["sweeps"]))
    cells = {(r["run"]["law"], r["run"]["solver"], coarseness(r["run"]), r["run"]["scenario"]): r
             for r in out["sweeps"]}
    lines = ["| law | solver | step | " + " | ".join(scen) + " |", "| --- | --- | ---: |" + " ---: |" * len(scen)]
    for law, solver, knob_value in SUMMARY_ROWS:
        run = {"solver": solver, "dt": knob_value, "rtol": knob_value}
        step = knob(run).replace("e-0", "e-")
        if (law, solver, knob_value) == ("tanh 1e-3", "implicit", 1e-3):
            step = f"**{step} (default)**"
        row = [cells[(law, solver, knob_value, s)] for s in scen]
        lines.append(f"| {law} | {solver} | {step} | " + " | ".join(
            f"{r['wall_per_sim_s'] * 1e3:.1f}, {fig(r['errors']['com'] * 1e3)}" if r["wall_per_sim_s"] >= 1e-3
            else f"{r['wall_per_sim_s'] * 1e3:.2f}, {fig(r['errors']['com'] * 1e3)}" for r in row) + " |")
    return "\n".join(lines) + "\n"


def plot(out: dict, path: Path, metric: str, unit_scale: float, unit: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scen = list(dict.fromkeys(row["run"]["scenario"] for row in out["sweeps"]))
    cols = min(2, len(scen))
    rows_n = math.ceil(len(scen) / cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(6 * cols, 4.5 * rows_n), squeeze=False)
    styles = {"euler": "o-", "rk4": "s-", "dopri5": "^-", "implicit": "D-"}
    colors = {"tanh 1e-3": "C0", "tanh 1e-4": "C1", "coulomb": "C3"}
    for ax, s in zip(axes.flat, scen):
        series: dict = {}
        for row in sweep_rows(out):
            run = row["run"]
            e = row["errors"].get(metric)
            if run["scenario"] != s or row["failed"] or e is None:
                continue
            series.setdefault((run["law"], run["solver"]), []).append((max(e * unit_scale, 1e-9),
                                                                       row["wall_per_sim_s"] * 1e3))
        for (law, solver), pts in sorted(series.items()):
            x, y = zip(*pts)
            ax.loglog(x, y, styles[solver], color=colors.get(law, "k"), ms=4, label=f"{solver}, {law}",
                      alpha=0.85, fillstyle="none" if solver != "implicit" else "full")
        if metric == "com":
            ax.axvline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_title(s)
        ax.set_xlabel(f"{metric} error after the run ({unit})")
        ax.set_ylabel("wall time per simulated second (ms)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(scen):]:
        ax.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="directory for the results")
    p.add_argument("--threads", type=int, default=min(2, os.cpu_count() or 1))
    p.add_argument("--quick", action="store_true", help="smoke run: one scenario, 3 s, a few runs")
    p.add_argument("--no-plot", action="store_true")
    args = p.parse_args(argv)
    t_start = time.perf_counter()
    if args.quick:
        scen, duration, sweeps, refs = ["straight"], 3.0, QUICK_SWEEPS, QUICK_REFERENCES
    else:
        scen, duration, sweeps, refs = list(scenarios()), 30.0, FULL_SWEEPS, FULL_REFERENCES
    bench = Bench(duration, args.threads, scen)
    runs = build_runs(sweeps, refs, scen, model_cmp=not args.quick)
    print(f"{len(runs)} rollouts of {duration:g} s on {args.threads} threads", flush=True)
    results = bench.run_all(runs)
    out = analyse(bench, results, refs)
    meta = {
        "command": "python benchmarks/work_precision.py" + (" --quick" if args.quick else ""),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        "threads": args.threads,
        "duration": duration,
        "wall": time.perf_counter() - t_start,
        "softsnake": ss.__version__,
    }
    out["meta"] = meta
    args.out.mkdir(parents=True, exist_ok=True)
    text = markdown(out, meta)
    print(text)
    (args.out / "work_precision.md").write_text(text)
    (args.out / "work_precision.json").write_text(json.dumps(out, indent=1, default=str) + "\n")
    if not args.no_plot:
        plot(out, args.out / "work_precision.png", "com", 1e3, "mm")
        plot(out, args.out / "work_precision_shape.png", "shape", 1e3, "mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
