"""Parameter sweeps of the open-loop valve gait, in one process or spread over Ray.

A sweep is a list of points, each a dict of the square-wave gait's ``frequency``
(Hz) and ``pressure`` (psi) and of any :class:`~softsnake.SnakeModel` field (design
parameters: ``n_links``, ``l2``, ``mu_n``, ``mu_t``, ...). Every point is one
rollout from rest; its metrics are the CoM path speed, the speed of the net
displacement and the heading rate after a transient. The points are split into
chunks of consecutive points; a chunk runs its points with
:func:`softsnake.rollout_many` in Rust (one call per distinct snake), in this
process or as one Ray task, and the chunks' results are gathered in order. A
rollout depends only on its own point and the settings, and ``rollout_many`` is
bit-identical to one rollout at a time, so the table is the same, bit for bit,
for any chunking, any number of Ray workers and any cluster.

    python -m softsnake.sweep --grid fig17 --out runs/sweep             # the paper's 56 x 31 grid, here
    python -m softsnake.sweep --grid fig17 --scale 10 --ray --out runs/sweep10   # 551 x 301, on Ray
    python -m softsnake.sweep --axis frequency=0.2:1.2:11 --axis n_links=3,5,7 --axis mu_n=0.5,0.9 --ray

``--ray`` uses the cluster at ``--address`` or ``RAY_ADDRESS``, else a local Ray
instance (:func:`softsnake.ray_util.init`). Writes ``sweep.csv`` (one row per point,
floats with 17 significant digits so the table round-trips exactly),
``sweep.json`` (settings, timing) and a contour plot ``sweep.png`` of the speed
over two axes (the others at their first value).
"""

from __future__ import annotations

import argparse
import csv
import functools
import itertools
import json
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._core import SimulationError, SnakeModel, SquareWaveValves, rollout, rollout_many
from .cli_args import THREADS, guarded, output_folder, parser
from .extras import COLORMAP, pyplot
from .progress import progress

#: Keys of a point that set the gait; every other key is a SnakeModel field.
GAIT_KEYS = ("frequency", "pressure")
#: The columns a sweep computes per point.
METRICS = ("speed_mm_s", "displacement_speed_mm_s", "heading_rate_deg_s", "failed")
#: The paper's Fig. 17 grid: 56 frequencies x 31 pressures.
FIG17 = {"frequency": (0.16, 1.5, 56), "pressure": (3.125, 5.0, 31)}
_DEFAULT_GAIT = {"frequency": 0.5, "pressure": 3.75}
#: Plot labels of the metrics.
METRIC_LABELS = {
    "speed_mm_s": "CoM path speed (mm/s)",
    "displacement_speed_mm_s": "CoM displacement speed (mm/s)",
    "heading_rate_deg_s": "heading rate (deg/s)",
    "failed": "failed (1) or not (0)",
}
#: Plot labels of the sweep parameters: the gait's, and the SnakeModel fields with
#: their units (docs/model.md, section 1); other fields are labelled by name.
PARAMETER_LABELS = {
    "frequency": "valve frequency (Hz)",
    "pressure": "supply pressure (psi)",
    "n_links": "number of links N",
    "l1": "link half-length l1 (m)",
    "l2": "segment length l2 (m)",
    "mass": "link mass m (kg)",
    "inertia": "link inertia J (kg m^2)",
    "gravity": "gravity g (m/s^2)",
    "mu_t": "tangential friction factor U_t",
    "mu_n": "normal friction factor U_n",
    "friction_eps": "tanh friction velocity scale (m/s)",
    "tau1": "chamber time constant tau1 (s)",
    "tau2": "curvature time constant tau2 (s)",
    "kappa_max": "saturation curvature (1/m)",
    "p_sat": "saturation pressure (psi)",
    "tail_drag": "tail drag (N)",
}


