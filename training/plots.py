"""The figures of training and evaluation: the learning curve of a run, the
trajectories, headings and curvatures of evaluated policies, and GIFs of a
policy's gait."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from softsnake.extras import pyplot

from .config import ENV_IDS
from .metrics import SMOOTH_SECONDS, smooth

__all__ = [
    "GIF_SIZE",
    "GIF_SPEEDUP",
    "copy_learning_curve",
    "learning_curve_figure",
    "plot_all",
    "plot_learning_curve",
    "write_gif",
]

#: The GIFs of the gaits play at this many times real time ...
GIF_SPEEDUP = 2.0
#: ... and are this many pixels square (the snake about 60 px long).
GIF_SIZE = 480


def plot_learning_curve(run_dir: Path, path: Path | None = None) -> Path | None:
    """Writes :func:`learning_curve_figure` of a run directory to ``path``
    (default: its ``learning_curve.png``); None when the run has no logs."""
    plt = pyplot("the learning curve")
    run_dir = Path(run_dir)
    if not (run_dir / "monitor.csv").exists() and not (run_dir / "validation.csv").exists():
        return None
    fig = learning_curve_figure(run_dir)
    path = path or run_dir / "learning_curve.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def learning_curve_figure(run_dir: Path) -> Any:
    """Episode return (VecMonitor) and validation drift/speed against
    environment steps, from a run directory, with the final model (the saved
    ``model.zip``, at ``run.json``'s ``env_steps``) marked on each panel."""
    plt = pyplot("the learning curve")
    from matplotlib.ticker import EngFormatter, MaxNLocator  # noqa: PLC0415

    run_dir = Path(run_dir)
    val = run_dir / "validation.csv"
    run = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").exists() else {}
    n_envs = int(run.get("config", {}).get("n_envs", 1))
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    starts = [int(sg.get("start_steps", 0)) for sg in run.get("segments", [])] or [0]
    r_all, s_all = [], []
    for block, start in enumerate(starts):
        f = run_dir / ("monitor.csv" if block == 0 else f"monitor_{block}.csv")
        if not f.exists():
            continue
        with open(f) as fh:
            data = [r for r in list(csv.reader(fh))[2:] if len(r) >= 3]
        if data:
            r_all.append(np.array([float(x[0]) for x in data]))
            # the episodes of all environments in completion order
            s_all.append(start + np.cumsum([float(x[1]) for x in data]))
    if r_all:
        r, steps = np.concatenate(r_all), np.concatenate(s_all)
        w = max(1, min(len(r) // 10, 4 * n_envs))
        axes[0].plot(steps, r, ".", ms=2, alpha=0.3, color="C0")
        if len(r) >= w:
            axes[0].plot(steps[w - 1 :], np.convolve(r, np.ones(w) / w, "valid"), color="C0", label=f"mean of {w}")
    axes[0].set_title("episode return (training snakes)")
    axes[0].set_xlabel("environment steps")
    if val.exists():
        with open(val) as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            ts = np.array([float(r["timesteps"]) for r in rows])
            axes[1].plot(ts, [float(r["drift_deg_per_m"]) for r in rows], "o-", color="C3")
            axes[1].axhline(3.0, ls="--", color="k", lw=0.8, label="target 3 deg/m")
            axes[1].set_yscale("log")
            axes[2].plot(ts, [float(r["speed_mm_s"]) for r in rows], "o-", color="C2")
    axes[1].set_title("heading drift (validation snakes), deg/m")
    axes[2].set_title("speed (validation snakes), mm/s")
    final = run.get("env_steps")
    for ax in axes:
        if final:
            ax.axvline(float(final), color="k", ls=":", lw=1.2, label=f"final model ({float(final) / 1e3:.0f}k steps)")
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        # at most 5 ticks, as 200k, 400k, ...: the labels never run together
        ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
        ax.xaxis.set_major_formatter(EngFormatter(sep=""))
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(f"PPO learning curve: {run_dir.name}")
    fig.tight_layout()
    return fig


def plot_all(out: Path, eps: dict[str, Any], labels: dict[str, str]) -> None:
    """``trajectories.png``, ``heading.png`` and ``curvatures.png`` of the
    episodes ``eps`` of each policy (``labels``: their names)."""
    plt = pyplot("the evaluation's figures")

    colours = {label: f"C{k}" for k, label in enumerate(eps)}
    zorder = {label: 10 - k for k, label in enumerate(eps)}  # the first policy on top
    # trajectories
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    for label, ep in eps.items():
        c = colours[label]
        for i in range(ep.com.shape[1]):
            axes[0].plot(
                ep.com[:, i, 0],
                ep.com[:, i, 1],
                color=c,
                lw=0.7,
                alpha=0.4,
                zorder=zorder[label],
                label=labels[label] if i == 0 else None,
            )
        u = np.stack([np.cos(ep.target_heading), np.sin(ep.target_heading)], -1)
        rel = ep.com - ep.origin[None]
        along = np.einsum("tbc,bc->tb", rel, u)
        lateral = rel[..., 1] * u[None, :, 0] - rel[..., 0] * u[None, :, 1]
        for i in range(ep.com.shape[1]):
            axes[1].plot(
                along[:, i],
                1e3 * lateral[:, i],
                color=c,
                lw=0.7,
                alpha=0.5,
                zorder=zorder[label],
                label=labels[label] if i == 0 else None,
            )
    ax = axes[0]
    ax.axhline(0.0, color="k", lw=0.6, ls="--")
    ax.plot([1.0, 1.0], [-0.05, 0.05], "k-", lw=1.5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    axes[1].axvline(1.0, color="k", lw=0.8, ls=":")
    axes[1].set_xlim(0.0, 3.0)
    axes[1].set_ylim(-120.0, 120.0)
    axes[1].set_xlabel("advance along the target line (m)")
    axes[1].set_ylabel("lateral offset (mm)")
    axes[1].grid(alpha=0.3)
    n = next(iter(eps.values())).com.shape[1]
    t_end = next(iter(eps.values())).t[-1]
    axes[0].set_title(f"CoM paths of {n} held-out snakes, {t_end:.0f} s (target line y = 0)")
    axes[1].set_title("offset from the target line, zoomed (the open loop leaves the frame)")
    leg = axes[0].legend(fontsize=8, loc="best")
    for h in leg.legend_handles:
        h.set_linewidth(2.5)
        h.set_alpha(1.0)
    fig.tight_layout()
    fig.savefig(out / "trajectories.png", dpi=90)
    plt.close(fig)

    # heading against time (Fig. 16)
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.2))
    for label, ep in eps.items():
        c = colours[label]
        err = np.degrees(ep.heading - ep.target_heading[None])
        axes[0].plot(ep.t, err[:, 0], color=c, lw=0.8, label=labels[label])
        sm = smooth(err, max(1, int(round(SMOOTH_SECONDS / ep.control_period))))
        med = np.median(sm, axis=1)
        lo, hi = np.percentile(sm, [25, 75], axis=1)
        axes[1].plot(ep.t, med, color=c, lw=1.2, label=labels[label])
        axes[1].fill_between(ep.t, lo, hi, color=c, alpha=0.2)
    axes[0].set_title("heading of held-out snake 0 (as the paper's Fig. 16)")
    axes[1].set_title(f"heading over all snakes ({SMOOTH_SECONDS:.0f} s Hann average): median and quartiles")
    for ax in axes:
        ax.set_xlabel("time (s)")
        ax.set_ylabel("heading - target (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    lim = max(
        10.0,
        min(200.0, 1.1 * max(np.abs(np.degrees(ep.heading[:, 0] - ep.target_heading[0])).max() for ep in eps.values())),
    )
    axes[0].set_ylim(-lim, lim)
    axes[1].set_ylim(-45.0, 45.0)  # the open-loop gait's circling leaves the frame
    fig.tight_layout()
    fig.savefig(out / "heading.png", dpi=90)
    plt.close(fig)

    # curvatures against time (Figs. 10-12)
    k = len(eps)
    fig, axes = plt.subplots(k, 1, figsize=(10, 2.4 * k), sharex=True, squeeze=False)
    for ax, (label, ep) in zip(axes[:, 0], eps.items()):
        m = ep.t <= 10.0
        for j in range(ep.kappa.shape[2]):
            ax.plot(ep.t[m], ep.kappa[m, 0, j], lw=1.0, label=f"segment {j + 1}")
        ax.set_ylabel("curvature (1/m)")
        ax.set_title(f"{labels[label]}: segment curvatures of held-out snake 0 (as Figs. 10-12)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(out / "curvatures.png", dpi=90)
    plt.close(fig)


class _SingleEnvPolicy:
    """A batch policy as the obs -> action callable of ``record_episode``."""

    def __init__(self, policy: Any, dt: float) -> None:
        self.policy, self.dt, self.k = policy, dt, 0
        policy.reset(1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        a = self.policy(np.asarray(obs, np.float32)[None], self.k * self.dt)[0]
        self.k += 1
        return a


def write_gif(path: Path, policy: Any, env_kwargs: dict[str, Any], task: str, seed: int, seconds: float) -> Path:
    """A GIF of ``policy`` on the snake of ``seed`` for ``seconds``, at
    :data:`GIF_SPEEDUP` times real time, labelled with the policy's name, the
    time and the speed-up."""
    from softsnake.envs import record_episode  # noqa: PLC0415

    kw = dict(env_kwargs)
    kw["episode_seconds"] = seconds + 1.0
    dt = 0.05 if "control_period" not in kw else float(kw["control_period"])
    single = _SingleEnvPolicy(policy, dt)
    return record_episode(
        ENV_IDS[task],
        policy=single,
        path=path,
        seed=seed,
        fps=GIF_SPEEDUP / dt,
        max_steps=int(round(seconds / dt)),
        label=getattr(policy, "name", None),
        width=GIF_SIZE,
        height=GIF_SIZE,
        **kw,
    )


def copy_learning_curve(run_dir: Path, out: Path) -> Path | None:
    """``out/learning_curve.png`` of a run directory: drawn from its logs, or
    copied when only the image is there."""
    target = out / "learning_curve.png"
    if (run_dir / "monitor.csv").exists() or (run_dir / "validation.csv").exists():
        return plot_learning_curve(run_dir, target)
    if (run_dir / "learning_curve.png").exists():
        shutil.copyfile(run_dir / "learning_curve.png", target)
        return target
    return None
