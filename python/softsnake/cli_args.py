"""What the command lines share: handing parsed arguments on as keywords.

:func:`keywords_from` turns the attributes of an ``argparse.Namespace`` into the
keywords of the function a command line calls (``softsnake.tools.cli`` and the
training scripts), so that each call names its arguments once.
"""

from __future__ import annotations

import argparse
from typing import Any

__all__ = ["keywords_from"]


def keywords_from(args: argparse.Namespace, *names: str, **renamed: str) -> dict[str, Any]:
    """``{name: args.name}`` for each of ``names``, and ``{keyword: args.attribute}``
    for each ``keyword="attribute"`` of ``renamed`` (an option spelt differently
    from the keyword it sets). A missing attribute raises ``AttributeError``."""
    out = {name: getattr(args, name) for name in names}
    out.update({keyword: getattr(args, attribute) for keyword, attribute in renamed.items()})
    return out
