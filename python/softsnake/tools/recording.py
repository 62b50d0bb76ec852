"""Tracked marker recordings and valve schedules: reading, writing, checking.

A recording holds the positions of two markers on each rigid link of the snake
(2 N markers, the paper's 10 for N = 5), one row per video frame. The markers of
link i sit on its centre line, symmetric about its centre: the head-side marker
``a`` and the tail-side marker ``b`` (the paper's "two markers at each end of the
segments"). Link 1 is the head.

Native CSV layout (``write_recording`` writes it)::

    # softsnake recording
    # units: m                      (m, cm, mm or px; px needs a scale)
    # scale: 0.00025                (metres per pixel; only with units px)
    t,x1a,y1a,x1b,y1b,x2a,y2a,x2b,y2b,...,xNa,yNa,xNb,yNb
    0.0,0.1123,0.0031,0.0963,0.0030,...

- The file is UTF-8 text (ASCII is); anything else is an error naming the line.
- ``#`` lines are comments; ``# key: value`` comments set ``units`` and ``scale``
  (keyword arguments override them). The header row starts with ``t``.
- One row per frame: the time (s, on the valve schedule's clock) then x, y of
  the 2 N markers in the order above: 1 + 4 N columns. A wrong column count is
  an error naming the line.
- Times must increase strictly: frames out of order or repeated are an error
  naming the line (the reader never reorders). Dropped frames are simply absent
  (each frame keeps its own time, so nothing shifts). Times are finite.
- Every marker coordinate is finite and within +-``MAX_COORDINATE`` (1 km), in
  metres once the units are applied; anything else is an error naming the line
  and the column.
- A missing sample is an empty field or ``nan``. ``missing="error"`` (default)
  raises naming the frame and marker; ``"drop"`` drops such frames (a documented
  gap, as for a dropped frame); ``"interpolate"`` fills gaps of at most
  ``max_gap`` consecutive frames linearly in time per coordinate and drops the
  frames of longer gaps and at the ends.
- Pixel coordinates (``units="px"``) are multiplied by ``scale`` and their y axis
  is flipped (image y points down; ``flip_y=False`` keeps it).

Tracker (the open-source video analysis tool the paper used) exports a table of
several point masses as a tab- or comma-separated text file whose first line is
``#multi:``, the second the track names and the third the column names
(``t x y x y ...``). ``read_recording`` reads it as it is (track-name lines
before the ``t`` header are skipped): export all 2 N marker tracks in one table,
ordered head to tail, each link's head-side marker first. (A single track's
export holds one marker, not a recording.)

Valve schedule CSV (``write_schedule``/``read_schedule``)::

    t,pressure,v0,v1,...,v{2N-3}
    0.0,0.0,0,0,0,0,0,0,0,0
    2.0,3.75,0,1,1,0,0,1,1,0

Row k holds from ``t`` until the next row's time; ``v{2j}`` is segment j's left
valve, ``v{2j+1}`` its right valve (0 closed, 1 open), ``pressure`` in psi.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._core import ValveSchedule

UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "px": None}
MISSING = ("error", "drop", "interpolate")
#: The largest magnitude of a marker coordinate, m. A camera sees metres of
#: floor; far beyond, a position is not a measurement (and the pose fit, which
#: differences positions by 1e-7 m, loses its precision).
MAX_COORDINATE = 1e3


class RecordingError(ValueError):
    """A recording or schedule file that cannot be read as documented (the message names the line)."""


@dataclass
class Recording:
    """Marker positions of one recording, in metres.

    ``t`` (T,) frame times, s; ``markers`` (T, 2 N, 2): per frame the head-side
    then tail-side marker of link 1 (head) to link N. ``dropped`` counts the
    frames dropped by the missing-sample policy; ``filled`` the samples filled
    by interpolation.
    """

    t: np.ndarray
    markers: np.ndarray
    source: str = ""
    dropped: int = 0
    filled: int = 0
    meta: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t = np.asarray(self.t, dtype=float)
        self.markers = np.asarray(self.markers, dtype=float)
        if self.markers.ndim != 3 or self.markers.shape[2] != 2 or self.markers.shape[1] % 2:
            raise RecordingError(f"markers must have shape (T, 2 N, 2), got {self.markers.shape}")
        if self.markers.shape[1] < 4:
            raise RecordingError(f"a recording needs N >= 2 links (4 markers), got {self.markers.shape[1]}")
        if self.t.shape != (self.markers.shape[0],):
            raise RecordingError(f"t must have shape ({self.markers.shape[0]},), got {self.t.shape}")
        if len(self.t) < 2:
            raise RecordingError("a recording needs at least 2 frames")
        bad_value = _bad_value(self.t, self.markers, missing_ok=False)
        if bad_value is not None:
            f, c, v = bad_value
            raise RecordingError(_value_message(f"frame {f}", c, v, self.n_links))
        bad = np.flatnonzero(np.diff(self.t) <= 0)
        if bad.size:
            raise RecordingError(
                f"frame times must increase strictly: frame {bad[0] + 1} ({self.t[bad[0] + 1]} s) "
                f"follows {self.t[bad[0]]} s"
            )

    @property
    def n_links(self) -> int:
        return self.markers.shape[1] // 2

    @property
    def missing_frames(self) -> int:
        """Frames missing from the camera's regular sequence, judged from the gaps in the times."""
        gaps = np.diff(self.t) / self.frame_dt
        return int(np.sum(np.maximum(np.rint(gaps) - 1, 0)))

    @property
    def frame_dt(self) -> float:
        """The camera's frame interval, s (the median gap between frames)."""
        return float(np.median(np.diff(self.t)))


