"""Compiled closed loops of the paper's elbow: the whole 1-DOF controller and plant in one Numba loop.

These loops call the very kernels the reference (Python-stepped) path uses --
:func:`limbctl.plants.muscle.pair_terms`, :func:`limbctl.control.controller.allocate_pair`,
:func:`limbctl.plants.limb.step_limb` / :func:`limbctl.plants.limb.euler_update`,
:func:`limbctl.plants.activation.activation_step`, :func:`limbctl.reference.targets.reference_point`
-- so there is one source for every equation; only the time loop moves into
compiled code. Tests check both paths agree to rounding.

Two forms: :func:`run_single` records every control instant of one limb;
:func:`run_batch` advances ``n`` independent limbs (own parameters, gains and
targets) and returns their final states.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from limbctl.control.controller import pair_excitations, pid_acceleration
from limbctl.numba_util import borrowed
from limbctl.plants.activation import activation_update
from limbctl.plants.limb import (
    P_INERTIA,
    P_TAU_ACT,
    P_TAU_DEACT,
    euler_update,
    gravity_torque,
    step_limb,
)
from limbctl.plants.muscle import (
    PR_R1,
    PR_R2,
    PR_SRS_1,
    PR_SRS_2,
    anchor_update,
    fiber_lengths,
    pair_terms,
)
from limbctl.reference.targets import reference_point


@njit(cache=True, inline="always")
def control_limb(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode):
    """One update of the feedback-linearizing PID for one elbow: the pair law
    (:func:`limbctl.control.controller.pid_acceleration`, the elbow's rigid-body torque ``I v - g(q)``,
    :func:`limbctl.control.controller.pair_excitations`), as :class:`~limbctl.control.controller.FeedbackLinearizingController`
    and the core's Hill-pair law call it.

    Returns ``(e1, e2, saturated, err, g1, g2, fp1, fp2, grav)``: the
    excitations, the saturation flag, the angle error [rad] for the
    integrator, and the muscle terms and gravity torque at this state (reused
    by the Euler step).
    """
    err = qr - q
    v = pid_acceleration(qr, qdr, qddr, q, qd, z, kp, kd, ki)
    grav = gravity_torque(q, p)
    tau = p[P_INERTIA] * v - grav
    g1, g2, fp1, fp2 = pair_terms(q, qd, p, la1, la2)
    e1, e2, sat, _, _ = pair_excitations(tau, p[PR_R1], p[PR_R2], g1, g2, fp1, fp2, a1, a2, ea, ed, ea, ed, mode)
    return e1, e2, sat, err, g1, g2, fp1, fp2, grav


@njit(cache=True, inline="always")
def _advance_to(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, dt, n_sub, mode, integrator):
    """One control period toward the reference ``(qr, qdr, qddr)``: control, integral, plant.

    ``ea, ed = exp(-dt/tau_act), exp(-dt/tau_deact)``; ``la1, la2``: short-range
    reference lengths. Returns the next ``(q, qd, a1, a2, la1, la2, z)`` and this
    period's ``(e1, e2, saturated)``.
    """
    e1, e2, sat, err, g1, g2, fp1, fp2, grav = control_limb(
        q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode)
    if not sat:
        z += err * dt
    if integrator == 1:
        a1n = activation_update(a1, e1, ea, ed)
        a2n = activation_update(a2, e2, ea, ed)
        qn, qdn = euler_update(q, qd, a1n, a2n, g1, g2, fp1, fp2, grav, 0.0, dt, p)
    else:
        qn, qdn, a1n, a2n = step_limb(q, qd, a1, a2, e1, e2, la1, la2, 0.0, dt, n_sub, p)
    la1, la2 = anchor_update(q, p, la1, la2, dt)
    return qn, qdn, a1n, a2n, la1, la2, z, e1, e2, sat


@njit(cache=True)
def run_single(p, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode, integrator,
               q_out, qd_out, e_out, a_out, sat_out):
    """Closed loop of one limb for ``n_steps`` periods, recording every instant.

    Parameters
    ----------
    p : (N_PARAMS,) packed limb row (:func:`limbctl.plants.limb.pack`)
    q_start : float, initial angle [rad]; the limb starts at rest
    a_start : (2,) initial activations [-]
    kind, q0, q1, prm : reference (:func:`limbctl.reference.targets.reference_point`)
    gains : (3,) ``kp, kd, ki`` [1/s^2, 1/s, 1/s^3]
    dt : control period [s]; n_sub : RK4 substeps; mode : Allocation; integrator : Integrator
    q_out, qd_out : (n_steps+1,) out; e_out, a_out : (n_steps+1, 2) out; sat_out : (n_steps+1,) bool out
    """
    q, qd, a1, a2, z = q_start, 0.0, a_start[0], a_start[1], 0.0
    la1, la2 = fiber_lengths(q_start, p)
    kp, kd, ki = gains[0], gains[1], gains[2]
    ea, ed = math.exp(-dt / p[P_TAU_ACT]), math.exp(-dt / p[P_TAU_DEACT])
    for k in range(n_steps + 1):
        q_out[k], qd_out[k], a_out[k, 0], a_out[k, 1] = q, qd, a1, a2
        qr, qdr, qddr = reference_point(kind, q0, q1, prm, k * dt)
        qn, qdn, a1n, a2n, la1n, la2n, zn, e1, e2, sat = _advance_to(
            q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, dt, n_sub, mode, integrator)
        e_out[k, 0], e_out[k, 1], sat_out[k] = e1, e2, sat
        if k < n_steps:
            q, qd, a1, a2, la1, la2, z = qn, qdn, a1n, a2n, la1n, la2n, zn
            if not (math.isfinite(q) and math.isfinite(qd)):
                return k + 1  # diverged at this step
    return -1


BLOCK = 64
"""Limbs advanced together per time step in :func:`run_batch`: independent limbs
interleave in the CPU's pipelines, where one limb alone is a serial dependency chain."""


