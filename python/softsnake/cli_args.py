"""What the command lines share: the parser, user errors, handing parsed
arguments on as keywords.

- :func:`parser`: an ``argparse.ArgumentParser`` whose program name is the one
  the user typed (``python -m MODULE``, or the installed ``softsnake-...``
  command), whose help shows each option's default and whose errors are one line.
- :func:`guarded`: a ``main(argv)`` whose user mistakes (a bad value, a missing
  file, a missing extra) end in one line on stderr and exit code 2, as
  argparse's own errors do, instead of a traceback.
- :func:`existing_file`: an argparse ``type`` for a file that must exist.
- :func:`keywords_from`: the attributes of an ``argparse.Namespace`` as the
  keywords of the function a command line calls, so that each call names its
  arguments once.
"""

from __future__ import annotations

import argparse
import functools
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["USER_ERRORS", "command_name", "existing_file", "guarded", "keywords_from", "parser", "plain"]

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


def guarded(module: str) -> Callable[[Callable[..., int]], Callable[..., int]]:
    """Decorates ``main(argv) -> int`` of ``module``'s command line: a
    :data:`USER_ERRORS` exception prints ``PROG: error: MESSAGE`` (one line, PROG
    its :func:`command_name`) on stderr and returns 2."""

    def wrap(run: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(run)
        def main(argv: list[str] | None = None) -> int:
            try:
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
