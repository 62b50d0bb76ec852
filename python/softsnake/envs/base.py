"""The building blocks of the soft-snake environments over
:class:`softsnake._core.BatchEnv`, public for every front that steps a batch:
the Gymnasium environments (:mod:`softsnake.envs.soft_snake`), the SB3
``VecEnv`` (:mod:`softsnake.sb3`) and the training scripts (``training/``).

- scenes: :func:`available_presets` (the registered environments' scenes,
  compiled into the core from the repository's ``envs/`` folder),
  :func:`resolve_scene`;
- the constructor keywords that override scene keys, one table of them with
  their scene keys, checks and docs: :data:`SCENE_KEYWORDS`,
  :func:`scene_overrides`, :func:`check_scene_keywords`,
  :func:`document_scene_keywords`;
- building a batch: :func:`make_batch` (the batch checks seeds and actions
  itself, and every step returns new arrays);
- what a batch looks like: :data:`REWARD_TERMS`, :func:`observation_structure`,
  :func:`make_spaces` (with :data:`ACTION_SPACE_TYPES` and
  :func:`valves_as_multidiscrete`), the step info's keys (:data:`INFO_KEYS`,
  :func:`step_info`);
- rendering: :class:`RenderTracker`, :func:`make_renderer`, :func:`render_frame`;
- threads: :func:`new_lock` and :func:`serialized`, so that threads sharing an
  environment take turns (and a forked child never waits for its parent's).
"""

from __future__ import annotations

import functools
import numbers
import os
import sys
import threading
import warnings
import weakref
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces

from .._core import BatchEnv, SnakeModel, scene_preset, scene_presets
from .rendering import SnakeRenderer

__all__ = [
    "ACTION_MODES",
    "ACTION_SPACE_TYPES",
    "INFO_KEYS",
    "REWARD_TERMS",
    "SCENE_KEYWORDS",
    "SCENE_KEYWORDS_MARKER",
    "TASKS",
    "RenderTracker",
    "SceneKeyword",
    "available_presets",
    "check_scene_keywords",
    "document_scene_keywords",
    "make_batch",
    "make_renderer",
    "BatchViews",
    "make_spaces",
    "new_lock",
    "serialized",
    "observation_structure",
    "render_frame",
    "resolve_scene",
    "scene_keywords_doc",
    "scene_overrides",
    "step_info",
    "valves_as_multidiscrete",
    "warn_if_torch_competes",
]

#: Names of the reward terms, in the order of the ``terms`` array.
REWARD_TERMS: tuple[str, ...] = tuple(BatchEnv.reward_terms())

#: The keys of a step's info, flat (one number each, so that vector infos batch
#: them into arrays): the weighted reward terms as ``reward_<term>`` (summing to
#: the reward) and ``numerical_failure``.
INFO_KEYS: tuple[str, ...] = (*(f"reward_{t}" for t in REWARD_TERMS), "numerical_failure")

#: The action spaces that valve actions can be offered as (``action_space_type``):
#: ``MultiBinary(A)``, or the same actions as ``MultiDiscrete([2] * A)`` for
#: libraries without MultiBinary (RLlib, skrl). The core takes either as they are.
ACTION_SPACE_TYPES = ("multibinary", "multidiscrete")

#: Longest CoM trail a :class:`RenderTracker` keeps, in steps.
TRAIL_MAX = 20_000

#: Tasks of the core.
TASKS = ("straight", "goal", "speed")
#: Action modes of the core.
ACTION_MODES = ("valves", "gait")
ACTUATORS = ("kinematic", "compliant")

def available_presets() -> list[str]:
    """Names of the scene presets: the registered environments' scenes."""
    return sorted(scene_presets())