def _bad_value(t: np.ndarray, xy: np.ndarray, missing_ok: bool) -> tuple[int, int, float] | None:
    """The first value a recording may not hold, as (frame, column, value): column
    0 a time that is not finite, column 1 + k the k-th coordinate of the frame
    (x1a, y1a, x1b, ...) not finite or beyond ``MAX_COORDINATE``; a NaN (a missing
    sample) counts only if not ``missing_ok``. None: all good."""
    flat = xy.reshape(len(t), -1)
    wrong = ~(np.abs(flat) <= MAX_COORDINATE)  # NaN too
    if missing_ok:
        wrong &= ~np.isnan(flat)
    wrong = np.concatenate([~np.isfinite(t)[:, None], wrong], axis=1)
    if not wrong.any():
        return None
    f, c = (int(i) for i in np.argwhere(wrong)[0])
    return f, c, float(t[f] if c == 0 else flat[f, c - 1])


def _value_message(where: str, column: int, value: float, n_links: int, units: str = "m") -> str:
    """The error of :func:`_bad_value`'s finding, at ``where`` (a file's line or a frame)."""
    name = _header_names(n_links)[column]
    if column == 0:
        return f"{where}: the time t = {value} is not finite (allowed: a finite time, s)"
    read_as = "" if units == "m" else f"; read from {units}"
    what = "is missing" if math.isnan(value) else f"= {value:g} m is out of range"
    return (
        f"{where}: column {column + 1} ({name}) {what} (allowed: a finite position, |{name}| <= "
        f"{MAX_COORDINATE:g} m{read_as}; check the units)"
    )


def read_text(path: str | Path) -> str:
    """The UTF-8 text of the file ``path``; anything else raises ``RecordingError``
    naming the file, the line and the offending byte."""
    path = Path(path)
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise RecordingError(
            f"{path}:{line}: not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start}): "
            "a text file is expected (save it as UTF-8)"
        ) from None


def _header_names(n_links: int) -> list[str]:
    names = ["t"]
    for i in range(1, n_links + 1):
        for side in "ab":
            names += [f"x{i}{side}", f"y{i}{side}"]
    return names


def write_recording(path: str | Path, rec: Recording, comment: str = "") -> None:
    """Writes a recording in the native CSV layout (metres)."""
    lines = ["# softsnake recording", "# units: m"]
    lines += [f"# {c}" for c in comment.splitlines() if c]
    lines.append(",".join(_header_names(rec.n_links)))
    flat = rec.markers.reshape(len(rec.t), -1)
    for t, row in zip(rec.t, flat):
        lines.append(",".join([repr(float(t))] + [repr(float(v)) for v in row]))
    Path(path).write_text("\n".join(lines) + "\n")


def _parse_float(s: str, where: str) -> float:
    s = s.strip()
    if s == "" or s.lower() in ("nan", "na", "-"):
        return math.nan
    try:
        return float(s)
    except ValueError:
        raise RecordingError(f"{where}: {s!r} is not a number") from None


def _split(line: str) -> list[str]:
    delim = "\t" if "\t" in line else ("," if "," in line else None)
    if delim is None:
        return line.split()
    return next(csv.reader(io.StringIO(line), delimiter=delim))


