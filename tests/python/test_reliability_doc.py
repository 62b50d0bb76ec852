"""docs/reliability.md names, for each guarantee, the tests that hold it: every
`file::test` it names exists (a renamed or deleted test breaks the page, not
silently)."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_every_test_the_reliability_page_names_exists():
    text = (REPO / "docs" / "reliability.md").read_text()
    refs = re.findall(r"`((?:tests|src)/[\w/.]+)::(?:tests::)?(\w+)`", text)
    assert len(refs) >= 30, refs
    for path, name in refs:
        source = (REPO / path).read_text()
        assert re.search(rf"\bfn {name}\b|\bdef {name}\b", source), f"{path}::{name}"
    # and each test file listed in a bare list of names after one `file` reference
    for path, names in re.findall(r"`(tests/python/\w+\.py)` \(([^)]*)\)", text):
        source = (REPO / path).read_text()
        for name in re.findall(r"`(test_\w+)`", names):
            assert re.search(rf"\bdef {name}\b", source), f"{path}::{name}"
