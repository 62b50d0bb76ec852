"""The extra experiments a fit accepts besides the marker recording, the way the
paper measured its robot: each pins down a direction that a recording of the
gait alone hardly determines.

**Step test** (paper Fig. 5, Eq. 22): one segment held, its other valves
closed, one chamber's valve opened at a known time (and optionally closed again),
the segment's curvature recorded against time. It separates the two time
constants: the chamber lag ``tau1`` comes before the saturation ``tanh(dp /
p_sat)`` and the curvature lag ``tau2`` after it, so a step into saturation (and
the vent after it) tells them apart, which the near-sinusoidal gait does not. CSV::

    # softsnake step test
    # segment: 2          (1 = the segment behind the head link ... N-1)
    # chamber: right      (right or left: the chamber whose valve opens)
    # pressure: 2.0, 5.0  (supply pressure, psi: one, or one per opening)
    # open: 0.5, 4.5      (s: the valve opens; one time, or several for repeated steps)
    # close: 2.5, 6.5     (s: it closes again; as many, or one fewer: open to the end)
    t,kappa
    0.0,0.71
    0.0333,0.69
    ...

The clock starts with the segment at rest, every valve vented (t >= 0); the
opening and closing times alternate, the first opening first; sample times
increase strictly; ``kappa`` in 1/m (Algorithm 1 of the segment's marker pairs).

**Pull test** (the paper's Table 2: "a spring scale ... recording the force as the
robot began to move upon horizontal pulling", ten times in each direction, the
wheels fixed for the normal direction): the force that starts the snake sliding,
straight, along its axis or across it. With friction ``mu m g`` per link
(docs/model.md section 2) the force is ``mu_t W`` along and ``mu_n W`` across, W
the snake's weight, plus the tubing's drag if it stays attached. CSV::

    # softsnake pull test
    # weight: 1.2495      (N, the whole snake; optional, else N m g of the model)
    direction,force
    along,0.1212
    across,0.851
    ...

``direction`` is ``along`` or ``across``, ``force`` in N; each direction given
needs at least two rows (their scatter is the measurement's noise). A weight
alone does not fix the friction scale: friction and inertia are both
proportional to the mass, so the motion depends on it only through J / m.

**Bend test** (a ``compliant`` model's stiffness, docs/model.md section 8.2): one
segment clamped at its head-side link, every valve vented, a known moment applied
to the link at its other end (a weight on a lever arm, a torque gauge), the
segment's static curvature read. Its elastic moment balances the load,
``EI s_j (kappa - b_j) = M``: the slope of the curvature against the moment is
the segment's compliance ``1 / (EI s_j)``, the curvature at no moment its offset
``b_j``. The gait alone sees the stiffness only through the load the floor puts on
the segments, where it trades against the friction, the gain and ``tau2``. CSV::

    # softsnake bend test
    # segment: 2          (1 = the segment behind the head link ... N-1)
    moment,kappa
    0.0,0.52
    0.005,4.77
    0.01,9.03
    ...

``moment`` in N m (counter-clockwise on the free link, seen from above),
``kappa`` in 1/m; at least two different moments (their spread is what
separates the compliance from the offset).

``read_step_test``, ``read_pull_test`` and ``read_bend_test`` raise
``RecordingError`` naming the file and line; ``write_step_test``,
``write_pull_test`` and ``write_bend_test`` write the layouts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._core import SnakeModel, ValveSchedule
from .recording import RecordingError, _parse_float, _split, read_text

CHAMBERS = ("right", "left")
DIRECTIONS = ("along", "across")


def check_segment(source: str, segment: int, n_links: int) -> None:
    """Refuses a test's segment that a snake of ``n_links`` links does not have."""
    if not 1 <= segment <= n_links - 1:
        raise RecordingError(
            f"{source}: segment {segment} does not exist on a snake of {n_links} links (allowed: 1 to {n_links - 1})"
        )