def read_recording(
    path: str | Path,
    n_links: int | None = None,
    units: str | None = None,
    scale: float | None = None,
    flip_y: bool | None = None,
    missing: str = "error",
    max_gap: int = 3,
) -> Recording:
    """Reads a native CSV or a Tracker export (see the module docstring).

    ``n_links``: expected N (None: from the column count). ``units``/``scale``
    override the file's ``# units``/``# scale`` comments (default metres).
    ``missing``: "error", "drop" or "interpolate" (gaps of at most ``max_gap``
    frames). Raises ``RecordingError`` (a ValueError) naming the line or frame.
    """
    if missing not in MISSING:
        raise ValueError(f"invalid value for `missing`: {missing!r} (allowed: {', '.join(MISSING)})")
    path = Path(path)
    lines = read_text(path).splitlines()
    meta: dict[str, str] = {}
    meta_line: dict[str, int] = {}  # the line of each ``# key: value``
    rows: list[tuple[int, list[str]]] = []
    header: list[str] | None = None
    tracker = bool(lines) and lines[0].strip().lower().startswith("#multi")
    for no, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            body = line[1:].strip()
            if ":" in body:
                k, v = body.split(":", 1)
                meta[k.strip().lower()] = v.strip()
                meta_line[k.strip().lower()] = no
            continue
        fields = _split(raw.rstrip("\n"))
        if header is None:
            first = fields[0].strip().lower() if fields else ""
            if first == "t":
                header = [f.strip() for f in fields]
                continue
            try:
                float(first)
            except ValueError:
                # a Tracker track-name line (before the column names)
                tracker = True
                continue
            raise RecordingError(f"{path}:{no}: expected a header row starting with 't' before the data")
        rows.append((no, fields))
    if header is None:
        raise RecordingError(f"{path}: no header row starting with 't'")
    if not rows:
        raise RecordingError(f"{path}: no data rows")
    n_cols = len(header)
    # Tracker pads rows with a trailing delimiter: drop empty trailing header names
    while n_cols > 1 and header[n_cols - 1] == "":
        n_cols -= 1
    if (n_cols - 1) % 4 or n_cols < 9:
        raise RecordingError(
            f"{path}: the header has {n_cols} columns; expected 1 + 4 N (t, then x, y of 2 markers per link, N >= 2)"
        )
    n = (n_cols - 1) // 4
    if n_links is not None and n != n_links:
        raise RecordingError(
            f"{path}: the header has {n_cols} columns = 1 + 4 x {n} links; expected n_links = "
            f"{n_links}, i.e. {1 + 4 * n_links} columns"
        )
    names = _header_names(n)
    data = np.empty((len(rows), n_cols))
    for r, (no, fields) in enumerate(rows):
        while len(fields) > n_cols and fields[-1].strip() == "":
            fields = fields[:-1]
        if len(fields) != n_cols:
            raise RecordingError(f"{path}:{no}: {len(fields)} columns, expected {n_cols} (1 + 4 x {n} links)")
        data[r] = [_parse_float(f, f"{path}:{no}: column {c + 1} ({names[c]})") for c, f in enumerate(fields)]
    t = data[:, 0]
    if np.isnan(t).any():
        no = rows[int(np.flatnonzero(np.isnan(t))[0])][0]
        raise RecordingError(f"{path}:{no}: the time is missing")
    if not np.isfinite(t).all():
        f = int(np.flatnonzero(~np.isfinite(t))[0])
        raise RecordingError(_value_message(f"{path}:{rows[f][0]}", 0, float(t[f]), n))
    order = np.flatnonzero(np.diff(t) <= 0)
    if order.size:
        no = rows[order[0] + 1][0]
        raise RecordingError(
            f"{path}:{no}: frame time {t[order[0] + 1]} s does not follow {t[order[0]]} s (frames out of order or "
            "repeated; the reader never reorders)"
        )
    xy = data[:, 1:].reshape(len(t), 2 * n, 2)
    # units: the arguments, else the file's comments (whose errors name their line)
    from_file = units is None and "units" in meta
    units = (units or meta.get("units") or "m").strip().lower()
    if units not in UNITS:
        at = f"{path}:{meta_line['units']}: # units" if from_file else "`units`"
        raise RecordingError(f"invalid value for {at}: {units!r} (allowed: {', '.join(UNITS)})")
    if units == "px":
        s = scale
        if s is None and "scale" in meta:
            at = f"{path}:{meta_line['scale']}: # scale"
            s = _parse_float(meta["scale"], at)
            if not (math.isfinite(s) and s > 0):
                raise RecordingError(f"invalid value for {at}: {meta['scale']!r} (allowed: > 0 metres per pixel)")
        if s is None or not (math.isfinite(s) and s > 0):
            raise ValueError(f"units 'px' need a positive `scale` in metres per pixel, got {s}")
        xy = xy * s
        if flip_y is None or flip_y:
            xy[..., 1] *= -1.0
    else:
        if scale is not None:
            raise ValueError("`scale` is only for units 'px'")
        xy = xy * UNITS[units]
        if flip_y:
            xy[..., 1] *= -1.0
    bad_value = _bad_value(t, xy, missing_ok=True)
    if bad_value is not None:
        f, c, v = bad_value
        raise RecordingError(_value_message(f"{path}:{rows[f][0]}", c, v, n, units))
    rec_meta = dict(meta, units=units, format="tracker" if tracker else "softsnake")
    return _apply_missing(str(path), t, xy, missing, max_gap, rows, rec_meta)


