"""Property tests over the whole Python API surface: every argument of the model,
the gaits, the rollouts, the body outline, the environments' constructors, their
reset and step, fed wrong types, bools, containers, NaN, infinities, huge, tiny and
negative numbers, 2**64 and numpy scalars, one argument at a time (the others
valid and small, so that a call is short).

The property: a call either returns a valid result (finite where it must be: the
trajectories, the observations, the rewards) or raises ``ValueError``,
``TypeError`` or ``softsnake.SimulationError`` whose message names the argument.
Anything else fails: a crash, a hang (every call runs under a timer), a
``PanicException``, another exception type, a non-finite output.

The run is deterministic (``derandomize``) and sized for CI; for a longer, random
run by hand: ``SOFTSNAKE_FUZZ_EXAMPLES=2000 pytest tests/python/test_fuzz_api.py``
(``python benchmarks/soak.py`` does it).
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fuzzing import FUZZ
from hypothesis import assume, given
from hypothesis import strategies as st

import softsnake as ss
from softsnake.envs import SoftSnakeEnv, SoftSnakeVectorEnv
from softsnake.envs.base import SCENE_KEYWORDS
from softsnake.sb3 import SoftSnakeVecEnv

#: Longest time one call may take before it counts as a hang, s.
CALL_SECONDS = 30.0

MODEL = ss.SnakeModel.paper_simulation()
N = MODEL.n_links
A = 2 * (N - 1)

# ---- the values ----------------------------------------------------------------------------

SPECIAL = [
    math.nan,
    math.inf,
    -math.inf,
    0.0,
    -0.0,
    -1.0,
    1e308,
    -1e308,
    5e-324,
    1e-300,
    1e300,
    2**64,
    2**63,
    -(2**63),
    2**70,
    -1,
    0,
    1,
    True,
    False,
    None,
    "1",
    "",
    "nan",
    b"1",
    1j,
    np.float64(math.nan),
    np.float32(1.5),
    np.int64(-3),
    np.uint64(2**64 - 1),
    np.bool_(True),
    np.array(0.5),
    np.array([]),
    np.zeros((2, 2)),
    np.array(["a"]),
    np.array([1.0, None], dtype=object),
    [],
    [1.0],
    [math.nan, 1.0],
    [[1.0]],
    (1, 2),
    {1: 2},
    {"a": 1},
    {1.0},
    frozenset(),
    object(),
]

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(min_value=-1e3, max_value=1e3),
)
scalars = st.one_of(
    numbers,
    st.booleans(),
    st.builds(np.float32, st.floats(width=32)),
    st.builds(np.float64, st.floats()),
    st.builds(np.int64, st.integers(min_value=-(2**63), max_value=2**63 - 1)),
)
containers = st.one_of(
    st.lists(scalars, max_size=9),
    st.lists(scalars, max_size=9).map(tuple),
    st.dictionaries(st.integers(-3, 3), scalars, max_size=3),
    st.sets(st.integers(-3, 3), max_size=3),
    st.lists(st.floats(), min_size=0, max_size=9).map(np.array),
    st.lists(st.lists(st.floats(-5, 5), min_size=2, max_size=2), max_size=4).map(np.array),
)
#: Anything a careless caller might pass.
anything = st.one_of(st.sampled_from(SPECIAL), scalars, containers, st.text(max_size=8))


# ---- the property --------------------------------------------------------------------------


class Hang(Exception):
    """A call ran longer than CALL_SECONDS."""


@contextlib.contextmanager
def timer(seconds: float = CALL_SECONDS):
    """Raises Hang in the call after `seconds` (the core looks for signals while it runs)."""
    if sys.platform == "win32":
        yield
        return

    def expire(signum, frame):
        raise Hang(f"the call ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def outcome(call: Callable[[], Any], names: tuple[str, ...]) -> Any:
    """The call's result, or None after a typed error that names one of `names`;
    any other exception propagates and fails the test."""
    try:
        with timer(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return call()
    except ss.SimulationError:
        return None
    except (ValueError, TypeError) as e:
        # pyo3 names a function's argument in a note ("while processing 'duration'"),
        # which Python prints with the message
        msg = " ".join([str(e), *getattr(e, "__notes__", ())])
        assert any(n in msg for n in names), f"{type(e).__name__} names none of {names}: {msg}"
        return None


def real(v: Any) -> float | None:
    """`v` as a float when it is a real number (not a bool), else None."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        return None
    return float(v)


