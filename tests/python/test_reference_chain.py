"""The Rust core against the independent numpy/scipy reference (reference_model.py) over
the whole chain: valves -> chamber pressures -> curvatures -> body (valve drives), the
default implicit solver, exact Coulomb friction, and the environment's observations.

Each comparison also runs the core on a deliberately wrong input (a time constant off
by 1e-3 or 1 %, a friction coefficient off by 1e-6) or flips a sign in the reference's
observation, and asserts that the comparison then fails: the tolerances are tight
enough to see such a change.

Run with ``-s`` to see the measured agreements.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

import softsnake as ss
from softsnake.envs import SoftSnakeEnv

sys.path.insert(0, str(Path(__file__).resolve().parent))
R = importlib.import_module("reference_model")

# ---------------------------------------------------------------------------
# Valve drives: the actuator chain
# ---------------------------------------------------------------------------

#: A complete N = 4 snake with every per-segment non-uniformity of the actuators.
#: friction_eps = 5 mm/s keeps the tanh ODE only mildly stiff, so that the reference's
#: Radau integration stays quick (the stiffness is not what is compared here).
VALVE_MODEL = dict(
    n_links=4, l1=0.008, l2=0.04, mass=0.03, inertia=8e-6, gravity=9.81, mu_t=0.1,
    mu_n=0.7, friction="tanh", friction_eps=5e-3, tau1=0.1, tau2=0.25, kappa_max=24.0,
    p_sat=2.77, segment_gain=[1.0, 0.9, 1.1], segment_offset=[0.5, -0.3, 0.2],
    segment_tau1_scale=[1.0, 1.2, 0.9], segment_tau2_scale=[0.8, 1.0, 1.1],
    segment_asymmetry=[0.05, -0.1, 0.0],
)
SQUARE = dict(frequency=1.0, pressure=3.75, phase=[0.0, 0.3, -0.2])
SQUARE_DURATION = 1.0

#: The simplified model (l1 = 0), N = 3, driven by a valve schedule: rows at their own
#: supply pressures, both chambers of a segment open at once, all closed before 0.1 s.
SCHEDULE_MODEL = dict(
    n_links=3, l1=0.0, l2=0.05, mass=0.1, inertia=2e-5, gravity=9.81, mu_t=0.08, mu_n=0.8,
    friction="tanh", friction_eps=5e-3, tau1=0.12, tau2=0.3, kappa_max=20.0, p_sat=3.0,
    segment_offset=[0.3, -0.6], segment_asymmetry=[0.1, 0.0],
)
SCHEDULE = dict(
    times=[0.1, 0.25, 0.4, 0.55, 0.7],
    valves=[[0, 1, 1, 0], [1, 0, 0, 1], [1, 1, 1, 0], [0, 1, 0, 0], [0, 0, 1, 1]],
    pressure=[3.75, 4.5, 3.125, 5.0, 4.0],
)
SCHEDULE_DURATION = 0.8

RECORD_DT = 0.05
KEYS = ("com", "heading", "theta", "links", "kappa", "com_vel", "heading_rate")
REF_KEY = {"heading_rate": "psi_dot"}

#: Agreement of the core's dopri5 with the reference, both integrating the same ODE
#: (body + actuators) to rtol 1e-10 (absolute; m, rad, 1/m, m/s, rad/s): the two
#: integrators' precision. Measured (largest of the square-wave and the schedule case):
#: com 2.3e-13, heading 5.9e-13, theta 2.5e-12, links 2.3e-13, kappa 8.8e-11 (Radau's
#: own error on curvatures of 20 1/m: DOP853 in the reference agrees to 5e-14),
#: com_vel 2.8e-12, heading_rate 5.5e-11; each asserted within 10x.
VALVE_ATOL = {
    "com": 2e-12, "heading": 5e-12, "theta": 2e-11, "links": 2e-12, "kappa": 5e-10,
    "com_vel": 2e-11, "heading_rate": 5e-10,
}


def _square_ref_gait(n_links):
    return dict(kind="square_wave", delta=2 * np.pi / n_links, **SQUARE)


def _records(duration):
    return np.round(np.arange(0.0, duration + 1e-9, RECORD_DT), 12)


@pytest.fixture(scope="module")
def square_reference():
    t = _records(SQUARE_DURATION)
    return R.reference_rollout(VALVE_MODEL, _square_ref_gait(4), t, rtol=1e-10, atol=1e-12)


@pytest.fixture(scope="module")
def schedule_reference():
    t = _records(SCHEDULE_DURATION)
    return R.reference_rollout(
        SCHEDULE_MODEL, dict(kind="schedule", **SCHEDULE), t, rtol=1e-10, atol=1e-12
    )


def _errors(traj, ref):
    return R.max_errors(traj, ref, KEYS, REF_KEY)


_report = R.report


def test_reference_square_wave_opens_the_valves_of_the_core():
    """The reference's square-wave rule (right valve while sin(2 pi f t - j delta + phi_j)
    > 0, left while < 0) against the core's valve gait, between the switches."""
    gait = ss.SquareWaveValves(**SQUARE)
    drive = R.ValveDrive(_square_ref_gait(4), 4)
    switches = drive.switches(3.0)
    mids = 0.5 * (switches[:-1] + switches[1:])
    assert len(mids) >= 15  # 3 segments, 2 switches a period each, 3 periods
    for t in mids:
        assert np.array_equal(drive.at(t)[0], gait.valves_at(t, 4)), t


