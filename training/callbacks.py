"""The callbacks of a training run: checkpoints, and the reward terms, the
environment's share of the wall time and the validation on held-back snakes
(which picks ``best_model.zip``) logged as training goes."""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .config import TrainConfig
from .episodes import eval_env_kwargs, run_episodes
from .metrics import episode_metrics, summarise, validation_score
from .sb3_policy import ModelPolicy
from .seeds import VALIDATION_SEEDS

__all__ = ["make_callbacks"]


def make_callbacks(
    out: Path,
    cfg: TrainConfig,
    venv: Any,
    raw: Any,
    state: dict[str, Any],
    on_validation: Callable[[dict[str, Any]], None] | None = None,
):
    """SB3's checkpoints (every ``checkpoint_freq`` steps, with the VecNormalize
    statistics) and :class:`Extras` (below) for a run of ``cfg`` writing into
    ``out``; ``state`` collects the validation rows, the best one and the
    validation time; ``on_validation`` is called with every row."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback  # noqa: PLC0415
    from stable_baselines3.common.vec_env import VecNormalize  # noqa: PLC0415

    n_envs = int(cfg.n_envs)
    cbs: list[Any] = []
    ck = int(cfg.checkpoint_freq or 0)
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
            self.eval_freq = int(cfg.eval_freq or 0)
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
            n = int(cfg.eval_episodes)
            secs = float(cfg.eval_seconds)
            seeds = list(range(VALIDATION_SEEDS[0], VALIDATION_SEEDS[0] + n))
            vn = venv if isinstance(venv, VecNormalize) else None
            kw = eval_env_kwargs(cfg.task, secs, cfg.env_kwargs)
            ep = run_episodes(
                ModelPolicy(self.model, vn),
                seeds,
                kw,
                secs,
                num_threads=cfg.env_threads,
                spin_wait=bool(cfg.env_spin_wait),
            )
            s = summarise(episode_metrics(ep), cfg.task)
            row = {
                "timesteps": self.num_timesteps,
                "drift_deg_per_m": s["heading_drift_deg_per_m"]["mean"],
                "lateral_m": s["lateral_deviation_m"]["mean"],
                "speed_mm_s": s["speed_mm_s"]["mean"],
                "switches_per_s": s["valve_switches_per_s"]["mean"],
                "return": s["return"]["mean"],
            }
            if cfg.task == "goal":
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
            score = validation_score(row, cfg.task)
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
