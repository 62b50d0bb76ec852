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
  trade against ``kappa_max`` and ``tau1``;
- ``stiffness`` and ``segment_stiffness`` (a ``compliant`` model only): the
  bending stiffness ``EI`` (``bending_stiffness``, docs/model.md section 8) and
  the per-segment ``segment_stiffness_scale``, relative like the gains. A
  compliant starting model fits ``stiffness`` by default; the per-segment
  scales only when asked for.

Each candidate parameter set is one model; a whole CMA-ES population (the ``cma``
package) is simulated in one ``softsnake.rollout_models`` call (parallel, GIL
released). The score is the sum of squares of the curvature residuals
(Algorithm 1 against the simulation, per frame and segment) and of the CoM path
residuals after the best rigid alignment of the two paths, each over its noise
scale; the extra experiments of ``softsnake.tools.experiments`` (step tests of
held segments, a pull test) add their residuals. A Gauss-Newton polish
(scipy's ``least_squares``, with a Jacobian of forward differences simulated in
one batch) follows. The parameter uncertainties are the sandwich covariance of
``uncertainty``, which accounts for residuals correlated in time (a model that
cannot quite follow the recording); ``FitResult.identifiability`` names the
directions the data leave open (the friction scale, ``tau1`` against ``tau2``).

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
from ..experiments import BendTest, PullTest, StepTest, bend_curvature, pull_force
from ..measure import Measurements, align_path, compare, measure_recording, measure_trajectory
from ..recording import Recording

#: Parameter groups and the model fields they set.
PARAM_GROUPS = (
    "friction",
    "tau",
    "saturation",
    "segment_gain",
    "segment_offset",
    "segment_phase",
    "stiffness",
    "segment_stiffness",
)
#: The groups only a ``compliant`` model has (its curvatures feel the load).
COMPLIANT_GROUPS = ("stiffness", "segment_stiffness")
#: Groups fitted by default (a compliant model adds ``stiffness``: ``default_groups``).
DEFAULT_GROUPS = tuple(g for g in PARAM_GROUPS if g not in COMPLIANT_GROUPS)
#: One sd along a direction above which the fit warns that it is weakly identified (relative units).
WEAK_THRESHOLD = 0.05
#: The pairs whose scale and ratio ``FitResult.weak_directions`` names: the motion
#: hardly depends on the friction scale (little inertia), only on the ratio; the
#: chamber lag and the curvature lag nearly commute.
PAIRS = {"friction": ("mu_t", "mu_n"), "tau": ("tau1", "tau2")}
#: The unit of a curvature offset in the relative units of ``FitResult.weak_directions``, 1/m
#: (5 % of it, 0.1 1/m, turns the circling snake's heading by about 4 degrees in 30 s).
OFFSET_UNIT = 2.0

# step of one unit of the normalised search coordinate: relative (log) for the
# positive constants, 1/m for the offsets
_LOG_SCALE = {
    "mu_t": 0.2,
    "mu_n": 0.2,
    "tau1": 0.2,
    "tau2": 0.2,
    "kappa_max": 0.1,
    "p_sat": 0.2,
    "bending_stiffness": 0.2,
}
_GAIN_SCALE = 0.1
_PHASE_SCALE = 0.2
_OFFSET_SCALE = 0.5
_STIFFNESS_SCALE = 0.2
#: the relative per-segment fields: (field, its constant, step of one unit)
_RELATIVE = {
    "segment_gain": ("segment_gain", "kappa_max", _GAIN_SCALE),
    "segment_phase": ("segment_tau1_scale", "tau1", _PHASE_SCALE),
    "segment_stiffness": ("segment_stiffness_scale", "bending_stiffness", _STIFFNESS_SCALE),
}
_CONSTANTS = {
    "friction": ("mu_t", "mu_n"),
    "tau": ("tau1", "tau2"),
    "saturation": ("kappa_max", "p_sat"),
    "stiffness": ("bending_stiffness",),
}


def applicable_groups(model: SnakeModel) -> tuple[str, ...]:
    """The groups a model can fit: the stiffness ones only for a compliant model."""
    return PARAM_GROUPS if model.actuator == "compliant" else DEFAULT_GROUPS


def default_groups(model: SnakeModel) -> tuple[str, ...]:
    """The groups fitted by default: ``DEFAULT_GROUPS``, and ``stiffness`` for a compliant model."""
    return DEFAULT_GROUPS + (("stiffness",) if model.actuator == "compliant" else ())


