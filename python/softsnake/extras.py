"""The optional extras of the package and the one error for a missing one.

softsnake installs from its source folder (``pip install .``); each optional
feature comes with an extra of ``pyproject.toml``, installed as
``pip install '.[EXTRA]'`` in that folder:

======== =========================================================================
extra    what it adds
======== =========================================================================
rl       training: Stable-Baselines3 (``softsnake.sb3``, ``training``), PyYAML,
         TensorBoard, progress bars
tools    marker recordings and the model fit (``softsnake.tools``): SciPy, CMA-ES
plot     the figures (matplotlib)
ray      sweeps, searches and RLlib on Ray (``softsnake.sweep --ray``, ``training.tune``)
human    ``render_mode="human"``: a pygame window
======== =========================================================================

:func:`require` imports a module of an extra or raises :class:`MissingExtraError`
(a ``ModuleNotFoundError``) that names the extra to install.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["COLORMAP", "EXTRAS", "MissingExtraError", "pyplot", "require"]

#: The colour map of every filled plot: perceptually uniform, readable in grey and
#: by colour-blind readers.
COLORMAP = "viridis"

#: The extras and what each is for (the keys of ``[project.optional-dependencies]``).
EXTRAS = {
    "rl": "training with Stable-Baselines3",
    "tools": "marker recordings and the model fit",
    "plot": "the figures",
    "ray": "Ray: distributed sweeps, searches and RLlib",
    "human": 'render_mode="human"',
}


class MissingExtraError(ModuleNotFoundError):
    """A module of an optional extra is not installed; the message says which
    extra installs it."""


def require(module: str, extra: str, feature: str, package: str | None = None) -> ModuleType:
    """The module ``module`` (imported), or a :class:`MissingExtraError` saying that
    ``feature`` needs ``package`` (default: the module's name) and to run
    ``pip install '.[extra]'``. A module set to None in ``sys.modules`` counts as
    missing, as in ``import``."""
    if extra not in EXTRAS:
        raise ValueError(f"extra must be one of {list(EXTRAS)}, got {extra!r}")
    try:
        return importlib.import_module(module)
    except ImportError as e:
        name = package or module.split(".")[0]
        raise MissingExtraError(
            f"{feature} needs {name}, which is not installed: run pip install '.[{extra}]' "
            f"in the softsnake source folder (the {extra} extra: {EXTRAS[extra]})",
            name=module,
        ) from e


def pyplot(feature: str) -> ModuleType:
    """``matplotlib.pyplot`` with the non-interactive Agg backend (figures are
    written to files), or a :class:`MissingExtraError` naming the plot extra."""
    matplotlib = require("matplotlib", "plot", feature)
    matplotlib.use("Agg")
    return require("matplotlib.pyplot", "plot", feature, "matplotlib")
