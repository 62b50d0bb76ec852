"""Reproduce the paper's simulation figures with the Rust core, and write a report.

``python -m softsnake.demo --out runs/demo`` writes ``report.md`` and PNG plots:

* ``fig6_trajectory.png``: initial and final body shapes and the head's path
  (paper Fig. 6), for the prescribed serpentine gait (Eq. 21) of Figs. 6-7;
* ``fig7_com.png``: CoM position and speed against time (Fig. 7);
* ``fig11_curvatures.png``: segment curvatures under the square-wave valve gait
  (Fig. 11: square-wave pressures smoothed by the actuator dynamics, Eq. 22);
* ``fig16_heading.png``: heading and tail angle against time (Fig. 16), for the
  nominal snake and for one with a curvature offset that makes it circle;
* ``fig17_sweep.png``: CoM speed of the valve gait over frequency and pressure
  (Fig. 17, on a coarser grid than the paper's 56 x 31 unless ``--full-sweep``).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

import softsnake as ss
from softsnake import fig17
from softsnake.cli_args import guarded, output_folder, parser
from softsnake.extras import COLORMAP, pyplot


def _speed(traj, t0: float) -> float:
    """Mean path speed (m/s) after t0."""
    i0 = int(np.searchsorted(traj.t, t0))
    path = np.sum(np.linalg.norm(np.diff(traj.com[i0:], axis=0), axis=1))
    return float(path / (traj.t[-1] - traj.t[i0]))


def _finish(fig, ax, path: Path, xlabel: str, ylabel: str, title: str, legend_fontsize: int) -> None:
    """Labels ``ax`` (axes, title, legend), then saves ``fig`` to ``path``."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=legend_fontsize)
    _save(fig, path)


def _save(fig, path: Path, rect: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)) -> None:
    """Saves ``fig`` to ``path`` (120 dpi, tight layout inside ``rect``) and closes it."""
    plt = pyplot("the demo's figures")
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _body(model, traj, k: int) -> np.ndarray:
    """The body at record k as a polyline (links straight, segments as arcs)."""
    return ss.body_outline(model, traj.theta[k], traj.links[k], traj.kappa[k], samples=12)


def fig6_figure(model, traj) -> Any:
    """Fig. 6 (a matplotlib figure): the head's path and the body at the first
    and last record of ``traj``, the legend in a strip below the axis label."""
    plt = pyplot("the demo's figures")
    fig, ax = plt.subplots(figsize=(9, 2.2))
    head = traj.links[:, 0, :]
    ax.plot(head[:, 0], head[:, 1], lw=0.8, label="head")
    for k, style in [(0, "k-"), (len(traj.t) - 1, "r-")]:
        body = _body(model, traj, k)
        ax.plot(body[:, 0], body[:, 1], style, lw=2, label=f"body at t = {traj.t[k]:.0f} s")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Fig. 6: serpentine locomotion")
    # a figure legend in a strip of its own at the bottom: never over the x label
    fig.legend(loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0.0, 0.12, 1.0, 1.0))
    return fig


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    p = parser("softsnake.demo", __doc__)
    p.add_argument("--out", type=output_folder, default="runs/demo", help="output folder")
    p.add_argument("--full-sweep", action="store_true", help="the paper's 56 x 31 grid for Fig. 17 (default: 15 x 7)")
    return p


