"""Bad input at the edges gets a typed error that names the argument and its
allowed values, and is never silently changed: seeds, counts, actions, model
fields, scene overrides, the call order."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import softsnake as ss
import softsnake._core as core
from softsnake.envs import SoftSnakeEnv, SoftSnakeVectorEnv
from softsnake.sb3 import SoftSnakeVecEnv


@pytest.mark.parametrize(
    ("seed", "error", "words"),
    [
        (2**64, ValueError, ["`seed`", "[0, 2**63)"]),
        (2**63, ValueError, ["`seed`", "[0, 2**63)"]),
        (-1, ValueError, ["`seed`", "-1"]),
        (1.5, TypeError, ["seed must be an int", "float"]),
        (True, TypeError, ["seed must be an int", "bool"]),
        ("3", TypeError, ["seed must be an int", "str"]),
    ],
)
def test_bad_seeds_are_refused_by_every_front_with_one_message(seed, error, words):
    fronts = [
        lambda: SoftSnakeEnv().reset(seed=seed),
        lambda: SoftSnakeVectorEnv(2).reset(seed=seed),
        lambda: core.BatchEnv(2, seed=seed),
        lambda: SoftSnakeVecEnv(num_envs=2, seed=seed),
    ]
    for front in fronts:
        with pytest.raises(error) as e:
            front()
        for w in words:
            assert w in str(e.value), (w, str(e.value))


def test_numpy_seeds_and_lists_of_seeds_are_accepted():
    env = SoftSnakeEnv()
    a, _ = env.reset(seed=np.int64(3))
    b, _ = SoftSnakeEnv().reset(seed=3)
    np.testing.assert_array_equal(a, b)
    # gym.make's checker passes numpy ints through too
    gym.make("SoftSnake-v0").reset(seed=int(np.int64(3)))
    venv = SoftSnakeVectorEnv(3)
    o1, _ = venv.reset(seed=[4, 5, 6])
    o2, _ = SoftSnakeVectorEnv(3).reset(seed=4)
    np.testing.assert_array_equal(o1, o2)
    with pytest.raises(ValueError, match="one seed \\(or None\\) per environment: 3"):
        venv.reset(seed=[1, 2])
    with pytest.raises(TypeError, match=r"seed\[1\] must be an int, got float"):
        venv.reset(seed=[1, 2.5, 3])


@pytest.mark.parametrize(
    ("kwargs", "error", "words"),
    [
        ({"num_envs": -1}, ValueError, ["`num_envs`", "-1"]),
        ({"num_envs": 0}, ValueError, ["`num_envs`", "[1, 65536]"]),
        ({"num_envs": True}, TypeError, ["num_envs must be an int", "bool"]),
        ({"num_envs": 2.0}, TypeError, ["num_envs must be an int", "float"]),
        ({"num_envs": 2, "num_threads": -3}, ValueError, ["`num_threads`", "-3"]),
        ({"num_envs": 2, "num_threads": 0}, ValueError, ["`num_threads`", "[1, 1024]"]),
    ],
)
def test_bad_counts_name_the_argument(kwargs, error, words):
    with pytest.raises(error) as e:
        core.BatchEnv(**kwargs)
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_more_threads_than_cpus_are_capped_with_a_warning():
    with pytest.warns(UserWarning, match="num_threads=1000 is more than"):
        venv = SoftSnakeVectorEnv(4, num_threads=1000)
    assert 1 <= venv.batch.threads <= 1000
    venv.close()


def test_step_before_reset_and_after_close_are_errors():
    with pytest.raises(gym.error.ResetNeeded):
        SoftSnakeEnv().step(np.zeros(8, np.uint8))
    with pytest.raises(gym.error.ResetNeeded):
        SoftSnakeVectorEnv(2).step(np.zeros((2, 8), np.uint8))
    venv = SoftSnakeVecEnv(num_envs=2, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.zeros((2, 8), np.uint8))
    venv.reset()
    venv.close()
    with pytest.raises(RuntimeError, match="closed"):
        venv.step(np.zeros((2, 8), np.uint8))
    env = SoftSnakeEnv()
    env.reset(seed=0)
    env.close()
    env.close()  # twice is harmless
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros(8, np.uint8))


def test_model_fields_get_typed_errors_naming_the_field():
    with pytest.raises(ValueError, match="`n_links`: an int beyond 64 bits"):
        ss.SnakeModel(n_links=2**70)
    with pytest.raises(TypeError, match="mass must be a number, got bool"):
        ss.SnakeModel(mass=True)
    with pytest.raises(TypeError, match="segment_gain must be a sequence of numbers, got dict"):
        ss.SnakeModel(segment_gain={1: 2})
    with pytest.raises(TypeError, match="unexpected keyword argument 'colour'"):
        ss.SnakeModel(colour=1)


def test_override_keys_are_depth_limited_and_named():
    deep = ".".join(["a"] * 10000)
    with pytest.raises(ValueError, match="at most 8 non-empty parts"):
        SoftSnakeEnv(overrides={deep: 1})
    with pytest.raises(ValueError, match="`overrides`"):
        SoftSnakeEnv(overrides={"arena.": 1.0})


def test_pickle_and_json_round_trips_are_bit_exact():
    import pickle  # noqa: PLC0415

    rng = np.random.default_rng(5)
    for _ in range(200):
        m = ss.SnakeModel(mu_n=float(rng.uniform(0.3, 1.0)), mu_t=float(rng.uniform(0.05, 0.2)))
        back = pickle.loads(pickle.dumps(m))
        assert back == m and back.mu_n.hex() == m.mu_n.hex()
    m = ss.SnakeModel(mu_n=0.9378037419593965)
    assert ss.SnakeModel.from_json(m.to_json()).mu_n == 0.9378037419593965


def test_allocations_too_large_for_memory_are_refused_before_they_are_made():
    long_snake = ss.SnakeModel(n_links=64)
    with pytest.raises(ValueError, match="`record_dt`.*4 GiB"):
        ss.rollout(long_snake, ss.Serpentine(), duration=1e6, record_dt=0.11)
    m = ss.SnakeModel.paper_simulation()
    traj = ss.rollout(m, ss.Serpentine(), duration=0.1, record_dt=0.1)
    with pytest.raises(ValueError, match="`samples`"):
        ss.body_outline(m, traj.theta[0], traj.links[0], traj.kappa[0], samples=10**9)


def test_a_problem_too_stiff_for_dopri5_ends_with_a_simulation_error():
    with pytest.raises(ss.SimulationError, match="step size underflow"):
        ss.rollout(ss.SnakeModel.paper_simulation(), ss.Serpentine(omega=1e12), duration=0.01, solver="dopri5")
