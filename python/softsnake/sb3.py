"""A native Stable-Baselines3 ``VecEnv`` of soft snakes (B snakes stepped in Rust).

>>> from stable_baselines3 import PPO
>>> from softsnake.sb3 import SoftSnakeVecEnv
>>> venv = SoftSnakeVecEnv(num_envs=8, seed=0)
>>> model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64).learn(512)  # doctest: +SKIP

Needs ``stable-baselines3`` (the rl extra: ``pip install '.[rl]'``); ``import softsnake``
does not import this module.

The autoreset is SB3's (same step): when ``dones[i]``, ``obs[i]`` already is the
first observation of the next episode and ``infos[i]["terminal_observation"]``
the last one of the ended episode; ``infos[i]["TimeLimit.truncated"]`` is True
when the episode ended by the time limit (and not by a termination). Every info
also has ``reward_terms`` (the weighted terms, summing to the reward; unless
``info_reward_terms=False``, then :attr:`SoftSnakeVecEnv.step_reward_terms` has
them for the whole batch) and ``numerical_failure``. It works under ``VecMonitor`` and ``VecNormalize``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from .extras import require

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn
except ImportError:  # without the rl extra: an error that names it
    require("stable_baselines3", "rl", "softsnake.sb3", "stable-baselines3")
    raise

from .envs import base
from .envs.rendering import SnakeRenderer, render_size

__all__ = ["SoftSnakeVecEnv"]



@base.document_scene_keywords
class SoftSnakeVecEnv(base.BatchViews, VecEnv):
    """B soft snakes as one SB3 ``VecEnv`` over :class:`softsnake._core.BatchEnv`.

    Args:
        num_envs: number of snakes B.
        seed: seed of the batch (environment i draws from ``seed + i``); None: a
            random one. The first :meth:`reset` uses it unless :meth:`seed` was called.
        task: ``"straight"``, ``"goal"`` or ``"speed"`` (None: the scene's;
            ``"straight"`` without a scene).
        scene: a preset name, a TOML file or TOML text (as :class:`softsnake.envs.SoftSnakeEnv`).
        num_threads: core threads (None: all cores; results do not depend on it).
        spin_wait: with more than one thread, keep the helper threads spinning for
            2 ms after each step instead of letting them sleep (a training loop
            steps every few hundred microseconds: waking sleeping workers costs
            more than a small batch's step). For machines with a core to spare
            (the learner on one thread); results do not depend on it.
        info_reward_terms: put ``reward_terms`` (a dict per environment) into
            every step's infos (the default). False leaves them out, for loops that
            read the whole batch's terms from :attr:`step_reward_terms` instead:
            those 32 dicts a step are most of the VecEnv's own cost.
        render_mode: None or ``"rgb_array"`` (then :meth:`get_images` and
            ``render()`` draw the snakes with their CoM trails).
        width, height: size of one rendered image.
        **scene_kwargs: the other scene keywords of :class:`softsnake.envs.SoftSnakeEnv`;
            each overrides one scene key, None or left out keeps the scene's value,
            an unknown keyword raises ``TypeError`` (the table
            :data:`softsnake.envs.base.SCENE_KEYWORDS`):

            <scene keywords>

    Attributes reached through :meth:`get_attr` are this object's (there are no
    per-environment Python objects): ``get_attr(name, indices)`` returns the value
    once per index. :meth:`env_method` calls the per-environment methods
    ``render`` (an image), ``render_state`` (a dict), ``env_model_toml`` (the
    episode's randomised model as TOML) and ``reset`` (resets that environment,
    optionally with ``seed=``, returns its observation), or else a method of this
    object once per index. :meth:`env_is_wrapped` is False for every environment
    (no Gymnasium wrapper is involved).
    """

    def __init__(
        self,
        num_envs: int = 8,
        seed: int | None = None,
        task: str | None = None,
        scene: str | os.PathLike[str] | None = None,
        num_threads: int | None = None,
        spin_wait: bool = False,
        info_reward_terms: bool = True,
        render_mode: str | None = None,
        width: int = 240,
        height: int = 240,
        **scene_kwargs: Any,
    ) -> None:
        self._lock = base.new_lock(self)
        base.check_scene_keywords("SoftSnakeVecEnv", scene_kwargs)
        if render_mode is not None and not (isinstance(render_mode, str) and render_mode == "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        size = render_size(width, height)
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> np.uint64(1))
        for name, flag in (("spin_wait", spin_wait), ("info_reward_terms", info_reward_terms)):
            if not isinstance(flag, bool):
                raise TypeError(f"{name} must be a bool, got {type(flag).__name__}")
        self._info_terms = info_reward_terms
        batch, text, _ = base.make_batch(
            num_envs, seed, scene, num_threads, dict(scene_kwargs, task=task)
        )
        batch.spin_wait = spin_wait
        self._batch = batch
        self._init_kwargs = dict(
            scene_kwargs,
            num_envs=num_envs,
            seed=seed,
            task=task,
            scene=text,
            num_threads=num_threads,
            spin_wait=spin_wait,
            info_reward_terms=info_reward_terms,
            render_mode=render_mode,
            width=width,
            height=height,
        )
        self._base_seed = batch.seed
        self._started = False
        self._terms = np.zeros((batch.num_envs, len(base.REWARD_TERMS)), np.float32)
        self._actions: Any = None
        self._width, self._height = size
        self._renderer: SnakeRenderer | None = None
        self._tracker = base.RenderTracker(batch.num_envs) if render_mode is not None else None
        self.render_mode = render_mode
        action_space, observation_space = base.make_spaces(batch)
        super().__init__(batch.num_envs, observation_space, action_space)
        self.metadata["render_fps"] = max(1, int(round(1.0 / batch.control_period)))

    # ---- the VecEnv API -------------------------------------------------------------------
    @base.serialized
    def reset(self) -> np.ndarray:
        """Resets every environment, applying the seeds of :meth:`seed` (then
        forgetting them, as SB3 does); without them the random streams go on
        (the very first reset uses the constructor's seed)."""
        for opts in self._options:
            if opts:
                raise ValueError(f"SoftSnakeVecEnv defines no reset options, got {opts}")
        base.warn_if_torch_competes(self._batch.threads)
        seeds = list(self._seeds)
        if all(s is None for s in seeds):
            obs = self._batch.reset(seed=None if self._started else self._base_seed)
        else:
            obs = self._batch.reset(seed=seeds)
        self._started = True
        self._reset_seeds()
        self._reset_options()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        if self._tracker is not None:
            for i in range(self.num_envs):
                self._tracker.restart(self._batch, i)
        return obs

    @base.serialized
    def step(self, actions: np.ndarray) -> VecEnvStepReturn:
        """``step_async`` and ``step_wait`` as one call, holding the lock across
        both (threads that share this VecEnv take turns)."""
        self.step_async(actions)
        return self.step_wait()

    @base.serialized
    def step_async(self, actions: np.ndarray) -> None:
        """Stores the actions of the next :meth:`step_wait` (shape (B, A); 0/1 in
        valve mode, [-1, 1] in gait mode; the core checks them there and its
        ValueError/TypeError names the entry)."""
        self._actions = actions

    @base.serialized
    def step_wait(self) -> VecEnvStepReturn:
        """Steps every environment (in Rust, GIL released); returns
        ``(obs, rewards, dones, infos)``."""
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        if not self._started:
            raise RuntimeError("SoftSnakeVecEnv: call reset() before step()")
        actions, self._actions = self._actions, None
        # one call: the core's step (GIL released) and SB3's arrays and infos
        obs, rewards, dones, infos, self._terms = self._batch.step_sb3(actions, self._info_terms)
        if self._tracker is not None:
            for i in range(self.num_envs):
                if dones[i]:
                    self._tracker.restart(self._batch, i)
                else:
                    self._tracker.advance(self._batch, i)
        return obs, rewards, dones, infos

    @base.serialized
    def close(self) -> None:
        """Drops the renderer and closes the batch (waiting for a step in progress
        in another thread; later steps raise RuntimeError); safe to call twice."""
        self._renderer = None
        batch = getattr(self, "_batch", None)  # None when the constructor failed
        if batch is not None:
            batch.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Sets the seeds ``seed + i`` for the next :meth:`reset` only (SB3's
        semantics; None draws a random seed). Returns them."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative int or None, got {seed!r}")
        return super().seed(None if seed is None else int(seed))

    # ---- rendering ------------------------------------------------------------------------
    def _get_renderer(self) -> SnakeRenderer:
        if self._renderer is None:
            self._renderer = base.make_renderer(self._batch, self._width, self._height)
        return self._renderer

    def _render_one(self, i: int) -> np.ndarray:
        return base.render_frame(self._get_renderer(), self._batch, self._tracker, i)

    @base.serialized
    def get_images(self) -> Sequence[np.ndarray | None]:
        """One (height, width, 3) uint8 image per environment (render_mode
        ``"rgb_array"``; a list of None with a warning otherwise)."""
        if self.render_mode != "rgb_array":
            import warnings  # noqa: PLC0415

            warnings.warn(
                f"The render mode is {self.render_mode}, but get_images() needs render_mode='rgb_array'.",
                stacklevel=2,
            )
            return [None] * self.num_envs
        return [self._render_one(i) for i in range(self.num_envs)]

    # ---- attributes and methods of the sub-environments -----------------------------------------
    def _indices(self, indices: VecEnvIndices) -> list[int]:
        out = [int(i) for i in self._get_indices(indices)]  # type: ignore[union-attr]
        for i in out:
            if not 0 <= i < self.num_envs:
                raise IndexError(f"environment index {i} out of range for num_envs = {self.num_envs}")
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """This object's attribute ``attr_name``, once per index (AttributeError if absent)."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Sets ``attr_name`` on this object, which all environments share: only
        allowed for all indices (a subset raises ValueError)."""
        idx = self._indices(indices)
        if sorted(set(idx)) != list(range(self.num_envs)):
            raise ValueError(
                "SoftSnakeVecEnv has no per-environment Python attributes: set_attr applies to all environments"
            )
        setattr(self, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Calls a per-environment method (``render``, ``render_state``,
        ``env_model_toml``, ``reset``) for each index, or else this object's
        method ``method_name`` once per index."""
        idx = self._indices(indices)
        per_env = {
            "render": self._render_one,
            "render_state": self._batch.render_state,
            "env_model_toml": self._batch.env_model_toml,
            "reset": self._reset_env,
        }
        if method_name in per_env:
            fn = per_env[method_name]
            return [fn(i, *method_args, **method_kwargs) for i in idx]
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in idx]

    @base.serialized
    def _reset_env(self, i: int, seed: int | None = None) -> np.ndarray:
        row = self._batch.reset_one(i, seed=seed)
        if self._tracker is not None:
            self._tracker.restart(self._batch, i)
        return row

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """False for every environment: no Gymnasium wrapper is involved."""
        return [False for _ in self._indices(indices)]

    # ---- information (and the views of base.BatchViews) ------------------------------------------
    @property
    def step_reward_terms(self) -> np.ndarray:
        """The weighted reward terms of the latest step as one read-only (B, T)
        float32 array, columns in the order of :attr:`reward_terms` (the values
        of ``infos[i]["reward_terms"]``, for code that sums them over the batch);
        the next step returns a new one."""
        view = self._terms.view()
        view.flags.writeable = False
        return view

    def __getstate__(self) -> dict[str, Any]:
        """The constructor arguments only (the physical state is not carried over)."""
        return {"init_kwargs": dict(self._init_kwargs)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuilds a fresh VecEnv from the constructor arguments."""
        self.__init__(**state["init_kwargs"])  # type: ignore[misc]