def _read_scene_file(path: Path, shown: str) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        byte = f"byte {e.start} is {e.object[e.start]:#04x}"
        raise ValueError(f"scene file {shown!r} is not UTF-8 text (a TOML file): {byte}") from None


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
        return scene_preset(name), f"preset {name!r}"
    if isinstance(scene, os.PathLike):
        path = Path(scene)
        if not path.is_file():
            raise FileNotFoundError(f"scene file {str(path)!r} does not exist")
        return _read_scene_file(path, str(path)), f"scene file {str(path)!r}"
    if not isinstance(scene, str):
        raise TypeError(f"scene must be a preset name, a path or TOML text, got {type(scene).__name__}")
    stripped = scene.strip()
    if stripped in available_presets():
        return scene_preset(stripped), f"preset {stripped!r}"
    if stripped == "":
        return "", "the default scene"
    if "\n" not in stripped:
        path = Path(stripped).expanduser()
        try:
            is_file = path.is_file()
        except (OSError, ValueError):  # e.g. a long line of TOML is no file name
            is_file = False
        if is_file:
            return _read_scene_file(path, stripped), f"scene file {stripped!r}"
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
        if not isinstance(value, str):  # an array would compare element by element
            raise TypeError(f"{name} must be one of {list(choices)}, got {type(value).__name__}")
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
            "actuator",
            "actuator",
            _one_of(ACTUATORS),
            "str",
            '``"kinematic"`` (curvatures follow the pressures) or ``"compliant"`` (segments bent by the '
            "pressure moments against their stiffness and the body's loads; None: the model's).",
        ),
        SceneKeyword(
            "bending_stiffness",
            "bending_stiffness",
            _real,
            "float",
            "a segment's bending stiffness EI, N m^2, read by the compliant actuator (None: the model's).",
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
    """Raises ``TypeError`` naming (as Python does) the keywords of ``scene_kwargs`` that are not in
    :data:`SCENE_KEYWORDS` (or are among ``owner``'s ``explicit`` parameters) and
    listing the allowed ones."""
    allowed = [k for k in SCENE_KEYWORDS if k not in explicit]
    unknown = sorted(k for k in scene_kwargs if k not in allowed)
    if unknown:
        # Python's own wording, which clients match on to drop a keyword they try (torchrl's frameskip)
        names = ", ".join(repr(k) for k in unknown)
        what = "an unexpected keyword argument" if len(unknown) == 1 else "unexpected keyword arguments"
        what = f"{what} {names}"
        raise TypeError(f"{owner} got {what}; scene keywords are {allowed}")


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
    **batch_kwargs: Any,
) -> tuple[BatchEnv, str, dict[str, Any]]:
    """Builds the core batch (``batch_kwargs``: the other arguments of
    :class:`BatchEnv`, ``autoreset_mode`` and ``max_episode_steps``). Returns
    ``(batch, scene_text, overrides)``; the core's errors are re-raised with the
    scene's source in front."""
    task = scene_kwargs.get("task")
    if task is not None and not isinstance(task, str):
        hint = " (an RLlib env_config? RLlib's class convention takes softsnake.rllib.SoftSnakeEnv)"
        hint = hint if isinstance(task, Mapping) else ""
        raise TypeError(f"task must be a str or None, got {type(task).__name__}{hint}")
    text, source = resolve_scene(scene, task)
    overrides = scene_overrides(**scene_kwargs)
    try:
        batch = BatchEnv(num_envs, seed=seed, scene=text, num_threads=num_threads, overrides=overrides, **batch_kwargs)
    except ValueError as e:
        if any(f"`{name}`" in str(e) for name in batch_kwargs):
            raise  # a batch argument, not the scene
        raise ValueError(f"{source}: {e}") from None
    return batch, text, overrides


def observation_structure(batch: BatchEnv) -> dict[str, slice]:
    """The observation groups of ``batch`` and where they sit: ``{group: slice}``,
    in order (``obs[structure["kappa"]]`` are the curvatures), as the core lays
    them out."""
    return {name: slice(start, stop) for name, start, stop in batch.obs_slices}


def valves_as_multidiscrete(space: spaces.Space) -> spaces.MultiDiscrete:
    """The valve actions ``MultiBinary(n)`` as the same ``MultiDiscrete([2] * n)``
    (int64): the view for libraries without MultiBinary. ``TypeError`` for any
    other space."""
    if not isinstance(space, spaces.MultiBinary):
        raise TypeError(f"the action space must be MultiBinary (valve actions), got {space}")
    return spaces.MultiDiscrete(np.full(space.shape, 2, dtype=np.int64))


def make_spaces(batch: BatchEnv, action_space_type: str = "multibinary") -> tuple[spaces.Space, spaces.Box]:
    """``(action_space, observation_space)`` of one snake of ``batch``:
    ``MultiBinary(A)`` in valve mode (``MultiDiscrete([2] * A)`` with
    ``action_space_type="multidiscrete"``, the same values), ``Box(-1, 1, (A,))``
    in gait mode, and ``Box(-inf, inf, (D,), float32)``."""
    if not isinstance(action_space_type, str) or action_space_type not in ACTION_SPACE_TYPES:
        raise ValueError(f"action_space_type must be one of {list(ACTION_SPACE_TYPES)}, got {action_space_type!r}")
    if batch.action_mode == "valves":
        action_space: spaces.Space = spaces.MultiBinary(batch.action_dim)
        if action_space_type == "multidiscrete":
            action_space = valves_as_multidiscrete(action_space)
    elif action_space_type != "multibinary":
        raise ValueError(
            f"action_space_type={action_space_type!r} is a view of valve actions; this scene's action_mode is "
            "'gait' (a Box): leave action_space_type at 'multibinary'"
        )
    else:
        action_space = spaces.Box(-1.0, 1.0, (batch.action_dim,), np.float32)
    observation_space = spaces.Box(-np.inf, np.inf, (batch.obs_dim,), np.float32)
    return action_space, observation_space


# ---- read-only views of a batch ------------------------------------------------------------


def _view(name: str, doc: str) -> property:
    """A read-only property that returns ``self._batch.<name>``."""
    return property(lambda self: getattr(self._batch, name), doc=doc)


