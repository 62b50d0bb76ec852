"""Bad input at the edges gets a typed error that names the argument and its
allowed values, and is never silently changed: seeds, counts, actions, model
fields, scene overrides, the call order."""

from __future__ import annotations

from pathlib import Path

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
    # through gym.make too (Gymnasium's own seeding takes Python ints only: the
    # env hands it int(seed))
    c, _ = gym.make("SoftSnake-v0").reset(seed=np.int64(3))
    np.testing.assert_array_equal(a, c)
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
    # the sharpest tanh friction law the model accepts needs about 1.5e6 steps
    # per second; one stretch of 0.2 s gets a budget of 101,000
    with pytest.raises(ss.SimulationError, match="step size underflow"):
        ss.rollout(ss.SnakeModel(friction_eps=1e-6), ss.Serpentine(), duration=0.2, dt=0.2, solver="dopri5")


def test_a_panic_in_the_core_is_an_internal_error_that_except_exception_catches():
    for on_thread in (False, True):  # on the calling thread, or in a call's own thread
        try:
            core._panic("a deliberate panic", on_thread=on_thread)
        except Exception as e:  # noqa: BLE001 - the point: `except Exception` catches it
            caught = e
        assert isinstance(caught, ss.InternalError) and isinstance(caught, RuntimeError)
        assert "a deliberate panic" in str(caught) and "please report it" in str(caught)


def test_every_entry_of_the_binding_runs_under_the_panic_guard():
    # the binding's functions and methods are declared through the two macros
    # that wrap each body in the guard; a bare attribute would bypass it
    src = Path(__file__).resolve().parents[2] / "src" / "python"
    for path in src.glob("*.rs"):
        text = path.read_text()
        assert "#[pyfunction]" not in text and "#[pymethods]" not in text, path.name
    mod = (src / "mod.rs").read_text()
    assert mod.count("#[pyo3::pyfunction]") == 1 and mod.count("#[pyo3::pymethods]") == 1
    assert mod.count("$crate::python::guard(|| $body)") == 2


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [
        ("tau1", 1e-300, ["`actuator.tau1`", "[0.0001, 100]"]),
        ("tau2", 1e-40, ["`actuator.tau2`", "[0.0001, 100]"]),
        ("tau2", 1e3, ["`actuator.tau2`", "[0.0001, 100]"]),
        ("p_sat", 1e300, ["`actuator.p_sat`", "[0.001, 1000]"]),
        ("l2", 1e-300, ["`l2`", "[0.001, 1]"]),
        ("friction_eps", 1e-300, ["`friction_eps`", "[0.000001, 10]"]),
        ("segment_tau2_scale", [1.0, 1e-9, 1.0, 1.0], ["`segments.tau2_scale[1]`", "[0.01, 100]"]),
    ],
)
def test_values_that_make_the_model_meaningless_are_refused_with_the_physical_range(field, value, words):
    with pytest.raises(ValueError) as e:
        ss.SnakeModel(**{field: value})
    for w in words:
        assert w in str(e.value), (w, str(e.value))


def test_the_presets_the_fit_bounds_and_the_randomisation_lie_inside_the_physical_ranges():
    from softsnake.tools.fit import Parametrisation, applicable_groups  # noqa: PLC0415

    for base in (ss.SnakeModel.paper_simulation(), ss.SnakeModel.paper_robot(), ss.SnakeModel.paper_robot_compliant()):
        p = Parametrisation(base, applicable_groups(base))
        for corner in (-8.0, 8.0):  # the fit's search bounds
            p.model(np.full(p.dim, corner))
            # a segment time scale far off the others (the mean-free phase group)
            x = np.zeros(p.dim)
            x[p.slices["segment_phase"]] = corner * np.array([1.0, -1.0, -1.0, -1.0])
            p.model(x)
    # the widest randomisation a scene accepts, over many episodes
    widest = {"randomize.gain": 0.9, "randomize.tau": 0.9, "randomize.asymmetry": 0.9}
    env = SoftSnakeVectorEnv(64, overrides=widest)
    env.reset(seed=0)
    env.close()


