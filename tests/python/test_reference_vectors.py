"""Check the slow reference model against the shared test vectors, plus invariants.

The vectors live in ``shared/testvectors/short_rollouts.json`` beside the repository
clone (e.g. ``/work/main`` and ``/work/shared``). Set ``SOFTSNAKE_TESTVECTORS`` to the
file (or to its directory) to override. A missing file is a test FAILURE, never a skip.

Run: ``python -m pytest tests/python/test_reference_vectors.py -q`` (add ``-s`` to see
the measured errors).
"""

from __future__ import annotations

import importlib
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

# The reference module sits beside this file; make it importable under any pytest
# import mode (no conftest / package needed).
sys.path.insert(0, str(Path(__file__).resolve().parent))
_ref = importlib.import_module("reference_model")
SnakeODE = _ref.SnakeODE
kinematics = _ref.kinematics
reference_rollout = _ref.reference_rollout
sinc = _ref.sinc

VECTOR_FILE = "short_rollouts.json"
VECTOR_REL = Path("shared") / "testvectors" / VECTOR_FILE
ENV_VAR = "SOFTSNAKE_TESTVECTORS"

#: Agreement required with the shared vectors (absolute; m and rad). Holds the
#: README's claim (Tests section, reference_model.py) "it matches the test vectors to
#: 4e-13": measured 4.2e-13 (heading/theta of n6_simplified), asserted within 2.5x.
VECTOR_ATOL = 1e-12
RECORD_KEYS = ("com", "heading", "theta", "links")


def find_vectors() -> tuple[Path | None, str]:
    """Locate the vector file; returns (path or None, explanation of where we looked)."""
    env = os.environ.get(ENV_VAR)
    if env:
        p = Path(env)
        if p.is_dir():
            p = p / VECTOR_FILE
        if p.is_file():
            return p, f"from ${ENV_VAR}"
        return None, f"${ENV_VAR}={env!r} is set but {p} is not a file"
    looked = []
    for d in Path(__file__).resolve().parents:
        cand = d / VECTOR_REL
        looked.append(str(cand))
        if cand.is_file():
            return cand, "found by walking up from the test file"
    committed = Path(__file__).resolve().parents[1] / "data" / VECTOR_FILE
    looked.append(str(committed))
    if committed.is_file():
        return committed, "the copy committed under tests/data"
    return None, f"${ENV_VAR} not set and none of these exist: {', '.join(looked)}"


VECTOR_PATH, VECTOR_WHERE = find_vectors()


def load_cases() -> list[dict]:
    if VECTOR_PATH is None:
        pytest.fail(
            f"test vectors {VECTOR_FILE} not found: {VECTOR_WHERE}", pytrace=False
        )
    with open(VECTOR_PATH) as fh:
        data = json.load(fh)
    cases = data.get("cases", [])
    if not cases:
        pytest.fail(f"{VECTOR_PATH} holds no cases", pytrace=False)
    return cases


def _case_ids() -> list[str]:
    """Case names for parametrisation; a placeholder if the file is missing (so that
    the test is collected and fails loudly instead of being silently absent)."""
    if VECTOR_PATH is None:
        return ["<vectors-not-found>"]
    with open(VECTOR_PATH) as fh:
        names = [
            c.get("name", f"case{i}")
            for i, c in enumerate(json.load(fh).get("cases", []))
        ]
    return names or ["<no-cases>"]


def test_vectors_file_found():
    cases = load_cases()
    assert len(cases) >= 2, (
        f"expected at least 2 cases in {VECTOR_PATH}, got {len(cases)}"
    )


@pytest.mark.parametrize("name", _case_ids())
def test_reference_matches_vectors(name):
    cases = {c.get("name", f"case{i}"): c for i, c in enumerate(load_cases())}
    if name not in cases:
        pytest.fail(f"case {name!r} not in {VECTOR_PATH}", pytrace=False)
    case = cases[name]
    recs = case["records"]
    assert recs, f"case {name} has no records"
    t = np.array([r["t"] for r in recs])
    out = reference_rollout(case["model"], case["gait"], t)
    errors = {}
    for key in RECORD_KEYS:
        want = np.array([r[key] for r in recs], dtype=float)
        got = out[key]
        assert got.shape == want.shape, (
            f"{name}/{key}: shape {got.shape} vs vectors {want.shape}"
        )
        errors[key] = float(np.max(np.abs(got - want)))
    report = ", ".join(f"{k} {v:.3e}" for k, v in errors.items())
    print(f"\n[{name}] max abs error vs vectors: {report}")
    bad = {k: v for k, v in errors.items() if not v <= VECTOR_ATOL}
    assert not bad, (
        f"{name}: reference differs from vectors by more than {VECTOR_ATOL}: {report}"
    )


