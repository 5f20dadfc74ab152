"""Which control periods the discrete loop can be stable at.

The controller (:mod:`limbctl.control.controller`) is designed in continuous time: with the
muscles and activation dynamics inverted, every joint is the double integrator
``qdd = v`` under ``v = qdd_r + K_d e' + K_p e + K_i int e``, poles at ``-omega_n``.
It runs at a period ``dt``, and over each period the acceleration is not ``v``:

- The controller chooses the excitation so that the activation *reaches* the
  wanted value at the end of the period (``a' = e (1-E) + a E``, ``E = exp(-dt/tau)``).
  In between, the activation, and so the torque, moves along the exponential from
  the value the last period asked for. The acceleration over ``s in [0, dt]`` is
  ``v_{k-1} + (v_k - v_{k-1}) phi(s)``, ``phi(s) = (1 - exp(-s/tau)) / (1 - E)``:
  a hold of the last command blended into the new one (a ramp for ``dt << tau``,
  a zero-order hold for ``dt >> tau``).
- The integral is a forward sum, ``z_{k+1} = z_k + dt e_k``.

With the state ``(q, qd, z, v_{k-1})`` (about the set point) one period is a linear
map (:func:`loop_matrix`), and the loop is stable iff the spectral radius of its modes that
reach the joint is below 1. With ``ki = 0`` the integral state feeds nothing: its column of
the map is a unit vector, so the map is block-triangular and the integrator's pole at 1 is
unobservable in ``q`` (Kalman's observability decomposition, exact here). It is left out
(:func:`joint_modes`); a numerical rank test for unobservable modes is not used, because the
observability matrix's conditioning falls as ``dt^3`` and its tolerance would decide.
Integrating ``phi`` exactly (the elbow, RK4 with the activations on their exact
exponential) gives, for the critically damped gains (``3 omega_n, 3 omega_n^2,
omega_n^3``), a bound on ``omega_n dt`` that depends on ``dt / tau`` only: 0.456 for
``dt << tau``, 0.492 at Table 1's ``tau = 40 ms`` with ``omega_n = 20 rad/s``
(``dt < 24.6 ms``), 0.667 for ``dt >> tau``. The articulated avatar steps MuJoCo's
semi-implicit Euler once per period with the forces at the period's start (``phi(0) = 0``):
a whole period of delay, and ``omega_n dt < 0.2536`` whatever ``tau`` (``dt < 12.7 ms``
at 20 rad/s). A brute-force integration of the same loop confirms the map; the full
nonlinear elbow stays stable a little beyond the bound (to ~26 ms at 20 rad/s: the
muscles' force-velocity relation damps within the period), the avatar fails between
10 and 15 ms, as the bound says.
"""

from __future__ import annotations

import math

import numpy as np

from limbctl.errors import LimbctlError


def loop_matrix(kp: float, kd: float, ki: float, dt: float, tau: float, n_sub: int | None = None,
                early: bool = False) -> np.ndarray:
    """One control period of the linearized loop, ``x_{k+1} = A x_k``, ``x = (q, qd, z, v_{k-1})``.

    ``kp, kd, ki`` [1/s^2, 1/s, 1/s^3], ``dt`` [s], ``tau``: activation time constant [s].
    ``n_sub=None``: the acceleration profile integrated exactly (the elbow's plant);
    an integer: that many semi-implicit Euler substeps, each with the acceleration at
    its start (MuJoCo's integrator, as :class:`limbctl.plants.skeleton.SkeletonPlant` steps it).
    ``early`` (with ``n_sub``): each substep's acceleration is the one at its end instead, the
    activation after the substep (MuJoCo's ``actearly``: a muscle's force uses the activation the
    step reaches), so the last substep of a period already gives ``v_k``.
    """
    E = math.exp(-dt / tau)
    v = np.array([-kp, -kd, ki, 0.0])  # v_k = -kp q - kd qd + ki z (set point 0)
    vp = np.array([0.0, 0.0, 0.0, 1.0])  # v_{k-1}
    A = np.zeros((4, 4))
    if n_sub is None:
        # int_0^dt phi and int_0^dt int_0^s phi
        p1 = (dt - tau * (1.0 - E)) / (1.0 - E)
        p2 = (0.5 * dt * dt - tau * dt + tau * tau * (1.0 - E)) / (1.0 - E)
        A[0] = np.array([1.0, dt, 0.0, 0.5 * dt * dt]) + p2 * (v - vp)
        A[1] = np.array([0.0, 1.0, 0.0, dt]) + p1 * (v - vp)
    else:
        h = dt / n_sub
        q, qd = np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0, 0.0])
        for s in range(n_sub):
            s_f = s + 1 if early else s  # the instant whose activation the substep's force uses
            w = vp + (v - vp) * (1.0 - math.exp(-s_f * h / tau)) / (1.0 - E)
            qd = qd + h * w
            q = q + h * qd
        A[0], A[1] = q, qd
    A[2] = np.array([-dt, 0.0, 1.0, 0.0])
    A[3] = v
    return A


