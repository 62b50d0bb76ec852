"""The written results of an evaluation: the targets a trained policy is held
to (:func:`check_targets`), the tables (``summary.md``, ``summary.csv``,
``per_snake.csv``) and ``report.md``."""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from .baselines import BASELINE_NAMES
from .plots import GIF_SPEEDUP

__all__ = ["TABLE", "check_targets", "json_default", "write_report", "write_tables"]

#: The metrics of the contract, in table order: (key, header, scale, format).
TABLE = [
    ("heading_drift_deg_per_m", "heading drift (deg/m)", 1.0, "{:.2f}"),
    ("lateral_deviation_m", "lateral deviation after 1 m (mm)", 1e3, "{:.0f}"),
    ("speed_mm_s", "speed (mm/s)", 1.0, "{:.1f}"),
    ("speed_bl_s", "speed (body lengths/s)", 1.0, "{:.3f}"),
    ("progress_speed_mm_s", "speed along the target line (mm/s)", 1.0, "{:.1f}"),
    ("valve_switches_per_s", "valve switches per s", 1.0, "{:.1f}"),
    ("mean_abs_heading_error_deg", "mean abs heading error (deg)", 1.0, "{:.1f}"),
]


def check_targets(results: dict[str, Any], task: str) -> dict[str, Any]:
    """The targets of each trained policy on the straight task, when both
    baselines ran: drift at most 3 deg/m, at least as fast as the open-loop gait,
    faster than the heading controller and drifting no more than it."""
    if task != "straight" or not all(b in results for b in BASELINE_NAMES):
        return {}
    ol, hc = results["open-loop"], results["heading-controller"]
    out = {}
    for label, r in results.items():
        if label in BASELINE_NAMES:
            continue
        d, v = r["heading_drift_deg_per_m"]["mean"], r["speed_mm_s"]["mean"]
        out[label] = {
            "drift_at_most_3_deg_per_m": bool(d <= 3.0),
            "at_least_as_fast_as_open_loop": bool(v >= ol["speed_mm_s"]["mean"]),
            "faster_than_heading_controller": bool(v > hc["speed_mm_s"]["mean"]),
            "drift_at_most_heading_controller": bool(d <= hc["heading_drift_deg_per_m"]["mean"]),
            "drift_deg_per_m": d,
            "speed_mm_s": v,
            "open_loop_speed_mm_s": ol["speed_mm_s"]["mean"],
            "heading_controller_speed_mm_s": hc["speed_mm_s"]["mean"],
            "heading_controller_drift_deg_per_m": hc["heading_drift_deg_per_m"]["mean"],
        }
    return out


