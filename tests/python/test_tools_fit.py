"""System identification on a synthetic recording: the fit recovers the snake that made it."""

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
from softsnake.tools.fit import Parametrisation
from softsnake.tools.synthetic import example_truth, identification_schedule, synthesize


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
    # 0.16 1/m", each asserted with a 10 % margin on the stated figure (the issue's
    # own tolerances were 5 % and 10 %)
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
