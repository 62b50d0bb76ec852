"""The paper's Fig. 17 sweep: CoM speed of the open-loop square-wave valve gait
over 56 frequencies (0.16-1.5 Hz) x 31 supply pressures (3.125-5 psi), all grid
points in one parallel batch.

>>> import softsnake.fig17 as f17
>>> speeds, wall = f17.sweep(dt=5e-3, freqs=f17.FREQS[::11], pressures=f17.PRESSURES[::10])
>>> speeds.shape
(4, 6)

The speed of a gait is its steady speed: the CoM displacement over one gait period
in the periodic steady state, divided by the period (a whole period, so the
number does not depend on where in a cycle the measurement starts or ends, and
the lateral wiggle of the CoM cancels exactly). Two ways to compute it:

- ``method="rollout"``: 30 s rollouts from rest (:func:`softsnake.rollout_many`),
  the speed over the last whole period that ends by 30 s. This is the brute-force
  definition; the reference (``benchmarks/fig17_reference.json``) is computed so.
- ``method="periodic"`` (default): :func:`softsnake.periodic_many` simulates whole
  periods from rest only until the state in the body frame repeats (relative
  tolerance ``tol``), which takes 4-5 s of motion at most frequencies instead of 30 s;
  every later period of the rollout is the same rigid motion, so the speed is the same.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ._core import SnakeModel, SquareWaveValves, periodic_many, rollout_many

#: The paper's grid (Fig. 17): frequencies (Hz) and supply pressures (psi).
FREQS = np.linspace(0.16, 1.5, 56)
PRESSURES = np.linspace(3.125, 5.0, 31)
#: Solver step of the sweep (implicit solver), s.
DEFAULT_DT = 5e-3
#: Simulated time per rollout of the brute-force method, s.
DURATION = 30.0
#: Relative tolerance of the periodic method's state repeat (the speed's error
#: from stopping is about 4 times this: 4e-5 at most on the grid at 5 ms).
TOL = 1e-5


def com_speed(t: np.ndarray, com: np.ndarray, t0: float) -> float:
    """Speed (m/s): the least-squares CoM velocity over the records at ``t >= t0``
    (for a recording that is not periodic; the sweep uses whole periods)."""
    m = t >= t0
    if m.sum() < 2:
        raise ValueError(f"need at least two records after t0 = {t0} s, got {int(m.sum())}")
    tt = t[m] - t[m].mean()
    v = (tt[:, None] * (com[m] - com[m].mean(axis=0))).sum(axis=0) / (tt * tt).sum()
    return float(np.hypot(v[0], v[1]))


def period_speed(com: np.ndarray, period: float) -> float:
    """Speed (m/s) over the last whole period of CoM records taken once per period."""
    if len(com) < 2:
        raise ValueError(f"need at least two records one period apart, got {len(com)}")
    d = com[-1] - com[-2]
    return float(np.hypot(d[0], d[1]) / period)


def _gaits(freqs: np.ndarray, pressures: np.ndarray) -> list[SquareWaveValves]:
    return [SquareWaveValves(frequency=float(f), pressure=float(p)) for p in pressures for f in freqs]


def periodic_sweep(
    dt: float = DEFAULT_DT,
    freqs: Sequence[float] | np.ndarray = FREQS,
    pressures: Sequence[float] | np.ndarray = PRESSURES,
    model: SnakeModel | None = None,
    num_threads: int | None = None,
    tol: float = TOL,
    max_duration: float = 60.0,
) -> tuple[np.ndarray, float, dict]:
    """The periodic method of :func:`sweep`: speeds (mm/s, pressures x frequencies),
    wall time (s) and the per-gait output of :func:`softsnake.periodic_many`
    (``duration``, ``steps``, ``residual``, ... reshaped like the speeds). Raises
    ``RuntimeError`` if a gait does not settle within ``max_duration``."""
    model = model or SnakeModel.paper_simulation()
    freqs = np.asarray(freqs, float)
    pressures = np.asarray(pressures, float)
    t0 = time.perf_counter()
    out = periodic_many(
        model, _gaits(freqs, pressures), dt=dt, tol=tol, max_duration=max_duration, num_threads=num_threads
    )
    wall = time.perf_counter() - t0
    if not out["converged"].all():
        k = int(np.argmin(out["converged"]))
        raise RuntimeError(
            f"the gait at {freqs[k % len(freqs)]} Hz, {pressures[k // len(freqs)]} psi did not settle to a"
            f" periodic motion within {max_duration} s (residual {out['residual'][k]:.1e})"
        )
    shape = (len(pressures), len(freqs))
    info = {k: v.reshape(shape + v.shape[1:]) for k, v in out.items()}
    return info["speed"] * 1e3, wall, info


def sweep(
    dt: float = DEFAULT_DT,
    freqs: Sequence[float] | np.ndarray = FREQS,
    pressures: Sequence[float] | np.ndarray = PRESSURES,
    model: SnakeModel | None = None,
    num_threads: int | None = None,
    method: str = "periodic",
    duration: float = DURATION,
    tol: float = TOL,
) -> tuple[np.ndarray, float]:
    """Steady CoM speeds (mm/s, pressures x frequencies) of the square-wave valve gait
    on the grid, implicit solver with step ``dt``, and the wall time (s) of the batch.

    ``method``: "periodic" (stop once the motion repeats, tolerance ``tol``) or
    "rollout" (rollouts of ``duration`` seconds, the last whole period)."""
    if method == "periodic":
        speeds, wall, _ = periodic_sweep(dt, freqs, pressures, model, num_threads, tol, max(duration, 60.0))
        return speeds, wall
    if method != "rollout":
        raise ValueError(f'method must be "periodic" or "rollout", got {method!r}')
    model = model or SnakeModel.paper_simulation()
    freqs = np.asarray(freqs, float)
    pressures = np.asarray(pressures, float)
    speeds = np.empty((len(pressures), len(freqs)))
    wall = 0.0
    for j, f in enumerate(freqs):
        period = 1.0 / f
        if duration < 2 * period:
            raise ValueError(f"duration = {duration} s is shorter than two periods at {f} Hz")
        t0 = time.perf_counter()
        # a record every period: the records cut the steps where the periodic method's checks do
        trajs = rollout_many(
            model,
            _gaits(np.array([f]), pressures),
            # whole periods (a rollout ends at its duration, after a shorter last record)
            duration=math.floor(duration / period + 1e-9) * period,
            dt=dt,
            solver="implicit",
            record_dt=period,
            num_threads=num_threads,
        )
        wall += time.perf_counter() - t0
        speeds[:, j] = [period_speed(tr.com, period) * 1e3 for tr in trajs]
    return speeds, wall


def optimal_frequencies(speeds: np.ndarray, freqs: np.ndarray = FREQS) -> np.ndarray:
    """The fastest frequency (Hz) at each pressure (row of ``speeds``)."""
    return np.asarray(freqs)[np.argmax(speeds, axis=1)]