def write_tables(out: Path, summary: dict[str, Any], per_snake: list[dict[str, Any]]) -> None:
    """``summary.md`` and ``summary.csv`` (a row per policy) and ``per_snake.csv``."""
    task = summary["task"]
    cols = list(TABLE)
    header = ["policy"] + [h for _, h, _, _ in cols[:1]] + ["drift median (deg/m)"]
    header += [h for _, h, _, _ in cols[1:]] + ["travelled 1 m"]
    if task == "goal":
        header += ["success rate", "time to goal (s)"]
    lines = [
        f"# Evaluation: {task}, {summary['episodes']} held-out randomised snakes "
        f"(seeds {summary['seeds'][0]}-{summary['seeds'][1]}), {summary['episode_seconds']:.0f} s episodes",
        "",
        "Mean +- standard deviation over the snakes.",
        "",
        "| " + " | ".join(header) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
    ]
    csv_rows = []
    for label, r in summary["policies"].items():
        cells = [r["name"]]
        row: dict[str, Any] = {"policy": label, "name": r["name"]}
        for key, _, scale, fmt in cols:
            m, s = r[key]["mean"] * scale, r[key]["std"] * scale
            cells.append(f"{fmt.format(m)} +- {fmt.format(s)}")
            row[f"{key}_mean"], row[f"{key}_std"] = r[key]["mean"], r[key]["std"]
            if key == "heading_drift_deg_per_m":
                cells.append(fmt.format(r[key]["median"]))
                row[f"{key}_median"] = r[key]["median"]
        cells.append(f"{100 * r['travelled_1m_fraction']:.0f} %")
        row["travelled_1m_fraction"] = r["travelled_1m_fraction"]
        if task == "goal":
            cells.append(f"{100 * r['success_rate']['mean']:.0f} %")
            cells.append(f"{r['time_to_goal_s']['mean']:.1f}")
            row["success_rate"] = r["success_rate"]["mean"]
            row["time_to_goal_s_mean"] = r["time_to_goal_s"]["mean"]
        lines.append("| " + " | ".join(cells) + " |")
        csv_rows.append(row)
    if summary.get("targets"):
        lines += ["", "## Targets of the trained policies", ""]
        for label, t in summary["targets"].items():
            lines += [
                f"- {summary['policies'][label]['name']}: drift {t['drift_deg_per_m']:.2f} deg/m "
                f"(<= 3: {'yes' if t['drift_at_most_3_deg_per_m'] else 'no'}); "
                f"speed {t['speed_mm_s']:.1f} mm/s vs open loop {t['open_loop_speed_mm_s']:.1f} "
                f"({'yes' if t['at_least_as_fast_as_open_loop'] else 'no'}) and heading controller "
                f"{t['heading_controller_speed_mm_s']:.1f} ({'yes' if t['faster_than_heading_controller'] else 'no'}); "
                f"drift <= heading controller's {t['heading_controller_drift_deg_per_m']:.2f}: "
                f"{'yes' if t['drift_at_most_heading_controller'] else 'no'}"
            ]
    lines += ["", summary["metrics_note"], ""]
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    with open(out / "summary.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(csv_rows[0]))
        w.writeheader()
        w.writerows(csv_rows)
    with open(out / "per_snake.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(per_snake[0]))
        w.writeheader()
        w.writerows(per_snake)


def write_report(out: Path, summary: dict[str, Any], pols: dict[str, Any], gif: bool, plots: bool, curve: bool) -> Path:
    """``report.md``: the table, the targets, how each policy came about, the plots."""
    table = (out / "summary.md").read_text().splitlines()
    lines = [
        f"# Gait policies on held-out randomised snakes ({summary['task']})",
        "",
        f"Written by `python -m training.evaluate` on {time.strftime('%Y-%m-%d %H:%M:%S')}.",
        "",
        *table[2:],
        "",
        "## The policies",
        "",
    ]
    bl = summary["baselines"]
    for label, r in summary["policies"].items():
        if label == "open-loop":
            lines.append(
                f"- **{r['name']}**: the paper's square-wave valve gait at {bl['open_loop_frequency_hz']:.3g} Hz, the "
                "fastest frequency at 3.75 psi on the nominal snake (`training/baselines.json`)."
            )
        elif label == "heading-controller":
            hc = bl["heading_controller"]
            lines.append(
                f"- **{r['name']}**: the same gait with a duty shift b = kp e + kd de/dt (clipped to "
                f"+-{hc['bias_max']}) on the heading error towards the line-of-sight heading "
                f"(kp = {hc['kp']}, kd = {hc['kd']}, LOS distance {hc['los_delta']} m, filter {hc['filter_tau']} s),"
                " tuned on the tuning seeds 9000+."
            )
        else:
            run = r.get("run") or {}
            frac = run.get("env_time_fraction")
            config = Path(str(run.get("config_path") or "")).name or "unknown"
            lines.append(
                f"- **{r['name']}**: PPO trained by `python -m training.train` with the config `{config}`, "
                f"{run.get('env_steps')} environment steps in {float(run.get('wall_time_s') or 0):.0f} s "
                f"(environment step {100 * float(frac or 0):.1f} % of the training wall time)."
            )
    lines.append("")
    if plots:
        lines += [
            "## Trajectories",
            "",
            "![](trajectories.png)",
            "",
            "## Heading against time (the paper's Fig. 16)",
            "",
            "![](heading.png)",
            "",
            "## Segment curvatures (Figs. 10-12)",
            "",
            "![](curvatures.png)",
            "",
        ]
    if gif:
        lines += [f"## The gaits (held-out snake 0, {GIF_SPEEDUP:g} times real time)", ""]
        lines += [f"- {r['name']}: ![]({r['gif']})" for r in summary["policies"].values() if r.get("gif")]
        lines.append("")
    if curve:
        lines += ["## Learning curve", "", "![](learning_curve.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def json_default(x: Any) -> Any:
    """``json.dumps``' ``default``: numpy scalars as numbers, non-finite floats as null, the rest as text."""
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)