@dataclass
class StepTest:
    """A step test: segment ``segment`` (1-based, head side first), the valve of
    ``chamber`` opened at the times ``t_open`` (and closed at ``t_close``, as
    many or one fewer) at ``pressure`` psi (one per opening); the curvature
    ``kappa`` (1/m) at the times ``t`` (s)."""

    segment: int
    chamber: str
    pressure: list[float]
    t_open: list[float]
    t_close: list[float]
    t: np.ndarray
    kappa: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.kappa = np.asarray(self.kappa, dtype=float)
        self.t_open = [float(x) for x in self.t_open]
        self.t_close = [float(x) for x in self.t_close]
        self.pressure = [float(x) for x in self.pressure]
        if len(self.pressure) == 1:
            self.pressure *= len(self.t_open)
        if len(self.pressure) != len(self.t_open):
            raise RecordingError(
                f"{self.source}: {len(self.pressure)} pressures for {len(self.t_open)} openings (give one, or one each)"
            )
        switches = [x for pair in zip(self.t_open, self.t_close + [math.inf]) for x in pair][
            : len(self.t_open) + len(self.t_close)
        ]
        ok = len(self.t_close) in (len(self.t_open), len(self.t_open) - 1) and self.t_open
        if not ok or any(b <= a for a, b in zip(switches, switches[1:])) or switches[0] < 0:
            raise RecordingError(
                f"{self.source}: open {self.t_open} s, close {self.t_close} s: the valve's opening and closing "
                "times must alternate, increasing from >= 0, the first opening first"
            )

    def schedule(self, n_links: int) -> ValveSchedule:
        """The test's valves as a schedule of the whole snake (the other valves closed)."""
        check_segment(self.source, self.segment, n_links)
        n_valves = 2 * (n_links - 1)
        open_row = [0.0] * n_valves
        open_row[2 * (self.segment - 1) + (1 if self.chamber == "right" else 0)] = 1.0
        times, rows, pressure = [], [], []
        for k, t_open in enumerate(self.t_open):
            times.append(t_open)
            rows.append(open_row)
            pressure.append(self.pressure[k])
            if k < len(self.t_close):
                times.append(self.t_close[k])
                rows.append([0.0] * n_valves)
                pressure.append(self.pressure[k])
        return ValveSchedule(times, rows, pressure=pressure)

    @property
    def duration(self) -> float:
        return float(self.t[-1])


@dataclass
class PullTest:
    """Pull forces (N) per direction (``along``, ``across``); ``weight`` (N) of the
    whole snake, or None (then the model's N m g)."""

    forces: dict[str, np.ndarray]
    weight: float | None = None
    source: str = ""

    def weight_of(self, model: SnakeModel) -> float:
        return self.weight if self.weight is not None else model.n_links * model.mass * model.gravity

    def mean(self, direction: str) -> float:
        return float(np.mean(self.forces[direction]))

    def spread(self, direction: str) -> float:
        """The sample standard deviation of one direction's forces, N."""
        return float(np.std(self.forces[direction], ddof=1))


def pull_force(model: SnakeModel, direction: str, weight: float | None = None) -> float:
    """The force (N) that starts ``model`` sliding straight ``along`` or ``across``
    its axis: the sum of every link's friction bound (docs/model.md section 2) on
    uniform ground, ``sum_i mu (W / N) k_i + tail_drag`` with ``mu`` = ``mu_t`` or
    ``mu_n`` and W the weight (default N m g)."""
    d = model.to_dict()
    n = model.n_links
    w_link = (weight if weight is not None else n * model.mass * model.gravity) / n
    k = np.asarray(d["link_friction_scale"] or [1.0] * n, dtype=float)
    mu = d["mu_t"] if direction == "along" else d["mu_n"]
    return float(mu * w_link * k.sum() + d["tail_drag"])


@dataclass
class BendTest:
    """A bend test of segment ``segment`` (1-based): the static curvatures
    ``kappa`` (1/m) under the moments ``moment`` (N m), valves vented."""

    segment: int
    moment: np.ndarray
    kappa: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        self.moment = np.asarray(self.moment, dtype=float)
        self.kappa = np.asarray(self.kappa, dtype=float)

    def check(self, n_links: int) -> None:
        """Refuses a segment the snake does not have."""
        check_segment(self.source, self.segment, n_links)


def bend_curvature(model: SnakeModel, segment: int, moment: np.ndarray) -> np.ndarray:
    """The static curvature (1/m) of ``model``'s segment ``segment`` (1-based),
    vented and clamped at one end, under ``moment`` (N m) on the other: its
    offset plus ``moment / (EI s_j)`` (docs/model.md section 8.2)."""
    d = model.to_dict()
    j = segment - 1
    scale = d["segment_stiffness_scale"][j] if d["segment_stiffness_scale"] else 1.0
    offset = d["segment_offset"][j] if d["segment_offset"] else 0.0
    return offset + np.asarray(moment, dtype=float) / (d["bending_stiffness"] * scale)


