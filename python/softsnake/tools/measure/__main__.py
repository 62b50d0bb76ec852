"""``python -m softsnake.tools.measure``: the command line of the measurements (in :mod:`softsnake.tools.cli`)."""

from ..cli import measure_main

if __name__ == "__main__":
    raise SystemExit(measure_main())
