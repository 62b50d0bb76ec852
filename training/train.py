"""PPO (Stable-Baselines3) on the native ``SoftSnakeVecEnv``, configured by a YAML
file in the style of rl-baselines3-zoo.

    python -m training.train --config training/configs/straight.yaml --out runs/straight
    python -m training.train --config training/configs/straight.yaml --out runs/straight --resume

Writes into ``--out``:

- ``model.zip`` and ``vecnormalize.pkl`` (the ``VecNormalize`` statistics, saved
  beside the model; ``evaluate.py`` loads both);
- ``run.json``: the config, the seeds (PPO's and the snakes' streams), the
  package versions, wall time, environment steps and the fraction of the wall
  time spent inside the environment's step (measured around every
  ``step_wait``/``reset`` of the VecEnv, and inside the Rust core's step alone);
- ``checkpoints/`` (model and VecNormalize every ``checkpoint_freq`` steps;
  ``--resume`` continues from the newest one), ``monitor.csv`` (VecMonitor),
  ``validation.csv`` (drift and speed on validation snakes during training),
  ``tb/`` (TensorBoard), ``learning_curve.png``.

Config (one top-level key, the environment id, as in rl-baselines3-zoo): the PPO
keywords (``n_steps``, ``batch_size``, ``n_epochs``, ``gamma``, ``gae_lambda``,
``learning_rate`` (a number or ``lin_<x>``), ``ent_coef``, ``vf_coef``,
``clip_range``, ``max_grad_norm``, ``target_kl``), ``policy``, ``policy_kwargs``
(a dict or the zoo's ``"dict(...)"`` string), ``n_timesteps``, ``n_envs``,
``normalize`` (bool or dict of VecNormalize keywords), ``env_kwargs`` (scene
keywords of ``SoftSnakeVecEnv``: reward weights, ``episode_seconds``,
``overrides`` ...), and softsnake's own: ``seed``, ``checkpoint_freq``,
``eval_freq`` and ``eval_episodes`` (validation), ``eval_seconds``,
``torch_threads``, ``env_threads``, ``env_spin_wait`` (the core's helper
threads spin between steps instead of sleeping; see ``SoftSnakeVecEnv``).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import yaml

from .common import (
    ENV_IDS,
    HELD_OUT_MIN,
    TRAIN_SEEDS,
    VALIDATION_SEEDS,
    check_training_seeds,
    episode_metrics,
    eval_env_kwargs,
    run_episodes,
    summarise,
)

PPO_KEYS = (
    "n_steps",
    "batch_size",
    "n_epochs",
    "gamma",
    "gae_lambda",
    "learning_rate",
    "ent_coef",
    "vf_coef",
    "clip_range",
    "max_grad_norm",
    "target_kl",
)
OWN_KEYS = (
    "policy",
    "policy_kwargs",
    "n_timesteps",
    "n_envs",
    "normalize",
    "env_kwargs",
    "seed",
    "checkpoint_freq",
    "eval_freq",
    "eval_episodes",
    "eval_seconds",
    "torch_threads",
    "env_threads",
    "env_spin_wait",
)
TASK_OF_ID = {v: k for k, v in ENV_IDS.items()}


# ---------------------------------------------------------------------------------------------
# config


def load_config(path: str | Path) -> tuple[str, dict[str, Any]]:
    """``(env_id, hyperparameters)`` of a zoo-style YAML file."""
    data = yaml.safe_load(Path(path).read_text())
    if not isinstance(data, dict) or len(data) != 1:
        raise ValueError(f"{path}: a config has exactly one top-level key, the environment id ({list(TASK_OF_ID)})")
    env_id, hp = next(iter(data.items()))
    if env_id not in TASK_OF_ID:
        raise ValueError(f"{path}: unknown environment id {env_id!r}; known: {list(TASK_OF_ID)}")
    unknown = sorted(k for k in hp if k not in PPO_KEYS + OWN_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown config keys {unknown}")
    return env_id, dict(hp)


def _linear(x0: float):
    def schedule(progress_remaining: float) -> float:
        return progress_remaining * x0

    return schedule


def ppo_kwargs(hp: dict[str, Any]) -> dict[str, Any]:
    import torch.nn as nn  # noqa: PLC0415

    kw = {k: hp[k] for k in PPO_KEYS if k in hp}
    for k in ("learning_rate", "clip_range"):
        v = kw.get(k)
        if isinstance(v, str):
            m = re.fullmatch(r"lin_([0-9.eE+-]+)", v)
            if not m:
                raise ValueError(f"{k} must be a number or 'lin_<number>', got {v!r}")
            kw[k] = _linear(float(m.group(1)))
    pk = hp.get("policy_kwargs")
    if isinstance(pk, str):
        pk = eval(pk, {"__builtins__": {}}, {"dict": dict, "nn": nn})  # the zoo's convention
    elif isinstance(pk, dict):
        pk = dict(pk)
        act = pk.get("activation_fn")
        if isinstance(act, str):
            pk["activation_fn"] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[act.lower()]
    if pk:
        kw["policy_kwargs"] = pk
    return kw


# ---------------------------------------------------------------------------------------------
# the environment, with its step timed


def make_timed_vec_env_class():
    from softsnake.sb3 import SoftSnakeVecEnv  # noqa: PLC0415

    class TimedSoftSnakeVecEnv(SoftSnakeVecEnv):
        """``SoftSnakeVecEnv`` that adds up the time spent in its ``step_async``,
        ``step_wait`` and ``reset`` (``env_time``) and in the Rust core's step
        alone (``core_time``)."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.env_time = 0.0
            self.env_steps = 0

        @property
        def core_time(self) -> float:
            return float(self.batch.core_seconds)

        def step_async(self, actions: Any) -> None:
            t0 = time.perf_counter()
            super().step_async(actions)
            self.env_time += time.perf_counter() - t0

        def step_wait(self):  # type: ignore[override]
            t0 = time.perf_counter()
            out = super().step_wait()
            self.env_time += time.perf_counter() - t0
            self.env_steps += self.num_envs
            return out

        def reset(self):  # type: ignore[override]
            t0 = time.perf_counter()
            out = super().reset()
            self.env_time += time.perf_counter() - t0
            return out

    return TimedSoftSnakeVecEnv


