"""What the command lines share: the parser, user errors, handing parsed
arguments on as keywords.

- :func:`parser`: an ``argparse.ArgumentParser`` whose program name is the one
  the user typed (``python -m MODULE``, or the installed ``softsnake-...``
  command), whose help shows each option's default and whose errors are one line.
- :func:`guarded`: a ``main(argv)`` whose user mistakes (a bad value, a missing
  file, a missing extra) end in one line on stderr and exit code 2, as
  argparse's own errors do, instead of a traceback; its warnings are one line each.
- :func:`existing_file`: an argparse ``type`` for a file that must exist.
- :class:`Range`: the numbers an option may take, declared once: an argparse
  ``type`` whose error names the option and the allowed values, and a check of
  the same range on a function's argument (:data:`THREADS` for every ``--threads``).
- :func:`output_file`, :func:`output_folder`: argparse types for what a
  command writes, checked when the command line is parsed, before any work: not
  a folder where a file goes (nor a file where a folder goes), and the nearest
  existing folder on its path writable. Missing folders are created as the
  outputs are written (:func:`write_output` for a file; files already there are
  replaced, as every command line does).
- :func:`keywords_from`: the attributes of an ``argparse.Namespace`` as the
  keywords of the function a command line calls, so that each call names its
  arguments once.
"""

from __future__ import annotations

import argparse
import functools
import math
import numbers
import os
import re
import sys
import warnings
from pathlib import Path
from typing import Any, Callable

__all__ = [
    "Range",
    "THREADS",
    "USER_ERRORS",
    "command_name",
    "existing_file",
    "guarded",
    "keywords_from",
    "output_file",
    "output_folder",
    "parser",
    "plain",
    "write_output",
]

#: The exceptions that a user's input causes (a bad value, a missing or unreadable
#: file, a missing extra): one line and exit code 2 under :func:`guarded`.
USER_ERRORS = (ValueError, OSError, ImportError)


