"""Plots of a recording beside a simulation, as the paper's Figs. 10-16."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._core import SnakeModel
from ..extras import pyplot
from .measure import Measurements, align_path, body_shapes, in_com_frame, shape_rms


def _plt():
    return pyplot("the plots of softsnake.tools")


def plot_all(model: SnakeModel, rec: Measurements, sim: Measurements | None, out: str | Path) -> list[Path]:
    """Writes curvatures.png (Figs. 10-12), shapes.png (Fig. 13), shape_rms.png
    (Fig. 14, with a simulation), com_speed.png (Fig. 15) and path.png (the CoM
    paths, heading and tail angle, Fig. 16) into ``out``: the recording solid,
    the simulation dashed. Returns the paths written."""
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)

    n_seg = rec.kappa.shape[1]
    fig, axes = plt.subplots(n_seg, 1, figsize=(9, 1.8 * n_seg), sharex=True)
    for j, ax in enumerate(np.atleast_1d(axes)):
        ax.plot(rec.t, rec.kappa[:, j], "-", lw=0.9, label="recording (Algorithm 1)")
        if sim is not None:
            ax.plot(sim.t, sim.kappa[:, j], "--", lw=1.1, label="simulation")
        ax.set_ylabel(f"kappa {j + 1} (1/m)")
    np.atleast_1d(axes)[0].legend(loc="upper right", fontsize=8)
    np.atleast_1d(axes)[-1].set_xlabel("t (s)")
    save(fig, "curvatures.png")

    picks = np.linspace(0, len(rec.t) - 1, 6)[1:-1].round().astype(int)
    fig, axes = plt.subplots(1, len(picks), figsize=(3.2 * len(picks), 3.2))
    sr = in_com_frame(body_shapes(model, rec), rec.com, rec.heading)
    ss = in_com_frame(body_shapes(model, sim), sim.com, sim.heading) if sim is not None else None
    for ax, k in zip(axes, picks):
        ax.plot(sr[k, :, 0], sr[k, :, 1], "-", label="recording")
        ax.plot(sr[k, 0, 0], sr[k, 0, 1], "o", ms=3, c="k")  # the head
        if ss is not None:
            ax.plot(ss[k, :, 0], ss[k, :, 1], "--", label="simulation")
        ax.set_title(f"t = {rec.t[k]:.1f} s")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, CoM frame)")
    axes[0].legend(fontsize=8)
    save(fig, "shapes.png")

    if sim is not None:
        rms = shape_rms(model, rec, sim)
        fig, ax = plt.subplots(figsize=(9, 3))
        ax.plot(rec.t, 100 * rms / model.body_length)
        ax.axhline(
            100 * rms.mean() / model.body_length,
            ls=":",
            c="k",
            label=f"mean {1e3 * rms.mean():.2f} mm = {100 * rms.mean() / model.body_length:.2f} % of the body",
        )
        ax.set_xlabel("t (s)")
        ax.set_ylabel("shape RMS (% body length)")
        ax.legend()
        save(fig, "shape_rms.png")

    fig, ax = plt.subplots(figsize=(9, 3))
    ax.plot(rec.t, 1e3 * rec.speed, "-", label="recording")
    if sim is not None:
        ax.plot(sim.t, 1e3 * sim.speed, "--", label="simulation")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("CoM speed (mm/s)")
    ax.legend()
    save(fig, "com_speed.png")

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    a1.plot(rec.com[:, 0], rec.com[:, 1], "-", label="recording")
    if sim is not None:
        _, _, aligned = align_path(rec.com, sim.com)
        a1.plot(aligned[:, 0], aligned[:, 1], "--", label="simulation (aligned)")
    a1.set_aspect("equal")
    a1.set_xlabel("x (m)")
    a1.set_ylabel("y (m)")
    a1.legend()
    a2.plot(rec.t, np.degrees(rec.tail_angle), "-", c="C0", label="tail angle, recording")
    a2.plot(rec.t, np.degrees(rec.heading), "-", c="C2", lw=0.8, label="heading, recording")
    if sim is not None:
        # in the recording's frame: the simulation starts at heading 0
        shift = rec.heading[0] - sim.heading[0]
        a2.plot(sim.t, np.degrees(sim.tail_angle + shift), "--", c="C1", label="tail angle, simulation")
        a2.plot(sim.t, np.degrees(sim.heading + shift), "--", c="C3", lw=0.8, label="heading, simulation")
    a2.set_xlabel("t (s)")
    a2.set_ylabel("angle (deg)")
    a2.legend(fontsize=8)
    save(fig, "path.png")
    return written
