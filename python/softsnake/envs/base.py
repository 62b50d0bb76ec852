"""The building blocks of the soft-snake environments over
:class:`softsnake._core.BatchEnv`, public for every front that steps a batch:
the Gymnasium environments (:mod:`softsnake.envs.soft_snake`), the SB3
``VecEnv`` (:mod:`softsnake.sb3`) and the training scripts (``training/``).

- scenes: :data:`PRESETS_DIR`, :func:`available_presets`, :func:`resolve_scene`;
- the constructor keywords that override scene keys: :func:`scene_overrides`,
  :data:`SCENE_KEYWORDS`;
- building a batch and stepping it: :func:`make_batch`, :class:`StepBuffers`,
  :func:`check_actions`, :data:`SEED_MASK`;
- what a batch looks like: :data:`REWARD_TERMS`, :func:`observation_structure`,
  :func:`make_spaces`;
- rendering: :class:`RenderTracker`, :func:`make_renderer`, :func:`render_frame`,
  :func:`scene_goal_radius`.
"""

from __future__ import annotations

import numbers
import os
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from .._core import BatchEnv, SnakeModel
from .rendering import SnakeRenderer

__all__ = [
    "ACTION_MODES",
    "PRESETS_DIR",
    "REWARD_TERMS",
    "SCENE_KEYWORDS",
    "SEED_MASK",
    "TASKS",
    "RenderTracker",
    "StepBuffers",
    "available_presets",
    "check_actions",
    "make_batch",
    "make_renderer",
    "make_spaces",
    "observation_structure",
    "render_frame",
    "resolve_scene",
    "scene_goal_radius",
    "scene_overrides",
]

#: Folder of the scene presets (``<name>.toml``).
PRESETS_DIR = Path(__file__).resolve().parent / "presets"

#: Names of the reward terms, in the order of the ``terms`` array.
REWARD_TERMS: tuple[str, ...] = tuple(BatchEnv.reward_terms())

#: Seeds are taken modulo 2**64 (the core's streams are u64).
SEED_MASK = (1 << 64) - 1
#: Longest CoM trail a :class:`RenderTracker` keeps, in steps.
TRAIL_MAX = 20_000

#: Tasks of the core.
TASKS = ("straight", "goal", "speed")
#: Action modes of the core.
ACTION_MODES = ("valves", "gait")

_FLOAT_TASK_KEYS = (
    "progress_weight",
    "lateral_weight",
    "heading_weight",
    "switch_weight",
    "goal_bonus",
    "goal_angle",
    "goal_radius",
    "target_heading_range",
)

#: Every keyword that :func:`scene_overrides` accepts (the constructor keywords
#: of the environments that shape the scene).
SCENE_KEYWORDS: tuple[str, ...] = (
    "task",
    "randomize",
    "action_mode",
    "control_period",
    "episode_seconds",
    *_FLOAT_TASK_KEYS[:5],
    "goal_distance",
    *_FLOAT_TASK_KEYS[5:],
    "overrides",
)

# observation entry name -> observation group (the core's OBS_GROUPS)
_GROUP_OF_NAME = {
    "v_forward": "velocity",
    "v_lateral": "velocity",
    "heading_rate": "heading_rate",
    "sin_heading_error": "heading_error",
    "cos_heading_error": "heading_error",
    "lateral_offset": "lateral_offset",
    "goal_distance": "goal_distance",
    "sin_clock": "clock",
    "cos_clock": "clock",
}