def plain(text: str) -> str:
    """``text`` (a docstring) without reStructuredText markup: ``:func:`~a.b```
    becomes ``b``, ``:mod:`a``` ``a``, double and single backticks go."""
    def role(m: re.Match) -> str:
        name = m.group(2)
        return name.split(".")[-1] if m.group(1) else name

    text = re.sub(r":[a-z]+:`(~?)([^`]*)`", role, text)
    return text.replace("``", "").replace("`", "")


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's line breaks and ends each option's help with its
    default, unless the help already says it, the option is required or a flag."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if "\n" in text.strip():  # a docstring: its own line breaks
            return super()._fill_text(text, width, indent)
        return argparse.HelpFormatter._fill_text(self, text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = plain(action.help or "")
        if (
            "default" in text
            or action.required
            or action.nargs == 0
            or action.default is argparse.SUPPRESS
            or not action.option_strings
        ):
            return text
        default = action.default
        if default is None or (isinstance(default, (list, tuple)) and not default):
            return f"{text} (default: none)"
        return f"{text} (default: {default})"


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (no usage block): the
    mistake, then where the options are listed. Exit code 2, as argparse's."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def command_name(module: str) -> str:
    """How the user ran the command line of ``module`` (``"training.evaluate"``):
    the installed ``softsnake-...`` script's name, else ``python -m MODULE``."""
    name = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return name if name.startswith("softsnake-") else f"python -m {module}"


def parser(module: str, description: str | None = None, **kwargs: Any) -> argparse.ArgumentParser:
    """The parser of the command line of ``module``, named :func:`command_name`."""
    return _Parser(
        prog=command_name(module),
        description=plain(description) if description else None,
        formatter_class=_HelpFormatter,
        **kwargs,
    )


def existing_file(text: str) -> Path:
    """An argparse ``type``: the path of a file that exists."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no such file: {text}")
    return path


class Range:
    """The numbers an option (or a function's argument) may take: finite, of
    ``kind`` (``int`` or ``float``), at least ``minimum``, at most ``maximum`` and
    greater than ``above`` (each None: no bound); ``note`` says why, if it is not
    plain. Declared once, it is an argparse ``type`` (the error states the range,
    argparse prefixes the option's name) and checks a Python value
    (:meth:`check`: a ``ValueError`` naming the argument)."""

    def __init__(
        self,
        kind: type = float,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        above: float | None = None,
        note: str = "",
    ):
        self.kind, self.minimum, self.maximum, self.above, self.note = kind, minimum, maximum, above, note
        self.__name__ = "integer" if kind is int else "number"  # what argparse calls the type

    @property
    def allowed(self) -> str:
        """The range in words: ``an integer >= 2``, ``a finite number > 0``."""
        show = str if self.kind is int else "{:g}".format
        words = ["an integer" if self.kind is int else "a finite number"]
        if self.minimum is not None and self.maximum is not None:
            words.append(f"in [{show(self.minimum)}, {show(self.maximum)}]")
        elif self.minimum is not None:
            words.append(f">= {show(self.minimum)}")
        elif self.maximum is not None:
            words.append(f"<= {show(self.maximum)}")
        if self.above is not None:
            words.append(f"> {show(self.above)}")
        return " ".join(words) + (f"; {self.note}" if self.note else "")

    def contains(self, value: Any) -> bool:
        """Whether ``value`` (a Python number; a bool is none) is in the range."""
        if isinstance(value, bool) or not isinstance(value, numbers.Integral if self.kind is int else numbers.Real):
            return False
        return (
            (isinstance(value, numbers.Integral) or math.isfinite(value))
            and (self.minimum is None or value >= self.minimum)
            and (self.maximum is None or value <= self.maximum)
            and (self.above is None or value > self.above)
        )

    def check(self, name: str, value: Any) -> Any:
        """``value`` if in the range, else a ``ValueError`` naming ``name``."""
        if not self.contains(value):
            raise ValueError(f"invalid value for `{name}`: {value!r} (allowed: {self.allowed})")
        return value

    def __call__(self, text: str) -> Any:
        try:
            value = self.kind(text)
        except ValueError:
            value = None
        if not self.contains(value):
            raise argparse.ArgumentTypeError(f"invalid value {text!r} (allowed: {self.allowed})")
        return value


#: ``--threads`` of every command line: at least one (the core caps the count at
#: its maximum and at the machine's CPUs; not given: all of them).
THREADS = Range(int, minimum=1)


def _writable_folder(path: Path, text: str) -> None:
    """Refuses ``path`` (a folder to write into, maybe not there yet) unless the
    nearest existing folder on it is a folder this process may write into."""
    near = path
    while not near.exists():  # ends at "." or "/" at the latest
        near = near.parent
    if not near.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {text}: {near} is a file, not a folder")
    if not os.access(near, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write {text}: the folder {near} is not writable")


def output_file(text: str) -> Path:
    """An argparse ``type``: a file to write (replaced if there; its missing
    folders are created by :func:`write_output`). Refused before any work: a
    folder, or a path whose nearest existing folder is a file or not writable."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write {text}: it is a folder, not a file")
    _writable_folder(path.parent, text)
    return path


def output_folder(text: str) -> Path:
    """An argparse ``type``: a folder to write into (created with its parents if
    missing; files already in it are replaced). Refused before any work: an
    existing file, or a path whose nearest existing folder is a file or not
    writable."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"cannot write into {text}: it is a file, not a folder")
    _writable_folder(path, text)
    return path


def write_output(path: str | Path, text: str) -> Path:
    """Writes ``text`` to the file ``path`` (an :func:`output_file`), creating its missing folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def guarded(module: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Decorates ``main(argv) -> int`` of ``module``'s command line: a
    :data:`USER_ERRORS` exception prints ``PROG: error: MESSAGE`` (one line, PROG
    its :func:`command_name`) on stderr and returns 2; a warning prints
    ``PROG: warning: MESSAGE``, one line too."""

    def one_line(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ARG001
        print(f"{command_name(module)}: warning: {' '.join(str(message).split())}", file=sys.stderr)

    def wrap(run: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(run)
        def main(argv: list[str] | None = None) -> int:
            try:
                with warnings.catch_warnings():
                    warnings.showwarning = one_line
                    return run(argv)
            except USER_ERRORS as e:
                message = " ".join(str(e).split()) or type(e).__name__
                print(f"{command_name(module)}: error: {message}", file=sys.stderr)
                return 2

        return main

    return wrap


def keywords_from(args: argparse.Namespace, *names: str, **renamed: str) -> dict[str, Any]:
    """``{name: args.name}`` for each of ``names``, and ``{keyword: args.attribute}``
    for each ``keyword="attribute"`` of ``renamed`` (an option spelt differently
    from the keyword it sets). A missing attribute raises ``AttributeError``."""
    out = {name: getattr(args, name) for name in names}
    out.update({keyword: getattr(args, attribute) for keyword, attribute in renamed.items()})
    return out
