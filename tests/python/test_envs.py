"""The Gymnasium layer: API conformance, the same-step autoreset contract (every
mode against SyncVectorEnv: test_vector.py),
determinism, input checks, numerical-failure isolation, rewards, rendering,
recording and pickling."""

from __future__ import annotations

import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode
from PIL import Image

import softsnake  # noqa: F401  (registers the ids)
from softsnake import SnakeModel
from softsnake.envs import (
    ENV_IDS,
    SoftSnakeEnv,
    SoftSnakeVectorEnv,
    SquareWaveGaitPolicy,
    available_presets,
    record_episode,
)

TERMS = ("progress", "lateral", "heading", "switching", "goal")
# the warnings check_env gives for the unbounded observation Box the task asks for
EXPECTED_WARNINGS = ("minimum value is -infinity", "maximum value is infinity")


def random_valves(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    return rng.integers(0, 2, shape).astype(np.int8)


def unexpected(caught: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in caught if not any(e in str(w.message) for e in EXPECTED_WARNINGS)]


# ---- API conformance -----------------------------------------------------------------------------

# every id Gymnasium's registry holds whose entry point is softsnake's (not the
# project's own list: an id registered by other means is checked too)
REGISTERED = sorted(i for i, spec in gym.registry.items() if str(spec.entry_point).startswith("softsnake."))


def test_the_registry_holds_exactly_the_documented_ids():
    assert REGISTERED == sorted(ENV_IDS)
    assert {"SoftSnakeGoal-v0", "SoftSnakeSpeed-v0"} <= set(REGISTERED)


@pytest.mark.parametrize("env_id", REGISTERED)
def test_gymnasium_check_env_passes(env_id):
    env = gym.make(env_id, episode_seconds=2.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # with a spec: also checks the rgb_array render mode
    assert unexpected(caught) == []
    base = env.unwrapped
    if env_id == "SoftSnakeGait-v0":
        assert base.action_mode == "gait"
        assert env.action_space == gym.spaces.Box(-1.0, 1.0, (9,), np.float32)
    else:
        assert base.action_mode == "valves"
        assert env.action_space == gym.spaces.MultiBinary(8)
    assert env.observation_space == gym.spaces.Box(-np.inf, np.inf, (25,), np.float32)
    env.close()


def test_direct_construction_passes_check_env_in_both_modes():
    for mode in ("valves", "gait"):
        env = SoftSnakeEnv(action_mode=mode, episode_seconds=1.0, render_mode="rgb_array")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env)
        assert [m for m in unexpected(caught) if "not having a spec" not in m] == []


def test_registered_ids_make_and_make_vec():
    assert set(ENV_IDS) == {"SoftSnake-v0", "SoftSnakeGoal-v0", "SoftSnakeSpeed-v0", "SoftSnakeGait-v0"}
    assert set(ENV_IDS.values()) <= set(available_presets())
    tasks = {"SoftSnake-v0": "straight", "SoftSnakeGoal-v0": "goal", "SoftSnakeSpeed-v0": "speed",
             "SoftSnakeGait-v0": "straight"}
    for env_id, task in tasks.items():
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, SoftSnakeEnv)
        assert env.unwrapped.task == task
        # the TimeLimit that gym.make adds is the env's own episode length
        assert env.spec.max_episode_steps == env.unwrapped.episode_steps == 600
        obs, info = env.reset(seed=0)
        assert obs.shape == (25,) and obs.dtype == np.float32 and info == {}
        env.close()
    venv = gym.make_vec("SoftSnake-v0", num_envs=64, vectorization_mode="vector_entry_point")
    assert isinstance(venv, SoftSnakeVectorEnv)
    assert venv.num_envs == 64
    assert venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert venv.single_observation_space == gym.spaces.Box(-np.inf, np.inf, (25,), np.float32)
    assert venv.single_action_space == gym.spaces.MultiBinary(8)
    assert venv.observation_space.shape == (64, 25) and venv.action_space.shape == (64, 8)
    obs, infos = venv.reset(seed=1)
    assert obs.shape == (64, 25) and infos == {}
    assert venv.action_space.contains(venv.action_space.sample())
    gait = gym.make_vec("SoftSnakeGait-v0", num_envs=3, vectorization_mode="vector_entry_point", episode_seconds=2.0)
    assert gait.single_action_space == gym.spaces.Box(-1, 1, (9,), np.float32)
    assert gait.action_space == gym.spaces.Box(-1, 1, (3, 9), np.float32)
    assert gait.unwrapped.episode_steps == 40