def build_env(task: str, hp: dict[str, Any], env_seed: int, monitor: Path | None):
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: PLC0415

    cls = make_timed_vec_env_class()
    raw = cls(
        num_envs=int(hp.get("n_envs", 16)),
        seed=int(env_seed),
        task=task,
        num_threads=hp.get("env_threads"),
        spin_wait=bool(hp.get("env_spin_wait", False)),
        # the callback sums the terms from the batch array, not from the infos
        info_reward_terms=False,
        **dict(hp.get("env_kwargs") or {}),
    )
    venv = VecMonitor(raw, filename=str(monitor) if monitor else None, info_keywords=())
    norm = hp.get("normalize", True)
    if norm:
        nkw = dict(norm) if isinstance(norm, dict) else {}
        nkw.setdefault("gamma", hp.get("gamma", 0.99))
        venv = VecNormalize(venv, **nkw)
    return raw, venv


# ---------------------------------------------------------------------------------------------
# callbacks


class _LivePolicy:
    """The model being trained as a deterministic batch policy (observations
    normalised with the current VecNormalize statistics)."""

    name = "training policy"

    def __init__(self, model: Any, vecnorm: Any) -> None:
        self.model, self.vecnorm = model, vecnorm

    def reset(self, n: int) -> None:
        pass

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray:
        if self.vecnorm is not None:
            obs = self.vecnorm.normalize_obs(obs)
        a, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(a, np.uint8)