def available_presets() -> list[str]:
    """Names of the scene presets shipped in ``softsnake/envs/presets`` (without
    ``.toml``; the ``model_*`` files are model presets, not scenes)."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml") if not p.stem.startswith("model_"))


def resolve_scene(scene: str | os.PathLike[str] | None, task: str | None = None) -> tuple[str, str]:
    """Turns a ``scene`` argument into ``(toml_text, description)``.

    ``scene`` is a preset name (``"straight"``, ``"goal"``, ``"speed"``,
    ``"straight_gait"``), a path to a TOML file, or TOML text. ``None`` picks the
    preset named after ``task`` (``"straight"`` when ``task`` is None too).
    ``description`` names the source for error messages.
    """
    if scene is None:
        name = task if task is not None else "straight"
        if name not in TASKS:
            raise ValueError(f"task must be one of {list(TASKS)}, got {name!r}")
        path = PRESETS_DIR / f"{name}.toml"
        return path.read_text(), f"preset {name!r}"
    if isinstance(scene, os.PathLike):
        path = Path(scene)
        if not path.is_file():
            raise FileNotFoundError(f"scene file {str(path)!r} does not exist")
        return path.read_text(), f"scene file {str(path)!r}"
    if not isinstance(scene, str):
        raise TypeError(f"scene must be a preset name, a path or TOML text, got {type(scene).__name__}")
    stripped = scene.strip()
    if stripped in available_presets():
        return (PRESETS_DIR / f"{stripped}.toml").read_text(), f"preset {stripped!r}"
    if stripped == "":
        return "", "the default scene"
    if "\n" not in stripped:
        path = Path(stripped).expanduser()
        try:
            is_file = path.is_file()
        except (OSError, ValueError):  # e.g. a long line of TOML is no file name
            is_file = False
        if is_file:
            return path.read_text(), f"scene file {stripped!r}"
        # one line without '=' or a table header is a name or a path
        if "=" not in stripped and "[" not in stripped:
            raise ValueError(
                f"scene {stripped!r} is neither a preset ({', '.join(available_presets())}) nor an existing TOML file"
            )
    return scene, "scene TOML text"


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} ({value!r})")
    return float(value)


def scene_overrides(
    *,
    task: str | None = None,
    randomize: bool | None = None,
    action_mode: str | None = None,
    control_period: float | None = None,
    episode_seconds: float | None = None,
    progress_weight: float | None = None,
    lateral_weight: float | None = None,
    heading_weight: float | None = None,
    switch_weight: float | None = None,
    goal_bonus: float | None = None,
    goal_distance: float | tuple[float, float] | None = None,
    goal_angle: float | None = None,
    goal_radius: float | None = None,
    target_heading_range: float | None = None,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Maps the environments' keyword arguments onto dotted scene keys (in the
    style of Gymnasium's MuJoCo environments, each keyword is one parameter).

    A keyword left at None keeps the scene's value. ``overrides`` adds any other
    dotted scene keys (``{"arena.radius": 1.0, "sensor_noise.kappa": 0.5}``)
    and is applied last. Types are checked here; ranges are checked by the core,
    whose ``ValueError`` names the field.
    """
    out: dict[str, Any] = {}
    if task is not None:
        if task not in TASKS:
            raise ValueError(f"task must be one of {list(TASKS)}, got {task!r}")
        out["task.kind"] = task
    if randomize is not None:
        if not isinstance(randomize, (bool, np.bool_)):
            raise TypeError(f"randomize must be a bool, got {type(randomize).__name__}")
        out["randomize.enabled"] = bool(randomize)
    if action_mode is not None:
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {list(ACTION_MODES)}, got {action_mode!r}")
        out["action_mode"] = action_mode
    if control_period is not None:
        out["control_period"] = _real("control_period", control_period)
    if episode_seconds is not None:
        out["episode_seconds"] = _real("episode_seconds", episode_seconds)
    values = {
        "progress_weight": progress_weight,
        "lateral_weight": lateral_weight,
        "heading_weight": heading_weight,
        "switch_weight": switch_weight,
        "goal_bonus": goal_bonus,
        "goal_angle": goal_angle,
        "goal_radius": goal_radius,
        "target_heading_range": target_heading_range,
    }
    for key, value in values.items():
        if value is not None:
            out[f"task.{key}"] = _real(key, value)
    if goal_distance is not None:
        if isinstance(goal_distance, numbers.Real) and not isinstance(goal_distance, bool):
            d = float(goal_distance)
            out["task.goal_distance"] = [d, d]
        else:
            try:
                lo, hi = goal_distance  # type: ignore[misc]
            except (TypeError, ValueError):
                raise TypeError(
                    f"goal_distance must be a number or a (min, max) pair in body lengths, got {goal_distance!r}"
                ) from None
            out["task.goal_distance"] = [_real("goal_distance[0]", lo), _real("goal_distance[1]", hi)]
    if overrides is not None:
        if not isinstance(overrides, dict):
            raise TypeError(f"overrides must be a dict of dotted scene keys, got {type(overrides).__name__}")
        for key, value in overrides.items():
            if not isinstance(key, str) or not key:
                raise TypeError(f"overrides keys must be dotted scene keys (str), got {key!r}")
            out[key] = value.item() if isinstance(value, np.generic) else value
    return out


