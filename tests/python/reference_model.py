"""Slow, independent reference implementation of the planar soft-snake model.

This module re-implements the curvature-driven ("prescribed-curvature") body
dynamics of ``docs/model.md`` (sections 1-3) with numpy + scipy only. It is
meant to cross-check the fast core, so it deliberately uses a *different*
formulation from the obvious one:

* The ODE state is ``(p, psi, P, L)``: CoM position, heading, linear momentum
  ``P = N m p_dot`` and angular momentum about the CoM
  ``L = sum_i (J theta_dot_i + m rho_i x rho_dot_i)``. Their rates are the
  external (friction) force and moment: ``dP/dt = sum_i f_i``,
  ``dL/dt = sum_i rho_i x f_i``. Internal actuator forces and moments cancel.
* ``psi_dot`` is recovered from ``L`` (which is affine in ``psi_dot``):
  ``L = I(kappa) psi_dot + L_shape``, ``I = N J + m sum_i |rho_i|^2``.
* The shape velocities (``theta_dot`` and ``rho_dot`` at ``psi_dot = 0``) are
  obtained with the complex-step method: the kinematics is evaluated at the
  complex time ``t + i h`` (``h = 1e-30``), so that ``Re`` gives the value and
  ``Im / h`` the exact (to round-off) time derivative. No hand-derived chain
  rules, no second derivatives of the kinematics.

Units: SI throughout (m, kg, kg m^2, s, rad, 1/m for curvature, m/s^2 for
gravity, m/s for the friction regularisation ``friction_eps``).

Conventions (docs/model.md):

* link 1 is the head, ``u(a) = (cos a, sin a)`` points from tail to head;
* ``kappa_i = (theta_i - theta_{i+1}) / l2``, i = 1..N-1;
* ``theta_i = psi + s_i - mean(s)``, ``s_i = l2 * sum_{j >= i} kappa_j``;
* link centres ``r_{i+1} = r_i - l1 u(theta_i) - c_i - l1 u(theta_{i+1})``,
  chord ``c_i = l2 sinc(l2 kappa_i / 2) u((theta_i + theta_{i+1}) / 2)``;
* CoM ``p = mean(r_i)`` (equal masses), heading ``psi = mean(theta_i)``;
* tanh friction at each link centre,
  ``f_i = -m g (mu_t tanh(v_t / eps) t_i + mu_n tanh(v_n / eps) n_i)``,
  ``t_i = u(theta_i)``, ``n_i = u(theta_i + pi / 2)``;
* initial state: gait shape at t = 0, CoM at origin, psi = 0, CoM velocity 0,
  heading rate 0 (so the initial ``L`` is the shape part ``L_shape(0)``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

#: Complex-step size. Any tiny value works: there is no subtractive
#: cancellation, the derivative is ``Im(f(t + i h)) / h``.
COMPLEX_STEP = 1e-30

# Below this |x| the series of sin(x)/x is used (truncation error ~ x^10/4e7).
_SINC_SERIES_LIMIT = 1e-2


# ---------------------------------------------------------------------------
# Elementary helpers
# ---------------------------------------------------------------------------


def sinc(x):
    """Unnormalised ``sin(x) / x``, safe at 0, real or complex (analytic).

    Uses a Taylor series for ``|x| < 1e-2`` so that it stays analytic (and hence
    usable with the complex-step method) on both branches.
    """
    x = np.asarray(x)
    small = np.abs(x) < _SINC_SERIES_LIMIT
    x_safe = np.where(small, 1.0, x)
    x2 = x * x
    series = 1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0)))
    return np.where(small, series, np.sin(x_safe) / x_safe)


def _u(a):
    """Unit vector(s) ``(cos a, sin a)``, shape ``a.shape + (2,)``."""
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _cross(a, b):
    """z-component of the planar cross product ``a x b`` (last axis = xy)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _perp(a):
    """``e_z x a``: rotate planar vectors by +90 degrees."""
    return np.stack([-a[..., 1], a[..., 0]], axis=-1)


# ---------------------------------------------------------------------------
# Gait
# ---------------------------------------------------------------------------


def _per_segment(value, n_seg: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n_seg, float(arr))
    if arr.shape != (n_seg,):
        raise ValueError(
            f"gait '{name}' must be a scalar or have {n_seg} entries, got {arr.shape}"
        )
    return arr


