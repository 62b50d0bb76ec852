"""The command lines: their help (program names, every option with help text
and its default, no reStructuredText markup), user mistakes as one-line errors
with exit code 2, nothing written over a committed file by default, and the
installed commands (``[project.scripts]``) resolving to them."""

from __future__ import annotations

import argparse
import importlib
import json
import math
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `pytest` alone does not put the repository root on the path
    sys.path.insert(0, str(REPO))

# module of the command line -> the function that builds its parser
PARSERS = {
    "training.evaluate": "training.evaluate:build_parser",
    "training.train": "training.train:build_parser",
    "training.baselines": "training.baselines:build_parser",
    "training.tune": "training.tune:build_parser",
    "softsnake.sweep": "softsnake.sweep:build_parser",
    "softsnake.demo": "softsnake.demo:build_parser",
    "softsnake.tools.fit": "softsnake.tools.cli:build_fit_parser",
    "softsnake.tools.measure": "softsnake.tools.cli:build_measure_parser",
    "softsnake.tools.synthetic": "softsnake.tools.synthetic:build_parser",
}


def _resolve(target: str):
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


def _scripts() -> dict[str, str]:
    """``[project.scripts]`` of pyproject.toml (name -> "module:function")."""
    text = (REPO / "pyproject.toml").read_text()
    section = text.split("[project.scripts]", 1)[1].split("\n[", 1)[0]
    return dict(re.findall(r'^([\w-]+)\s*=\s*"([\w.:]+)"', section, re.M))


@pytest.mark.parametrize("module", sorted(PARSERS))
def test_help_names_the_program_and_every_option_with_its_default(module):
    p: argparse.ArgumentParser = _resolve(PARSERS[module])()
    assert p.prog == f"python -m {module}"
    text = p.format_help()
    assert "`" not in text, "reStructuredText markup in the help"
    formatter = p._get_formatter()
    for action in p._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        assert action.help, f"{action.option_strings or action.dest} has no help text"
        shown = formatter._get_help_string(action)
        flag, positional = action.nargs == 0, not action.option_strings
        if not (flag or positional or action.required):
            assert "default" in shown, f"{action.option_strings}: no default in {shown!r}"


def test_installed_commands_resolve_to_the_command_lines():
    scripts = _scripts()
    assert {"softsnake-train", "softsnake-evaluate", "softsnake-baselines", "softsnake-sweep", "softsnake-fit"} <= set(
        scripts
    )
    for name, target in scripts.items():
        assert callable(_resolve(target)), name
    # the installed metadata (a fresh `pip install .`, as in CI) lists the same commands;
    # an install from before they existed has none and must be redone to get them
    installed = {ep.name: ep.value for ep in entry_points(group="console_scripts") if ep.name.startswith("softsnake-")}
    if not installed:
        pytest.skip("softsnake was installed before its commands existed: reinstall to get them")
    assert installed == scripts


def test_an_installed_command_names_itself(monkeypatch):
    from softsnake.cli_args import command_name

    monkeypatch.setattr(sys, "argv", ["/venv/bin/softsnake-evaluate", "--help"])
    assert command_name("training.evaluate") == "softsnake-evaluate"
    monkeypatch.setattr(sys, "argv", ["/repo/training/evaluate.py"])
    assert command_name("training.evaluate") == "python -m training.evaluate"


def test_the_wheel_ships_every_file_of_training():
    """maturin's include globs of pyproject.toml cover every tracked file of
    training/ (code, configs, the committed policy, the baselines)."""
    res = subprocess.run(["git", "ls-files", "training"], cwd=REPO, capture_output=True, text=True)
    if res.returncode != 0 or not res.stdout.strip():
        pytest.skip("not a git checkout")
    tracked = set(res.stdout.split())
    text = (REPO / "pyproject.toml").read_text()
    globs = re.findall(r'\{ path = "(training/[^"]+)", format = \["sdist", "wheel"\] \}', text)
    assert globs
    shipped = {str(p.relative_to(REPO)) for g in globs for p in REPO.glob(g) if p.is_file()}
    assert tracked <= shipped, f"not in the wheel: {sorted(tracked - shipped)}"


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err
    assert len(err.splitlines()) == 1, err
    return err


def test_user_mistakes_are_one_line_errors_with_exit_code_2(tmp_path, capsys):
    from softsnake import sweep
    from softsnake.tools import cli
    from training import train

    bad = tmp_path / "bad.yaml"
    bad.write_text("SoftSnake-v0:\n  n_timestep: 1000\n")  # a misspelt key
    assert train.main(["--config", str(bad), "--out", str(tmp_path / "run")]) == 2
    err = _one_line_error(capsys)
    assert err.startswith("python -m training.train: error:") and "n_timestep" in err
    assert sweep.main(["--axis", "frequency=a:b:3", "--out", str(tmp_path / "s")]) == 2
    assert "--axis" in _one_line_error(capsys)
    assert cli.measure_main([str(tmp_path / "missing.csv")]) == 2
    assert "missing.csv" in _one_line_error(capsys)
    with pytest.raises(SystemExit) as e:  # argparse's own checks, in one line too
        sweep.main(["--scale", "ten"])
    assert e.value.code == 2 and "--scale" in _one_line_error(capsys)


