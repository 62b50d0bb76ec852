"""Command lines of ``python -m softsnake.tools.fit`` and ``python -m softsnake.tools.measure``."""

from __future__ import annotations

import argparse
import json

from .._core import SnakeModel, rollout
from ..cli_args import THREADS, Range, guarded, keywords_from, output_file, output_folder, parser, write_output
from .measure import compare, measure_recording, measure_trajectory, summary
from .recording import MISSING, UNITS, read_recording, read_schedule, read_text

#: A simulation step (``--dt``), s.
STEP = Range(above=0.0)
#: The ranges of the fit's options (their defaults are in ``build_fit_parser``).
FIT_RANGES = {
    "popsize": Range(int, minimum=2),
    "generations": Range(int, minimum=1),
    "polish": Range(int, minimum=0),
    "refine": Range(int, minimum=0),
    "dt": STEP,
    "refine_dt": Range(minimum=0.0),
    # CMA-ES seeds numpy (32 bits) with it, and takes 0 for "from the clock"
    "seed": Range(int, minimum=1, maximum=2**32 - 1, note="0 would seed from the clock"),
}


def _load_model(path: str | None) -> SnakeModel:
    return SnakeModel.from_toml(read_text(path)) if path else SnakeModel.paper_robot()


def _recording_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument(
        "recording", help="marker CSV (native layout or a Tracker export; see docs/system_identification.md)"
    )
    ap.add_argument("--model", help="model TOML: l1, l2 and the starting point of a fit (default: paper_robot)")
    ap.add_argument("--marker-offset", type=float, help="distance of each marker from its link centre, m (default: l1)")
    ap.add_argument("--units", choices=sorted(UNITS), help="units of the file (default: its '# units:' line, else m)")
    ap.add_argument("--scale", type=float, help="metres per pixel, with --units px")
    ap.add_argument("--missing", choices=MISSING, default="error", help="policy for missing samples (default: error)")


def _read(args, model: SnakeModel):
    return read_recording(
        args.recording, n_links=model.n_links, units=args.units, scale=args.scale, missing=args.missing
    )


def _print_residuals(res: dict[str, float]) -> None:
    print(f"curvature RMS        {res['curvature_rms']:.3f} 1/m")
    print(
        f"CoM error            final {1e3 * res['com_error_final']:.1f} mm, largest {1e3 * res['com_error_max']:.1f} mm"
        f" = {100 * res['com_error_max_frac']:.2f} % of the {res['distance']:.3f} m travelled"
    )
    print(
        f"shape RMS (Fig. 14)  {1e3 * res['shape_rms_mean']:.2f} mm = {100 * res['shape_rms_frac']:.2f} % of the body"
    )
    speeds = f"recording {1e3 * res['speed_rec']:.1f} mm/s, simulation {1e3 * res['speed_sim']:.1f} mm/s"
    print(f"mean CoM speed       {speeds}")


