"""From tracked markers to a calibrated snake: read recordings, measure them as
the paper does (Algorithms 1-2, CoM velocity, heading, tail angle, shape RMS),
make synthetic recordings, and fit a model to a recording of a known valve
schedule (system identification). Needs the ``tools`` extra
(``pip install softsnake[tools]``: scipy, cma, matplotlib).

- :mod:`softsnake.tools.recording`: the CSV layouts, ``read_recording``, ``read_schedule``;
- :mod:`softsnake.tools.measure`: the measurements (``python -m softsnake.tools.measure``);
- :mod:`softsnake.tools.synthetic`: synthetic recordings (``python -m softsnake.tools.synthetic``);
- :mod:`softsnake.tools.fit`: the fit (``python -m softsnake.tools.fit``).
"""

from .fit import FitResult, calibrated_scene, fit_model
from .measure import Measurements, compare, measure_recording, measure_trajectory, shape_rms
from .recording import Recording, RecordingError, read_recording, read_schedule, write_recording, write_schedule
from .synthetic import identification_schedule, synthesize

__all__ = [
    "FitResult",
    "Measurements",
    "Recording",
    "RecordingError",
    "calibrated_scene",
    "compare",
    "fit_model",
    "identification_schedule",
    "measure_recording",
    "measure_trajectory",
    "read_recording",
    "read_schedule",
    "shape_rms",
    "synthesize",
    "write_recording",
    "write_schedule",
]