def _meta_and_rows(path: Path, first: str) -> tuple[dict[str, tuple[int, str]], list[str], list[tuple[int, list[str]]]]:
    """Comment keys (with their line), the header row (its first name ``first``) and the data rows."""
    meta: dict[str, tuple[int, str]] = {}
    header: list[str] | None = None
    rows: list[tuple[int, list[str]]] = []
    for no, raw in enumerate(read_text(path).splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            body = line[1:].strip()
            if ":" in body:
                k, v = body.split(":", 1)
                meta[k.strip().lower()] = (no, v.split("(")[0].strip())
            continue
        fields = [f.strip() for f in _split(raw)]
        if header is None:
            if not fields or fields[0].lower() != first:
                raise RecordingError(f"{path}:{no}: expected the header row starting with {first!r}")
            header = [f.lower() for f in fields]
            continue
        rows.append((no, fields))
    if header is None:
        raise RecordingError(f"{path}: no header row starting with {first!r}")
    if not rows:
        raise RecordingError(f"{path}: no data rows")
    return meta, header, rows


def _meta_number(path: Path, meta, key: str, lo: float, hi: float, unit: str, required: bool = True) -> float | None:
    if key not in meta:
        if required:
            raise RecordingError(f"{path}: the comment line '# {key}: ...' ({unit}) is missing")
        return None
    no, v = meta[key]
    x = _parse_float(v, f"{path}:{no}: {key}")
    if not (math.isfinite(x) and lo <= x <= hi):
        raise RecordingError(f"{path}:{no}: {key} = {v!r}; allowed: {lo} to {hi} {unit}")
    return x


def read_step_test(path: str | Path) -> StepTest:
    """Reads a step test CSV (see the module docstring)."""
    path = Path(path)
    meta, header, rows = _meta_and_rows(path, "t")
    if header != ["t", "kappa"]:
        raise RecordingError(f"{path}: the header is {','.join(header)}; expected t,kappa")
    seg = _meta_segment(path, meta)
    if "chamber" not in meta:
        raise RecordingError(f"{path}: the comment line '# chamber: right' (or left) is missing")
    chamber = meta["chamber"][1].lower()
    if chamber not in CHAMBERS:
        raise RecordingError(f"{path}:{meta['chamber'][0]}: chamber = {chamber!r}; allowed: {', '.join(CHAMBERS)}")
    pressure = _meta_times(path, meta, "pressure", "psi")
    t_open = _meta_times(path, meta, "open")
    t_close = _meta_times(path, meta, "close") if "close" in meta else []
    t, kappa = [], []
    for no, fields in rows:
        if len(fields) != 2:
            raise RecordingError(f"{path}:{no}: {len(fields)} columns, expected 2 (t,kappa)")
        tk, kk = (_parse_float(f, f"{path}:{no}") for f in fields)
        if not (math.isfinite(tk) and math.isfinite(kk)):
            raise RecordingError(f"{path}:{no}: t and kappa must be finite numbers, got {fields}")
        if tk < 0:
            raise RecordingError(f"{path}:{no}: t = {tk} s; the test's clock starts at 0 with the segment at rest")
        if t and tk <= t[-1]:
            raise RecordingError(f"{path}:{no}: t = {tk} s does not follow {t[-1]} s (times must increase)")
        t.append(tk)
        kappa.append(kk)
    if len(t) < 3:
        raise RecordingError(f"{path}: {len(t)} samples; a step test needs at least 3")
    if t_open[0] >= t[-1]:
        raise RecordingError(f"{path}:{meta['open'][0]}: the valve opens at {t_open[0]} s, after the last sample")
    try:
        return StepTest(int(seg), chamber, pressure, t_open, t_close, np.array(t), np.array(kappa), str(path))
    except RecordingError as e:
        raise RecordingError(f"{path}:{meta['open'][0]}: {str(e).split(': ', 1)[1]}") from None


def _meta_segment(path: Path, meta) -> int:
    seg = _meta_number(path, meta, "segment", 1, 63, "(an integer)")
    if seg != int(seg):
        raise RecordingError(f"{path}:{meta['segment'][0]}: segment = {meta['segment'][1]!r}; expected an integer")
    return int(seg)


def read_bend_test(path: str | Path) -> BendTest:
    """Reads a bend test CSV (see the module docstring)."""
    path = Path(path)
    meta, header, rows = _meta_and_rows(path, "moment")
    if header != ["moment", "kappa"]:
        raise RecordingError(f"{path}: the header is {','.join(header)}; expected moment,kappa")
    seg = _meta_segment(path, meta)
    moment, kappa = [], []
    for no, fields in rows:
        if len(fields) != 2:
            raise RecordingError(f"{path}:{no}: {len(fields)} columns, expected 2 (moment,kappa)")
        m, k = (_parse_float(f, f"{path}:{no}") for f in fields)
        if not (math.isfinite(m) and math.isfinite(k) and abs(m) <= 10.0 and abs(k) <= 1e3):
            raise RecordingError(
                f"{path}:{no}: moment and kappa must be finite, |moment| <= 10 N m and |kappa| <= 1000 1/m, "
                f"got {fields}"
            )
        moment.append(m)
        kappa.append(k)
    if len(set(moment)) < 2:
        raise RecordingError(
            f"{path}: every reading at one moment; a bend test needs at least 2 different moments "
            "(their spread separates the compliance from the offset)"
        )
    return BendTest(seg, np.array(moment), np.array(kappa), str(path))


def write_bend_test(path: str | Path, test: BendTest) -> None:
    """Writes a bend test in the layout of ``read_bend_test``."""
    lines = ["# softsnake bend test", f"# segment: {test.segment}", "moment,kappa"]
    lines += [f"{float(m)!r},{float(k)!r}" for m, k in zip(test.moment, test.kappa)]
    Path(path).write_text("\n".join(lines) + "\n")


def _meta_times(path: Path, meta, key: str, unit: str = "s") -> list[float]:
    """A comment's comma-separated list of numbers >= 0 (times in s, pressures in psi)."""
    if key not in meta:
        raise RecordingError(f"{path}: the comment line '# {key}: ...' ({unit}) is missing")
    no, v = meta[key]
    out = [_parse_float(x, f"{path}:{no}: {key}") for x in v.split(",")]
    if not all(math.isfinite(x) and x >= 0 for x in out):
        raise RecordingError(f"{path}:{no}: {key} = {v!r}; allowed: numbers >= 0 {unit}, separated by commas")
    return out


def write_step_test(path: str | Path, test: StepTest) -> None:
    """Writes a step test in the layout of ``read_step_test``."""
    lines = [
        "# softsnake step test",
        f"# segment: {test.segment}",
        f"# chamber: {test.chamber}",
        "# pressure: " + ", ".join(repr(x) for x in test.pressure),
        "# open: " + ", ".join(repr(x) for x in test.t_open),
    ]
    if test.t_close:
        lines.append("# close: " + ", ".join(repr(x) for x in test.t_close))
    lines.append("t,kappa")
    lines += [f"{float(t)!r},{float(k)!r}" for t, k in zip(test.t, test.kappa)]
    Path(path).write_text("\n".join(lines) + "\n")


def read_pull_test(path: str | Path) -> PullTest:
    """Reads a pull test CSV (see the module docstring)."""
    path = Path(path)
    meta, header, rows = _meta_and_rows(path, "direction")
    if header != ["direction", "force"]:
        raise RecordingError(f"{path}: the header is {','.join(header)}; expected direction,force")
    weight = _meta_number(path, meta, "weight", 1e-9, 1e6, "N", required=False)
    forces: dict[str, list[float]] = {}
    for no, fields in rows:
        if len(fields) != 2:
            raise RecordingError(f"{path}:{no}: {len(fields)} columns, expected 2 (direction,force)")
        d = fields[0].lower()
        if d not in DIRECTIONS:
            raise RecordingError(f"{path}:{no}: direction {fields[0]!r}; allowed: {', '.join(DIRECTIONS)}")
        f = _parse_float(fields[1], f"{path}:{no}")
        if not (math.isfinite(f) and f > 0):
            raise RecordingError(f"{path}:{no}: force {fields[1]!r}; allowed: a positive number of newtons")
        forces.setdefault(d, []).append(f)
    for d, fs in forces.items():
        if len(fs) < 2:
            raise RecordingError(
                f"{path}: one '{d}' measurement; each direction given needs at least 2 (their scatter is the noise)"
            )
        if np.std(fs) == 0:
            raise RecordingError(f"{path}: the '{d}' forces are all equal; their scatter (the noise) must be > 0")
    return PullTest({d: np.array(fs) for d, fs in forces.items()}, weight, str(path))


def write_pull_test(path: str | Path, test: PullTest) -> None:
    """Writes a pull test in the layout of ``read_pull_test``."""
    lines = ["# softsnake pull test"]
    if test.weight is not None:
        lines.append(f"# weight: {test.weight!r}")
    lines.append("direction,force")
    for d, fs in test.forces.items():
        lines += [f"{d},{float(f)!r}" for f in fs]
    Path(path).write_text("\n".join(lines) + "\n")
