"""The two baselines the learned policy is measured against.

- :class:`OpenLoopPolicy`: the paper's open-loop square-wave valve gait (as
  ``softsnake.SquareWaveValves`` and ``softsnake.envs.SquareWaveGaitPolicy``:
  segment j's right chamber is open while ``sin(2 pi (f t - j / N)) > 0``, its
  left one otherwise), at the best frequency of the scene's pressure
  (:func:`best_open_loop_frequency`, a sweep on the nominal snake, as Fig. 17).
- :class:`HeadingController`: the same gait with a curvature offset that steers
  (Liljebäck & Pettersen's joint-offset steering): the offset is a PD law on
  the heading error towards a line-of-sight heading ``-atan(lateral / delta)``,
  realised in valve mode by shifting each segment's left/right duty as the
  core's gait mode does (the right chamber is open ``(1 + b) / 2`` of the cycle
  around the quarter phase, the left one the rest; ``b > 0`` bends left and
  turns the snake left). Its gains come from a small grid search on tuning
  seeds (:func:`tune_heading_controller`).

``python -m training.baselines`` runs the frequency sweep and the tuning and
writes the parameters to ``runs/baselines/baselines.json`` (``--out``). The
evaluation reads the committed ``training/baselines.json``; to replace it, give
that path to ``--out`` (nothing overwrites it by default).
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from softsnake import SquareWaveValves
from softsnake.cli_args import guarded, output_file, parser, write_output
from softsnake.envs.base import make_batch

from .episodes import eval_env_kwargs, run_episodes
from .metrics import episode_metrics, summarise
from .seeds import TUNING_SEEDS

BASELINES_JSON = Path(__file__).resolve().parent / "baselines.json"
#: The names of the baselines (:func:`make_baseline`).
BASELINE_NAMES = ("open-loop", "heading-controller")


def square_wave_valves(
    t: float, frequency: np.ndarray, bias: np.ndarray, n_links: int = 5, duty: float = 1.0
) -> np.ndarray:
    """Valve states (B, 2 (N-1)) of the square-wave gait at time ``t`` with a
    per-snake frequency (B,) and duty shift ``bias`` (B,) in [-1, 1] (0: the
    paper's gait): for each snake, the core's ``softsnake.SquareWaveValves`` (the
    gait of the core's gait mode) with that frequency, bias and ``duty``. Segment
    j's phase is ``s = f t - j / N`` (cycles); its right valve is open for
    ``|s - 1/4| < duty (1 + b) / 4`` and its left one for
    ``|s - 3/4| < duty (1 - b) / 4`` (circular distances)."""
    frequency, bias = np.broadcast_arrays(np.asarray(frequency, float), np.asarray(bias, float))
    gaits = [
        SquareWaveValves(frequency=f, bias=b, duty=float(duty))
        for f, b in zip(frequency.ravel().tolist(), bias.ravel().tolist())
    ]
    out = np.zeros((len(gaits), 2 * (n_links - 1)), np.uint8)
    for row, gait in zip(out, gaits):
        row[:] = gait.valves_at(t, n_links)
    return out


class OpenLoopPolicy:
    """The paper's open-loop square-wave valve gait at ``frequency`` Hz.

    The valves of a control period are those at its middle (as
    ``softsnake.envs.SquareWaveGaitPolicy``)."""

    def __init__(self, frequency: float, control_period: float = 0.05, n_links: int = 5) -> None:
        self.frequency = float(frequency)
        self.control_period = float(control_period)
        self.n_links = int(n_links)
        self.name = f"open-loop {self.frequency:.3g} Hz"
        self._n = 1

    def reset(self, n: int) -> None:
        self._n = n

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray:
        tm = t + 0.5 * self.control_period
        return square_wave_valves(tm, np.full(len(obs), self.frequency), np.zeros(len(obs)), self.n_links)


class HeadingController:
    """Square-wave gait plus a steering offset from a PD law on the heading error.

    Per snake and control step: heading error ``e = atan2(sin, cos)`` of the
    observation (target minus heading), line-of-sight error
    ``e_los = e - atan(lateral / los_delta)`` (``los_delta = inf``: plain heading
    hold), low-pass filtered over ``filter_tau`` (the gait's own heading
    oscillation is not an error), then the duty shift
    ``b = clip(kp e_f + kd de_f/dt + ki int e_f dt, -bias_max, bias_max)``.
    Every parameter may be a scalar or one value per snake (the tuning runs all
    candidates in one batch).
    """

    def __init__(
        self,
        obs_names: list[str],
        frequency: float | np.ndarray,
        kp: float | np.ndarray = 1.0,
        kd: float | np.ndarray = 0.0,
        ki: float | np.ndarray = 0.0,
        los_delta: float | np.ndarray = math.inf,
        filter_tau: float | np.ndarray = 0.5,
        bias_max: float = 0.6,
        control_period: float = 0.05,
        n_links: int = 5,
    ) -> None:
        self.i_sin = obs_names.index("sin_heading_error")
        self.i_cos = obs_names.index("cos_heading_error")
        self.i_lat = obs_names.index("lateral_offset")
        self.frequency = frequency
        self.kp, self.kd, self.ki = kp, kd, ki
        self.los_delta = los_delta
        self.filter_tau = filter_tau
        self.bias_max = float(bias_max)
        self.control_period = float(control_period)
        self.n_links = int(n_links)
        self.name = "heading controller"
        self.reset(1)

    def params(self) -> dict[str, Any]:
        def f(x: Any) -> Any:
            x = np.asarray(x, float)
            return float(x) if x.ndim == 0 else x.tolist()

        return {
            "frequency": f(self.frequency),
            "kp": f(self.kp),
            "kd": f(self.kd),
            "ki": f(self.ki),
            "los_delta": f(self.los_delta),
            "filter_tau": f(self.filter_tau),
            "bias_max": self.bias_max,
        }

    def reset(self, n: int) -> None:
        self._ef = np.zeros(n)
        self._prev = np.zeros(n)
        self._int = np.zeros(n)
        self._first = True
        self.bias_history: list[np.ndarray] = []

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray:
        dt = self.control_period
        e = np.arctan2(obs[:, self.i_sin], obs[:, self.i_cos]).astype(float)
        lat = obs[:, self.i_lat].astype(float)
        delta = np.asarray(self.los_delta, float)
        los = np.where(np.isfinite(delta), np.arctan(lat / np.where(np.isfinite(delta), delta, 1.0)), 0.0)
        e_los = e - los
        if self._first:
            self._ef = e_los.copy()
            self._prev = e_los.copy()
            self._first = False
        alpha = dt / (np.asarray(self.filter_tau, float) + dt)
        self._ef = self._ef + alpha * (e_los - self._ef)
        de = (self._ef - self._prev) / dt
        self._prev = self._ef.copy()
        self._int = self._int + self._ef * dt
        b = np.clip(self.kp * self._ef + self.kd * de + self.ki * self._int, -self.bias_max, self.bias_max)
        self.bias_history.append(b)
        tm = t + 0.5 * dt
        return square_wave_valves(tm, np.broadcast_to(self.frequency, b.shape), b, self.n_links)


# ---------------------------------------------------------------------------------------------
# the open-loop frequency sweep


def open_loop_sweep(
    pressure: float = 3.75,
    frequencies: np.ndarray | None = None,
    seconds: float = 40.0,
    settle: float = 10.0,
    scene: str = "straight",
) -> tuple[np.ndarray, np.ndarray]:
    """CoM speed (m/s, displacement from ``settle`` to ``seconds`` over the time)
    of the square-wave gait on the nominal snake of ``scene`` (randomisation off)
    at ``pressure`` for each frequency, in one batch (the control period's valve
    quantisation included, as the policies see it)."""
    if frequencies is None:
        frequencies = np.round(np.arange(0.40, 1.0001, 0.025), 4)
    frequencies = np.asarray(frequencies, float)
    n = len(frequencies)
    kw = {"randomize": False, "episode_seconds": seconds + 1.0, "overrides": {"pressure": float(pressure)}}
    batch, _, _ = make_batch(n, 0, scene, None, kw)
    batch.reset(seed=0)
    dt = batch.control_period
    steps = int(round(seconds / dt))
    k0 = int(round(settle / dt))
    p0 = None
    for k in range(steps):
        batch.step(square_wave_valves((k + 0.5) * dt, frequencies, np.zeros(n), batch.n_links))
        if k + 1 == k0:
            p0 = np.array([batch.render_state(i)["com"] for i in range(n)])
    p1 = np.array([batch.render_state(i)["com"] for i in range(n)])
    speed = np.linalg.norm(p1 - p0, axis=1) / (seconds - settle)
    return frequencies, speed


def best_open_loop_frequency(pressure: float = 3.75, **kw: Any) -> tuple[float, float]:
    """``(frequency Hz, speed m/s)`` of the fastest square-wave gait on the nominal snake."""
    f, v = open_loop_sweep(pressure, **kw)
    k = int(np.argmax(v))
    return float(f[k]), float(v[k])


# ---------------------------------------------------------------------------------------------
# tuning the heading controller


def tune_heading_controller(
    frequency: float,
    n_snakes: int = 48,
    seconds: float = 120.0,
    grid: dict[str, list[float]] | None = None,
    seed: int = TUNING_SEEDS[0],
    verbose: bool = True,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Grid search of the heading controller's gains on ``n_snakes`` randomised
    snakes from the tuning seeds (all candidates in one batch), episodes as long
    as the evaluation's. Score: mean heading drift (deg/m) + 20 x mean lateral
    deviation (m), so 5 cm of lateral deviation weigh as 1 deg/m of drift,
    among the candidates that keep at least 95 % of the fastest candidate's mean
    speed (steering must not cost the gait its speed: strong derivative gains
    distort the gait and stall some snakes). Returns the best parameters and
    the table of all candidates (best first)."""
    if seed < TUNING_SEEDS[0] or seed + n_snakes > TUNING_SEEDS[1]:
        raise ValueError(f"tuning seeds must lie in {TUNING_SEEDS}")
    grid = grid or {
        "kp": [0.5, 1.0, 2.0],
        "kd": [0.0, 0.1],
        "los_delta": [math.inf, 0.1, 0.25, 0.5],
        "filter_tau": [0.7],
    }
    names = list(grid)
    cands = [dict(zip(names, vals)) for vals in itertools.product(*(grid[k] for k in names))]
    seeds = [seed + i for _ in cands for i in range(n_snakes)]
    kw = eval_env_kwargs("straight", seconds)
    probe, _, _ = make_batch(1, 0, None, 1, dict(kw))
    per = {k: np.repeat([c[k] for c in cands], n_snakes) for k in names}
    ctrl = HeadingController(list(probe.obs_names), frequency=frequency, **per)
    t0 = time.perf_counter()
    ep = run_episodes(ctrl, seeds, kw, seconds)
    rows = episode_metrics(ep)
    table = []
    for c_i, c in enumerate(cands):
        summ = summarise(rows[c_i * n_snakes : (c_i + 1) * n_snakes])
        score = summ["heading_drift_deg_per_m"]["mean"] + 20.0 * summ["lateral_deviation_m"]["mean"]
        table.append(
            {
                **c,
                "score": score,
                "drift": summ["heading_drift_deg_per_m"]["mean"],
                "lateral": summ["lateral_deviation_m"]["mean"],
                "speed_mm_s": summ["speed_mm_s"]["mean"],
                "travelled_1m_fraction": summ["travelled_1m_fraction"],
            }
        )
    fastest = max(r["speed_mm_s"] for r in table)
    for r in table:
        r["keeps_speed"] = bool(r["speed_mm_s"] >= 0.95 * fastest)
    table.sort(key=lambda r: (not r["keeps_speed"], r["score"]))
    if verbose:
        print(f"heading controller: {len(cands)} candidates x {n_snakes} snakes in {time.perf_counter() - t0:.1f} s")
        for r in table[:8]:
            print("  " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    best = {k: table[0][k] for k in names}
    best.setdefault("kd", 0.0)
    return best, table


def load_baselines(path: Path = BASELINES_JSON) -> dict[str, Any]:
    """The committed baseline parameters (``training/baselines.json``), or a
    fresh sweep and tuning if that file is missing."""
    if path.is_file():
        return json.loads(path.read_text())
    return compute_baselines(verbose=False)


def compute_baselines(pressure: float = 3.75, verbose: bool = True, quick: bool = False) -> dict[str, Any]:
    t0 = time.perf_counter()
    f, v = open_loop_sweep(pressure)
    k = int(np.argmax(v))
    best_f = float(f[k])
    if verbose:
        print(f"open-loop sweep at {pressure} psi: best {best_f} Hz, {v[k] * 1e3:.1f} mm/s on the nominal snake")
    grid = None
    if quick:
        grid = {"kp": [0.5, 1.0], "kd": [0.0], "los_delta": [math.inf, 0.25], "filter_tau": [0.7]}
    best, table = tune_heading_controller(best_f, grid=grid, n_snakes=8 if quick else 48, verbose=verbose)
    return {
        "pressure_psi": pressure,
        "open_loop": {
            "frequency_hz": best_f,
            "nominal_speed_mm_s": float(v[k] * 1e3),
            "sweep": {"frequency_hz": f.tolist(), "speed_mm_s": (v * 1e3).tolist()},
        },
        "heading_controller": {"frequency": best_f, **best, "bias_max": 0.6},
        "tuning": {"seeds": [TUNING_SEEDS[0], TUNING_SEEDS[0] + (8 if quick else 48) - 1], "top": table[:10]},
        "wall_s": time.perf_counter() - t0,
    }


def make_baseline(name: str, obs_names: list[str], params: dict[str, Any] | None = None) -> Any:
    """``"open-loop"`` or ``"heading-controller"`` with the committed parameters."""
    params = params or load_baselines()
    if name == "open-loop":
        p = OpenLoopPolicy(params["open_loop"]["frequency_hz"])
        p.name = f"open-loop ({p.frequency:.3g} Hz)"
        return p
    if name == "heading-controller":
        hc = dict(params["heading_controller"])
        c = HeadingController(obs_names, **hc)
        c.name = "heading controller"
        return c
    raise ValueError(f"unknown baseline {name!r}")


#: Where ``python -m training.baselines`` writes unless told: beside the other runs,
#: never over the committed :data:`BASELINES_JSON`.
DEFAULT_OUT = Path("runs") / "baselines" / "baselines.json"


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    p = parser("training.baselines", __doc__)
    p.add_argument("--out", type=output_file, default=str(DEFAULT_OUT), help="the JSON file to write")
    p.add_argument("--pressure", type=float, default=3.75, help="supply pressure of the gaits, psi")
    p.add_argument("--quick", action="store_true", help="a tiny grid (for tests)")
    return p


@guarded("training.baselines")
def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    res = compute_baselines(args.pressure, quick=args.quick)
    write_output(args.out, json.dumps(res, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
