"""The paper's measurements on marker recordings and on simulations.

- segment curvature per frame: Algorithm 1 (``curvatures``);
- the arc shape of each segment: Algorithm 2 (``body_shapes``);
- CoM position (the mean of the link centres) and velocity, the slope of a
  moving line fit over +-5 frames (the paper's 15 fps video; ``com_velocity``);
- heading (mean link angle) and tail angle (the last link's angle, Fig. 16);
- the shape RMS between two bodies in the CoM frame with zero mean heading
  (Figs. 13-14; ``shape_rms``).

A recording is first checked against the model's size (``check_scale``): its
markers must span 0.5 to 2 times the model's body in every frame (else it is in
other units, not of this snake, or mistracked: refused with the measured length
and the units it looks like), and a mean CoM speed above one body length per
second (several times the fastest gait of this snake) is warned of.

Run as ``python -m softsnake.tools.measure RECORDING.csv --model MODEL.toml``
(``--help`` for the options) to print the measurements and plot them.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ..._core import SnakeModel, Trajectory, body_outline, segment_curvatures
from ..recording import UNITS, Recording

#: Half window of the paper's moving line fit for the CoM velocity, frames.
HALF_WINDOW = 5
#: The length the markers of a frame may span, head to tail, as a multiple of the
#: model's (``marker_span``): outside, the recording is in other units, of another
#: snake, or the frame is mistracked.
SPAN_RANGE = (0.5, 2.0)
#: The fastest mean CoM speed a recording may show without a warning, body lengths
#: per second: about four times the fastest gait of the paper's robot (56 mm/s,
#: 0.23 body lengths/s, at 5 psi in the Fig. 17 sweep of docs/benchmarks.md).
MAX_SPEED = 1.0


@dataclass
class Measurements:
    """Per-frame measurements of one body (recorded or simulated), all (T, ...)."""

    t: np.ndarray
    theta: np.ndarray  # link angles, rad, unwrapped in time (T, N)
    centres: np.ndarray  # link centres, m (T, N, 2)
    kappa: np.ndarray  # segment curvatures, 1/m (T, N-1)
    com: np.ndarray  # (T, 2), m
    com_vel: np.ndarray  # (T, 2), m/s (moving line fit)
    heading: np.ndarray  # mean link angle, rad (T,)
    tail_angle: np.ndarray  # angle of the last link, rad (T,) (Fig. 16)

    @property
    def speed(self) -> np.ndarray:
        """CoM speed, m/s (Fig. 15)."""
        return np.linalg.norm(self.com_vel, axis=1)

    def distance(self) -> float:
        """Distance travelled, m: the CoM speed (moving line fit) integrated over
        time. (The summed frame-to-frame steps would add the marker noise.)"""
        s = self.speed
        return float(np.sum(0.5 * (s[1:] + s[:-1]) * np.diff(self.t)))


def link_frames(markers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Link angles (T, N), unwrapped in time, and centres (T, N, 2) from markers (T, 2N, 2).

    A link's angle is the direction from its tail-side to its head-side marker;
    its centre the midpoint of the two (the markers sit symmetric about it).
    """
    m = np.asarray(markers, dtype=float)
    a, b = m[:, 0::2], m[:, 1::2]
    d = a - b
    theta = np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=0)
    return theta, 0.5 * (a + b)


def chain_markers(model: SnakeModel, r1: np.ndarray, theta: np.ndarray, marker_offset: float) -> np.ndarray:
    """Markers (T, 2N, 2) of the constant-curvature chain (Eq. 1-4) with head link
    centre ``r1`` (T, 2) and link angles ``theta`` (T, N)."""
    return markers_of(model, theta, chain_centres(model, r1, theta), marker_offset)