class BatchViews:
    """Read-only views of the core batch (``self._batch``) that every front offers."""

    _batch: BatchEnv

    batch = property(lambda self: self._batch, doc="The underlying :class:`softsnake._core.BatchEnv`.")
    task = _view("task", 'The task of the scene: ``"straight"``, ``"goal"`` or ``"speed"``.')
    action_mode = _view("action_mode", '``"valves"`` (MultiBinary) or ``"gait"`` (Box in [-1, 1]).')
    control_period = _view("control_period", "Seconds per step.")
    episode_steps = _view("episode_steps", "Steps per episode (the environment truncates itself there).")
    body_length = _view("body_length", "Body length of the nominal snake, m.")
    scene_toml = _view("scene_toml", "The effective scene (with every override applied) as TOML.")
    failures = _view(
        "failures",
        "Numerical failures so far (a non-finite state or output; each one was flagged in its step's "
        "``numerical_failure`` and reset its environment).",
    )

    @property
    def obs_names(self) -> list[str]:
        """Names of the observation entries, in order."""
        return list(self._batch.obs_names)

    @property
    def observation_structure(self) -> dict[str, slice]:
        """Observation groups and their slices, e.g. ``{"kappa": slice(0, 4), ...}``
        (``obs[..., env.observation_structure["kappa"]]`` are the curvatures)."""
        return observation_structure(self._batch)

    @property
    def reward_terms(self) -> tuple[str, ...]:
        """Names of the reward terms (``info["reward_<term>"]``)."""
        return REWARD_TERMS


def step_info(terms: np.ndarray, failure: Any) -> dict[str, Any]:
    """One environment's step info from its row of weighted reward terms and its
    failure flag: ``{"reward_progress": float, ..., "numerical_failure": bool}``
    (the keys of :data:`INFO_KEYS`)."""
    info: dict[str, Any] = dict(zip(INFO_KEYS, np.asarray(terms, dtype=np.float64).tolist()))
    info["numerical_failure"] = bool(failure)
    return info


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


def make_renderer(batch: BatchEnv, width: int, height: int) -> SnakeRenderer:
    """A renderer of ``batch``'s snakes (the model of environment 0, the task and
    the goal radius of the effective scene)."""
    model = SnakeModel.from_toml(batch.env_model_toml(0))
    return SnakeRenderer(
        model,
        batch.task,
        goal_radius=batch.goal_radius,
        width=width,
        height=height,
    )


def render_frame(renderer: SnakeRenderer, batch: BatchEnv, tracker: RenderTracker | None, i: int) -> np.ndarray:
    """The image of environment ``i``: its tracked snapshot and CoM trail, or its
    current state when nothing is tracked."""
    if tracker is not None:
        return renderer.frame(tracker.state(batch, i), tracker.trails[i])
    return renderer.frame(batch.render_state(i))


# ---- threads -------------------------------------------------------------------------------

#: The objects with a lock of :func:`new_lock` (a forked child gets fresh ones).
_LOCKED: weakref.WeakSet[Any] = weakref.WeakSet()


_TORCH_WARNED = False


def warn_if_torch_competes(core_threads: int) -> None:
    """Warns once per process when torch (imported by the learner) runs more
    intra-op threads than the CPUs the core's ``core_threads`` leave it: a small
    policy then trains several times slower than on one torch thread, its threads
    waiting for each other and for the environment's (``torch.set_num_threads(1)``
    is the cure)."""
    global _TORCH_WARNED
    torch = sys.modules.get("torch")
    if _TORCH_WARNED or torch is None or not hasattr(torch, "get_num_threads"):
        return
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    t = int(torch.get_num_threads())
    if t > 1 and t + core_threads > cpus:
        _TORCH_WARNED = True
        warnings.warn(
            f"torch runs {t} threads beside the environment's {core_threads} on {cpus} CPUs: a small "
            "policy trains much faster with torch.set_num_threads(1) (its threads wait for each other "
            "and for the environment's)",
            RuntimeWarning,
            stacklevel=4,  # the caller of reset(), past the lock wrapper
        )


def new_lock(owner: Any) -> threading.RLock:
    """The lock of an environment object (``owner._lock``); in a forked child it
    is replaced by a free one, whichever thread of the parent held it."""
    _LOCKED.add(owner)
    return threading.RLock()


def _renew_locks() -> None:
    for owner in list(_LOCKED):
        owner._lock = threading.RLock()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_renew_locks)


def serialized(method: Callable[..., Any]) -> Callable[..., Any]:
    """Runs ``method`` holding the instance's lock (``self._lock``, from
    :func:`new_lock`): threads that share an environment take turns, each call
    sees the state the previous one left, and no call returns another's data."""

    @functools.wraps(method)
    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        lock = getattr(self, "_lock", None)  # None when the constructor failed early
        if lock is None:
            return method(self, *args, **kwargs)
        with lock:
            return method(self, *args, **kwargs)

    return wrapper
