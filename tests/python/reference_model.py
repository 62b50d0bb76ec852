"""Slow, independent reference implementation of the planar soft-snake model.

This module re-implements the model of ``docs/model.md`` with numpy + scipy only, to
cross-check the fast core. It shares no code with the core and deliberately uses
*different* formulations from the core's wherever there is a choice:

* **Body dynamics** (sections 1-3). The ODE state holds the CoM position, the heading,
  the linear momentum ``P = N m p_dot`` and the angular momentum about the CoM
  ``L = sum_i (J theta_dot_i + m rho_i x rho_dot_i)``, not the velocities. Their rates
  are the external (friction) force and moment: ``dP/dt = sum_i f_i``,
  ``dL/dt = sum_i rho_i x f_i``; internal actuator forces and moments cancel.
  ``psi_dot`` is recovered from ``L = I(kappa) psi_dot + L_shape``,
  ``I = N J + m sum_i |rho_i|^2``.
* **Shape velocities** by the complex-step method: the kinematics is evaluated at
  complex curvatures ``kappa + i h kappa_dot`` (``h = 1e-30``; for a prescribed gait,
  at the complex time ``t + i h``), so that ``Re`` gives the value and ``Im / h`` the
  exact (to round-off) rate. No hand-derived chain rules, no second derivatives.
* **Actuators** (section 4): valves -> chamber pressures -> curvature, integrated as
  part of one stiff ODE by scipy's Radau between valve switches (the core advances
  them by its own per-step formulas).
* **Exact Coulomb friction** (section 5.4): each implicit step's velocity problem, the
  dissipation-potential minimisation, is handed to a general optimiser
  (``scipy.optimize.minimize``, SLSQP) in its smooth epigraph form: slack variables
  ``s_k >= |g_k . w + c_k|`` turn the nonsmooth objective into a quadratic program.
  The core solves it with its own active-set method and certificate.
* **Observations** of the learning environment (section 9.3), from the reference
  state with the definitions of the observation table.
* **The compliant actuator** (section 8, :class:`CompliantODE`): Lagrange's equations
  for the momenta conjugate to ``q = (p, psi, kappa)``, the mass matrix from
  complex-step Jacobians of the link positions, the velocity products from their second
  derivatives (complex steps along ``exp(i pi / 4)``), the moments and the friction as
  generalised forces by virtual work. The core integrates the rates of ``q`` with its
  own analytic Jacobian columns.

Units: SI throughout (m, kg, kg m^2, s, rad, 1/m for curvature, m/s^2 for gravity,
m/s for the friction regularisation ``friction_eps``), except pressures in psi.

Conventions (docs/model.md):

* link 1 is the head, ``u(a) = (cos a, sin a)`` points from tail to head;
* ``kappa_i = (theta_i - theta_{i+1}) / l2``, i = 1..N-1;
* ``theta_i = psi + s_i - mean(s)``, ``s_i = l2 * sum_{j >= i} kappa_j``;
* link centres ``r_{i+1} = r_i - l1 u(theta_i) - c_i - l1 u(theta_{i+1})``,
  chord ``c_i = l2 sinc(l2 kappa_i / 2) u((theta_i + theta_{i+1}) / 2)``;
* CoM ``p = mean(r_i)`` (equal masses), heading ``psi = mean(theta_i)``;
* friction at each link centre with the bounds ``F_t,i = mu_t m g k_i + D [i = N]``,
  ``F_n,i = mu_n m g k_i + D [i = N]`` (``k_i`` the link friction scale, ``D`` the
  tail drag): ``f_i = -(F_t,i sgn(v_t) t_i + F_n,i sgn(v_n) n_i)``,
  ``t_i = u(theta_i)``, ``n_i = u(theta_i + pi / 2)``, with ``sgn -> tanh(. / eps)``
  for the ``tanh`` law;
* actuators: valve ``2k`` is the left, ``2k + 1`` the right chamber of segment k
  (0-based, from the head); ``tau1 p' = P v - p`` per chamber,
  ``dp = (1 + a) p_r - (1 - a) p_l``, ``tau2 kappa' = kappa_ss(dp) - kappa``,
  ``kappa_ss(dp) = g kappa_max tanh(dp / p_sat) + b``;
* initial state: the drive's shape at t = 0 (a valve drive: vented chambers, every
  curvature at its offset ``b``), CoM at the origin, psi = 0, at rest (CoM velocity
  0, heading rate 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

#: Complex-step size. Any tiny value works: there is no subtractive
#: cancellation, the derivative is ``Im(f(t + i h)) / h``.
COMPLEX_STEP = 1e-30

# Below this |x| the series of sin(x)/x is used (truncation error ~ x^10/4e7).
_SINC_SERIES_LIMIT = 1e-2

#: SLSQP's stopping tolerance on the scaled velocity problem (objective of order 1):
#: the optimiser's precision, which the exact-Coulomb comparison is stated in.
SLSQP_FTOL = 1e-13

#: A contact direction whose speed is below this (m/s) after an exact-Coulomb step
#: sticks; sliding speeds are of order 1e-3 to 1e-1 m/s.
STICK_SPEED = 1e-9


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


def wrap_angle(a):
    """Wrap angles into ``(-pi, pi]``."""
    w = np.mod(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def _per_segment(value, n_seg: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(n_seg, float(arr))
    if arr.shape != (n_seg,):
        raise ValueError(
            f"'{name}' must be a scalar or have {n_seg} entries, got {arr.shape}"
        )
    return arr


def _per_link(model: dict[str, Any], name: str, default: float) -> np.ndarray:
    value = model.get(name)
    n = int(model["n_links"])
    # None or [] (the core's "not given") mean the default for every link.
    return _per_segment(default if value is None or len(value) == 0 else value, n, name)


# ---------------------------------------------------------------------------
# Drives: prescribed curvatures, or valves
# ---------------------------------------------------------------------------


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


class ValveDrive:
    """Piecewise-constant valve states and supply pressure.

    Two kinds (``gait["kind"]``):

    * ``"square_wave"``: ``frequency`` (Hz), ``pressure`` (psi), ``delta`` (rad),
      optional ``phase`` (rad, scalar or per segment). Segment j's (0-based) right
      valve is open while ``sin(2 pi f t - j delta + phase_j) > 0``, its left valve
      while it is ``< 0``.
    * ``"schedule"``: ``times`` (K,), ``valves`` (K, 2(N-1)) and ``pressure`` (scalar or
      (K,)); row k holds from ``times[k]`` to ``times[k+1]`` (the last one for ever),
      every valve closed before ``times[0]``.
    """

    def __init__(self, gait: dict[str, Any], n_links: int):
        self.kind = gait.get("kind")
        self.n_seg = n_links - 1
        if self.kind == "square_wave":
            self.frequency = float(gait["frequency"])
            self.pressure = float(gait["pressure"])
            self.delta = float(gait["delta"])
            self.phase = _per_segment(gait.get("phase", 0.0), self.n_seg, "phase")
        elif self.kind == "schedule":
            self.times = np.asarray(gait["times"], dtype=float)
            self.rows = np.asarray(gait["valves"], dtype=float)
            if self.rows.shape != (self.times.size, 2 * self.n_seg):
                raise ValueError(
                    f"schedule valves must be ({self.times.size}, {2 * self.n_seg}), "
                    f"got {self.rows.shape}"
                )
            self.pressures = np.broadcast_to(
                np.asarray(gait["pressure"], dtype=float), self.times.shape
            )
        else:
            raise ValueError(f"unsupported valve drive kind {self.kind!r}")

    def _argument(self, t: float) -> np.ndarray:
        j = np.arange(self.n_seg)
        return 2.0 * np.pi * self.frequency * t - j * self.delta + self.phase

    def at(self, t: float) -> tuple[np.ndarray, float]:
        """``(valves (2(N-1),), supply pressure)`` in force at time t."""
        if self.kind == "square_wave":
            s = np.sin(self._argument(t))
            valves = np.empty(2 * self.n_seg)
            valves[0::2] = s < 0.0  # left
            valves[1::2] = s > 0.0  # right
            return valves, self.pressure
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        if k < 0:
            return np.zeros(2 * self.n_seg), 0.0
        return self.rows[k].copy(), float(self.pressures[k])

    def switches(self, t_end: float) -> np.ndarray:
        """The times in ``(0, t_end)`` at which the valves may switch, sorted."""
        if self.kind == "square_wave":
            out = []
            for j in range(self.n_seg):
                # sin(2 pi f t - j delta + phase_j) = 0  <=>  t = (k pi + j delta - phase_j) / (2 pi f)
                offset = j * self.delta - self.phase[j]
                k0 = int(np.floor(-offset / np.pi)) - 1
                k1 = int(np.ceil((2 * np.pi * self.frequency * t_end - offset) / np.pi)) + 1
                ks = np.arange(k0, k1 + 1)
                out.append((ks * np.pi + offset) / (2 * np.pi * self.frequency))
            ts = np.concatenate(out)
        else:
            ts = self.times
        ts = np.unique(ts[(ts > 0.0) & (ts < t_end)])
        return ts


def make_drive(gait: dict[str, Any], n_links: int):
    """A :class:`SerpentineGait` or a :class:`ValveDrive`, by ``gait["kind"]``."""
    if gait.get("kind", "serpentine") == "serpentine":
        return SerpentineGait(gait, n_links)
    return ValveDrive(gait, n_links)


class Actuators:
    """The valve -> chamber pressure -> curvature chain of every segment (section 4.3).

    Parameters from the model dict (the core's keyword names): ``tau1``, ``tau2`` (s),
    ``kappa_max`` (1/m), ``p_sat`` (psi), and per segment ``segment_gain``,
    ``segment_offset`` (1/m), ``segment_tau1_scale``, ``segment_tau2_scale``,
    ``segment_asymmetry`` (all optional, defaults 1, 0, 1, 1, 0).
    """

    def __init__(self, model: dict[str, Any]):
        n_seg = int(model["n_links"]) - 1

        def seg(name, default):
            value = model.get(name)
            if value is None or (np.ndim(value) == 1 and len(value) == 0):
                value = default  # None or [] (the core's "not given"): the default
            return _per_segment(value, n_seg, name)

        self.tau1 = float(model["tau1"]) * seg("segment_tau1_scale", 1.0)
        self.tau2 = float(model["tau2"]) * seg("segment_tau2_scale", 1.0)
        self.kappa_max = float(model["kappa_max"])
        self.p_sat = float(model["p_sat"])
        self.gain = seg("segment_gain", 1.0)
        self.offset = seg("segment_offset", 0.0)
        self.asym = seg("segment_asymmetry", 0.0)

    def free_bend(self, p_left, p_right):
        """``g kappa_max tanh(dp / p_sat)`` (1/m) of the chamber pressures (psi):
        ``kappa_ss - b``, the bend of an unloaded segment."""
        dp = (1.0 + self.asym) * p_right - (1.0 - self.asym) * p_left
        return self.gain * self.kappa_max * np.tanh(dp / self.p_sat)

    def kappa_ss(self, p_left, p_right):
        """Steady curvature (1/m) of the chamber pressures (psi)."""
        return self.free_bend(p_left, p_right) + self.offset

    def rates(self, valves, supply, p_left, p_right, kappa):
        """``(p_left', p_right', kappa')`` with the valves held."""
        dpl = (supply * valves[0::2] - p_left) / self.tau1
        dpr = (supply * valves[1::2] - p_right) / self.tau1
        dk = (self.kappa_ss(p_left, p_right) - kappa) / self.tau2
        return dpl, dpr, dk


# ---------------------------------------------------------------------------
# Kinematics
# ---------------------------------------------------------------------------


def kinematics(model: dict[str, Any], psi, p, kappa):
    """Link angles and link centres from heading, CoM and curvatures.

    Parameters
    ----------
    model : dict with at least ``n_links``, ``l1`` (half link length, m) and
        ``l2`` (segment arc length, m).
    psi : heading (mean link angle), rad; scalar or a batch of shape ``B``.
    p : CoM position (2,) or ``B + (2,)``, m.
    kappa : curvatures (N-1,) or ``B + (N-1,)``, 1/m. May be complex (complex-step).

    Returns
    -------
    theta : (N,) link angles, rad (``theta[0]`` is the head); ``B + (N,)`` for a batch.
    links : (N, 2) link centres, m, whose mean equals ``p``; ``B + (N, 2)`` for a batch.
    """
    n = int(model["n_links"])
    l1 = float(model["l1"])
    l2 = float(model["l2"])
    kappa = np.asarray(kappa)
    if kappa.shape[-1:] != (n - 1,):
        raise ValueError(f"kappa must have {n - 1} entries, got {kappa.shape}")
    psi = np.asarray(psi)[..., None]
    batch = kappa.shape[:-1]
    # s_i = l2 * sum_{j >= i} kappa_j, with s_N = 0.
    s = np.zeros(batch + (n,), dtype=np.result_type(kappa, psi, float))
    s[..., :-1] = l2 * np.cumsum(kappa[..., ::-1], axis=-1)[..., ::-1]
    theta = psi + s - s.sum(axis=-1, keepdims=True) / n
    mid = 0.5 * (theta[..., :-1] + theta[..., 1:])
    chord_len = l2 * sinc(0.5 * l2 * kappa)
    c, sn = np.cos(theta), np.sin(theta)
    # r_{i+1} - r_i = -l1 u(theta_i) - c_i - l1 u(theta_{i+1})
    dx = -l1 * (c[..., :-1] + c[..., 1:]) - chord_len * np.cos(mid)
    dy = -l1 * (sn[..., :-1] + sn[..., 1:]) - chord_len * np.sin(mid)
    links = np.zeros(batch + (n, 2), dtype=dx.dtype)
    links[..., 1:, 0] = np.cumsum(dx, axis=-1)
    links[..., 1:, 1] = np.cumsum(dy, axis=-1)
    links -= links.sum(axis=-2, keepdims=True) / n  # CoM at the origin ...
    links += np.asarray(p)[..., None, :]  # ... then at p
    return theta, links


# ---------------------------------------------------------------------------
# Dynamics (momentum formulation)
# ---------------------------------------------------------------------------


class SnakeODE:
    """Right-hand side of the momentum-form body ODE, with the actuator chain for a
    valve drive.

    State ``y = (px, py, psi, Px, Py, L)``: CoM position (m), heading (rad), linear
    momentum ``P = N m p_dot`` (kg m/s) and angular momentum about the CoM ``L``
    (kg m^2/s); for a valve drive followed by ``p_left`` (N-1, psi), ``p_right``
    (N-1, psi) and ``kappa`` (N-1, 1/m). The valves in force are :attr:`valves` and
    :attr:`supply`, set per valve-constant stretch by :func:`reference_rollout`.
    """

    def __init__(self, model: dict[str, Any], gait: dict[str, Any]):
        self.model = dict(model)
        self.n = int(model["n_links"])
        if self.n < 2:
            raise ValueError("n_links must be >= 2")
        self.m = float(model["mass"])
        self.J = float(model["inertia"])
        self.law = model.get("friction", "tanh")
        if self.law not in ("tanh", "coulomb"):
            raise ValueError(f"unknown friction law {self.law!r}")
        mg = self.m * float(model["gravity"])
        scale = _per_link(model, "link_friction_scale", 1.0)
        drag = np.zeros(self.n)
        drag[-1] = float(model.get("tail_drag") or 0.0)
        #: Coulomb force bounds per link, N (tangential, normal).
        self.F_t = float(model["mu_t"]) * mg * scale + drag
        self.F_n = float(model["mu_n"]) * mg * scale + drag
        self.eps = float(model.get("friction_eps", 1e-3))
        self.drive = make_drive(gait, self.n)
        self.valve_driven = isinstance(self.drive, ValveDrive)
        self.act = Actuators(model) if self.valve_driven else None
        self.valves = np.zeros(2 * (self.n - 1))
        self.supply = 0.0
        self.state_scale = self._state_scale()

    @property
    def gait(self):
        """The prescribed gait (None for a valve drive)."""
        return None if self.valve_driven else self.drive

    # -- shape ---------------------------------------------------------------
    def _shape_at(self, psi: float, kappa_c):
        h = COMPLEX_STEP
        theta_c, rho_c = kinematics(self.model, psi, (0.0, 0.0), kappa_c)
        return theta_c.real, rho_c.real, theta_c.imag / h, rho_c.imag / h

    def shape(self, psi: float, t: float):
        """Shape quantities of the prescribed gait at time t with the body frozen
        (``psi_dot = 0``): one complex-step evaluation of :func:`kinematics` at
        ``t + i h``.

        Returns ``(theta, rho, theta0_dot, rho0_dot)``: link angles (N,),
        centres relative to the CoM (N, 2), and their rates due to the shape
        change alone (``theta0_dot`` sums to 0).
        """
        return self._shape_at(psi, self.drive(t + 1j * COMPLEX_STEP))

    def curvatures(self, t: float, y):
        """``(kappa, kappa_dot)`` at time t and state y."""
        if not self.valve_driven:
            k = self.drive(t + 1j * COMPLEX_STEP)
            return k.real, k.imag / COMPLEX_STEP
        m = self.n - 1
        pl, pr, kappa = y[6 : 6 + m], y[6 + m : 6 + 2 * m], y[6 + 2 * m : 6 + 3 * m]
        _, _, dk = self.act.rates(self.valves, self.supply, pl, pr, kappa)
        return np.array(kappa, dtype=float), dk

    def velocities(self, t: float, y) -> dict[str, Any]:
        """Velocities from the momentum state (see class docstring)."""
        if self.valve_driven:
            kappa, kappa_dot = self.curvatures(t, y)
            theta, rho, theta0_dot, rho0_dot = self._shape_at(
                y[2], kappa + 1j * COMPLEX_STEP * kappa_dot
            )
        else:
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
            "rho0_dot": rho0_dot,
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

        ``f = -(F_t tanh(v_t / eps) t + F_n tanh(v_n / eps) n)`` with
        ``t = u(theta)``, ``n = u(theta + pi/2)``, ``v_t = t . v``, ``v_n = n . v``.
        """
        if self.law != "tanh":
            raise ValueError("the ODE form needs the 'tanh' law; use implicit_rollout")
        c, s = np.cos(theta), np.sin(theta)
        vx, vy = v[:, 0], v[:, 1]
        v_t = c * vx + s * vy
        v_n = -s * vx + c * vy
        f_t = -self.F_t * np.tanh(v_t / self.eps)
        f_n = -self.F_n * np.tanh(v_n / self.eps)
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
        body = [st["p_dot"][0], st["p_dot"][1], st["psi_dot"], dP[0], dP[1], dL]
        if not self.valve_driven:
            return np.array(body)
        m = self.n - 1
        rates = self.act.rates(
            self.valves, self.supply, y[6 : 6 + m], y[6 + m : 6 + 2 * m], y[6 + 2 * m :]
        )
        return np.concatenate([body, *rates])

    def jacobian(self, t: float, y):
        """Forward-difference Jacobian of the RHS (for the implicit solver only).

        The RHS does not depend on the CoM position (translation invariance),
        so those two columns are exactly zero; scipy's own estimator keeps
        growing its step on them and overflows (harmless but noisy), hence this
        helper. Its accuracy only affects Newton convergence, never the solution.
        """
        y = np.asarray(y, dtype=float)
        jac = np.zeros((y.size, y.size))
        f0 = self(t, y)
        for j in range(2, y.size):
            hj = 1e-7 * max(abs(y[j]), self.state_scale[j])
            yp = y.copy()
            yp[j] += hj
            jac[:, j] = (self(t, yp) - f0) / hj
        return jac

    def _state_scale(self):
        # Typical magnitudes: friction saturates at link speeds ~ eps, so momenta
        # are probed on that scale; psi on 1 rad; pressures on 1 psi, curvatures on 1 1/m.
        y0 = self.initial_state()
        st = self.velocities(0.0, y0)
        rho = st["rho"]
        radius = max(np.sqrt(np.mean(np.sum(rho * rho, axis=1))), 1e-6)
        p_scale = self.n * self.m * self.eps
        body = [1.0, 1.0, 1.0, p_scale, p_scale, st["inertia"] * self.eps / radius]
        return np.array(body + [1.0] * (y0.size - 6))

    def initial_state(self) -> np.ndarray:
        """CoM at origin, psi = 0, p_dot = 0, psi_dot = 0: L is the shape part at t = 0.
        A valve drive starts vented, each curvature at its offset (so at rest, L = 0)."""
        if self.valve_driven:
            m = self.n - 1
            y = np.zeros(6 + 3 * m)
            y[6 + 2 * m :] = self.act.offset
            self.valves, self.supply = self.drive.at(0.0)
            st = self.velocities(0.0, np.concatenate([y[:5], [0.0], y[6:]]))
            y[5] = st["l_shape"]
            return y
        _, rho, theta0_dot, rho0_dot = self.shape(0.0, 0.0)
        L0 = self.angular_momentum(theta0_dot, rho, rho0_dot)
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, L0])


#: Step of the second directional derivatives of the link positions (the compliant
#: model's velocity products), as a turning angle in rad along a direction scaled to 1
#: rad: truncation ~ step^4, round-off ~ 1e-16 / step, both ~ 1e-12 relative.
SECOND_STEP = 1e-3

#: exp(i pi / 4): f(x + s w) + f(x - s w) = 2 f(x) + i s^2 f''(x) + O(s^4) (real) + O(s^6),
#: so the second derivative is an imaginary part, with no O(s^2) truncation error.
_OMEGA = np.exp(0.25j * np.pi)


class CompliantODE(SnakeODE):
    """The compliant actuator (docs/model.md section 8) in Hamilton's form.

    The generalised coordinates are ``q = (p, psi, kappa)`` (N + 2) and the state holds
    their conjugate momenta ``pi = dT/dq_dot`` in place of the rates:
    ``y = (px, py, psi, Px, Py, L, p_left, p_right, kappa, pi_kappa)``, where
    ``(Px, Py) = N m p_dot`` and ``L`` (the momentum of ``psi``) is the angular momentum
    about the CoM, as in :class:`SnakeODE`; ``pi_kappa`` (N-1) are the momenta of the
    curvatures. Its rates are Lagrange's equations written for the momenta:

    * ``q_dot = M(q)^-1 pi``, ``M = sum_i m A_i^T A_i + J B^T B`` with ``A_i = d r_i / d q``
      and ``B = d theta / d q``, every column by the complex step on
      :func:`kinematics` (no hand-derived chain rule);
    * ``pi_dot = dT/dq + Q``: ``dT/dq_k = sum_i m v_i . d^2 r_i / (dq_k dq) q_dot``, the
      mixed second derivatives by polarisation of second directional derivatives, each
      from two evaluations of :func:`kinematics` at ``q +- s exp(i pi / 4) d``. ``T``
      does not depend on ``p`` and ``psi`` (a rigid motion of the whole body) and
      ``theta`` is linear in ``q``, so only the ``kappa`` entries are non-zero;
    * ``Q`` by virtual work: ``Q = sum_i A_i^T f_i + D^T (M_act - M_el - M_d)`` with
      ``D = d (theta_j - theta_{j+1}) / d q`` (from ``B``) the relative rotation across
      segment j, ``M_act = EI_j g_j kappa_max tanh(dp_j / p_sat)``,
      ``M_el = EI_j (kappa_j - b_j)``, ``M_d = damping_sign c_j kappa_dot_j``,
      ``c_j = EI_j tau2_j``, ``EI_j = bending_stiffness * segment_stiffness_scale_j``;
      the chamber pressures follow section 4.3.

    ``damping_sign`` (default 1) exists to show that a comparison sees a wrong damping.
    """

    def __init__(self, model: dict[str, Any], gait: dict[str, Any], damping_sign: float = 1.0):
        n_seg = int(model["n_links"]) - 1
        scale = model.get("segment_stiffness_scale")
        scale = 1.0 if scale is None or len(scale) == 0 else scale
        self.EI = float(model["bending_stiffness"]) * _per_segment(
            scale, n_seg, "segment_stiffness_scale"
        )
        self.damping_sign = float(damping_sign)
        super().__init__(model, gait)
        if not self.valve_driven:
            raise ValueError("the compliant actuator needs a valve drive")
        if self.law != "tanh":
            raise ValueError("the compliant ODE needs the 'tanh' law")
        self.damping = self.EI * self.act.tau2

    def _split(self, y):
        m = self.n - 1
        q = np.concatenate([y[0:3], y[6 + 2 * m : 6 + 3 * m]])
        pi = np.concatenate([y[3:6], y[6 + 3 * m : 6 + 4 * m]])
        return q, pi, y[6 : 6 + m], y[6 + m : 6 + 2 * m]

    def state(self, y, hessian: bool = False):
        """Everything the rates and the records need, from the state y.

        One batched evaluation of :func:`kinematics`: at ``q + i h e_a`` for every
        coordinate (the complex step: ``A = d r / d q``, ``B = d theta / d q``) and, with
        ``hessian``, at ``q +- s w d`` (``w = exp(i pi / 4)``) along the directions
        ``d = E_k + E_l`` of the shape coordinates ``(psi, kappa)``, ``E_k`` the k-th one
        scaled to turn the links by about 1 rad (``1`` for psi, ``1 / l2`` for kappa):
        ``d^2 r[d] = Im(r(q + s w d) + r(q - s w d)) / s^2`` and, by polarisation,
        ``H_kl = d^2 r / (dq_k dq_l) = (d^2 r[E_k + E_l] - d^2 r[2 E_k] / 4 - d^2 r[2 E_l] / 4)
        / (2 S_k S_l)`` (``S`` the scales).
        """
        q, pi, p_left, p_right = self._split(y)
        n, nq = self.n, q.size
        points = [q[None, :] + 1j * COMPLEX_STEP * np.eye(nq)]
        if hessian:
            scale = np.concatenate([[1.0], np.full(n - 1, 1.0 / float(self.model["l2"]))])
            E = np.zeros((n, nq))
            E[:, 2:] = np.diag(scale)
            rows, cols = np.triu_indices(n)
            dirs = E[rows] + E[cols]
            step = SECOND_STEP / np.where(rows == cols, 2.0, np.sqrt(2.0))
            dq = (_OMEGA * step)[:, None] * dirs
            points += [q[None, :] + dq, q[None, :] - dq]
        pts = np.concatenate(points)
        theta_c, links_c = kinematics(self.model, pts[:, 2], pts[:, 0:2], pts[:, 3:])
        jac_t, jac_r = theta_c[:nq], links_c[:nq]
        theta, links = jac_t[0].real, jac_r[0].real
        A = np.moveaxis(jac_r.imag / COMPLEX_STEP, 0, -1)  # (N, 2, N + 2)
        B = jac_t.imag.T / COMPLEX_STEP  # (N, N + 2)
        M = self.m * np.einsum("ica,icb->ab", A, A) + self.J * B.T @ B
        q_dot = np.linalg.solve(M, pi)
        st = {"q": q, "pi": pi, "p_left": p_left, "p_right": p_right, "theta": theta,
              "links": links, "A": A, "B": B, "M": M, "q_dot": q_dot, "v": A @ q_dot}
        if hessian:
            nd = dirs.shape[0]
            second = (links_c[nq : nq + nd] + links_c[nq + nd :]).imag / (step**2)[:, None, None]
            D2 = np.zeros((n, n) + second.shape[1:])
            D2[rows, cols] = second
            diag = np.diagonal(D2, axis1=0, axis2=1).transpose(2, 0, 1) / 4.0  # d^2 r[E_k]
            H = (D2 - diag[:, None] - diag[None, :]) / 2.0
            H[np.arange(n), np.arange(n)] = diag
            upper = np.triu(np.ones((n, n), dtype=bool), 1)
            H[upper.T] = H.transpose(1, 0, 2, 3)[upper.T]
            st["H"] = H / np.outer(scale, scale)[:, :, None, None]  # (N, N, links, 2)
        return st

    def curvatures(self, t: float, y):
        st = self.state(y)
        return st["q"][3:].copy(), st["q_dot"][3:].copy()

    def velocities(self, t: float, y) -> dict[str, Any]:
        st = self.state(y)
        q_dot = st["q_dot"]
        rho = st["links"] - st["q"][0:2]
        return {
            "theta": st["theta"], "rho": rho, "p_dot": q_dot[0:2], "psi_dot": q_dot[2],
            "theta_dot": st["B"] @ q_dot, "rho_dot": st["v"] - q_dot[0:2], "v": st["v"],
            "inertia": st["M"][2, 2],
        }

    def __call__(self, t: float, y):
        st = self.state(y, hessian=True)
        q, q_dot, A, B, v = st["q"], st["q_dot"], st["A"], st["B"], st["v"]
        # dT/dq_k = m sum_i v_i . H_i[k, l] qdot_l over the shape coordinates; zero for
        # p and psi, which T does not depend on.
        dT = np.zeros(q.size)
        dT[3:] = self.m * np.einsum("ic,klic,l->k", v, st["H"][1:], q_dot[2:])
        f = self.friction(st["theta"], v)
        kappa, kappa_dot = q[3:], q_dot[3:]
        moment = (
            self.EI * self.act.free_bend(st["p_left"], st["p_right"])
            - self.EI * (kappa - self.act.offset)
            - self.damping_sign * self.damping * kappa_dot
        )
        relative = B[:-1] - B[1:]  # d (theta_j - theta_{j+1}) / d q
        Q = np.einsum("ica,ic->a", A, f) + relative.T @ moment
        pi_dot = dT + Q
        dpl, dpr, _ = self.act.rates(self.valves, self.supply, st["p_left"], st["p_right"], kappa)
        return np.concatenate([q_dot[0:3], pi_dot[0:3], dpl, dpr, q_dot[3:], pi_dot[3:]])

    def initial_state(self) -> np.ndarray:
        """Vented chambers, every curvature at its offset, at rest (all momenta 0)."""
        m = self.n - 1
        y = np.zeros(6 + 4 * m)
        y[6 + 2 * m : 6 + 3 * m] = self.act.offset
        self.valves, self.supply = self.drive.at(0.0)
        return y

    def _state_scale(self):
        # Momenta probed on the scale of link speeds ~ eps: N m eps, and for psi and
        # each kappa its diagonal mass times the rate that moves the links by eps.
        y0 = self.initial_state()
        M = self.state(y0)["M"]
        m = self.n - 1
        radius = float(self.model["l2"]) * self.n
        scale = np.ones_like(y0)
        scale[3:5] = self.n * self.m * self.eps
        scale[5] = M[2, 2] * self.eps / radius
        scale[6 + 3 * m :] = np.diag(M)[3:] * self.eps / (radius * float(self.model["l2"]))
        return scale


def make_ode(model: dict[str, Any], gait: dict[str, Any], damping_sign: float = 1.0) -> SnakeODE:
    """The ODE of the model's actuator: :class:`CompliantODE` for ``actuator =
    "compliant"``, else :class:`SnakeODE`."""
    if model.get("actuator", "kinematic") == "compliant":
        return CompliantODE(model, gait, damping_sign)
    return SnakeODE(model, gait)


def initial_state(model: dict[str, Any], gait: dict[str, Any]) -> np.ndarray:
    """Initial ODE state (see :meth:`SnakeODE.initial_state`)."""
    return SnakeODE(model, gait).initial_state()


# ---------------------------------------------------------------------------
# Rollout of the ODE
# ---------------------------------------------------------------------------


def _check_records(t_records) -> np.ndarray:
    t_rec = np.asarray(t_records, dtype=float).ravel()
    if t_rec.size == 0:
        raise ValueError("t_records is empty")
    if t_rec[0] < 0.0 or np.any(np.diff(t_rec) < 0.0):
        raise ValueError("t_records must be non-negative and non-decreasing")
    return t_rec


def reference_rollout(
    model: dict, gait: dict, t_records, rtol=1e-10, atol=1e-12, method="Radau",
    damping_sign: float = 1.0,
) -> dict:
    """Integrate the body dynamics (and the actuators of a valve drive) and sample
    them at ``t_records``.

    Parameters
    ----------
    model : dict with ``n_links, l1, l2, mass, inertia, mu_t, mu_n, gravity,
        friction ('tanh'), friction_eps`` (SI units), optional ``link_friction_scale``
        and ``tail_drag``; for a valve drive also the actuator keywords of
        :class:`Actuators`.
    gait : ``{"kind": "serpentine", "amplitude", "omega", "delta", "bias",
        optional "phase", optional "amplitude_scale"}`` (bias, phase and
        amplitude_scale: scalar or one entry per segment), or a valve drive
        (``"square_wave"`` or ``"schedule"``, see :class:`ValveDrive`).
    t_records : non-decreasing times (s), >= 0.
    rtol, atol : solve_ivp tolerances (atol applies to every state component:
        m, rad, kg m/s, kg m^2/s, psi, 1/m).
    method : solve_ivp method: "Radau" (default; the tanh friction makes the
        ODE stiff) or "DOP853" (fine when friction is weak or absent).

    Integration never crosses a valve switch: each valve-constant stretch is one
    solve_ivp call, started from where the previous one ended.

    Returns
    -------
    dict with ``t`` (T,), ``com`` (T, 2), ``heading`` (T,) (continuous, never
    wrapped), ``theta`` (T, N), ``links`` (T, N, 2) link centres, ``kappa``
    (T, N-1), ``kappa_dot`` (T, N-1), plus ``psi_dot`` (T,), ``com_vel`` (T, 2),
    ``ang_mom`` (T,) (angular momentum about the CoM) and, for a valve drive,
    ``p_left``, ``p_right`` (T, N-1) in psi and ``valves`` (T, 2(N-1)) in force
    just before each record.
    """
    ode = make_ode(model, gait, damping_sign)
    n = ode.n
    t_rec = _check_records(t_records)
    y0 = ode.initial_state()
    t_end = float(t_rec[-1])
    kwargs = {"jac": ode.jacobian} if method in ("Radau", "BDF", "LSODA") else {}
    ys = np.repeat(y0[None, :], t_rec.size, axis=0)
    valves_rec = np.zeros((t_rec.size, 2 * (n - 1)))
    if ode.valve_driven:
        edges = np.concatenate([[0.0], ode.drive.switches(t_end), [t_end]])
    else:
        edges = np.array([0.0, t_end])
    y = y0
    for t0, t1 in zip(edges[:-1], edges[1:]):
        if t1 <= t0:
            continue
        if ode.valve_driven:
            ode.valves, ode.supply = ode.drive.at(0.5 * (t0 + t1))
        inside = (t_rec > t0) & (t_rec <= t1)
        t_eval = np.unique(np.concatenate([t_rec[inside], [t1]]))
        sol = solve_ivp(
            ode, (t0, t1), y, method=method, t_eval=t_eval, rtol=rtol, atol=atol, **kwargs
        )
        if not sol.success:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        ys[inside] = sol.y[:, np.searchsorted(t_eval, t_rec[inside])].T
        valves_rec[inside] = ode.valves
        y = sol.y[:, -1]

    T = t_rec.size
    m = n - 1
    out = {
        "t": t_rec.copy(),
        "com": np.empty((T, 2)),
        "heading": np.empty(T),
        "theta": np.empty((T, n)),
        "links": np.empty((T, n, 2)),
        "kappa": np.empty((T, m)),
        "kappa_dot": np.empty((T, m)),
        "psi_dot": np.empty(T),
        "com_vel": np.empty((T, 2)),
        "ang_mom": np.empty(T),
        "kinetic_energy": np.empty(T),
    }
    if ode.valve_driven:
        out["p_left"] = ys[:, 6 : 6 + m].copy()
        out["p_right"] = ys[:, 6 + m : 6 + 2 * m].copy()
        out["valves"] = valves_rec
    for k in range(T):
        t, y = t_rec[k], ys[k]
        kappa, kappa_dot = ode.curvatures(t, y)
        theta, links = kinematics(model, y[2], y[0:2], kappa)
        st = ode.velocities(t, y)
        out["com"][k] = y[0:2]
        out["heading"][k] = y[2]
        out["theta"][k] = theta
        out["links"][k] = links
        out["kappa"][k] = kappa
        out["kappa_dot"][k] = kappa_dot
        out["psi_dot"][k] = st["psi_dot"]
        out["com_vel"][k] = st["p_dot"]
        out["ang_mom"][k] = ode.angular_momentum(
            st["theta_dot"], st["rho"], st["rho_dot"]
        )
        out["kinetic_energy"][k] = 0.5 * (
            ode.m * np.sum(st["v"] * st["v"]) + ode.J * np.sum(st["theta_dot"] ** 2)
        )
    return out


# ---------------------------------------------------------------------------
# Implicit time stepping with exact Coulomb friction (docs/model.md section 5.4)
# ---------------------------------------------------------------------------


def solve_velocity(M_diag, w_star, G, c, beta, ftol=SLSQP_FTOL):
    """The implicit step's velocity problem with exact Coulomb friction:

    ``min_w 1/2 (w - w*)^T M (w - w*) + sum_k beta_k |G_k . w + c_k|``,

    solved by SLSQP (scipy.optimize.minimize) in the epigraph form with one slack
    per friction term. Variables are scaled so that the objective is of order 1:
    ``w = w* + sigma z / sqrt(M)`` with ``sigma = max(beta)`` (an impulse).

    Returns ``(w, info)``; ``info`` has SLSQP's ``success``, ``nit`` and ``status``.
    """
    M_diag = np.asarray(M_diag, dtype=float)
    beta = np.asarray(beta, dtype=float)
    sigma = float(np.max(beta))
    if sigma == 0.0:
        return np.array(w_star, dtype=float), {"success": True, "nit": 0, "status": 0}
    sq = np.sqrt(M_diag)
    A = G / sq  # a_k = G_k / sqrt(M)
    e = (G @ w_star + c) / sigma
    r = beta / sigma
    nz = A.shape[1]
    K = A.shape[0]

    def objective(x):
        z, s = x[:nz], x[nz:]
        return 0.5 * z @ z + r @ s

    def gradient(x):
        return np.concatenate([x[:nz], r])

    # s_k - (a_k . z + e_k) >= 0 and s_k + (a_k . z + e_k) >= 0.
    eye = np.eye(K)
    C = np.block([[-A, eye], [A, eye]])
    d = np.concatenate([-e, e])
    constraints = {
        "type": "ineq",
        "fun": lambda x: C @ x + d,
        "jac": lambda x: C,
    }
    x0 = np.concatenate([np.zeros(nz), np.abs(e)])
    res = minimize(
        objective,
        x0,
        jac=gradient,
        constraints=[constraints],
        method="SLSQP",
        options={"ftol": ftol, "maxiter": 500},
    )
    w = np.asarray(w_star, dtype=float) + sigma * res.x[:nz] / sq
    return w, {"success": bool(res.success), "nit": int(res.nit), "status": int(res.status)}


def implicit_rollout(
    model: dict,
    gait: dict,
    dt: float,
    duration: float,
    scheme: str = "bdf2",
    ftol: float = SLSQP_FTOL,
) -> dict:
    """The implicit (Moreau-type) time stepping of docs/model.md section 5.4 with the
    exact Coulomb law, each velocity problem solved by :func:`solve_velocity`.

    Prescribed serpentine gaits only. ``duration`` is split into equal steps no longer
    than ``dt``. ``scheme``: ``"euler"`` (backward Euler, positions with the new
    velocity) or ``"bdf2"`` (two backward Euler steps, then variable-step BDF2 on the
    linear and the angular momentum with trapezoidal positions).

    Per step ``t_n -> t_{n+1} = t_n + h``: the shape at ``t_{n+1}`` at the predicted
    heading ``psi_n + h psi_dot_n`` gives the contact directions ``t_i``, ``n_i``, the
    offsets ``rho_i`` and the shape's own link velocities ``b_i``; with
    ``w = (p_dot, psi_dot)`` every link velocity is ``(w_1, w_2) + w_3 perp(rho_i) + b_i``;
    ``w* = (v*, (H* - H_shape) / I)``; the new velocity minimises
    ``1/2 (w - w*)^T diag(N m, N m, I) (w - w*) + h' sum_i (F_t |t_i . v_i| + F_n |n_i . v_i|)``.

    Returns a dict with ``t``, ``com``, ``heading``, ``com_vel``, ``psi_dot``, ``theta``,
    ``links``, ``kappa`` at every step (index 0 the start), ``slsqp_failures`` (steps
    whose optimiser did not report success) and ``stuck`` (per step, the number of
    contact directions that stick: ``|t_i . v_i|`` or ``|n_i . v_i|`` below
    :data:`STICK_SPEED`).
    """
    if scheme not in ("euler", "bdf2"):
        raise ValueError(f"scheme must be 'euler' or 'bdf2', got {scheme!r}")
    ode = SnakeODE(model, gait)
    if ode.valve_driven:
        raise ValueError("implicit_rollout takes a prescribed serpentine gait")
    n, m, J = ode.n, ode.m, ode.J
    steps = int(np.ceil(duration / dt * (1.0 - 1e-12)))
    h = duration / steps

    p = np.zeros(2)
    psi = 0.0
    v = np.zeros(2)
    psi_dot = 0.0
    _, rho, th0, b = ode.shape(0.0, 0.0)
    H = J * np.sum(th0) + m * np.sum(_cross(rho, b))
    v_prev, H_prev, h_prev = None, None, None
    since_start = 0
    rec = {k: [] for k in ("t", "com", "heading", "com_vel", "psi_dot", "theta", "links", "kappa")}
    failures = 0
    stuck = []

    def record(t):
        kappa = ode.drive(t)
        theta, links = kinematics(model, psi, p, kappa)
        for key, val in (("t", t), ("com", p.copy()), ("heading", psi), ("com_vel", v.copy()),
                         ("psi_dot", psi_dot), ("theta", theta), ("links", links),
                         ("kappa", kappa)):
            rec[key].append(val)

    record(0.0)
    for k in range(steps):
        t1 = (k + 1) * h
        theta, rho, th0, b = ode.shape(psi + h * psi_dot, t1)
        inertia = n * J + m * np.sum(rho * rho)
        H_shape = J * np.sum(th0) + m * np.sum(_cross(rho, b))
        bdf2 = scheme == "bdf2" and since_start >= 2
        if bdf2:
            wr = h / h_prev
            ca = (1 + wr) ** 2 / (1 + 2 * wr)
            cb = wr**2 / (1 + 2 * wr)
            cc = (1 + wr) / (1 + 2 * wr)
            v_star = ca * v - cb * v_prev
            H_star = ca * H - cb * H_prev
            h_eff = cc * h
        else:
            v_star, H_star, h_eff = v, H, h
        w_star = np.array([v_star[0], v_star[1], (H_star - H_shape) / inertia])
        tang, norm = _u(theta), _perp(_u(theta))
        rows, offs, bounds = [], [], []
        for d, F in ((tang, ode.F_t), (norm, ode.F_n)):
            rows.append(np.column_stack([d[:, 0], d[:, 1], _cross(rho, d)]))
            offs.append(np.sum(d * b, axis=1))
            bounds.append(h_eff * F)
        G, c = np.vstack(rows), np.concatenate(offs)
        w, info = solve_velocity(
            np.array([n * m, n * m, inertia]), w_star, G, c, np.concatenate(bounds), ftol=ftol
        )
        failures += not info["success"]
        stuck.append(int(np.sum(np.abs(G @ w + c) < STICK_SPEED)))
        if bdf2:
            p = p + h * 0.5 * (v + w[:2])
            psi = psi + h * 0.5 * (psi_dot + w[2])
        else:
            p = p + h * w[:2]
            psi = psi + h * w[2]
        v_prev, H_prev, h_prev = v, H, h
        v, psi_dot = w[:2].copy(), float(w[2])
        H = inertia * psi_dot + H_shape
        since_start += 1
        record(t1)
    out = {k: np.array(val) for k, val in rec.items()}
    out["slsqp_failures"] = failures
    out["stuck"] = np.array(stuck)
    return out


# ---------------------------------------------------------------------------
# Observations of the learning environment (docs/model.md section 9.3)
# ---------------------------------------------------------------------------


def observations(
    ref: dict,
    k: int,
    task: str = "straight",
    origin=(0.0, 0.0),
    target_heading: float = 0.0,
    goal=None,
    clock_frequency: float = 0.5,
) -> dict[str, np.ndarray]:
    """The observation groups at record ``k`` of a :func:`reference_rollout` of a valve
    drive, by their definitions in the observation table:

    * ``kappa``, ``kappa_dot``: the curvatures and their rates;
    * ``velocity``: ``(u(psi) . p_dot, u_perp(psi) . p_dot)``, forward and to the left;
    * ``heading_rate``: ``psi_dot``;
    * ``heading_error``: ``(sin e, cos e)`` with ``e = wrap(psi_T - psi)`` (straight) or
      ``wrap(bearing of the goal - psi)`` (goal);
    * ``lateral_offset``: ``u_perp(psi_L) . (p - origin)``, ``psi_L`` the target heading
      (straight) or the bearing from the origin to the goal (goal);
    * ``goal_distance``: ``|goal - p|`` (goal task), 0 otherwise;
    * ``valves``: the valve states of the last action; ``clock``: sin, cos of
      ``2 pi clock_frequency t``.
    """
    p = ref["com"][k]
    psi = ref["heading"][k]
    v = ref["com_vel"][k]
    forward, left = _u(psi), _perp(_u(psi))
    origin = np.asarray(origin, dtype=float)
    if task == "goal":
        goal = np.asarray(goal, dtype=float)
        to_goal = goal - p
        e = wrap_angle(np.arctan2(to_goal[1], to_goal[0]) - psi)
        line = goal - origin
        line_heading = np.arctan2(line[1], line[0])
        heading_error = np.array([np.sin(e), np.cos(e)])
        goal_distance = np.hypot(*to_goal)
    elif task == "straight":
        e = wrap_angle(target_heading - psi)
        line_heading = target_heading
        heading_error = np.array([np.sin(e), np.cos(e)])
        goal_distance = 0.0
    else:
        raise ValueError(f"task {task!r} not covered by the reference")
    phase = 2.0 * np.pi * clock_frequency * ref["t"][k]
    return {
        "kappa": ref["kappa"][k],
        "kappa_dot": ref["kappa_dot"][k],
        "velocity": np.array([forward @ v, left @ v]),
        "heading_rate": np.array([ref["psi_dot"][k]]),
        "heading_error": heading_error,
        "lateral_offset": np.array([_perp(_u(line_heading)) @ (p - origin)]),
        "goal_distance": np.array([goal_distance]),
        "valves": ref["valves"][k],
        "clock": np.array([np.sin(phase), np.cos(phase)]),
    }


# ---------------------------------------------------------------------------
# Comparisons with the core
# ---------------------------------------------------------------------------


def max_errors(traj, ref: dict, keys, ref_key: dict | None = None) -> dict[str, float]:
    """``max |traj.key - ref[ref_key.get(key, key)]|`` per key, for a core ``Trajectory``
    (or anything with those attributes) against a reference rollout of the same records."""
    ref_key = ref_key or {}
    out = {}
    for key in keys:
        got = np.asarray(getattr(traj, key))
        want = np.asarray(ref[ref_key.get(key, key)])
        if got.shape != want.shape:
            raise ValueError(f"{key}: core {got.shape} against reference {want.shape}")
        out[key] = float(np.max(np.abs(got - want)))
    return out


def report(label: str, errs: dict[str, float]) -> None:
    """Print the errors of :func:`max_errors` on one line (seen with ``pytest -s``)."""
    print(f"\n[{label}] " + ", ".join(f"{k} {v:.2e}" for k, v in errs.items()))