def chain_centres(model: SnakeModel, r1: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Link centres (T, N, 2) of the chain: ``r_{i+1} = r_i - l1 u(theta_i) - c_i -
    l1 u(theta_{i+1})`` with the arc chord ``c_i = l2 sinc(l2 kappa_i / 2)
    u((theta_i + theta_{i+1}) / 2)``, ``kappa_i = (theta_i - theta_{i+1}) / l2``."""
    l1, l2 = model.l1, model.l2
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    half = 0.5 * (theta[:, :-1] - theta[:, 1:])
    mid = 0.5 * (theta[:, :-1] + theta[:, 1:])
    chord = (l2 * np.sinc(half / np.pi))[..., None] * np.stack([np.cos(mid), np.sin(mid)], axis=-1)
    steps = -l1 * u[:, :-1] - chord - l1 * u[:, 1:]
    return np.concatenate([r1[:, None, :], r1[:, None, :] + np.cumsum(steps, axis=1)], axis=1)


def fit_poses(
    model: SnakeModel, markers: np.ndarray, marker_offset: float, iterations: int = 6
) -> tuple[np.ndarray, np.ndarray]:
    """Link angles (T, N) and centres (T, N, 2) that best explain all 2N markers
    of each frame under the constant-curvature kinematics (Gauss-Newton per
    frame, started from each link's own marker pair). A link's angle from its
    own two markers alone rests on a baseline of ``2 marker_offset``; the chain
    ties every link to its neighbours, which makes the heading and the shape in
    the CoM frame several times less noisy."""
    m = np.asarray(markers, dtype=float)
    theta, centres = link_frames(m)
    x = np.concatenate([centres[:, 0, :], theta], axis=1)  # (T, N + 2)
    n = theta.shape[1]
    target = m.reshape(len(m), -1)

    def resid(x: np.ndarray) -> np.ndarray:
        return chain_markers(model, x[:, :2], x[:, 2:], marker_offset).reshape(len(x), -1) - target

    eps = 1e-7
    for _ in range(iterations):
        r = resid(x)
        jac = np.empty((len(x), r.shape[1], n + 2))
        for c in range(n + 2):
            xp = x.copy()
            xp[:, c] += eps
            jac[:, :, c] = (resid(xp) - r) / eps
        jtj = np.einsum("tki,tkj->tij", jac, jac)
        jtr = np.einsum("tki,tk->ti", jac, r)
        x = x - np.linalg.solve(jtj, jtr[..., None])[..., 0]
    theta = np.unwrap(x[:, 2:], axis=0)
    return theta, chain_centres(model, x[:, :2], theta)


def curvatures(markers: np.ndarray, l2: float) -> np.ndarray:
    """Algorithm 1 on every frame: segment curvatures (T, N-1), 1/m (see ``softsnake.segment_curvatures``)."""
    return segment_curvatures(np.ascontiguousarray(markers, dtype=float), float(l2))


def com_velocity(t: np.ndarray, com: np.ndarray, half_window: int = HALF_WINDOW) -> np.ndarray:
    """CoM velocity (T, 2): the slope of the least-squares line through the
    frames within +-``half_window`` frames of each frame (fewer at the ends),
    using each frame's own time, so dropped frames do not bias it."""
    t = np.asarray(t, dtype=float)
    com = np.asarray(com, dtype=float)
    n = len(t)
    out = np.empty((n, com.shape[1]))
    for k in range(n):
        lo, hi = max(0, k - half_window), min(n, k + half_window + 1)
        tt = t[lo:hi] - t[lo:hi].mean()
        den = float(tt @ tt)
        out[k] = (tt @ (com[lo:hi] - com[lo:hi].mean(axis=0))) / den if den > 0 else 0.0
    return out


def _from_frames(t, theta, centres, kappa, half_window) -> Measurements:
    com = centres.mean(axis=1)
    return Measurements(
        t=np.asarray(t, dtype=float),
        theta=theta,
        centres=centres,
        kappa=kappa,
        com=com,
        com_vel=com_velocity(t, com, half_window),
        heading=theta.mean(axis=1),
        tail_angle=theta[:, -1],
    )


def marker_offset_of(model: SnakeModel, marker_offset: float | None) -> float:
    """The distance of each marker from its link centre, m (default: l1, the ends of the rigid link)."""
    d = model.l1 if marker_offset is None else float(marker_offset)
    if not (np.isfinite(d) and d > 0):
        raise ValueError(
            f"invalid value for `marker_offset`: {d} (allowed: > 0 m; the model's l1 is {model.l1}, "
            "so give the markers' distance from the link centre)"
        )
    return d


def marker_span(model: SnakeModel, marker_offset: float) -> float:
    """The length of the polyline through the 2 N markers of the straight body,
    head to tail, m: ``2 N d`` along the links and ``|l2 + 2 (l1 - d)|`` across
    each segment (``d`` the marker offset; the body length for ``d = l1``)."""
    n, d = model.n_links, marker_offset
    return 2 * n * d + (n - 1) * abs(model.l2 + 2 * (model.l1 - d))


def _looks_like(rec: Recording, ratio: float) -> str:
    """What the units of a recording whose span is ``ratio`` times the model's look
    like: the hint of ``check_scale``'s error."""
    units = rec.meta.get("units", "m")
    if ratio == 0.0:
        return "the markers sit at one point, which no snake does: check how the file was written"
    if units == "px":
        return "check the scale (metres per pixel, --scale)"
    lo, hi = SPAN_RANGE
    for name, f in UNITS.items():
        if f is not None and name != units and lo <= ratio * f / UNITS[units] <= hi:
            return f"the data looks like {name}, not {units}: read it with units='{name}' (--units {name})"
    return f"the data is not in {units} of this model's snake: check the units and the model"


def check_scale(rec: Recording, model: SnakeModel, marker_offset: float) -> np.ndarray:
    """Refuses (``ValueError``) a recording that is not of the model's size: the
    median over its frames of the markers' span (the polyline through them, head to
    tail), then each frame's, must be within ``SPAN_RANGE`` times the straight
    body's (``marker_span``). Returns the spans (T,), m."""
    spans = np.linalg.norm(np.diff(rec.markers, axis=1), axis=2).sum(axis=1)
    ratio = spans / marker_span(model, marker_offset)
    lo, hi = SPAN_RANGE
    source = rec.source or "the recording"
    allowed = f"allowed: {lo:g} to {hi:g} times the model's {marker_span(model, marker_offset):.4g} m"
    median = float(np.median(ratio))
    if not lo <= median <= hi:
        raise ValueError(
            f"{source}: the markers span {float(np.median(spans)):.4g} m head to tail (the median over the frames), "
            f"{median:.3g} times the model's body ({allowed}): {_looks_like(rec, median)}"
        )
    bad = np.flatnonzero((ratio < lo) | (ratio > hi))
    if bad.size:
        f = int(bad[0])
        raise ValueError(
            f"{source}: frame {f} (t = {rec.t[f]:.6g} s) and {bad.size - 1} more: the markers span {spans[f]:.4g} m "
            f"head to tail ({allowed}): mistracked markers? mark them missing (empty fields) and read with "
            "missing='drop' or 'interpolate'"
        )
    return spans


def _check_speed(rec: Recording, model: SnakeModel, m: Measurements) -> None:
    """Warns when the mean CoM speed exceeds ``MAX_SPEED`` body lengths per second."""
    speed = float(m.speed.mean())
    if speed > MAX_SPEED * model.body_length:
        warnings.warn(
            f"{rec.source or 'the recording'}: the mean CoM speed is {speed:.4g} m/s = "
            f"{speed / model.body_length:.3g} body lengths per second, faster than this snake crawls (at most "
            f"{MAX_SPEED:g} expected): are the times in seconds and the positions in {rec.meta.get('units', 'm')}?",
            stacklevel=3,
        )


def measure_recording(
    rec: Recording, model: SnakeModel, marker_offset: float | None = None, half_window: int = HALF_WINDOW
) -> Measurements:
    """All measurements of a recording. Curvatures by Algorithm 1 (each
    segment from the marker pairs at its two ends, as in the paper); link angles,
    centres, CoM and heading from all markers together (``fit_poses``).
    ``model`` gives l1, l2; ``marker_offset`` the markers' distance from their
    link centre (default l1). The recording is first checked against the model's
    size (``check_scale``, an error) and speed (a warning)."""
    if rec.n_links != model.n_links:
        raise ValueError(f"the recording has {rec.n_links} links, the model {model.n_links}")
    d = marker_offset_of(model, marker_offset)
    check_scale(rec, model, d)
    theta, centres = fit_poses(model, rec.markers, d)
    m = _from_frames(rec.t, theta, centres, curvatures(rec.markers, model.l2), half_window)
    _check_speed(rec, model, m)
    return m


def measure_trajectory(traj: Trajectory, t: np.ndarray | None = None, half_window: int = HALF_WINDOW) -> Measurements:
    """The same measurements of a simulation, sampled at the times ``t``
    (default: its records) by linear interpolation; the velocity by the same
    moving line fit as a recording's, so both are filtered alike."""
    if t is None:
        t = traj.t
    t = np.asarray(t, dtype=float)

    def at(x: np.ndarray) -> np.ndarray:
        flat = x.reshape(len(traj.t), -1)
        out = np.stack([np.interp(t, traj.t, flat[:, c]) for c in range(flat.shape[1])], axis=1)
        return out.reshape((len(t),) + x.shape[1:])

    theta = at(np.unwrap(traj.theta, axis=0))
    return _from_frames(t, theta, at(traj.links), at(traj.kappa), half_window)


def markers_of(model: SnakeModel, theta: np.ndarray, centres: np.ndarray, marker_offset: float) -> np.ndarray:
    """The 2 N marker positions (T, 2N, 2) of bodies with link angles (T, N) and
    centres (T, N, 2): ``centre +- marker_offset u(theta)`` (head side first)."""
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    out = np.empty((theta.shape[0], 2 * model.n_links, 2))
    out[:, 0::2] = centres + marker_offset * u
    out[:, 1::2] = centres - marker_offset * u
    return out


def body_shapes(model: SnakeModel, m: Measurements, samples: int = 8) -> np.ndarray:
    """Algorithm 2 on every frame: the body's centre line (T, M, 2) from head to
    tail, rigid links straight and each soft segment its constant-curvature arc."""
    return np.stack([body_outline(model, m.theta[k], m.centres[k], m.kappa[k], samples) for k in range(len(m.t))])


def in_com_frame(shapes: np.ndarray, com: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Shapes (T, M, 2) moved to the CoM and turned to zero mean heading (Fig. 13)."""
    c, s = np.cos(-heading), np.sin(-heading)
    d = shapes - com[:, None, :]
    return np.stack(
        [c[:, None] * d[..., 0] - s[:, None] * d[..., 1], s[:, None] * d[..., 0] + c[:, None] * d[..., 1]], axis=-1
    )


def shape_rms(model: SnakeModel, a: Measurements, b: Measurements, samples: int = 8) -> np.ndarray:
    """Per-frame RMS distance (m) between the bodies of ``a`` and ``b`` (same
    frames), point for point along their Algorithm 2 centre lines, each in its own
    CoM frame with zero mean heading (Fig. 14)."""
    if len(a.t) != len(b.t):
        raise ValueError(f"shape_rms needs the same frames, got {len(a.t)} and {len(b.t)}")
    sa = in_com_frame(body_shapes(model, a, samples), a.com, a.heading)
    sb = in_com_frame(body_shapes(model, b, samples), b.com, b.heading)
    return np.sqrt(((sa - sb) ** 2).sum(axis=-1).mean(axis=-1))


def align_path(target: np.ndarray, path: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rigid motion (rotation R, translation c) that best maps ``path`` (T, 2)
    onto ``target`` (T, 2) in least squares (Kabsch); returns (R, c, aligned)."""
    mt, mp = target.mean(axis=0), path.mean(axis=0)
    h = (path - mp).T @ (target - mt)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    c = mt - r @ mp
    return r, c, path @ r.T + c


def compare(model: SnakeModel, rec: Measurements, sim: Measurements, samples: int = 8) -> dict[str, float]:
    """Residuals of a simulation against a recording on the same frames: the
    curvature RMS (1/m), the CoM path error after the best rigid alignment of the
    two paths (the recording's frame is the camera's), final and largest, also as
    a fraction of the recorded distance, and the shape RMS (Fig. 14), also as a
    fraction of the body length."""
    _, _, aligned = align_path(rec.com, sim.com)
    err = np.linalg.norm(aligned - rec.com, axis=1)
    dist = rec.distance()
    rms = shape_rms(model, rec, sim, samples)
    return {
        "curvature_rms": float(np.sqrt(np.mean((rec.kappa - sim.kappa) ** 2))),
        "distance": dist,
        "distance_sim": sim.distance(),
        "com_error_final": float(err[-1]),
        "com_error_max": float(err.max()),
        "com_error_max_frac": float(err.max() / dist) if dist > 0 else float("nan"),
        "shape_rms_mean": float(rms.mean()),
        "shape_rms_frac": float(rms.mean() / model.body_length),
        "speed_rec": float(rec.speed.mean()),
        "speed_sim": float(sim.speed.mean()),
    }


def summary(m: Measurements) -> dict[str, float]:
    """A few numbers of one body's motion."""
    return {
        "duration": float(m.t[-1] - m.t[0]),
        "frames": len(m.t),
        "distance": m.distance(),
        "mean_speed": float(m.speed.mean()),
        "heading_change_deg": float(np.degrees(m.heading[-1] - m.heading[0])),
        "kappa_mean": [float(x) for x in m.kappa.mean(axis=0)],
        "kappa_amplitude": [
            float(x) for x in 0.5 * (np.percentile(m.kappa, 95, axis=0) - np.percentile(m.kappa, 5, axis=0))
        ],
    }
