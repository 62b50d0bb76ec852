"""The configuration of a training run: a zoo-style YAML file (one per
``training/configs/*.yaml``) and :class:`TrainConfig`, the one place that holds
each key with its default.

A config has one top-level key, the environment id (as in rl-baselines3-zoo),
and under it the PPO keywords (``n_steps``, ``batch_size``, ``n_epochs``, ``gamma``, ``gae_lambda``,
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

import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from softsnake.extras import require

yaml = require("yaml", "rl", "training", "pyyaml")

__all__ = [
    "ENV_IDS",
    "OWN_KEYS",
    "PPO_KEYS",
    "TASK_OF_ID",
    "TRAINING_DIR",
    "TrainConfig",
    "load_config",
    "ppo_kwargs",
]

#: This package's folder: training/ of the repository, or the installed package,
#: with configs/, policies/ and baselines.json beside the code.
TRAINING_DIR = Path(__file__).resolve().parent

#: Gymnasium ids of the tasks (the names the configs are keyed by).
ENV_IDS = {"straight": "SoftSnake-v0", "goal": "SoftSnakeGoal-v0", "speed": "SoftSnakeSpeed-v0"}
TASK_OF_ID = {v: k for k, v in ENV_IDS.items()}


def _ppo() -> Any:
    """A PPO keyword: passed to ``PPO`` only when the config sets it (None: SB3's default)."""
    return field(default=None, metadata={"ppo": True})


@dataclass
class TrainConfig:
    """The keys of a config with their defaults (a key the YAML file leaves out
    has the default here; a PPO keyword left out is not passed, so PPO's own
    default applies)."""

    env_id: str
    # the PPO keywords
    n_steps: int | None = _ppo()
    batch_size: int | None = _ppo()
    n_epochs: int | None = _ppo()
    gamma: float | None = _ppo()
    gae_lambda: float | None = _ppo()
    learning_rate: float | str | None = _ppo()  # a number or "lin_<x>"
    ent_coef: float | None = _ppo()
    vf_coef: float | None = _ppo()
    clip_range: float | str | None = _ppo()  # a number or "lin_<x>"
    max_grad_norm: float | None = _ppo()
    target_kl: float | None = _ppo()
    # the model and the run
    policy: str = "MlpPolicy"
    policy_kwargs: dict | str | None = None  # a dict or the zoo's "dict(...)" string
    n_timesteps: int | float = 100_000
    n_envs: int = 16
    normalize: bool | dict = True  # or the VecNormalize keywords
    env_kwargs: dict | None = None  # scene keywords of SoftSnakeVecEnv
    seed: int = 0
    # softsnake's own
    checkpoint_freq: int | None = 0
    eval_freq: int | None = 0
    eval_episodes: int = 16
    eval_seconds: float = 40.0
    torch_threads: int = 1
    env_threads: int | None = None
    env_spin_wait: bool = False

    @property
    def task(self) -> str:
        """The task of :attr:`env_id`."""
        return TASK_OF_ID[self.env_id]

    @classmethod
    def from_hyperparameters(cls, env_id: str, hp: dict[str, Any]) -> TrainConfig:
        """The config of ``env_id`` with the keys of ``hp`` (as :func:`load_config` returns them)."""
        return cls(env_id=env_id, **hp)


#: The PPO keywords of a config.
PPO_KEYS = tuple(f.name for f in fields(TrainConfig) if f.metadata.get("ppo"))
#: The other keys of a config.
OWN_KEYS = tuple(f.name for f in fields(TrainConfig) if not f.metadata.get("ppo") and f.name != "env_id")


def load_config(path: str | Path) -> tuple[str, dict[str, Any]]:
    """``(env_id, hyperparameters)`` of a zoo-style YAML file: the keys it sets
    (as ``run.json`` records them; :meth:`TrainConfig.from_hyperparameters`
    adds the defaults)."""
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


def ppo_kwargs(cfg: TrainConfig) -> dict[str, Any]:
    """The keywords of ``PPO`` of a config: the PPO keywords it sets, its
    ``lin_<x>`` schedules as functions and its ``policy_kwargs`` as a dict."""
    import torch.nn as nn  # noqa: PLC0415

    kw = {k: getattr(cfg, k) for k in PPO_KEYS if getattr(cfg, k) is not None}
    for k in ("learning_rate", "clip_range"):
        v = kw.get(k)
        if isinstance(v, str):
            m = re.fullmatch(r"lin_([0-9.eE+-]+)", v)
            if not m:
                raise ValueError(f"{k} must be a number or 'lin_<number>', got {v!r}")
            kw[k] = _linear(float(m.group(1)))
    pk = cfg.policy_kwargs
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
