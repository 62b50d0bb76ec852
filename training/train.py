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

The config (``--config``) is a zoo-style YAML file; ``training/config.py``
lists its keys and their defaults (:class:`training.config.TrainConfig`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from softsnake.cli_args import existing_file, guarded, output_folder, parser
from softsnake.extras import require

from . import config as config_module
from .callbacks import make_callbacks
from .config import OWN_KEYS, PPO_KEYS, TRAINING_DIR, TrainConfig, load_config, ppo_kwargs
from .plots import plot_learning_curve
from .seeds import HELD_OUT_MIN, TRAIN_SEEDS, VALIDATION_SEEDS, check_training_seeds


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


def build_env(cfg: TrainConfig, env_seed: int, monitor: Path | None):
    """The timed ``SoftSnakeVecEnv`` of ``cfg`` (the snakes' streams from
    ``env_seed``) and the ``VecMonitor`` (and ``VecNormalize``) around it."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize  # noqa: PLC0415

    cls = make_timed_vec_env_class()
    raw = cls(
        num_envs=int(cfg.n_envs),
        seed=int(env_seed),
        task=cfg.task,
        num_threads=cfg.env_threads,
        spin_wait=bool(cfg.env_spin_wait),
        # the callback sums the terms from the batch array, not from the infos
        info_reward_terms=False,
        **dict(cfg.env_kwargs or {}),
    )
    venv = VecMonitor(raw, filename=str(monitor) if monitor else None, info_keywords=())
    norm = cfg.normalize
    if norm:
        nkw = dict(norm) if isinstance(norm, dict) else {}
        nkw.setdefault("gamma", 0.99 if cfg.gamma is None else cfg.gamma)
        venv = VecNormalize(venv, **nkw)
    return raw, venv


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
    require("stable_baselines3", "rl", "training", "stable-baselines3")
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
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if seed is not None:
        hp["seed"] = int(seed)
    cfg = TrainConfig.from_hyperparameters(env_id, hp)
    task = cfg.task
    seed = int(cfg.seed)
    total = int(float(timesteps if timesteps is not None else cfg.n_timesteps))
    n_envs = int(cfg.n_envs)
    torch.set_num_threads(int(cfg.torch_threads))
    tb_dir: str | None = str(out / "tb")
    try:
        import tensorboard  # noqa: F401, PLC0415
    except ImportError:
        print("tensorboard is not installed (pip install '.[rl]' in the softsnake folder): no TensorBoard logs")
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
    raw, venv = build_env(cfg, env_seed, monitor)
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
            cfg.policy,
            venv,
            seed=seed,
            device="cpu",
            verbose=verbose,
            tensorboard_log=tb_dir,
            **ppo_kwargs(cfg),
        )
    state: dict[str, Any] = {
        "validation": list(prev.get("validation", [])),
        "best": prev.get("best_validation"),
        "validation_time": 0.0,
    }
    callbacks = make_callbacks(out, cfg, venv, raw, state, on_validation)
    remaining = max(0, total - model.num_timesteps)
    t0 = time.perf_counter()
    steps0 = model.num_timesteps
    if progress_bar:  # SB3's bar needs tqdm and rich (both in the rl extra)
        require("tqdm", "rl", "the progress bar of training (or --no-progress-bar)")
        require("rich", "rl", "the progress bar of training (or --no-progress-bar)")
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
        "env_kwargs": dict(cfg.env_kwargs or {}),
        "seeds": {
            "seed": seed,
            "ppo_seed": seed,
            "training_streams": [s["env_seed_streams"] for s in segments],
            "training_range": list(TRAIN_SEEDS),
            "validation_streams": [VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + int(cfg.eval_episodes) - 1],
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


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser; its help ends with the config's keys (config.py's docstring)."""
    p = parser("training.train", f"{__doc__}\n{config_module.__doc__}")
    p.add_argument(
        "--config",
        required=True,
        type=existing_file,
        help=f"zoo-style YAML, for example {TRAINING_DIR / 'configs' / 'straight.yaml'}",
    )
    p.add_argument("--out", required=True, type=output_folder, help="run directory")
    p.add_argument("--timesteps", type=int, default=None, help="total environment steps (default: the config's)")
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="PPO seed; the snakes' streams are seed .. seed + n_envs - 1 (default: the config's)",
    )
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in --out")
    p.add_argument("--no-progress-bar", action="store_true", help="no progress bar")
    p.add_argument("--verbose", type=int, default=0, help="SB3's verbosity: 0, 1 or 2")
    return p


@guarded("training.train")
def main(argv: list[str] | None = None) -> int:
    p = build_parser()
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
