"""The paper's Fig. 17 sweep: steady CoM speed of the square-wave valve gait over
56 frequencies x 31 pressures (1736 gaits in one batch), its wall time and its
error against a converged reference, for several solver steps and both methods
of :mod:`softsnake.fig17`; a contour plot with 2 mm/s levels as in the paper.

    python benchmarks/fig17_sweep.py                       # table, plot, benchmarks/fig17_sweep.md
    python benchmarks/fig17_sweep.py --make-reference      # recompute the 1 ms reference (minutes)

The reference (``benchmarks/fig17_reference.json``: 30 s rollouts from rest,
implicit solver at 1 ms, the speed over the last whole period) is what
``tests/python/test_fig17.py`` checks the default sweep against at every grid point.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
from pathlib import Path

import numpy as np

import softsnake as ss
import softsnake.fig17 as f17
from softsnake.extras import COLORMAP, pyplot

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "fig17_reference.json"


def make_reference(dt: float, path: Path) -> dict:
    speeds, wall = f17.sweep(dt=dt, method="rollout")
    ref = {
        "solver": "implicit",
        "dt": dt,
        "method": "rollout",
        "duration_s": f17.DURATION,
        "speed": "CoM displacement over the last whole gait period that ends by duration_s, over the period",
        "model": "paper_simulation",
        "version": ss.__version__,
        "freqs_hz": f17.FREQS.tolist(),
        "pressures_psi": f17.PRESSURES.tolist(),
        "speeds_mm_s": speeds.tolist(),
        "wall_s": wall,
    }
    path.write_text(json.dumps(ref, indent=1) + "\n")
    print(f"wrote {path} ({wall:.1f} s)")
    return ref


def load_reference(path: Path = REFERENCE) -> dict:
    return json.loads(path.read_text())


def plot(speeds: np.ndarray, path: Path, title: str) -> None:
    plt = pyplot("the Fig. 17 benchmark's plot")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    levels = np.arange(0.0, speeds.max() + 2.0, 2.0)
    cs = ax.contourf(f17.FREQS, f17.PRESSURES, speeds, levels=levels, cmap=COLORMAP)
    ax.contour(f17.FREQS, f17.PRESSURES, speeds, levels=levels[::5], colors="k", linewidths=0.5)
    best = f17.optimal_frequencies(speeds)
    ax.plot(best, f17.PRESSURES, "w.--", lw=1, label="fastest frequency")
    ax.legend(loc="upper right", fontsize=8)
    fig.colorbar(cs, label="CoM speed (mm/s), 2 mm/s levels")
    ax.set_xlabel("valve frequency (Hz)")
    ax.set_ylabel("supply pressure (psi)")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dt", type=float, action="append", help="solver steps to time (repeatable; default 10, 5, 2.5 ms)")
    p.add_argument("--make-reference", action="store_true", help="recompute the reference first")
    p.add_argument("--reference-dt", type=float, default=1e-3)
    p.add_argument("--no-rollout", action="store_true", help="skip the 30 s rollouts (the brute-force method) at 5 ms")
    p.add_argument("--out", type=Path, default=HERE / "fig17_sweep.md")
    p.add_argument("--plot", type=Path, default=HERE / "fig17_sweep.png")
    args = p.parse_args()
    ref = make_reference(args.reference_dt, REFERENCE) if args.make_reference else load_reference()
    ref_speeds = np.array(ref["speeds_mm_s"])
    dts = args.dt or [0.01, 0.005, 0.0025]
    rows = []
    default_speeds = None

    def row(method: str, dt: float, threads: int | None, speeds: np.ndarray, wall: float, info: dict | None) -> None:
        err = np.abs(speeds / ref_speeds - 1.0)
        k = np.unravel_index(np.argmax(err), err.shape)
        steps = f"{info['steps'].sum() / 1e6:.2f}M" if info else "-"
        sim = f"{info['duration'].mean():.1f}" if info else f"{f17.DURATION:.0f}"
        rows.append(
            f"| {method} | {dt * 1e3:g} | {threads or os.cpu_count()} | {wall:.2f} | {sim} | {steps} |"
            f" {100 * err.max():.2f} % | {100 * np.quantile(err, 0.99):.2f} % | {100 * err.mean():.3f} % |"
            f" {f17.FREQS[k[1]]:.2f} Hz, {f17.PRESSURES[k[0]]:.2f} psi |"
        )

    for dt in dts:
        speeds, wall, info = f17.periodic_sweep(dt=dt)
        row("periodic", dt, None, speeds, wall, info)
        if abs(dt - f17.DEFAULT_DT) < 1e-12:
            default_speeds = speeds
            speeds1, wall1, info1 = f17.periodic_sweep(dt=dt, num_threads=1)
            row("periodic", dt, 1, speeds1, wall1, info1)
    if not args.no_rollout:
        speeds, wall = f17.sweep(dt=f17.DEFAULT_DT, method="rollout")
        row("rollout", f17.DEFAULT_DT, None, speeds, wall, None)
    if default_speeds is None:
        default_speeds = ref_speeds
    best = f17.optimal_frequencies(default_speeds)
    peak = default_speeds.max(axis=1)
    lines = [
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f} at the end);"
        f" 56 x 31 = 1736 gaits, square-wave valve gait, paper_simulation model, implicit solver, one batch."
        f" Methods (softsnake.fig17): periodic = simulate whole periods from rest until the body-frame state"
        f" repeats to tol = {f17.TOL:g}; rollout = 30 s from rest. Speed: CoM displacement over one whole"
        f" period of the steady motion / period. Error: relative, against the reference"
        f" (30 s rollouts at {ref['dt'] * 1e3:g} ms; `benchmarks/fig17_reference.json`).",
        "",
        "| method | step (ms) | threads | wall time (s) | simulated s per gait | steps |"
        " max error | 99th percentile | mean error | worst point |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |",
        *rows,
        "",
        f"The paper's two observations, on the {f17.DEFAULT_DT * 1e3:g} ms sweep:",
        "",
        "- speed rises with pressure, then saturates: the fastest speed at "
        + ", ".join(f"{f17.PRESSURES[i]:.2f} psi {peak[i]:.1f} mm/s" for i in (0, 10, 20, 30)),
        "- at fixed pressure there is an optimal frequency: "
        + ", ".join(f"{f17.PRESSURES[i]:.2f} psi: {best[i]:.2f} Hz" for i in (0, 10, 20, 30)),
        "",
        f"![]({args.plot.name})",
    ]
    text = "\n".join(lines)
    print(text)
    args.out.write_text(text + "\n")
    title = f"Fig. 17: square-wave valve gait, 56 x 31 grid (implicit, {f17.DEFAULT_DT * 1e3:g} ms)"
    plot(default_speeds, args.plot, title)
    print(f"wrote {args.out} and {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