def _wrappers(env):
    while isinstance(env, gym.Wrapper):
        yield env
        env = env.env


def test_observation_structure_and_names():
    env = SoftSnakeEnv()
    names = env.obs_names
    s = env.observation_structure
    assert list(s) == ["kappa", "kappa_dot", "velocity", "heading_rate", "heading_error", "lateral_offset",
                       "goal_distance", "valves", "clock"]
    assert names[s["kappa"]] == ["kappa_0", "kappa_1", "kappa_2", "kappa_3"]
    assert names[s["clock"]] == ["sin_clock", "cos_clock"]
    assert sum(sl.stop - sl.start for sl in s.values()) == len(names) == env.observation_space.shape[0]
    small = SoftSnakeEnv(overrides={"observations": ["clock", "kappa"]})
    assert list(small.observation_structure) == ["kappa", "clock"]
    assert small.observation_space.shape == (6,)


# ---- the same-step autoreset contract ------------------------------------------------------------


def test_vector_autoreset_yields_final_obs_and_final_info():
    venv = gym.make_vec("SoftSnake-v0", num_envs=4, vectorization_mode="vector_entry_point", episode_seconds=1.0,
                        autoreset_mode=AutoresetMode.SAME_STEP)
    obs, _ = venv.reset(seed=11)
    s = venv.unwrapped.observation_structure
    rng = np.random.default_rng(1)
    steps = venv.unwrapped.episode_steps
    assert steps == 20
    for k in range(steps):
        obs, rew, term, trunc, infos = venv.step(venv.action_space.sample() if k else random_valves(rng, (4, 8)))
        if k < steps - 1:
            assert not (term | trunc).any()
            assert "final_obs" not in infos and "final_info" not in infos
            assert all(infos[f"_reward_{t}"].all() for t in TERMS)
            total = sum(infos[f"reward_{t}"] for t in TERMS)
            np.testing.assert_allclose(total, rew, rtol=1e-5, atol=1e-7)
    # every episode ended by the time limit at the last step
    assert trunc.all() and not term.any()
    assert infos["_final_obs"].all() and infos["_final_info"].all()
    assert "reward_progress" not in infos  # no environment goes on with step info (as SyncVectorEnv)
    final = np.stack(infos["final_obs"])
    assert final.shape == (4, 25) and final.dtype == np.float32
    # the last observation is at t = 1 s (clock at 0.5 Hz: half a turn), the new one at t = 0
    np.testing.assert_allclose(final[:, s["clock"]], [[0.0, -1.0]] * 4, atol=1e-5)
    np.testing.assert_array_equal(obs[:, s["clock"]], [[0.0, 1.0]] * 4)
    np.testing.assert_array_equal(obs[:, s["valves"]], 0.0)
    np.testing.assert_array_equal(obs[:, s["lateral_offset"]], 0.0)
    assert not np.array_equal(final, obs)
    fi = infos["final_info"]
    assert fi["_reward_progress"].all() and not fi["numerical_failure"].any()
    np.testing.assert_allclose(sum(fi[f"reward_{t}"] for t in TERMS), rew, rtol=1e-5, atol=1e-7)


