"""The Gymnasium environments for RLlib (``pip install softsnake[ray]``).

    from ray.rllib.algorithms.ppo import PPOConfig
    import softsnake.rllib

    softsnake.rllib.register()                       # "SoftSnake-v0", ... as RLlib env names
    config = PPOConfig().environment("SoftSnake-v0", env_config={"episode_seconds": 10.0})
    algo = config.build_algo()
    algo.train()

:func:`env_creator` builds one ``SoftSnakeEnv`` from RLlib's ``env_config`` (the
keywords of ``gym.make``: ``task``, ``scene``, reward weights, ``overrides`` ...; the
key ``env_id`` picks the id, and RLlib's per-runner ``worker_index`` and
``vector_index`` shift ``seed``, so that every copy draws its own snakes). RLlib's
action distributions cover ``Discrete``, ``MultiDiscrete`` and ``Box`` but not
``MultiBinary``, so the valve action ``MultiBinary(n)`` is offered as the same
``MultiDiscrete([2] * n)`` (:class:`MultiBinaryAsMultiDiscrete`).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .envs import ENV_IDS
from .envs.base import valves_as_multidiscrete


class MultiBinaryAsMultiDiscrete(gym.ActionWrapper):
    """``MultiBinary(n)`` actions offered as ``MultiDiscrete([2] * n)`` (same values;
    the view that ``action_space_type="multidiscrete"`` gives the environments)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = valves_as_multidiscrete(env.action_space)

    def action(self, action: Any) -> np.ndarray:
        return np.asarray(action, dtype=np.int8)


def env_creator(env_config: Any = None) -> gym.Env:
    """One environment from an RLlib ``env_config`` (a dict or an ``EnvContext``)."""
    cfg = dict(env_config or {})
    env_id = cfg.pop("env_id", "SoftSnake-v0")
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id must be one of {sorted(ENV_IDS)}, got {env_id!r}")
    worker = int(getattr(env_config, "worker_index", 0) or 0)
    vector = int(getattr(env_config, "vector_index", 0) or 0)
    seed = cfg.pop("seed", None)
    env = gym.make(env_id, **cfg)
    if isinstance(env.action_space, gym.spaces.MultiBinary):
        env = MultiBinaryAsMultiDiscrete(env)
    if seed is not None:
        env.reset(seed=int(seed) + 1000 * worker + vector)
    return env


def register(env_ids: tuple[str, ...] | None = None) -> list[str]:
    """Registers the ids (default: all softsnake ids) with ``ray.tune.registry``
    under the same names; returns them."""
    from .ray_util import require_ray  # noqa: PLC0415

    require_ray()
    from ray.tune.registry import register_env  # noqa: PLC0415

    ids = list(env_ids or ENV_IDS)
    for env_id in ids:
        if env_id not in ENV_IDS:
            raise ValueError(f"env_ids: unknown id {env_id!r}; known: {sorted(ENV_IDS)}")
        register_env(env_id, lambda cfg, _id=env_id: env_creator({**dict(cfg or {}), "env_id": _id}))
    return ids