def _valve_rollout(model_kw, gait, duration, **kw):
    return ss.rollout(ss.SnakeModel(**model_kw), gait, duration=duration, record_dt=RECORD_DT,
                      **kw)


DOPRI = dict(dt=1e-2, solver="dopri5", rtol=1e-10, atol=1e-13)


def _check_valve_case(label, model_kw, gait, duration, ref):
    errs = _errors(_valve_rollout(model_kw, gait, duration, **DOPRI), ref)
    _report(f"{label} dopri5", errs)
    for key, err in errs.items():
        assert err < VALVE_ATOL[key], (label, key, err)
    # A 1 % error in the chamber time constant is far outside the tolerance.
    wrong = dict(model_kw, tau1=model_kw["tau1"] * 1.01)
    errs = _errors(_valve_rollout(wrong, gait, duration, **DOPRI), ref)
    _report(f"{label} dopri5, tau1 + 1 %", errs)
    assert errs["kappa"] > 1e3 * VALVE_ATOL["kappa"]
    assert errs["com"] > 1e3 * VALVE_ATOL["com"]


def test_square_wave_valve_gait_matches_reference(square_reference):
    _check_valve_case("square wave", VALVE_MODEL, ss.SquareWaveValves(**SQUARE), SQUARE_DURATION,
                      square_reference)


def test_valve_schedule_matches_reference(schedule_reference):
    _check_valve_case("schedule", SCHEDULE_MODEL, ss.ValveSchedule(**SCHEDULE), SCHEDULE_DURATION,
                      schedule_reference)


# ---------------------------------------------------------------------------
# The default implicit solver (tanh law) and its order
# ---------------------------------------------------------------------------

#: The implicit solver is second order (BDF2 with trapezoidal positions, and the
#: exponential actuator step): halving the step divides the error by 4. Measured between
#: dt = 2e-3 and the default 1e-3: 3.9 (kappa) to 5.0; accepted 3 to 6 (order 1.6 to 2.6:
#: a first-order solver, ratio 2, fails).
ORDER_RATIO = (3.0, 6.0)

#: Error of the implicit solver at its default step (1e-3 s) against the reference on the
#: square-wave case (absolute; m, rad, 1/m, m/s, rad/s): the measured error (com 4.9e-7,
#: heading 3.0e-6, theta 5.1e-6, links 6.9e-7, kappa 1.8e-4, com_vel 6.6e-6,
#: heading_rate 2.5e-5) times 2.
IMPLICIT_ATOL = {
    "com": 1e-6, "heading": 6e-6, "theta": 1e-5, "links": 1.4e-6, "kappa": 4e-4,
    "com_vel": 1.4e-5, "heading_rate": 5e-5,
}