@dataclass(frozen=True)
class Settings:
    """How each point is simulated: the rollout's ``duration`` (s), ``dt`` (s),
    ``solver`` and ``record_dt`` (s), and ``transient`` (s) skipped before the
    metrics are taken (the Fig. 17 sweep of ``softsnake.demo``: 30 s, implicit,
    10 ms steps, records every 0.5 s, metrics after 10 s)."""

    duration: float = 30.0
    dt: float = 1e-2
    solver: str = "implicit"
    record_dt: float = 0.5
    transient: float = 10.0

    def __post_init__(self) -> None:
        for k in ("duration", "dt", "record_dt"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{k} must be a finite number > 0, got {v!r}")
        if not (0 <= self.transient < self.duration):
            raise ValueError(f"transient must lie in [0, duration = {self.duration}), got {self.transient!r}")
        if self.record_dt > self.duration - self.transient:
            raise ValueError(f"record_dt must be <= duration - transient = {self.duration - self.transient}")


# ---------------------------------------------------------------------------------------------
# grids


@functools.lru_cache(maxsize=1)
def _model_fields() -> tuple[str, ...]:
    return tuple(k for k, v in SnakeModel.paper_simulation().to_dict().items() if not isinstance(v, list))


def check_point(point: dict[str, Any]) -> None:
    """Raises ValueError for a key that is neither a gait key nor a model field."""
    if not isinstance(point, dict):
        raise TypeError(f"a sweep point must be a dict, got {type(point).__name__}")
    allowed = GAIT_KEYS + _model_fields()
    for k in point:
        if k not in allowed:
            raise ValueError(f"unknown sweep parameter {k!r}; allowed: {', '.join(allowed)}")


def grid(axes: dict[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """All combinations of the axes' values, the last axis varying fastest."""
    if not axes:
        raise ValueError("axes must name at least one parameter")
    names = list(axes)
    for n in names:
        if len(axes[n]) == 0:
            raise ValueError(f"axis {n!r} has no values")
    points = [dict(zip(names, vals)) for vals in itertools.product(*(list(axes[n]) for n in names))]
    check_point(points[0])
    return points


def fig17_axes(scale: int = 1) -> dict[str, np.ndarray]:
    """The paper's Fig. 17 axes (pressure outer, frequency inner) with ``scale``
    times their resolution: ``(n - 1) * scale + 1`` values per axis, so every
    point of the paper's grid is also on the finer one (scale 10: 551 x 301)."""
    if not isinstance(scale, int) or scale < 1:
        raise ValueError(f"scale must be a positive integer, got {scale!r}")
    out = {}
    for k in ("pressure", "frequency"):
        lo, hi, n = FIG17[k]
        out[k] = np.linspace(lo, hi, (n - 1) * scale + 1)
    return out


def chunk(points: Sequence[dict[str, Any]], size: int) -> list[list[dict[str, Any]]]:
    """Consecutive chunks of at most ``size`` points."""
    if not isinstance(size, int) or size < 1:
        raise ValueError(f"chunk size must be a positive integer, got {size!r}")
    return [list(points[i : i + size]) for i in range(0, len(points), size)]


# ---------------------------------------------------------------------------------------------
# one chunk


def _metrics(traj: Any, transient: float) -> tuple[float, float, float]:
    i0 = int(np.searchsorted(traj.t, transient))
    span = float(traj.t[-1] - traj.t[i0])
    com = traj.com[i0:]
    path = float(np.sum(np.linalg.norm(np.diff(com, axis=0), axis=1)))
    disp = float(np.linalg.norm(com[-1] - com[0]))
    turn = float(traj.heading[-1] - traj.heading[i0])
    return path / span * 1e3, disp / span * 1e3, math.degrees(turn / span)


def run_chunk(
    points: Sequence[dict[str, Any]],
    model_json: str | None = None,
    settings: Settings | None = None,
    num_threads: int | None = None,
) -> np.ndarray:
    """The metrics (len(points), len(METRICS)) of a chunk, computed here:
    consecutive points with the same snake share one ``rollout_many`` call.
    A rollout that blows up gives NaN metrics and ``failed`` = 1."""
    settings = settings or Settings()
    base = SnakeModel.from_json(model_json) if model_json else SnakeModel.paper_simulation()
    out = np.full((len(points), len(METRICS)), np.nan)
    out[:, -1] = 0.0
    kw = {"duration": settings.duration, "dt": settings.dt, "solver": settings.solver, "record_dt": settings.record_dt}

    def design(p: dict[str, Any]) -> tuple:
        return tuple(sorted((k, v) for k, v in p.items() if k not in GAIT_KEYS))

    start = 0
    for key, group in itertools.groupby(points, key=design):
        group = list(group)
        for p in group:
            check_point(p)
        model = base.replace(**dict(key)) if key else base
        gaits = [SquareWaveValves(**{k: p.get(k, _DEFAULT_GAIT[k]) for k in GAIT_KEYS}) for p in group]
        try:
            trajs: list[Any] = rollout_many(model, gaits, num_threads=num_threads, **kw)
        except SimulationError:
            trajs = []
            for g in gaits:
                try:
                    trajs.append(rollout(model, g, **kw))
                except SimulationError:
                    trajs.append(None)
        for j, tr in enumerate(trajs):
            if tr is None:
                out[start + j, -1] = 1.0
            else:
                out[start + j, :3] = _metrics(tr, settings.transient)
        start += len(group)
    return out


# ---------------------------------------------------------------------------------------------
# the sweep


def sweep(
    points: Sequence[dict[str, Any]],
    model: SnakeModel | None = None,
    settings: Settings | None = None,
    chunk_size: int = 64,
    use_ray: bool = False,
    cpus_per_task: int = 1,
    num_threads: int | None = None,
    show_progress: bool = False,
) -> np.ndarray:
    """The metrics (len(points), len(METRICS)) of all points. In this process
    (``use_ray=False``: one ``run_chunk`` per chunk on ``num_threads`` threads) or
    as one Ray task per chunk with ``cpus_per_task`` CPUs (and as many threads),
    on the Ray instance this process is connected to (:func:`softsnake.ray_util.init`
    connects, or starts a local one); ``num_threads`` there overrides the threads per
    task. The result is the same bit for bit. ``show_progress``: a progress bar of
    the chunks done (:func:`softsnake.progress.progress`), on stderr."""
    settings = settings or Settings()
    if not points:
        raise ValueError("points must not be empty")
    if not isinstance(cpus_per_task, int) or cpus_per_task < 1:
        raise ValueError(f"cpus_per_task must be a positive integer, got {cpus_per_task!r}")
    model_json = (model or SnakeModel.paper_simulation()).to_json()
    chunks = chunk(points, chunk_size)
    bar = progress(total=len(chunks), desc=f"sweep of {len(points)} points", unit="chunks", enabled=show_progress)
    if not use_ray:
        with bar:
            out = []
            for c in chunks:
                out.append(run_chunk(c, model_json, settings, num_threads))
                bar.update()
        return np.concatenate(out)
    from . import ray_util  # noqa: PLC0415

    ray = ray_util.require_ray()
    if not ray.is_initialized():
        ray_util.init()
    task = ray.remote(num_cpus=cpus_per_task)(run_chunk)
    mj, st = ray.put(model_json), ray.put(settings)
    threads = num_threads or cpus_per_task
    refs = [task.remote(c, mj, st, threads) for c in chunks]
    with bar:
        pending = list(refs)
        while pending:  # the bar counts chunks as they finish; the table keeps their order
            done, pending = ray.wait(pending, num_returns=1)
            bar.update(len(done))
    return np.concatenate(ray.get(refs))


# ---------------------------------------------------------------------------------------------
# output


def write_csv(path: str | Path, points: Sequence[dict[str, Any]], metrics: np.ndarray) -> Path:
    """One row per point: its parameters, then the metrics (17 significant digits)."""
    path = Path(path)
    names = list(dict.fromkeys(k for p in points for k in p))

    def fmt(v: Any) -> str:
        return format(float(v), ".17g") if isinstance(v, (float, np.floating)) else str(v)

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(names + list(METRICS))
        for p, m in zip(points, metrics):
            w.writerow([fmt(p.get(n, "")) for n in names] + [fmt(x) for x in m[:-1]] + [str(int(m[-1]))])
    return path


def read_csv(path: str | Path) -> tuple[list[dict[str, float]], np.ndarray]:
    """The points and metrics of :func:`write_csv` (floats exactly as written)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    head, body = rows[0], rows[1:]
    k = len(head) - len(METRICS)
    points = [{n: (int(v) if n == "n_links" else float(v)) for n, v in zip(head[:k], r[:k])} for r in body]
    return points, np.array([[float(v) for v in r[k:]] for r in body]).reshape(len(body), len(METRICS))


def plot_contour(
    path: str | Path,
    points: Sequence[dict[str, Any]],
    metrics: np.ndarray,
    x: str = "frequency",
    y: str = "pressure",
    metric: str = "speed_mm_s",
    title: str | None = None,
) -> Path:
    """Writes :func:`contour_figure` to ``path`` (``sweep.png``)."""
    plt = pyplot("the sweep's contour plot")
    fig = contour_figure(points, metrics, x, y, metric, title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def contour_figure(
    points: Sequence[dict[str, Any]],
    metrics: np.ndarray,
    x: str = "frequency",
    y: str = "pressure",
    metric: str = "speed_mm_s",
    title: str | None = None,
) -> Any:
    """Filled contours of ``metric`` over axes ``x`` and ``y`` (the points whose other
    parameters equal those of the first point), a matplotlib figure with the
    quantities and units on its axes and colour bar."""
    plt = pyplot("the sweep's contour plot")
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    for a in (x, y):
        if a not in points[0]:
            raise ValueError(f"contour axis {a!r} is not a sweep parameter; parameters: {list(points[0])}")
    rest = {k: v for k, v in points[0].items() if k not in (x, y)}
    sel = [i for i, p in enumerate(points) if all(p.get(k) == v for k, v in rest.items())]
    xs = sorted({points[i][x] for i in sel})
    ys = sorted({points[i][y] for i in sel})
    xi = {v: k for k, v in enumerate(xs)}
    yi = {v: k for k, v in enumerate(ys)}
    z = np.full((len(ys), len(xs)), np.nan)
    col = METRICS.index(metric)
    for i in sel:
        z[yi[points[i][y]], xi[points[i][x]]] = metrics[i, col]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if len(xs) > 1 and len(ys) > 1:
        cs = ax.contourf(xs, ys, z, levels=20, cmap=COLORMAP)
        ax.contour(xs, ys, z, levels=cs.levels[::4], colors="k", linewidths=0.5)
    else:
        cs = ax.scatter(*np.meshgrid(xs, ys), c=z, cmap=COLORMAP)
    label = METRIC_LABELS[metric]
    fig.colorbar(cs, label=label)
    ax.set_xlabel(PARAMETER_LABELS.get(x, x))
    ax.set_ylabel(PARAMETER_LABELS.get(y, y))
    fixed = ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}" for k, v in rest.items())
    name = label.split(" (")[0]
    ax.set_title(title or f"{name}, {len(xs)} x {len(ys)} grid" + (f" ({fixed})" if fixed else ""))
    fig.tight_layout()
    return fig


def _parse_axis(text: str) -> tuple[str, list[Any]]:
    """``name=lo:hi:n`` (n values, linspace) or ``name=v1,v2,...``."""
    if "=" not in text:
        raise ValueError(f"--axis must be NAME=LO:HI:N or NAME=V1,V2,..., got {text!r}")
    name, spec = text.split("=", 1)
    conv = int if name == "n_links" else float
    try:
        if ":" in spec:
            lo, hi, n = spec.split(":")
            vals = [conv(v) for v in np.linspace(float(lo), float(hi), int(n))]
        else:
            vals = [conv(v) for v in spec.split(",")]
    except ValueError:
        raise ValueError(f"--axis must be NAME=LO:HI:N or NAME=V1,V2,... with numbers, got {text!r}") from None
    return name, vals


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    p = parser("softsnake.sweep", __doc__)
    p.add_argument("--grid", choices=["fig17"], default=None, help="the paper's Fig. 17 frequency x pressure grid")
    p.add_argument("--scale", type=int, default=1, help="resolution factor of --grid fig17 (10: 551 x 301)")
    p.add_argument(
        "--axis",
        action="append",
        default=[],
        metavar="NAME=LO:HI:N|NAME=V1,V2",
        help="a sweep parameter (frequency, pressure or a SnakeModel field) and its values; repeatable",
    )
    p.add_argument("--duration", type=float, default=30.0, help="rollout duration, s")
    p.add_argument("--dt", type=float, default=1e-2, help="simulation step, s")
    p.add_argument("--solver", default="implicit", help="euler, rk4, dopri5 or implicit")
    p.add_argument("--transient", type=float, default=10.0, help="s skipped before the metrics")
    p.add_argument("--chunk-size", type=int, default=64, help="points per chunk (one Ray task each)")
    p.add_argument("--ray", action="store_true", help="run the chunks as Ray tasks")
    p.add_argument("--address", default=None, help="Ray cluster address (default: RAY_ADDRESS, else local Ray)")
    p.add_argument("--num-cpus", type=int, default=None, help="CPUs of a local Ray instance (default: all)")
    p.add_argument("--cpus-per-task", type=int, default=1, help="CPUs (and rollout threads) of each Ray task")
    p.add_argument(
        "--threads",
        type=THREADS,
        default=None,
        help="rollout threads (default: all cores; with --ray: --cpus-per-task)",
    )
    p.add_argument("--out", type=output_folder, default="runs/sweep", help="output folder")
    p.add_argument("--no-plot", action="store_true", help="no sweep.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


@guarded("softsnake.sweep")
def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    args = p.parse_args(argv)
    if args.grid == "fig17":
        axes: dict[str, Any] = dict(fig17_axes(args.scale))
        for text in args.axis:
            n, v = _parse_axis(text)
            axes[n] = v
    elif args.axis:
        axes = dict(_parse_axis(t) for t in args.axis)
    else:
        p.error("give --grid fig17 or at least one --axis")
    axes = {k: [float(v) if isinstance(v, np.floating) else v for v in vals] for k, vals in axes.items()}
    points = grid(axes)
    settings = Settings(duration=args.duration, dt=args.dt, solver=args.solver, transient=args.transient)
    where: dict[str, Any] = {"address": "this process"}
    started = False
    if args.ray:
        from . import ray_util  # noqa: PLC0415

        started = not ray_util.require_ray().is_initialized()
        where = ray_util.init(args.address, num_cpus=args.num_cpus)
    t0 = time.perf_counter()
    metrics = sweep(
        points,
        settings=settings,
        chunk_size=args.chunk_size,
        use_ray=args.ray,
        cpus_per_task=args.cpus_per_task,
        num_threads=args.threads,
        show_progress=not args.no_progress,
    )
    wall = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "sweep.csv", points, metrics)
    info = {
        "points": len(points),
        "axes": {k: [min(v), max(v), len(v)] for k, v in axes.items()},
        "settings": asdict(settings),
        "chunk_size": args.chunk_size,
        "ray": where if args.ray else None,
        "wall_s": wall,
        "failed": int(metrics[:, -1].sum()),
        "command": "python -m softsnake.sweep " + " ".join(argv if argv is not None else __import__("sys").argv[1:]),
    }
    (args.out / "sweep.json").write_text(json.dumps(info, indent=2) + "\n")
    names = list(axes)
    if not args.no_plot and len(names) >= 2:
        x, y = ("frequency", "pressure") if {"frequency", "pressure"} <= set(names) else (names[-1], names[-2])
        plot_contour(args.out / "sweep.png", points, metrics, x=x, y=y)
    best = int(np.nanargmax(metrics[:, 0]))
    print(
        f"{len(points)} rollouts in {wall:.1f} s ({1e3 * wall / len(points):.2f} ms each, "
        f"{where.get('cpus', '?') if args.ray else 'local'} CPUs); fastest {metrics[best, 0]:.1f} mm/s at "
        f"{points[best]}; wrote {args.out}"
    )
    if started:  # a Ray connection this process had before is left to its owner
        ray_util.require_ray().shutdown()
    return 0


if __name__ == "__main__":
    # run the importable module's main, so that Ray pickles this module's functions
    # by reference (workers import softsnake.sweep) rather than as parts of __main__
    from softsnake.sweep import main as _main

    raise SystemExit(_main())