def test_single_env_returns_the_ended_episodes_last_observation_and_reset_starts_the_next():
    env = SoftSnakeEnv(episode_seconds=1.0)
    venv = SoftSnakeVectorEnv(1, episode_seconds=1.0, autoreset_mode=AutoresetMode.SAME_STEP)
    obs, _ = env.reset(seed=4)
    vobs, _ = venv.reset(seed=4)
    np.testing.assert_array_equal(obs, vobs[0])
    rng = np.random.default_rng(2)
    for _ in range(20):
        a = random_valves(rng, (8,))
        obs, rew, term, trunc, info = env.step(a)
        vobs, vrew, _, _, vinfo = venv.step(a[None])
        assert rew == vrew[0]
    assert trunc and not term
    np.testing.assert_array_equal(obs, vinfo["final_obs"][0])
    nxt, info = env.reset()
    np.testing.assert_array_equal(nxt, vobs[0])
    assert info == {}


def test_terminated_by_the_arena_is_not_truncated():
    env = SoftSnakeEnv(overrides={"arena.radius": 0.002}, randomize=False)
    env.reset(seed=0)
    policy = SquareWaveGaitPolicy(5, env.control_period)
    steps = 0
    while steps < 200:
        _, _, term, trunc, info = env.step(policy())
        steps += 1
        if term or trunc:
            break
    assert term and not trunc and not info["numerical_failure"] and 1 < steps < 200


# ---- determinism ---------------------------------------------------------------------------------


def _run(num_envs, seed, threads, first_env=0, steps=30, mode="valves", spin_wait=False):
    env = SoftSnakeVectorEnv(num_envs, episode_seconds=1.0, num_threads=threads, action_mode=mode,
                             spin_wait=spin_wait, autoreset_mode=AutoresetMode.SAME_STEP,
                             overrides={"sensor_noise.kappa": 0.2, "sensor_noise.velocity": 0.001})
    assert env.batch.spin_wait == (spin_wait and threads != 1)
    obs0, _ = env.reset(seed=seed)
    rng = np.random.default_rng(99)
    all_obs, all_rew, all_final = [obs0], [], []
    for _ in range(steps):
        if mode == "valves":
            a = rng.integers(0, 2, (12, 8)).astype(np.uint8)
        else:
            a = rng.uniform(-1, 1, (12, 9)).astype(np.float32)
        obs, rew, term, trunc, infos = env.step(a[first_env:first_env + num_envs])
        all_obs.append(obs)
        all_rew.append(rew)
        if "final_obs" in infos:
            all_final.append(np.stack([x for x in infos["final_obs"] if x is not None]))
    return np.stack(all_obs), np.stack(all_rew), all_final


@pytest.mark.parametrize("mode", ["valves", "gait"])
def test_bit_identical_for_any_thread_count(mode):
    o1, r1, f1 = _run(12, 7, 1, mode=mode)
    for threads, spin in ((2, False), (8, False), (2, True)):
        o, r, f = _run(12, 7, threads, mode=mode, spin_wait=spin)
        assert np.array_equal(o, o1) and np.array_equal(r, r1), f"threads {threads}, spin_wait {spin}"
        assert all(np.array_equal(a, b) for a, b in zip(f, f1)) and len(f) == len(f1) > 0
    assert np.abs(r1).sum() > 0


def test_batch_split_equals_one_batch():
    o12, r12, _ = _run(12, 7, 2)
    o5, r5, _ = _run(5, 7, 1, first_env=0)
    o7, r7, _ = _run(7, 12, 2, first_env=5)
    assert np.array_equal(np.concatenate([o5, o7], axis=1), o12)
    assert np.array_equal(np.concatenate([r5, r7], axis=1), r12)