def _apply_missing(path, t, xy, missing, max_gap, rows, meta) -> Recording:
    bad = np.isnan(xy).any(axis=2)  # (T, 2N) marker missing
    if not bad.any():
        return Recording(t, xy, path, meta=meta)
    if missing == "error":
        f, k = np.argwhere(bad)[0]
        raise RecordingError(
            f"{path}:{rows[f][0]}: marker {k} (link {k // 2 + 1}, {'ab'[k % 2]}) is missing at t = {t[f]} s; "
            "read with missing='drop' or 'interpolate' to accept gaps"
        )
    frame_bad = bad.any(axis=1)
    if missing == "drop":
        keep = ~frame_bad
        return Recording(t[keep], xy[keep], path, dropped=int(frame_bad.sum()), meta=meta)
    # interpolate gaps of at most max_gap frames per marker, linearly in time
    xy = xy.copy()
    filled = 0
    drop = np.zeros(len(t), bool)
    for k in range(xy.shape[1]):
        miss = bad[:, k]
        if not miss.any():
            continue
        idx = np.flatnonzero(miss)
        runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
        good = np.flatnonzero(~miss)
        for run in runs:
            at_end = run[0] == 0 or run[-1] == len(t) - 1
            if at_end or len(run) > max_gap or good.size < 2:
                drop[run] = True
                continue
            for c in range(2):
                xy[run, k, c] = np.interp(t[run], t[good], xy[good, k, c])
            filled += len(run)
    keep = ~drop
    return Recording(t[keep], xy[keep], path, dropped=int(drop.sum()), filled=filled, meta=meta)


def write_schedule(path: str | Path, schedule: ValveSchedule) -> None:
    """Writes a valve schedule as CSV (see the module docstring)."""
    v = schedule.valves
    lines = [",".join(["t", "pressure"] + [f"v{i}" for i in range(v.shape[1])])]
    for t, p, row in zip(schedule.times, schedule.pressure, v):
        lines.append(",".join([repr(float(t)), repr(float(p))] + [f"{x:g}" for x in row]))
    Path(path).write_text("\n".join(lines) + "\n")


def read_schedule(path: str | Path, n_links: int | None = None) -> ValveSchedule:
    """Reads a valve schedule CSV: ``t,pressure,v0..v{2N-3}``; errors name the line."""
    path = Path(path)
    header = None
    times, pressure, valves = [], [], []
    for no, raw in enumerate(read_text(path).splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        fields = [f.strip() for f in _split(raw)]
        if header is None:
            if fields[:2] != ["t", "pressure"]:
                raise RecordingError(f"{path}:{no}: expected the header 't,pressure,v0,...'")
            header = fields
            n_valves = len(header) - 2
            if n_valves < 2 or n_valves % 2:
                raise RecordingError(f"{path}:{no}: {n_valves} valve columns; expected 2 (N - 1), N >= 2")
            if n_links is not None and n_valves != 2 * (n_links - 1):
                raise RecordingError(
                    f"{path}:{no}: {n_valves} valve columns; a snake of {n_links} links has {2 * (n_links - 1)}"
                )
            continue
        if len(fields) != len(header):
            raise RecordingError(f"{path}:{no}: {len(fields)} columns, expected {len(header)}")
        vals = [_parse_float(f, f"{path}:{no}") for f in fields]
        if any(math.isnan(x) for x in vals):
            raise RecordingError(f"{path}:{no}: a schedule may not have missing values")
        if times and vals[0] <= times[-1]:
            raise RecordingError(f"{path}:{no}: time {vals[0]} s does not follow {times[-1]} s")
        times.append(vals[0])
        pressure.append(vals[1])
        valves.append(vals[2:])
    if header is None or not times:
        raise RecordingError(f"{path}: no schedule rows")
    return ValveSchedule(times, valves, pressure=pressure)
