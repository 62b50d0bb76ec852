"""System identification on a synthetic recording: the fit recovers the snake that made it;
against a richer snake it still reproduces the motion, names what it cannot determine and
recovers it from the extra experiments; its uncertainties cover the true errors."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import cma  # noqa: F401  (a test dependency: missing, the suite fails)
import gymnasium as gym
import numpy as np
import pytest

import softsnake as ss
from softsnake.tools import calibrated_scene, fit_model, write_recording, write_schedule
from softsnake.tools.experiments import (
    bend_curvature,
    pull_force,
    read_bend_test,
    read_pull_test,
    read_step_test,
    write_bend_test,
    write_pull_test,
    write_step_test,
)
from softsnake.tools.fit import Parametrisation
from softsnake.tools.recording import RecordingError
from softsnake.tools.synthetic import (
    example_truth,
    identification_schedule,
    richer_truth,
    synthesize,
    synthesize_bend_test,
    synthesize_pull_test,
    synthesize_step_test,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

import sysid_coverage  # noqa: E402


@pytest.fixture(scope="module")
def fitted():
    truth = example_truth()
    sched = identification_schedule(5, duration=30.0)
    # 15 fps, 1 mm marker noise, 5 dropped frames, fixed seed
    rec = synthesize(truth, sched, duration=30.0, fps=15.0, noise=1e-3, dropped=5, seed=0)
    res = fit_model(rec, sched, ss.SnakeModel.paper_robot(), seed=1)
    return truth, sched, rec, res


def test_fit_recovers_friction_time_constants_and_offsets(fitted):
    truth, _, _, res = fitted
    tv = Parametrisation(truth).values_by_name()
    print(res.table(truth))
    # README ("From tracked markers to a calibrated snake") and
    # docs/system_identification.md: "recovers the friction within 3.1 %, the time
    # constants within 4.9 % and the offsets that make the snake circle within
    # 0.16 1/m", each asserted with a 10 % margin on the stated figure (the bounds
    # asked for were 5 % and 10 %)
    for name in ("mu_t", "mu_n"):
        assert abs(res.values[name] / tv[name] - 1) <= 1.1 * 0.031, name
    for name in ("tau1", "tau2"):
        assert abs(res.values[name] / tv[name] - 1) <= 1.1 * 0.049, name
    offsets = np.array([res.values[f"segment_offset[{j}]"] for j in range(4)])
    true_offsets = np.array(truth.to_dict()["segment_offset"])
    assert np.abs(offsets - true_offsets).max() <= 1.1 * 0.16, offsets
    # each fitted value comes with a finite, positive uncertainty
    assert all(np.isfinite(res.sd[n]) and res.sd[n] > 0 for n in res.names)
    # started from the nominal snake, which is far from the truth
    assert abs(res.start["mu_n"] / tv["mu_n"] - 1) > 0.08
    assert np.abs(true_offsets).max() > 0.5


def test_fitted_model_reproduces_the_recording(fitted):
    truth, sched, rec, res = fitted
    r = res.residuals
    # README and docs/system_identification.md: "reproduces the CoM path to 0.13 % of
    # the distance and the shapes to an RMS of 0.32 % of the body length", each
    # asserted with a 10 % margin on the stated figure
    assert r["com_error_max_frac"] <= 1.1 * 0.0013, r
    assert r["shape_rms_frac"] <= 1.1 * 0.0032, r
    assert r["distance"] > 1.5
    # the nominal model does not
    from softsnake.tools.measure import compare, measure_recording, measure_trajectory

    nominal = ss.SnakeModel.paper_robot()
    mr = measure_recording(rec, nominal)
    nom = compare(nominal, mr, measure_trajectory(ss.rollout(nominal, sched, 30.0, dt=2e-3, record_dt=1 / 15), mr.t))
    assert nom["com_error_max_frac"] > 3 * r["com_error_max_frac"], (nom, r)


def test_calibrated_model_loads_in_the_rollout_api_and_the_environment(fitted, tmp_path):
    _, _, _, res = fitted
    text = res.toml()
    assert ss.SnakeModel.from_toml(text) == res.model
    env = gym.make("SoftSnake-v0", scene=calibrated_scene(text), randomize=False)
    env.reset(seed=0)
    assert ss.SnakeModel.from_toml(env.unwrapped.batch.env_model_toml(0)) == res.model
    env.close()


def _tool(name, *args):
    return subprocess.run(
        [sys.executable, "-m", f"softsnake.tools.{name}", *map(str, args)], capture_output=True, text=True, timeout=300
    )


def test_command_lines_fit_and_measure(tmp_path):
    # a short recording and a short fit of one group: the CLI runs end to end and writes what it says
    truth = example_truth()
    sched = identification_schedule(5, duration=8.0, blocks=((1.0, 0.6, 4.0),))
    rec = synthesize(truth, sched, duration=8.0, seed=2)
    rec_csv, sched_csv, out = tmp_path / "rec.csv", tmp_path / "sched.csv", tmp_path / "cal.toml"
    write_recording(rec_csv, rec)
    write_schedule(sched_csv, sched)
    run = _tool(
        "fit",
        rec_csv,
        "--valves",
        sched_csv,
        "--out",
        out,
        "--params",
        "segment_offset",
        "--generations",
        3,
        "--popsize",
        6,
        "--polish",
        3,
        "--refine",
        1,
        "--plots",
        tmp_path / "plots",
    )
    assert run.returncode == 0, run.stderr
    assert "segment_offset[3]" in run.stdout and "shape RMS" in run.stdout
    cal = ss.SnakeModel.from_toml(out.read_text())
    assert cal.n_links == 5
    for name in ("curvatures", "shapes", "shape_rms", "com_speed", "path"):
        assert (tmp_path / "plots" / f"{name}.png").stat().st_size > 1000
    run = _tool("measure", rec_csv, "--valves", sched_csv, "--compare", out, "--json", tmp_path / "m.json")
    assert run.returncode == 0, run.stderr
    assert "curvature RMS" in run.stdout and (tmp_path / "m.json").exists()
    bad = _tool("measure", sched_csv)
    assert bad.returncode == 2 and "columns" in bad.stderr


# --- a snake richer than the fit's model ----------------------------------------------


@pytest.fixture(scope="module")
def richer():
    """``richer_truth`` (tubing drag, left/right asymmetry, per-link friction spread)
    on the 30 s schedule, fitted with defaults: without and with a pull test."""
    truth = richer_truth()
    sched = identification_schedule(5, duration=30.0)
    rec = synthesize(truth, sched, duration=30.0, fps=15.0, noise=1e-3, dropped=5, seed=0)
    plain = fit_model(rec, sched, ss.SnakeModel.paper_robot(), seed=1)
    pull = synthesize_pull_test(truth, seed=2)
    pulled = fit_model(rec, sched, ss.SnakeModel.paper_robot(), seed=1, pull=pull)
    return truth, plain, pulled


def test_fit_reproduces_a_richer_snake_it_does_not_contain(richer):
    _, plain, pulled = richer
    print(plain.table(), plain.identifiability(), plain.residuals, pulled.residuals, sep="\n")
    # docs/system_identification.md ("Against a richer snake"): "reproduces the CoM path
    # to 0.77 % of the distance and the shapes to 0.34 % of the body length; with the
    # pull test 1.10 % and 0.36 %", each asserted with a 10 % margin on the stated figure
    for res, com, shape in ((plain, 0.0077, 0.0034), (pulled, 0.0110, 0.0036)):
        assert res.residuals["com_error_max_frac"] <= 1.1 * com, res.residuals
        assert res.residuals["shape_rms_frac"] <= 1.1 * shape, res.residuals
    # and the curvatures to the noise of Algorithm 1 on 1 mm markers (3.06 1/m): within 2 %
    assert plain.residuals["curvature_rms"] <= 1.02 * 3.06


def test_the_friction_scale_is_named_weak_and_a_pull_test_pins_it(richer):
    truth, plain, pulled = richer
    w = truth.n_links * truth.mass * truth.gravity
    # the richer snake's friction factors as a spring scale sees them: its pull forces over its weight
    true_mu = {"mu_t": pull_force(truth, "along") / w, "mu_n": pull_force(truth, "across") / w}
    err = {k: {n: res.values[n] / v - 1 for n, v in true_mu.items()} for k, res in (("plain", plain), ("pull", pulled))}
    print(err, plain.identifiability(), pulled.identifiability(), sep="\n")
    # without the pull test the recording leaves the scale open: the fit is off by more than
    # 30 % (measured 71 % and 69 %) and says so, naming the friction scale (1 sd along it
    # measured 30 %, the ratio's 3 %); the ratio mu_n / mu_t is off by 6.2 %
    # (docs/system_identification.md, "Against a snake richer than the model": each
    # figure asserted at its stated precision)
    assert min(abs(e) for e in err["plain"].values()) > 0.30, err
    assert abs(err["plain"]["mu_t"] + 0.71) < 0.01 and abs(err["plain"]["mu_n"] + 0.69) < 0.01, err
    together, against = plain.pairs()["friction"]
    assert abs(together - 0.30) < 0.01 and abs(against - 0.03) < 0.01, plain.pairs()
    assert "the friction scale" in plain.identifiability()
    ratio = plain.values["mu_n"] / plain.values["mu_t"] / (true_mu["mu_n"] / true_mu["mu_t"]) - 1
    assert abs(abs(ratio) - 0.062) < 0.002, ratio
    # with the pull test: both within 5 % (the required bound; measured 0.6 % and 0.3 %),
    # and no warning about the scale
    assert max(abs(e) for e in err["pull"].values()) <= 1.1 * 0.006, err
    assert "the friction scale" not in pulled.identifiability()


@pytest.fixture(scope="module")
def one_gait():
    """A 12 s recording of one gait (0.5 Hz, 3.75 psi) of the richer snake: the
    actuator fitted without and with a step test of every segment."""
    truth = richer_truth()
    sched = identification_schedule(5, duration=12.0, blocks=((2.0, 0.5, 3.75),))
    rec = synthesize(truth, sched, duration=12.0, seed=0)
    groups = ["tau", "saturation", "segment_gain", "segment_offset", "segment_phase"]
    kw = dict(seed=1, popsize=8, max_generations=10)
    plain = fit_model(rec, sched, ss.SnakeModel.paper_robot(), groups, **kw)
    steps = [synthesize_step_test(truth, segment=j, seed=j) for j in range(1, 5)]
    stepped = fit_model(rec, sched, ss.SnakeModel.paper_robot(), groups, steps=steps, **kw)
    return truth, plain, stepped


def test_tau1_against_tau2_is_named_weak_and_a_step_test_pins_them(one_gait):
    truth, plain, stepped = one_gait
    tv = Parametrisation(ss.SnakeModel.paper_robot()).truth_values(truth)
    err = {k: {n: r.values[n] / tv[n] - 1 for n in ("tau1", "tau2")} for k, r in (("plain", plain), ("step", stepped))}
    print(err, plain.identifiability(), stepped.identifiability(), stepped.residuals, sep="\n")
    # one gait: the lags trade against each other (off by more than 10 %: docs/
    # system_identification.md, "-26 %" and "+34 %", 1 sd along the pair "18 %"), and the
    # fit says so
    assert min(abs(e) for e in err["plain"].values()) > 0.10, err
    assert abs(err["plain"]["tau1"] + 0.26) < 0.005 and abs(err["plain"]["tau2"] - 0.34) < 0.005, err
    assert abs(plain.pairs()["tau"][1] - 0.18) < 0.005 and "tau1 against tau2" in plain.identifiability()
    # with the step tests (Fig. 5): each within 10 % (the required bound; docs: "within
    # 0.8 % and 1.2 %", asserted with a 10 % margin), the warning gone
    assert max(abs(e) for e in err["step"].values()) < 0.10, err
    assert abs(err["step"]["tau1"]) <= 1.1 * 0.008 and abs(err["step"]["tau2"]) <= 1.1 * 0.012, err
    assert stepped.pairs()["tau"][1] < WEAK, stepped.pairs()
    assert "tau1 against tau2" not in stepped.identifiability()
    # the step tests are fitted to their noise (0.75 1/m): within 5 %
    assert abs(stepped.residuals["step_rms"] / 0.75 - 1) < 0.05


WEAK = 0.05


# --- the stiffness of a compliant snake -----------------------------------------------


@pytest.fixture(scope="module")
def compliant():
    """A 12 s recording (two gaits) of a compliant snake whose segments are 0.6 times
    as stiff as the default and whose friction is 1.25 times the default's, fitted
    from the default (popsize 8, 6 generations, the default groups and stiffness):
    the gait alone, with a pull test, with a bend test of every segment."""
    base = ss.SnakeModel.paper_robot_compliant()
    truth = base.replace(bending_stiffness=0.6 * base.bending_stiffness, mu_t=1.25 * base.mu_t, mu_n=1.25 * base.mu_n)
    sched = identification_schedule(5, duration=12.0, blocks=((2.0, 0.5, 3.75), (7.0, 0.8, 5.0)))
    rec = synthesize(truth, sched, duration=12.0, seed=0)
    kw = dict(seed=1, popsize=8, max_generations=6)
    plain = fit_model(rec, sched, base, **kw)
    pulled = fit_model(rec, sched, base, pull=synthesize_pull_test(truth), **kw)
    bends = [synthesize_bend_test(truth, segment=j, seed=j) for j in range(1, 5)]
    bent = fit_model(rec, sched, base, bends=bends, **kw)
    return truth, {"plain": plain, "pull": pulled, "bend": bent}


def test_the_stiffness_is_fitted_and_a_bend_test_pins_it(compliant):
    truth, fits = compliant
    ei = truth.bending_stiffness
    err = {k: r.values["bending_stiffness"] / ei - 1 for k, r in fits.items()}
    rel_sd = {k: r.stiffness_identifiability()[0] for k, r in fits.items()}
    corr = {k: r.stiffness_identifiability()[1] for k, r in fits.items()}
    print(err, rel_sd, corr, *(r.identifiability() for r in fits.values()), fits["bend"].residuals, sep="\n")
    plain = fits["plain"]
    # a compliant model fits its stiffness by default; the start is the default, 1 / 0.6 of the truth
    assert "bending_stiffness" in plain.names and abs(plain.start["bending_stiffness"] / ei - 1) > 0.6
    # docs/system_identification.md, "Measured: the stiffness of a compliant snake",
    # each figure asserted within 10 % of its stated value (correlations to 0.05, sds
    # to 0.5 %). The gait alone: "-13.8 %, 1 sd 12.2 %", within its 2 sd; the stiffness
    # trades against the friction, tau2 and the gain ("+0.64, +0.67, -0.72, -0.60"),
    # and the fit says so
    assert abs(err["plain"]) <= 2 * rel_sd["plain"] and abs(err["plain"] + 0.138) <= 0.1 * 0.138, err
    assert abs(rel_sd["plain"] - 0.122) < 0.005, rel_sd
    stated = {"mu_t": 0.64, "mu_n": 0.67, "tau2": -0.72, "kappa_max": -0.60}
    assert all(abs(corr["plain"][n] - c) < 0.05 for n, c in stated.items()), corr
    assert "stiffness: 1 sd = 12" in plain.identifiability()
    # a pull test fixes the friction ("within 1.5 %") but leaves the stiffness where
    # the gait put it ("-13.8 %", "1 sd 9.2 %")
    assert abs(fits["pull"].values["mu_n"] / truth.mu_n - 1) <= 1.1 * 0.015
    assert abs(err["pull"] - err["plain"]) < 0.01 and abs(rel_sd["pull"] - 0.092) < 0.005, (err, rel_sd)
    # with a bend test of each segment: "-1.4 %, 1 sd 1.2 %", the correlations gone
    # (below 0.35 in size)
    assert abs(err["bend"]) <= 2 * rel_sd["bend"] and abs(err["bend"]) <= 1.1 * 0.014, err
    assert rel_sd["bend"] <= 1.1 * 0.012, rel_sd
    assert max(abs(c) for c in corr["bend"].values()) < 0.35, corr
    # the bend readings are fitted to their noise (0.5 1/m): within 20 % (24 readings)
    assert abs(fits["bend"].residuals["bend_rms"] / 0.5 - 1) < 0.2, fits["bend"].residuals


def test_stiffness_groups_only_for_a_compliant_model():
    kin = ss.SnakeModel.paper_robot()
    comp = ss.SnakeModel.paper_robot_compliant()
    assert "bending_stiffness" not in Parametrisation(kin).names
    assert Parametrisation(comp).names[-1] == "bending_stiffness"
    with pytest.raises(ValueError, match=r"`params`.*segment_stiffness.*a compliant model only"):
        Parametrisation(kin, ["tau", "segment_stiffness"])
    # the per-segment scales are relative: their geometric mean stays, the overall EI carries it
    par = Parametrisation(comp, ["stiffness", "segment_stiffness"])
    x = np.array([0.5, 1.0, -2.0, 0.3, 0.7])
    scales = np.array(par.fields(x)["segment_stiffness_scale"])
    assert abs(np.prod(scales) - 1) < 1e-12
    assert abs(par.fields(x)["bending_stiffness"] / comp.bending_stiffness - np.exp(0.1)) < 1e-12
    # a kinematic model's curvatures do not feel a moment: a bend test is refused, naming it
    with pytest.raises(ValueError, match=r"`bends`.*kinematic model"):
        fit_model(None, None, kin, bends=[synthesize_bend_test(comp)])
    # a true snake's scales are folded the same way: [2, 1, 1, 1] is EI 2^(1/4) times as stiff
    truth = comp.replace(bending_stiffness=2e-3, segment_stiffness_scale=[2.0, 1.0, 1.0, 1.0])
    tv = par.truth_values(truth)
    assert abs(tv["bending_stiffness"] / (2e-3 * 2**0.25) - 1) < 1e-12, tv
    assert abs(tv["segment_stiffness_scale[0]"] - 2**0.75) < 1e-12
    assert abs(tv["segment_stiffness_scale[1]"] - 2**-0.25) < 1e-12


def test_bend_files_round_trip_and_bad_ones_name_file_and_line(tmp_path):
    truth = ss.SnakeModel.paper_robot_compliant().replace(segment_offset=[0.5, 0, 0, 0])
    bend = synthesize_bend_test(truth, segment=1, noise=0.0)
    # EI (kappa - b) = M (docs/model.md section 8.2): 0.01 N m bends 1.18e-3 N m^2 by 8.47 1/m
    assert abs(bend.kappa[2] - (0.5 + 0.01 / 1.18e-3)) < 1e-12
    np.testing.assert_array_equal(bend_curvature(truth, 1, bend.moment), bend.kappa)
    # a segment twice as stiff (its scale) bends half as far from its offset
    stiff = truth.replace(segment_stiffness_scale=[2.0, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(bend_curvature(stiff, 1, bend.moment) - 0.5, (bend.kappa - 0.5) / 2, rtol=1e-12)
    write_bend_test(tmp_path / "bend.csv", bend)
    back = read_bend_test(tmp_path / "bend.csv")
    assert back.segment == 1
    np.testing.assert_array_equal(back.moment, bend.moment)
    np.testing.assert_array_equal(back.kappa, bend.kappa)
    for text, where in (
        ("# segment: 2\nmoment,kappa\n0,1\n0.01,x\n", ":4:"),
        ("# segment: 2\nmoment,kappa\n0,1\n0.01,nan\n", ":4:"),
        ("# segment: 2.5\nmoment,kappa\n0,1\n0.01,2\n", ":1:"),
        ("# segment: 2\nmoment,kappa\n0.01,1\n0.01,2\n", "2 different moments"),
        ("moment,kappa\n0,1\n0.01,2\n", "segment"),
        ("# segment: 2\nkappa,moment\n1,0\n", ":2:"),
    ):
        path = tmp_path / "bad.csv"
        path.write_text(text)
        with pytest.raises(RecordingError) as e:
            read_bend_test(path)
        assert str(path) in str(e.value) and where in str(e.value), (text, e.value)


# --- coverage of the reported uncertainties -------------------------------------------


def test_reported_uncertainties_cover_the_true_errors():
    # four noisy recordings of one snake and four different true snakes, 10 s each, a
    # short fit: how often the truth lies within the reported 1 and 2 sd (68 % and 95 %
    # for a Gaussian). docs/system_identification.md quotes the benchmark's larger run.
    runs = [
        sysid_coverage.run_one(pop, k, 10.0, dict(popsize=8, max_generations=6, polish=6, refine=2))
        for pop in ("noise", "truths")
        for k in range(4)
    ]
    cov = sysid_coverage.coverage(runs, "sd")
    white = sysid_coverage.coverage(runs, "sd_white")
    print(cov, white)
    assert cov["n"] == 8 * 18
    # honest: within 3 binomial sd of 144 values of a Gaussian's 68 % and 95 %
    assert 0.56 <= cov["within_1sd"] <= 0.80, cov
    assert cov["within_2sd"] >= 0.89, cov
    # the plain (J^T W J)^-1, blind to correlated residuals, covers less
    assert white["within_2sd"] < cov["within_2sd"] - 0.05, (cov, white)
    # docs/system_identification.md: "70-72 % ... within 1 sd and 94 % within 2 sd; the
    # plain (J^T W J)^-1 covers 53-55 % and 80-82 %" (the fitted values are the same from
    # run to run; two or three of the 144 sds land either side of their error), each range
    # held to one value of 144 either side
    for c, one, two in ((cov, (0.70, 0.72), (0.94, 0.94)), (white, (0.53, 0.55), (0.80, 0.82))):
        assert one[0] - 0.007 <= c["within_1sd"] <= one[1] + 0.007, c
        assert two[0] - 0.007 <= c["within_2sd"] <= two[1] + 0.007, c


# --- the experiments' files -----------------------------------------------------------


def test_step_and_pull_files_round_trip(tmp_path):
    truth = example_truth()
    step = synthesize_step_test(truth, segment=3, chamber="left", pressures=(2.0, 5.0), seed=4)
    write_step_test(tmp_path / "step.csv", step)
    back = read_step_test(tmp_path / "step.csv")
    assert (back.segment, back.chamber, back.pressure) == (3, "left", [2.0, 5.0])
    assert back.t_open == step.t_open and back.t_close == step.t_close
    np.testing.assert_array_equal(back.kappa, step.kappa)
    # the left chamber bends the segment to negative curvature (docs/model.md section 4.2)
    held = back.kappa[(back.t > back.t_open[1] + 0.8) & (back.t < back.t_close[1])]
    assert held.mean() < -15.0
    pull = synthesize_pull_test(truth, seed=3)
    write_pull_test(tmp_path / "pull.csv", pull)
    back = read_pull_test(tmp_path / "pull.csv")
    assert back.weight == pull.weight
    for d in ("along", "across"):
        np.testing.assert_array_equal(back.forces[d], pull.forces[d])
    # the spring scale reads mu W: 0.105 x 1.25 N along, 0.62 x 1.25 N across (1.5 % scatter)
    assert abs(back.mean("along") / (truth.mu_t * pull.weight) - 1) < 0.015
    assert abs(back.mean("across") / (truth.mu_n * pull.weight) - 1) < 0.015


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("# segment: 2\n# chamber: right\n# pressure: 5\n# open: 0.5\nt,kappa\n0,1\n0.1,2\n0.05,3\n", ":8:"),
        ("# segment: 2\n# chamber: right\n# pressure: 5\n# open: 0.5\nt,kappa\n0,1\n0,2\n1,3\n", ":7:"),
        ("# segment: 2\n# chamber: up\n# pressure: 5\n# open: 0.5\nt,kappa\n0,1\n1,2\n2,3\n", ":2:"),
        ("# segment: 2\n# chamber: right\n# pressure: 5\n# open: 0.5\nt,kappa\n0,1\n1,x\n2,3\n", ":7:"),
        ("# segment: 2\n# chamber: right\n# pressure: 5\n# open: 1, 0.5\n# close: 2\nt,kappa\n0,1\n1,2\n3,3\n", ":4:"),
        ("# segment: 2\n# chamber: right\n# pressure: 5\nt,kappa\n0,1\n1,2\n2,3\n", "open"),
        ("# segment: 2\n# chamber: right\n# pressure: 5\n# open: 0.5\ntime,kappa\n0,1\n", ":5:"),
    ],
)
def test_a_bad_step_test_file_is_an_error_naming_file_and_line(tmp_path, text, where):
    path = tmp_path / "step.csv"
    path.write_text(text)
    with pytest.raises(RecordingError) as e:
        read_step_test(path)
    assert str(path) in str(e.value) and where in str(e.value), e.value


@pytest.mark.parametrize(
    ("text", "where"),
    [
        ("direction,force\nalong,0.12\nsideways,0.8\n", ":3:"),
        ("direction,force\nalong,0.12\nalong,-1\n", ":3:"),
        ("direction,force\nalong,0.12\nacross,0.8\nacross,0.81\n", "one 'along' measurement"),
        ("# weight: -1\ndirection,force\nalong,0.12\nalong,0.13\n", ":1:"),
        ("force,direction\n0.1,along\n", ":1:"),
    ],
)
def test_a_bad_pull_test_file_is_an_error_naming_file_and_line(tmp_path, text, where):
    path = tmp_path / "pull.csv"
    path.write_text(text)
    with pytest.raises(RecordingError) as e:
        read_pull_test(path)
    assert str(path) in str(e.value) and where in str(e.value), e.value


def test_command_line_fits_with_the_experiments(tmp_path):
    truth = example_truth()
    sched = identification_schedule(5, duration=6.0, blocks=((1.0, 0.6, 4.0),))
    rec = synthesize(truth, sched, duration=6.0, seed=2)
    write_recording(tmp_path / "rec.csv", rec)
    write_schedule(tmp_path / "sched.csv", sched)
    write_step_test(tmp_path / "step.csv", synthesize_step_test(truth, pressures=(5.0,), seed=1))
    write_pull_test(tmp_path / "pull.csv", synthesize_pull_test(truth, seed=1))
    args = ["--valves", tmp_path / "sched.csv", "--out", tmp_path / "cal.toml", "--params", "friction,tau"]
    args += ["--generations", 2, "--popsize", 4, "--polish", 2, "--refine", 1, "--report", tmp_path / "fit.json"]
    run = _tool("fit", tmp_path / "rec.csv", *args, "--step", tmp_path / "step.csv", "--pull", tmp_path / "pull.csv")
    assert run.returncode == 0, run.stderr
    report = json.loads((tmp_path / "fit.json").read_text())
    assert report["experiments"] == [str(tmp_path / "step.csv"), str(tmp_path / "pull.csv")]
    assert report["correlation"]["names"] == ["mu_t", "mu_n", "tau1", "tau2"]
    assert np.allclose(np.diag(report["correlation"]["matrix"]), 1.0)
    # the pull test fixes the friction: within 2 % though the fit ran two generations
    assert abs(report["values"]["mu_t"] / truth.mu_t - 1) < 0.02, report["values"]
    (tmp_path / "pull.csv").write_text("direction,force\nalong,0.12\nalong,zero\n")
    bad = _tool("fit", tmp_path / "rec.csv", *args, "--pull", tmp_path / "pull.csv")
    assert bad.returncode == 2 and f"{tmp_path / 'pull.csv'}:3:" in bad.stderr, bad.stderr


def test_command_line_fits_the_stiffness_with_a_bend_test(tmp_path):
    base = ss.SnakeModel.paper_robot_compliant()
    truth = base.replace(bending_stiffness=0.6 * base.bending_stiffness)
    sched = identification_schedule(5, duration=4.0, blocks=((1.0, 0.6, 4.0),))
    write_recording(tmp_path / "rec.csv", synthesize(truth, sched, duration=4.0, seed=2))
    write_schedule(tmp_path / "sched.csv", sched)
    (tmp_path / "model.toml").write_text(base.to_toml())
    write_bend_test(tmp_path / "bend.csv", synthesize_bend_test(truth, segment=2, seed=1))
    args = ["--valves", tmp_path / "sched.csv", "--out", tmp_path / "cal.toml", "--model", tmp_path / "model.toml"]
    args += ["--params", "stiffness", "--polish", 3, "--refine", 1, "--report", tmp_path / "fit.json"]
    run = _tool("fit", tmp_path / "rec.csv", *args, "--bend", tmp_path / "bend.csv")
    assert run.returncode == 0, run.stderr
    assert "stiffness: 1 sd = " in run.stdout
    report = json.loads((tmp_path / "fit.json").read_text())
    assert report["experiments"] == [str(tmp_path / "bend.csv")] and report["correlation"]["names"] == [
        "bending_stiffness"
    ]
    # one bend test of one segment (6 readings, 0.5 1/m) and a 4 s gait, three Gauss-Newton
    # evaluations from 1 / 0.6 of the truth: measured -0.32 %, asserted within 1 %
    assert abs(report["values"]["bending_stiffness"] / truth.bending_stiffness - 1) < 0.01, report["values"]
    assert ss.SnakeModel.from_toml((tmp_path / "cal.toml").read_text()).actuator == "compliant"
    # a kinematic model refuses the stiffness, naming the argument, in one line
    bad = _tool("fit", tmp_path / "rec.csv", *args[:4], "--params", "stiffness")
    assert bad.returncode == 2 and "`params`" in bad.stderr and "a compliant model only" in bad.stderr, bad.stderr


def test_a_fit_stopped_short_of_its_optimum_says_so():
    from softsnake.tools.fit import FitResult

    def result(pending):
        names = ["mu_t", "mu_n"]
        return FitResult(
            model=ss.SnakeModel.paper_robot(),
            names=names,
            values={"mu_t": 0.1, "mu_n": 0.6},
            sd={"mu_t": 0.002, "mu_n": 0.01},
            start={},
            residuals={},
            evaluations=0,
            batches=0,
            generations=0,
            wall_seconds=0.0,
            sim_seconds=0.0,
            covariance=np.diag([0.002, 0.01]) ** 2,
            pending_step=dict(zip(names, pending)),
        )

    # a further Gauss-Newton step of 3 sd in mu_n: named, with its size in sd
    text = result([0.001, 0.03]).identifiability()
    assert "stopped short of its optimum" in text and "mu_n by +0.03 (3.0 sd)" in text, text
    assert "mu_t by" not in text  # half an sd: within the noise
    # both within 1 sd, both determined within 5 %: nothing to warn of
    assert result([0.001, 0.005]).identifiability() == "every direction determined to within 5 % (1 sd)"


@pytest.fixture(scope="module")
def small_files(tmp_path_factory):
    """A 3 s recording and its schedule as files, for the command line."""
    d = tmp_path_factory.mktemp("small")
    sched = identification_schedule(5, duration=3.0, blocks=((1.0, 0.6, 4.0),))
    write_recording(d / "rec.csv", synthesize(example_truth(), sched, duration=3.0, seed=4))
    write_schedule(d / "sched.csv", sched)
    return d / "rec.csv", d / "sched.csv"


# the fit's shortest run: one group, one CMA-ES generation of 2, no Gauss-Newton
TINY = ["--params", "segment_offset", "--generations", "1", "--popsize", "2", "--polish", "0", "--refine", "0"]


@pytest.mark.parametrize(
    ("option", "value", "allowed"),
    [
        ("--popsize", "0", "an integer >= 2"),  # used to be a TypeError from CMA-ES
        ("--popsize", "1", "an integer >= 2"),
        ("--threads", "-1", "an integer >= 1"),  # used to say "must be an int >= 0, got -1"
        ("--threads", "0", "an integer >= 1"),
        ("--generations", "-1", "an integer >= 1"),  # used to run a generation anyway (rc 0)
        ("--generations", "0", "an integer >= 1"),
        ("--seed", "0", r"an integer in \[1, 4294967295\]; 0 would seed from the clock"),
        ("--polish", "-1", "an integer >= 0"),
        ("--dt", "nan", "a finite number > 0"),
        ("--refine-dt", "-0.001", "a finite number >= 0"),
    ],
)
def test_fit_options_out_of_range_are_one_line_errors(small_files, tmp_path, capsys, option, value, allowed):
    from softsnake.tools import cli

    rec, sched = small_files
    with pytest.raises(SystemExit) as e:
        cli.fit_main([str(rec), "--valves", str(sched), "--out", str(tmp_path / "o.toml"), *TINY, option, value])
    err = capsys.readouterr().err.strip()
    assert e.value.code == 2 and len(err.splitlines()) == 1
    assert re.search(rf"error: argument {option}: invalid value '{re.escape(value)}' \(allowed: {allowed}\)", err), err
    assert not (tmp_path / "o.toml").exists()


def test_fit_popsize_zero_exits_2_in_one_line(small_files, tmp_path):
    rec, sched = small_files
    run = _tool("fit", rec, "--valves", sched, "--out", tmp_path / "o.toml", *TINY, "--popsize", "0")
    assert run.returncode == 2 and run.stdout == ""
    assert run.stderr.startswith("python -m softsnake.tools.fit: error: argument --popsize:")
    assert len(run.stderr.splitlines()) == 1, run.stderr


def test_fit_checks_its_outputs_before_it_fits(small_files, tmp_path, capsys):
    from softsnake.tools import cli

    rec, sched = small_files
    (tmp_path / "a_file").write_text("")
    # a folder that cannot be made (a file is in the way): refused when parsing, before the
    # recording is even read (here it does not exist); it used to fail after the whole fit
    for option in ("--out", "--report"):
        args = ["missing.csv", "--valves", str(sched), "--out", str(tmp_path / "o.toml"), *TINY]
        args += [option, str(tmp_path / "a_file" / "x.json")]
        with pytest.raises(SystemExit) as e:
            cli.fit_main(args)
        err = capsys.readouterr().err
        assert e.value.code == 2 and f"argument {option}: cannot write {tmp_path / 'a_file' / 'x.json'}: " in err
        assert f"{tmp_path / 'a_file'} is a file, not a folder" in err
    with pytest.raises(SystemExit):
        cli.fit_main(["missing.csv", "--valves", str(sched), "--out", str(tmp_path), *TINY])
    assert f"cannot write {tmp_path}: it is a folder, not a file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.fit_main(["missing.csv", "--valves", str(sched), "--out", "o.toml", "--plots", str(tmp_path / "a_file")])
    assert "argument --plots: cannot write into" in capsys.readouterr().err
    # a missing --truth is read before the fit, not after it
    out = tmp_path / "o.toml"
    assert cli.fit_main([str(rec), "--valves", str(sched), "--out", str(out), "--truth", "no.toml"]) == 2
    assert "no.toml" in capsys.readouterr().err and not (tmp_path / "o.toml").exists()
    # missing folders are made, as every command line makes its output folders
    out = tmp_path / "new" / "deeper" / "cal.toml"
    assert cli.fit_main([str(rec), "--valves", str(sched), "--out", str(out), *TINY, "--no-progress"]) == 0
    assert ss.SnakeModel.from_toml(out.read_text()).n_links == 5


def test_fit_refuses_an_unwritable_folder_before_it_fits(small_files, tmp_path, capsys, monkeypatch):
    from softsnake import cli_args
    from softsnake.tools import cli

    _, sched = small_files
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o555)
    if os.geteuid() == 0:  # root writes into any folder: the permission it asks for is refused instead
        real = os.access
        monkeypatch.setattr(cli_args.os, "access", lambda p, mode: real(p, mode) and Path(p) != locked)
    with pytest.raises(SystemExit):
        cli.fit_main(["missing.csv", "--valves", str(sched), "--out", str(locked / "sub" / "o.toml")])
    assert f"the folder {locked} is not writable" in capsys.readouterr().err