def test_reset_with_seed_reproduces():
    env = SoftSnakeEnv(overrides={"sensor_noise.kappa": 0.1})

    def episode(seed):
        obs = [env.reset(seed=seed)[0]]
        rewards = []
        model = env.batch.env_model_toml(0)
        rng = np.random.default_rng(5)
        for _ in range(15):
            o, r, *_ = env.step(random_valves(rng, (8,)))
            obs.append(o)
            rewards.append(r)
        return np.stack(obs), rewards, model

    a, b, c = episode(5), episode(5), episode(6)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1] and a[2] == b[2]
    assert not np.array_equal(a[0], c[0]) and a[2] != c[2]  # another seed: another randomised snake
    # the vector env: an int seed, and a list of seeds, reproduce too
    venv = SoftSnakeVectorEnv(3, overrides={"sensor_noise.kappa": 0.1})
    o1, _ = venv.reset(seed=20)
    o2, _ = venv.reset(seed=[20, 21, 22])
    o3, _ = venv.reset(seed=20)
    assert np.array_equal(o1, o2) and np.array_equal(o1, o3)
    o4, _ = venv.reset(seed=[20, None, 5])
    assert np.array_equal(o4[0], o1[0]) and not np.array_equal(o4[2], o1[2])
    # reset_mask resets only the masked environments
    venv.reset(seed=20)
    rng = np.random.default_rng(0)
    moved, *_ = venv.step(random_valves(rng, (3, 8)))
    partial, _ = venv.reset(seed=20, options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(partial[[0, 2]], moved[[0, 2]]) and np.array_equal(partial[1], o1[1])


# ---- bad input -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("action", "error", "words"),
    [
        (np.zeros(7, np.uint8), ValueError, ["shape", "(8,)", "(7,)"]),
        (np.zeros((1, 8), np.uint8), ValueError, ["shape"]),
        (np.array(["0"] * 8), TypeError, ["dtype", "<U1"]),
        (np.zeros(8, complex), TypeError, ["dtype", "complex"]),
        (np.array([0, 0, 2, 0, 0, 0, 0, 0]), ValueError, ["action[2]", "2", "0 (closed) or 1 (open)"]),
        (np.array([0, 0, 0, -1, 0, 0, 0, 0]), ValueError, ["action[3]", "-1"]),
        (np.array([0, 0.5, 0, 0, 0, 0, 0, 0]), ValueError, ["action[1]", "0.5"]),
        (np.array([0, 0, 0, 0, 0, 0, 0, np.nan]), ValueError, ["action[7]"]),
        ([None] * 8, TypeError, ["dtype", "object"]),
    ],
)
def test_bad_valve_actions_raise_naming_the_problem(action, error, words):
    env = SoftSnakeEnv()
    env.reset(seed=0)
    with pytest.raises(error) as e:
        env.step(action)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


@pytest.mark.parametrize(
    ("action", "error", "words"),
    [
        (np.zeros(8, np.float32), ValueError, ["shape", "(9,)"]),
        (np.r_[np.zeros(8), np.nan], ValueError, ["action[8]", "NaN"]),
        (np.r_[np.zeros(4), 1.5, np.zeros(4)], ValueError, ["action[4]", "1.5", "[-1, 1]"]),
        (np.r_[-1.0001, np.zeros(8)], ValueError, ["action[0]", "[-1, 1]"]),
        (np.zeros(9, bool), TypeError, ["bool"]),
        (np.array(["a"] * 9), TypeError, ["dtype"]),
    ],
)
def test_bad_gait_actions_raise_naming_the_problem(action, error, words):
    env = SoftSnakeEnv(scene="straight_gait")
    env.reset(seed=0)
    with pytest.raises(error) as e:
        env.step(action)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_good_actions_of_any_numeric_dtype_are_accepted():
    env = SoftSnakeEnv()
    env.reset(seed=0)
    for a in (np.ones(8, np.int64), np.ones(8, np.float32), np.ones(8, bool), [1] * 8, np.ones(8, np.uint8)):
        env.step(a)
    gait = SoftSnakeEnv(scene="straight_gait")
    gait.reset(seed=0)
    for a in (np.zeros(9, np.float64), np.ones(9, np.int32), [-1.0] * 9):
        gait.step(a)


def test_bad_vector_actions_raise():
    venv = SoftSnakeVectorEnv(3)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3, 8\)"):
        venv.step(np.zeros((2, 8), np.uint8))
    bad = np.zeros((3, 8), np.uint8)
    bad[1, 6] = 3
    with pytest.raises(ValueError, match=r"`actions\[1, 6\]`: 3 \(allowed: a valve state: 0 \(closed\)"):
        venv.step(bad)


