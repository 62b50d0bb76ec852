"""Evaluates policies and baselines on one fixed set of held-out randomised snakes.

    python -m training.evaluate --policy training/policies/straight/model.zip \\
        --policy open-loop --policy heading-controller \\
        --task straight --episodes 50 --seed 12345 --out runs/eval

``--policy`` (repeatable) is a trained model (``PATH.zip`` or its directory, with
``vecnormalize.pkl`` and ``run.json`` beside it), ``open-loop`` (the paper's
square-wave valve gait at the best frequency of the scene's pressure) or
``heading-controller`` (the tuned steering baseline); without it: the committed
policy and both baselines. Snake i is drawn from the random stream
``seed + i`` (``seed >= 10000``: the training, tuning and validation streams are
all below, see ``training/common.py``), the same snakes for every policy (checked).

Writes into ``--out``: ``summary.json`` (per policy: mean, std, median, min, max
of ``heading_drift_deg_per_m``, ``lateral_deviation_m``, ``speed_mm_s``,
``speed_bl_s``, ``valve_switches_per_s`` and more, ``success_rate`` and
``time_to_goal_s`` for ``goal``; and the issue's targets, checked),
``summary.md`` and ``summary.csv`` (the table), ``per_snake.csv``, and the plots
``trajectories.png`` (all policies overlaid), ``heading.png`` (heading against
time, as the paper's Fig. 16), ``curvatures.png`` (segment curvatures against
time, as Figs. 10-12), ``gait_<policy>.gif`` (one held-out snake) and
``learning_curve.png`` (from ``--run-dir``, or the trained policy's directory).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from .baselines import load_baselines, make_baseline
from .common import (
    COMMITTED_POLICY,
    DEFAULT_EVAL_SEED,
    ENV_IDS,
    EVAL_PHYSICS_DT,
    SMOOTH_SECONDS,
    SB3Policy,
    _smooth,
    check_held_out,
    episode_metrics,
    eval_env_kwargs,
    parse_override,
    run_episodes,
    summarise,
)

#: The metrics of the contract, in table order: (key, header, scale, format).
TABLE = [
    ("heading_drift_deg_per_m", "heading drift (deg/m)", 1.0, "{:.2f}"),
    ("lateral_deviation_m", "lateral deviation after 1 m (mm)", 1e3, "{:.0f}"),
    ("speed_mm_s", "speed (mm/s)", 1.0, "{:.1f}"),
    ("speed_bl_s", "speed (body lengths/s)", 1.0, "{:.3f}"),
    ("progress_speed_mm_s", "speed along the target line (mm/s)", 1.0, "{:.1f}"),
    ("valve_switches_per_s", "valve switches per s", 1.0, "{:.1f}"),
    ("mean_abs_heading_error_deg", "mean abs heading error (deg)", 1.0, "{:.1f}"),
]
BASELINE_NAMES = ("open-loop", "heading-controller")
DEFAULT_SECONDS = {"straight": 120.0, "goal": 120.0, "speed": 60.0}


def _slug(label: str) -> str:
    if label in BASELINE_NAMES:
        return label
    p = Path(label)
    name = p.parent.name if p.name == "model.zip" else p.stem
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "policy"


def _unique_slugs(labels: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for label in labels:
        base = _slug(label)
        slug, k = base, 2
        while slug in out.values():
            slug, k = f"{base}_{k}", k + 1
        out[label] = slug
    return out


def load_policy(spec: str, obs_names: list[str], baselines: dict[str, Any]) -> Any:
    if spec in BASELINE_NAMES:
        return make_baseline(spec, obs_names, baselines)
    return SB3Policy(spec)


class _SingleEnvPolicy:
    """A batch policy as the obs -> action callable of ``record_episode``."""

    def __init__(self, policy: Any, dt: float) -> None:
        self.policy, self.dt, self.k = policy, dt, 0
        policy.reset(1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        a = self.policy(np.asarray(obs, np.float32)[None], self.k * self.dt)[0]
        self.k += 1
        return a


def evaluate(
    policies: list[str],
    task: str = "straight",
    episodes: int = 50,
    seed: int = DEFAULT_EVAL_SEED,
    out: str | Path = "runs/eval",
    episode_seconds: float | None = None,
    gif: bool = True,
    gif_seconds: float = 12.0,
    plots: bool = True,
    run_dir: str | Path | None = None,
    num_threads: int | None = None,
    scene_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Runs every policy on the same held-out snakes and writes the outputs;
    returns the summary. ``scene_overrides`` (dotted scene keys) apply to every
    policy's environment after its own keywords; ``physics_dt`` is
    ``EVAL_PHYSICS_DT`` (5 ms) unless they set it."""
    check_held_out(seed, episodes)
    scene_overrides = {"physics_dt": EVAL_PHYSICS_DT, **(scene_overrides or {})}
    if task not in ENV_IDS:
        raise ValueError(f"task must be one of {list(ENV_IDS)}, got {task!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seconds = float(episode_seconds or DEFAULT_SECONDS[task])
    seeds = list(range(seed, seed + episodes))
    baselines = load_baselines()
    from softsnake.envs.base import make_batch  # noqa: PLC0415

    probe, _, _ = make_batch(1, 0, None, 1, eval_env_kwargs(task, seconds))
    obs_names = list(probe.obs_names)
    results: dict[str, Any] = {}
    per_snake: list[dict[str, Any]] = []
    eps: dict[str, Any] = {}
    labels: dict[str, str] = {}
    pols: dict[str, Any] = {}
    env_kws: dict[str, dict[str, Any]] = {}
    models_ref = None
    for spec in policies:
        label = spec if spec in BASELINE_NAMES else str(Path(spec))
        if label in results:
            continue
        pol = load_policy(spec, obs_names, baselines)
        kw = eval_env_kwargs(task, seconds, getattr(pol, "env_kwargs", None), scene_overrides)
        t0 = time.perf_counter()
        ep = run_episodes(pol, seeds, kw, seconds, num_threads=num_threads)
        wall = time.perf_counter() - t0
        if models_ref is None:
            models_ref = ep.models
        elif ep.models != models_ref:
            raise RuntimeError(f"{label}: its environment keywords changed the randomised snakes; refusing to compare")
        rows = episode_metrics(ep)
        summ = summarise(rows, task)
        summ["name"] = pol.name
        summ["wall_s"] = wall
        summ["failures"] = ep.failures
        if isinstance(pol, SB3Policy):
            summ["run"] = {
                k: pol.run.get(k)
                for k in ("env_steps", "wall_time_s", "env_time_fraction", "env_core_time_fraction", "config_path")
            }
            summ["env_kwargs"] = pol.env_kwargs
        elif spec == "open-loop":
            summ["params"] = {"frequency_hz": pol.frequency}
        else:
            summ["params"] = pol.params()
        summ["scene_overrides"] = dict(scene_overrides)
        results[label] = summ
        for r in rows:
            per_snake.append({"policy": label, **r})
        eps[label] = ep
        labels[label] = pol.name
        pols[label] = pol
        env_kws[label] = kw
        print(
            f"{pol.name}: drift {summ['heading_drift_deg_per_m']['mean']:.2f} deg/m, "
            f"lateral {summ['lateral_deviation_m']['mean'] * 1e3:.0f} mm, "
            f"speed {summ['speed_mm_s']['mean']:.1f} mm/s, "
            f"switches {summ['valve_switches_per_s']['mean']:.1f}/s ({wall:.1f} s)",
            flush=True,
        )
    slugs = _unique_slugs(list(pols))
    for label, r in results.items():
        r["gif"] = f"gait_{slugs[label]}.gif" if gif else None
    summary = {
        "task": task,
        "episodes": episodes,
        "seed": seed,
        "seeds": [seed, seed + episodes - 1],
        "episode_seconds": seconds,
        "metrics_note": (
            "spread = std over snakes. Drift: |smoothed heading - target| / path length when the path reaches 1 m "
            "(or at the end). Lateral deviation: |offset| when the CoM has advanced 1 m along the target line "
            "(or at that time). Speed: path length / time up to then. Switches: valve toggles per second."
        ),
        "baselines": {
            "open_loop_frequency_hz": baselines["open_loop"]["frequency_hz"],
            "heading_controller": baselines["heading_controller"],
        },
        "policies": results,
        "targets": check_targets(results, task),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
    write_tables(out, summary, per_snake)
    if plots:
        plot_all(out, eps, labels)
    if gif:
        for label, pol in pols.items():
            write_gif(out / f"gait_{slugs[label]}.gif", pol, env_kws[label], task, seeds[0], gif_seconds)
    rd = Path(run_dir) if run_dir else None
    if rd is None:
        for pol in pols.values():
            if isinstance(pol, SB3Policy):
                rd = pol.path.parent
                break
    curve = copy_learning_curve(rd, out) if rd is not None else None
    write_report(out, summary, pols, gif, plots, curve is not None)
    return summary


def write_report(out: Path, summary: dict[str, Any], pols: dict[str, Any], gif: bool, plots: bool, curve: bool) -> Path:
    """``report.md``: the table, the targets, how each policy came about, the plots."""
    table = (out / "summary.md").read_text().splitlines()
    lines = [
        f"# Gait policies on held-out randomised snakes ({summary['task']})",
        "",
        f"Written by `python -m training.evaluate` on {time.strftime('%Y-%m-%d %H:%M:%S')}.",
        "",
        *table[2:],
        "",
        "## The policies",
        "",
    ]
    bl = summary["baselines"]
    for label, r in summary["policies"].items():
        if label == "open-loop":
            lines.append(
                f"- **{r['name']}**: the paper's square-wave valve gait at {bl['open_loop_frequency_hz']:.3g} Hz, the "
                "fastest frequency at 3.75 psi on the nominal snake (`training/baselines.json`)."
            )
        elif label == "heading-controller":
            hc = bl["heading_controller"]
            lines.append(
                f"- **{r['name']}**: the same gait with a duty shift b = kp e + kd de/dt (clipped to "
                f"+-{hc['bias_max']}) on the heading error towards the line-of-sight heading "
                f"(kp = {hc['kp']}, kd = {hc['kd']}, LOS distance {hc['los_delta']} m, filter {hc['filter_tau']} s),"
                " tuned on the tuning seeds 9000+."
            )
        else:
            run = r.get("run") or {}
            frac = run.get("env_time_fraction")
            lines.append(
                f"- **{r['name']}** (`{label}`): PPO, config `{run.get('config_path')}`, "
                f"{run.get('env_steps')} environment steps in {float(run.get('wall_time_s') or 0):.0f} s "
                f"(environment step {100 * float(frac or 0):.1f} % of the training wall time)."
            )
    lines.append("")
    if plots:
        lines += [
            "## Trajectories",
            "",
            "![](trajectories.png)",
            "",
            "## Heading against time (the paper's Fig. 16)",
            "",
            "![](heading.png)",
            "",
            "## Segment curvatures (Figs. 10-12)",
            "",
            "![](curvatures.png)",
            "",
        ]
    if gif:
        lines += ["## The gaits (held-out snake 0, twice real time)", ""]
        lines += [f"- {r['name']}: ![]({r['gif']})" for r in summary["policies"].values() if r.get("gif")]
        lines.append("")
    if curve:
        lines += ["## Learning curve", "", "![](learning_curve.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _json_default(x: Any) -> Any:
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


def check_targets(results: dict[str, Any], task: str) -> dict[str, Any]:
    """The issue's targets for each trained policy, when both baselines ran."""
    if task != "straight" or not all(b in results for b in BASELINE_NAMES):
        return {}
    ol, hc = results["open-loop"], results["heading-controller"]
    out = {}
    for label, r in results.items():
        if label in BASELINE_NAMES:
            continue
        d, v = r["heading_drift_deg_per_m"]["mean"], r["speed_mm_s"]["mean"]
        out[label] = {
            "drift_at_most_3_deg_per_m": bool(d <= 3.0),
            "at_least_as_fast_as_open_loop": bool(v >= ol["speed_mm_s"]["mean"]),
            "faster_than_heading_controller": bool(v > hc["speed_mm_s"]["mean"]),
            "drift_at_most_heading_controller": bool(d <= hc["heading_drift_deg_per_m"]["mean"]),
            "drift_deg_per_m": d,
            "speed_mm_s": v,
            "open_loop_speed_mm_s": ol["speed_mm_s"]["mean"],
            "heading_controller_speed_mm_s": hc["speed_mm_s"]["mean"],
            "heading_controller_drift_deg_per_m": hc["heading_drift_deg_per_m"]["mean"],
        }
    return out


def write_tables(out: Path, summary: dict[str, Any], per_snake: list[dict[str, Any]]) -> None:
    task = summary["task"]
    cols = list(TABLE)
    header = ["policy"] + [h for _, h, _, _ in cols[:1]] + ["drift median (deg/m)"]
    header += [h for _, h, _, _ in cols[1:]] + ["travelled 1 m"]
    if task == "goal":
        header += ["success rate", "time to goal (s)"]
    lines = [
        f"# Evaluation: {task}, {summary['episodes']} held-out randomised snakes "
        f"(seeds {summary['seeds'][0]}-{summary['seeds'][1]}), {summary['episode_seconds']:.0f} s episodes",
        "",
        "Mean +- standard deviation over the snakes.",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    csv_rows = []
    for label, r in summary["policies"].items():
        cells = [r["name"]]
        row: dict[str, Any] = {"policy": label, "name": r["name"]}
        for key, _, scale, fmt in cols:
            m, s = r[key]["mean"] * scale, r[key]["std"] * scale
            cells.append(f"{fmt.format(m)} +- {fmt.format(s)}")
            row[f"{key}_mean"], row[f"{key}_std"] = r[key]["mean"], r[key]["std"]
            if key == "heading_drift_deg_per_m":
                cells.append(fmt.format(r[key]["median"]))
                row[f"{key}_median"] = r[key]["median"]
        cells.append(f"{100 * r['travelled_1m_fraction']:.0f} %")
        row["travelled_1m_fraction"] = r["travelled_1m_fraction"]
        if task == "goal":
            cells.append(f"{100 * r['success_rate']['mean']:.0f} %")
            cells.append(f"{r['time_to_goal_s']['mean']:.1f}")
            row["success_rate"] = r["success_rate"]["mean"]
            row["time_to_goal_s_mean"] = r["time_to_goal_s"]["mean"]
        lines.append("| " + " | ".join(cells) + " |")
        csv_rows.append(row)
    if summary.get("targets"):
        lines += ["", "## Targets of issue 5", ""]
        for label, t in summary["targets"].items():
            lines += [
                f"- {summary['policies'][label]['name']}: drift {t['drift_deg_per_m']:.2f} deg/m "
                f"(<= 3: {'yes' if t['drift_at_most_3_deg_per_m'] else 'no'}); "
                f"speed {t['speed_mm_s']:.1f} mm/s vs open loop {t['open_loop_speed_mm_s']:.1f} "
                f"({'yes' if t['at_least_as_fast_as_open_loop'] else 'no'}) and heading controller "
                f"{t['heading_controller_speed_mm_s']:.1f} ({'yes' if t['faster_than_heading_controller'] else 'no'}); "
                f"drift <= heading controller's {t['heading_controller_drift_deg_per_m']:.2f}: "
                f"{'yes' if t['drift_at_most_heading_controller'] else 'no'}"
            ]
    lines += ["", summary["metrics_note"], ""]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(csv_rows[0]))
        w.writeheader()
        w.writerows(csv_rows)
    with open(out / "per_snake.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(per_snake[0]))
        w.writeheader()
        w.writerows(per_snake)


# ---------------------------------------------------------------------------------------------
# plots


def plot_all(out: Path, eps: dict[str, Any], labels: dict[str, str]) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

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
        sm = _smooth(err, max(1, int(round(SMOOTH_SECONDS / ep.control_period))))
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


def write_gif(path: Path, policy: Any, env_kwargs: dict[str, Any], task: str, seed: int, seconds: float) -> Path:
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
        fps=2.0 / dt,  # twice real time
        max_steps=int(round(seconds / dt)),
        width=200,
        height=200,
        **kw,
    )


def copy_learning_curve(run_dir: Path, out: Path) -> Path | None:
    from .train import plot_learning_curve  # noqa: PLC0415

    target = out / "learning_curve.png"
    if (run_dir / "monitor.csv").exists() or (run_dir / "validation.csv").exists():
        return plot_learning_curve(run_dir, target)
    if (run_dir / "learning_curve.png").exists():
        shutil.copyfile(run_dir / "learning_curve.png", target)
        return target
    return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "--policy",
        action="append",
        default=None,
        help="PATH.zip (or its directory), open-loop or heading-controller; repeatable "
        "(default: the committed policy and both baselines)",
    )
    p.add_argument("--task", default="straight", choices=list(ENV_IDS))
    p.add_argument("--episodes", type=int, default=50, help="number of held-out snakes")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED, help="snake i uses the stream seed + i (>= 10000)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--episode-seconds", type=float, default=None, help="default: 120 (straight, goal), 60 (speed)")
    p.add_argument("--run-dir", type=Path, default=None, help="a training run directory for the learning curve")
    p.add_argument("--no-gif", action="store_true")
    p.add_argument("--no-plots", action="store_true")
    p.add_argument("--gif-seconds", type=float, default=12.0)
    p.add_argument("--num-threads", type=int, default=None)
    p.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a dotted scene key for every policy's environment (repeatable); default physics_dt=0.005",
    )
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    policies = args.policy or [str(COMMITTED_POLICY), "open-loop", "heading-controller"]
    try:
        overrides = dict(parse_override(o) for o in args.override)
        evaluate(
            policies,
            task=args.task,
            episodes=args.episodes,
            seed=args.seed,
            out=args.out,
            episode_seconds=args.episode_seconds,
            gif=not args.no_gif,
            gif_seconds=args.gif_seconds,
            plots=not args.no_plots,
            run_dir=args.run_dir,
            num_threads=args.num_threads,
            scene_overrides=overrides or None,
        )
    except (ValueError, FileNotFoundError) as e:
        p.error(str(e))
    print(f"wrote {args.out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
