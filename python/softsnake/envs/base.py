"""The building blocks of the soft-snake environments over
:class:`softsnake._core.BatchEnv`, public for every front that steps a batch:
the Gymnasium environments (:mod:`softsnake.envs.soft_snake`), the SB3
``VecEnv`` (:mod:`softsnake.sb3`) and the training scripts (``training/``).

- scenes: :data:`PRESETS_DIR`, :func:`available_presets`, :func:`resolve_scene`;
- the constructor keywords that override scene keys, one table of them with
  their scene keys, checks and docs: :data:`SCENE_KEYWORDS`,
  :func:`scene_overrides`, :func:`check_scene_keywords`,
  :func:`document_scene_keywords`;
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
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from gymnasium import spaces

from .._core import BatchEnv, SnakeModel
from .rendering import SnakeRenderer

__all__ = [
    "ACTION_MODES",
    "PRESETS_DIR",
    "REWARD_TERMS",
    "SCENE_KEYWORDS",
    "SCENE_KEYWORDS_MARKER",
    "SEED_MASK",
    "TASKS",
    "RenderTracker",
    "SceneKeyword",
    "StepBuffers",
    "available_presets",
    "check_actions",
    "check_scene_keywords",
    "document_scene_keywords",
    "make_batch",
    "make_renderer",
    "make_spaces",
    "observation_structure",
    "render_frame",
    "resolve_scene",
    "scene_goal_radius",
    "scene_keywords_doc",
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


# ---- the scene keywords ------------------------------------------------------------------


@dataclass(frozen=True)
class SceneKeyword:
    """One constructor keyword of the environments that overrides a scene key
    (an entry of :data:`SCENE_KEYWORDS`)."""

    #: The keyword.
    name: str
    #: The dotted scene key it sets; None for ``overrides``, which sets any keys.
    key: str | None
    #: Checks a value (never None) and returns what the scene key gets; raises
    #: ``TypeError`` for a wrong type and ``ValueError`` for a value outside a set
    #: of choices (ranges are checked by the core, whose ``ValueError`` names the field).
    check: Callable[[str, Any], Any]
    #: The accepted types, for the docs.
    annotation: str
    #: What the keyword does, for the docs.
    doc: str


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} ({value!r})")
    return float(value)


def _one_of(choices: tuple[str, ...]) -> Callable[[str, Any], Any]:
    def check(name: str, value: Any) -> Any:
        if value not in choices:
            raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")
        return value

    return check


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {type(value).__name__}")
    return bool(value)


def _distance_range(name: str, value: Any) -> list[float]:
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        d = float(value)
        return [d, d]
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number or a (min, max) pair in body lengths, got {value!r}") from None
    return [_real(f"{name}[0]", lo), _real(f"{name}[1]", hi)]


def _dotted_keys(name: str, value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise TypeError(f"{name} must be a dict of dotted scene keys, got {type(value).__name__}")
    out: dict[str, Any] = {}
    for key, v in value.items():
        if not isinstance(key, str) or not key:
            raise TypeError(f"{name} keys must be dotted scene keys (str), got {key!r}")
        out[key] = v.item() if isinstance(v, np.generic) else v
    return out


def _weight(name: str, what: str) -> SceneKeyword:
    return SceneKeyword(name, f"task.{name}", _real, "float", f"weight of the {what} (None: the scene's).")


#: The environments' constructor keywords that override scene keys, each with its
#: scene key, its check and its doc, in the order the overrides are applied
#: (``overrides`` last, so that its keys win). :class:`SoftSnakeEnv`,
#: :class:`SoftSnakeVectorEnv` and :class:`softsnake.sb3.SoftSnakeVecEnv` take
#: all of them (in the style of Gymnasium's MuJoCo environments, each keyword is
#: one parameter); a keyword left at None keeps the scene's value.
SCENE_KEYWORDS: dict[str, SceneKeyword] = {
    kw.name: kw
    for kw in (
        SceneKeyword(
            "task",
            "task.kind",
            _one_of(TASKS),
            "str",
            '``"straight"`` (hold a heading: the drift-correction task), ``"goal"`` or ``"speed"``. '
            'None: the scene\'s own task; with no scene, ``"straight"`` (and the preset of the task).',
        ),
        SceneKeyword(
            "randomize",
            "randomize.enabled",
            _flag,
            "bool",
            "per-episode domain randomisation of the fabrication non-uniformities "
            "(None: the scene's value; the presets: True).",
        ),
        SceneKeyword(
            "action_mode",
            "action_mode",
            _one_of(ACTION_MODES),
            "str",
            '``"valves"`` (MultiBinary) or ``"gait"`` (Box in [-1, 1]; None: the scene\'s).',
        ),
        SceneKeyword("control_period", "control_period", _real, "float", "seconds per step (None: the scene's, 0.05)."),
        SceneKeyword(
            "episode_seconds", "episode_seconds", _real, "float", "episode length in seconds (None: the scene's, 30)."
        ),
        _weight("progress_weight", "progress term"),
        _weight("lateral_weight", "lateral-offset term"),
        _weight("heading_weight", "heading-error term"),
        _weight("switch_weight", "valve-switching term"),
        SceneKeyword("goal_bonus", "task.goal_bonus", _real, "float", "reward of a reached goal (None: the scene's)."),
        SceneKeyword("goal_angle", "task.goal_angle", _real, "float", "largest goal angle off the start heading, rad."),
        SceneKeyword(
            "goal_radius", "task.goal_radius", _real, "float", "a goal is reached within this many body lengths."
        ),
        SceneKeyword(
            "target_heading_range",
            "task.target_heading_range",
            _real,
            "float",
            "straight task: random target heading in +- this, rad.",
        ),
        SceneKeyword(
            "goal_distance",
            "task.goal_distance",
            _distance_range,
            "float | tuple[float, float]",
            "``(min, max)`` distance of random goals in body lengths (a number: both).",
        ),
        SceneKeyword(
            "overrides",
            None,
            _dotted_keys,
            "dict[str, Any]",
            'any other dotted scene keys, e.g. ``{"arena.radius": 1.0, "sensor_noise.kappa": 0.5}``.',
        ),
    )
}


def check_scene_keywords(owner: str, scene_kwargs: Mapping[str, Any], explicit: tuple[str, ...] = ("task",)) -> None:
    """Raises ``TypeError`` naming the keywords of ``scene_kwargs`` that are not in
    :data:`SCENE_KEYWORDS` (or are among ``owner``'s ``explicit`` parameters) and
    listing the allowed ones."""
    allowed = [k for k in SCENE_KEYWORDS if k not in explicit]
    unknown = sorted(k for k in scene_kwargs if k not in allowed)
    if unknown:
        raise TypeError(f"{owner} got unexpected keyword argument(s) {unknown}; scene keywords are {allowed}")


def scene_keywords_doc() -> str:
    """The docs of :data:`SCENE_KEYWORDS`, one ``name (type): doc`` item a line."""
    return "\n".join(f"- ``{kw.name}`` ({kw.annotation}): {kw.doc}" for kw in SCENE_KEYWORDS.values())


#: The line of a docstring that :func:`document_scene_keywords` replaces.
SCENE_KEYWORDS_MARKER = "<scene keywords>"


def document_scene_keywords(cls: type) -> type:
    """Class decorator: puts :func:`scene_keywords_doc` (indented as the marker
    line) where the class docstring has the line :data:`SCENE_KEYWORDS_MARKER`."""
    if cls.__doc__:  # None under python -OO
        lines = []
        for line in cls.__doc__.splitlines():
            if line.strip() == SCENE_KEYWORDS_MARKER:
                indent = line[: len(line) - len(line.lstrip())]
                lines += [indent + item for item in scene_keywords_doc().splitlines()]
            else:
                lines.append(line)
        cls.__doc__ = "\n".join(lines)
    return cls


def scene_overrides(**scene_kwargs: Any) -> dict[str, Any]:
    """Maps the keywords of :data:`SCENE_KEYWORDS` onto dotted scene keys.

    A keyword left at None keeps the scene's value. ``overrides`` adds any other
    dotted scene keys (``{"arena.radius": 1.0, "sensor_noise.kappa": 0.5}``)
    and is applied last. Types are checked here (an unknown keyword raises
    ``TypeError``); ranges are checked by the core, whose ``ValueError`` names
    the field.
    """
    check_scene_keywords("scene_overrides()", scene_kwargs, explicit=())
    out: dict[str, Any] = {}
    for name, kw in SCENE_KEYWORDS.items():
        value = scene_kwargs.get(name)
        if value is None:
            continue
        checked = kw.check(name, value)
        if kw.key is None:
            out.update(checked)
        else:
            out[kw.key] = checked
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
