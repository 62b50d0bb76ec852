"""From tracked markers to a calibrated snake: read recordings, measure them as
the paper does (Algorithms 1-2, CoM velocity, heading, tail angle, shape RMS),
make synthetic recordings, and fit a model to a recording of a known valve
schedule (system identification). Needs the ``tools`` extra
(``pip install '.[tools]'`` in the source folder: scipy, cma, matplotlib).

- :mod:`softsnake.tools.recording`: the CSV layouts, ``read_recording``, ``read_schedule``;
- :mod:`softsnake.tools.measure`: the measurements (``python -m softsnake.tools.measure``);
- :mod:`softsnake.tools.experiments`: the step test, the pull test and the bend test (``read_step_test``,
  ``read_pull_test``, ``read_bend_test``);
- :mod:`softsnake.tools.synthetic`: synthetic recordings (``python -m softsnake.tools.synthetic``);
- :mod:`softsnake.tools.fit`: the fit (``python -m softsnake.tools.fit``);
- :mod:`softsnake.tools.cli`: the command lines of the fit and the measurements
  (``fit/__main__.py`` and ``measure/__main__.py`` run them, so that neither
  module imports its command line back).
"""

import importlib
from typing import Any

# Loaded on first use, so that ``python -m softsnake.tools.fit`` (and the other
# command lines) do not import their own module twice.
_WHERE = {
    "FitResult": "fit",
    "calibrated_scene": "fit",
    "fit_model": "fit",
    "Measurements": "measure",
    "compare": "measure",
    "measure_recording": "measure",
    "measure_trajectory": "measure",
    "shape_rms": "measure",
    "Recording": "recording",
    "RecordingError": "recording",
    "read_recording": "recording",
    "read_schedule": "recording",
    "write_recording": "recording",
    "write_schedule": "recording",
    "BendTest": "experiments",
    "PullTest": "experiments",
    "StepTest": "experiments",
    "read_bend_test": "experiments",
    "read_pull_test": "experiments",
    "read_step_test": "experiments",
    "write_bend_test": "experiments",
    "write_pull_test": "experiments",
    "write_step_test": "experiments",
    "identification_schedule": "synthetic",
    "synthesize": "synthetic",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "BendTest",
    "FitResult",
    "Measurements",
    "PullTest",
    "Recording",
    "RecordingError",
    "StepTest",
    "calibrated_scene",
    "compare",
    "fit_model",
    "identification_schedule",
    "measure_recording",
    "measure_trajectory",
    "read_bend_test",
    "read_pull_test",
    "read_recording",
    "read_schedule",
    "read_step_test",
    "shape_rms",
    "synthesize",
    "write_bend_test",
    "write_pull_test",
    "write_recording",
    "write_schedule",
    "write_step_test",
]
