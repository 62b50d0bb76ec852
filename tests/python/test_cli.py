"""The command lines: their help (program names, every option with help text
and its default, no reStructuredText markup), user mistakes as one-line errors
with exit code 2, nothing written over a committed file by default, and the
installed commands (``[project.scripts]``) resolving to them."""

from __future__ import annotations

import argparse
import importlib
import json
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