class Parametrisation:
    """Maps a normalised vector x (0 = the starting model) to model fields."""

    def __init__(self, base: SnakeModel, groups: Sequence[str] | None = None):
        groups = default_groups(base) if groups is None else groups
        allowed = applicable_groups(base)
        bad = [g for g in groups if g not in allowed]
        if bad or not groups:
            extra = "" if base.actuator == "compliant" else f" ({', '.join(COMPLIANT_GROUPS)}: a compliant model only)"
            raise ValueError(
                f"invalid value for `params`: {bad or groups} "
                f"(allowed: a non-empty list of {', '.join(allowed)}){extra}"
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
            "segment_stiffness_scale": np.array(d["segment_stiffness_scale"] or [1.0] * n_seg),
        }
        self.names: list[str] = []
        self.slices: dict[str, slice] = {}
        for g in self.groups:
            start = len(self.names)
            if g in _CONSTANTS:
                self.names += list(_CONSTANTS[g])
            else:
                field_name = _RELATIVE[g][0] if g in _RELATIVE else g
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
            if g in _CONSTANTS:
                for name, xi in zip(self.names[sl], xs):
                    out[name] = float(self.d0[name] * math.exp(_LOG_SCALE[name] * xi))
            elif g == "segment_offset":
                out[g] = list(self.seg0[g] + _OFFSET_SCALE * xs)
            else:
                key, _, sc = _RELATIVE[g]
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

    def truth_values(self, truth: SnakeModel) -> dict[str, float]:
        """A true model's values in these coordinates: its gains and phase scales
        relative, at the starting model's geometric mean, their own geometric
        mean folded into ``kappa_max``, ``tau1`` and ``bending_stiffness`` (the
        same snake: the curvature is ``g_j kappa_max tanh(...)``, the chamber
        lag ``tau1 s_j``, the stiffness ``EI s_j``)."""
        d = truth.to_dict()
        n_seg = truth.n_links - 1
        fields: dict[str, object] = {}
        relative = [v for g, v in _RELATIVE.items() if g != "segment_stiffness" or truth.actuator == "compliant"]
        for key, const, _ in relative:
            v = np.array(d[key] or [1.0] * n_seg)
            ratio = float(np.exp(np.mean(np.log(v)) - np.mean(np.log(self.seg0[key]))))
            fields[key] = list(v / ratio)
            fields[const] = d[const] * ratio
        return Parametrisation(truth.replace(**fields), self.groups).values_by_name()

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


#: Residual groups, in their order in a residual vector.
GROUPS = ("kappa", "com", "step", "pull", "bend")
#: The groups each stage part fits against: the actuator does not depend on the
#: friction, the friction hardly on the actuator constants beyond the curvatures.
PARTS = {"actuator": ("kappa", "step", "bend"), "friction": ("com", "pull"), "all": GROUPS}


