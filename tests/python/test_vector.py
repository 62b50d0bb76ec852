"""Gymnasium's vector conventions on the native vector environment: the three
autoreset modes, each bit for bit what ``SyncVectorEnv`` over the single
environment gives; ``max_episode_steps`` as Gymnasium's TimeLimit; flat infos;
``call``, ``get_attr`` and ``set_attr``; the MultiDiscrete view; and every
Gymnasium vector wrapper that applies to a Box observation, run over episode
ends."""

from __future__ import annotations

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import vector as vw

import softsnake  # noqa: F401  (registers the ids)
from softsnake.envs import ENV_IDS, SoftSnakeVectorEnv
from softsnake.envs.base import INFO_KEYS

MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)
N = 3


def assert_same(a: Any, b: Any, where: str = "") -> None:
    """Bit-identical: same types of container, same keys, arrays of the same
    dtype, shape and bytes (object arrays element by element)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), f"{where}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, where
        for i, (x, y) in enumerate(zip(a, b)):
            if x is None:
                assert y is None, f"{where}[{i}]"
            else:
                assert_same(x, y, f"{where}[{i}]")
    else:
        x, y = np.asarray(a), np.asarray(b)
        assert type(a) is type(b) and x.dtype == y.dtype and x.shape == y.shape, f"{where}: {a!r} vs {b!r}"
        assert x.tobytes() == y.tobytes(), f"{where}: {a!r} != {b!r}"


def _pair(env_id: str, mode: AutoresetMode, **kwargs: Any) -> tuple[gym.vector.VectorEnv, gym.vector.VectorEnv]:
    native = gym.make_vec(env_id, N, autoreset_mode=mode, **kwargs)
    sync = gym.make_vec(env_id, N, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **kwargs)
    assert isinstance(native.unwrapped, SoftSnakeVectorEnv) and isinstance(sync, gym.vector.SyncVectorEnv)
    return native, sync


def _run_both(native: gym.vector.VectorEnv, sync: gym.vector.VectorEnv, mode: AutoresetMode, steps: int) -> dict:
    """Steps both with the same actions (poisoning one snake of each into a
    numerical failure on the way) and asserts every output equal; returns counts."""
    rng = np.random.default_rng(3)
    seen = {"terminated": 0, "truncated": 0, "failure": 0, "reset_mask": 0}
    assert_same(native.reset(seed=21), sync.reset(seed=21), "reset")
    for t in range(steps):
        if t == 4:  # the next step of snake 1 fails numerically, in both
            native.unwrapped.batch._poison(1)
            sync.envs[1].unwrapped.batch._poison(0)
        actions = _actions(native, rng)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_same(out_n, out_s, f"step {t}")
        _, _, terminated, truncated, infos = out_n
        seen["terminated"] += int(terminated.sum())
        seen["truncated"] += int(truncated.sum())
        failed = infos.get("final_info", infos).get("numerical_failure")
        seen["failure"] += 0 if failed is None else int(failed.sum())
        done = terminated | truncated
        if mode == AutoresetMode.DISABLED and done.any():
            seed = 100 + t if t % 2 else None  # reseeded or going on
            assert_same(
                native.reset(seed=seed, options={"reset_mask": done.copy()}),
                sync.reset(seed=seed, options={"reset_mask": done.copy()}),
                f"reset_mask {t}",
            )
            seen["reset_mask"] += 1
    return seen


def _actions(envs: gym.vector.VectorEnv, rng: np.random.Generator) -> np.ndarray:
    space = envs.single_action_space
    if isinstance(space, gym.spaces.Box):
        return rng.uniform(-1.0, 1.0, (envs.num_envs, *space.shape)).astype(np.float32)
    return rng.integers(0, 2, (envs.num_envs, *space.shape)).astype(np.int8)


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("env_id", list(ENV_IDS))
def test_every_mode_is_bit_identical_to_sync_vector_env(env_id: str, mode: AutoresetMode) -> None:
    # sensor noise: every observation draws from the snake's stream, so a reset or
    # an observation made at another moment would show
    native, sync = _pair(env_id, mode, episode_seconds=0.4, overrides={"sensor_noise.kappa": 0.1})
    assert native.metadata["autoreset_mode"] == mode == native.unwrapped.autoreset_mode
    seen = _run_both(native, sync, mode, 30)
    # episodes ended by the time limit (8 steps) and by a numerical failure
    assert seen["truncated"] >= 2 * N and seen["failure"] == 1
    assert (seen["reset_mask"] > 0) == (mode == AutoresetMode.DISABLED)
    native.close()
    sync.close()


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
def test_max_episode_steps_truncates_as_time_limit_with_terminations(mode: AutoresetMode) -> None:
    # a small arena ends some episodes by termination; the TimeLimit of 6 steps
    # truncates the others first (and sets truncated at its step even when the
    # episode also terminated there, as Gymnasium's TimeLimit does)
    kwargs = {"max_episode_steps": 6, "overrides": {"arena.radius": 0.0007, "sensor_noise.kappa": 0.1}}
    native, sync = _pair("SoftSnake-v0", mode, **kwargs)
    assert native.unwrapped.max_episode_steps == 6
    seen = _run_both(native, sync, mode, 40)
    assert seen["terminated"] > 0 and seen["truncated"] > 0
    native.close()
    sync.close()


def test_the_specs_carry_the_episode_length() -> None:
    for env_id in ENV_IDS:
        spec = gym.spec(env_id)
        env = gym.make(env_id)
        assert spec.max_episode_steps == env.unwrapped.episode_steps == 600
        assert spec.reward_threshold is None
        env.close()
    # gym.make_vec hands the registered length to the vector entry point
    envs = gym.make_vec("SoftSnake-v0", 2)
    assert envs.unwrapped.max_episode_steps == 600 and envs.spec.max_episode_steps == 600
    envs.close()
    with pytest.raises(ValueError, match="^invalid value for `max_episode_steps`: 0"):
        SoftSnakeVectorEnv(2, max_episode_steps=0)
    with pytest.raises(TypeError, match="max_episode_steps"):
        SoftSnakeVectorEnv(2, max_episode_steps=2.5)


def test_autoreset_mode_is_checked_by_name() -> None:
    assert SoftSnakeVectorEnv(1).autoreset_mode == AutoresetMode.NEXT_STEP
    assert SoftSnakeVectorEnv(1, autoreset_mode="SameStep").autoreset_mode == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="^invalid value for `autoreset_mode`.*NextStep, SameStep, Disabled"):
        SoftSnakeVectorEnv(1, autoreset_mode="next")
    with pytest.raises(TypeError, match="autoreset_mode"):
        SoftSnakeVectorEnv(1, autoreset_mode=1)
    # the mode survives pickling (the constructor arguments are carried)
    envs = SoftSnakeVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, max_episode_steps=9)
    copy = pickle.loads(pickle.dumps(envs))
    assert copy.autoreset_mode == AutoresetMode.DISABLED and copy.max_episode_steps == 9


def test_disabled_refuses_a_step_of_an_ended_episode_until_it_is_reset() -> None:
    envs = SoftSnakeVectorEnv(2, autoreset_mode=AutoresetMode.DISABLED, episode_seconds=0.1)  # 2 steps
    envs.reset(seed=0)
    a = np.zeros((2, 8), np.int8)
    envs.step(a)
    _, _, _, truncated, _ = envs.step(a)
    assert truncated.all()
    with pytest.raises(ValueError, match=r"environment 0, whose episode ended.*reset the environments"):
        envs.step(a)
    envs.reset(options={"reset_mask": np.array([True, False])})
    with pytest.raises(ValueError, match="environment 1"):
        envs.step(a)
    envs.reset(options={"reset_mask": np.array([False, True])})
    _, _, _, truncated, _ = envs.step(a)
    assert not truncated.any()


def test_infos_are_flat_arrays_with_masks() -> None:
    envs = SoftSnakeVectorEnv(3, episode_seconds=0.1)
    envs.reset(seed=1)
    _, rewards, _, _, infos = envs.step(np.ones((3, 8), np.int8))
    assert sorted(infos) == sorted([*INFO_KEYS, *(f"_{k}" for k in INFO_KEYS)])
    assert all(isinstance(v, np.ndarray) and v.shape == (3,) for v in infos.values())
    total = sum(infos[k] for k in INFO_KEYS if k.startswith("reward_"))
    np.testing.assert_allclose(total, rewards, rtol=1e-5, atol=1e-7)
    single = gym.make("SoftSnake-v0")
    single.reset(seed=0)
    info = single.step(single.action_space.sample())[4]
    assert sorted(info) == sorted(INFO_KEYS) and all(np.isscalar(v) for v in info.values())


def test_call_get_attr_and_set_attr_as_sync_vector_env() -> None:
    native = gym.make_vec("SoftSnake-v0", 2, render_mode="rgb_array", width=64, height=48)
    sync = gym.make_vec("SoftSnake-v0", 2, vectorization_mode="sync", render_mode="rgb_array", width=64, height=48)
    for envs in (native, sync):
        envs.reset(seed=4)
        frames = envs.call("render")
        assert isinstance(frames, tuple) and len(frames) == 2
        assert all(f.shape == (48, 64, 3) and f.dtype == np.uint8 for f in frames)
        for name in ("task", "episode_steps", "action_space", "observation_space", "render_mode"):
            assert envs.get_attr(name) == envs.call(name)
            assert native.get_attr(name) == sync.get_attr(name), name
        envs.set_attr("marker", 7)
        assert envs.get_attr("marker") == (7, 7)
        envs.set_attr("marker", [8, 8])
        assert envs.get_attr("marker") == (8, 8)
        with pytest.raises(ValueError, match="length equal to the number of environments"):
            envs.set_attr("marker", [1, 2, 3])
    models = native.call("env_model_toml")
    assert len(models) == 2 and models[0] != models[1]  # each snake its own randomised model
    with pytest.raises(ValueError, match="one value for all"):
        native.set_attr("marker", [1, 2])
    with pytest.raises(AttributeError, match="per-environment methods are render"):
        native.call("step")
    with pytest.raises(AttributeError):
        native.get_attr("no_such_attribute")
    quiet = gym.make_vec("SoftSnake-v0", 2)
    assert quiet.call("render") == (None, None)  # no render mode: None per environment, with Gymnasium's warning
    for envs in (native, sync, quiet):
        envs.close()


def test_the_multidiscrete_view_takes_the_same_actions() -> None:
    kw = {"episode_seconds": 0.3}
    binary = SoftSnakeVectorEnv(3, **kw)
    discrete = gym.make_vec("SoftSnake-v0", 3, action_space_type="multidiscrete", **kw)
    assert discrete.single_action_space == gym.spaces.MultiDiscrete(np.full(8, 2, dtype=np.int64))
    assert discrete.action_space.shape == (3, 8)
    assert_same(binary.reset(seed=2), discrete.reset(seed=2))
    for _ in range(10):
        a = discrete.action_space.sample()
        assert_same(binary.step(a.astype(np.int8)), discrete.step(a))
    with pytest.raises(ValueError, match=r"actions\[0, 0\]`: 2"):  # the core checks the values
        discrete.step(np.full((3, 8), 2))
    with pytest.raises(ValueError, match="action_space_type"):
        SoftSnakeVectorEnv(1, action_space_type="discrete")
    with pytest.raises(ValueError, match="gait"):
        gym.make_vec("SoftSnakeGait-v0", 1, action_space_type="multidiscrete")
    single = gym.make("SoftSnake-v0", action_space_type="multidiscrete")
    assert single.action_space == discrete.single_action_space
    for envs in (binary, discrete, single):
        envs.close()


def _to_unit(space: gym.spaces.Box) -> gym.spaces.Box:
    return gym.spaces.Box(-1.0, 1.0, space.shape, np.float32)


# every wrapper of gymnasium.wrappers.vector that applies to an unbounded Box
# observation with MultiBinary (valve) or Box (gait) actions, each over the
# native env. Not applicable: RescaleObservation (needs finite observation
# bounds), GrayscaleObservation and ResizeObservation (images), FilterObservation
# (Dict observations), JaxToNumpy and JaxToTorch (jax environments), and the
# rendering wrappers HumanRendering and RecordVideo (a window, a video encoder).
WRAPPERS: dict[str, Any] = {
    "RecordEpisodeStatistics": lambda e: vw.RecordEpisodeStatistics(e),
    "NormalizeObservation": lambda e: vw.NormalizeObservation(e),
    "NormalizeReward": lambda e: vw.NormalizeReward(e),
    "FlattenObservation": lambda e: vw.FlattenObservation(e),
    "TransformObservation": lambda e: vw.TransformObservation(e, lambda o: 2.0 * o),
    "VectorizeTransformObservation": lambda e: vw.VectorizeTransformObservation(
        e, gym.wrappers.TransformObservation, func=lambda o: o * 0.5, observation_space=e.single_observation_space
    ),
    "DtypeObservation": lambda e: vw.DtypeObservation(e, np.float64),
    "ReshapeObservation": lambda e: vw.ReshapeObservation(e, (e.single_observation_space.shape[0], 1)),
    "TransformReward": lambda e: vw.TransformReward(e, lambda r: 0.5 * r),
    "VectorizeTransformReward": lambda e: vw.VectorizeTransformReward(
        e, gym.wrappers.TransformReward, func=lambda r: 2.0 * r
    ),
    "ClipReward": lambda e: vw.ClipReward(e, -0.01, 0.01),
    "DictInfoToList": lambda e: vw.DictInfoToList(e),
    "NumpyToTorch": lambda e: vw.NumpyToTorch(e),
    "ClipAction": lambda e: vw.ClipAction(e),
    "RescaleAction": lambda e: vw.RescaleAction(e, 0.0, 2.0),
    "TransformAction": lambda e: vw.TransformAction(e, lambda a: np.clip(a, -1.0, 1.0), action_space=e.action_space),
    "VectorizeTransformAction": lambda e: vw.VectorizeTransformAction(e, gym.wrappers.ClipAction),
}
BOX_ACTION_ONLY = {"ClipAction", "RescaleAction", "TransformAction", "VectorizeTransformAction"}


def _wrapped_run(envs: gym.vector.VectorEnv, name: str, mode: AutoresetMode) -> list[Any]:
    """Wraps ``envs`` in wrapper ``name``, steps it over episode ends with seeded
    actions (resetting the ended environments when autoreset is disabled) and
    returns what it returned, as numpy (the infos' clock times left out)."""
    envs = WRAPPERS[name](envs)
    torch_io = name == "NumpyToTorch"
    envs.action_space.seed(5)
    out: list[Any] = [envs.reset(seed=0)[0]]
    for _ in range(17):
        actions = envs.action_space.sample()
        obs, rewards, terminated, truncated, infos = envs.step(torch.as_tensor(actions) if torch_io else actions)
        assert isinstance(obs, torch.Tensor if torch_io else np.ndarray) and len(obs) == N
        obs, rewards, terminated, truncated = (np.asarray(x) for x in (obs, rewards, terminated, truncated))
        out.append((obs, rewards, terminated, truncated))
        done = terminated | truncated
        if mode == AutoresetMode.DISABLED and done.any():
            out.append(np.asarray(envs.reset(options={"reset_mask": done})[0]))
    if name == "RecordEpisodeStatistics":
        out.append((list(envs.return_queue), list(envs.length_queue)))
    envs.close()
    return out


@pytest.mark.parametrize("mode", MODES, ids=lambda m: m.value)
@pytest.mark.parametrize("name", list(WRAPPERS))
def test_every_vector_wrapper_runs_over_episode_ends(name: str, mode: AutoresetMode) -> None:
    """Each wrapper gives over the native env what it gives over SyncVectorEnv
    in the same mode, over episode ends; where Gymnasium refuses a mode for
    SyncVectorEnv (its observation wrappers want next-step, NumpyToTorch cannot
    move same-step's object array of final observations), it refuses it for the
    native env in the same way."""
    env_id = "SoftSnakeGait-v0" if name in BOX_ACTION_ONLY else "SoftSnake-v0"
    native, sync = _pair(env_id, mode, episode_seconds=0.25)  # 5 steps
    try:
        expected = _wrapped_run(sync, name, mode)
    except (AssertionError, ValueError, BufferError) as e:
        with pytest.raises(type(e)):
            _wrapped_run(native, name, mode)
        assert mode != AutoresetMode.NEXT_STEP, f"{name} refused Gymnasium's default mode: {e!r}"
        return
    got = _wrapped_run(native, name, mode)
    assert_same(got, expected)
    ends = sum(int((step[2] | step[3]).sum()) for step in got[1:] if isinstance(step, tuple) and len(step) == 4)
    assert ends >= 2 * N
    if name == "RecordEpisodeStatistics" and mode != AutoresetMode.SAME_STEP:
        assert all(n == 5 for n in got[-1][1]) and len(got[-1][1]) >= 2 * N