# ---------------------------------------------------------------------------
# Invariants of the reference itself
# ---------------------------------------------------------------------------

MODEL5 = {
    "n_links": 5,
    "l1": 0.01,
    "l2": 0.025,
    "mass": 0.1,
    "inertia": 4e-6,
    "mu_t": 0.1,
    "mu_n": 0.9,
    "gravity": 9.81,
    "friction": "tanh",
    "friction_eps": 2e-3,
}
GAIT5 = {
    "kind": "serpentine",
    "amplitude": 20.0,
    "omega": 2 * np.pi / 1.5,
    "delta": 2 * np.pi / 5,
    "bias": 0.0,
}


def test_sinc_and_kinematics_basics():
    # sinc: both branches agree at the switch, value and complex-step derivative.
    for x0 in (0.0, 1e-2 * (1 - 1e-12), 1e-2 * (1 + 1e-12), 0.3, -2.0):
        val = sinc(np.array(x0))
        exact = 1.0 if x0 == 0.0 else np.sin(x0) / x0
        assert abs(val - exact) < 1e-15
        h = 1e-30
        deriv = sinc(np.array(x0 + 1j * h)).imag / h
        exact_d = 0.0 if x0 == 0.0 else (x0 * np.cos(x0) - np.sin(x0)) / x0**2
        assert abs(deriv - exact_d) < 1e-13
    # Straight body: links on a line along the heading, spaced 2 l1 + l2, head first.
    psi = 0.7
    theta, links = kinematics(MODEL5, psi, (0.3, -0.2), np.zeros(4))
    assert np.allclose(theta, psi, atol=1e-15)
    assert np.allclose(links.mean(axis=0), (0.3, -0.2), atol=1e-15)
    step = links[0] - links[1]
    assert np.allclose(
        step, (2 * MODEL5["l1"] + MODEL5["l2"]) * np.array([np.cos(psi), np.sin(psi)])
    )
    # Round trip of the curvature convention kappa_i = (theta_i - theta_{i+1}) / l2.
    kappa = np.array([3.0, -7.0, 0.0, 11.0])
    theta, _ = kinematics(MODEL5, 0.2, (0, 0), kappa)
    assert np.allclose(-np.diff(theta) / MODEL5["l2"], kappa, atol=1e-12)
    assert abs(theta.mean() - 0.2) < 1e-15


def _central_diff(y, h):
    """4th-order central difference along axis 0 (interior points only)."""
    return (y[:-4] - 8 * y[1:-3] + 8 * y[3:-1] - y[4:]) / (12 * h)


