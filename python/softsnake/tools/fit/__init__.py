"""System identification: fit a snake model to a recording of a known valve schedule.

The fitted parameters (groups, ``PARAM_GROUPS``):

- ``friction``: the friction factors ``mu_t``, ``mu_n`` (Eq. 5);
- ``tau``: the actuator time constants ``tau1`` (chamber filling), ``tau2``
  (curvature response) (Eq. 22);
- ``saturation``: the gain ``kappa_max`` and the saturation pressure ``p_sat``
  of ``kappa_ss = kappa_max tanh(dp / p_sat)``;
- ``segment_gain``, ``segment_offset`` and ``segment_phase``: the per-segment
  non-uniformities (paper, Fig. 10): curvature gain, curvature offset at zero
  pressure (what makes the snake circle) and the phase of each segment's
  response, which in this model is its own chamber filling time
  (``segment_tau1_scale``: a longer tube lags). Gains and phase scales are
  relative: their geometric mean is held at its starting value, so they do not
  trade against ``kappa_max`` and ``tau1``.

Each candidate parameter set is one model; a whole CMA-ES population (the ``cma``
package) is simulated in one ``softsnake.rollout_models`` call (parallel, GIL
released). The score is the sum of squares of the curvature residuals
(Algorithm 1 against the simulation, per frame and segment) and of the CoM path
residuals after the best rigid alignment of the two paths, each over its noise
scale. A Gauss-Newton polish (scipy's ``least_squares``, with a Jacobian of
forward differences simulated in one batch) follows; the parameter
uncertainties are the square roots of the diagonal of ``(J^T J)^-1`` with the
residuals scaled by their estimated noise (optimistic when the residuals are
correlated in time, i.e. when the model cannot follow the recording).

``python -m softsnake.tools.fit RECORDING.csv --valves SCHEDULE.csv --out calibrated.toml``
(``--help`` for the options) writes the calibrated model as TOML, loadable with
``SnakeModel.from_toml`` and as a scene's ``[model]`` (``calibrated_scene``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..._core import SnakeModel, Trajectory, ValveSchedule, rollout_models, scene_preset
from ...extras import require
from ...progress import progress
from ..measure import Measurements, align_path, compare, measure_recording, measure_trajectory
from ..recording import Recording

#: Parameter groups and the model fields they set.
PARAM_GROUPS = ("friction", "tau", "saturation", "segment_gain", "segment_offset", "segment_phase")
#: Groups fitted by default.
DEFAULT_GROUPS = PARAM_GROUPS

# step of one unit of the normalised search coordinate: relative (log) for the
# positive constants, 1/m for the offsets
_LOG_SCALE = {"mu_t": 0.2, "mu_n": 0.2, "tau1": 0.2, "tau2": 0.2, "kappa_max": 0.1, "p_sat": 0.2}
_GAIN_SCALE = 0.1
_PHASE_SCALE = 0.2
_OFFSET_SCALE = 0.5


class Parametrisation:
    """Maps a normalised vector x (0 = the starting model) to model fields."""

    def __init__(self, base: SnakeModel, groups: Sequence[str] = DEFAULT_GROUPS):
        bad = [g for g in groups if g not in PARAM_GROUPS]
        if bad or not groups:
            raise ValueError(
                f"invalid value for `params`: {bad or groups} (allowed: a non-empty list of {', '.join(PARAM_GROUPS)})"
            )
        self.base = base
        self.groups = tuple(g for g in PARAM_GROUPS if g in groups)
        d = base.to_dict()
        n_seg = base.n_links - 1
        self.d0 = d
        self.seg0 = {
            "segment_gain": np.array(d["segment_gain"] or [1.0] * n_seg),
            "segment_offset": np.array(d["segment_offset"] or [0.0] * n_seg),
            "segment_tau1_scale": np.array(d["segment_tau1_scale"] or [1.0] * n_seg),
        }
        self.names: list[str] = []
        self.slices: dict[str, slice] = {}
        for g in self.groups:
            start = len(self.names)
            if g == "friction":
                self.names += ["mu_t", "mu_n"]
            elif g == "tau":
                self.names += ["tau1", "tau2"]
            elif g == "saturation":
                self.names += ["kappa_max", "p_sat"]
            else:
                field_name = "segment_tau1_scale" if g == "segment_phase" else g
                self.names += [f"{field_name}[{j}]" for j in range(n_seg)]
            self.slices[g] = slice(start, len(self.names))

    @property
    def dim(self) -> int:
        return len(self.names)

    def fields(self, x: np.ndarray) -> dict[str, object]:
        """The model fields (``SnakeModel.replace`` keywords) of the point x."""
        out: dict[str, object] = {}
        for g, sl in self.slices.items():
            xs = np.asarray(x[sl], dtype=float)
            if g in ("friction", "tau", "saturation"):
                for name, xi in zip(self.names[sl], xs):
                    out[name] = float(self.d0[name] * math.exp(_LOG_SCALE[name] * xi))
            elif g == "segment_offset":
                out[g] = list(self.seg0[g] + _OFFSET_SCALE * xs)
            else:
                key, sc = ("segment_gain", _GAIN_SCALE) if g == "segment_gain" else ("segment_tau1_scale", _PHASE_SCALE)
                z = sc * xs
                out[key] = list(self.seg0[key] * np.exp(z - z.mean()))
        return out

    def values(self, x: np.ndarray) -> np.ndarray:
        """The fitted values, one per name."""
        f = self.fields(x)
        vals = []
        for name in self.names:
            if "[" in name:
                key, j = name[:-1].split("[")
                vals.append(f[key][int(j)])
            else:
                vals.append(f[name])
        return np.array(vals, dtype=float)

    def values_by_name(self, x: np.ndarray | None = None) -> dict[str, float]:
        """The values at x (default: the starting model) by name."""
        return dict(zip(self.names, map(float, self.values(np.zeros(self.dim) if x is None else x))))

    def model(self, x: np.ndarray) -> SnakeModel:
        return self.base.replace(**self.fields(x))

    def start(self, offsets: np.ndarray | None) -> np.ndarray:
        """The starting point: the base model, with measured offsets if given."""
        x0 = np.zeros(self.dim)
        if offsets is not None and "segment_offset" in self.slices:
            x0[self.slices["segment_offset"]] = (np.asarray(offsets) - self.seg0["segment_offset"]) / _OFFSET_SCALE
        return x0


def rest_offsets(rec_m: Measurements, schedule: ValveSchedule, settle: float = 1.0) -> np.ndarray | None:
    """Each segment's mean recorded curvature while every valve is closed (from
    ``settle`` s after venting): its zero-pressure offset. None if the schedule
    never rests that long."""
    times = np.append(schedule.times, np.inf)
    vented = [
        (times[k] + settle, times[k + 1])
        for k in range(len(schedule))
        if not schedule.valves[k].any() or schedule.pressure[k] == 0.0
    ]
    if schedule.times[0] > settle:
        vented.append((0.0, schedule.times[0]))
    mask = np.zeros(len(rec_m.t), bool)
    for a, b in vented:
        mask |= (rec_m.t >= a) & (rec_m.t < b)
    if mask.sum() < 3:
        return None
    return rec_m.kappa[mask].mean(axis=0)


@dataclass
class Problem:
    """The residuals of candidate models against one recording."""

    rec: Measurements
    schedule: ValveSchedule
    par: Parametrisation
    dt: float = 0.01
    sigma_kappa: float = 3.0
    sigma_com: float = 1e-3
    num_threads: int | None = None
    one_at_a_time: bool = False
    evaluations: int = 0
    batches: int = 0
    sim_seconds: float = 0.0
    #: a progress bar (``softsnake.progress.progress``) counting the simulations
    bar: Any = None

    def __post_init__(self) -> None:
        self.duration = float(self.rec.t[-1])
        self.record_dt = float(np.median(np.diff(self.rec.t)))

    def simulate(self, models: Sequence[SnakeModel]) -> list[Trajectory | None]:
        t0 = time.perf_counter()
        kw = dict(dt=self.dt, record_dt=self.record_dt, errors="none")
        if self.one_at_a_time:  # the same simulations without the batch (for the benchmark)
            out = [rollout_models([m], self.schedule, self.duration, num_threads=1, **kw)[0] for m in models]
        else:
            out = rollout_models(models, self.schedule, self.duration, num_threads=self.num_threads, **kw)
        self.sim_seconds += time.perf_counter() - t0
        self.evaluations += len(models)
        self.batches += 1
        if self.bar is not None:
            self.bar.update(len(models))
        return out

    def _sample(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        t = self.rec.t
        kappa = np.stack([np.interp(t, traj.t, traj.kappa[:, j]) for j in range(traj.kappa.shape[1])], axis=1)
        com = np.stack([np.interp(t, traj.t, traj.com[:, c]) for c in range(2)], axis=1)
        return kappa, com

    def residual_of(self, traj: Trajectory | None) -> np.ndarray | None:
        if traj is None:
            return None
        kappa, com = self._sample(traj)
        _, _, aligned = align_path(self.rec.com, com)
        rk = (kappa - self.rec.kappa).ravel() / self.sigma_kappa
        rc = (aligned - self.rec.com).ravel() / self.sigma_com
        return np.concatenate([rk, rc])

    def residuals(self, xs: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        """Residual vectors of a batch of points (None: invalid or failed)."""
        models: list[SnakeModel | None] = []
        for x in xs:
            try:
                models.append(self.par.model(x))
            except ValueError:
                models.append(None)
        valid = [m for m in models if m is not None]
        trajs = iter(self.simulate(valid)) if valid else iter(())
        return [self.residual_of(next(trajs)) if m is not None else None for m in models]

    @property
    def n_kappa(self) -> int:
        return self.rec.kappa.size


@dataclass
class FitResult:
    """A fitted model with its uncertainties and residuals."""

    model: SnakeModel
    names: list[str]
    values: dict[str, float]
    sd: dict[str, float]
    start: dict[str, float]
    residuals: dict[str, float]
    evaluations: int
    batches: int
    generations: int
    wall_seconds: float
    sim_seconds: float
    history: list[tuple[int, float]] = field(default_factory=list)

    def table(self, truth: SnakeModel | None = None) -> str:
        """A text table of the fitted values (and their errors against ``truth``)."""
        tv = Parametrisation(truth, PARAM_GROUPS).values_by_name() if truth is not None else {}
        lines = [
            f"{'parameter':24s} {'start':>10s} {'fitted':>10s} {'+- sd':>9s}" + ("  true      error" if tv else "")
        ]
        for n in self.names:
            line = f"{n:24s} {self.start[n]:10.4f} {self.values[n]:10.4f} {self.sd[n]:9.4f}"
            if n in tv:
                err = self.values[n] - tv[n]
                rel = f"{100 * err / tv[n]:+6.2f} %" if "offset" not in n else f"{err:+.3f} 1/m"
                line += f"  {tv[n]:8.4f}  {rel}"
            lines.append(line)
        return "\n".join(lines)

    def toml(self) -> str:
        """The calibrated model as TOML, its fit summary as comments."""
        head = ["# calibrated by softsnake.tools.fit: value +- sd"]
        head += [f"#   {n} = {self.values[n]:.6g} +- {self.sd[n]:.2g}" for n in self.names]
        head += [f"# residuals: {k} = {v:.6g}" for k, v in self.residuals.items()]
        return "\n".join(head) + "\n" + self.model.to_toml()


def _scores(res: list[np.ndarray | None]) -> list[float]:
    worst = max((float(r @ r) for r in res if r is not None), default=1.0)
    return [float(r @ r) if r is not None else 10.0 * worst + 1e12 for r in res]


class _Stage:
    """One stage of the fit: the parameters ``active`` (indices into x, the
    others held) against the residual part ``part`` ("kappa", "com" or "all")."""

    def __init__(self, prob: Problem, x: np.ndarray, active: np.ndarray, part: str):
        self.prob, self.x, self.active, self.part = prob, np.array(x, dtype=float), active, part
        self.generations = 0

    def full(self, z: np.ndarray) -> np.ndarray:
        x = self.x.copy()
        x[self.active] = z
        return x

    def _cut(self, r: np.ndarray | None) -> np.ndarray | None:
        if r is None or self.part == "all":
            return r
        nk = self.prob.n_kappa
        return r[:nk] if self.part == "kappa" else r[nk:]

    def residuals(self, zs: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        return [self._cut(r) for r in self.prob.residuals([self.full(z) for z in zs])]

    def fun(self, z: np.ndarray) -> np.ndarray:
        r = self.residuals([z])[0]
        if r is None:
            # an invalid or failed candidate: a residual far worse than any real one, so the step is refused
            nk = self.prob.n_kappa
            n = {"kappa": nk, "com": 2 * len(self.prob.rec.t), "all": nk + 2 * len(self.prob.rec.t)}[self.part]
            return np.full(n, 1e6)
        return r

    def jac(self, z: np.ndarray, r0: np.ndarray | None = None, h: float = 1e-3) -> np.ndarray:
        """Forward differences, all columns simulated in one batch."""
        pts = [z + h * e for e in np.eye(len(z))]
        if r0 is None:
            rs = self.residuals([z] + pts)
            r0, rs = rs[0], rs[1:]
        else:
            rs = self.residuals(pts)
        return np.stack([(r - r0) / h if r is not None else np.zeros_like(r0) for r in rs], axis=1)

    def cma(self, popsize: int, generations: int, sigma0: float, seed: int, history, verbose) -> None:
        cma = require("cma", "tools", "softsnake.tools.fit")

        z0 = self.x[self.active]
        if len(z0) == 1:  # CMA-ES needs two dimensions: a 1-D stage goes straight to Gauss-Newton
            return
        es = cma.CMAEvolutionStrategy(
            z0,
            sigma0,
            {
                "popsize": popsize,
                "seed": seed,
                "bounds": [-8.0, 8.0],
                "verbose": -9,
                "maxiter": generations,
                "tolfun": 1e-6,
                "tolx": 1e-4,
            },
        )
        best_z, best_f = z0, _scores(self.residuals([z0]))[0]
        while not es.stop():
            zs = es.ask()
            f = _scores(self.residuals(zs))
            es.tell(zs, f)
            k = int(np.argmin(f))
            if f[k] < best_f:
                best_z, best_f = np.array(zs[k]), f[k]
            history.append((self.prob.evaluations, best_f))
            if verbose:
                print(
                    f"  CMA-ES ({self.part}) generation {es.countiter:3d}: evaluations {self.prob.evaluations:5d}, "
                    f"best {best_f:.6g}"
                )
        self.generations = es.countiter
        self.x = self.full(best_z)

    def gauss_newton(self, iterations: int, history, verbose) -> None:
        from scipy.optimize import least_squares

        if iterations <= 0:
            return
        sol = least_squares(self.fun, self.x[self.active], jac=lambda z: self.jac(z), method="lm", max_nfev=iterations)
        self.x = self.full(sol.x)
        history.append((self.prob.evaluations, float(2 * sol.cost)))
        if verbose:
            print(
                f"  Gauss-Newton ({self.part}, dt = {self.prob.dt}): {sol.nfev} evaluations of the residuals, "
                f"cost {2 * sol.cost:.6g}"
            )


def fit_model(
    rec: Recording,
    schedule: ValveSchedule,
    base: SnakeModel,
    params: Sequence[str] = DEFAULT_GROUPS,
    *,
    marker_offset: float | None = None,
    dt: float = 0.01,
    popsize: int = 16,
    max_generations: int = 15,
    sigma0: float = 0.5,
    polish: int = 10,
    refine_dt: float | None = 0.002,
    refine: int = 3,
    seed: int = 1,
    num_threads: int | None = None,
    one_at_a_time: bool = False,
    verbose: bool = False,
    show_progress: bool = False,
) -> FitResult:
    """Fits ``params`` of ``base`` to the recording ``rec`` of ``schedule``.

    The curvatures do not depend on the friction, so the fit goes in stages:
    (1) the actuator groups against the curvature residuals, (2) the friction
    against the CoM path residuals, each by CMA-ES (``popsize`` candidates per
    batch, at most ``max_generations`` batches, initial step ``sigma0`` in
    normalised units, seeded with ``seed``) and then at most ``polish``
    Levenberg-Marquardt evaluations; (3) all together by at most ``refine``
    more at the finer step ``refine_dt`` (None or 0: stay at ``dt``), which
    removes the coarse step's bias (a few tenths of a millimetre of CoM path at
    5-10 ms, enough to pull the time constants by percents). ``dt`` is the
    simulation step of the candidates (implicit solver). The uncertainties and
    residuals are those at the finest step used. ``one_at_a_time`` simulates
    each candidate by itself, one after the other (what the batch saves).
    ``show_progress``: a progress bar of the simulations run, on stderr.
    """
    require("cma", "tools", "softsnake.tools.fit")
    require("scipy", "tools", "softsnake.tools.fit")
    t_start = time.perf_counter()
    rec_m = measure_recording(rec, base, marker_offset)
    par = Parametrisation(base, params)
    prob = Problem(rec_m, schedule, par, dt=dt, num_threads=num_threads, one_at_a_time=one_at_a_time)
    # the bar counts simulations (closed at the end; an error leaves it where it stopped)
    prob.bar = progress(desc="fit", unit="simulations", enabled=show_progress)
    x = par.start(rest_offsets(rec_m, schedule))
    history: list[tuple[int, float]] = []
    generations = 0
    fric = np.arange(par.dim)[par.slices["friction"]] if "friction" in par.slices else np.arange(0)
    act = np.setdiff1d(np.arange(par.dim), fric)
    for active, part in ((act, "kappa"), (fric, "com")):
        if active.size == 0:
            continue
        stage = _Stage(prob, x, active, part)
        stage.cma(popsize, max_generations, sigma0, seed, history, verbose)
        generations += stage.generations
        stage.gauss_newton(polish, history, verbose)
        x = stage.x
    # weigh each residual group by its noise as the fit sees it, then refine all together
    r = prob.residuals([x])[0]
    nk = prob.n_kappa
    prob.sigma_kappa *= max(float(np.sqrt(np.mean(r[:nk] ** 2))), 1e-3)
    prob.sigma_com *= max(float(np.sqrt(np.mean(r[nk:] ** 2))), 1e-3)
    if refine_dt:
        prob.dt = refine_dt
    stage = _Stage(prob, x, np.arange(par.dim), "all")
    stage.gauss_newton(refine, history, verbose)
    x = stage.x
    r = stage.fun(x)
    # the noise of each group at the optimum, then the covariance (J^T W J)^-1
    sk = float(np.sqrt(np.mean(r[:nk] ** 2)))
    sc = float(np.sqrt(np.mean(r[nk:] ** 2)))
    w = np.concatenate([np.full(nk, 1.0 / max(sk, 1e-12)), np.full(len(r) - nk, 1.0 / max(sc, 1e-12))])
    j = stage.jac(x, r) * w[:, None]
    cov_x = np.linalg.pinv(j.T @ j)
    # to the physical values: D = d values / d x (no simulation)
    v0 = par.values(x)
    dmap = np.stack([(par.values(x + 1e-6 * e) - v0) / 1e-6 for e in np.eye(len(x))], axis=1)
    sd = np.sqrt(np.clip(np.diag(dmap @ cov_x @ dmap.T), 0.0, None))
    model = par.model(x)
    wall = time.perf_counter() - t_start
    traj = prob.simulate([model])[0]
    prob.bar.close()
    resid = compare(base, rec_m, measure_trajectory(traj, rec_m.t))
    return FitResult(
        model=model,
        names=list(par.names),
        values=dict(zip(par.names, map(float, v0))),
        sd=dict(zip(par.names, map(float, sd))),
        start=dict(zip(par.names, map(float, par.values(par.start(None))))),
        residuals=resid,
        evaluations=prob.evaluations,
        batches=prob.batches,
        generations=generations,
        wall_seconds=wall,
        sim_seconds=prob.sim_seconds,
        history=history,
    )


def calibrated_scene(model: SnakeModel | str, preset: str = "straight") -> str:
    """A scene TOML (for ``gymnasium.make(..., scene=...)``) of the scene preset
    ``preset`` with the calibrated model (a ``SnakeModel`` or its TOML) as its
    ``[model]``; the scene's randomisation stays as the preset has it (pass
    ``randomize=False`` for the calibrated snake itself)."""
    m = SnakeModel.from_toml(model) if isinstance(model, str) else model
    lines = [
        ln for ln in scene_preset(preset).splitlines() if not ln.strip().startswith("preset")
    ]
    # the [model] table must come after the top-level keys: append it with its sub-tables
    model_toml = m.to_toml()
    sub = []
    for ln in model_toml.splitlines():
        if ln.startswith("[") and ln.strip() != "":
            sub.append("[model." + ln.strip()[1:])
        else:
            sub.append(ln)
    return "\n".join(lines) + "\n\n[model]\n" + "\n".join(sub) + "\n"