@njit(cache=True)
def run_batch(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode, integrator,
              q_out, qd_out, a_out, sat_count):
    """Closed loop of ``n`` independent limbs; final states only.

    Shapes: ``P`` ``(n, N_PARAMS)``; ``q_start, q0, q1`` ``(n,)``; ``a_start``
    ``(n, 2)``; ``gains`` ``(n, 3)``; outputs ``q_out, qd_out`` ``(n,)``,
    ``a_out`` ``(n, 2)``, ``sat_count`` ``(n,)`` (periods with a clipped
    excitation). All limbs share the reference shape ``kind, prm``: its
    normalized profile (a move from 0 to 1) is tabulated once, and each limb
    scales it to its own start and target. Limbs advance in blocks of
    :data:`BLOCK`, a whole block per time step. Returns the index of the
    first limb that diverged, or -1.
    """
    P = borrowed(P)
    n = P.shape[0]
    prof = np.empty((n_steps, 3))
    for k in range(n_steps):
        prof[k, 0], prof[k, 1], prof[k, 2] = reference_point(kind, 0.0, 1.0, prm, k * dt)
    q = q_start.copy()
    qd = np.zeros(n)
    a1 = a_start[:, 0].copy()
    a2 = a_start[:, 1].copy()
    la1 = np.empty(n)
    la2 = np.empty(n)
    for i in range(n):
        la1[i], la2[i] = fiber_lengths(q[i], P[i])
    z = np.zeros(n)
    srs = np.any(P[:, PR_SRS_1] != 0.0) or np.any(P[:, PR_SRS_2] != 0.0)
    ea = np.exp(-dt / P[:, P_TAU_ACT])
    ed = np.exp(-dt / P[:, P_TAU_DEACT])
    n_sat = np.zeros(n, dtype=np.int64)
    for b0 in range(0, n, BLOCK):
        b1 = min(b0 + BLOCK, n)
        for k in range(n_steps):
            y, yd, ydd = prof[k, 0], prof[k, 1], prof[k, 2]
            for i in range(b0, b1):
                D = q1[i] - q0[i]
                if srs:
                    q[i], qd[i], a1[i], a2[i], la1[i], la2[i], z[i], e1, e2, sat = _advance_to(
                        q[i], qd[i], a1[i], a2[i], la1[i], la2[i], z[i], q0[i] + D * y, D * yd, D * ydd, P[i],
                        gains[i, 0], gains[i, 1], gains[i, 2], ea[i], ed[i], dt, n_sub, mode, integrator)
                else:  # no short-range stiffness anywhere: the reference lengths play no part
                    q[i], qd[i], a1[i], a2[i], _, _, z[i], e1, e2, sat = _advance_to(
                        q[i], qd[i], a1[i], a2[i], 0.0, 0.0, z[i], q0[i] + D * y, D * yd, D * ydd, P[i],
                        gains[i, 0], gains[i, 1], gains[i, 2], ea[i], ed[i], dt, n_sub, mode, integrator)
                n_sat[i] += sat
    bad = -1
    for i in range(n):
        q_out[i], qd_out[i], a_out[i, 0], a_out[i, 1], sat_count[i] = q[i], qd[i], a1[i], a2[i], n_sat[i]
        if bad < 0 and not (math.isfinite(q[i]) and math.isfinite(qd[i])):
            bad = i
    return bad
