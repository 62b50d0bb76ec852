"""The type stubs of the compiled module (``python/softsnake/_core.pyi``) agree
with the extension: mypy's stubtest compares every class, function, signature
and ``__all__`` of the stub with what the built module has at runtime."""

from __future__ import annotations

import subprocess
import sys


def test_stubs_match_the_extension():
    res = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "softsnake._core"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stdout[-4000:] + res.stderr[-2000:]
