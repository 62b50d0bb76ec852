"""The metrics of a batch of :class:`~training.episodes.Episodes`: per snake
(:func:`episode_metrics`), summarised over the snakes (:func:`summarise`), and
the score that picks the best model during training (:func:`validation_score`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .episodes import Episodes

__all__ = [
    "SMOOTH_SECONDS",
    "SUMMARY_KEYS",
    "TRAVEL_M",
    "episode_metrics",
    "smooth",
    "summarise",
    "validation_score",
]

#: Length of the Hann window that removes the gait's own oscillation from the CoM
#: and the heading before the metrics are taken, s (its side lobes pass less
#: than 3 % of any oscillation faster than 0.5 Hz).
SMOOTH_SECONDS = 4.0
#: Distance over which drift and lateral deviation are measured, m.
TRAVEL_M = 1.0


def smooth(x: np.ndarray, w: int) -> np.ndarray:
    """Centred Hann-window average along axis 0 over ``w`` samples (renormalised,
    so shorter, at the ends)."""
    if w <= 2:
        return x.astype(float)
    ker = np.hanning(w + 2)[1:-1]
    flat = x.reshape(x.shape[0], -1)
    out = np.empty_like(flat, dtype=float)
    cnt = np.convolve(np.ones(x.shape[0]), ker, mode="same")  # the weights inside the record
    for j in range(flat.shape[1]):
        out[:, j] = np.convolve(flat[:, j], ker, mode="same") / cnt
    return out.reshape(x.shape)


def episode_metrics(ep: Episodes, travel: float = TRAVEL_M) -> list[dict[str, Any]]:
    """Per-snake metrics.

    The CoM and the heading are first smoothed over :data:`SMOOTH_SECONDS`
    (the gait's own oscillation is not drift). ``s(t)`` is the path length of
    the smoothed CoM, ``t1`` the time at which ``s`` reaches ``travel`` (1 m; the
    episode's end if it never does).

    - ``heading_drift_deg_per_m``: ``|heading(t1) - target| / s(t1)``, degrees per
      metre travelled (an open-loop snake circling with radius R drifts 57.3 / R).
    - ``lateral_deviation_m``: ``|offset from the target line|`` when the CoM
      has advanced ``travel`` along the line (or at ``t1`` if it never does).
    - ``speed_mm_s`` / ``speed_bl_s``: ``s(t1) / t1`` (path speed).
    - ``progress_speed_mm_s``: advance along the target line by ``t1``, over ``t1``.
    - ``valve_switches_per_s``: valve toggles (all valves, from the closed
      start) per second of the whole episode.
    - ``mean_abs_heading_error_deg``: mean ``|heading - target|`` up to ``t1``.
    - goal task: ``success`` (a goal reached), ``time_to_goal_s``.
    """
    dt = ep.control_period
    w = max(1, int(round(SMOOTH_SECONDS / dt)))
    com = smooth(ep.com, w)
    head = smooth(ep.heading, w)
    rel = com - ep.origin[None]
    u = np.stack([np.cos(ep.target_heading), np.sin(ep.target_heading)], -1)  # (B, 2)
    along = np.einsum("tbc,bc->tb", rel, u)
    lateral = rel[..., 1] * u[None, :, 0] - rel[..., 0] * u[None, :, 1]
    stride = max(1, int(round(0.25 / dt)))
    idx = np.arange(0, len(ep.t), stride)
    if idx[-1] != len(ep.t) - 1:
        idx = np.append(idx, len(ep.t) - 1)
    seg = np.linalg.norm(np.diff(com[idx], axis=0), axis=-1)  # (K-1, B)
    s_coarse = np.concatenate([np.zeros((1, seg.shape[1])), np.cumsum(seg, axis=0)])
    duration = ep.t[-1]
    toggles = np.abs(np.diff(ep.valves.astype(np.int16), axis=0)).sum(axis=(0, 2))
    out = []
    for i in range(com.shape[1]):
        s = np.interp(ep.t, ep.t[idx], s_coarse[:, i])
        reached = s[-1] >= travel
        k1 = int(np.argmax(s >= travel)) if reached else len(s) - 1
        k1 = max(k1, 1)
        err = head[: k1 + 1, i] - ep.target_heading[i]
        path = max(s[k1], 1e-9)
        drift = abs(math.degrees(err[-1])) / path
        line_hit = np.flatnonzero(along[:, i] >= travel)
        k_lat = int(line_hit[0]) if len(line_hit) else k1
        m: dict[str, Any] = {
            "seed": ep.seeds[i],
            "heading_drift_deg_per_m": drift,
            "lateral_deviation_m": abs(float(lateral[k_lat, i])),
            "speed_mm_s": 1e3 * path / ep.t[k1],
            "speed_bl_s": path / ep.t[k1] / ep.body_length,
            "progress_speed_mm_s": 1e3 * float(along[k1, i]) / ep.t[k1],
            "valve_switches_per_s": float(toggles[i]) / duration,
            "mean_abs_heading_error_deg": float(np.degrees(np.mean(np.abs(err)))),
            "time_to_1m_s": float(ep.t[k1]) if reached else float("nan"),
            "travelled_1m": bool(reached),
            "reached_1m_along_line": bool(len(line_hit) > 0),
            "return": float(ep.reward[i]),
        }
        if ep.task == "goal":
            times = ep.goal_times[i]
            m["success"] = bool(times)
            m["time_to_goal_s"] = float(times[0]) if times else float("nan")
            m["goals_reached"] = len(times)
        out.append(m)
    return out


SUMMARY_KEYS = (
    "heading_drift_deg_per_m",
    "lateral_deviation_m",
    "speed_mm_s",
    "speed_bl_s",
    "progress_speed_mm_s",
    "valve_switches_per_s",
    "mean_abs_heading_error_deg",
    "time_to_1m_s",
    "return",
)


def summarise(rows: list[dict[str, Any]], task: str = "straight") -> dict[str, Any]:
    """Mean, spread (standard deviation), median, min and max of each metric over
    the snakes (NaNs, such as the time to 1 m of a snake that never got there,
    are left out and counted)."""
    out: dict[str, Any] = {"episodes": len(rows)}
    for key in SUMMARY_KEYS:
        x = np.array([r[key] for r in rows], float)
        ok = x[np.isfinite(x)]
        out[key] = {
            "mean": float(ok.mean()) if len(ok) else float("nan"),
            "std": float(ok.std()) if len(ok) else float("nan"),
            "median": float(np.median(ok)) if len(ok) else float("nan"),
            "min": float(ok.min()) if len(ok) else float("nan"),
            "max": float(ok.max()) if len(ok) else float("nan"),
            "n": int(len(ok)),
        }
    out["travelled_1m_fraction"] = float(np.mean([r["travelled_1m"] for r in rows]))
    if task == "goal":
        succ = np.array([r["success"] for r in rows], float)
        out["success_rate"] = {"mean": float(succ.mean()), "std": float(succ.std()), "n": len(rows)}
        times = np.array([r["time_to_goal_s"] for r in rows], float)
        ok = times[np.isfinite(times)]
        out["time_to_goal_s"] = {
            "mean": float(ok.mean()) if len(ok) else float("nan"),
            "std": float(ok.std()) if len(ok) else float("nan"),
            "n": int(len(ok)),
        }
    return out


def validation_score(row: dict[str, float], task: str) -> float:
    """Lower is better: for ``straight``, drift (deg/m) + 20 x lateral (m) minus
    speed / 10 (mm/s); for ``speed`` minus speed; for ``goal`` minus success."""
    if task == "speed":
        return -row["speed_mm_s"]
    if task == "goal":
        return -row.get("success_rate", 0.0) * 100 + row["drift_deg_per_m"]
    return row["drift_deg_per_m"] + 20.0 * row["lateral_m"] - 0.1 * row["speed_mm_s"]
