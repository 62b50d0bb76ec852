"""The paper's Fig. 17 sweep: CoM speed of the open-loop square-wave valve gait
over 56 frequencies (0.16-1.5 Hz) x 31 supply pressures (3.125-5 psi), 30 s of
motion each, all rollouts in one parallel batch (:func:`softsnake.rollout_many`).

>>> import softsnake.fig17 as f17
>>> speeds, wall = f17.sweep(dt=5e-3, freqs=f17.FREQS[::11], pressures=f17.PRESSURES[::10])
>>> speeds.shape
(4, 6)

The speed of one rollout is the magnitude of the CoM velocity fitted by least
squares to the CoM positions after ``T_SETTLE`` (records every ``RECORD_DT``):
over many gait cycles the fit averages out the lateral wiggle of the CoM, so
the number does not depend on where in a cycle the run ends.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from ._core import SnakeModel, SquareWaveValves, rollout_many

#: The paper's grid (Fig. 17): frequencies (Hz) and supply pressures (psi).
FREQS = np.linspace(0.16, 1.5, 56)
PRESSURES = np.linspace(3.125, 5.0, 31)
#: Simulated time per rollout, s.
DURATION = 30.0
#: Start of the speed measurement, s (the actuators' start-up transient is over).
T_SETTLE = 10.0
#: Interval between recorded states, s.
RECORD_DT = 0.05


def com_speed(t: np.ndarray, com: np.ndarray, t0: float = T_SETTLE) -> float:
    """Speed (m/s): the least-squares CoM velocity over the records at ``t >= t0``."""
    m = t >= t0
    if m.sum() < 2:
        raise ValueError(f"need at least two records after t0 = {t0} s, got {int(m.sum())}")
    tt = t[m] - t[m].mean()
    v = (tt[:, None] * (com[m] - com[m].mean(axis=0))).sum(axis=0) / (tt * tt).sum()
    return float(np.hypot(v[0], v[1]))


def sweep(
    dt: float = 5e-3,
    freqs: Sequence[float] | np.ndarray = FREQS,
    pressures: Sequence[float] | np.ndarray = PRESSURES,
    model: SnakeModel | None = None,
    num_threads: int | None = None,
    duration: float = DURATION,
) -> tuple[np.ndarray, float]:
    """CoM speeds (mm/s, pressures x frequencies) of the square-wave valve gait on
    the grid, implicit solver with step ``dt``, and the wall time (s) of the batch."""
    model = model or SnakeModel.paper_simulation()
    freqs = np.asarray(freqs, float)
    pressures = np.asarray(pressures, float)
    gaits = [SquareWaveValves(frequency=float(f), pressure=float(p)) for p in pressures for f in freqs]
    t0 = time.perf_counter()
    trajs = rollout_many(
        model, gaits, duration=duration, dt=dt, solver="implicit", record_dt=RECORD_DT, num_threads=num_threads
    )
    wall = time.perf_counter() - t0
    speeds = np.array([com_speed(tr.t, tr.com) * 1e3 for tr in trajs])
    return speeds.reshape(len(pressures), len(freqs)), wall


def optimal_frequencies(speeds: np.ndarray, freqs: np.ndarray = FREQS) -> np.ndarray:
    """The fastest frequency (Hz) at each pressure (row of ``speeds``)."""
    return np.asarray(freqs)[np.argmax(speeds, axis=1)]
