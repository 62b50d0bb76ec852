"""Gymnasium environments of the soft robotic snake, over the Rust batch core.

- :class:`SoftSnakeEnv`: one snake, a ``gymnasium.Env``.
- :class:`SoftSnakeVectorEnv`: B snakes stepped together in Rust (threads, GIL
  released), a ``gymnasium.vector.VectorEnv`` with Gymnasium's three autoreset
  modes (next-step by default).

Both take the same keywords: the scene (a preset name, a TOML file or TOML
text), the task and its reward weights (each keyword overrides one scene key,
in the style of Gymnasium's MuJoCo environments), the timing, and rendering.
"""

from __future__ import annotations

import os
from typing import Any, Union

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .._core import BatchEnv
from .base import (
    INFO_KEYS,
    BatchViews,
    RenderTracker,
    check_scene_keywords,
    document_scene_keywords,
    make_batch,
    make_renderer,
    make_spaces,
    new_lock,
    render_frame,
    serialized,
    step_info,
)
from .rendering import HumanWindow, SnakeRenderer, render_size

__all__ = ["SoftSnakeEnv", "SoftSnakeVectorEnv"]

SceneArg = Union[str, "os.PathLike[str]", None]


def _check_options(options: dict[str, Any] | None, allowed: tuple[str, ...] = ()) -> None:
    if options is None:
        return
    if not isinstance(options, dict):
        raise TypeError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = [k for k in options if k not in allowed]
    if unknown:
        raise ValueError(f"options: unknown reset option(s) {unknown}; allowed: {list(allowed) or 'none'}")


