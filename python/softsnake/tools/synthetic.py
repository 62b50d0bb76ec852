"""Synthetic recordings: what a camera would record of a simulated snake.

``synthesize`` runs the simulator on a valve schedule and returns the 2 N marker
positions of every frame (15 fps by default) with Gaussian marker noise (1 mm)
and a few dropped frames, as a ``Recording``. ``identification_schedule`` is a
30 s valve schedule that excites what a fit needs: a vented start (the
segments rest at their offsets), then the square-wave gait at three
frequencies and supply pressures (the time constants and the saturation).

``richer_truth`` and ``random_truth(richer=True)`` are snakes richer than the
fit's model (tubing drag, left/right asymmetry, per-link friction spread);
``synthesize_step_test`` and ``synthesize_pull_test`` make the extra experiments
of ``softsnake.tools.experiments``.

``python -m softsnake.tools.synthetic --out DIR`` writes such a recording, its
schedule and the true model into DIR, with ``--experiments`` also a step test of
each chamber of every segment and a pull test (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._core import SnakeModel, ValveSchedule, rollout
from ..cli_args import Range, guarded, output_folder, parser, write_output
from .experiments import (
    CHAMBERS,
    DIRECTIONS,
    BendTest,
    PullTest,
    StepTest,
    bend_curvature,
    pull_force,
    write_pull_test,
    write_step_test,
)
from .measure import marker_offset_of, markers_of
from .recording import Recording, read_text, write_recording, write_schedule

#: (start s, frequency Hz, pressure psi) blocks of the default schedule after the vented start.
DEFAULT_BLOCKS = ((2.0, 0.5, 3.75), (12.0, 0.8, 5.0), (21.0, 0.35, 3.0))
#: The ranges of ``synthesize``'s arguments (and of the command line's options);
#: ``dropped`` is also at most the frames between the first and the last.
RANGES = {
    "duration": Range(above=0.0),
    "fps": Range(above=0.0),
    "noise": Range(minimum=0.0),
    "dropped": Range(int, minimum=0),
    "seed": Range(int, minimum=0),
}


def square_wave_rows(n_links: int, frequency: float, t0: float, t1: float) -> tuple[list[float], list[list[float]]]:
    """Switching times in [t0, t1) and valve rows of the square-wave gait (the
    ``SquareWaveValves`` convention: segment j's right valve open while
    sin(2 pi f t - j 2 pi / N) > 0, its left while < 0)."""
    n_seg = n_links - 1
    switches = {t0}
    for j in range(n_seg):
        off = -j / n_links  # cycles
        k = math.floor(2 * (frequency * t0 + off))
        while True:
            ts = (k / 2 - off) / frequency
            if ts >= t1:
                break
            if ts > t0:
                switches.add(ts)
            k += 1
    times = sorted(switches)
    rows = []
    for a, b in zip(times, times[1:] + [t1]):
        mid = 0.5 * (a + b)
        row = []
        for j in range(n_seg):
            frac = (frequency * mid - j / n_links) % 1.0
            row += [1.0 if frac > 0.5 else 0.0, 1.0 if 0.0 < frac < 0.5 else 0.0]
        rows.append(row)
    return times, rows


def identification_schedule(
    n_links: int = 5, duration: float = 30.0, blocks: Sequence[tuple[float, float, float]] = DEFAULT_BLOCKS
) -> ValveSchedule:
    """Vented until the first block, then each (start, frequency, pressure) block's
    square-wave gait until the next block's start (the last until ``duration``)."""
    times, rows, pressure = [0.0], [[0.0] * (2 * (n_links - 1))], [0.0]
    for i, (start, f, p) in enumerate(blocks):
        end = blocks[i + 1][0] if i + 1 < len(blocks) else duration
        ts, rs = square_wave_rows(n_links, f, start, end)
        times += ts
        rows += rs
        pressure += [p] * len(ts)
    return ValveSchedule(times, rows, pressure=pressure)


