"""What the benchmark scripts share: publishing a Markdown report.

The scripts are run as ``python benchmarks/<name>.py``, so this folder is on
``sys.path`` and they import this module as ``report``.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["publish"]


def publish(text: str, out: Path | None) -> int:
    """Prints ``text`` and, if ``out`` is given, writes it there (with a final
    newline). Returns 0, the exit status of a script's ``main``."""
    print(text)
    if out:
        out.write_text(text + "\n")
    return 0
