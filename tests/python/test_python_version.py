"""The declared Python minimum is the one the tests run on: ``requires-python``, the
classifiers, ruff's target and the README name one version, the interpreter running
the suite is that version, and every project ``.py`` file parses under its grammar."""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())


def declared_minimum() -> tuple[int, int]:
    spec = PYPROJECT["project"]["requires-python"]
    m = re.fullmatch(r">=\s*3\.(\d+)", spec)
    assert m is not None, f"requires-python should be a plain minimum '>=3.X', got {spec!r}"
    return 3, int(m.group(1))


def test_the_declared_minimum_is_the_interpreter_the_tests_run_on():
    # a minimum no test runs on is a claim nobody checks: CI (scripts/test.sh with
    # CI set, as .ci/run is called) runs the suite on the declared minimum itself; a
    # local run on a newer interpreter only needs to be at or above it
    running, declared = sys.version_info[:2], declared_minimum()
    spec = PYPROJECT["project"]["requires-python"]
    if os.environ.get("CI"):
        assert running == declared, (
            f"CI runs the tests on Python {running[0]}.{running[1]}, but pyproject.toml declares "
            f"requires-python {spec!r}: raise the minimum to the tested version, or test the declared one"
        )
    else:
        assert running >= declared, f"Python {running[0]}.{running[1]} is below requires-python {spec!r}"


def test_classifiers_ruff_and_readme_name_the_same_minimum():
    major, minor = declared_minimum()
    versions = sorted(
        int(m.group(1))
        for c in PYPROJECT["project"]["classifiers"]
        if (m := re.fullmatch(r"Programming Language :: Python :: 3\.(\d+)", c))
    )
    assert versions and versions[0] == minor, f"the lowest Python classifier is not 3.{minor}: {versions}"
    assert "Programming Language :: Python :: 3 :: Only" in PYPROJECT["project"]["classifiers"]
    assert PYPROJECT["tool"]["ruff"]["target-version"] == f"py{major}{minor}"
    stated = set(re.findall(r"Python (3\.\d+)\+", (REPO / "README.md").read_text()))
    assert stated == {f"{major}.{minor}"}, f"the README states {stated}"


def project_files() -> list[Path]:
    # the tracked files and the new ones not ignored
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "*.py"], cwd=REPO,
                            capture_output=True, text=True)
    if listed.returncode != 0:
        pytest.skip("not a git checkout")
    return [REPO / f for f in listed.stdout.split()]


def test_every_project_file_parses_under_the_minimums_grammar():
    files = project_files()
    assert len(files) > 50
    minor = declared_minimum()[1]
    for path in files:
        ast.parse(path.read_text(), filename=str(path), feature_version=(3, minor))