def make_batch(
    num_envs: int,
    seed: int,
    scene: str | os.PathLike[str] | None,
    num_threads: int | None,
    scene_kwargs: dict[str, Any],
) -> tuple[BatchEnv, str, dict[str, Any]]:
    """Builds the core batch. Returns ``(batch, scene_text, overrides)``; the
    core's errors are re-raised with the scene's source in front."""
    text, source = resolve_scene(scene, scene_kwargs.get("task"))
    overrides = scene_overrides(**scene_kwargs)
    if isinstance(num_envs, bool) or not isinstance(num_envs, numbers.Integral):
        raise TypeError(f"num_envs must be an int, got {type(num_envs).__name__}")
    if num_threads is not None and (isinstance(num_threads, bool) or not isinstance(num_threads, numbers.Integral)):
        raise TypeError(f"num_threads must be an int or None, got {type(num_threads).__name__}")
    try:
        batch = BatchEnv(int(num_envs), seed=int(seed), scene=text, num_threads=num_threads, overrides=overrides)
    except ValueError as e:
        raise ValueError(f"{source}: {e}") from None
    return batch, text, overrides


def observation_structure(obs_names: list[str]) -> dict[str, slice]:
    """The observation groups and where they sit: ``{group: slice}``, in order
    (``obs[structure["kappa"]]`` are the curvatures)."""
    out: dict[str, slice] = {}
    start = 0
    current = None
    for k, name in enumerate(obs_names):
        if name in _GROUP_OF_NAME:
            group = _GROUP_OF_NAME[name]
        elif name.startswith("kappa_dot_"):
            group = "kappa_dot"
        elif name.startswith("kappa_"):
            group = "kappa"
        elif name.startswith("valve_"):
            group = "valves"
        else:  # a name the core added later: its own group
            group = name
        if group != current:
            if current is not None:
                out[current] = slice(start, k)
            current, start = group, k
    if current is not None:
        out[current] = slice(start, len(obs_names))
    return out


def _where(index: tuple[int, ...]) -> str:
    return "[" + ", ".join(str(i) for i in index) + "]"


def check_actions(
    actions: Any, action_mode: str, shape: tuple[int, ...], out: np.ndarray, name: str = "action"
) -> None:
    """Checks ``actions`` once and copies them into ``out`` (uint8 for valves,
    float32 for the gait mode, C-contiguous, of ``shape``).

    Raises TypeError for a dtype that is not numeric (strings, complex, objects;
    booleans in gait mode) and ValueError for a wrong shape, a valve value other
    than 0/1, a gait value outside [-1, 1] or NaN; the message names the entry.
    """
    a = np.asarray(actions)
    kind = a.dtype.kind
    if kind not in "biuf":
        raise TypeError(
            f"{name} must be a numeric array ({'0/1 valve states' if action_mode == 'valves' else 'floats'}), "
            f"got dtype {a.dtype}"
        )
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if action_mode == "valves":
        if kind == "b":
            np.copyto(out, a, casting="unsafe")
            return
        bad = (a != 0) & (a != 1)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{name}{_where(idx)} = {a[idx].item()!r}: a valve action must be 0 (closed) or 1 (open)")
        np.copyto(out, a, casting="unsafe")
    else:
        if kind == "b":
            raise TypeError(f"{name} must be a float array in [-1, 1] in gait mode, got dtype bool")
        if kind == "f":
            nan = np.isnan(a)
            if nan.any():
                idx = tuple(int(i) for i in np.argwhere(nan)[0])
                raise ValueError(f"{name}{_where(idx)} is NaN: gait actions must be finite numbers in [-1, 1]")
        bad = (a < -1) | (a > 1)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"{name}{_where(idx)} = {a[idx].item()!r} is outside [-1, 1]")
        np.copyto(out, a, casting="unsafe")


