"""The Gymnasium environments for RLlib (``pip install ".[ray]"`` from the source folder).

    from ray.rllib.algorithms.ppo import PPOConfig
    import softsnake.rllib

    softsnake.rllib.register()                       # "SoftSnake-v0", ... as RLlib env names
    config = (
        PPOConfig()
        .environment("SoftSnake-v0", env_config={"episode_seconds": 10.0})
        .env_runners(num_env_runners=2, num_envs_per_env_runner=4)
        .debugging(seed=0)                           # RLlib's seed: the same snakes on every run
    )
    algo = config.build_algo()
    algo.train()

RLlib's class convention works as well:
``PPOConfig().environment(softsnake.rllib.SoftSnakeEnv, env_config={...})``, with
the id in ``env_config["env_id"]`` (default ``"SoftSnake-v0"``). So does
``.env_runners(gym_env_vectorize_mode="vector_entry_point")``: each env runner then
steps its ``num_envs_per_env_runner`` snakes in one Rust batch
(:class:`softsnake.envs.SoftSnakeVectorEnv`, which autoresets in the next step as
RLlib's env runners expect) instead of one Gymnasium environment per copy.

``env_config`` takes the keywords of ``gym.make`` (``task``, ``scene``, reward
weights, ``overrides`` ...) and ``env_id``. RLlib's action distributions cover
``Discrete``, ``MultiDiscrete`` and ``Box`` but not ``MultiBinary``, so the valve
action ``MultiBinary(n)`` is offered as the same ``MultiDiscrete([2] * n)``
(:class:`MultiBinaryAsMultiDiscrete`).

Seeds. Every sub-environment of every env runner draws its own snakes (the
randomised model, the target, the sensor noise):

- with RLlib's seed (``config.debugging(seed=S)``): RLlib resets env runner
  ``w``'s environments with ``S + w`` at their first sample, and Gymnasium hands
  sub-environment ``i`` the seed ``S + w + i``, which alone would give sub-environment
  1 of runner 0 and sub-environment 0 of runner 1 the same snakes. The environments
  here reseed from a hash of that seed and the index RLlib does not fold in: in
  the default ``"sync"`` (and ``"async"``) mode, each sub-environment from
  ``(S + w + i, worker_index, vector_index)`` of its ``EnvContext``; in the
  ``"vector_entry_point"`` mode (where RLlib hands over a plain dict, no
  ``EnvContext``), sub-environment ``i`` of the batch from ``(S + w, 0, i)``.
  The same seed gives the same snakes again. As RLlib adds the runner's index to
  its seed and Gymnasium the sub-environment's, seeds ``S`` and ``S + 1`` share
  snakes shifted by one sub-environment (one runner in the ``"vector_entry_point"``
  mode): seeds of independent runs are best far apart;
- without it, RLlib resets with no seed and each environment draws its first seed
  from entropy (the vector environment one for its batch, sub-environment ``i``
  taking that ``+ i``), so the snakes differ too, from run to run as well.

``env_config`` takes no ``"seed"``: every sub-environment of a runner receives the
same ``env_config``, so it cannot tell them apart; RLlib's seed can.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from .envs import ENV_IDS
from .envs.base import valves_as_multidiscrete

__all__ = ["MultiBinaryAsMultiDiscrete", "SoftSnakeEnv", "env_creator", "register"]

DEFAULT_ENV_ID = "SoftSnake-v0"


class MultiBinaryAsMultiDiscrete(gym.ActionWrapper):
    """``MultiBinary(n)`` actions offered as ``MultiDiscrete([2] * n)`` (same values;
    the view that ``action_space_type="multidiscrete"`` gives the environments)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.action_space = valves_as_multidiscrete(env.action_space)

    def action(self, action: Any) -> np.ndarray:
        return np.asarray(action, dtype=np.int8)


class _VectorMultiBinaryAsMultiDiscrete(gym.vector.VectorActionWrapper):
    """:class:`MultiBinaryAsMultiDiscrete` for a vector environment."""

    def __init__(self, env: gym.vector.VectorEnv) -> None:
        super().__init__(env)
        self.single_action_space = valves_as_multidiscrete(env.single_action_space)
        self.action_space = batch_space(self.single_action_space, env.num_envs)

    def actions(self, actions: Any) -> np.ndarray:
        return np.asarray(actions, dtype=np.int8)


def _spread_seed(seed: Any, *indices: int) -> int:
    """A seed in [0, 2**63) hashed from ``seed`` and ``indices`` (numpy's SeedSequence)."""
    try:
        state = np.random.SeedSequence([seed, *indices]).generate_state(1, np.uint64)
    except (TypeError, ValueError) as e:
        raise type(e)(f"seed must be a non-negative int, got {seed!r} ({e})") from None
    return int(state[0] >> np.uint64(1))


class _VectorSpreadSeeds(gym.vector.VectorWrapper):
    """Reseeds sub-environment ``i`` from a hash of ``(seed, worker_index, i)``."""

    def __init__(self, env: gym.vector.VectorEnv, worker_index: int) -> None:
        super().__init__(env)
        self._worker_index = worker_index

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            seeds = [seed] * self.num_envs if not isinstance(seed, (list, tuple)) else list(seed)
            seed = [None if s is None else _spread_seed(s, self._worker_index, i) for i, s in enumerate(seeds)]
        return self.env.reset(seed=seed, options=options)