class SerpentineGait:
    """Prescribed serpentine curvatures, parameters parsed once.

    ``kappa_i(t) = bias_i + amplitude * amplitude_scale_i * sin(omega t - (i-1) delta + phase_i)``
    in 1/m, i = 1..N-1 (segment 1 is right behind the head, between links 1 and 2).
    """

    def __init__(self, gait: dict[str, Any], n_links: int):
        kind = gait.get("kind", "serpentine")
        if kind != "serpentine":
            raise ValueError(f"unsupported gait kind {kind!r}")
        n_seg = n_links - 1
        self.bias = _per_segment(gait.get("bias", 0.0), n_seg, "bias")
        phase = _per_segment(gait.get("phase", 0.0), n_seg, "phase")
        scale = _per_segment(gait.get("amplitude_scale", 1.0), n_seg, "amplitude_scale")
        self.amp = _per_segment(gait["amplitude"], n_seg, "amplitude") * scale
        self.omega = float(gait["omega"])
        # Phase of segment i at t = 0: -(i-1) delta + phase_i.
        self.phase0 = phase - np.arange(n_seg) * float(gait["delta"])

    def __call__(self, t):
        """Curvatures (N-1,) at time t (real, or complex for complex-step)."""
        return self.bias + self.amp * np.sin(self.omega * t + self.phase0)


def gait_curvature(gait: dict[str, Any], n_links: int, t):
    """Prescribed curvatures ``kappa_i(t)`` (N-1,), in 1/m; see :class:`SerpentineGait`."""
    return SerpentineGait(gait, n_links)(t)


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------


def kinematics(model: dict[str, Any], psi, p, kappa):
    """Link angles and link centres from heading, CoM and curvatures.

    Parameters
    ----------
    model : dict with at least ``n_links``, ``l1`` (half link length, m) and
        ``l2`` (segment arc length, m).
    psi : heading (mean link angle), rad.
    p : CoM position (2,), m.
    kappa : curvatures (N-1,), 1/m. May be complex (complex-step).

    Returns
    -------
    theta : (N,) link angles, rad (``theta[0]`` is the head).
    links : (N, 2) link centres, m; their mean equals ``p``.
    """
    n = int(model["n_links"])
    l1 = float(model["l1"])
    l2 = float(model["l2"])
    kappa = np.asarray(kappa)
    if kappa.shape != (n - 1,):
        raise ValueError(f"kappa must have {n - 1} entries, got {kappa.shape}")
    # s_i = l2 * sum_{j >= i} kappa_j, with s_N = 0.
    s = np.zeros(n, dtype=np.result_type(kappa, float))
    s[:-1] = l2 * np.cumsum(kappa[::-1])[::-1]
    theta = psi + s - s.sum() / n
    mid = 0.5 * (theta[:-1] + theta[1:])
    chord_len = l2 * sinc(0.5 * l2 * kappa)
    c, sn = np.cos(theta), np.sin(theta)
    # r_{i+1} - r_i = -l1 u(theta_i) - c_i - l1 u(theta_{i+1})
    dx = -l1 * (c[:-1] + c[1:]) - chord_len * np.cos(mid)
    dy = -l1 * (sn[:-1] + sn[1:]) - chord_len * np.sin(mid)
    links = np.zeros((n, 2), dtype=dx.dtype)
    links[1:, 0] = np.cumsum(dx)
    links[1:, 1] = np.cumsum(dy)
    links -= links.sum(axis=0) / n  # CoM at the origin ...
    links += np.asarray(p)  # ... then at p
    return theta, links


# ---------------------------------------------------------------------------
# Dynamics (momentum formulation)
# ---------------------------------------------------------------------------