def test_closing_an_env_whose_constructor_failed_is_harmless():
    # gymnasium's VectorEnv.__del__ calls close() on whatever the failed
    # constructor left: it must not raise (nor may the SB3 VecEnv's close)
    from softsnake.sb3 import SoftSnakeVecEnv  # noqa: PLC0415

    for cls in (SoftSnakeVectorEnv, SoftSnakeEnv, SoftSnakeVecEnv):
        half = cls.__new__(cls)
        half.close()
        half.close()


def test_broken_scenes_and_unknown_keywords_raise_naming_the_field(tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text('preset = "paper_simulation"\ncontrol_period = -1.0\n')
    with pytest.raises(ValueError, match=r"broken\.toml.*control_period"):
        SoftSnakeEnv(scene=str(broken))
    with pytest.raises(ValueError, match="control_period"):
        SoftSnakeEnv(scene=broken)  # a Path
    syntax = tmp_path / "syntax.toml"
    syntax.write_text("[task\nkind = 3\n")
    with pytest.raises(ValueError, match="TOML"):
        SoftSnakeEnv(scene=str(syntax))
    with pytest.raises(ValueError, match="colour"):
        SoftSnakeEnv(scene="colour = 3\n")
    with pytest.raises(ValueError, match="dance"):
        SoftSnakeEnv(scene='[task]\nkind = "dance"\n')
    with pytest.raises(ValueError, match="no_such_preset"):
        SoftSnakeEnv(scene="no_such_preset")
    with pytest.raises(FileNotFoundError, match="missing"):
        SoftSnakeEnv(scene=tmp_path / "missing.toml")
    with pytest.raises(TypeError, match="colour"):
        SoftSnakeEnv(colour=3)
    with pytest.raises(TypeError, match="colour"):
        gym.make("SoftSnake-v0", colour=3)
    with pytest.raises(TypeError, match="colour"):
        SoftSnakeVectorEnv(2, colour=3)
    with pytest.raises(ValueError, match="task"):
        SoftSnakeEnv(task="dance")
    with pytest.raises(ValueError, match="action_mode"):
        SoftSnakeEnv(action_mode="jazz")
    with pytest.raises(TypeError, match="progress_weight"):
        SoftSnakeEnv(progress_weight="lots")
    with pytest.raises(ValueError, match="goal_radius"):
        SoftSnakeEnv(task="goal", goal_radius=-1.0)
    with pytest.raises(ValueError, match="episode_seconds"):
        SoftSnakeEnv(episode_seconds=0.0)
    with pytest.raises(ValueError, match="colour"):
        SoftSnakeEnv(overrides={"task.colour": 1.0})
    with pytest.raises(ValueError, match="render_mode"):
        SoftSnakeEnv(render_mode="window")
    with pytest.raises(ValueError, match="seed"):
        SoftSnakeEnv().reset(seed=-1)
    with pytest.raises(ValueError, match="option"):
        SoftSnakeEnv().reset(options={"nope": 1})


def test_keywords_reach_the_scene():
    env = SoftSnakeEnv(task="goal", randomize=False, control_period=0.1, episode_seconds=3.0, progress_weight=2.5,
                       lateral_weight=0.25, heading_weight=0.0, switch_weight=0.01, goal_bonus=3.0,
                       goal_distance=(2.0, 4.0), goal_angle=0.5, goal_radius=0.3, target_heading_range=0.1)
    toml = env.scene_toml
    for line in ('kind = "goal"', "control_period = 0.1", "episode_seconds = 3.0", "progress_weight = 2.5",
                 "lateral_weight = 0.25", "heading_weight = 0.0", "switch_weight = 0.01", "goal_bonus = 3.0",
                 "goal_distance = [2.0, 4.0]", "goal_angle = 0.5", "goal_radius = 0.3",
                 "target_heading_range = 0.1", "enabled = false"):
        assert line in toml, line
    assert env.episode_steps == 30 and env.task == "goal"
    # the scene's own task is kept without a task keyword; a task keyword overrides it
    assert SoftSnakeEnv(scene="goal").task == "goal"
    assert SoftSnakeEnv(scene="goal", task="speed").task == "speed"
    assert SoftSnakeEnv(task="speed").task == "speed"
    assert SoftSnakeEnv(scene='preset = "paper_robot"').batch.body_length == pytest.approx(0.24)


# ---- numerical failure, rewards ------------------------------------------------------------------


def test_numerical_failure_resets_only_that_env():
    kw = dict(overrides={"sensor_noise.kappa": 0.1})
    kw = dict(kw, autoreset_mode=AutoresetMode.SAME_STEP)
    venv, twin = SoftSnakeVectorEnv(6, **kw), SoftSnakeVectorEnv(6, **kw)
    venv.reset(seed=8)
    twin.reset(seed=8)
    rng = np.random.default_rng(3)
    for k in range(12):
        a = random_valves(rng, (6, 8))
        if k == 5:
            venv.batch._poison(2)
        obs, rew, term, trunc, infos = venv.step(a)
        tobs, trew, *_ = twin.step(a)
        others = [0, 1, 3, 4, 5]
        assert np.array_equal(obs[others], tobs[others]) and np.array_equal(rew[others], trew[others])
        if k == 5:
            assert term[2] and not trunc[2] and rew[2] == 0.0
            assert term.sum() == 1
            assert infos["_final_info"][2] and infos["final_info"]["numerical_failure"][2]
            assert list(np.flatnonzero(infos["_final_obs"])) == [2]
            assert not infos["_reward_progress"][2] and not infos["numerical_failure"].any()
            assert venv.batch.failures == 1
            assert all(np.isfinite(obs[2]))
        else:
            assert not term.any() and "final_info" not in infos
    env = SoftSnakeEnv()
    env.reset(seed=1)
    env.step(np.zeros(8, np.uint8))
    env.batch._poison(0)
    obs, rew, term, trunc, info = env.step(np.zeros(8, np.uint8))
    assert term and not trunc and rew == 0.0 and info["numerical_failure"] is True
    assert all(info[f"reward_{t}"] == 0.0 for t in TERMS) and np.isfinite(obs).all()
    obs, _ = env.reset()
    _, _, term, _, info = env.step(np.zeros(8, np.uint8))
    assert not term and info["numerical_failure"] is False


@pytest.mark.parametrize("scene", ["straight", "goal", "speed", "straight_gait"])
def test_reward_terms_sum_to_the_reward(scene):
    env = SoftSnakeEnv(scene=scene, goal_distance=(0.6, 0.8), goal_radius=0.5, goal_angle=0.3)
    env.reset(seed=2)
    env.action_space.seed(0)
    policy = SquareWaveGaitPolicy(5, env.control_period, frequency=0.7)
    seen = {t: 0.0 for t in TERMS}
    for _ in range(200):
        a = policy() if env.action_mode == "valves" else env.action_space.sample()
        _, rew, term, trunc, info = env.step(a)
        terms = {t: info[f"reward_{t}"] for t in TERMS}
        assert list(info) == [*(f"reward_{t}" for t in TERMS), "numerical_failure"]
        assert sum(terms.values()) == pytest.approx(rew, rel=1e-5, abs=1e-7)
        for t, v in terms.items():
            seen[t] += abs(v)
        assert terms["switching"] <= 0 and terms["lateral"] <= 0 and terms["heading"] <= 0
    assert seen["progress"] > 0 and seen["switching"] > 0
    if scene == "goal":
        assert seen["goal"] > 0  # a near goal straight ahead gets reached by the open-loop gait
    if scene == "speed":
        assert seen["lateral"] == seen["heading"] == 0.0


def test_square_wave_policy_moves_the_nominal_snake_forward():
    env = SoftSnakeEnv(randomize=False)
    env.reset(seed=0)
    policy = SquareWaveGaitPolicy(5, env.control_period)
    progress = sum(env.step(policy())[4]["reward_progress"] for _ in range(200))
    assert progress > 0.5  # more than half a body length in 10 s, head first


# ---- rendering, recording, pickling --------------------------------------------------------------


def test_render_returns_an_image_that_follows_the_snake():
    env = SoftSnakeEnv(render_mode="rgb_array", randomize=False, width=200, height=160)
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (160, 200, 3) and first.dtype == np.uint8
    policy = SquareWaveGaitPolicy(5, env.control_period)
    for _ in range(40):
        env.step(policy())
    later = env.render()
    assert later.shape == first.shape
    assert np.mean(np.any(later != first, axis=2)) > 0.005  # body, trail and grid moved
    assert len(np.unique(later.reshape(-1, 3), axis=0)) > 5  # body, head, trail, grid, background
    goal = SoftSnakeEnv(scene="goal", render_mode="rgb_array")
    goal.reset(seed=0)
    assert goal.render().shape == (480, 480, 3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert SoftSnakeEnv().render() is None
    assert caught
    venv = SoftSnakeVectorEnv(3, render_mode="rgb_array", width=64, height=48)
    venv.reset(seed=0)
    venv.step(np.ones((3, 8), np.uint8))
    frames = venv.render()
    assert isinstance(frames, tuple) and len(frames) == 3 and frames[0].shape == (48, 64, 3)


def centre_line(state: dict, l1: float) -> np.ndarray:
    """The body's centre line from the state alone, m: each link's head and tail end
    (its centre +- l1/2 along its angle; the head is link 0, forward is +theta), the
    soft segments as chords between them."""
    c, th = np.asarray(state["links"]), np.asarray(state["theta"])
    u = np.stack([np.cos(th), np.sin(th)], axis=1)
    return np.stack([c + 0.5 * l1 * u, c - 0.5 * l1 * u], axis=1).reshape(-1, 2)


def check_body_drawn_at_the_links(frame: np.ndarray, state: dict, l1: float, body_length: float) -> None:
    """Raises AssertionError unless the drawn body lies on the state's centre line: the
    camera centres the CoM, x to the right, y up, the view 5 body lengths wide."""
    from softsnake.envs.rendering import BODY_COLOUR, HEAD_COLOUR

    h, w = frame.shape[:2]
    s = w / (5.0 * body_length)  # px per m
    world = centre_line(state, l1)
    com = np.asarray(state["com"])
    px = np.stack([w / 2 + (world[:, 0] - com[0]) * s, h / 2 - (world[:, 1] - com[1]) * s], axis=1)
    colour = (np.all(frame == BODY_COLOUR, axis=2)) | (np.all(frame == HEAD_COLOUR, axis=2))
    # on the line: every link end and every chord's midpoint is drawn in the body's colours
    # (a chord is off its arc by at most l2^2 kappa_max / 8 = 1.9 mm, under a third of
    # the 12 mm thick line)
    probes = np.concatenate([px, 0.5 * (px[1:] + px[:-1])])
    for x, y in probes:
        assert colour[int(round(y)), int(round(x))], f"no body at pixel ({x:.0f}, {y:.0f})"
    # and nowhere else: every body-coloured pixel lies within the head disc's radius
    # (0.75 of the 0.12 L line), the chords' sagitta and a pixel of the centre line
    ys, xs = np.nonzero(colour)
    assert xs.size > 20 * len(world)
    pts = np.stack([xs, ys], axis=1).astype(float)
    a, b = px[:-1], px[1:]
    ab = b - a
    t = np.clip(np.einsum("pkd,kd->pk", pts[:, None] - a, ab) / np.maximum(np.einsum("kd,kd->k", ab, ab), 1e-12), 0, 1)
    dist = np.min(np.linalg.norm(pts[:, None] - (a + t[..., None] * ab), axis=2), axis=1)
    reach = 0.75 * 0.12 * body_length * s + 0.0019 * s + 1.5
    assert dist.max() <= reach, f"body drawn {dist.max():.1f} px from the centre line (allowed {reach:.1f})"


def test_render_draws_the_body_where_the_links_are_and_a_mirrored_snake_fails():
    env = SoftSnakeEnv(render_mode="rgb_array", width=480, height=400)
    env.reset(seed=4)
    l1, body_length = SnakeModel.from_toml(env.batch.env_model_toml(0)).l1, env.batch.body_length
    right = np.array([0, 1] * 4, np.uint8)  # every right chamber: a C-shaped snake, bent to the left
    policy = SquareWaveGaitPolicy(5, env.control_period)
    checked = 0
    for k in range(60):
        env.step(right if k < 15 else policy())
        if k in (14, 59):  # curled, then moved and turned by the gait
            state = env.batch.render_state(0)
            check_body_drawn_at_the_links(env.render(), state, l1, body_length)
            checked += 1
            # the snake mirrored about the x axis, drawn where the state says: the check fails
            mirrored = dict(state, theta=-np.asarray(state["theta"]), kappa=-np.asarray(state["kappa"]),
                            links=np.asarray(state["links"]) * [1, -1], com=np.asarray(state["com"]) * [1, -1])
            with pytest.raises(AssertionError):
                check_body_drawn_at_the_links(env._get_renderer().frame(mirrored), state, l1, body_length)
    assert checked == 2
    env.close()


def test_record_episode_writes_a_readable_gif(tmp_path):
    path = record_episode("SoftSnake-v0", path=tmp_path / "ep.gif", max_steps=12, width=96, height=80)
    assert path == tmp_path / "ep.gif"
    with Image.open(path) as im:
        assert im.format == "GIF" and im.size == (96, 80)
        assert im.n_frames == 13  # the reset frame and 12 steps
    env = SoftSnakeEnv(scene="straight_gait", render_mode="rgb_array", episode_seconds=0.5, width=64, height=64)
    calls = []

    def policy(obs):
        calls.append(obs)
        return np.zeros(9, np.float32)

    path = record_episode(env, policy=policy, path=tmp_path / "gait.gif", seed=3, fps=10)
    with Image.open(path) as im:
        # the reset frame and 9 steps: the step that ends the episode has no frame
        assert im.n_frames == 10 and im.info["duration"] == 100
    assert len(calls) == 10  # stops at the episode end
    with pytest.raises(ValueError, match="render_mode"):
        record_episode(SoftSnakeEnv(), path=tmp_path / "x.gif")


def test_record_episode_mp4_or_gif_fallback(tmp_path):
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        with pytest.warns(UserWarning, match="imageio-ffmpeg"):
            path = record_episode("SoftSnake-v0", path=tmp_path / "ep.mp4", max_steps=3, width=64, height=64)
        assert path.suffix == ".gif" and path.exists()
    else:
        path = record_episode("SoftSnake-v0", path=tmp_path / "ep.mp4", max_steps=3, width=64, height=64)
        assert path.suffix == ".mp4" and path.stat().st_size > 0


def test_pickling_round_trips_the_configuration():
    env = SoftSnakeEnv(task="goal", episode_seconds=2.0, goal_radius=0.3, render_mode="rgb_array",
                       overrides={"sensor_noise.kappa": 0.1})
    copy = pickle.loads(pickle.dumps(env))
    assert isinstance(copy, SoftSnakeEnv) and copy is not env
    assert copy.scene_toml == env.scene_toml and copy.render_mode == "rgb_array"
    assert copy.episode_steps == 40 and copy.observation_space == env.observation_space
    a, _ = env.reset(seed=9)
    b, _ = copy.reset(seed=9)
    assert np.array_equal(a, b)
    for _ in range(5):
        act = np.ones(8, np.uint8)
        assert data_equivalence(env.step(act), copy.step(act), exact=True)
    wrapped = pickle.loads(pickle.dumps(gym.make("SoftSnakeGait-v0")))
    assert wrapped.unwrapped.action_mode == "gait" and wrapped.spec.id == "SoftSnakeGait-v0"
    wrapped.reset(seed=0)
    wrapped.step(np.zeros(9, np.float32))
    venv = pickle.loads(pickle.dumps(SoftSnakeVectorEnv(3, episode_seconds=1.0)))
    assert venv.num_envs == 3 and venv.episode_steps == 20


def test_import_softsnake_does_not_import_stable_baselines3():
    code = "import sys, softsnake; assert 'stable_baselines3' not in sys.modules and 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