def synthesize(
    model: SnakeModel,
    schedule: ValveSchedule,
    duration: float = 30.0,
    fps: float = 15.0,
    noise: float = 1e-3,
    dropped: int = 5,
    seed: int = 0,
    dt: float = 1e-3,
    marker_offset: float | None = None,
) -> Recording:
    """Markers of a simulated snake as a camera would record them: ``fps`` frames
    per second from t = 0 to ``duration``, independent Gaussian noise of ``noise``
    m on every coordinate, and ``dropped`` frames (never the first or last)
    missing. The simulation runs at step ``dt`` (implicit solver). Arguments out of
    ``RANGES`` raise ``ValueError`` naming them."""
    for name, value in (("duration", duration), ("fps", fps), ("noise", noise), ("dropped", dropped), ("seed", seed)):
        RANGES[name].check(name, value)
    d = marker_offset_of(model, marker_offset)
    # a camera's frames fall at whole multiples of 1 / fps: the last one at or before
    # `duration` (a rollout would add a shorter last interval ending at `duration`)
    intervals = math.floor(duration * fps * (1.0 + 1e-12))
    if intervals < 1:
        raise ValueError(
            f"invalid value for `fps`: {fps!r} (allowed: two frames or more in the {duration} s, "
            f"i.e. >= {1 / duration:g})"
        )
    traj = rollout(model, schedule, intervals / fps, dt=dt, record_dt=1.0 / fps)
    if dropped > len(traj.t) - 2:
        raise ValueError(
            f"invalid value for `dropped`: {dropped} (allowed: at most the {len(traj.t) - 2} frames between "
            f"the first and the last of {duration} s at {fps:g} fps)"
        )
    markers = markers_of(model, traj.theta, traj.links, d)
    rng = np.random.default_rng(seed)
    markers = markers + rng.normal(0.0, noise, markers.shape)
    keep = np.ones(len(traj.t), bool)
    if dropped:
        keep[rng.choice(np.arange(1, len(traj.t) - 1), size=dropped, replace=False)] = False
    return Recording(traj.t[keep], markers[keep], source="synthetic", dropped=int((~keep).sum()))


def example_truth() -> SnakeModel:
    """A snake unlike the nominal one: other friction and actuator constants and
    per-segment non-uniformities (offsets that make it circle)."""
    base = SnakeModel.paper_robot()
    return base.replace(
        mu_t=0.105,
        mu_n=0.62,
        tau1=0.14,
        tau2=0.27,
        kappa_max=22.5,
        p_sat=3.1,
        segment_gain=[1.06, 0.95, 1.02, 0.97],
        segment_offset=[0.9, -0.4, 0.5, 0.7],
        segment_tau1_scale=[0.85, 1.1, 0.95, 1.12],
    )


def richer_truth() -> SnakeModel:
    """``example_truth`` with what the fit's model does not contain: the tubing's
    drag on the tail link (``tail_drag``, 0.015 N: an eighth of the whole body's
    rolling friction), a left/right asymmetry of every segment's chambers
    (``segment_asymmetry``) and a spread of the wheels' friction from link to link
    (``link_friction_scale``), all within the randomisation ranges of
    docs/model.md section 9.5."""
    return example_truth().replace(
        tail_drag=0.015,
        segment_asymmetry=[0.08, -0.06, 0.05, -0.1],
        link_friction_scale=[1.1, 0.92, 1.05, 0.9, 1.04],
    )


def random_truth(rng: np.random.Generator, richer: bool = False) -> SnakeModel:
    """A true snake drawn around ``paper_robot``: friction factors and time
    constants within a factor 1.25 either way (log-uniform), ``kappa_max`` within
    10 %, ``p_sat`` within 15 %, per-segment gains within 6 %, offsets within
    0.8 1/m, chamber lags within 15 %; ``richer`` adds a tubing drag of 0-0.03 N,
    asymmetries within 0.1 and a per-link friction spread within 10 %, none of
    which the fit's model contains."""
    base = SnakeModel.paper_robot()
    n_seg = base.n_links - 1

    def scaled(x: float, factor: float) -> float:
        return float(x * math.exp(rng.uniform(-math.log(factor), math.log(factor))))

    fields: dict[str, object] = dict(
        mu_t=scaled(base.mu_t, 1.25),
        mu_n=scaled(base.mu_n, 1.25),
        tau1=scaled(0.12, 1.25),
        tau2=scaled(0.30, 1.25),
        kappa_max=scaled(24.0, 1.1),
        p_sat=scaled(2.77, 1.15),
        segment_gain=list(1.0 + rng.uniform(-0.06, 0.06, n_seg)),
        segment_offset=list(rng.uniform(-0.8, 0.8, n_seg)),
        segment_tau1_scale=list(1.0 + rng.uniform(-0.15, 0.15, n_seg)),
    )
    if richer:
        fields.update(
            tail_drag=float(rng.uniform(0.0, 0.03)),
            segment_asymmetry=list(rng.uniform(-0.1, 0.1, n_seg)),
            link_friction_scale=list(1.0 + rng.uniform(-0.1, 0.1, base.n_links)),
        )
    return base.replace(**fields)