class SnakeODE:
    """Right-hand side of the momentum-form body ODE.

    State ``y = (px, py, psi, Px, Py, L)``: CoM position (m), heading (rad),
    linear momentum ``P = N m p_dot`` (kg m/s) and angular momentum about the
    CoM ``L`` (kg m^2/s).
    """

    def __init__(self, model: dict[str, Any], gait: dict[str, Any]):
        self.model = dict(model)
        self.n = int(model["n_links"])
        if self.n < 2:
            raise ValueError("n_links must be >= 2")
        self.m = float(model["mass"])
        self.J = float(model["inertia"])
        law = model.get("friction", "tanh")
        if law != "tanh":
            raise ValueError(
                f"the reference implements only 'tanh' friction, got {law!r}"
            )
        self.mg = self.m * float(model["gravity"])
        self.mu_t = float(model["mu_t"])
        self.mu_n = float(model["mu_n"])
        self.eps = float(model["friction_eps"])
        self.gait = SerpentineGait(gait, self.n)
        self.state_scale = self._state_scale()

    # -- shape ---------------------------------------------------------------
    def shape(self, psi: float, t: float):
        """Shape quantities at time t with the body frozen (``psi_dot = 0``).

        One complex-step evaluation of :func:`kinematics` at ``t + i h``.

        Returns ``(theta, rho, theta0_dot, rho0_dot)``: link angles (N,),
        centres relative to the CoM (N, 2), and their rates due to the shape
        change alone (``theta0_dot`` sums to 0).
        """
        h = COMPLEX_STEP
        theta_c, rho_c = kinematics(self.model, psi, (0.0, 0.0), self.gait(t + 1j * h))
        return theta_c.real, rho_c.real, theta_c.imag / h, rho_c.imag / h

    def velocities(self, t: float, y) -> dict[str, Any]:
        """Velocities from the momentum state (see class docstring)."""
        theta, rho, theta0_dot, rho0_dot = self.shape(y[2], t)
        inertia = self.n * self.J + self.m * np.sum(rho * rho)
        # L = J sum theta_dot + m sum rho x rho_dot with theta_dot = theta0_dot + psi_dot
        # and rho_dot = rho0_dot + psi_dot e_z x rho, so L = I psi_dot + l_shape.
        l_shape = self.J * np.sum(theta0_dot) + self.m * np.sum(_cross(rho, rho0_dot))
        psi_dot = (y[5] - l_shape) / inertia
        p_dot = np.array([y[3], y[4]]) / (self.n * self.m)
        rho_dot = rho0_dot + psi_dot * _perp(rho)
        return {
            "theta": theta,
            "rho": rho,
            "p_dot": p_dot,
            "psi_dot": psi_dot,
            "theta_dot": theta0_dot + psi_dot,
            "rho_dot": rho_dot,
            "v": p_dot + rho_dot,
            "inertia": inertia,
            "l_shape": l_shape,
        }

    def friction(self, theta, v):
        """tanh-regularised anisotropic Coulomb friction at the link centres, (N, 2) in N.

        ``f = -m g (mu_t tanh(v_t / eps) t + mu_n tanh(v_n / eps) n)`` with
        ``t = u(theta)``, ``n = u(theta + pi/2)``, ``v_t = t . v``, ``v_n = n . v``.
        """
        c, s = np.cos(theta), np.sin(theta)
        vx, vy = v[:, 0], v[:, 1]
        v_t = c * vx + s * vy
        v_n = -s * vx + c * vy
        f_t = -self.mg * self.mu_t * np.tanh(v_t / self.eps)
        f_n = -self.mg * self.mu_n * np.tanh(v_n / self.eps)
        f = np.empty_like(v)
        f[:, 0] = f_t * c - f_n * s
        f[:, 1] = f_t * s + f_n * c
        return f

    def angular_momentum(self, theta_dot, rho, rho_dot) -> float:
        """``sum_i J theta_dot_i + m rho_i x rho_dot_i`` about the CoM, kg m^2/s."""
        return float(self.J * np.sum(theta_dot) + self.m * np.sum(_cross(rho, rho_dot)))

    def __call__(self, t: float, y):
        st = self.velocities(t, y)
        f = self.friction(st["theta"], st["v"])
        dP = f.sum(axis=0)
        dL = np.sum(_cross(st["rho"], f))
        return np.array(
            [st["p_dot"][0], st["p_dot"][1], st["psi_dot"], dP[0], dP[1], dL]
        )

    def jacobian(self, t: float, y):
        """Forward-difference Jacobian of the RHS (for the implicit solver only).

        The RHS does not depend on the CoM position (translation invariance),
        so those two columns are exactly zero; scipy's own estimator keeps
        growing its step on them and overflows (harmless but noisy), hence this
        helper. Its accuracy only affects Newton convergence, never the solution.
        """
        jac = np.zeros((6, 6))
        y = np.asarray(y, dtype=float)
        f0 = self(t, y)
        for j in range(2, 6):
            hj = 1e-7 * max(abs(y[j]), self.state_scale[j])
            yp = y.copy()
            yp[j] += hj
            jac[:, j] = (self(t, yp) - f0) / hj
        return jac

    def _state_scale(self):
        # Typical magnitudes: friction saturates at link speeds ~ eps, so momenta
        # are probed on that scale; psi on 1 rad.
        _, rho, _, _ = self.shape(0.0, 0.0)
        inertia = self.n * self.J + self.m * np.sum(rho * rho)
        radius = max(np.sqrt(np.mean(np.sum(rho * rho, axis=1))), 1e-6)
        p_scale = self.n * self.m * self.eps
        return np.array([1.0, 1.0, 1.0, p_scale, p_scale, inertia * self.eps / radius])

    def initial_state(self) -> np.ndarray:
        """CoM at origin, psi = 0, p_dot = 0, psi_dot = 0: L is the shape part at t = 0."""
        _, rho, theta0_dot, rho0_dot = self.shape(0.0, 0.0)
        L0 = self.angular_momentum(theta0_dot, rho, rho0_dot)
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, L0])


