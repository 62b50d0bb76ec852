"""Many PPO runs at once on Ray Tune: seeds x a small hyperparameter search of the
training in ``train.py`` (each trial calls :func:`training.train.train`).

    python -m training.tune --config training/configs/straight_short.yaml --seeds 3 \\
        --lr 1e-4 3e-4 1e-3 --n-steps 125 250 --ent-coef 0 0.01 --net 32 64 --samples 4 --out runs/tune
    RAY_ADDRESS=ray://head:10001 python -m training.tune ... --storage s3://bucket/tune --out runs/tune

The search space: ``learning_rate`` (a number or ``lin_<x>``), ``n_steps``,
``ent_coef`` and the network width ``net`` (two hidden layers of that many units
for the policy and the value function). ``--samples 0`` runs the full grid of the
values given; ``--samples M`` draws M configurations at random from them. Every
configuration runs with each of ``--seeds`` seeds (seed k trains on the snake
streams k n_envs ... (k + 1) n_envs - 1, so no two seeds share a snake), which
gives the spread over seeds.

Each trial is one SB3 PPO on one ``SoftSnakeVecEnv`` that steps its snakes on the
``--cpus-per-trial`` threads Ray gives it (one torch thread: a second one makes
the small MLP several times slower here). It reports every validation of
``train.py`` (drift, lateral deviation and speed on the validation snakes, and
their ``score``, lower is better) to Tune, and at the end the best validation
``best_score`` with a checkpoint of the model that scored it (``model.zip``,
``vecnormalize.pkl``, ``run.json``).

Writes into ``--out``: ``trials.csv`` (one row per trial), ``configs.csv`` and
``results.md`` (per configuration: mean, standard deviation, min and max over the
seeds, best first), ``learning_curves.png``, ``seeds.png``, ``tune.json`` and
``best/`` (the best trial's checkpoint, which ``python -m training.evaluate
--policy OUT/best/model.zip`` loads). Ray's own results (per-trial
``result.json``, checkpoints) are under ``--storage`` (default
``OUT/ray_results``; a cluster needs storage every node can reach: a shared
file system or ``s3://``/``gs://``).
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from softsnake.cli_args import existing_file, guarded, keywords_from, output_folder, parser
from softsnake.extras import pyplot

from .config import TASK_OF_ID, TRAINING_DIR, TrainConfig, load_config, yaml

#: The search space's keys and their defaults (the values of straight.yaml).
SPACE_KEYS = ("learning_rate", "n_steps", "ent_coef", "net")
#: Per-trial metrics of the tables, from the last report of a trial.
TRIAL_METRICS = ("best_score", "best_drift_deg_per_m", "best_lateral_m", "best_speed_mm_s", "final_score")


def runtime_env() -> dict[str, Any]:
    """The Ray runtime environment the trials need: this package shipped to the
    workers (a cluster's nodes have softsnake installed, not this repository).
    A program that connects to Ray itself before :func:`run_tune` passes it to
    ``ray.init`` (or ``softsnake.ray_util.init``)."""
    return {"py_modules": [str(TRAINING_DIR)], "excludes": ["policies", "__pycache__"]}


def _lr(text: str) -> float | str:
    return text if str(text).startswith("lin_") else float(text)


def trial_overrides(config: dict[str, Any], hp: dict[str, Any]) -> dict[str, Any]:
    """The ``train.train`` overrides of a Tune config over the base config ``hp``.
    ``batch_size`` keeps the base config's number of minibatches per rollout."""
    n_envs = int(hp.get("n_envs", TrainConfig.n_envs))
    minibatches = max(1, round(int(hp.get("n_steps", 2048)) * n_envs / int(hp.get("batch_size", 64))))
    over: dict[str, Any] = {"seed": int(config["seed"])}
    if "learning_rate" in config:
        over["learning_rate"] = config["learning_rate"]
    if "ent_coef" in config:
        over["ent_coef"] = float(config["ent_coef"])
    n_steps = int(config.get("n_steps", hp.get("n_steps", 2048)))
    over["n_steps"] = n_steps
    over["batch_size"] = max(1, n_steps * n_envs // minibatches)
    if "net" in config:
        h = int(config["net"])
        over["policy_kwargs"] = {"net_arch": {"pi": [h, h], "vf": [h, h]}, "activation_fn": "tanh"}
    return over


def validation_schedule(timesteps: int, rollout: int, validations: int) -> tuple[int, int]:
    """``(eval_freq, timesteps)``: ``validations`` evenly spaced validations, the
    last one at the final rollout (``timesteps`` rounded up to whole intervals
    of ``rollout`` = n_steps x n_envs steps)."""
    if validations < 1:
        raise ValueError(f"validations must be >= 1, got {validations}")
    rollouts = max(1, math.ceil(timesteps / rollout))
    per = math.ceil(rollouts / validations)
    return per * rollout, per * validations * rollout


def trainable(config: dict[str, Any], config_yaml: str, timesteps: int, validations: int) -> None:
    """One Tune trial: ``train.train`` of the base config ``config_yaml`` with the
    trial's overrides (``config``: the seed and the search keys), on the CPUs Ray
    assigned to it; reports each validation and, at the end, the best one with
    its checkpoint."""
    from ray import tune  # noqa: PLC0415

    from softsnake.ray_util import assigned_cpus  # noqa: PLC0415

    from . import train as train_mod  # noqa: PLC0415

    trial_dir = Path(tune.get_context().get_trial_dir())
    out = trial_dir / "run"
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / "config.yaml"
    cfg_path.write_text(config_yaml)
    _, hp = load_config(cfg_path)
    over = trial_overrides(config, hp)
    cpus = assigned_cpus()
    over["env_threads"] = cpus
    # the caller (torch's one thread between steps) and cpus - 1 spinning helpers:
    # as many busy threads as the trial's CPUs
    over["env_spin_wait"] = cpus > 1
    over["torch_threads"] = 1
    n_envs = int(hp.get("n_envs", TrainConfig.n_envs))
    over["eval_freq"], steps = validation_schedule(int(timesteps), over["n_steps"] * n_envs, int(validations))
    over["checkpoint_freq"] = 0
    best: dict[str, Any] = {}

    def on_validation(row: dict[str, Any]) -> None:
        if not best or row["score"] < best["score"]:
            best.clear()
            best.update(row)
        tune.report({**row, "best_score": best["score"], "cpus": cpus})

    run = train_mod.train(
        cfg_path, out, timesteps=steps, overrides=over, on_validation=on_validation, progress_bar=False
    )
    if not best:
        raise RuntimeError("the trial ran no validation; raise timesteps or validations")
    ck = Path(tempfile.mkdtemp(prefix="ckpt_", dir=trial_dir))
    shutil.copy(out / "best_model.zip", ck / "model.zip")
    if (out / "best_vecnormalize.pkl").exists():
        shutil.copy(out / "best_vecnormalize.pkl", ck / "vecnormalize.pkl")
    shutil.copy(out / "run.json", ck / "run.json")
    final = run["validation"][-1]
    tune.report(
        {
            "timesteps": run["env_steps"],
            "score": final["score"],
            "best_score": best["score"],
            "best_timesteps": best["timesteps"],
            "best_drift_deg_per_m": best["drift_deg_per_m"],
            "best_lateral_m": best["lateral_m"],
            "best_speed_mm_s": best["speed_mm_s"],
            "final_score": final["score"],
            "wall_time_s": run["wall_time_s"],
            "steps_per_s": run["steps_per_s"],
            "env_time_fraction": run["env_time_fraction"],
            "cpus": cpus,
            "done_training": True,
        },
        checkpoint=tune.Checkpoint.from_directory(str(ck)),
    )


def param_space(seeds: list[int], space: dict[str, list[Any]], samples: int) -> tuple[dict[str, Any], int]:
    """Tune's ``param_space`` and ``num_samples``: a grid over the seeds, and over
    the space too (``samples == 0``) or ``samples`` random picks from it (held
    constant over the seeds)."""
    from ray import tune  # noqa: PLC0415

    for k, vals in space.items():
        if k not in SPACE_KEYS:
            raise ValueError(f"unknown search key {k!r}; allowed: {SPACE_KEYS}")
        if not vals:
            raise ValueError(f"search key {k!r} has no values")
    if samples < 0:
        raise ValueError(f"samples must be >= 0, got {samples}")
    ps: dict[str, Any] = {"seed": tune.grid_search(list(seeds))}
    for k, vals in space.items():
        ps[k] = tune.grid_search(list(vals)) if samples == 0 else tune.choice(list(vals))
    return ps, max(1, samples)


def run_tune(
    config: str | Path,
    out: str | Path,
    seeds: int = 2,
    space: dict[str, list[Any]] | None = None,
    samples: int = 0,
    timesteps: int | None = None,
    validations: int = 4,
    cpus_per_trial: int = 1,
    n_envs: int | None = None,
    storage: str | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    random_seed: int = 0,
    verbose: int = 1,
) -> dict[str, Any]:
    """Runs the search on Ray (the cluster at ``address``/``RAY_ADDRESS`` or a
    local instance), writes the tables, plots and ``best/``, returns ``tune.json``."""
    from ray import tune  # noqa: PLC0415
    from ray.tune.search.basic_variant import BasicVariantGenerator  # noqa: PLC0415

    from softsnake import ray_util  # noqa: PLC0415

    t0 = time.perf_counter()
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    env_id, hp = load_config(config)
    if TASK_OF_ID[env_id] != "straight":
        print(f"note: {env_id} is not the straight task; the score is metrics.validation_score's for it")
    if not isinstance(cpus_per_trial, int) or cpus_per_trial < 1:
        raise ValueError(f"cpus_per_trial must be a positive integer, got {cpus_per_trial!r}")
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")
    if n_envs is not None:
        hp["n_envs"] = int(n_envs)
    text = yaml.safe_dump({env_id: hp}, sort_keys=False)
    n = int(hp.get("n_envs", TrainConfig.n_envs))
    seed_list = [k * n for k in range(seeds)]
    total = int(float(timesteps if timesteps is not None else hp.get("n_timesteps", TrainConfig.n_timesteps)))
    ps, num_samples = param_space(seed_list, dict(space or {}), samples)
    where = ray_util.init(address, num_cpus=num_cpus, runtime_env=runtime_env())
    tuner = tune.Tuner(
        tune.with_resources(
            tune.with_parameters(trainable, config_yaml=text, timesteps=total, validations=int(validations)),
            {"cpu": cpus_per_trial},
        ),
        param_space=ps,
        tune_config=tune.TuneConfig(
            metric="best_score",
            mode="min",
            num_samples=num_samples,
            search_alg=BasicVariantGenerator(constant_grid_search=True, random_state=random_seed),
        ),
        run_config=tune.RunConfig(
            name="tune",
            storage_path=storage or str(out / "ray_results"),
            verbose=verbose,
        ),
    )
    grid = tuner.fit()
    if grid.num_errors:
        raise RuntimeError(f"{grid.num_errors} trial(s) failed: {[str(e)[:400] for e in grid.errors]}")
    trials, curves = collect(grid)
    best = grid.get_best_result(metric="best_score", mode="min", scope="last")
    best_dir = out / "best"
    if best_dir.exists():
        shutil.rmtree(best_dir)
    best.checkpoint.to_directory(str(best_dir))
    configs = summarise_configs(trials)
    write_tables(out, trials, configs)
    plot_results(out, curves, trials, configs)
    summary = {
        "config": str(config),
        "env_id": env_id,
        "timesteps": total,
        "seeds": seed_list,
        "space": {k: list(v) for k, v in (space or {}).items()},
        "samples": samples,
        "trials": len(trials),
        "cpus_per_trial": cpus_per_trial,
        "ray": where,
        "wall_s": time.perf_counter() - t0,
        "best_config": configs[0]["config"],
        "best_trial": {k: v for k, v in trials[[t["trial"] for t in trials].index(Path(best.path).name)].items()},
        "best_dir": str(best_dir),
        "storage": storage or str(out / "ray_results"),
    }
    (out / "tune.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    return summary


def collect(grid: Any) -> tuple[list[dict[str, Any]], list[tuple]]:
    """Per trial of a Tune ``ResultGrid``: its config and final metrics, and its
    validation curve ``(config, timesteps, drift, speed)``."""
    trials, curves = [], []
    for r in grid:
        cfg = {k: r.config[k] for k in ("seed",) + SPACE_KEYS if k in r.config}
        trials.append({**cfg, **{k: r.metrics[k] for k in TRIAL_METRICS}, "trial": Path(r.path).name})
        df = r.metrics_dataframe
        df = df[df["done_training"] != True] if "done_training" in df else df  # noqa: E712
        curves.append((cfg, df["timesteps"].to_numpy(), df["drift_deg_per_m"].to_numpy(), df["speed_mm_s"].to_numpy()))
    return trials, curves


def _config_key(t: dict[str, Any]) -> tuple:
    return tuple((k, t[k]) for k in SPACE_KEYS if k in t)


def summarise_configs(trials: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per configuration (trials that differ only in the seed): mean, sd, min and
    max of each trial metric over the seeds; sorted by mean ``best_score``."""
    rows = []
    for key, group in itertools.groupby(sorted(trials, key=lambda t: str(_config_key(t))), key=_config_key):
        group = list(group)
        row: dict[str, Any] = {"config": dict(key), "seeds": [t["seed"] for t in group], "n": len(group)}
        for m in TRIAL_METRICS:
            v = np.array([float(t[m]) for t in group])
            row[m] = {
                "mean": float(v.mean()),
                "sd": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
                "min": float(v.min()),
                "max": float(v.max()),
            }
        rows.append(row)
    rows.sort(key=lambda r: r["best_score"]["mean"])
    return rows


def _cfg_label(cfg: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in cfg.items()) or "base config"


def write_tables(out: Path, trials: list[dict[str, Any]], configs: list[dict[str, Any]]) -> None:
    with open(out / "trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(trials[0]))
        w.writeheader()
        w.writerows(sorted(trials, key=lambda t: t["best_score"]))
    with open(out / "configs.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["config", "n_seeds"] + [f"{m}_{s}" for m in TRIAL_METRICS for s in ("mean", "sd", "min", "max")])
        for c in configs:
            w.writerow(
                [_cfg_label(c["config"]), c["n"]]
                + [c[m][s] for m in TRIAL_METRICS for s in ("mean", "sd", "min", "max")]
            )
    lines = [
        "# PPO search: configurations over seeds",
        "",
        "Score on the validation snakes (lower is better: drift deg/m + 20 x lateral m - speed mm/s / 10),",
        "best validation of each trial; mean +- sd [min, max] over the seeds.",
        "",
        "| rank | config | seeds | best score | drift (deg/m) | lateral (mm) | speed (mm/s) | final score |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def ms(c: dict[str, Any], m: str, scale: float = 1.0, fmt: str = "{:.2f}") -> str:
        d = c[m]
        return (
            f"{fmt.format(d['mean'] * scale)} +- {fmt.format(d['sd'] * scale)} "
            f"[{fmt.format(d['min'] * scale)}, {fmt.format(d['max'] * scale)}]"
        )

    for i, c in enumerate(configs):
        lines.append(
            f"| {i + 1} | {_cfg_label(c['config'])} | {c['n']} | {ms(c, 'best_score')} | "
            f"{ms(c, 'best_drift_deg_per_m')} | {ms(c, 'best_lateral_m', 1e3, '{:.0f}')} | "
            f"{ms(c, 'best_speed_mm_s', 1.0, '{:.1f}')} | {ms(c, 'final_score')} |"
        )
    lines += ["", "![](learning_curves.png)", "", "![](seeds.png)", ""]
    (out / "results.md").write_text("\n".join(lines))


def plot_results(out: Path, curves: list, trials: list[dict[str, Any]], configs: list[dict[str, Any]]) -> None:
    plt = pyplot("the search's figures")

    labels = [_cfg_label(c["config"]) for c in configs]
    colour = {lab: f"C{i % 10}" for i, lab in enumerate(labels)}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    seen = set()
    for cfg, ts, drift, speed in curves:
        lab = _cfg_label({k: v for k, v in cfg.items() if k != "seed"})
        kw = {"color": colour[lab], "alpha": 0.8, "ms": 3}
        axes[0].plot(ts, drift, "o-", label=None if lab in seen else lab, **kw)
        axes[1].plot(ts, speed, "o-", **kw)
        seen.add(lab)
    axes[0].set_yscale("log")
    axes[0].set_ylabel("heading drift (deg/m)")
    axes[1].set_ylabel("speed (mm/s)")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"validation snakes, {len(curves)} trials (one line per seed)")
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=90)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 0.5 * len(configs) + 1.5))
    for i, c in enumerate(configs):
        lab = _cfg_label(c["config"])
        vals = [t["best_score"] for t in trials if _config_key(t) == tuple(c["config"].items())]
        ax.plot(vals, [i] * len(vals), "o", color=colour[lab])
        ax.errorbar(c["best_score"]["mean"], i, xerr=c["best_score"]["sd"], fmt="|", color="k", capsize=4)
    ax.set_yticks(range(len(configs)), labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("best validation score per seed (dots), mean +- sd (bar)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "seeds.png", dpi=90)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    p = parser("training.tune", __doc__)
    p.add_argument(
        "--config",
        type=existing_file,
        default=TRAINING_DIR / "configs" / "straight_short.yaml",
        help="the base config (zoo-style YAML) of every trial",
    )
    p.add_argument("--out", type=output_folder, required=True, help="output folder")
    p.add_argument("--seeds", type=int, default=2, help="seeds per configuration")
    p.add_argument(
        "--lr", nargs="+", type=_lr, default=None, help="learning rates, numbers or lin_<x> (default: the config's)"
    )
    p.add_argument("--n-steps", nargs="+", type=int, default=None, help="PPO n_steps values (default: the config's)")
    p.add_argument(
        "--ent-coef", nargs="+", type=float, default=None, help="entropy coefficients (default: the config's)"
    )
    p.add_argument(
        "--net", nargs="+", type=int, default=None, help="hidden units per layer, 2 layers (default: the config's)"
    )
    p.add_argument("--samples", type=int, default=0, help="0: the full grid; M: M random configurations")
    p.add_argument("--timesteps", type=int, default=None, help="per trial (default: the config's n_timesteps)")
    p.add_argument("--validations", type=int, default=4, help="validations per trial (reports to Tune)")
    p.add_argument("--n-envs", type=int, default=None, help="snakes per trial (default: the config's)")
    p.add_argument("--cpus-per-trial", type=int, default=1, help="CPUs (and threads) of each trial")
    p.add_argument("--address", default=None, help="Ray cluster (default: RAY_ADDRESS, else a local instance)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray instance (default: all)")
    p.add_argument(
        "--storage", default=None, help="Ray Tune storage, shared or s3:// on a cluster (default: OUT/ray_results)"
    )
    return p


@guarded("training.tune")
def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    space = {
        k: v
        for k, v in (
            ("learning_rate", args.lr),
            ("n_steps", args.n_steps),
            ("ent_coef", args.ent_coef),
            ("net", args.net),
        )
        if v
    }
    s = run_tune(
        args.config,
        args.out,
        space=space,
        **keywords_from(
            args,
            "seeds", "samples", "timesteps", "validations", "cpus_per_trial", "n_envs", "storage", "address",
            "num_cpus",
        ),
    )
    print((args.out / "results.md").read_text())
    print(f"{s['trials']} trials in {s['wall_s']:.0f} s; best config {s['best_config']}; best trial in {s['best_dir']}")
    print(f"evaluate it: python -m training.evaluate --policy {s['best_dir']}/model.zip --task straight --out DIR")
    from ray import shutdown  # noqa: PLC0415

    shutdown()
    return 0


if __name__ == "__main__":
    # run the importable module's main, so that Ray pickles this module's functions
    # by reference (workers import training.tune) rather than as parts of __main__
    from training.tune import main as _main

    raise SystemExit(_main())
