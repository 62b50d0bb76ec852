"""The paper's Fig. 17 sweep as the README names it (the periodic method, implicit
solver at 5 ms) against the converged reference (30 s rollouts at 1 ms) at every
one of its 1736 grid points, and the paper's two observations on it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import softsnake.fig17 as f17

REFERENCE = Path(__file__).resolve().parents[2] / "benchmarks" / "fig17_reference.json"


@pytest.fixture(scope="module")
def reference() -> dict:
    return json.loads(REFERENCE.read_text())


@pytest.fixture(scope="module")
def fast_sweep() -> np.ndarray:
    speeds, _ = f17.sweep()
    return speeds


def test_reference_is_the_current_model(reference):
    # the stored reference still is what the code computes (three grid points)
    ref = np.array(reference["speeds_mm_s"])
    assert ref.shape == (31, 56)
    np.testing.assert_allclose(reference["freqs_hz"], f17.FREQS)
    np.testing.assert_allclose(reference["pressures_psi"], f17.PRESSURES)
    assert reference["method"] == "rollout" and reference["duration_s"] == f17.DURATION
    for i, j in [(0, 20), (15, 0), (30, 55)]:
        s, _ = f17.sweep(dt=reference["dt"], freqs=[f17.FREQS[j]], pressures=[f17.PRESSURES[i]], method="rollout")
        # to the Newton solve's tolerance (a changed model or step moves it far more)
        assert s[0, 0] == pytest.approx(ref[i, j], rel=1e-6), (i, j)


def test_periodic_method_equals_long_rollouts_at_the_same_step():
    # stopping once the motion repeats changes the speed by about 4 tol
    freqs, pressures = f17.FREQS[::11], f17.PRESSURES[::15]
    fast, _, info = f17.periodic_sweep(freqs=freqs, pressures=pressures)
    slow, _ = f17.sweep(freqs=freqs, pressures=pressures, method="rollout")
    np.testing.assert_allclose(fast, slow, rtol=10 * f17.TOL)
    assert info["converged"].all() and info["duration"].max() < f17.DURATION
    assert fast.shape == info["steps"].shape == (3, 6)


def test_every_grid_point_is_within_one_percent(reference, fast_sweep):
    ref = np.array(reference["speeds_mm_s"])
    err = np.abs(fast_sweep / ref - 1.0)
    worst = np.unravel_index(np.argmax(err), err.shape)
    where = f"{f17.FREQS[worst[1]]:.2f} Hz, {f17.PRESSURES[worst[0]]:.2f} psi"
    assert err.max() < 0.01, f"{100 * err.max():.2f} % at {where}"


def test_the_papers_two_observations(fast_sweep):
    peak = fast_sweep.max(axis=1)
    # speed rises with pressure ...
    assert np.all(np.diff(peak) > 0)
    # ... then saturates: the gain over the upper third of the pressures is a
    # fraction of the gain over the lower third
    gain_low, gain_high = peak[10] - peak[0], peak[30] - peak[20]
    assert 0 < gain_high < 0.5 * gain_low, (gain_low, gain_high)
    # at every pressure the fastest frequency is inside the range, not at an end
    best = np.argmax(fast_sweep, axis=1)
    assert np.all((best > 0) & (best < len(f17.FREQS) - 1))
    assert np.all(fast_sweep[np.arange(31), best] > 1.2 * fast_sweep[:, 0])
    assert np.all(fast_sweep[np.arange(31), best] > 1.2 * fast_sweep[:, -1])


def test_speed_measures():
    t = np.linspace(0.0, 30.0, 601)
    wiggle = 0.003 * np.sin(2 * np.pi * 0.7 * t)
    com = np.stack([0.02 * t + 0.1 * wiggle, -0.01 * t + wiggle], axis=1)
    assert f17.com_speed(t, com, t0=10.0) == pytest.approx(np.hypot(0.02, 0.01), rel=2e-3)
    with pytest.raises(ValueError, match="two records"):
        f17.com_speed(t[:3], com[:3], t0=10.0)
    # records one period apart: the wiggle cancels exactly
    period = 1 / 0.7
    tp = np.arange(10) * period
    comp = np.stack([0.02 * tp + 0.0003, -0.01 * tp + 0.003], axis=1)
    assert f17.period_speed(comp, period) == pytest.approx(np.hypot(0.02, 0.01), rel=1e-12)
    with pytest.raises(ValueError, match="two records"):
        f17.period_speed(comp[:1], period)


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="method"):
        f17.sweep(freqs=[0.7], pressures=[4.0], method="fast")
    with pytest.raises(ValueError, match="two periods"):
        f17.sweep(freqs=[0.16], pressures=[4.0], method="rollout", duration=10.0)
    with pytest.raises(RuntimeError, match="did not settle"):
        f17.periodic_sweep(freqs=[0.7], pressures=[4.0], max_duration=1.6)
    with pytest.raises(ValueError, match="tol"):
        f17.periodic_sweep(freqs=[0.7], pressures=[4.0], tol=0.0)


def test_the_optimal_frequency_rises_with_pressure_as_published(fast_sweep):
    # README ("tau1 = 0.12 s, tau2 = 0.30 s ... 0.62 Hz at 3.125 psi rising to 0.82 Hz
    # at 5 psi") and docs/benchmarks.md ("3.12 psi: 0.62 Hz, 3.75 psi: 0.72 Hz, 4.38
    # psi: 0.77 Hz, 5.00 psi: 0.82 Hz"): the fastest grid frequency of the sweep the
    # README names, to the stated two decimals (the grid spacing is 0.024 Hz)
    best = f17.optimal_frequencies(fast_sweep)
    for i, stated in [(0, 0.62), (10, 0.72), (20, 0.77), (30, 0.82)]:
        assert best[i] == pytest.approx(stated, abs=0.005), (f17.PRESSURES[i], best[i])
