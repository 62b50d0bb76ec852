"""Progress bars of long runs (sweeps, fits, evaluations): tqdm when it is
installed (the rl extra has it), else a plain counter on stderr.

>>> for chunk in progress(chunks, desc="sweep", unit="chunk"):  # doctest: +SKIP
...     run(chunk)
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any

__all__ = ["Progress", "progress"]


class Progress:
    """The counter used without tqdm: ``desc: n/total unit (p %), t s`` on
    stderr, redrawn in place on a terminal, else a line at most every 10 s and
    at the end. ``update(n)``, ``close()`` and iteration as tqdm's."""

    def __init__(self, iterable: Iterable[Any] | None, total: int | None, desc: str, unit: str) -> None:
        self.iterable, self.desc, self.unit = iterable, desc, unit
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.total, self.n = total, 0
        self.t0 = self.last = time.perf_counter()
        self.tty = sys.stderr.isatty()
        self.closed = False

    def _line(self) -> str:
        of = f"/{self.total}" if self.total else ""
        pct = f" ({100 * self.n / self.total:.0f} %)" if self.total else ""
        return f"{self.desc}: {self.n}{of} {self.unit}{pct}, {time.perf_counter() - self.t0:.0f} s"

    def update(self, n: int = 1) -> None:
        self.n += n
        now = time.perf_counter()
        if self.tty:
            print("\r" + self._line(), end="", file=sys.stderr, flush=True)
        elif now - self.last >= 10.0:
            print(self._line(), file=sys.stderr, flush=True)
            self.last = now

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            print(("\r" if self.tty else "") + self._line(), file=sys.stderr, flush=True)

    def __iter__(self) -> Iterator[Any]:
        try:
            for x in self.iterable or ():
                yield x
                self.update()
        finally:
            self.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def progress(
    iterable: Iterable[Any] | None = None,
    total: int | None = None,
    desc: str = "",
    unit: str = "it",
    enabled: bool = True,
) -> Any:
    """A progress bar over ``iterable`` (or one to ``update(n)`` by hand up to
    ``total``): ``tqdm.tqdm`` if importable, else :class:`Progress`. With
    ``enabled=False`` nothing is shown (tqdm's ``disable``)."""
    try:
        from tqdm import tqdm  # noqa: PLC0415
    except ImportError:
        tqdm = None
    if tqdm is not None:
        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not enabled, file=sys.stderr)
    if not enabled:
        return _Quiet(iterable)
    return Progress(iterable, total, desc, unit)


class _Quiet:
    """What ``progress(enabled=False)`` returns without tqdm: the same interface, silent."""

    def __init__(self, iterable: Iterable[Any] | None) -> None:
        self.iterable = iterable

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass

    def __iter__(self) -> Iterator[Any]:
        return iter(self.iterable or ())

    def __enter__(self) -> _Quiet:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass
