"""The Python rollout API: names, shapes, conventions and errors are a contract."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

import softsnake as ss


def test_shapes_and_initial_state():
    model = ss.SnakeModel.paper_simulation()
    traj = ss.rollout(model, ss.Serpentine(amplitude=21.0, omega=2 * math.pi / 3), duration=3.0, dt=1e-3,
                      solver="rk4", record_dt=0.1)
    n = model.n_links
    t_len = 31
    assert traj.t.shape == (t_len,)
    assert traj.com.shape == (t_len, 2)
    assert traj.heading.shape == (t_len,)
    assert traj.theta.shape == (t_len, n)
    assert traj.kappa.shape == (t_len, n - 1)
    assert traj.links.shape == (t_len, n, 2)
    assert len(traj) == t_len
    np.testing.assert_allclose(traj.t, np.arange(t_len) * 0.1, atol=1e-12)
    # start: CoM at the origin, heading 0, at rest, in the gait's shape
    assert np.all(traj.com[0] == 0.0) and traj.heading[0] == 0.0
    np.testing.assert_allclose(traj.links.mean(axis=1), traj.com, atol=1e-14)
    np.testing.assert_allclose(traj.theta.mean(axis=1), traj.heading, atol=1e-12)
    np.testing.assert_allclose(traj.kappa[0], 21.0 * np.sin(-np.arange(4) * 2 * math.pi / 5), atol=1e-12)
    # Eq. 1: kappa_i = (theta_i - theta_{i+1}) / l2
    np.testing.assert_allclose(-np.diff(traj.theta, axis=1) / model.l2, traj.kappa, atol=1e-9)
    assert traj.com[-1, 0] > 0.05  # head first


def test_heading_is_unwrapped():
    model = ss.SnakeModel.paper_simulation()
    traj = ss.rollout(model, ss.Serpentine(bias=6.0), duration=60.0, dt=2e-3, solver="implicit",
                      record_dt=0.1)
    assert traj.heading[-1] > 2 * math.pi  # more than a full turn, not folded into +-pi
    assert np.max(np.abs(np.diff(traj.heading))) < 0.1


def test_model_replace_and_serialisation():
    model = ss.SnakeModel.paper_simulation()
    m2 = model.replace(mu_n=0.5)
    assert m2.mu_n == 0.5 and model.mu_n == 0.9 and m2.l2 == model.l2
    assert ss.SnakeModel.from_toml(m2.to_toml()) == m2
    assert ss.SnakeModel.from_json(m2.to_json()) == m2
    assert pickle.loads(pickle.dumps(m2)) == m2
    assert ss.SnakeModel(**m2.to_dict()) == m2
    robot = ss.SnakeModel.paper_robot()
    assert abs(robot.body_length - 0.24) < 1e-12
    custom = ss.SnakeModel(n_links=5, l1=0.0, l2=0.025, mass=0.1, inertia=5e-6, mu_t=0.1, mu_n=0.9,
                           friction="tanh", friction_eps=1e-3)
    assert custom.inertia == 5e-6
    varied = robot.replace(segment_offset=[0.5, 0.0, -0.2, 0.1], segment_gain=np.array([1.0, 0.9, 1.1, 1.0]))
    assert ss.SnakeModel.from_toml(varied.to_toml()) == varied


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"n_links": 1}, "n_links"),
        ({"n_links": 65}, "n_links"),
        ({"l1": -0.01}, "l1"),
        ({"l2": 0.0}, "l2"),
        ({"mass": -1.0}, "mass"),
        ({"inertia": -1.0}, "inertia"),
        ({"mu_t": -0.1}, "mu_t"),
        ({"mu_n": float("nan")}, "mu_n"),
        ({"friction_eps": 0.0}, "friction_eps"),
        ({"friction": "viscous"}, "friction"),
        ({"segment_gain": [1.0, 2.0]}, "segments.gain"),
    ],
)
def test_invalid_model_values_raise_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        ss.SnakeModel.paper_simulation().replace(**kwargs)


def test_wrong_types_raise_type_error():
    m = ss.SnakeModel.paper_simulation()
    with pytest.raises(TypeError, match="mass"):
        m.replace(mass="heavy")
    with pytest.raises(TypeError, match="wheels"):
        m.replace(wheels=4)
    with pytest.raises(TypeError, match="n_links"):
        m.replace(n_links=5.5)
    with pytest.raises(TypeError, match="gait"):
        ss.rollout(m, "serpentine", duration=1.0)
    with pytest.raises(TypeError, match="model"):
        ss.rollout({"n_links": 5}, ss.Serpentine(), duration=1.0)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"duration": -1.0}, "duration"),
        ({"duration": 1.0, "dt": 0.0}, "dt"),
        ({"duration": 1.0, "dt": float("inf")}, "dt"),
        ({"duration": 1.0, "record_dt": -0.1}, "record_dt"),
        ({"duration": 1.0, "solver": "rk45"}, "solver"),
        ({"duration": 1.0, "solver": "dopri5", "rtol": 0.0}, "rtol"),
    ],
)
def test_bad_rollout_arguments_raise_value_error(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ss.rollout(ss.SnakeModel.paper_simulation(), ss.Serpentine(), **kwargs)


def test_bad_gaits_raise_value_error():
    m = ss.SnakeModel.paper_simulation()
    with pytest.raises(ValueError, match="bias"):
        ss.rollout(m, ss.Serpentine(bias=[0.0, 1.0]), duration=1.0)
    with pytest.raises(ValueError, match="amplitude"):
        ss.rollout(m, ss.Serpentine(amplitude=1e5), duration=1.0)
    with pytest.raises(ValueError, match="frequency"):
        ss.SquareWaveValves(frequency=0.0)
    with pytest.raises(ValueError, match="pressure"):
        ss.rollout(m, ss.SquareWaveValves(frequency=0.5, pressure=99.0), duration=1.0)
    with pytest.raises(ValueError, match="amplitude"):
        ss.Serpentine(amplitude=float("nan"))


def test_coulomb_needs_the_implicit_solver():
    m = ss.SnakeModel.paper_simulation().replace(friction="coulomb")
    with pytest.raises(ValueError, match="implicit"):
        ss.rollout(m, ss.Serpentine(), duration=1.0, solver="rk4")


def test_square_wave_valve_gait_moves_and_curvature_is_bounded():
    m = ss.SnakeModel.paper_simulation()
    traj = ss.rollout(m, ss.SquareWaveValves(frequency=0.5, pressure=3.75), duration=20.0, dt=2e-3,
                      solver="implicit", record_dt=0.05)
    assert traj.com[-1, 0] > 0.2
    # saturating actuator: never beyond kappa_max = 24 1/m, and about 21 1/m at 3.75 psi
    assert np.abs(traj.kappa).max() < 24.0
    assert 18.0 < np.abs(traj.kappa[100:]).max() < 22.0


def test_solvers_agree():
    m = ss.SnakeModel.paper_robot()
    g = ss.Serpentine(bias=[0.5, 0.0, 0.0, -0.5], phase=[0.0, 0.1, 0.0, 0.0], amplitude_scale=0.9)
    ends = {}
    for solver, dt in [("euler", 2e-5), ("rk4", 1e-4), ("dopri5", 1e-2), ("implicit", 2e-4)]:
        ends[solver] = ss.rollout(m, g, duration=2.0, dt=dt, solver=solver, rtol=1e-9, atol=1e-12).com[-1]
    for solver, end in ends.items():
        np.testing.assert_allclose(end, ends["dopri5"], atol=2e-5, err_msg=solver)


def test_committed_presets_match_the_built_in_ones():
    from pathlib import Path

    models = Path(__file__).resolve().parents[2] / "envs" / "models"
    sim = (models / "paper_simulation.toml").read_text()
    assert ss.SnakeModel.from_toml(sim) == ss.SnakeModel.paper_simulation()
    assert ss.SnakeModel.from_toml((models / "paper_robot.toml").read_text()) == ss.SnakeModel.paper_robot()
    compliant = (models / "paper_robot_compliant.toml").read_text()
    assert ss.SnakeModel.from_toml(compliant) == ss.SnakeModel.paper_robot_compliant()


def test_body_outline_draws_links_and_arcs():
    model = ss.SnakeModel.paper_robot()
    traj = ss.rollout(model, ss.Serpentine(), duration=1.0, dt=1e-3, record_dt=0.5)
    pts = ss.body_outline(model, traj.theta[-1], traj.links[-1], traj.kappa[-1], samples=100)
    assert pts.ndim == 2 and pts.shape[1] == 2
    length = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
    assert abs(length - model.body_length) < 1e-4 * model.body_length
    # the head end of link 1 comes first
    head = traj.links[-1, 0] + model.l1 * np.array([np.cos(traj.theta[-1, 0]), np.sin(traj.theta[-1, 0])])
    np.testing.assert_allclose(pts[0], head, atol=1e-14)
    with pytest.raises(ValueError, match="N = 5"):
        ss.body_outline(model, traj.theta[-1][:3], traj.links[-1], traj.kappa[-1])


def test_rollout_many_equals_one_at_a_time_for_any_thread_count():
    m = ss.SnakeModel.paper_simulation()
    gaits = [ss.SquareWaveValves(frequency=f, pressure=p) for f in (0.3, 0.9) for p in (3.5, 4.5)]
    gaits.append(ss.Serpentine(bias=1.0))
    single = [ss.rollout(m, g, duration=3.0, dt=5e-3, record_dt=0.5) for g in gaits]
    for threads in (1, 2, None):
        many = ss.rollout_many(m, gaits, duration=3.0, dt=5e-3, record_dt=0.5, num_threads=threads)
        assert len(many) == len(gaits)
        for a, b in zip(single, many):
            np.testing.assert_array_equal(a.com, b.com)
            np.testing.assert_array_equal(a.kappa, b.kappa)
    with pytest.raises(TypeError, match=r"gaits\[1\]"):
        ss.rollout_many(m, [gaits[0], "gait"], duration=1.0)
    with pytest.raises(ValueError, match="num_threads"):
        ss.rollout_many(m, gaits, duration=1.0, num_threads=0)


def test_periodic_many_returns_the_steady_motion_and_names_bad_input():
    m = ss.SnakeModel.paper_simulation()
    gaits = [ss.SquareWaveValves(frequency=f, pressure=4.0) for f in (0.5, 0.9)] + [ss.Serpentine()]
    out = ss.periodic_many(m, gaits, dt=5e-3, tol=1e-9)
    assert out["speed"].shape == (3,) and out["displacement"].shape == (3, 2)
    assert out["converged"].dtype == bool and out["converged"].all()
    assert np.all(out["duration"] < 10.0)
    np.testing.assert_allclose(out["speed"] * out["period"], np.hypot(*out["displacement"].T), rtol=1e-12)
    # the same speed as a long rollout's last whole period
    period = 1 / 0.9
    tr = ss.rollout(m, gaits[1], duration=20 * period, dt=5e-3, record_dt=period)
    assert out["speed"][1] == pytest.approx(np.hypot(*(tr.com[-1] - tr.com[-2])) / period, rel=1e-6)
    with pytest.raises(TypeError, match="model"):
        ss.periodic_many("paper", gaits)
    with pytest.raises(TypeError, match="gaits"):
        ss.periodic_many(m, 3)
    with pytest.raises(ValueError, match="tol"):
        ss.periodic_many(m, gaits, tol=0.0)
    with pytest.raises(ValueError, match="max_duration"):
        ss.periodic_many(m, gaits, max_duration=0.5)
    schedule = ss.ValveSchedule(times=[0.0, 1.0], valves=[[1, 0] * 4, [0, 1] * 4])
    with pytest.raises(ValueError, match="periodic"):
        ss.periodic_many(m, [schedule])
