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
all below, see ``training/seeds.py``), the same snakes for every policy (checked).

Writes into ``--out``: ``summary.json`` (per policy: mean, std, median, min, max
of ``heading_drift_deg_per_m``, ``lateral_deviation_m``, ``speed_mm_s``,
``speed_bl_s``, ``valve_switches_per_s`` and more, ``success_rate`` and
``time_to_goal_s`` for ``goal``; and the targets of the trained policies, checked),
``summary.md`` and ``summary.csv`` (the table), ``per_snake.csv``, and the plots
``trajectories.png`` (all policies overlaid), ``heading.png`` (heading against
time, as the paper's Fig. 16), ``curvatures.png`` (segment curvatures against
time, as Figs. 10-12), ``gait_<policy>.gif`` (one held-out snake) and
``learning_curve.png`` (from ``--run-dir``, or the trained policy's directory).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from pathlib import Path
from typing import Any

from softsnake.cli_args import guarded, output_folder, parser
from softsnake.envs.base import make_batch

from .baselines import BASELINE_NAMES, load_baselines, make_baseline
from .config import ENV_IDS
from .episodes import eval_env_kwargs, run_episodes
from .metrics import episode_metrics, summarise
from .plots import copy_learning_curve, plot_all, write_gif
from .report import check_targets, json_default, write_report, write_tables
from .sb3_policy import COMMITTED_POLICY, SB3Policy
from .seeds import DEFAULT_EVAL_SEED, check_held_out

#: Physics step of evaluations, s: ten times finer than the environments' default
#: 50 ms (training runs fast; results are measured on the accurate simulator).
EVAL_PHYSICS_DT = 0.005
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


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of a command line into a dotted scene key and a value (JSON
    if it parses: numbers, booleans, lists; a string otherwise)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"--override must be KEY=VALUE (a dotted scene key), got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    return key.strip(), parsed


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
    show_progress: bool = False,
) -> dict[str, Any]:
    """Runs every policy on the same held-out snakes and writes the outputs;
    returns the summary. ``scene_overrides`` (dotted scene keys) apply to every
    policy's environment after its own keywords; ``physics_dt`` is
    ``EVAL_PHYSICS_DT`` (5 ms) unless they set it. ``show_progress``: a
    progress bar per policy, on stderr."""
    check_held_out(seed, episodes)
    scene_overrides = {"physics_dt": EVAL_PHYSICS_DT, **(scene_overrides or {})}
    if task not in ENV_IDS:
        raise ValueError(f"task must be one of {list(ENV_IDS)}, got {task!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seconds = float(episode_seconds or DEFAULT_SECONDS[task])
    seeds = list(range(seed, seed + episodes))
    baselines = load_baselines()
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
        ep = run_episodes(pol, seeds, kw, seconds, num_threads=num_threads, show_progress=show_progress)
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
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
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


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    p = parser("training.evaluate", __doc__)
    p.add_argument(
        "--policy",
        action="append",
        default=None,
        help="PATH.zip (or its directory), open-loop or heading-controller; repeatable "
        "(default: the committed policy and both baselines)",
    )
    p.add_argument("--task", default="straight", choices=list(ENV_IDS), help="the task of the held-out snakes")
    p.add_argument("--episodes", type=int, default=50, help="number of held-out snakes")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED, help="snake i uses the stream seed + i (>= 10000)")
    p.add_argument("--out", type=output_folder, required=True, help="output folder")
    p.add_argument(
        "--episode-seconds", type=float, default=None, help="episode length, s (default: 120; 60 for speed)"
    )
    curve = "a training run folder for the learning curve (default: the first trained policy's folder)"
    p.add_argument("--run-dir", type=Path, default=None, help=curve)
    p.add_argument("--no-gif", action="store_true", help="no GIFs of the gaits")
    p.add_argument("--no-plots", action="store_true", help="no trajectory, heading and curvature plots")
    p.add_argument("--gif-seconds", type=float, default=12.0, help="simulated seconds in each GIF")
    p.add_argument("--num-threads", type=int, default=None, help="the core's threads (default: all cores)")
    p.add_argument(
        "--override",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a dotted scene key for every policy's environment (repeatable; default: physics_dt=0.005)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


@guarded("training.evaluate")
def main(argv: list[str] | None = None) -> int:
    p = build_parser()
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
            show_progress=not args.no_progress,
        )
    except (ValueError, FileNotFoundError) as e:
        p.error(" ".join(str(e).split()))
    print(f"wrote {args.out / 'summary.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