def too_long(v: Any, below: float = -math.inf, above: float = math.inf) -> bool:
    """A valid but slow value (a tiny step, a huge duration) that a short run avoids."""
    x = real(v)
    return x is not None and math.isfinite(x) and (0 < x < below or x > above)


def assert_finite_trajectory(tr: Any) -> None:
    for name in ("t", "com", "com_vel", "heading", "heading_rate", "theta", "kappa", "links",
                 "kinetic_energy", "angular_momentum"):
        a = getattr(tr, name)
        assert np.all(np.isfinite(a)), f"a non-finite {name} without a SimulationError"


def short_rollout(model: Any, gait: Any, names: tuple[str, ...]) -> None:
    """A 0.05 s rollout of an accepted model or gait: finite, or a typed error
    naming the gait or one of `names` (what was changed)."""
    tr = outcome(lambda: ss.rollout(model, gait, duration=0.05, dt=0.01, record_dt=0.01), ("gait", *names))
    if tr is not None:
        assert_finite_trajectory(tr)


# ---- the model -----------------------------------------------------------------------------

FIELDS = list(MODEL.to_dict())


def field_names(field: str) -> tuple[str, ...]:
    """What an error about `field` may call it: the core names segment lists
    `segments.<x>`, and a rule over several fields (kappa_max <= 2 pi / l2) names
    one of them."""
    return (field, field.replace("segment_", "segments."), *FIELDS)


@pytest.mark.parametrize("field", FIELDS)
@FUZZ
@given(value=anything)
def test_model_fields(field, value):
    m = outcome(lambda: ss.SnakeModel(**{field: value}), field_names(field))
    r = outcome(lambda: ss.SnakeModel.paper_robot().replace(**{field: value}), field_names(field))
    for model in (m, r):
        if model is None:
            continue
        assert ss.SnakeModel.from_toml(model.to_toml()) == model
        gait = ss.SquareWaveValves(pressure=min(3.75, model.to_dict()["p_max"]))
        short_rollout(model, gait, field_names(field))


# ---- the gaits -----------------------------------------------------------------------------

GAITS = {
    "Serpentine": (ss.Serpentine, ["amplitude", "omega", "delta", "bias", "amplitude_scale", "phase"]),
    "SquareWaveValves": (ss.SquareWaveValves, ["frequency", "pressure", "delta", "phase", "bias", "duty"]),
}


@pytest.mark.parametrize(("gait", "arg"), [(g, a) for g, (_, args) in GAITS.items() for a in args])
@FUZZ
@given(value=anything)
def test_gait_arguments(gait, arg, value):
    cls, args = GAITS[gait]
    g = outcome(lambda: cls(**{arg: value}), (arg,))
    if g is not None:
        getattr(g, arg)
        # a rule over several arguments (the peak curvature |bias| + |amplitude|) names one of them
        short_rollout(MODEL, g, tuple(args))


@FUZZ
@given(t=anything, n_links=anything)
def test_square_wave_valves_at(t, n_links):
    v = outcome(lambda: ss.SquareWaveValves().valves_at(t, n_links), ("t", "n_links"))
    if v is not None:
        assert v.shape == (2 * (n_links - 1),) and set(np.unique(v)) <= {0.0, 1.0}


SCHEDULE = dict(times=[0.0, 0.02], valves=[[0.0] * A, [1.0] * A], pressure=None)


@pytest.mark.parametrize("arg", list(SCHEDULE))
@FUZZ
@given(value=anything)
def test_valve_schedule_arguments(arg, value):
    # times, valves and pressure go together: an error may name the other two
    s = outcome(lambda: ss.ValveSchedule(**(SCHEDULE | {arg: value})), tuple(SCHEDULE))
    if s is not None:
        assert len(s) == len(s.times)
        short_rollout(MODEL, s, tuple(SCHEDULE))