def test_default_implicit_solver_is_second_order_against_reference(square_reference):
    gait = ss.SquareWaveValves(**SQUARE)
    # No solver or dt given: the rollout's defaults, implicit at 1e-3 s.
    default = _errors(_valve_rollout(VALVE_MODEL, gait, SQUARE_DURATION), square_reference)
    double = _errors(_valve_rollout(VALVE_MODEL, gait, SQUARE_DURATION, dt=2e-3),
                     square_reference)
    _report("implicit, default dt = 1e-3", default)
    _report("implicit, dt = 2e-3", double)
    ratios = {k: double[k] / default[k] for k in KEYS}
    print("error ratios: " + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
    for key in KEYS:
        assert ORDER_RATIO[0] < ratios[key] < ORDER_RATIO[1], (key, ratios[key])
        assert default[key] < IMPLICIT_ATOL[key], (key, default[key])
    # The curvature time constant off by 1e-3: the errors exceed the bound and no longer
    # fall with the step.
    wrong = dict(VALVE_MODEL, tau2=VALVE_MODEL["tau2"] * (1 + 1e-3))
    errs = _errors(_valve_rollout(wrong, gait, SQUARE_DURATION), square_reference)
    errs2 = _errors(_valve_rollout(wrong, gait, SQUARE_DURATION, dt=2e-3), square_reference)
    _report("implicit, default dt, tau2 + 1e-3", errs)
    assert errs["kappa"] > 2 * IMPLICIT_ATOL["kappa"]
    assert errs["com"] > 2 * IMPLICIT_ATOL["com"]
    assert errs2["kappa"] / errs["kappa"] < ORDER_RATIO[0]
    assert errs2["com"] / errs["com"] < ORDER_RATIO[0]


# ---------------------------------------------------------------------------
# Exact Coulomb friction
# ---------------------------------------------------------------------------

#: N = 4, complete model, with a per-link friction spread and tubing drag at the tail.
COULOMB_MODEL = dict(
    n_links=4, l1=0.008, l2=0.04, mass=0.03, inertia=8e-6, gravity=9.81, mu_t=0.1, mu_n=0.7,
    friction="coulomb", link_friction_scale=[1.0, 1.1, 0.9, 1.05], tail_drag=0.01,
)
COULOMB_GAIT = dict(amplitude=18.0, omega=2.5, bias=[0.5, -0.2, 1.0], phase=[0.0, 0.2, -0.1])
COULOMB_DURATION = 1.0
COULOMB_KEYS = ("com", "heading", "com_vel", "heading_rate", "links")

#: The core's exact-Coulomb implicit steps against the reference's, at the same step
#: (0.01 s): the same discrete problem, solved by the core's active set and by SLSQP at
#: ftol 1e-13 (absolute; m, rad, m/s, rad/s): the optimiser's precision carried over 100
#: steps. Measured com 5.2e-14, heading 4.2e-13, com_vel 1.9e-13, heading_rate 2.0e-12,
#: links 8.4e-14; each asserted within 10x.
COULOMB_ATOL = {
    "com": 5e-13, "heading": 4e-12, "com_vel": 2e-12, "heading_rate": 2e-11, "links": 8e-13,
}


def _coulomb_core(model_kw, dt, record_dt):
    return ss.rollout(ss.SnakeModel(**model_kw), ss.Serpentine(**COULOMB_GAIT),
                      duration=COULOMB_DURATION, dt=dt, solver="implicit", record_dt=record_dt)


def _coulomb_errors(traj, ref, every=1):
    return {key: float(np.max(np.abs(np.asarray(getattr(traj, key))
                                     - ref[REF_KEY.get(key, key)][::every])))
            for key in COULOMB_KEYS}


COULOMB_REF_GAIT = dict(kind="serpentine", delta=2 * np.pi / 4, **COULOMB_GAIT)


def test_exact_coulomb_steps_match_reference_at_equal_steps():
    h = 0.01
    ref = R.implicit_rollout(COULOMB_MODEL, COULOMB_REF_GAIT, h, COULOMB_DURATION)
    assert ref["slsqp_failures"] == 0
    errs = _coulomb_errors(_coulomb_core(COULOMB_MODEL, h, h), ref)
    _report("coulomb, equal steps h = 0.01", errs)
    for key, err in errs.items():
        assert err < COULOMB_ATOL[key], (key, err)
    # Not vacuous: the snake slides and turns, and contacts stick (where the exact law
    # differs most from tanh) in a good part of the steps.
    assert np.ptp(ref["com"][:, 0]) > 1e-2 and np.ptp(ref["heading"]) > 5e-2
    print(f"steps with a sticking contact: {np.mean(ref['stuck'] > 0):.0%}, "
          f"sticking directions per step: {np.mean(ref['stuck']):.1f} of 8")
    assert np.mean(ref["stuck"] > 0) > 0.2
    # mu_n off by 1e-6 (relative) is seen.
    wrong = dict(COULOMB_MODEL, mu_n=COULOMB_MODEL["mu_n"] * (1 + 1e-6))
    errs = _coulomb_errors(_coulomb_core(wrong, h, h), ref)
    _report("coulomb, equal steps, mu_n (1 + 1e-6)", errs)
    assert errs["com"] > 10 * COULOMB_ATOL["com"]
    assert errs["com_vel"] > 10 * COULOMB_ATOL["com_vel"]


#: The exact law's solution is not smooth where a contact switches between stick and slip
#: or its slip direction reverses, so BDF2's second order does not fully carry over: the
#: error falls unevenly, at a measured order 1.67 (CoM) and 1.48 (heading) over
#: dt = 0.04 -> 0.005. Asserted: above 1.3, and falling at every halving.
COULOMB_MIN_ORDER = 1.3
#: Error at dt = 0.01 against the fine-step reference: the measured one (com 2.0e-4 m,
#: heading 1.35e-3 rad) times 2.
COULOMB_ATOL_AT_1E_2 = {"com": 4e-4, "heading": 2.7e-3}


def test_exact_coulomb_converges_to_fine_step_reference():
    fine = 0.00125
    record_dt = 0.05
    ref = R.implicit_rollout(COULOMB_MODEL, COULOMB_REF_GAIT, fine, COULOMB_DURATION)
    every = int(round(record_dt / fine))
    steps = (0.04, 0.02, 0.01, 0.005)
    errs = {h: _coulomb_errors(_coulomb_core(COULOMB_MODEL, h, record_dt), ref, every)
            for h in steps}
    for h in steps:
        _report(f"coulomb dt = {h} against reference at dt = {fine}", errs[h])
    for key in ("com", "heading"):
        e = [errs[h][key] for h in steps]
        assert all(a > b for a, b in zip(e[:-1], e[1:])), (key, e)
        order = np.log(e[0] / e[-1]) / np.log(steps[0] / steps[-1])
        print(f"{key}: order over dt {steps[0]} -> {steps[-1]}: {order:.2f}")
        assert order > COULOMB_MIN_ORDER, (key, order)
        assert errs[0.01][key] < COULOMB_ATOL_AT_1E_2[key], (key, errs[0.01][key])


# ---------------------------------------------------------------------------
# The environment's observations
# ---------------------------------------------------------------------------

CONTROL_PERIOD = 0.05
ENV_STEPS = 12
#: The implicit physics step of the comparison: the scenes' 0.05 s (one step per control
#: period) would put the solver's own error on top of what is compared here.
ENV_PHYSICS_DT = 5e-4

#: |observation - reference| allowed per group (units of the group), at physics_dt = 5e-4:
#: the implicit solver's second-order error there (measured: kappa 2.4e-5, kappa_dot 7.9e-5,
#: velocity 9.6e-7, heading_rate 2.7e-5, heading_error 4.5e-7, lateral_offset 3.1e-8,
#: goal_distance 6.4e-8), times 2; plus float32 rounding (6e-8 of the value) for the exact
#: groups.
ENV_ATOL = {
    "kappa": 5e-5, "kappa_dot": 1.6e-4, "velocity": 2e-6, "heading_rate": 6e-5,
    "heading_error": 1e-6, "lateral_offset": 7e-8, "goal_distance": 1.3e-7, "valves": 0.0,
    "clock": 6e-8,
}


def _env_actions():
    """The square-wave gait at 1.25 Hz, held per control period: a fixed valve sequence."""
    drive = R.ValveDrive(dict(kind="square_wave", frequency=1.25, pressure=3.75,
                              delta=2 * np.pi / 5), 5)
    return np.array([drive.at((k + 0.5) * CONTROL_PERIOD)[0] for k in range(ENV_STEPS)],
                    dtype=np.int8)


@pytest.fixture(scope="module")
def env_reference():
    """The reference rollout of the scenes' snake (paper_simulation, randomize off) under
    the fixed valve sequence at 3.75 psi, recorded at every control step."""
    model = ss.SnakeModel.paper_simulation().to_dict()
    actions = _env_actions()
    sched = dict(kind="schedule", times=np.arange(ENV_STEPS) * CONTROL_PERIOD, valves=actions,
                 pressure=3.75)
    t = np.arange(ENV_STEPS + 1) * CONTROL_PERIOD
    # DOP853 at rtol 1e-9: its error (below 1e-9 of each group's scale, measured against
    # Radau at 1e-10) is far below ENV_ATOL; the ODE between switches is smooth.
    return R.reference_rollout(model, sched, t, rtol=1e-9, atol=1e-11, method="DOP853")


#: Goal task made deterministic: the goal is drawn at goal_distance body lengths (here
#: exactly 5) in the direction of the heading plus U[-goal_angle, goal_angle] (here 0).
GOAL_OVERRIDES = {"task.goal_angle": 0.0, "task.goal_distance": [5.0, 5.0]}

#: Observation entries whose sign is a convention: each, flipped in the reference, must
#: fail the comparison (so that the check sees a wrong sign), with its group's tolerance.
SIGNED = {"v_forward": "velocity", "v_lateral": "velocity", "heading_rate": "heading_rate",
          "sin_heading_error": "heading_error", "lateral_offset": "lateral_offset"}


@pytest.mark.parametrize("task", ["straight", "goal"])
def test_env_observations_match_reference(env_reference, task):
    overrides = {"physics_dt": ENV_PHYSICS_DT, **(GOAL_OVERRIDES if task == "goal" else {})}
    env = SoftSnakeEnv(scene=task, randomize=False, overrides=overrides)
    structure = env.unwrapped.observation_structure
    assert list(structure) == ["kappa", "kappa_dot", "velocity", "heading_rate",
                               "heading_error", "lateral_offset", "goal_distance", "valves",
                               "clock"]
    model = ss.SnakeModel.paper_simulation()
    assert env.unwrapped.control_period == CONTROL_PERIOD
    goal = None
    if task == "goal":
        goal = np.array([5.0 * model.body_length, 0.0])  # start: CoM 0, heading 0
    names = env.unwrapped.obs_names
    obs, _ = env.reset(seed=0)
    actions = _env_actions()
    worst = dict.fromkeys(structure, 0.0)
    flipped = dict.fromkeys(SIGNED, 0.0)
    for k in range(ENV_STEPS):
        obs, *_ = env.step(actions[k])
        want_groups = R.observations(env_reference, k + 1, task=task, goal=goal)
        want = np.concatenate([np.ravel(want_groups[g]) for g in structure])
        got = obs.astype(float)
        for group, sl in structure.items():
            worst[group] = max(worst[group], float(np.max(np.abs(got[sl] - want[sl]))))
        for name in SIGNED:
            i = names.index(name)
            flipped[name] = max(flipped[name], abs(got[i] + want[i]))
    env.close()
    print(f"\n[env {task}] max |obs - reference|: "
          + ", ".join(f"{g} {v:.1e}" for g, v in worst.items()))
    for group, err in worst.items():
        assert err <= ENV_ATOL[group], (task, group, err)
    # Each signed group, compared with the sign of the reference flipped, fails by far.
    print(f"[env {task}] with the reference's sign flipped: "
          + ", ".join(f"{g} {v:.1e}" for g, v in flipped.items()))
    for name, err in flipped.items():
        assert err > 100 * ENV_ATOL[SIGNED[name]], (task, name, err)
