"""The claims check (scripts/check_claims.py): every figure of the README and the
registered docs has its claim in docs/claims.toml, each claim still matches its
source, and a figure edited by hand fails the check with its file and line."""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("check_claims", ROOT / "scripts" / "check_claims.py")
claims = sys.modules.setdefault("check_claims", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(claims)


def test_every_published_figure_has_its_source():
    checked = claims.tomllib.loads(claims.REGISTRY.read_text())["checked"]
    assert {
        "README.md",
        "docs/benchmarks.md",
        "docs/training.md",
        "docs/ray.md",
        "docs/reliability.md",
        "docs/system_identification.md",
        "docs/model.md",
    } <= set(checked)
    t0 = time.perf_counter()
    errors = claims.check()
    assert not errors, "\n".join(errors)
    assert time.perf_counter() - t0 < 10.0


def edited(path: str, old: str, new: str) -> dict[str, str]:
    text = (ROOT / path).read_text()
    assert text.count(old) >= 1, (path, old)
    return {path: text.replace(old, new)}


def line_of(path: str, old: str) -> int:
    text = (ROOT / path).read_text()
    return text[: text.index(old)].count("\n") + 1


@pytest.mark.parametrize(
    ("path", "old", "new"),
    [
        # a figure of a generated table (benchmarks/evaluation.py renders it from its JSON)
        ("README.md", "| 0.71 +- 0.56 |", "| 0.72 +- 0.56 |"),
        # a figure held by a test (tests/testvectors.rs)
        ("README.md", "reproduced to 4e-13 (dopri5)", "reproduced to 5e-13 (dopri5)"),
        # a figure of a committed benchmark output (benchmarks/fig17_sweep.md)
        ("README.md", "takes 0.86 s on", "takes 0.81 s on"),
        # a figure of the main job's summary (docs/timings/main.txt)
        ("README.md", "took 12.4 min", "took 11.4 min"),
        # a figure of a committed benchmark table (benchmarks/sysid_coverage.md)
        ("docs/system_identification.md", "| noise | 10 | 180 | 78 % |", "| noise | 10 | 180 | 76 % |"),
        # a default the core defines (src/env/scene.rs)
        ("docs/model.md", "`bias_max` = 0.6", "`bias_max` = 0.5"),
    ],
)
def test_a_hand_edited_figure_fails_with_its_file_and_line(path, old, new):
    errors = claims.check(overrides=edited(path, old, new))
    assert errors, f"editing {old!r} to {new!r} in {path} passed the check"
    line = line_of(path, old)
    assert any(e.startswith(f"{path}:{line}:") for e in errors), errors


def test_a_changed_source_fails_the_figure_that_quotes_it():
    # the run rewrites its summary: the README's figure no longer matches
    errors = claims.check(overrides=edited("docs/timings/main.txt", "12.4 min   total", "13.0 min   total"))
    assert any("README.md:" in e and "12.4" in e and "docs/timings/main.txt" in e for e in errors), errors
    # a benchmark's committed output changed under the README's copy of its figure
    errors = claims.check(overrides=edited("benchmarks/fig17_sweep.md", "| 0.86 |", "| 0.91 |"))
    assert any(e.startswith("README.md:") and "0.86" in e and "fig17_sweep.md" in e for e in errors), errors
    # a generated table's JSON changed: the committed table is no longer what it renders
    errors = claims.check(overrides=edited("benchmarks/evaluation.json", "0.7093502845556876", "0.7193502845556876"))
    assert any("README.md:" in e and "evaluation.py" in e for e in errors), errors
    # a test no longer quotes the figure it is registered to hold
    errors = claims.check(overrides=edited("tests/testvectors.rs", "4e-13", "5e-13"))
    assert any("4e-13" in e and "tests/testvectors.rs" in e for e in errors), errors
    # a test's Rust digit group (100_000) is the number it groups, and a change to it fails
    errors = claims.check(overrides=edited("tests/fuzz.rs", "5_000, 100_000]", "5_000, 200_000]"))
    assert any("docs/reliability.md:" in e and "100,000" in e and "tests/fuzz.rs" in e for e in errors), errors


def test_numbers_that_are_not_figures_are_skipped():
    text = (
        "Eq. 22 and Figs. 6, 7, 11 of Table 2 (section 8, Algorithms 1-2), Python 3.11.2, "
        "2026-12-17, N-1 links, l1 and v0, `dt = 5e-3`, [a](docs/x2.md), kappa = 0, 1/m,\n"
        "```\nrollout(dt=0.001)\n```\n"
        "- a list item's code:\n\n  ```\n  kappa = 2 / l2\n  ```\n"
        "but 0.71 +- 0.56, 1,736 speeds, 4e-13 and 480k steps are figures"
    )
    found = [(n.text, n.multiplier) for n in claims.numbers_in(text)]
    assert found == [("0.71", 1), ("0.56", 1), ("1,736", 1), ("4e-13", 1), ("480", 1e3)]


def test_a_figure_matches_a_source_at_its_stated_precision():
    (n,) = claims.numbers_in("0.57 %")
    assert n.half_ulp == pytest.approx(0.005)
    (n,) = claims.numbers_in("4.2e-13")
    assert n.half_ulp == pytest.approx(0.05e-13)