# ---- the rollouts --------------------------------------------------------------------------

#: Values that are valid but make a run long, per argument: (below, above).
SLOW = {"duration": (0, 100.0), "dt": (1e-5, math.inf), "record_dt": (1e-5, math.inf),
        "max_duration": (0, 10.0), "num_threads": (0, 64)}


def slow(arg: str, value: Any) -> bool:
    lo, hi = SLOW.get(arg, (-math.inf, math.inf))
    return too_long(value, lo, hi)


ROLLOUT = dict(model=MODEL, gait=ss.SquareWaveValves(), duration=0.05, dt=0.01, solver="implicit",
               record_dt=0.01, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("solver", ["implicit", "dopri5"])
@pytest.mark.parametrize("arg", [a for a in ROLLOUT if a != "solver"] + ["solver"])
@FUZZ
@given(value=anything)
def test_rollout_arguments(arg, solver, value):
    assume(not slow(arg, value))
    kw = ROLLOUT | {"solver": solver, arg: value}
    tr = outcome(lambda: ss.rollout(**kw), (arg,))
    if tr is not None:
        assert_finite_trajectory(tr)


MANY = dict(model=MODEL, gaits=[ss.Serpentine(), ss.SquareWaveValves()], duration=0.05, dt=0.01,
            record_dt=0.01, num_threads=2)


@FUZZ
@given(gaits=st.lists(st.one_of(anything, st.just(ss.Serpentine()), st.just(ss.SquareWaveValves())), max_size=4))
def test_rollout_many_gait_lists(gaits):
    out = outcome(lambda: ss.rollout_many(**(MANY | {"gaits": gaits})), ("gaits",))
    for tr in out or []:
        assert_finite_trajectory(tr)


MODELS = dict(models=[MODEL, ss.SnakeModel(mu_n=0.5)], gait=ss.SquareWaveValves(), duration=0.05, dt=0.01,
              record_dt=0.01, num_threads=2, errors="raise")


#: The batch rollouts, their valid arguments and those fuzzed.
BATCHES = {
    "rollout_many": (ss.rollout_many, MANY, ["model", "gaits", "duration", "record_dt", "num_threads"]),
    "rollout_models": (ss.rollout_models, MODELS, ["models", "gait", "duration", "num_threads", "errors"]),
}


@pytest.mark.parametrize(("fn", "arg"), [(f, a) for f, (_, _, args) in BATCHES.items() for a in args])
@FUZZ
@given(value=anything)
def test_batch_rollout_arguments(fn, arg, value):
    assume(not slow(arg, value))
    call, base, _ = BATCHES[fn]
    out = outcome(lambda: call(**(base | {arg: value})), (arg,))
    for tr in out or []:
        if tr is not None:  # rollout_models(errors="none") puts None for a failed one
            assert_finite_trajectory(tr)


PERIODIC = dict(model=MODEL, gaits=[ss.SquareWaveValves(frequency=2.0)], dt=0.05, solver="implicit", tol=1e-3,
                max_duration=3.0, rtol=1e-6, atol=1e-9, num_threads=1)


@pytest.mark.parametrize("arg", list(PERIODIC))
@FUZZ
@given(value=anything)
def test_periodic_many_arguments(arg, value):
    assume(not slow(arg, value) and not (arg == "dt" and too_long(value, 1e-3)))
    out = outcome(lambda: ss.periodic_many(**(PERIODIC | {arg: value})), (arg,))
    if out is not None:
        for key in ("speed", "period", "displacement", "rotation", "duration", "residual"):
            assert np.all(np.isfinite(out[key])), key


_RECORD = ss.rollout(MODEL, ss.Serpentine(), duration=0.1, record_dt=0.1)
OUTLINE = dict(model=MODEL, theta=_RECORD.theta[-1], links=_RECORD.links[-1], kappa=_RECORD.kappa[-1], samples=12)


@pytest.mark.parametrize("arg", list(OUTLINE))
@FUZZ
@given(value=anything)
def test_body_outline_arguments(arg, value):
    out = outcome(lambda: ss.body_outline(**(OUTLINE | {arg: value})), (arg,))
    if out is not None:
        assert out.ndim == 2 and out.shape[1] == 2 and np.all(np.isfinite(out))


# ---- the environments ----------------------------------------------------------------------

ENV_ARGS = [*SCENE_KEYWORDS, "scene", "render_mode", "action_space_type", "num_threads", "width", "height"]
#: What an error about a scene keyword may call it: the keyword or its scene key.
KEY_OF = {name: (name,) + ((kw.key,) if kw.key else ()) for name, kw in SCENE_KEYWORDS.items()}


def step_finite(out: tuple) -> None:
    obs, reward = out[0], out[1]
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))