@dataclass
class Problem:
    """The residuals of candidate models against one recording (and the extra
    experiments: step tests, a pull test)."""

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
    steps: Sequence[StepTest] = ()
    pull: PullTest | None = None
    sigma_step: float = 1.0
    bends: Sequence[BendTest] = ()
    sigma_bend: float = 0.5

    def __post_init__(self) -> None:
        self.duration = float(self.rec.t[-1])
        self.record_dt = float(np.median(np.diff(self.rec.t)))
        n_links = self.par.base.n_links
        self.step_schedules = [s.schedule(n_links) for s in self.steps]
        self.pull_rows = (
            [(d, f, self.pull.spread(d)) for d, fs in self.pull.forces.items() for f in fs] if self.pull else []
        )
        sizes = {
            "kappa": self.rec.kappa.size,
            "com": 2 * len(self.rec.t),
            "step": sum(len(s.t) for s in self.steps),
            "pull": len(self.pull_rows),
            "bend": sum(len(b.moment) for b in self.bends),
        }
        for b in self.bends:
            b.check(n_links)
        self.slices: dict[str, slice] = {}
        start = 0
        for g in GROUPS:
            self.slices[g] = slice(start, start + sizes[g])
            start += sizes[g]
        self.size = start

    def rollouts(self, models: Sequence[SnakeModel], schedule: ValveSchedule, duration: float, record_dt: float):
        t0 = time.perf_counter()
        kw = dict(dt=self.dt, record_dt=record_dt, errors="none")
        if self.one_at_a_time:  # the same simulations without the batch (for the benchmark)
            out = [rollout_models([m], schedule, duration, num_threads=1, **kw)[0] for m in models]
        else:
            out = rollout_models(models, schedule, duration, num_threads=self.num_threads, **kw)
        self.sim_seconds += time.perf_counter() - t0
        self.evaluations += len(models)
        self.batches += 1
        if self.bar is not None:
            self.bar.update(len(models))
        return out

    def simulate(self, models: Sequence[SnakeModel]) -> list[Trajectory | None]:
        """The models on the recording's schedule."""
        return self.rollouts(models, self.schedule, self.duration, self.record_dt)

    def _sample(self, traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        t = self.rec.t
        kappa = np.stack([np.interp(t, traj.t, traj.kappa[:, j]) for j in range(traj.kappa.shape[1])], axis=1)
        com = np.stack([np.interp(t, traj.t, traj.com[:, c]) for c in range(2)], axis=1)
        return kappa, com

    def residual_of(
        self, traj: Trajectory | None, step_trajs: Sequence[Trajectory | None] = (), model: SnakeModel | None = None
    ) -> np.ndarray | None:
        if traj is None or any(s is None for s in step_trajs):
            return None
        kappa, com = self._sample(traj)
        _, _, aligned = align_path(self.rec.com, com)
        parts = [(kappa - self.rec.kappa).ravel() / self.sigma_kappa, (aligned - self.rec.com).ravel() / self.sigma_com]
        for test, st in zip(self.steps, step_trajs):
            parts.append((np.interp(test.t, st.t, st.kappa[:, test.segment - 1]) - test.kappa) / self.sigma_step)
        if self.pull_rows:
            assert model is not None and self.pull is not None
            pred = {d: pull_force(model, d, self.pull.weight) for d in self.pull.forces}
            parts.append(np.array([(pred[d] - f) / s for d, f, s in self.pull_rows]))
        for b in self.bends:
            assert model is not None
            parts.append((bend_curvature(model, b.segment, b.moment) - b.kappa) / self.sigma_bend)
        return np.concatenate(parts)

    def residuals(self, xs: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        """Residual vectors of a batch of points (None: invalid or failed)."""
        models: list[SnakeModel | None] = []
        for x in xs:
            try:
                models.append(self.par.model(x))
            except ValueError:
                models.append(None)
        valid = [m for m in models if m is not None]
        if not valid:
            return [None] * len(models)
        trajs = self.simulate(valid)
        step_trajs = [
            self.rollouts(valid, sched, test.duration, float(np.median(np.diff(test.t))))
            for test, sched in zip(self.steps, self.step_schedules)
        ]
        out: list[np.ndarray | None] = []
        k = 0
        for m in models:
            if m is None:
                out.append(None)
                continue
            out.append(self.residual_of(trajs[k], [s[k] for s in step_trajs], m))
            k += 1
        return out

    def part(self, r: np.ndarray, part: str) -> np.ndarray:
        """The residuals of a stage part ("actuator", "friction", "all")."""
        if part == "all":
            return r
        return np.concatenate([r[self.slices[g]] for g in PARTS[part]])

    def part_size(self, part: str) -> int:
        return sum(self.slices[g].stop - self.slices[g].start for g in PARTS[part])

    def streams(self) -> np.ndarray:
        """For each residual, the (stream, frame) it belongs to as one integer
        label: residuals of one frame of one time series share a label (the
        recording's curvatures and CoM of a frame; a step test's sample); each
        pull and bend measurement is its own."""
        n_seg = self.rec.kappa.shape[1]
        n_frames = len(self.rec.t)
        labels = [np.arange(n_frames).repeat(n_seg), np.arange(n_frames).repeat(2)]
        base = n_frames
        for test in self.steps:
            labels.append(base + np.arange(len(test.t)))
            base += len(test.t)
        n_single = len(self.pull_rows) + self.slices["bend"].stop - self.slices["bend"].start
        labels.append(base + np.arange(n_single))
        return np.concatenate(labels)

    def series(self) -> list[np.ndarray]:
        """The labels of each time series, in time order: the recording's frames,
        each step test's samples; each pull and bend measurement a series of one."""
        n_frames = len(self.rec.t)
        out = [np.arange(n_frames)]
        base = n_frames
        for test in self.steps:
            out.append(base + np.arange(len(test.t)))
            base += len(test.t)
        n_single = len(self.pull_rows) + self.slices["bend"].stop - self.slices["bend"].start
        out += [np.array([base + i]) for i in range(n_single)]
        return out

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
    #: the sd of the plain (J^T W J)^-1, which holds only for residuals independent in time
    sd_white: dict[str, float] = field(default_factory=dict)
    #: the covariance of the values (``names`` order), correlated residuals accounted for
    covariance: np.ndarray | None = None
    #: the lag window (samples) of each time series' correlation (``uncertainty``)
    lags: list[float] = field(default_factory=list)
    #: the extra experiments fitted (their files)
    experiments: list[str] = field(default_factory=list)
    #: the change of each value a further Gauss-Newton step would make: far beyond
    #: its sd, the fit stopped short of its optimum (``identifiability`` warns)
    pending_step: dict[str, float] = field(default_factory=dict)

    @property
    def correlation(self) -> np.ndarray:
        """The correlation matrix of the fitted values (``names`` order)."""
        c = np.asarray(self.covariance)
        d = np.sqrt(np.clip(np.diag(c), 1e-300, None))
        return c / np.outer(d, d)

    def _relative_cov(self) -> np.ndarray:
        scale = np.array([OFFSET_UNIT if "offset" in n else abs(self.values[n]) for n in self.names])
        c = np.asarray(self.covariance) / np.outer(scale, scale)
        return 0.5 * (c + c.T)

    def pairs(self) -> dict[str, tuple[float, float]]:
        """The named pairs of ``PAIRS`` that were fitted: the relative sd of moving
        both together (the scale: half the sum of their logarithms) and of moving
        them against each other (half the difference)."""
        if self.covariance is None:
            return {}
        c = self._relative_cov()
        out = {}
        for key, (a, b) in PAIRS.items():
            if a in self.names and b in self.names:
                i, k = self.names.index(a), self.names.index(b)
                together = np.zeros(len(self.names))
                together[[i, k]] = 0.5
                against = together.copy()
                against[k] = -0.5
                out[key] = (math.sqrt(max(together @ c @ together, 0.0)), math.sqrt(max(against @ c @ against, 0.0)))
        return out

    def weak_directions(self, threshold: float = WEAK_THRESHOLD) -> list[tuple[float, str, dict[str, float]]]:
        """The directions of the parameters along which one sd exceeds
        ``threshold`` (relative: 0.05 is 5 % of each value; the offsets, which may
        be 0, count in units of ``OFFSET_UNIT``), worst first: (sd along it, a
        plain description, the direction by name). The named pairs come first:
        the friction scale (mu_t and mu_n together) against their ratio, tau1
        against tau2 against their sum; then the eigenvectors of the covariance
        that are not mostly one of those."""
        if self.covariance is None:
            return []
        out = []
        words = {
            "friction": (
                "the friction scale (mu_t and mu_n together",
                "the friction ratio mu_n / mu_t (one against the other",
                "their ratio",
                "the scale",
            ),
            "tau": (
                "the time scale (tau1 and tau2 together",
                "tau1 against tau2 (one up, the other down",
                "the two apart",
                "their sum",
            ),
        }
        for key, (sd_together, sd_against) in self.pairs().items():
            a, b = PAIRS[key]
            for sd, other, (desc, rest) in (
                (sd_together, sd_against, (words[key][0], words[key][2])),
                (sd_against, sd_together, (words[key][1], words[key][3])),
            ):
                if sd > threshold:
                    sign = 1.0 if desc == words[key][0] else -1.0
                    out.append((sd, f"{desc}; {rest} is determined to {100 * other:.0f} %)", {a: 1.0, b: sign}))
        paired = {n for pair in PAIRS.values() for n in pair}
        vals, vecs = np.linalg.eigh(self._relative_cov())
        for k in np.argsort(vals)[::-1]:
            sd = math.sqrt(max(vals[k], 0.0))
            if sd <= threshold:
                break
            v = vecs[:, k] / vecs[np.argmax(np.abs(vecs[:, k])), k]
            share = sum(v[i] ** 2 for i, n in enumerate(self.names) if n in paired) / float(v @ v)
            if share > 0.5 and out:
                continue  # mostly a named pair, already reported
            out.append((sd, _describe(v, self.names), dict(zip(self.names, map(float, v)))))
        return sorted(out, key=lambda w: -w[0])

    def identifiability(self, threshold: float = WEAK_THRESHOLD) -> str:
        """What the data cannot determine: the weakly identified directions and
        the strongly correlated pairs, in plain words."""
        lines = []
        far = sorted(
            ((abs(d) / self.sd[n], n, d) for n, d in self.pending_step.items() if self.sd.get(n, 0) > 0),
            reverse=True,
        )
        if far and far[0][0] > 1.0:
            moves = ", ".join(f"{n} by {d:+.3g} ({z:.1f} sd)" for z, n, d in far[:3] if z > 1)
            lines.append(f"warning: the fit stopped short of its optimum: a Gauss-Newton step more would move {moves}")
        for sd, desc, _ in self.weak_directions(threshold):
            lines.append(f"warning: weakly identified (1 sd = {100 * sd:.0f} %): {desc}")
        if self.covariance is not None:
            c = self.correlation
            pairs = [
                (abs(c[a, b]), a, b) for a in range(len(self.names)) for b in range(a) if abs(c[a, b]) >= 0.9
            ]
            for _, a, b in sorted(pairs, reverse=True):
                lines.append(f"correlated: {self.names[a]} and {self.names[b]}: {c[a, b]:+.3f}")
        if not lines:
            lines.append(f"every direction determined to within {100 * threshold:.0f} % (1 sd)")
        stiffness = self.stiffness_identifiability()
        if stiffness is not None:
            sd, corr = stiffness
            with_ = ", ".join(f"{n} {c:+.2f}" for n, c in corr.items())
            head = f"stiffness: 1 sd = {100 * sd:.1f} % of bending_stiffness"
            lines.append(head + (f"; correlation with {with_}" if corr else ""))
        return "\n".join(lines)

    def stiffness_identifiability(self) -> tuple[float, dict[str, float]] | None:
        """The relative sd of the fitted ``bending_stiffness`` and its correlations
        with the parameters it can trade against under load (the friction, the
        curvature lag ``tau2``, the gain ``kappa_max``); None if it was not fitted."""
        if "bending_stiffness" not in self.names or self.covariance is None:
            return None
        i = self.names.index("bending_stiffness")
        c = self.correlation
        corr = {n: float(c[i, self.names.index(n)]) for n in ("mu_t", "mu_n", "tau2", "kappa_max") if n in self.names}
        return self.sd["bending_stiffness"] / abs(self.values["bending_stiffness"]), corr

    def table(self, truth: SnakeModel | None = None) -> str:
        """A text table of the fitted values (and their errors against ``truth``)."""
        tv = Parametrisation(self.model, applicable_groups(self.model)).truth_values(truth) if truth is not None else {}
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


def _describe(v: np.ndarray, names: Sequence[str]) -> str:
    """A direction in plain words: the two largest components named as the pair
    they are (the friction scale, tau1 against tau2, ...), any other large one listed."""
    order = [int(i) for i in np.argsort(-np.abs(v))]
    top = order[:2]
    pair = {names[i]: v[i] for i in top} if len(top) == 2 else {}
    same = len(top) == 2 and v[top[0]] * v[top[1]] > 0
    if set(pair) == {"mu_t", "mu_n"} and abs(v[top[1]]) >= 0.3:
        desc = (
            "the friction scale (mu_t and mu_n together; their ratio is determined better)"
            if same
            else "the friction ratio mu_n / mu_t"
        )
    elif set(pair) == {"tau1", "tau2"} and abs(v[top[1]]) >= 0.3:
        desc = (
            "tau1 against tau2 (one up, the other down; their sum is determined better)"
            if not same
            else "the time scale (tau1 and tau2 together)"
        )
    else:
        desc, top = names[order[0]], order[:1]
    rest = [i for i in order if i not in top and abs(v[i]) >= 0.3]
    if rest:
        desc += " (with " + ", ".join(f"{names[i]} {v[i]:+.2f}" for i in rest) + ")"
    return desc


def _rms(r: np.ndarray) -> float:
    """The RMS of a residual group (1 if empty), at least 1e-3 (a group that fits perfectly keeps a weight)."""
    return max(float(np.sqrt(np.mean(r**2))), 1e-3) if r.size else 1.0


@dataclass
class Uncertainty:
    """The covariance of the normalised coordinates at the optimum."""

    #: the sandwich H^-1 S H^-1 with S the time-correlated scores' covariance (Bartlett window)
    cov: np.ndarray
    #: H^-1 = (J^T W J)^-1: residuals independent in time
    cov_white: np.ndarray
    #: the window (samples) of each series of more than one sample
    lags: list[float]


def _bartlett_bandwidth(g: np.ndarray) -> float:
    """Andrews' (1991) AR(1) plug-in bandwidth of the Bartlett kernel for the
    score series ``g`` (T, p), each column standardised."""
    num = den = 0.0
    for y in g.T:
        sy = float(np.std(y))
        if sy == 0.0:
            continue
        y = y / sy
        rho = float(np.clip(y[1:] @ y[:-1] / max(float(y[:-1] @ y[:-1]), 1e-300), -0.97, 0.97))
        s2 = float(np.mean((y[1:] - rho * y[:-1]) ** 2))
        num += 4 * rho**2 * s2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        den += s2**2 / (1 - rho) ** 4
    return 1.1447 * (num / den * len(g)) ** (1 / 3) if den > 0 else 0.0


def uncertainty(j: np.ndarray, r: np.ndarray, labels: np.ndarray, series: Sequence[np.ndarray]) -> Uncertainty:
    """The covariance of the least-squares estimate from the weighted Jacobian
    ``j`` and residuals ``r`` (each residual over its noise) when residuals of
    nearby samples are correlated (a model that cannot follow the recording, a
    solver step's bias, smooth tracking errors): the heteroskedasticity and
    autocorrelation consistent sandwich ``H^-1 S H^-1``, ``H = J^T J``, where
    ``S`` sums the scores ``J_t^T r_t`` of each sample t of a time series and
    their lagged products with Bartlett weights ``1 - l / b`` (Newey and West
    1987), the window b from the scores' own lag-1 correlation (Andrews 1991).
    ``labels`` gives each residual's sample, ``series`` the samples of each time
    series in time order. For residuals independent in time S = H on average and
    the sandwich is the plain ``H^-1``."""
    h = j.T @ j
    h_inv = np.linalg.pinv(h)
    g_all = np.zeros((int(labels.max()) + 1, j.shape[1]))
    np.add.at(g_all, labels, j * r[:, None])
    s = np.zeros_like(h)
    lags = []
    for idx in series:
        g = g_all[idx]
        s += g.T @ g
        if len(idx) < 2:
            continue
        b = _bartlett_bandwidth(g)
        lags.append(b)
        for lag in range(1, min(int(math.ceil(b)), len(g))):
            gamma = g[lag:].T @ g[:-lag]
            s += (1.0 - lag / b) * (gamma + gamma.T)
    return Uncertainty(h_inv @ s @ h_inv, h_inv, lags)


def _scores(res: list[np.ndarray | None]) -> list[float]:
    worst = max((float(r @ r) for r in res if r is not None), default=1.0)
    return [float(r @ r) if r is not None else 10.0 * worst + 1e12 for r in res]


class _Stage:
    """One stage of the fit: the parameters ``active`` (indices into x, the
    others held) against the residual part ``part`` (a key of ``PARTS``)."""

    def __init__(self, prob: Problem, x: np.ndarray, active: np.ndarray, part: str):
        self.prob, self.x, self.active, self.part = prob, np.array(x, dtype=float), active, part
        self.generations = 0

    def full(self, z: np.ndarray) -> np.ndarray:
        x = self.x.copy()
        x[self.active] = z
        return x

    def _cut(self, r: np.ndarray | None) -> np.ndarray | None:
        return None if r is None else self.prob.part(r, self.part)

    def residuals(self, zs: Sequence[np.ndarray]) -> list[np.ndarray | None]:
        return [self._cut(r) for r in self.prob.residuals([self.full(z) for z in zs])]

    def fun(self, z: np.ndarray) -> np.ndarray:
        r = self.residuals([z])[0]
        if r is None:
            # an invalid or failed candidate: a residual far worse than any real one, so the step is refused
            return np.full(self.prob.part_size(self.part), 1e6)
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
    params: Sequence[str] | None = None,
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
    steps: Sequence[StepTest] = (),
    pull: PullTest | None = None,
    bends: Sequence[BendTest] = (),
) -> FitResult:
    """Fits ``params`` of ``base`` to the recording ``rec`` of ``schedule``
    (None: ``default_groups(base)``, with the stiffness for a compliant model).

    The curvatures do not depend on the friction (a compliant model's only
    through the load, which the stiffness sets), so the fit goes in stages:
    (1) the actuator groups and the stiffness against the curvature residuals, (2) the friction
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
    ``steps`` (``StepTest``s) and ``pull`` (a ``PullTest``) are extra
    experiments: their residuals join the actuator's and the friction's stage
    and the refinement; so do those of ``bends`` (``BendTest``s, a compliant
    model's static bending), the actuator's.
    """
    require("cma", "tools", "softsnake.tools.fit")
    require("scipy", "tools", "softsnake.tools.fit")
    if bends and base.actuator != "compliant":
        raise ValueError(
            f"invalid value for `bends`: {len(bends)} bend test(s) for a {base.actuator} model "
            "(allowed: a compliant model, whose curvatures feel a moment)"
        )
    t_start = time.perf_counter()
    rec_m = measure_recording(rec, base, marker_offset)
    par = Parametrisation(base, params)
    prob = Problem(
        rec_m,
        schedule,
        par,
        dt=dt,
        num_threads=num_threads,
        one_at_a_time=one_at_a_time,
        steps=steps,
        pull=pull,
        bends=bends,
    )
    # the bar counts simulations (closed at the end; an error leaves it where it stopped)
    prob.bar = progress(desc="fit", unit="simulations", enabled=show_progress)
    x = par.start(rest_offsets(rec_m, schedule))
    history: list[tuple[int, float]] = []
    generations = 0
    fric = np.arange(par.dim)[par.slices["friction"]] if "friction" in par.slices else np.arange(0)
    act = np.setdiff1d(np.arange(par.dim), fric)
    for active, part in ((act, "actuator"), (fric, "friction")):
        if active.size == 0:
            continue
        stage = _Stage(prob, x, active, part)
        stage.cma(popsize, max_generations, sigma0, seed, history, verbose)
        generations += stage.generations
        stage.gauss_newton(polish, history, verbose)
        x = stage.x
    # weigh each measured group by its noise as the fit sees it (the pull test's
    # noise is its own scatter), then refine all together
    r = prob.residuals([x])[0]
    prob.sigma_kappa *= _rms(r[prob.slices["kappa"]])
    prob.sigma_com *= _rms(r[prob.slices["com"]])
    prob.sigma_step *= _rms(r[prob.slices["step"]])
    prob.sigma_bend *= _rms(r[prob.slices["bend"]])
    if refine_dt:
        prob.dt = refine_dt
    stage = _Stage(prob, x, np.arange(par.dim), "all")
    stage.gauss_newton(refine, history, verbose)
    x = stage.x
    r = stage.fun(x)
    # each group weighted by its noise at the optimum, then the covariance
    w = np.ones(len(r))
    for g in ("kappa", "com", "step", "bend"):
        w[prob.slices[g]] = 1.0 / _rms(r[prob.slices[g]])
    j = stage.jac(x, r) * w[:, None]
    unc = uncertainty(j, r * w, prob.streams(), prob.series())
    # to the physical values: D = d values / d x (no simulation)
    v0 = par.values(x)
    dmap = np.stack([(par.values(x + 1e-6 * e) - v0) / 1e-6 for e in np.eye(len(x))], axis=1)
    cov = dmap @ unc.cov @ dmap.T
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    sd_white = np.sqrt(np.clip(np.diag(dmap @ unc.cov_white @ dmap.T), 0.0, None))
    pending = dmap @ (-unc.cov_white @ (j.T @ (r * w)))
    model = par.model(x)
    wall = time.perf_counter() - t_start
    traj = prob.simulate([model])[0]
    prob.bar.close()
    resid = compare(base, rec_m, measure_trajectory(traj, rec_m.t))
    if steps:
        resid["step_rms"] = float(np.sqrt(np.mean((r[prob.slices["step"]] * prob.sigma_step) ** 2)))
    if bends:
        resid["bend_rms"] = float(np.sqrt(np.mean((r[prob.slices["bend"]] * prob.sigma_bend) ** 2)))
    if pull is not None:
        for d in pull.forces:
            resid[f"pull_{d}"] = pull_force(model, d, pull.weight) - pull.mean(d)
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
        sd_white=dict(zip(par.names, map(float, sd_white))),
        covariance=cov,
        lags=unc.lags,
        experiments=[s.source for s in steps] + ([pull.source] if pull is not None else []) + [b.source for b in bends],
        pending_step=dict(zip(par.names, map(float, pending))),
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