class _SnakeBase(BatchViews):
    """What the single and the vector environment share: construction from the
    keywords, spaces, observation structure and rendering."""

    #: Class-level so that ``gymnasium.make`` sees the render modes before it builds
    #: the environment; each instance gets its own copy with its ``render_fps``.
    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 20}
    _batch: BatchEnv

    def _build(
        self,
        num_envs: int,
        scene: SceneArg,
        num_threads: int | None,
        render_mode: str | None,
        width: int,
        height: int,
        scene_kwargs: dict[str, Any],
        **batch_kwargs: Any,
    ) -> None:
        modes = type(self).metadata["render_modes"]
        if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in modes):
            raise ValueError(f"render_mode must be None or one of {modes}, got {render_mode!r}")
        size = render_size(width, height)
        self._lock = new_lock(self)
        batch, text, overrides = make_batch(num_envs, 0, scene, num_threads, scene_kwargs, **batch_kwargs)
        self._batch = batch
        self._scene_text = text
        self._overrides = overrides
        self.render_mode = render_mode
        self._width, self._height = size
        self._renderer: SnakeRenderer | None = None
        self._tracker = RenderTracker(batch.num_envs) if render_mode is not None else None
        self._seeded = False
        self._needs_reset = True  # as Gymnasium: step() only after reset()
        self.metadata = dict(type(self).metadata)
        self.metadata["render_fps"] = max(1, int(round(1.0 / batch.control_period)))
        # a missing pygame fails here, naming the extra, not at the first frame
        self._window = HumanWindow(self.metadata["render_fps"]) if render_mode == "human" else None

    def _close_batch(self) -> None:
        self._renderer = None
        window = getattr(self, "_window", None)
        if window is not None:
            window.close()
        batch = getattr(self, "_batch", None)  # None when the constructor failed
        if batch is not None:
            batch.close()

    # ---- pickling ----------------------------------------------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        """The constructor arguments (and the spec) only: the physical state is not carried over."""
        return {"init_kwargs": dict(self._init_kwargs), "spec": self.spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuilds a fresh environment from the constructor arguments."""
        self.__init__(**state["init_kwargs"])  # type: ignore[misc]
        self.spec = state.get("spec")

    # ---- rendering -----------------------------------------------------------------------
    def _get_renderer(self) -> SnakeRenderer:
        if self._renderer is None:
            self._renderer = make_renderer(self._batch, self._width, self._height)
        return self._renderer

    def _frame(self, i: int) -> np.ndarray:
        return render_frame(self._get_renderer(), self._batch, self._tracker, i)


@document_scene_keywords
class SoftSnakeEnv(_SnakeBase, gym.Env):
    """One soft robotic snake (Luo, Agheli & Onal 2014) as a Gymnasium environment.

    Valve mode (the default): every step opens or closes each of the ``2 (N-1)``
    chamber valves for one control period, ``action_space = MultiBinary(2 (N-1))``
    (left chamber of segment j at ``2 j``, right at ``2 j + 1``). Gait mode: the
    action modulates an open-loop square-wave valve gait, ``Box(-1, 1, (2 (N-1) + 1,))``
    (frequency, per-segment bias, per-segment duty). Observations:
    ``Box(-inf, inf, (D,), float32)``; see :attr:`obs_names` and
    :attr:`observation_structure`.

    The step info is flat, one number a key (as vector infos batch them): the
    weighted reward terms ``info["reward_progress"]``, ``["reward_lateral"]``,
    ``["reward_heading"]``, ``["reward_switching"]`` and ``["reward_goal"]``
    sum to the reward, and ``info["numerical_failure"]`` flags a numerical
    failure (reward 0). The episode is truncated after ``episode_seconds`` (the
    registered ids' ``max_episode_steps`` is that length, so ``gym.make``'s
    TimeLimit truncates at the same step) and terminated by leaving the arena
    (if the scene has one) or by a numerical failure.

    Args:
        task: the task (a scene keyword, see below).
        scene: a preset name (``"straight"``, ``"goal"``, ``"speed"``,
            ``"straight_gait"``), a path to a TOML scene file, or TOML text. None:
            the preset named after ``task``.
        render_mode: None, ``"rgb_array"`` (``render()`` returns the image) or
            ``"human"`` (a pygame window, the human extra).
        action_space_type: ``"multibinary"`` (valve actions as ``MultiBinary``)
            or ``"multidiscrete"`` (the same actions as ``MultiDiscrete([2] * A)``,
            for libraries without MultiBinary); gait mode has a Box either way.
        num_threads: core threads (None: 1, a single snake is stepped serially).
        width, height: size of the rendered image in pixels.
        **scene_kwargs: the other scene keywords. Each of them (and ``task``)
            overrides one scene key; None or left out keeps the scene's value
            (the table :data:`softsnake.envs.base.SCENE_KEYWORDS`):

            <scene keywords>

    Bad values raise ``ValueError`` (or ``TypeError`` for a wrong type) naming the
    field; an unknown keyword raises ``TypeError``.

    Pickling (and ``copy.deepcopy``) rebuilds the environment from its constructor
    arguments (the scene is carried as resolved TOML text): the physical state,
    the episode in progress and the random streams are *not* carried over; call
    ``reset(seed=...)`` on the copy.

    After an episode ends, the core has already started the next one; as
    Gymnasium requires, ``step`` returns the ended episode's last observation and
    the caller calls ``reset()``, which (without a seed) returns the first
    observation of that already started episode. A numerically failed episode
    has no finite last state: its last observation is that of the new episode.
    """

    #: ``"human"`` shows each step in a pygame window (the human extra) at
    #: ``render_fps``, the control rate; ``"rgb_array"`` returns the images.
    metadata: dict[str, Any] = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str | None = None,
        scene: SceneArg = None,
        *,
        render_mode: str | None = None,
        action_space_type: str = "multibinary",
        num_threads: int | None = None,
        width: int = 480,
        height: int = 480,
        **scene_kwargs: Any,
    ) -> None:
        check_scene_keywords("SoftSnakeEnv", scene_kwargs)
        scene_kwargs = dict(task=task, **scene_kwargs)
        self._build(1, scene, 1 if num_threads is None else num_threads, render_mode, width, height, scene_kwargs)
        self._init_kwargs: dict[str, Any] = dict(
            scene_kwargs,
            scene=self._scene_text,
            render_mode=render_mode,
            action_space_type=action_space_type,
            num_threads=num_threads,
            width=width,
            height=height,
        )
        self.action_space, self.observation_space = make_spaces(self._batch, action_space_type)
        self._pending = False  # the core started the next episode; reset() returns it

    # ---- Gymnasium API ---------------------------------------------------------------------
    @serialized
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Starts an episode; returns ``(obs, info)`` with ``info = {}``.

        ``seed`` reseeds the snake's random stream (the randomised model, the
        target, sensor noise) and ``np_random``. Without a seed the stream goes
        on; the very first reset without a seed draws one from ``np_random``
        (so from entropy). No options are defined (None or ``{}``).
        """
        _check_options(options)
        if seed is not None:
            if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
                # one seed, not the list the batch's reset also takes: the core's
                # check of one seed refuses it by name
                self._batch.reset_one(0, seed=seed)
            obs = self._batch.reset(seed=seed)  # the core checks the seed: an int in [0, 2**63)
            super().reset(seed=int(seed))
            self._seeded = True
        elif not self._seeded:
            super().reset()
            obs = self._batch.reset(seed=int(self.np_random.integers(0, 2**63)))
            self._seeded = True
        elif not self._pending:
            obs = self._batch.reset()
        else:
            obs = self._pending_obs
        self._pending = False
        self._needs_reset = False
        if self._tracker is not None:
            self._tracker.restart(self._batch, 0)
        if self.render_mode == "human":
            self.render()
        return obs[0], {}

    @serialized
    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period. Returns ``(obs, reward, terminated, truncated, info)``
        with the weighted reward terms ``info["reward_<term>"]`` (summing to the
        reward) and ``info["numerical_failure"]``. At an episode end ``obs`` is the
        ended episode's last observation."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("SoftSnakeEnv: call reset() before step()")
        # the core checks the action (shape (A,), 0/1 or [-1, 1]) and names a bad entry
        obs, reward, terminated_, truncated_, final_obs, terms, failure = self._batch.step(action, single=True)
        terminated = bool(terminated_[0])
        truncated = bool(truncated_[0])
        info = step_info(terms[0], failure[0])
        if terminated or truncated:
            self._pending = True  # the core started the next episode; reset() returns it
            self._pending_obs = obs
            obs = final_obs
            if self._tracker is not None:
                self._tracker.advance(self._batch, 0, ended=True)
        else:
            self._pending = False
            if self._tracker is not None:
                self._tracker.advance(self._batch, 0)
        if self.render_mode == "human":
            self.render()
        return obs[0], float(reward[0]), terminated, truncated, info

    @serialized
    def render(self) -> np.ndarray | None:
        """An (height, width, 3) uint8 image (render_mode ``"rgb_array"``): the body,
        its CoM trail, the target line or goal, a grid; the camera follows the CoM.
        After an episode end it shows the episode's final state (kept by the core,
        which has already reset the snake). With ``"human"`` the image goes to a
        pygame window (``reset`` and ``step`` call this, as Gymnasium's
        environments do) and None is returned. None (with a warning) without a
        render mode."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'You can specify the render_mode at initialization, e.g. SoftSnakeEnv(render_mode="rgb_array")'
            )
            return None
        if self._window is not None:
            self._window.show(self._frame(0))
            return None
        return self._frame(0)

    @serialized
    def close(self) -> None:
        """Drops the renderer and closes the batch (later steps raise
        RuntimeError); safe to call twice."""
        self._close_batch()

    def __repr__(self) -> str:
        return f"SoftSnakeEnv(task={self.task!r}, action_mode={self.action_mode!r})"


@document_scene_keywords
class SoftSnakeVectorEnv(_SnakeBase, VectorEnv):
    """B soft snakes stepped together in Rust: a ``gymnasium.vector.VectorEnv``.

    Takes the keywords of :class:`SoftSnakeEnv` plus ``num_envs``,
    ``autoreset_mode``, ``max_episode_steps`` and ``spin_wait``. Every mode gives
    exactly what ``gymnasium.vector.SyncVectorEnv(..., autoreset_mode=mode)`` of
    :class:`SoftSnakeEnv` gives, bit for bit, at native speed.

    Args:
        num_envs: number of snakes B.
        task, scene: as :class:`SoftSnakeEnv`.
        autoreset_mode: a ``gymnasium.vector.AutoresetMode`` (or its value),
            also in ``metadata["autoreset_mode"]`` and :attr:`autoreset_mode`:

            - ``NEXT_STEP`` (the default, Gymnasium's): the step that ends an
              episode returns its last observation; the next step of that
              environment ignores its action and returns the first observation
              of the next episode with reward 0, neither flag set and no info.
            - ``SAME_STEP``: the step that ends an episode already returns the
              next episode's first observation; ``infos["final_obs"]`` (an
              object array, None elsewhere, as SyncVectorEnv has it) holds the
              last observation and ``infos["final_info"]`` the step info, masked
              by ``infos["_final_obs"]`` and ``infos["_final_info"]``; the
              top-level step info holds the other environments'.
            - ``DISABLED``: nothing resets by itself; after an episode end, reset
              the ended environments with ``reset(options={"reset_mask": mask})``
              (stepping one before raises ``ValueError``).
        max_episode_steps: Gymnasium's TimeLimit, in steps: every episode is
            truncated after at most this many steps (it never lengthens the
            scene's ``episode_seconds``). ``gym.make_vec`` passes the id's own
            (the scene's episode length), so that the truncations are those of
            ``vectorization_mode="sync"``. None: the scene's length only.
        action_space_type: ``"multibinary"`` or ``"multidiscrete"`` (valve
            actions as ``MultiDiscrete([2] * A)`` for libraries without
            MultiBinary, e.g. skrl; the core takes them as they are).
        render_mode: None or ``"rgb_array"`` (``render()`` returns a tuple of B frames).
        num_threads: core threads (None: all cores; results are bit-identical for any count).
        spin_wait: keep the core's helper threads spinning for 2 ms after a step
            instead of sleeping (as :class:`softsnake.sb3.SoftSnakeVecEnv`).
        width, height: size of one rendered image.
        **scene_kwargs: the scene keywords of :class:`SoftSnakeEnv`:

            <scene keywords>

    Infos follow Gymnasium's vector convention, flat: ``infos["reward_progress"]``
    ... ``infos["reward_goal"]`` (float64 arrays of the weighted terms) and
    ``infos["numerical_failure"]`` (bool), each with its mask
    ``infos["_reward_progress"]`` ... (the environments that have the info this
    step); ``reset`` returns ``{}``. After a numerical failure the new episode's
    first observation stands for the last one: the failed state has none.

    ``reset(seed=s)`` seeds environment i with ``s + i``; ``seed`` may also be a list
    (one int or None per environment). ``reset(options={"reset_mask": mask})``
    resets only the masked environments. :meth:`call`, :meth:`get_attr` and
    :meth:`set_attr` work as SyncVectorEnv's: ``call("render")`` gives a tuple of
    frames; the snakes share one Python object, so other attributes are this
    object's, once per environment.
    """

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "render_fps": 20,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        task: str | None = None,
        scene: SceneArg = None,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        action_space_type: str = "multibinary",
        render_mode: str | None = None,
        num_threads: int | None = None,
        spin_wait: bool = False,
        width: int = 480,
        height: int = 480,
        **scene_kwargs: Any,
    ) -> None:
        check_scene_keywords("SoftSnakeVectorEnv", scene_kwargs)
        scene_kwargs = dict(task=task, **scene_kwargs)
        if not isinstance(spin_wait, bool):
            raise TypeError(f"spin_wait must be a bool, got {type(spin_wait).__name__}")
        # the core checks the mode (by its value) and the limit
        mode = autoreset_mode.value if isinstance(autoreset_mode, AutoresetMode) else autoreset_mode
        if not isinstance(mode, str):
            raise TypeError(f"autoreset_mode must be a gymnasium.vector.AutoresetMode, got {type(mode).__name__}")
        self._build(
            num_envs,
            scene,
            num_threads,
            render_mode,
            width,
            height,
            scene_kwargs,
            autoreset_mode=mode,
            max_episode_steps=max_episode_steps,
        )
        self._batch.spin_wait = spin_wait
        self.autoreset_mode = AutoresetMode(self._batch.autoreset_mode)
        self._init_kwargs: dict[str, Any] = dict(
            scene_kwargs,
            num_envs=num_envs,
            scene=self._scene_text,
            autoreset_mode=self.autoreset_mode,
            max_episode_steps=max_episode_steps,
            action_space_type=action_space_type,
            render_mode=render_mode,
            num_threads=num_threads,
            spin_wait=spin_wait,
            width=width,
            height=height,
        )
        self.num_envs = self._batch.num_envs
        self.metadata["autoreset_mode"] = self.autoreset_mode
        self.single_action_space, self.single_observation_space = make_spaces(self._batch, action_space_type)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        # the environments whose episode ended in the latest step (next-step: the
        # next step resets them)
        self._ended = np.zeros(self.num_envs, dtype=np.bool_)

    @property
    def max_episode_steps(self) -> int | None:
        """The TimeLimit in steps (None: the scene's episode length only)."""
        return self._batch.max_episode_steps

    @serialized
    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets every environment (or those of ``options["reset_mask"]``, a bool
        array of shape (num_envs,)); returns ``(obs, {})``. ``seed``: None (the
        streams go on; the first reset draws a seed from ``np_random``), an int
        (environment i gets ``seed + i``) or a list of num_envs ints or Nones."""
        _check_options(options, ("reset_mask",))
        n = self.num_envs
        mask = None
        if options is not None and "reset_mask" in options:
            mask = options["reset_mask"]
            if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_:
                raise TypeError("options['reset_mask'] must be a numpy bool array")
            if mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must have shape ({n},), got {mask.shape}")
            if not mask.any():
                raise ValueError("options['reset_mask'] must select at least one environment")
        # the core checks the seeds (ints in [0, 2**63), one per environment in
        # a list) and reseeds environment i from seed + i for an int
        core_seed: Any = seed
        if seed is None and not self._seeded:
            core_seed = int(self.np_random.integers(0, 2**63))
        obs = self._batch.reset(seed=core_seed, mask=mask)
        if isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
        self._seeded = self._seeded or core_seed is not None
        self._needs_reset = False
        if mask is None:
            self._ended[:] = False
        else:
            self._ended[mask] = False
        if self._tracker is not None:
            for i in range(n):
                if mask is None or mask[i]:
                    self._tracker.restart(self._batch, i)
        return obs, {}

    @serialized
    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every environment; returns ``(obs, rewards, terminations,
        truncations, infos)`` (float64 rewards, bool flags; autoreset as
        :attr:`autoreset_mode` says)."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("SoftSnakeVectorEnv: call reset() before step()")
        # the core checks the actions (shape (B, A), 0/1 or [-1, 1]) and names a bad
        # entry; next-step: it resets the environments that ended in the latest step
        obs, reward, terminated, truncated, final_obs_rows, terms32, failure = self._batch.step(actions)
        done = terminated | truncated
        restarted = self._ended.copy() if self.autoreset_mode == AutoresetMode.NEXT_STEP else np.zeros_like(done)
        terms = terms32.astype(np.float64)
        infos: dict[str, Any] = {}
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            live = ~done
            if live.any():
                infos.update(_batched_info(terms, failure, live))
            if done.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = final_obs_rows[i].copy()
                infos["final_obs"] = final_obs
                infos["_final_obs"] = done.copy()
                infos["final_info"] = _batched_info(terms, failure, done)
                infos["_final_info"] = done.copy()
            restarted = done
        elif not restarted.all():
            infos.update(_batched_info(terms, failure, ~restarted))
        self._ended = done
        if self._tracker is not None:
            for i in range(self.num_envs):
                if restarted[i]:
                    self._tracker.restart(self._batch, i)
                else:
                    self._tracker.advance(self._batch, i)
        return obs, reward.astype(np.float64), terminated, truncated, infos

    @serialized
    def render(self) -> tuple[np.ndarray, ...] | None:
        """One (height, width, 3) uint8 frame per environment (render_mode
        ``"rgb_array"``); None with a warning otherwise."""
        if self.render_mode is None:
            gym.logger.warn("You are calling render method without specifying any render mode.")
            return None
        return tuple(self._frame(i) for i in range(self.num_envs))

    # ---- the sub-environments' attributes (SyncVectorEnv's call, get_attr, set_attr) -------
    @serialized
    def call(self, name: str, *args: Any, **kwargs: Any) -> tuple[Any, ...]:
        """Calls method ``name`` of every sub-environment, or reads its attribute,
        and returns one result per environment (as SyncVectorEnv does).

        Per environment: ``render`` (its frame; None without a render mode),
        ``render_state`` (a dict of what a renderer draws) and ``env_model_toml``
        (the episode's randomised model as TOML); ``action_space`` and
        ``observation_space`` are the single spaces. Any other name is an
        attribute shared by all snakes (``task``, ``episode_steps``,
        ``obs_names``, ...): its value once per environment. A shared method
        (``step``, ``reset``, ...) would act on every snake at once, so it is
        refused with ``AttributeError``; call it on the vector environment."""
        n = self.num_envs
        if name == "render":
            if self.render_mode is None:
                gym.logger.warn("You are calling render method without specifying any render mode.")
                return (None,) * n
            return tuple(self._frame(i) for i in range(n))
        if name in ("render_state", "env_model_toml"):
            method = getattr(self._batch, name)
            return tuple(method(i, *args, **kwargs) for i in range(n))
        if name in ("action_space", "observation_space"):
            return (getattr(self, f"single_{name}"),) * n
        value = getattr(self, name)
        if callable(value):
            raise AttributeError(
                f"SoftSnakeVectorEnv.call({name!r}): the snakes share one object, so {name} would run once per "
                "environment on all of them; per-environment methods are render, render_state and env_model_toml"
            )
        return (value,) * n

    def get_attr(self, name: str) -> tuple[Any, ...]:
        """Attribute ``name`` of every sub-environment (as :meth:`call`)."""
        return self.call(name)

    @serialized
    def set_attr(self, name: str, values: Any) -> None:
        """Sets attribute ``name`` of the sub-environments: ``values`` is one value
        for all, or a list or tuple of num_envs values (as SyncVectorEnv takes it).
        The snakes share one object, so the values must be equal (``ValueError``
        otherwise)."""
        if not isinstance(values, (list, tuple)):
            values = [values] * self.num_envs
        if len(values) != self.num_envs:
            raise ValueError(
                "Values must be a list or tuple with length equal to the number of environments. "
                f"Got `{len(values)}` values for {self.num_envs} environments."
            )
        first = values[0]
        if any(v is not first and v != first for v in values[1:]):
            raise ValueError(
                f"SoftSnakeVectorEnv.set_attr({name!r}): the snakes share one object; give one value for all "
                "environments"
            )
        setattr(self, name, first)

    @serialized
    def close_extras(self, **kwargs: Any) -> None:
        """Drops the renderer and closes the batch (stopping its helper threads;
        later steps raise RuntimeError)."""
        self._close_batch()


def _batched_info(terms: np.ndarray, failure: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """The step info (:func:`~softsnake.envs.base.step_info`) of the environments
    in ``mask``, batched as Gymnasium's ``VectorEnv._add_info`` batches it: one
    array per key (float64 terms, bool failures; zeros and False outside the
    mask) with its ``_key`` mask."""
    infos: dict[str, Any] = {}
    for k, name in enumerate(INFO_KEYS[:-1]):
        infos[name] = np.where(mask, terms[:, k], 0.0)
        infos[f"_{name}"] = mask.copy()
    infos["numerical_failure"] = failure & mask
    infos["_numerical_failure"] = mask.copy()
    return infos