def make_callbacks(
    out: Path,
    task: str,
    hp: dict[str, Any],
    venv: Any,
    raw: Any,
    state: dict[str, Any],
    on_validation: Callable[[dict[str, Any]], None] | None = None,
):
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback  # noqa: PLC0415
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415

    n_envs = int(hp.get("n_envs", 16))
    cbs: list[Any] = []
    ck = int(hp.get("checkpoint_freq", 0) or 0)
    if ck > 0:
        cbs.append(
            CheckpointCallback(
                save_freq=max(1, ck // n_envs),
                save_path=str(out / "checkpoints"),
                name_prefix="ckpt",
                save_vecnormalize=True,
            )
        )

    class Extras(BaseCallback):
        """Logs the mean weighted reward terms and the environment time fraction
        to TensorBoard, and (every ``eval_freq`` steps) drift and speed on the
        validation snakes, which also pick the best model (``best_model.zip``)."""

        def __init__(self) -> None:
            super().__init__()
            self.terms: dict[str, float] = {}
            self.count = 0
            self.next_eval = 0
            self.eval_freq = int(hp.get("eval_freq", 0) or 0)
            self.print_validation = True

        def _on_training_start(self) -> None:
            self.next_eval = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq if self.eval_freq else 0
            self.t_start = time.perf_counter()
            self.env0 = raw.env_time

        def _on_step(self) -> bool:
            # the batch's terms array (what the infos hold, without a loop over them)
            sums = raw.step_reward_terms.sum(axis=0, dtype=np.float64)
            for k, v in zip(raw.reward_terms, sums.tolist()):
                self.terms[k] = self.terms.get(k, 0.0) + v
            self.count += raw.num_envs
            if self.eval_freq and self.num_timesteps >= self.next_eval:
                self.next_eval += self.eval_freq
                self.validate()
            return True

        def _on_rollout_end(self) -> None:
            if self.count:
                for k, v in self.terms.items():
                    self.logger.record(f"reward_terms/{k}", v / self.count)
            self.terms, self.count = {}, 0
            wall = time.perf_counter() - self.t_start
            if wall > 0:
                self.logger.record("time/env_fraction", (raw.env_time - self.env0) / wall)

        def validate(self) -> None:
            t0 = time.perf_counter()
            n = int(hp.get("eval_episodes", 16))
            secs = float(hp.get("eval_seconds", 40.0))
            seeds = list(range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + n))
            vn = venv if isinstance(venv, VecNormalize) else None
            kw = eval_env_kwargs(task, secs, hp.get("env_kwargs"))
            ep = run_episodes(
                _LivePolicy(self.model, vn),
                seeds,
                kw,
                secs,
                num_threads=hp.get("env_threads"),
                spin_wait=bool(hp.get("env_spin_wait", False)),
            )
            s = summarise(episode_metrics(ep), task)
            row = {
                "timesteps": self.num_timesteps,
                "drift_deg_per_m": s["heading_drift_deg_per_m"]["mean"],
                "lateral_m": s["lateral_deviation_m"]["mean"],
                "speed_mm_s": s["speed_mm_s"]["mean"],
                "switches_per_s": s["valve_switches_per_s"]["mean"],
                "return": s["return"]["mean"],
            }
            if task == "goal":
                row["success_rate"] = s["success_rate"]["mean"]
            for k, v in row.items():
                if k != "timesteps":
                    self.logger.record(f"validation/{k}", v)
            path = out / "validation.csv"
            new = not path.exists()
            with open(path, "a", newline="") as f:
                w = csv.DictWriter(f, fieldnames=list(row))
                if new:
                    w.writeheader()
                w.writerow(row)
            score = validation_score(row, task)
            row["score"] = score
            state["validation"].append(row)
            if state.get("best") is None or score < state["best"]["score"]:
                state["best"] = row
                self.model.save(out / "best_model.zip")
                if vn is not None:
                    vn.save(str(out / "best_vecnormalize.pkl"))
            state["validation_time"] += time.perf_counter() - t0
            if on_validation is not None:
                on_validation(dict(row))
            if self.print_validation:
                print(
                    f"[validation {self.num_timesteps}] drift {row['drift_deg_per_m']:.2f} deg/m, "
                    f"lateral {row['lateral_m'] * 1e3:.0f} mm, speed {row['speed_mm_s']:.1f} mm/s, "
                    f"switches {row['switches_per_s']:.1f}/s"
                    + (f", success {100 * row['success_rate']:.0f} %" if "success_rate" in row else "")
                    + f" ({time.perf_counter() - t0:.1f} s)",
                    flush=True,
                )

    cbs.append(Extras())
    return CallbackList(cbs)


def validation_score(row: dict[str, float], task: str) -> float:
    """Lower is better: for ``straight``, drift (deg/m) + 20 x lateral (m) minus
    speed / 10 (mm/s); for ``speed`` minus speed; for ``goal`` minus success."""
    if task == "speed":
        return -row["speed_mm_s"]
    if task == "goal":
        return -row.get("success_rate", 0.0) * 100 + row["drift_deg_per_m"]
    return row["drift_deg_per_m"] + 20.0 * row["lateral_m"] - 0.1 * row["speed_mm_s"]


# ---------------------------------------------------------------------------------------------
# learning curve