def synthesize_step_test(
    model: SnakeModel,
    segment: int = 2,
    chamber: str = "right",
    pressures: Sequence[float] = (2.0, 5.0, 2.0, 5.0),
    hold: float = 1.0,
    fps: float = 60.0,
    noise: float = 0.75,
    seed: int = 0,
    dt: float = 1e-3,
) -> StepTest:
    """A step test of ``model`` as a camera close to the held segment would
    record it: from t = 0.5 s, the valve of ``chamber`` opened for ``hold``
    seconds and closed for as long, once at each of ``pressures`` (psi), every
    other valve closed; the segment's curvature at ``fps`` frames per second
    with Gaussian noise of ``noise`` 1/m (Algorithm 1 on markers tracked to
    0.25 mm, a quarter of a whole-body recording's 1 mm and its 3 1/m)."""
    t_open = [0.5 + 2 * hold * k for k in range(len(pressures))]
    t_close = [t + hold for t in t_open]
    test = StepTest(segment, chamber, list(pressures), t_open, t_close, np.zeros(1), np.zeros(1), "synthetic")
    traj = rollout(model, test.schedule(model.n_links), t_close[-1] + hold, dt=dt, record_dt=1.0 / fps)
    rng = np.random.default_rng(seed)
    test.t = traj.t
    test.kappa = traj.kappa[:, segment - 1] + rng.normal(0.0, noise, len(traj.t))
    return test


def synthesize_bend_test(
    model: SnakeModel,
    segment: int = 2,
    moments: Sequence[float] = (0.0, 0.005, 0.01, 0.0, 0.005, 0.01),
    noise: float = 0.5,
    seed: int = 0,
) -> BendTest:
    """A bend test of ``model``'s segment ``segment``: its static curvature at
    each of ``moments`` (N m), with Gaussian noise of ``noise`` 1/m."""
    rng = np.random.default_rng(seed)
    kappa = bend_curvature(model, segment, np.asarray(moments)) + rng.normal(0.0, noise, len(moments))
    return BendTest(segment, np.asarray(moments, dtype=float), kappa, "synthetic")


def synthesize_pull_test(
    model: SnakeModel, repeats: int = 10, spread: float = 0.015, seed: int = 0, weight: float | None = None
) -> PullTest:
    """A pull test of ``model``: ``repeats`` spring-scale readings in each
    direction, each off by Gaussian noise of ``spread`` of the force (the
    paper's 10 readings scatter by 1.5 %), and the snake's weight ``weight`` (N;
    None: written as the model's N m g)."""
    rng = np.random.default_rng(seed)
    w = weight if weight is not None else model.n_links * model.mass * model.gravity
    forces = {d: pull_force(model, d, w) * (1.0 + spread * rng.normal(size=repeats)) for d in DIRECTIONS}
    return PullTest(forces, w, "synthetic")


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser."""
    ap = parser("softsnake.tools.synthetic", __doc__.split("\n\n")[0])
    ap.add_argument("--out", type=output_folder, required=True, help="output directory (files there are replaced)")
    ap.add_argument("--model", help="true model TOML (default: a non-uniform paper_robot)")
    ap.add_argument("--duration", type=RANGES["duration"], default=30.0, help="recording length, s")
    ap.add_argument("--fps", type=RANGES["fps"], default=15.0, help="camera frames per second")
    ap.add_argument("--noise", type=RANGES["noise"], default=1e-3, help="marker noise, m")
    ap.add_argument("--dropped", type=RANGES["dropped"], default=5, help="frames to drop")
    ap.add_argument("--seed", type=RANGES["seed"], default=0, help="seed of the noise and the dropped frames")
    ap.add_argument(
        "--experiments",
        action="store_true",
        help="also write a step test of each chamber of every segment (step1_right.csv, ...) and a pull test",
    )
    return ap


@guarded("softsnake.tools.synthetic")
def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    out: Path = args.out
    truth = SnakeModel.from_toml(read_text(args.model)) if args.model else example_truth()
    sched = identification_schedule(truth.n_links, args.duration)
    rec = synthesize(truth, sched, args.duration, args.fps, args.noise, args.dropped, args.seed)
    write_output(out / "truth.toml", truth.to_toml())  # creates the folder
    write_recording(out / "recording.csv", rec, comment=f"synthetic: noise {args.noise} m, seed {args.seed}")
    write_schedule(out / "schedule.csv", sched)
    print(f"wrote {out / 'recording.csv'} ({len(rec.t)} frames), {out / 'schedule.csv'}, {out / 'truth.toml'}")
    if args.experiments:
        for j in range(1, truth.n_links):
            for i, c in enumerate(CHAMBERS):
                seed = args.seed + 2 * j + i
                test = synthesize_step_test(truth, segment=j, chamber=c, pressures=(2.0, 5.0), seed=seed)
                write_step_test(out / f"step{j}_{c}.csv", test)
        write_pull_test(out / "pull.csv", synthesize_pull_test(truth, seed=args.seed))
        last = out / f"step{truth.n_links - 1}_left.csv"
        print(f"wrote {out / 'step1_right.csv'} ... {last}, {out / 'pull.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
