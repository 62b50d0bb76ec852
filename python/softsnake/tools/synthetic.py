"""Synthetic recordings: what a camera would record of a simulated snake.

``synthesize`` runs the simulator on a valve schedule and returns the 2 N marker
positions of every frame (15 fps by default) with Gaussian marker noise (1 mm)
and a few dropped frames, as a ``Recording``. ``identification_schedule`` is a
30 s valve schedule that excites what a fit needs: a vented start (the
segments rest at their offsets), then the square-wave gait at three
frequencies and supply pressures (the time constants and the saturation).

``python -m softsnake.tools.synthetic --out DIR`` writes such a recording, its
schedule and the true model into DIR (``--help`` for the options).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._core import SnakeModel, ValveSchedule, rollout
from ..cli_args import Range, guarded, output_folder, parser, write_output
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
    traj = rollout(model, schedule, duration, dt=dt, record_dt=1.0 / fps)
    if len(traj.t) < 2:
        raise ValueError(
            f"invalid value for `fps`: {fps!r} (allowed: two frames or more in the {duration} s, "
            f"i.e. >= {1 / duration:g})"
        )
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
