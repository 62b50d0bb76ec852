"""The compliant actuator (docs/model.md section 8) of the Rust core against the
independent reference (reference_model.CompliantODE): Lagrange's equations written
for the momenta of ``q = (p, psi, kappa)``, the mass matrix and the velocity products
from complex-step derivatives of the link positions, the moments and the friction as
generalised forces by virtual work, integrated by scipy's Radau.

Each comparison also runs a deliberately wrong case (the core with the bending
stiffness off by 1e-3, or the reference with the damping's sign flipped) and asserts
that the comparison then fails.

Run with ``-s`` to see the measured agreements.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

import numpy as np
import pytest

import softsnake as ss

sys.path.insert(0, str(Path(__file__).resolve().parent))
R = importlib.import_module("reference_model")

#: The compliant prototype (paper_robot_compliant: Table 2's floor, mu_t 0.0966 and
#: mu_n 0.68, EI 1.18e-3 N m^2) with N = 4 and friction_eps = 5 mm/s, which keeps the
#: reference's Radau integration quick (the tanh law's stiffness is not what is compared).
MODEL = ss.SnakeModel.paper_robot_compliant().replace(n_links=4, friction_eps=5e-3)
GAIT = dict(frequency=1.0, pressure=3.75)
DURATION = 0.8
RECORD_DT = 0.05
KEYS = ("com", "heading", "theta", "links", "kappa", "com_vel", "heading_rate",
        "kinetic_energy", "angular_momentum")
REF_KEY = {"heading_rate": "psi_dot", "angular_momentum": "ang_mom"}

#: dopri5 (rtol 1e-10) against the reference (Radau, rtol 1e-10), absolute (m, rad, 1/m,
#: m/s, rad/s, J, kg m^2/s): the two integrators' precision. Measured over the 0.8 s:
#: com 1.8e-13, heading 5.1e-13, theta 4.0e-12, links 1.9e-13, kappa 1.3e-10 (of a 15 1/m
#: swing), com_vel 3.9e-12, heading_rate 3.3e-11, kinetic_energy 1.7e-14,
#: angular_momentum 5.9e-15; each asserted within 10x.
DOPRI_ATOL = {
    "com": 1.8e-12, "heading": 5e-12, "theta": 4e-11, "links": 1.8e-12, "kappa": 1.3e-9,
    "com_vel": 3.8e-11, "heading_rate": 3.2e-10, "kinetic_energy": 1.7e-13,
    "angular_momentum": 5.8e-14,
}
DOPRI = dict(dt=1e-2, solver="dopri5", rtol=1e-10, atol=1e-13)


def _ref_gait():
    return dict(kind="square_wave", delta=2 * np.pi / MODEL.n_links, **GAIT)


def _times(duration, record_dt=RECORD_DT):
    return np.round(np.arange(0.0, duration + 1e-9, record_dt), 12)


@pytest.fixture(scope="module")
def reference():
    return R.reference_rollout(MODEL.to_dict(), _ref_gait(), _times(DURATION), rtol=1e-10,
                               atol=1e-12)


def _core(model, duration=DURATION, record_dt=RECORD_DT, **kw):
    return ss.rollout(model, ss.SquareWaveValves(**GAIT), duration=duration,
                      record_dt=record_dt, **kw)


def _errors(traj, ref):
    return R.max_errors(traj, ref, KEYS, REF_KEY)


_report = R.report


def test_compliant_dopri5_matches_reference(reference):
    errs = _errors(_core(MODEL, **DOPRI), reference)
    _report("compliant dopri5", errs)
    for key, err in errs.items():
        assert err < DOPRI_ATOL[key], (key, err)
    # Not vacuous: the floor loads the segments (the loaded curvature differs from the
    # free one by more than 1 1/m) and the snake moves and turns.
    free = ss.rollout(MODEL.replace(actuator="kinematic"), ss.SquareWaveValves(**GAIT),
                      duration=DURATION, record_dt=RECORD_DT, **DOPRI)
    assert np.max(np.abs(free.kappa - reference["kappa"])) > 1.0
    assert np.ptp(reference["com"][:, 0]) > 1e-3 and np.ptp(reference["heading"]) > 5e-2
    # The bending stiffness off by 1e-3 (relative) is seen.
    stiffer = MODEL.replace(bending_stiffness=MODEL.bending_stiffness * (1 + 1e-3))
    errs = _errors(_core(stiffer, **DOPRI), reference)
    _report("compliant dopri5, bending_stiffness (1 + 1e-3)", errs)
    for key in ("kappa", "com", "heading"):
        assert errs[key] > 100 * DOPRI_ATOL[key], (key, errs[key])


#: With the damping's sign flipped the segments' fast bending mode grows instead of
#: decaying (within a millisecond), so the flipped reference is integrated over 2 ms only,
#: recorded every 0.5 ms; the comparison fails there already. Measured: kappa 0.068 1/m,
#: com 9.9e-9 m, heading 2.0e-5 rad.
FLIP_DURATION = 2e-3
FLIP_RECORD_DT = 5e-4


def test_a_wrong_damping_sign_in_the_reference_fails_the_comparison():
    t = _times(FLIP_DURATION, FLIP_RECORD_DT)
    for sign, label in ((1.0, "the reference"), (-1.0, "the reference, damping sign flipped")):
        ref = R.reference_rollout(MODEL.to_dict(), _ref_gait(), t, rtol=1e-10, atol=1e-12,
                                  damping_sign=sign)
        core = _core(MODEL, duration=FLIP_DURATION, record_dt=FLIP_RECORD_DT, **DOPRI)
        errs = _errors(core, ref)
        _report(f"compliant dopri5 over {FLIP_DURATION} s against {label}", errs)
        for key in ("kappa", "com", "heading"):
            if sign > 0:
                assert errs[key] < DOPRI_ATOL[key], (key, errs[key])
            else:
                assert errs[key] > 1e3 * DOPRI_ATOL[key], (key, errs[key])


#: The core's implicit compliant step (docs/model.md section 8.4) against the reference,
#: at 2 ms and 1 ms: second order, halving the step divides the error by about 4.
#: Measured ratios: com 3.92, heading 3.97, kappa 3.98, com_vel 3.71, heading_rate 3.99;
#: accepted 3 to 6 (a first-order step, ratio 2, fails).
ORDER_RATIO = (3.0, 6.0)
IMPLICIT_KEYS = ("com", "heading", "kappa", "com_vel", "heading_rate")
#: Its error at 1 ms (absolute; m, rad, 1/m, m/s, rad/s): the measured one (com 1.68e-7,
#: heading 4.44e-6, kappa 8.52e-4, com_vel 5.51e-6, heading_rate 1.46e-5) times 2.
IMPLICIT_ATOL = {"com": 3.4e-7, "heading": 9e-6, "kappa": 1.7e-3, "com_vel": 1.1e-5,
                 "heading_rate": 3e-5}


def test_compliant_implicit_step_is_second_order_against_reference(reference):
    coarse = _errors(_core(MODEL, dt=2e-3, solver="implicit"), reference)
    fine = _errors(_core(MODEL, dt=1e-3, solver="implicit"), reference)
    _report("compliant implicit, dt = 2e-3", coarse)
    _report("compliant implicit, dt = 1e-3", fine)
    ratios = {k: coarse[k] / fine[k] for k in IMPLICIT_KEYS}
    print("error ratios: " + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()))
    for key in IMPLICIT_KEYS:
        assert ORDER_RATIO[0] < ratios[key] < ORDER_RATIO[1], (key, ratios[key])
        assert fine[key] < IMPLICIT_ATOL[key], (key, fine[key])
    # The bending stiffness off by 1e-3: the error at 1 ms exceeds the bounds (measured:
    # com 1.03e-5, kappa 2.28e-3).
    stiffer = MODEL.replace(bending_stiffness=MODEL.bending_stiffness * (1 + 1e-3))
    errs = _errors(_core(stiffer, dt=1e-3, solver="implicit"), reference)
    _report("compliant implicit, dt = 1e-3, bending_stiffness (1 + 1e-3)", errs)
    assert errs["com"] > 10 * IMPLICIT_ATOL["com"]
    assert errs["kappa"] > IMPLICIT_ATOL["kappa"]
