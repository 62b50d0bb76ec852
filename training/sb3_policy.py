"""Trained policies as batch policies (:class:`~training.episodes.BatchPolicy`):
a model in training (:class:`ModelPolicy`) and a saved one with its
``VecNormalize`` statistics and training record (:class:`SB3Policy`), and the
committed policy (:data:`COMMITTED_POLICY`)."""

from __future__ import annotations

import json
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from softsnake.extras import require

from .config import TRAINING_DIR

__all__ = ["COMMITTED_POLICY", "ModelPolicy", "SB3Policy", "policy_name"]

COMMITTED_POLICY = TRAINING_DIR / "policies" / "straight" / "model.zip"


class ModelPolicy:
    """An SB3 model as a deterministic batch policy (observations normalised with
    the statistics of ``vecnormalize``, if given)."""

    name = "training policy"

    def __init__(self, model: Any, vecnormalize: Any) -> None:
        self.model, self.vecnormalize = model, vecnormalize

    def reset(self, n: int) -> None:
        pass

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray:
        if self.vecnormalize is not None:
            obs = self.vecnormalize.normalize_obs(obs)
        a, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(a, np.uint8)


def _steps(n: float) -> str:
    """``480k``, ``1M``, ``1.5M``: a step count as the tables write it."""
    return f"{n / 1e6:.3g}M" if n >= 1e6 else f"{n / 1e3:.3g}k"


def policy_name(path: Path, run: dict[str, Any]) -> str:
    """How reports name a saved policy: ``committed policy (PPO, straight, 1M
    steps)`` or ``PPO, straight_short, 480k steps`` (the config and steps of its
    ``run.json``), or the name of its folder when it has no ``run.json``."""
    if not run:
        return f"policy {path.parent.name or path.stem}"
    what = ", ".join(
        x
        for x in (
            "PPO",
            Path(str(run.get("config_path") or "")).stem or None,
            f"{_steps(float(run['env_steps']))} steps" if run.get("env_steps") else None,
        )
        if x
    )
    committed = path.resolve() == COMMITTED_POLICY.resolve()
    return f"committed policy ({what})" if committed else what


class SB3Policy(ModelPolicy):
    """A trained SB3 model (``model.zip``) with its ``vecnormalize.pkl`` (beside
    it) and the environment keywords it was trained with (``run.json`` beside it),
    as a deterministic :class:`BatchPolicy`."""

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        require("stable_baselines3", "rl", "a trained policy", "stable-baselines3")
        import torch  # noqa: PLC0415
        from stable_baselines3 import PPO  # noqa: PLC0415

        # a small MLP evaluates fastest on one thread (two contend with the core's threads)
        torch.set_num_threads(1)
        path = Path(path)
        if path.is_dir():
            path = path / "model.zip"
        if not path.is_file():
            raise FileNotFoundError(f"no policy at {path}")
        self.path = path
        self.model = PPO.load(path, device="cpu")
        vn = path.parent / (path.stem.replace("model", "vecnormalize") + ".pkl")
        if not vn.is_file():
            vn = path.parent / "vecnormalize.pkl"
        self.vecnormalize = None
        if vn.is_file():
            with open(vn, "rb") as f:
                self.vecnormalize = pickle.load(f)
            self.vecnormalize.training = False
        run = path.parent / "run.json"
        self.run: dict[str, Any] = json.loads(run.read_text()) if run.is_file() else {}
        self.env_kwargs: dict[str, Any] = dict(self.run.get("env_kwargs", {}))
        self.name = name or policy_name(path, self.run)
