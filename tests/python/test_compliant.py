"""The compliant actuator from Python: the model's keywords, their errors, and a rollout."""

from __future__ import annotations

import re

import numpy as np
import pytest

import softsnake as ss


def test_keywords_round_trip():
    robot = ss.SnakeModel.paper_robot()
    assert robot.actuator == "kinematic"
    assert robot.bending_stiffness == pytest.approx(1.18e-3)
    soft = robot.replace(actuator="compliant", bending_stiffness=2e-3,
                         segment_stiffness_scale=[1.0, 0.9, 1.1, 1.0])
    assert soft.actuator == "compliant" and soft.bending_stiffness == 2e-3
    assert soft.to_dict()["segment_stiffness_scale"] == [1.0, 0.9, 1.1, 1.0]
    assert ss.SnakeModel(**soft.to_dict()) == soft
    assert ss.SnakeModel.from_toml(soft.to_toml()) == soft
    assert ss.SnakeModel.from_json(soft.to_json()) == soft
    assert 'kind = "compliant"' in soft.to_toml()


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"actuator": "rigid"}, "actuator"),
    ({"bending_stiffness": 0.0}, "actuator.bending_stiffness"),
    ({"bending_stiffness": -1e-3}, "actuator.bending_stiffness"),
    ({"bending_stiffness": float("nan")}, "actuator.bending_stiffness"),
    ({"segment_stiffness_scale": [1.0, 0.0, 1.0, 1.0]}, "segments.stiffness_scale[1]"),
    ({"actuator": "compliant", "tau2": 0.0}, "actuator.tau2"),
])
def test_bad_values_name_their_field(kwargs, field):
    with pytest.raises(ValueError, match=re.escape(f"`{field}`")):
        ss.SnakeModel.paper_robot().replace(**kwargs)


def test_wrong_type_is_a_type_error():
    with pytest.raises(TypeError, match="actuator must be a str"):
        ss.SnakeModel.paper_robot().replace(actuator=1)


def test_a_compliant_rollout_and_the_solvers_it_refuses():
    soft = ss.SnakeModel.paper_robot().replace(actuator="compliant")
    gait = ss.SquareWaveValves(frequency=0.5, pressure=3.75)
    traj = ss.rollout(soft, gait, duration=1.0, dt=1e-4, solver="rk4", record_dt=0.1)
    stiff = ss.rollout(soft.replace(bending_stiffness=1.18e-3 * 256), gait, duration=1.0, dt=1e-2,
                       solver="dopri5", record_dt=0.1, rtol=1e-8, atol=1e-11)
    kinematic = ss.rollout(ss.SnakeModel.paper_robot(), gait, duration=1.0, dt=1e-4, solver="rk4", record_dt=0.1)
    assert traj.kappa.shape == kinematic.kappa.shape
    # the floor loads the nominal segments; a stiff one follows the kinematic curvature
    assert np.max(np.abs(traj.kappa - kinematic.kappa)) > 0.5
    assert np.max(np.abs(stiff.kappa - kinematic.kappa)) < 0.05
    implicit = ss.rollout(soft, gait, duration=1.0, dt=1e-3, solver="implicit", record_dt=0.1)
    # the implicit step at 1 ms against rk4 at 0.1 ms: second order, 1e-3 1/m
    # (docs/model.md section 8.4 at 3.125 ms: 4.4e-3 1/m)
    assert np.max(np.abs(implicit.kappa - traj.kappa)) < 1e-3
    with pytest.raises(ValueError, match="coulomb"):
        ss.rollout(soft.replace(friction="coulomb"), gait, duration=1.0, solver="implicit")
    with pytest.raises(ValueError, match="coulomb"):
        ss.rollout(soft.replace(friction="coulomb"), gait, duration=1.0, solver="rk4")
    with pytest.raises(ValueError, match="valves"):
        ss.rollout(soft, ss.Serpentine(), duration=1.0, solver="rk4")


@pytest.mark.parametrize(("solver", "stable", "unstable"), [("euler", 3e-4, 1e-3), ("rk4", 1e-3, 3e-3)])
def test_a_step_too_large_for_the_compliant_segments_blows_up_into_a_simulation_error(solver, stable, unstable):
    # the nominal robot with its nominal segments (no parameter near a bound of its
    # range): the explicit solvers integrate the segments' stiff bending, and only the
    # step decides. Measured: euler finite at 0.3 ms, non-finite within 60 steps at
    # 1 ms; rk4 finite at 1 ms, non-finite within 10 steps at 3 ms.
    soft = ss.SnakeModel.paper_robot().replace(actuator="compliant")
    gait = ss.SquareWaveValves(frequency=0.5, pressure=3.75)
    ok = ss.rollout(soft, gait, duration=0.3, dt=stable, solver=solver, record_dt=0.01)
    assert np.all(np.isfinite(ok.kappa)) and np.all(np.isfinite(ok.com))
    with pytest.raises(ss.SimulationError, match=r"non-finite state at t = .* s \(step \d+\)"):
        ss.rollout(soft, gait, duration=0.3, dt=unstable, solver=solver, record_dt=0.01)
    # many at once: the blown-up rollout is reported as None, the others run on
    got = ss.rollout_models([soft, ss.SnakeModel.paper_robot()], gait, 0.3, dt=unstable, solver=solver,
                            record_dt=0.01, errors="none")
    assert got[0] is None and got[1] is not None and np.all(np.isfinite(got[1].com))


def test_an_environment_with_the_compliant_actuator_passes_check_env():
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make("SoftSnake-v0", actuator="compliant", bending_stiffness=1.5e-3, episode_seconds=2.0)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    for _ in range(40):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.all(np.isfinite(obs)) and np.isfinite(reward)
        assert not info["numerical_failure"]
    env.close()
    with pytest.raises(ValueError, match="`bending_stiffness`"):
        gym.make("SoftSnake-v0", actuator="compliant", bending_stiffness=-1.0)
