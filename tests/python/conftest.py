"""The test session's one precondition: every dependency of the ``test`` extra
(``[project.optional-dependencies] test`` of ``pyproject.toml``, read here, the one
list) is installed at a version the extra allows. A missing one fails the session
with its name and the install command, instead of the tests that need it being
skipped or erroring one by one."""

from __future__ import annotations

import tomllib
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import pytest
from packaging.requirements import Requirement

PYPROJECT = Path(__file__).resolve().parents[2] / "pyproject.toml"
INSTALL = 'python -m pip install -e ".[test]"'


def extra_requirements() -> list[Requirement]:
    """The requirements of the ``test`` extra whose markers hold on this interpreter."""
    extras = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    reqs = [Requirement(r) for r in extras["test"]]
    return [r for r in reqs if r.marker is None or r.marker.evaluate()]


def missing(reqs: list[Requirement]) -> list[str]:
    """What is wrong with ``reqs`` here: each missing requirement, or one installed at
    a version it does not allow."""
    problems = []
    for req in reqs:
        try:
            have = version(req.name)
        except PackageNotFoundError:
            problems.append(f"{req.name} is not installed (required: {req})")
            continue
        if req.specifier and not req.specifier.contains(have, prereleases=True):
            problems.append(f"{req.name} {have} is installed, the test extra requires {req}")
    return problems


def pytest_configure(config: pytest.Config) -> None:
    if not PYPROJECT.is_file():  # an installed copy of the tests: no extra to read
        return
    problems = missing(extra_requirements())
    if problems:
        raise pytest.UsageError(
            "the test dependencies are incomplete:\n  " + "\n  ".join(problems) + f"\ninstall them with: {INSTALL}"
        )