def test_frictionless_keeps_com_and_angular_momentum():
    """mu_t = mu_n = 0: CoM fixed, L about the CoM constant, yet the heading drifts
    (geometric phase). L is recomputed from the *recorded* trajectory by finite
    differences, which independently checks the psi_dot recovery and the
    complex-step shape velocities."""
    model = dict(MODEL5, mu_t=0.0, mu_n=0.0)
    gait = dict(
        GAIT5,
        bias=[2.0, -1.0, 0.5, 3.0],
        phase=[0.0, 0.1, -0.2, 0.3],
        amplitude_scale=[1, 0.9, 1.1, 1],
    )
    h = 1e-3
    t = np.arange(0.0, 1.0 + h / 2, h)
    out = reference_rollout(model, gait, t, method="DOP853", rtol=1e-12, atol=1e-14)
    n, m, J = model["n_links"], model["mass"], model["inertia"]

    com_from_links = out["links"].mean(axis=1)
    assert np.max(np.abs(out["com"])) < 1e-12
    assert np.max(np.abs(com_from_links)) < 1e-12
    assert np.max(np.abs(out["heading"] - out["theta"].mean(axis=1))) < 1e-12

    theta_dot = _central_diff(out["theta"], h)
    rho = out["links"][2:-2] - out["com"][2:-2, None, :]
    rho_dot = _central_diff(out["links"], h) - _central_diff(out["com"], h)[:, None, :]
    L_fd = J * theta_dot.sum(axis=1) + m * np.sum(
        rho[..., 0] * rho_dot[..., 1] - rho[..., 1] * rho_dot[..., 0], axis=1
    )
    L0 = out["ang_mom"][0]
    # Scale of the individual terms, to make the check relative.
    rho_dot0 = _central_diff(out["links"], h)[:, :, :]
    L_scale = (
        m * np.max(np.linalg.norm(rho, axis=2) * np.linalg.norm(rho_dot0, axis=2)) * n
    )
    drift_fd = np.max(np.abs(L_fd - L0)) / L_scale
    drift_state = np.max(np.abs(out["ang_mom"] - L0)) / L_scale
    heading_change = np.ptp(out["heading"])
    print(
        f"\n[frictionless] L0 {L0:.3e}, scale {L_scale:.3e}, rel drift fd {drift_fd:.2e}, "
        f"state {drift_state:.2e}, heading range {heading_change:.3e} rad"
    )
    assert abs(L0) > 1e-3 * L_scale, "test is vacuous: initial angular momentum ~ 0"
    assert heading_change > 1e-2, "test is vacuous: heading did not move"
    assert drift_state < 1e-10
    assert drift_fd < 1e-7


def test_continuous_when_curvature_crosses_zero():
    """bias 0 (kappa_1(0) = 0 exactly, and every kappa crosses 0 in the window) vs
    bias 1e-9: results must differ by O(1e-9), i.e. nothing singular at straight
    segments. (rtol 1e-9 here: this compares two runs, it is not an accuracy test.)"""
    model = dict(MODEL5, friction_eps=5e-3)  # a little less stiff: keeps the test quick
    t_end = 0.65
    t_fine = np.linspace(0.0, t_end, 2001)
    kappa_fine = np.array(
        [_ref.gait_curvature(GAIT5, model["n_links"], tt) for tt in t_fine]
    )
    assert kappa_fine[0, 0] == 0.0
    assert np.all(np.any(np.diff(np.sign(kappa_fine), axis=0) != 0, axis=0)), (
        "every segment must go straight in the window"
    )
    t = np.linspace(0.0, t_end, 6)
    a = reference_rollout(model, dict(GAIT5, bias=0.0), t, rtol=1e-9)
    b = reference_rollout(model, dict(GAIT5, bias=1e-9), t, rtol=1e-9)
    diffs = {k: float(np.max(np.abs(a[k] - b[k]))) for k in RECORD_KEYS}
    print(
        "\n[continuity] max |bias 0 - bias 1e-9|: "
        + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items())
    )
    assert np.ptp(a["com"][:, 0]) > 1e-3, "test is vacuous: the snake did not move"
    for k, v in diffs.items():
        assert v < 1e-7, f"{k}: {v}"


def test_momentum_balance_matches_friction():
    """The rates of the momentum state are the friction force and moment (sanity of
    the RHS bookkeeping), and psi_dot = 0 at t = 0 as required."""
    ode = SnakeODE(MODEL5, GAIT5)
    y0 = ode.initial_state()
    st = ode.velocities(0.0, y0)
    assert abs(st["psi_dot"]) < 1e-14
    assert np.allclose(st["p_dot"], 0.0)
    y = y0 + np.array([0.0, 0.0, 0.3, 1e-3, -2e-3, 1e-6])
    st = ode.velocities(0.37, y)
    f = ode.friction(st["theta"], st["v"])
    dy = ode(0.37, y)
    assert np.allclose(dy[3:5], f.sum(axis=0), rtol=0, atol=1e-15)
    assert np.isclose(
        dy[5], np.sum(st["rho"][:, 0] * f[:, 1] - st["rho"][:, 1] * f[:, 0]), rtol=1e-14
    )
    # Friction opposes sliding: power is never positive.
    assert np.sum(f * st["v"]) <= 0.0