def plot_learning_curve(run_dir: Path, path: Path | None = None) -> Path | None:
    """Episode return (VecMonitor) and validation drift/speed against
    environment steps, from a run directory."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    run_dir = Path(run_dir)
    mon = run_dir / "monitor.csv"
    val = run_dir / "validation.csv"
    if not mon.exists() and not val.exists():
        return None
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
            axes[0].legend(fontsize=8)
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
            axes[1].legend(fontsize=8)
            axes[2].plot(ts, [float(r["speed_mm_s"]) for r in rows], "o-", color="C2")
    axes[1].set_title("heading drift (validation snakes), deg/m")
    axes[2].set_title("speed (validation snakes), mm/s")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    fig.suptitle(f"PPO learning curve: {run_dir.name}")
    fig.tight_layout()
    path = path or run_dir / "learning_curve.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------
# main


def versions() -> dict[str, str]:
    import gymnasium  # noqa: PLC0415
    import stable_baselines3  # noqa: PLC0415
    import torch  # noqa: PLC0415

    import softsnake  # noqa: PLC0415

    return {
        "python": platform.python_version(),
        "softsnake": getattr(softsnake, "__version__", "?"),
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
        "cpu_count": str(os.cpu_count()),
    }


def latest_checkpoint(out: Path) -> tuple[Path, Path | None, int] | None:
    ck = out / "checkpoints"
    best = None
    for p in ck.glob("ckpt_*_steps.zip"):
        m = re.fullmatch(r"ckpt_(\d+)_steps\.zip", p.name)
        if m and (best is None or int(m.group(1)) > best[2]):
            vn = ck / f"ckpt_vecnormalize_{m.group(1)}_steps.pkl"
            best = (p, vn if vn.exists() else None, int(m.group(1)))
    final = out / "model.zip"
    if final.exists() and (out / "run.json").exists():
        steps = json.loads((out / "run.json").read_text()).get("env_steps", 0)
        if best is None or steps >= best[2]:
            vn = out / "vecnormalize.pkl"
            best = (final, vn if vn.exists() else None, int(steps))
    return best


def train(
    config: str | Path,
    out: str | Path,
    timesteps: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    progress_bar: bool = True,
    verbose: int = 0,
    overrides: dict[str, Any] | None = None,
    on_validation: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Trains (or resumes) and returns the contents of ``run.json``.

    ``overrides`` replaces config keys (the PPO keywords and softsnake's own, as
    in the YAML file; ``training.tune`` sets its search space this way) and
    ``on_validation`` is called with every validation row (``timesteps``,
    drift, lateral, speed, switches, return, ``score``; lower score is better)
    as it is measured."""
    import torch  # noqa: PLC0415
    from stable_baselines3 import PPO  # noqa: PLC0415
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415

    t_all = time.perf_counter()
    env_id, hp = load_config(config)
    if overrides:
        unknown = sorted(k for k in overrides if k not in PPO_KEYS + OWN_KEYS)
        if unknown:
            raise ValueError(f"overrides: unknown config keys {unknown}; known: {sorted(PPO_KEYS + OWN_KEYS)}")
        hp.update(overrides)
    task = TASK_OF_ID[env_id]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if seed is not None:
        hp["seed"] = int(seed)
    seed = int(hp.get("seed", 0))
    total = int(float(timesteps if timesteps is not None else hp.get("n_timesteps", 100_000)))
    n_envs = int(hp.get("n_envs", 16))
    torch.set_num_threads(int(hp.get("torch_threads", 1)))
    tb_dir: str | None = str(out / "tb")
    try:
        import tensorboard  # noqa: F401, PLC0415
    except ImportError:
        print("tensorboard is not installed (pip install softsnake[rl]): no TensorBoard logs")
        tb_dir = None

    prev: dict[str, Any] = {}
    start = None
    if resume:
        start = latest_checkpoint(out)
        if start is None:
            print(f"--resume: no checkpoint in {out}; starting afresh")
        elif (out / "run.json").exists():
            prev = json.loads((out / "run.json").read_text())
    if not resume or start is None:
        for stale in ("monitor.csv", "validation.csv"):
            (out / stale).unlink(missing_ok=True)
    block = len(prev.get("segments", [])) if start is not None else 0
    env_seed = seed + block * n_envs
    check_training_seeds(env_seed, n_envs)
    monitor = out / ("monitor.csv" if block == 0 else f"monitor_{block}.csv")
    raw, venv = build_env(task, hp, env_seed, monitor)
    if start is not None:
        model_path, vn_path, done = start
        if vn_path is not None and isinstance(venv, VecNormalize):
            inner = venv.venv
            venv = VecNormalize.load(str(vn_path), inner)
            venv.training = True
        model = PPO.load(model_path, env=venv, device="cpu", tensorboard_log=tb_dir)
        print(f"resuming from {model_path} at {model.num_timesteps} steps")
    else:
        model = PPO(
            hp.get("policy", "MlpPolicy"),
            venv,
            seed=seed,
            device="cpu",
            verbose=verbose,
            tensorboard_log=tb_dir,
            **ppo_kwargs(hp),
        )
    state: dict[str, Any] = {
        "validation": list(prev.get("validation", [])),
        "best": prev.get("best_validation"),
        "validation_time": 0.0,
    }
    callbacks = make_callbacks(out, task, hp, venv, raw, state, on_validation)
    remaining = max(0, total - model.num_timesteps)
    t0 = time.perf_counter()
    steps0 = model.num_timesteps
    if remaining > 0:
        model.learn(
            remaining,
            callback=callbacks,
            progress_bar=progress_bar,
            reset_num_timesteps=start is None,
            tb_log_name="ppo",
        )
    learn_wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    if isinstance(venv, VecNormalize):
        venv.save(str(out / "vecnormalize.pkl"))
    segment = {
        "start_steps": int(steps0),
        "end_steps": int(model.num_timesteps),
        "env_seed_streams": [env_seed, env_seed + n_envs - 1],
        "learn_wall_s": learn_wall,
        "env_time_s": raw.env_time,
        "core_time_s": raw.core_time,
        "validation_time_s": state["validation_time"],
    }
    segments = list(prev.get("segments", [])) + [segment]
    wall = sum(s["learn_wall_s"] for s in segments)
    env_time = sum(s["env_time_s"] for s in segments)
    core_time = sum(s["core_time_s"] for s in segments)
    val_time = sum(s["validation_time_s"] for s in segments)
    run = {
        "env_id": env_id,
        "task": task,
        "config_path": str(config),
        "config": hp,
        "env_kwargs": dict(hp.get("env_kwargs") or {}),
        "seeds": {
            "seed": seed,
            "ppo_seed": seed,
            "training_streams": [s["env_seed_streams"] for s in segments],
            "training_range": list(TRAIN_SEEDS),
            "validation_streams": [VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + int(hp.get("eval_episodes", 16)) - 1],
            "held_out_from": HELD_OUT_MIN,
        },
        "versions": versions(),
        "env_steps": int(model.num_timesteps),
        "wall_time_s": wall,
        "env_time_s": env_time,
        "env_core_time_s": core_time,
        "validation_time_s": val_time,
        "env_time_fraction": env_time / wall if wall > 0 else float("nan"),
        "env_core_time_fraction": core_time / wall if wall > 0 else float("nan"),
        "steps_per_s": (model.num_timesteps - (segments[0]["start_steps"])) / wall if wall > 0 else float("nan"),
        "segments": segments,
        "validation": state["validation"],
        "best_validation": state["best"],
        "total_wall_s_this_call": time.perf_counter() - t_all,
        "command": " ".join(sys.argv),
    }
    (out / "run.json").write_text(json.dumps(run, indent=2, default=float) + "\n")
    plot_learning_curve(out)
    venv.close()
    return run


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", required=True, type=Path, help="zoo-style YAML (training/configs/*.yaml)")
    p.add_argument("--out", required=True, type=Path, help="run directory")
    p.add_argument("--timesteps", type=int, default=None, help="total environment steps (default: the config's)")
    p.add_argument("--seed", type=int, default=None, help="PPO seed; the snakes' streams are seed .. seed + n_envs - 1")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.add_argument("--no-progress-bar", action="store_true")
    p.add_argument("--verbose", type=int, default=0)
    args = p.parse_args(argv)
    run = train(
        args.config,
        args.out,
        timesteps=args.timesteps,
        seed=args.seed,
        resume=args.resume,
        progress_bar=not args.no_progress_bar,
        verbose=args.verbose,
    )
    print(
        f"{run['env_steps']} env steps in {run['wall_time_s']:.1f} s ({run['steps_per_s']:.0f} steps/s); "
        f"environment step {100 * run['env_time_fraction']:.1f} % of the wall time "
        f"(Rust core {100 * run['env_core_time_fraction']:.1f} %); wrote {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