def close(env: Any) -> None:
    with contextlib.suppress(Exception):
        env.close()


@pytest.mark.parametrize("arg", ENV_ARGS)
@FUZZ
@given(value=anything)
def test_env_constructor_arguments(arg, value):
    assume(not slow(arg, value) and not too_long(value, above=4096))
    env = outcome(lambda: SoftSnakeEnv(**{arg: value}), KEY_OF.get(arg, (arg,)))
    if env is None:
        return
    try:
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs) and np.all(np.isfinite(obs))
        step_finite(env.step(env.action_space.sample()))
        if env.render_mode == "rgb_array":
            frame = outcome(env.render, ("width", "height"))
            assert frame is None or frame.dtype == np.uint8
    finally:
        close(env)


#: The vector environments' own arguments (and a few scene keywords again).
VECTOR_ARGS = {
    SoftSnakeVectorEnv: ["num_envs", "autoreset_mode", "max_episode_steps", "spin_wait", "num_threads",
                         "control_period", "overrides"],
    SoftSnakeVecEnv: ["num_envs", "seed", "num_threads", "spin_wait", "info_reward_terms", "render_mode", "task"],
}


@pytest.mark.parametrize(("cls", "arg"), [(c, a) for c, args in VECTOR_ARGS.items() for a in args])
@FUZZ
@given(value=anything)
def test_vector_env_constructor_arguments(cls, arg, value):
    assume(not slow(arg, value) and not (arg == "num_envs" and too_long(value, above=64)))
    env = outcome(lambda: cls(**{"num_envs": 2, arg: value}), KEY_OF.get(arg, (arg,)))
    if env is None:
        return
    try:
        if cls is SoftSnakeVecEnv:  # SB3's API
            assert np.all(np.isfinite(env.reset()))
            out = env.step(np.stack([env.action_space.sample() for _ in range(env.num_envs)]))
            assert len(out[3]) == env.num_envs
        else:
            assert np.all(np.isfinite(env.reset(seed=0)[0]))
            out = env.step(env.action_space.sample())
        step_finite(out)
    finally:
        close(env)


@pytest.fixture(scope="module")
def envs():
    made = {
        "single": SoftSnakeEnv(),
        "single_gait": SoftSnakeEnv(scene="straight_gait"),
        "vector": SoftSnakeVectorEnv(3),
        "vector_gait": SoftSnakeVectorEnv(3, scene="straight_gait"),
        "sb3": SoftSnakeVecEnv(num_envs=3, seed=0),
    }
    yield made
    for env in made.values():
        env.close()


@pytest.mark.parametrize("kind", ["single", "vector"])
@FUZZ
@given(seed=st.one_of(anything, st.lists(st.one_of(st.none(), anything), max_size=4)), options=anything)
def test_reset_seeds_and_options(envs, kind, seed, options):
    env = envs[kind]
    out = outcome(lambda: env.reset(seed=seed), ("seed",))
    if out is not None:
        assert np.all(np.isfinite(out[0])) and out[1] == {}
    out = outcome(lambda: env.reset(seed=0, options=options), ("options",))
    if out is not None:
        assert np.all(np.isfinite(out[0]))


DTYPES = [np.bool_, np.uint8, np.int8, np.int32, np.int64, np.uint64, np.float16, np.float32, np.float64,
          np.complex128, object]


