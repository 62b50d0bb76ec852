"""The benchmark scripts run and measure what they claim (smoke runs, a few seconds)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

import softsnake as ss

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import soak  # noqa: E402
import work_precision  # noqa: E402


def test_work_precision_quick_run_writes_tables_and_plots(tmp_path):
    assert work_precision.main(["--quick", "--out", str(tmp_path)]) == 0
    for name in ("work_precision.md", "work_precision.json", "work_precision.png", "work_precision_shape.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    out = json.loads((tmp_path / "work_precision.json").read_text())
    # the references are converged: each agrees with a looser one far below the errors measured
    for ref in out["references"]:
        assert ref["uncertainty"]["com"] < 5e-5, ref
    rows = {(r["run"]["law"], r["run"]["solver"], r["run"]["dt"], r["run"]["rtol"]): r for r in out["sweeps"]}
    # the implicit solver converges towards the reference of its own friction law
    for law in ("tanh 1e-3", "coulomb"):
        coarse = rows[(law, "implicit", 1e-2, 1e-6)]["errors"]["com"]
        fine = rows[(law, "implicit", 1e-3, 1e-6)]["errors"]["com"]
        assert fine < coarse, (law, fine, coarse)
    assert rows[("tanh 1e-3", "dopri5", 1e-2, 1e-6)]["errors"]["com"] < 1e-6
    # with prescribed curvatures the shape in the CoM frame is the gait's: round-off
    assert all(r["errors"]["shape"] < 1e-9 for r in out["sweeps"])
    # the regularisation error (tanh 1e-3 against exact Coulomb) dwarfs the time-step error
    (reg,) = out["regularisation"]
    assert reg["errors"]["com"] > 100 * rows[("tanh 1e-3", "implicit", 1e-3, 1e-6)]["errors"]["com"]
    text = (tmp_path / "work_precision.md").read_text()
    assert "## Time-step error" in text and "## Regularisation error" in text


def test_chatter_measure_separates_explicit_chatter_from_smooth_motion():
    model, gait = work_precision.scenarios()["straight"]
    smooth = ss.rollout(model, gait, duration=1.0, dt=1e-4, solver="euler", record_dt=1e-4)
    chatter = ss.rollout(model, gait, duration=1.0, dt=1e-3, solver="euler", record_dt=1e-3)
    implicit = ss.rollout(model, gait, duration=1.0, dt=1e-3, solver="implicit", record_dt=1e-3)
    assert soak.chatter_fraction(smooth) < 0.05
    assert soak.chatter_fraction(implicit) < 0.05
    assert soak.chatter_fraction(chatter) > 0.05 + soak.CHATTER_FRACTION


@pytest.mark.parametrize(("solver", "dt"), [("euler", 1e-3), ("implicit", 1e-3), ("implicit", 2.5e-2)])
def test_stability_criterion(solver, dt):
    # the valve gait at a coarse step flips often at its own extrema: that is not chatter
    model, gait = work_precision.scenarios()["valves"]
    ke_ref = soak.max_ke(model, gait, 1e-4, "implicit", duration=3.0)
    ok, why = soak.stable(model, gait, dt, solver, ke_ref, duration=3.0)
    assert ok == (solver == "implicit"), why