@guarded("softsnake.demo")
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    plt = pyplot("the demo's figures")

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# softsnake: the paper's simulations", ""]

    model = ss.SnakeModel.paper_simulation()
    gait = ss.Serpentine(amplitude=21.0, omega=2 * math.pi / 3)
    t0 = time.perf_counter()
    traj = ss.rollout(model, gait, duration=30.0, dt=1e-3, solver="implicit", record_dt=0.02)
    wall = time.perf_counter() - t0
    v = _speed(traj, 6.0)
    lines += [
        "## Figs. 6-7: serpentine gait (Eq. 21), paper_simulation",
        "",
        f"- {model!r}",
        f"- gait: alpha = 21 1/m, omega = 2 pi / 3 rad/s, delta = 2 pi / N; 30 s, implicit solver, dt = 1 ms,"
        f" wall time {wall * 1e3:.0f} ms",
        f"- CoM after 30 s: ({traj.com[-1, 0]:.4f}, {traj.com[-1, 1]:.4f}) m; mean speed {v * 1e3:.1f} mm/s"
        f" ({v / model.body_length:.2f} body lengths/s)",
        "",
        "![](fig6_trajectory.png) ![](fig7_com.png)",
        "",
    ]
    _save(fig6_figure(model, traj), out / "fig6_trajectory.png", rect=(0.0, 0.12, 1.0, 1.0))

    fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    axs[0].plot(traj.t, traj.com[:, 0], label="x")
    axs[0].plot(traj.t, traj.com[:, 1], label="y")
    axs[0].set_ylabel("CoM (m)")
    axs[0].legend()
    axs[1].plot(traj.t, np.linalg.norm(traj.com_vel, axis=1) * 1e3)
    axs[1].set_ylabel("CoM speed (mm/s)")
    axs[1].set_xlabel("t (s)")
    axs[0].set_title("Fig. 7: CoM position and velocity")
    _save(fig, out / "fig7_com.png")

    valves = ss.SquareWaveValves(frequency=1 / 3, pressure=3.75)
    vt = ss.rollout(model, valves, duration=20.0, dt=1e-3, solver="implicit", record_dt=0.02)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for j, style in enumerate(["-", "o", "--", "^"][: model.n_links - 1]):
        kw = {"markevery": 25, "ms": 3} if style in "o^" else {}
        ax.plot(vt.t, vt.kappa[:, j], style if style not in "o^" else "-" + style, lw=1, label=f"segment {j + 1}",
                **kw)
    _finish(fig, ax, out / "fig11_curvatures.png", "t (s)", "curvature (1/m)",
            "Fig. 11: curvatures under the square-wave valve gait (1/3 Hz, 3.75 psi)", 8)
    lines += [
        "## Fig. 11: valve gait through the actuator dynamics (Eq. 22)",
        "",
        f"- square wave at 1/3 Hz, 3.75 psi: steady curvature amplitude {np.abs(vt.kappa[500:]).max():.1f} 1/m"
        f" (Table 2: alpha = 21 1/m); CoM speed {_speed(vt, 6.0) * 1e3:.1f} mm/s",
        "",
        "![](fig11_curvatures.png)",
        "",
    ]

    biased = ss.rollout(model, ss.Serpentine(amplitude=21.0, omega=2 * math.pi / 3, bias=[1.0, 0.5, 0.0, 0.5]),
                        duration=30.0, dt=1e-3, solver="implicit", record_dt=0.02)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for tr, name in [(traj, "nominal"), (biased, "curvature offset (1, 0.5, 0, 0.5) 1/m")]:
        ax.plot(tr.t, np.degrees(tr.theta[:, -1]), lw=1, label=f"tail angle, {name}")
        ax.plot(tr.t, np.degrees(tr.heading), lw=2, label=f"heading, {name}")
    _finish(fig, ax, out / "fig16_heading.png", "t (s)", "angle (deg)", "Fig. 16: tail angle and heading", 7)
    drift = (biased.heading[-1] - biased.heading[300]) / (biased.t[-1] - biased.t[300])
    lines += [
        "## Fig. 16: heading drift",
        "",
        f"- nominal gait: heading rate {(traj.heading[-1] - traj.heading[300]) / 24:.2e} rad/s (straight);"
        f" with a curvature offset: {math.degrees(drift):.2f} deg/s, a circle of radius"
        f" {_speed(biased, 6.0) / drift:.2f} m",
        "",
        "![](fig16_heading.png)",
        "",
    ]

    nf, npr = (56, 31) if args.full_sweep else (15, 7)
    freqs = np.linspace(0.16, 1.5, nf)
    pressures = np.linspace(3.125, 5.0, npr)
    sweep_dt = 5e-3
    speeds, wall = fig17.sweep(dt=sweep_dt, freqs=freqs, pressures=pressures, model=model)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    levels = np.arange(0.0, speeds.max() + 2.0, 2.0)
    cs = ax.contourf(freqs, pressures, speeds, levels=levels, cmap=COLORMAP)
    ax.contour(freqs, pressures, speeds, levels=levels[::5], colors="k", linewidths=0.5)
    fig.colorbar(cs, label="CoM speed (mm/s)")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("pressure (psi)")
    ax.set_title(f"Fig. 17: square-wave valve gait, {nf} x {npr} grid")
    _save(fig, out / "fig17_sweep.png")
    best = np.argmax(speeds, axis=1)
    lines += [
        "## Fig. 17: CoM speed over frequency and pressure",
        "",
        f"- {nf} x {npr} gaits in one parallel batch, each simulated until its motion repeats over a"
        f" period (`periodic_many`, implicit, dt = {sweep_dt * 1e3:.0f} ms): wall time {wall:.2f} s;"
        " speed = CoM displacement over one period of the steady motion / period",
        "- optimal frequency at each pressure: "
        + ", ".join(f"{pr:.2f} psi: {freqs[i]:.2f} Hz ({speeds[k, i]:.1f} mm/s)"
                    for k, (pr, i) in enumerate(zip(pressures, best))),
        "",
        "![](fig17_sweep.png)",
        "",
    ]
    (out / "report.md").write_text("\n".join(lines))
    print("\n".join(lines))
    print(f"wrote {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