def joint_modes(A: np.ndarray, ki: float) -> np.ndarray:
    """The part of the map :func:`loop_matrix` whose modes reach the joint angle ``q``.

    With ``ki = 0`` the integral state ``z`` enters no other state (its column of ``A`` is
    the unit vector ``e_z``): its pole at 1 is unobservable in ``q``, and the map on
    ``(q, qd, v_{k-1})`` is returned; else ``A`` itself.
    """
    if ki != 0.0:
        return A
    keep = [0, 1, 3]
    return A[np.ix_(keep, keep)]


def spectral_radius(kp, kd, ki, dt, taus, n_sub=None, early: bool = False) -> float:
    """Largest modulus of the poles that reach the joint (:func:`joint_modes` of :func:`loop_matrix`)
    over the time constants ``taus`` [s]; ``inf`` when one period's map overflows (``dt`` so long
    that the state leaves the floating-point numbers in one period)."""
    def radius(tau):
        with np.errstate(over="ignore", invalid="ignore"):  # an overflowing map is judged below
            A = joint_modes(loop_matrix(kp, kd, ki, dt, tau, n_sub, early), ki)
        if not np.all(np.isfinite(A)):
            return math.inf
        return float(np.max(np.abs(np.linalg.eigvals(A))))

    return max(radius(t) for t in taus)


_X_FLOOR = 1e-12
"""Smallest control period [s] or natural frequency [rad/s] the bound is searched down to."""


def _first_unstable(radius, x_hi: float) -> float:
    """The smallest ``x`` in ``(0, x_hi]`` with ``radius(x) >= 1`` (``radius(x_hi) >= 1``), to 1e-6;
    an ``x`` below :data:`_X_FLOOR` when every ``x`` down to it is unstable."""
    x_lo = x_hi * 1e-4
    while radius(x_lo) >= 1.0:  # x_hi is more than 1e4 times the bound: look lower first
        if x_lo < _X_FLOOR:
            return float(x_lo)
        x_hi, x_lo = x_lo, x_lo * 1e-4
    grid = np.geomspace(x_lo, x_hi, 400)
    bad = next(i for i, x in enumerate(grid) if radius(x) >= 1.0)  # >= 1: radius(grid[0]) < 1
    lo, hi = grid[bad - 1], grid[bad]
    while hi - lo > 1e-6 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if radius(mid) >= 1.0 else (mid, hi)
    return float(lo)


def check_control_period(kp: float, kd: float, ki: float, dt: float, taus, n_sub: int | None = None,
                         wn: float | None = None, early: bool = False) -> float:
    """Refuse a control period ``dt`` [s] at which the discrete loop is unstable; return the radius.

    ``wn`` [rad/s]: the gains are ``PIDGains.critically_damped(wn)``, and the message
    gives the bound on ``wn dt`` and the largest ``dt`` and ``wn``; else the gains are
    explicit and it gives the largest ``dt`` for them. ``n_sub``, ``early``: as in :func:`loop_matrix`.
    """
    rho = spectral_radius(kp, kd, ki, dt, taus, n_sub, early)
    if rho < 1.0:
        return rho
    dt_max = _first_unstable(lambda h: spectral_radius(kp, kd, ki, h, taus, n_sub, early), dt)
    if wn is not None:
        wn_max = _first_unstable(lambda w: spectral_radius(3 * w * w, 3 * w, w ** 3, dt, taus, n_sub, early), wn)
        raise LimbctlError(
            f"--dt {dt:g} s at --wn {wn:g} rad/s: wn*dt = {wn * dt:.4g}, but the discrete loop is stable only "
            f"for wn*dt < {wn * dt_max:.4g} here (largest pole modulus {rho:.3g} >= 1); "
            f"use --dt < {dt_max:.4g} s or --wn < {wn_max:.4g} rad/s")
    raise LimbctlError(
        f"--dt {dt:g} s with --kp {kp:g}, --kd {kd:g}, --ki {ki:g}: the discrete loop is unstable (largest pole "
        f"modulus {rho:.3g} >= 1); these gains need --dt < {dt_max:.4g} s")