def test_a_binary_scene_file_is_named_in_the_error(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_bytes(b"\xff\xfe\x00 not text")
    with pytest.raises(ValueError, match=f"scene file '{path}' is not UTF-8 text"):
        SoftSnakeEnv(scene=path)
    with pytest.raises(ValueError, match="is not UTF-8 text"):
        SoftSnakeEnv(scene=str(path))


def test_json_errors_name_the_field():
    text = ss.SnakeModel().to_json().replace('"tau1": 0.12', '"tau1": "slow"')
    with pytest.raises(ValueError, match="in `actuator.tau1`"):
        ss.SnakeModel.from_json(text)


def test_arguments_are_named_in_type_errors_and_bools_are_not_numbers():
    m = ss.SnakeModel.paper_simulation()
    g = ss.Serpentine()
    cases = [
        (lambda: ss.rollout(m, g, duration="1"), TypeError, "duration must be a number, got str"),
        (lambda: ss.rollout(m, g, duration=True), TypeError, "duration must be a number, got bool"),
        (lambda: ss.rollout(m, g, duration=0.1, solver=3), TypeError, "solver must be a str, got int"),
        (lambda: ss.rollout(m, g, duration=0.1, dt="x"), TypeError, "dt must be a number, got str"),
        (lambda: ss.Serpentine(amplitude=True), TypeError, "amplitude must be a number, got bool"),
        (lambda: ss.Serpentine(omega="2"), TypeError, "omega must be a number, got str"),
        (lambda: ss.SquareWaveValves(frequency="1"), TypeError, "frequency must be a number, got str"),
        (lambda: ss.SquareWaveValves(pressure=False), TypeError, "pressure must be a number, got bool"),
        (lambda: ss.rollout_many(m, [g], duration=0.1, num_threads=-1), ValueError, "`num_threads`: -1"),
        (lambda: ss.body_outline(m, [0.0] * 5, [[0.0, 0.0]] * 5, [0.0] * 4, samples=-1), ValueError, "`samples`: -1"),
        (lambda: ss.rollout_models([m], g, duration=0.1, errors=1), TypeError, "errors must be a str, got int"),
    ]
    for call, error, words in cases:
        with pytest.raises(error) as e:
            call()
        assert words in str(e.value), (words, str(e.value))


@pytest.mark.parametrize("solver", ["euler", "rk4", "dopri5", "implicit"])
def test_tolerances_are_checked_for_every_solver(solver):
    m = ss.SnakeModel.paper_simulation()
    with pytest.raises(ValueError, match="`rtol`: NaN"):
        ss.rollout(m, ss.Serpentine(), duration=0.1, solver=solver, rtol=float("nan"))
    with pytest.raises(ValueError, match="`atol`: -1"):
        ss.rollout(m, ss.Serpentine(), duration=0.1, solver=solver, atol=-1.0)


def test_a_rollout_ends_exactly_at_its_duration():
    m = ss.SnakeModel.paper_simulation()
    # a duration that is no whole number of records: a last, shorter one at duration
    t = ss.rollout(m, ss.Serpentine(), duration=1.05, record_dt=0.1)
    assert len(t.t) == 12 and t.t[-1] == 1.05 and t.t[-2] == pytest.approx(1.0, abs=1e-12)
    # shorter than one step: one step of the duration
    t = ss.rollout(m, ss.Serpentine(), duration=0.5, dt=1.0)
    assert list(t.t) == [0.0, 0.5] and t.steps == 1
    # a whole number of records is unchanged: no extra record
    assert len(ss.rollout(m, ss.Serpentine(), duration=1.0, record_dt=0.1).t) == 11


def test_the_failure_count_is_on_every_env_class():
    for env in (SoftSnakeEnv(), SoftSnakeVectorEnv(2), SoftSnakeVecEnv(num_envs=2, seed=0)):
        env.reset()
        env.batch._poison(0)
        a = np.zeros((env.batch.num_envs, 8), np.uint8)
        env.step(a[0] if isinstance(env, SoftSnakeEnv) else a)
        assert env.failures == 1, type(env).__name__
        env.close()