def build_measure_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m softsnake.tools.measure``."""
    ap = parser(
        "softsnake.tools.measure",
        "Measure a marker recording as the paper does (Algorithms 1-2, CoM velocity, heading, tail angle); "
        "with --valves and --compare, also simulate a model on the schedule and compare (Figs. 10-16).",
    )
    _recording_args(ap)
    ap.add_argument("--valves", help="valve schedule CSV of the recording (for --compare)")
    ap.add_argument("--compare", help="model TOML to simulate on the schedule and compare (default: --model)")
    ap.add_argument("--dt", type=STEP, default=0.005, help="simulation step, s (default 0.005)")
    ap.add_argument("--plots", type=output_folder, help="directory for the plots")
    ap.add_argument("--json", type=output_file, help="write the measurements as JSON here")
    return ap


@guarded("softsnake.tools.measure")
def measure_main(argv: list[str] | None = None) -> int:
    args = build_measure_parser().parse_args(argv)
    model = _load_model(args.model)
    rec = _read(args, model)
    m = measure_recording(rec, model, args.marker_offset)
    out = {
        "recording": summary(m),
        "missing_frames": rec.missing_frames,
        "dropped_frames": rec.dropped,
        "filled_samples": rec.filled,
    }
    s = out["recording"]
    print(
        f"{args.recording}: {s['frames']} frames over {s['duration']:.2f} s, {rec.n_links} links "
        f"({rec.missing_frames} missing from the {1 / rec.frame_dt:.3g} fps sequence; for missing samples "
        f"{rec.dropped} frames dropped, {rec.filled} samples filled)"
    )
    print(
        f"distance {s['distance']:.3f} m, mean CoM speed {1e3 * s['mean_speed']:.1f} mm/s, "
        f"heading change {s['heading_change_deg']:.1f} deg"
    )
    print("segment curvature mean (1/m): " + ", ".join(f"{x:.2f}" for x in s["kappa_mean"]))
    print("segment curvature amplitude (1/m): " + ", ".join(f"{x:.2f}" for x in s["kappa_amplitude"]))
    sim_m = None
    if args.valves:
        sim_model = _load_model(args.compare) if args.compare else model
        sched = read_schedule(args.valves, model.n_links)
        traj = rollout(sim_model, sched, float(rec.t[-1]), dt=args.dt, record_dt=rec.frame_dt)
        sim_m = measure_trajectory(traj, rec.t)
        res = compare(model, m, sim_m)
        out["comparison"] = res
        _print_residuals(res)
    if args.plots:
        from .plots import plot_all

        for p in plot_all(model, m, sim_m, args.plots):
            print(f"wrote {p}")
    if args.json:
        write_output(args.json, json.dumps(out, indent=2))
    return 0


def build_fit_parser() -> argparse.ArgumentParser:
    """The parser of ``python -m softsnake.tools.fit``."""
    from .fit import COMPLIANT_GROUPS, DEFAULT_GROUPS

    ap = parser(
        "softsnake.tools.fit",
        "Fit friction, actuator constants and per-segment non-uniformities to a marker recording of a "
        "known valve schedule (CMA-ES over batches of simulated candidates, then Gauss-Newton); write the calibrated "
        "model as TOML.",
    )
    _recording_args(ap)
    ap.add_argument("--valves", required=True, help="valve schedule CSV (t,pressure,v0,...)")
    ap.add_argument("--out", type=output_file, required=True, help="calibrated model TOML to write")
    ap.add_argument(
        "--params",
        help=f"comma-separated groups to fit (default: all of {','.join(DEFAULT_GROUPS)}, and for a compliant "
        f"model stiffness; a compliant model can also fit {','.join(COMPLIANT_GROUPS)})",
    )
    r = FIT_RANGES
    ap.add_argument("--popsize", type=r["popsize"], default=16, help="CMA-ES candidates per batch (default 16)")
    ap.add_argument("--generations", type=r["generations"], default=15, help="CMA-ES generations at most (default 15)")
    ap.add_argument(
        "--polish",
        type=r["polish"],
        default=10,
        help="Levenberg-Marquardt evaluations per stage at --dt (default 10; 0: none)",
    )
    ap.add_argument("--dt", type=r["dt"], default=0.01, help="simulation step of the candidates, s (default 0.01)")
    ap.add_argument(
        "--refine-dt",
        type=r["refine_dt"],
        default=0.002,
        help="finer step of the last iterations, s (default 0.002; 0: stay at --dt)",
    )
    ap.add_argument(
        "--refine",
        type=r["refine"],
        default=3,
        help="Levenberg-Marquardt evaluations at --refine-dt (default 3; 0: none)",
    )
    ap.add_argument("--seed", type=r["seed"], default=1, help="seed of CMA-ES")
    ap.add_argument("--threads", type=THREADS, help="threads for the batches (default: all cores)")
    ap.add_argument(
        "--step",
        action="append",
        default=[],
        help="a step test CSV of one held segment (docs/system_identification.md); repeat for several",
    )
    ap.add_argument("--pull", help="a pull test CSV: forces that start the snake sliding along and across its axis")
    ap.add_argument(
        "--bend",
        action="append",
        default=[],
        help="a bend test CSV of one clamped segment under known moments (a compliant model); repeat for several",
    )
    ap.add_argument("--truth", help="the true model TOML of a synthetic recording: print the errors")
    ap.add_argument(
        "--plots", type=output_folder, help="directory for the plots of the recording beside the fitted model"
    )
    ap.add_argument("--report", type=output_file, help="write the fit (values, sd, residuals, timings) as JSON here")
    ap.add_argument("-v", "--verbose", action="store_true", help="print each CMA-ES generation and Gauss-Newton stage")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


@guarded("softsnake.tools.fit")
def fit_main(argv: list[str] | None = None) -> int:
    from .experiments import read_bend_test, read_pull_test, read_step_test
    from .fit import fit_model

    args = build_fit_parser().parse_args(argv)
    model = _load_model(args.model)
    rec = _read(args, model)
    sched = read_schedule(args.valves, model.n_links)
    truth = _load_model(args.truth) if args.truth else None
    steps = [read_step_test(p) for p in args.step]
    pull = read_pull_test(args.pull) if args.pull else None
    bends = [read_bend_test(p) for p in args.bend]
    res = fit_model(
        rec,
        sched,
        model,
        None if args.params is None else [p.strip() for p in args.params.split(",") if p.strip()],
        **keywords_from(
            args,
            "marker_offset", "dt", "popsize", "polish", "refine_dt", "refine", "seed", "verbose",
            max_generations="generations", num_threads="threads",
        ),
        show_progress=not args.no_progress,
        steps=steps,
        pull=pull,
        bends=bends,
    )
    write_output(args.out, res.toml())
    print(res.table(truth))
    print(res.identifiability())
    _print_residuals(res.residuals)
    print(
        f"{res.evaluations} simulations in {res.batches} batches ({res.generations} CMA-ES generations), "
        f"{res.wall_seconds:.1f} s wall ({res.sim_seconds:.1f} s simulating)"
    )
    print(f"wrote {args.out}")
    if args.report:
        write_output(
            args.report,
            json.dumps(
                {
                    "values": res.values,
                    "sd": res.sd,
                    "sd_white": res.sd_white,
                    "correlation": {"names": res.names, "matrix": res.correlation.tolist()},
                    "weak_directions": [
                        {"sd": sd, "description": desc, "direction": d} for sd, desc, d in res.weak_directions()
                    ],
                    "experiments": res.experiments,
                    "pending_step": res.pending_step,
                    "start": res.start,
                    "residuals": res.residuals,
                    "evaluations": res.evaluations,
                    "batches": res.batches,
                    "generations": res.generations,
                    "wall_seconds": res.wall_seconds,
                    "sim_seconds": res.sim_seconds,
                    "history": res.history,
                },
                indent=2,
            )
        )
    if args.plots:
        from .plots import plot_all

        m = measure_recording(rec, model, args.marker_offset)
        step = args.refine_dt if args.refine and args.refine_dt else args.dt
        traj = rollout(res.model, sched, float(rec.t[-1]), dt=step, record_dt=rec.frame_dt)
        for p in plot_all(model, m, measure_trajectory(traj, rec.t), args.plots):
            print(f"wrote {p}")
    return 0
