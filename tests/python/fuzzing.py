"""The settings the property tests share (test_fuzz_api.py, test_fuzz_roundtrip.py):
deterministic and sized for CI by default; ``SOFTSNAKE_FUZZ_EXAMPLES=N`` makes
them random with N examples per test, for a longer run by hand (``python
benchmarks/soak.py`` runs one)."""

from __future__ import annotations

import os
from datetime import timedelta

from hypothesis import HealthCheck, settings

#: Examples per test of a longer run (0: the CI size).
EXAMPLES = int(os.environ.get("SOFTSNAKE_FUZZ_EXAMPLES", "0"))

FUZZ = settings(
    max_examples=EXAMPLES or 30,
    # generous: CI machines are shared; the tests' own timer catches a hang
    deadline=timedelta(seconds=20),
    derandomize=not EXAMPLES,
    database=None,
    suppress_health_check=list(HealthCheck),
)