def test_a_missing_config_file_is_refused_by_name(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "training.train", "--config", "missing.yaml", "--out", str(tmp_path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2
    assert res.stderr == (
        "python -m training.train: error: argument --config: no such file: missing.yaml"
        " (see python -m training.train --help)\n"
    )


def test_baselines_write_beside_the_runs_not_over_the_committed_file(tmp_path, monkeypatch):
    from training import baselines

    committed = baselines.BASELINES_JSON.read_bytes()
    assert baselines.build_parser().parse_args([]).out.resolve() != baselines.BASELINES_JSON.resolve()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(baselines, "compute_baselines", lambda pressure, quick: {"pressure_psi": pressure})
    assert baselines.main([]) == 0
    assert json.loads((tmp_path / "runs" / "baselines" / "baselines.json").read_text()) == {"pressure_psi": 3.75}
    assert baselines.BASELINES_JSON.read_bytes() == committed


def test_the_version_has_one_home():
    """pyproject.toml takes the version from Cargo.toml (maturin's dynamic
    version), the extension reports the crate's: the installed package agrees."""
    from importlib.metadata import version

    import softsnake

    cargo = re.search(r'^version = "([^"]+)"', (REPO / "Cargo.toml").read_text(), re.M).group(1)
    assert softsnake.__version__ == cargo == version("softsnake")
    assert 'dynamic = ["version"]' in (REPO / "pyproject.toml").read_text()


def _run(module: str, *args, cwd=REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def _one_line(run: subprocess.CompletedProcess, module: str) -> str:
    """The one-line error of a run that exited with code 2."""
    assert run.returncode == 2, (run.returncode, run.stderr)
    assert "Traceback" not in run.stderr and len(run.stderr.splitlines()) == 1, run.stderr
    assert run.stderr.startswith(f"python -m {module}: error: ")
    return run.stderr


def test_synthetic_refuses_what_it_cannot_record(tmp_path, capsys):
    from softsnake.tools import synthetic

    # --fps 0 used to end in a ZeroDivisionError: the exit code, from a process of its own
    run = _run("softsnake.tools.synthetic", "--out", tmp_path / "a", "--fps", "0")
    err = _one_line(run, "softsnake.tools.synthetic")
    assert "argument --fps: invalid value '0' (allowed: a finite number > 0)" in err
    cases = [
        (["--duration", "0"], "argument --duration: invalid value '0' (allowed: a finite number > 0)"),
        # used to write a recording of NaNs (rc 0)
        (["--noise", "nan"], "argument --noise: invalid value 'nan' (allowed: a finite number >= 0)"),
        (["--dropped", "-1"], "argument --dropped: invalid value '-1' (allowed: an integer >= 0)"),
    ]
    for args, message in cases:
        with pytest.raises(SystemExit) as e:
            synthetic.main(["--out", str(tmp_path / "b"), *args])
        assert e.value.code == 2 and message in _one_line_error(capsys)
    (tmp_path / "a_file").write_text("kept")
    with pytest.raises(SystemExit):  # used to be "[Errno 17] File exists"
        synthetic.main(["--out", str(tmp_path / "a_file"), "--duration", "1"])
    assert f"argument --out: cannot write into {tmp_path / 'a_file'}: it is a file, not a folder" in _one_line_error(
        capsys
    )
    assert (tmp_path / "a_file").read_text() == "kept"
    # at most the frames between the first and the last (1 s at 15 fps: 16 frames, 14 between)
    assert synthetic.main(["--out", str(tmp_path / "c"), "--duration", "1", "--dropped", "1000000"]) == 2
    assert (
        "invalid value for `dropped`: 1000000 (allowed: at most the 14 frames between the first and the last of 1.0 s "
        "at 15 fps)" in _one_line_error(capsys)
    )
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
    assert synthetic.main(["--out", str(tmp_path / "d" / "e"), "--duration", "1", "--dropped", "14"]) == 0
    lines = (tmp_path / "d" / "e" / "recording.csv").read_text().splitlines()
    assert len(lines) == 4 + 2  # 3 comments and the header, then the first and the last frame


def test_synthesize_checks_its_arguments_by_name():
    from softsnake import SnakeModel
    from softsnake.tools.synthetic import identification_schedule, synthesize

    m = SnakeModel.paper_robot()
    sched = identification_schedule(5, duration=1.0)
    for kw, message in [
        ({"fps": 0.0}, r"`fps`: 0.0 \(allowed: a finite number > 0\)"),
        ({"fps": 0.5}, r"`fps`: 0.5 \(allowed: two frames or more in the 1.0 s, i.e. >= 1\)"),
        ({"noise": math.nan}, r"`noise`: nan \(allowed: a finite number >= 0\)"),
        ({"dropped": True}, r"`dropped`: True \(allowed: an integer >= 0\)"),
        ({"dropped": 15}, r"`dropped`: 15 \(allowed: at most the 14 frames"),
        ({"seed": -1}, r"`seed`: -1 \(allowed: an integer >= 0\)"),
    ]:
        with pytest.raises(ValueError, match=message):
            synthesize(m, sched, **{"duration": 1.0, **kw})


def test_measure_refuses_an_infinite_time_in_one_line(tmp_path):
    # the last frame's time at infinity used to end in an OverflowError
    from softsnake.tools import synthetic, write_recording

    rec = synthetic.synthesize(
        synthetic.example_truth(), synthetic.identification_schedule(5, duration=1.0), duration=1.0, dropped=0
    )
    rec.t = rec.t.copy()
    write_recording(tmp_path / "r.csv", rec)
    lines = (tmp_path / "r.csv").read_text().splitlines()
    lines[-1] = "inf" + lines[-1][lines[-1].index(",") :]
    (tmp_path / "r.csv").write_text("\n".join(lines) + "\n")
    err = _one_line(_run("softsnake.tools.measure", tmp_path / "r.csv"), "softsnake.tools.measure")
    assert f"r.csv:{len(lines)}: the time t = inf is not finite (allowed: a finite time, s)" in err


def test_warnings_of_a_command_line_are_one_line(tmp_path, capsys):
    from softsnake.tools import cli, synthetic, write_recording

    sched = synthetic.identification_schedule(5, duration=2.0, blocks=((0.2, 0.8, 5.0),))
    rec = synthetic.synthesize(synthetic.example_truth(), sched, duration=2.0, dropped=0)
    rec.t = rec.t / 1000  # times in ms read as s
    write_recording(tmp_path / "fast.csv", rec)
    assert cli.measure_main([str(tmp_path / "fast.csv")]) == 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith("python -m softsnake.tools.measure: warning: ") and "body lengths per second" in err


# the output option of each command line that writes, and what it names
OUTPUTS = {
    "training.evaluate": ("--out", "folder"),
    "training.train": ("--out", "folder"),
    "training.baselines": ("--out", "file"),
    "training.tune": ("--out", "folder"),
    "softsnake.sweep": ("--out", "folder"),
    "softsnake.demo": ("--out", "folder"),
    "softsnake.tools.fit": ("--out", "file"),
    "softsnake.tools.measure": ("--json", "file"),
    "softsnake.tools.synthetic": ("--out", "folder"),
}


@pytest.mark.parametrize("module", sorted(OUTPUTS))
def test_every_output_is_checked_when_the_command_line_is_parsed(module, tmp_path, capsys):
    """Before any work: a file where a folder goes, a folder where a file goes, a
    path under a file. (Missing folders are made; the defaults are checked too.)"""
    assert set(OUTPUTS) == set(PARSERS)
    p: argparse.ArgumentParser = _resolve(PARSERS[module])()
    option, kind = OUTPUTS[module]
    action = next(a for a in p._actions if option in a.option_strings)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    wrong = {blocker / "x": f"{blocker} is a file, not a folder"}
    if kind == "folder":
        wrong[blocker] = "it is a file, not a folder"
    else:
        wrong[tmp_path] = "it is a folder, not a file"
    for path, why in wrong.items():
        with pytest.raises(argparse.ArgumentTypeError, match=f"cannot write .*{path}: {why}"):
            action.type(str(path))
    assert action.type(str(tmp_path / "new" / "x")) == tmp_path / "new" / "x"
    if isinstance(action.default, str):  # a default goes through the type as well
        assert action.type(action.default) == Path(action.default)
    else:
        assert action.default is None


def test_a_range_is_one_declaration_for_an_option_and_an_argument():
    from softsnake.cli_args import THREADS, Range

    r = Range(int, minimum=2, maximum=10, note="why")
    assert r.allowed == "an integer in [2, 10]; why"
    assert r("2") == 2 and r.check("n", 10) == 10
    for text in ("1", "11", "2.5", "nan", "", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match=rf"invalid value '{text}' \(allowed: an integer in"):
            r(text)
    for value in (1, 11, 2.0, True, None, "3"):
        with pytest.raises(ValueError, match=r"invalid value for `n`: .* \(allowed: an integer in \[2, 10\]; why\)"):
            r.check("n", value)
    f = Range(above=0.0)
    assert f.allowed == "a finite number > 0" and f("1e-300") == 1e-300
    for text in ("0", "-1", "inf", "-inf", "nan", "1e999"):
        with pytest.raises(argparse.ArgumentTypeError):
            f(text)
    assert THREADS.check("num_threads", 1) == 1
    with pytest.raises(ValueError, match="an integer >= 1"):
        THREADS.check("num_threads", 0)