class StepBuffers:
    """The arrays :meth:`BatchEnv.step` writes into (reused every step)."""

    def __init__(self, batch: BatchEnv) -> None:
        b, d, a = batch.num_envs, batch.obs_dim, batch.action_dim
        self.obs = np.zeros((b, d), np.float32)
        self.reward = np.zeros(b, np.float32)
        self.terminated = np.zeros(b, np.uint8)
        self.truncated = np.zeros(b, np.uint8)
        self.final_obs = np.zeros((b, d), np.float32)
        self.terms = np.zeros((b, len(REWARD_TERMS)), np.float32)
        self.failure = np.zeros(b, np.uint8)
        self.actions = np.zeros((b, a), np.uint8 if batch.action_mode == "valves" else np.float32)

    def step(self, batch: BatchEnv) -> None:
        """Steps ``batch`` with ``self.actions`` (already checked)."""
        batch.step(
            self.actions,
            self.obs,
            self.reward,
            self.terminated,
            self.truncated,
            self.final_obs,
            self.terms,
            self.failure,
        )


def make_spaces(batch: BatchEnv) -> tuple[spaces.Space, spaces.Box]:
    """``(action_space, observation_space)`` of one snake of ``batch``:
    ``MultiBinary(A)`` in valve mode, ``Box(-1, 1, (A,))`` in gait mode, and
    ``Box(-inf, inf, (D,), float32)``."""
    if batch.action_mode == "valves":
        action_space: spaces.Space = spaces.MultiBinary(batch.action_dim)
    else:
        action_space = spaces.Box(-1.0, 1.0, (batch.action_dim,), np.float32)
    observation_space = spaces.Box(-np.inf, np.inf, (batch.obs_dim,), np.float32)
    return action_space, observation_space


# ---- rendering ---------------------------------------------------------------------------


class RenderTracker:
    """Per-environment render snapshots and CoM trails (only while rendering)."""

    def __init__(self, n: int) -> None:
        self.snapshots: list[dict[str, Any] | None] = [None] * n
        self.trails: list[deque[tuple[float, float]]] = [deque(maxlen=TRAIL_MAX) for _ in range(n)]

    def restart(self, batch: BatchEnv, i: int) -> None:
        """At the start of environment ``i``'s episode."""
        st = batch.render_state(i)
        self.snapshots[i] = st
        self.trails[i].clear()
        self.trails[i].append(tuple(st["com"]))

    def advance(self, batch: BatchEnv, i: int, ended: bool = False) -> None:
        """After a step; for an ended episode, the final state the core kept."""
        st = batch.final_render_state(i) if ended else None
        if st is None:
            st = batch.render_state(i)
        self.snapshots[i] = st
        self.trails[i].append(tuple(st["com"]))

    def state(self, batch: BatchEnv, i: int) -> dict[str, Any]:
        """The snapshot to draw for environment ``i``."""
        st = self.snapshots[i]
        return st if st is not None else batch.render_state(i)


def scene_goal_radius(scene_toml: str) -> float:
    """``task.goal_radius`` of an effective scene (as the core writes it)."""
    in_task = False
    for line in scene_toml.splitlines():
        line = line.strip()
        if line.startswith("["):
            in_task = line == "[task]"
            continue
        key, _, value = line.partition("=")
        if in_task and key.strip() == "goal_radius":
            return float(value.strip())
    return 0.5


def make_renderer(batch: BatchEnv, width: int, height: int) -> SnakeRenderer:
    """A renderer of ``batch``'s snakes (the model of environment 0, the task and
    the goal radius of the effective scene)."""
    model = SnakeModel.from_toml(batch.env_model_toml(0))
    return SnakeRenderer(
        model,
        batch.task,
        goal_radius=scene_goal_radius(batch.scene_toml),
        width=width,
        height=height,
    )


def render_frame(renderer: SnakeRenderer, batch: BatchEnv, tracker: RenderTracker | None, i: int) -> np.ndarray:
    """The image of environment ``i``: its tracked snapshot and CoM trail, or its
    current state when nothing is tracked."""
    if tracker is not None:
        return renderer.frame(tracker.state(batch, i), tracker.trails[i])
    return renderer.frame(batch.render_state(i))