def action_arrays(shape: tuple[int, ...]) -> st.SearchStrategy:
    """Arrays of every dtype, of the right shape and of wrong ones, with valid and
    invalid values; and lists, scalars and the rest."""
    shapes = st.sampled_from([shape, shape[:-1] + (shape[-1] + 1,), shape[:-1] + (shape[-1] - 1,), (), (0,),
                              (1, *shape), shape[::-1], (*shape, 1)])
    values = st.one_of(st.sampled_from([0, 1]), st.sampled_from([0.0, 1.0, -1.0, 0.5, 2.0, -0.0]), st.floats())
    arrays = st.builds(
        lambda s, d, v, fill: _array(s, d, v, fill),
        shapes,
        st.sampled_from(DTYPES),
        st.lists(values, min_size=1, max_size=4),
        st.booleans(),
    )
    return st.one_of(arrays, arrays.map(lambda a: a.tolist()), anything)


def _array(shape, dtype, values, fill):
    n = int(np.prod(shape)) if shape else 1
    flat = [values[i % len(values)] for i in range(n)] if fill else [values[0]] * n
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        try:
            return np.array(flat, dtype=dtype).reshape(shape)
        except (ValueError, OverflowError, TypeError):
            return np.array(flat).reshape(shape)


@pytest.mark.parametrize("kind", ["single", "single_gait"])
@FUZZ
@given(data=st.data())
def test_single_env_step_actions(envs, kind, data):
    env = envs[kind]
    action = data.draw(action_arrays(env.action_space.shape))
    env.reset(seed=1)
    out = outcome(lambda: env.step(action), ("action",))
    if out is not None:
        step_finite(out)
        assert isinstance(out[4]["numerical_failure"], (bool, np.bool_))


@pytest.mark.parametrize("kind", ["vector", "vector_gait", "sb3"])
@FUZZ
@given(data=st.data())
def test_vector_env_step_actions(envs, kind, data):
    env = envs[kind]
    shape = (3, *(env.single_action_space if kind != "sb3" else env.action_space).shape)
    action = data.draw(action_arrays(shape))
    env.reset(**({} if kind == "sb3" else {"seed": 1}))
    out = outcome(lambda: env.step(action), ("action",))
    if out is not None:
        step_finite(out)


def test_a_hang_is_caught_by_the_timer():
    # the timer that bounds every call above stops a long core call
    with pytest.raises(Hang), timer(0.3):
        ss.rollout(MODEL, ss.Serpentine(), duration=1e4, dt=1e-3, record_dt=1e3)



# ---- scene files ---------------------------------------------------------------------------


@st.composite
def mutated_scene_files(draw) -> bytes:
    """A preset's text with a line's value replaced, a line dropped or repeated, or bytes inserted."""
    text = ss._core.scene_preset(draw(st.sampled_from(ss._core.scene_presets()))).encode()
    lines = text.splitlines(keepends=True)
    i = draw(st.integers(0, len(lines) - 1))
    kind = draw(st.sampled_from(["value", "drop", "repeat", "bytes"]))
    if kind == "value" and b"=" in lines[i]:
        key = lines[i].split(b"=")[0]
        token = draw(st.sampled_from([b"nan", b"-inf", b"1e999", b'"x"', b"true", b"[]", b"{}", b"", b"0x10", b"-1"]))
        lines[i] = key + b"= " + token + b"\n"
    elif kind == "drop":
        del lines[i]
    elif kind == "repeat":
        lines.insert(i, lines[i])
    else:
        lines.insert(i, draw(st.binary(min_size=1, max_size=6)))
    return b"".join(lines)


@FUZZ
@given(content=mutated_scene_files())
def test_mutated_scene_files_load_or_are_refused_naming_the_file(tmp_path_factory, content):
    path = tmp_path_factory.mktemp("scene") / "scene.toml"
    path.write_bytes(content)
    env = outcome(lambda: SoftSnakeEnv(scene=path), (str(path),))
    if env is not None:
        obs, _ = env.reset(seed=0)
        assert np.all(np.isfinite(obs))
        step_finite(env.step(env.action_space.sample()))
        env.close()


def test_json_errors_name_the_field():
    text = MODEL.to_json().replace('"mass": 0.1', '"mass": "x"')
    assert '"x"' in text
    with pytest.raises(ValueError, match="mass"):
        ss.SnakeModel.from_json(text)
