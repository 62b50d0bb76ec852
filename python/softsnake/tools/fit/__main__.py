"""``python -m softsnake.tools.fit``: the command line of the fit (in :mod:`softsnake.tools.cli`)."""

from ..cli import fit_main

if __name__ == "__main__":
    raise SystemExit(fit_main())
