"""The paper's Fig. 17 sweep: CoM speed of the square-wave valve gait over 56
frequencies x 31 pressures (1736 rollouts of 30 s in one batch), its wall time
and its error against a converged reference, for several solver steps; a contour
plot with 2 mm/s levels as in the paper.

    python benchmarks/fig17_sweep.py                       # table, plot, benchmarks/fig17_sweep.md
    python benchmarks/fig17_sweep.py --make-reference      # recompute the 1 ms reference (minutes)

The reference (``benchmarks/fig17_reference.json``, implicit solver at 1 ms) is
what ``tests/python/test_fig17.py`` checks the default sweep step against at
every grid point.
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

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "fig17_reference.json"


def make_reference(dt: float, path: Path) -> dict:
    speeds, wall = f17.sweep(dt=dt)
    ref = {
        "solver": "implicit",
        "dt": dt,
        "duration_s": f17.DURATION,
        "t_settle_s": f17.T_SETTLE,
        "record_dt_s": f17.RECORD_DT,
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
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    levels = np.arange(0.0, speeds.max() + 2.0, 2.0)
    cs = ax.contourf(f17.FREQS, f17.PRESSURES, speeds, levels=levels, cmap="jet")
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
    p.add_argument("--dt", type=float, action="append", help="solver steps to time (repeatable; default 20, 10, 5 ms)")
    p.add_argument("--make-reference", action="store_true", help="recompute the reference first")
    p.add_argument("--reference-dt", type=float, default=1e-3)
    p.add_argument("--out", type=Path, default=HERE / "fig17_sweep.md")
    p.add_argument("--plot", type=Path, default=HERE / "fig17_sweep.png")
    args = p.parse_args()
    ref = make_reference(args.reference_dt, REFERENCE) if args.make_reference else load_reference()
    ref_speeds = np.array(ref["speeds_mm_s"])
    dts = args.dt or [0.02, 0.01, 0.005]
    rows = []
    default_speeds = None
    for dt in dts:
        speeds, wall = f17.sweep(dt=dt)
        err = np.abs(speeds / ref_speeds - 1.0)
        k = np.unravel_index(np.argmax(err), err.shape)
        rows.append((dt, wall, err.max(), np.quantile(err, 0.99), err.mean(), f17.FREQS[k[1]], f17.PRESSURES[k[0]]))
        if abs(dt - 0.005) < 1e-12:
            default_speeds = speeds
    if default_speeds is None:
        default_speeds = ref_speeds
    best = f17.optimal_frequencies(default_speeds)
    peak = default_speeds.max(axis=1)
    lines = [
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f} at the end);"
        f" 56 x 31 = 1736 rollouts of {f17.DURATION:.0f} s, square-wave valve gait, paper_simulation model,"
        f" implicit solver, one `rollout_many` batch on all cores. Error: relative, against the reference"
        f" (implicit, {ref['dt'] * 1e3:g} ms; `benchmarks/fig17_reference.json`).",
        "",
        "| step (ms) | wall time (s) | max error | 99th percentile | mean error | worst point |",
        "| ---: | ---: | ---: | ---: | ---: | --- |",
    ]
    for dt, wall, emax, e99, emean, fw, pw in rows:
        lines.append(
            f"| {dt * 1e3:g} | {wall:.2f} | {100 * emax:.2f} % | {100 * e99:.2f} % | {100 * emean:.3f} % |"
            f" {fw:.2f} Hz, {pw:.2f} psi |"
        )
    lines += [
        "",
        "The paper's two observations, on the 5 ms sweep:",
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
    plot(default_speeds, args.plot, "Fig. 17: square-wave valve gait, 56 x 31 grid (implicit, 5 ms)")
    print(f"wrote {args.out} and {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