def initial_state(model: dict[str, Any], gait: dict[str, Any]) -> np.ndarray:
    """Initial ODE state ``(px, py, psi, Px, Py, L)`` (see :meth:`SnakeODE.initial_state`)."""
    return SnakeODE(model, gait).initial_state()


# ---------------------------------------------------------------------------
# Rollout
# ---------------------------------------------------------------------------


def reference_rollout(
    model: dict, gait: dict, t_records, rtol=1e-10, atol=1e-12, method="Radau"
) -> dict:
    """Integrate the curvature-driven body dynamics and sample it at ``t_records``.

    Parameters
    ----------
    model : dict with ``n_links, l1, l2, mass, inertia, mu_t, mu_n, gravity,
        friction ('tanh'), friction_eps`` (SI units).
    gait : ``{"kind": "serpentine", "amplitude", "omega", "delta", "bias",
        optional "phase", optional "amplitude_scale"}`` (bias, phase and
        amplitude_scale: scalar or one entry per segment).
    t_records : non-decreasing times (s), >= 0.
    rtol, atol : solve_ivp tolerances (atol applies to every state component:
        m, rad, kg m/s, kg m^2/s).
    method : solve_ivp method: "Radau" (default; the tanh friction makes the
        ODE stiff) or "DOP853" (fine when friction is weak or absent).

    Returns
    -------
    dict with ``t`` (T,), ``com`` (T, 2), ``heading`` (T,) (continuous, never
    wrapped), ``theta`` (T, N), ``links`` (T, N, 2) link centres, ``kappa``
    (T, N-1), plus diagnostics ``psi_dot`` (T,), ``com_vel`` (T, 2) and
    ``ang_mom`` (T,) (angular momentum about the CoM).
    """
    ode = SnakeODE(model, gait)
    n = ode.n
    t_rec = np.asarray(t_records, dtype=float).ravel()
    if t_rec.size == 0:
        raise ValueError("t_records is empty")
    if t_rec[0] < 0.0 or np.any(np.diff(t_rec) < 0.0):
        raise ValueError("t_records must be non-negative and non-decreasing")
    y0 = ode.initial_state()
    t_end = float(t_rec[-1])
    if t_end > 0.0:
        kwargs = {"jac": ode.jacobian} if method in ("Radau", "BDF", "LSODA") else {}
        sol = solve_ivp(
            ode,
            (0.0, t_end),
            y0,
            method=method,
            t_eval=t_rec,
            rtol=rtol,
            atol=atol,
            **kwargs,
        )
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        ys = sol.y.T
    else:
        ys = np.repeat(y0[None, :], t_rec.size, axis=0)

    T = t_rec.size
    out = {
        "t": t_rec.copy(),
        "com": np.empty((T, 2)),
        "heading": np.empty(T),
        "theta": np.empty((T, n)),
        "links": np.empty((T, n, 2)),
        "kappa": np.empty((T, n - 1)),
        "psi_dot": np.empty(T),
        "com_vel": np.empty((T, 2)),
        "ang_mom": np.empty(T),
    }
    for k, (t, y) in enumerate(zip(t_rec, ys, strict=True)):
        kappa = ode.gait(t)
        theta, links = kinematics(model, y[2], y[0:2], kappa)
        st = ode.velocities(t, y)
        out["com"][k] = y[0:2]
        out["heading"][k] = y[2]
        out["theta"][k] = theta
        out["links"][k] = links
        out["kappa"][k] = kappa
        out["psi_dot"][k] = st["psi_dot"]
        out["com_vel"][k] = st["p_dot"]
        out["ang_mom"][k] = ode.angular_momentum(
            st["theta_dot"], st["rho"], st["rho_dot"]
        )
    return out