def _config_and_id(env_config: Any, env_id: str | None) -> tuple[dict[str, Any], str]:
    cfg = dict(env_config or {})
    given = cfg.pop("env_id", None)
    if env_id is not None and given is not None and given != env_id:
        raise ValueError(f"env_config['env_id'] is {given!r}, but this RLlib env name is {env_id!r}")
    env_id = env_id or given or DEFAULT_ENV_ID
    if env_id not in ENV_IDS:
        raise ValueError(f"env_id must be one of {sorted(ENV_IDS)}, got {env_id!r}")
    if "seed" in cfg:
        raise ValueError(
            "env_config takes no 'seed' (every sub-environment of an env runner gets the same env_config); "
            "set RLlib's seed with config.debugging(seed=...): each sub-environment of each env runner "
            "then draws its own snakes from it"
        )
    return cfg, env_id


def _indices(env_config: Any) -> tuple[int, int]:
    """``(worker_index, vector_index)`` of an RLlib ``EnvContext`` (0 for a plain dict)."""
    return (
        int(getattr(env_config, "worker_index", 0) or 0),
        int(getattr(env_config, "vector_index", 0) or 0),
    )


class SoftSnakeEnv(gym.Wrapper):
    """One environment from an RLlib ``env_config`` (a dict or an ``EnvContext``):
    RLlib's class convention, ``PPOConfig().environment(SoftSnakeEnv, env_config={...})``.

    ``env_config`` holds the keywords of ``gym.make`` and ``env_id`` (default
    ``"SoftSnake-v0"``). The valve action ``MultiBinary(n)`` is offered as
    ``MultiDiscrete([2] * n)``. ``reset(seed=s)`` reseeds the snake from a hash of
    ``(s, worker_index, vector_index)`` of the ``EnvContext`` (see the module's
    docstring). In RLlib's ``vector_entry_point`` mode RLlib calls the class with
    ``num_envs`` in ``env_config``; it then returns the vector environment that
    :func:`env_creator` returns for that config.
    """

    def __new__(cls, env_config: Any = None, *, env_id: str | None = None) -> Any:
        if env_config is not None and "num_envs" in env_config:
            return env_creator(env_config, env_id=env_id)
        return super().__new__(cls)

    def __init__(self, env_config: Any = None, *, env_id: str | None = None) -> None:
        cfg, env_id = _config_and_id(env_config, env_id)
        env = gym.make(env_id, **cfg)
        if isinstance(env.action_space, gym.spaces.MultiBinary):
            env = MultiBinaryAsMultiDiscrete(env)
        super().__init__(env)
        self._indices = _indices(env_config)

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        if seed is not None:
            seed = _spread_seed(seed, *self._indices)
        return self.env.reset(seed=seed, options=options)


def env_creator(env_config: Any = None, *, env_id: str | None = None) -> gym.Env | gym.vector.VectorEnv:
    """The environment of an RLlib ``env_config`` (a dict or an ``EnvContext``).

    Without ``num_envs`` in ``env_config``: one :class:`SoftSnakeEnv`. With it (RLlib's
    ``vector_entry_point`` mode): a :class:`softsnake.envs.SoftSnakeVectorEnv` of
    ``num_envs`` snakes, with the same ``MultiDiscrete`` actions, whose
    ``reset(seed=s)`` reseeds snake ``i`` from a hash of ``(s, worker_index, i)``.
    ``env_id`` (the registered name, see :func:`register`) overrides
    ``env_config["env_id"]``; the two must agree.
    """
    if env_config is None or "num_envs" not in env_config:
        return SoftSnakeEnv(env_config, env_id=env_id)
    cfg, env_id = _config_and_id(env_config, env_id)
    num_envs = cfg.pop("num_envs")
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **cfg)
    mode = env.metadata.get("autoreset_mode")
    if mode != AutoresetMode.NEXT_STEP:
        env.close()
        raise ValueError(
            "RLlib's env runners need next-step autoreset, but this vector environment autoresets "
            f"{getattr(mode, 'value', mode)}; "
            "leave env_config's autoreset_mode at its default"
        )
    if isinstance(env.single_action_space, gym.spaces.MultiBinary):
        env = _VectorMultiBinaryAsMultiDiscrete(env)
    return _VectorSpreadSeeds(env, _indices(env_config)[0])


def register(env_ids: tuple[str, ...] | None = None) -> list[str]:
    """Registers the ids (default: all softsnake ids) with ``ray.tune.registry``
    under the same names; returns them."""
    from .ray_util import require_ray  # noqa: PLC0415

    require_ray()
    from ray.tune.registry import register_env  # noqa: PLC0415

    ids = list(env_ids or ENV_IDS)
    for name in ids:
        if name not in ENV_IDS:
            raise ValueError(f"env_ids: unknown id {name!r}; known: {sorted(ENV_IDS)}")
        register_env(name, lambda cfg, _id=name: env_creator(cfg, env_id=_id))
    return ids
