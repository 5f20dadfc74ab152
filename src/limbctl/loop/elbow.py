"""Compiled closed loops of the paper's elbow: the whole 1-DOF controller and plant in one Numba loop.

These loops call the very kernels the reference (Python-stepped) path uses --
:func:`limbctl.plants.muscle.pair_terms`, the pair law's per-joint step :func:`limbctl.control.pair_law.pair_joint`
(its period kernel's, :func:`limbctl.control.pair_law.pair_law_period`),
:func:`limbctl.plants.limb.step_limb` / :func:`limbctl.plants.limb.euler_update`,
:func:`limbctl.plants.activation.activation_step`, :func:`limbctl.reference.targets.reference_point`
-- so there is one source for every equation; only the time loop moves into
compiled code. Tests check both paths agree to rounding.

Two forms: :func:`run_single` records every control instant of one limb;
:func:`run_batch` advances ``n`` independent limbs (own parameters, gains and
targets) and returns their final states. With the Euler integrator the batch runs
as lanes (:func:`run_lanes`): the same period, composed of the same kernels, over a
block of limbs with the limbs innermost and every branch a select, so that LLVM
vectorizes it across limbs (8 per AVX-512 instruction). There alone the muscles'
``exp`` is :func:`limbctl.numba_util.exp_poly` (libm's ``exp`` would keep the loop
scalar: this llvmlite has no vector math library), within 2 ulp of libm's; every
scalar kernel keeps libm's, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from limbctl.control.controller import Allocation
from limbctl.control.pair_law import pair_joint, pid_acceleration
from limbctl.numba_util import borrowed, fixed_view
from limbctl.plants.activation import activation_update, period_decay
from limbctl.plants.divergence import (
    DIV_OK, NO_INDEX, NO_RANGE, NO_STATE, NO_WARNINGS, state_divergence)
from limbctl.plants.limb import (
    P_GX,
    P_GY,
    N_PARAMS,
    P_INERTIA,
    P_TAU_ACT,
    P_TAU_DEACT,
    Integrator,
    euler_update,
    gravity_torque,
    step_limb,
)
from limbctl.plants.muscle import (
    PR_CURVES,
    PR_R1,
    PR_R2,
    PR_SRS_1,
    PR_SRS_2,
    PR_SRT_1,
    PR_SRT_2,
    anchor_relax,
    anchor_update,
    fiber_lengths,
    pair_terms,
    pair_terms_lane,
)
from limbctl.reference.targets import reference_point


@njit(cache=True, inline="always")
def limb_sound(q, qd):
    """The elbow loops' kinds of the divergence check (:func:`limbctl.plants.divergence.state_divergence`):
    the angle [rad] and velocity [rad/s] finite."""
    return state_divergence((q, qd), math.inf, NO_STATE, NO_STATE, NO_INDEX, NO_INDEX, 0.0, NO_RANGE, 0.0,
                            NO_WARNINGS, NO_WARNINGS, NO_WARNINGS)[0] == DIV_OK


@njit(cache=True, inline="always")
def control_limb(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode, dt):
    """One update of the feedback-linearizing PID for one elbow: the pair law's period
    (:func:`limbctl.control.pair_law.pair_law_period`) on a one-DOF plant whose terms are the packed
    row's: :func:`limbctl.control.pair_law.pid_acceleration`, the elbow's rigid-body torque
    ``I v - G(q)``, :func:`limbctl.control.pair_law.pair_joint` (eq. 3 and the conditional integration).

    Returns ``(e1, e2, saturated, z, g1, g2, fp1, fp2, grav)``: the excitations, the saturation flag,
    the PID integral after the period, and the muscle terms and gravity torque at this state (reused
    by the Euler step).
    """
    grav = gravity_torque(q, p)
    g1, g2, fp1, fp2 = pair_terms(q, qd, p, la1, la2)
    e1, e2, sat, zn = control_terms(q, qd, a1, a2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode,
                                    g1, g2, fp1, fp2, grav, dt)
    return e1, e2, sat, zn, g1, g2, fp1, fp2, grav


@njit(cache=True, inline="always")
def control_terms(q, qd, a1, a2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode, g1, g2, fp1, fp2, grav, dt):
    """:func:`control_limb` given the muscle terms ``g1, g2, fp1, fp2`` [N] and the gravity torque
    ``grav`` [N m] at this state. Returns ``(e1, e2, saturated, z')``."""
    v = pid_acceleration(qr, qdr, qddr, q, qd, z, kp, kd, ki)
    tau = p[P_INERTIA] * v - grav
    e1, e2, sat, _, _, zn = pair_joint(tau, p[PR_R1], p[PR_R2], g1, g2, fp1, fp2, a1, a2, ea, ed, ea, ed, mode,
                                       0.0, 0.0, 0.0, 0.0, 0.0, z, qr - q, dt)
    return e1, e2, sat, zn


@njit(cache=True, inline="always")
def _advance_to(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, dt, n_sub, mode, integrator):
    """One control period toward the reference ``(qr, qdr, qddr)``: control, integral, plant.

    ``ea, ed = exp(-dt/tau_act), exp(-dt/tau_deact)``; ``la1, la2``: short-range
    reference lengths. Returns the next ``(q, qd, a1, a2, la1, la2, z)`` and this
    period's ``(e1, e2, saturated)``.
    """
    e1, e2, sat, z, g1, g2, fp1, fp2, grav = control_limb(
        q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode, dt)
    if integrator == 1:
        a1n = activation_update(a1, e1, ea, ed)
        a2n = activation_update(a2, e2, ea, ed)
        qn, qdn = euler_update(q, qd, a1n, a2n, g1, g2, fp1, fp2, grav, 0.0, dt, p)
    else:
        qn, qdn, a1n, a2n = step_limb(q, qd, a1, a2, e1, e2, la1, la2, 0.0, dt, n_sub, p)
    la1, la2 = anchor_update(q, p, la1, la2, dt)
    return qn, qdn, a1n, a2n, la1, la2, z, e1, e2, sat


@njit(cache=True, fastmath=False)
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
    ea, ed = period_decay(dt, p[P_TAU_ACT]), period_decay(dt, p[P_TAU_DEACT])
    for k in range(n_steps + 1):
        q_out[k], qd_out[k], a_out[k, 0], a_out[k, 1] = q, qd, a1, a2
        qr, qdr, qddr = reference_point(kind, q0, q1, prm, k * dt)
        qn, qdn, a1n, a2n, la1n, la2n, zn, e1, e2, sat = _advance_to(
            q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, dt, n_sub, mode, integrator)
        e_out[k, 0], e_out[k, 1], sat_out[k] = e1, e2, sat
        if k < n_steps:
            q, qd, a1, a2, la1, la2, z = qn, qdn, a1n, a2n, la1n, la2n, zn
            if not limb_sound(q, qd):
                return k + 1  # diverged at this step
    return -1


BLOCK = 64
"""Limbs advanced together per time step in :func:`run_batch_limbwise`: independent limbs
interleave in the CPU's pipelines, where one limb alone is a serial dependency chain."""


@njit(cache=True, fastmath=False)
def run_batch_limbwise(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode, integrator,
                       q_out, qd_out, a_out, sat_count):
    """:func:`run_batch` limb by limb: each limb's period by the scalar kernels of :func:`run_single`
    (libm's ``exp``), a block of limbs per time step. The path of the RK4 integrator and of batches
    mixing curve sets; the bench's row to compare the lanes with.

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
    ea, ed = np.empty(n), np.empty(n)
    for i in range(n):
        ea[i], ed[i] = period_decay(dt, P[i, P_TAU_ACT]), period_decay(dt, P[i, P_TAU_DEACT])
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
        if bad < 0 and not limb_sound(q[i], qd[i]):
            bad = i
    return bad


LANE_BLOCK = 64
"""Limbs per block of the lane loop (:func:`_lanes`): a block's scratch (:data:`W_ROWS` rows of
``LANE_BLOCK`` float64, 24 KiB) stays in the L1 cache for all its time steps; LLVM runs 8 limbs per
AVX-512 instruction over it."""

(L_Q, L_QD, L_A1, L_A2, L_LA1, L_LA2, L_Z, L_NSAT, L_Q0, L_D, L_KP, L_KD, L_KI, L_EA, L_ED, L_E1,
 L_E2) = range(17)
L_P = 17
W_ROWS = L_P + N_PARAMS
"""The rows of a block's scratch in :func:`_lanes`, each ``(LANE_BLOCK,)`` over the block's limbs: the state
(angle [rad], velocity [rad/s], activations [-], short-range reference lengths [-], PID integral [rad s],
saturated periods counted), the reference's start [rad] and move [rad], the gains, ``exp(-dt/tau)`` of
activation, deactivation and the short-range yielding [-], then from ``L_P`` the packed limb row
(:func:`limbctl.plants.limb.pack`), one slot a row. One array with rows at constant offsets: LLVM then
sees that the lanes' loads and stores never overlap, with no run-time alias checks (which, for as many
arrays as the state has, it gives up on)."""


@njit(cache=True, inline="always")
def lane_row(W, i):
    """Limb ``i``'s packed row in a block's scratch ``W`` (rows from :data:`L_P`), as a tuple: the
    kernels index it by constant slots as they index a row, and with no array view per lane (a view's
    reference count is a call, and a call keeps the loop scalar) LLVM vectorizes across ``i``."""
    return (W[L_P + 0, i], W[L_P + 1, i], W[L_P + 2, i], W[L_P + 3, i], W[L_P + 4, i], W[L_P + 5, i],
            W[L_P + 6, i], W[L_P + 7, i], W[L_P + 8, i], W[L_P + 9, i], W[L_P + 10, i], W[L_P + 11, i],
            W[L_P + 12, i], W[L_P + 13, i], W[L_P + 14, i], W[L_P + 15, i], W[L_P + 16, i], W[L_P + 17, i],
            W[L_P + 18, i], W[L_P + 19, i], W[L_P + 20, i], W[L_P + 21, i], W[L_P + 22, i], W[L_P + 23, i],
            W[L_P + 24, i], W[L_P + 25, i], W[L_P + 26, i], W[L_P + 27, i], W[L_P + 28, i], W[L_P + 29, i],
            W[L_P + 30, i])


assert N_PARAMS == 31, "lane_row lists the slots of a packed limb row one by one"


@njit(cache=True, inline="always")
def _euler_lane(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, E1, E2, dt, mode, curves,
                gravity):
    """One :attr:`~limbctl.plants.limb.Integrator.EULER` period of one lane: :func:`_advance_to` with
    the muscle terms of :func:`limbctl.plants.muscle.pair_terms_lane` (the polynomial ``exp``), the
    curve set and whether gravity acts constants of the loop, the branches selects, and the
    short-range decays ``E1, E2`` given. Returns ``(q, qd, a1, a2, la1, la2, z, saturated)``."""
    g1, g2, fp1, fp2 = pair_terms_lane(q, qd, p, la1, la2, curves)
    grav = gravity_torque(q, p) if gravity else 0.0
    e1, e2, sat, z = control_terms(q, qd, a1, a2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode,
                                   g1, g2, fp1, fp2, grav, dt)
    a1n = activation_update(a1, e1, ea, ed)
    a2n = activation_update(a2, e2, ea, ed)
    qn, qdn = euler_update(q, qd, a1n, a2n, g1, g2, fp1, fp2, grav, 0.0, dt, p)
    r1, r2 = anchor_relax(q, p, la1, la2, E1, E2)
    srs = p[PR_SRS_1] != 0.0 or p[PR_SRS_2] != 0.0  # as anchor_update: no stiffness, lengths held
    return qn, qdn, a1n, a2n, r1 if srs else la1, r2 if srs else la2, z, sat


@njit(cache=True, inline="always", error_model="numpy")
def _lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, mode, curves, gravity,
           q_out, qd_out, a_out, sat_count):
    """:func:`run_batch` by :attr:`~limbctl.plants.limb.Integrator.EULER` as lanes: limbs in blocks of
    :data:`LANE_BLOCK`; a block's state, constants and parameters copied into one scratch array, a
    row per variable (:data:`W_ROWS`), and all its time steps run with the limbs innermost, so that
    LLVM vectorizes the period across limbs.

    Arguments as :func:`run_batch`. ``curves`` (:class:`~limbctl.plants.muscle.CurveSet`, all limbs
    alike) and ``gravity`` (whether any limb's plane has gravity) are constants of each compiled loop
    (:data:`LANE_KERNELS`), with no branch on them inside; so is ``mode`` (an
    :class:`~limbctl.control.controller.Allocation`): with a run-time mode LLVM unswitches the loop
    on it, and the unswitched copies stay scalar. The muscles' ``exp`` is
    :func:`limbctl.numba_util.exp_poly` (libm's keeps the loop scalar); the per-limb constants
    ``exp(-dt/tau)`` are libm's, as in :func:`run_single`. Returns the first limb that diverged, or -1.
    """
    P = borrowed(P)
    n = P.shape[0]
    prof = np.empty((n_steps, 3))
    for k in range(n_steps):
        prof[k, 0], prof[k, 1], prof[k, 2] = reference_point(kind, 0.0, 1.0, prm, k * dt)
    buf = np.empty(W_ROWS * LANE_BLOCK)
    W = fixed_view(buf, (W_ROWS, LANE_BLOCK))
    bad = -1
    for b0 in range(0, n, LANE_BLOCK):
        m = min(LANE_BLOCK, n - b0)
        for j in range(m):
            i = b0 + j
            p = P[i]
            for r in range(N_PARAMS):
                W[L_P + r, j] = p[r]
            W[L_Q, j], W[L_QD, j], W[L_A1, j], W[L_A2, j], W[L_Z, j], W[L_NSAT, j] = (
                q_start[i], 0.0, a_start[i, 0], a_start[i, 1], 0.0, 0.0)
            W[L_LA1, j], W[L_LA2, j] = fiber_lengths(q_start[i], p)
            W[L_Q0, j], W[L_D, j] = q0[i], q1[i] - q0[i]
            W[L_KP, j], W[L_KD, j], W[L_KI, j] = gains[i, 0], gains[i, 1], gains[i, 2]
            W[L_EA, j], W[L_ED, j] = period_decay(dt, p[P_TAU_ACT]), period_decay(dt, p[P_TAU_DEACT])
            W[L_E1, j], W[L_E2, j] = period_decay(dt, p[PR_SRT_1]), period_decay(dt, p[PR_SRT_2])
        for k in range(n_steps):
            y, yd, ydd = prof[k, 0], prof[k, 1], prof[k, 2]
            for j in range(m):  # the lanes: LLVM vectorizes this loop
                d = W[L_D, j]
                (W[L_Q, j], W[L_QD, j], W[L_A1, j], W[L_A2, j], W[L_LA1, j], W[L_LA2, j], W[L_Z, j],
                 sat) = _euler_lane(
                    W[L_Q, j], W[L_QD, j], W[L_A1, j], W[L_A2, j], W[L_LA1, j], W[L_LA2, j], W[L_Z, j],
                    W[L_Q0, j] + d * y, d * yd, d * ydd, lane_row(W, j), W[L_KP, j], W[L_KD, j], W[L_KI, j],
                    W[L_EA, j], W[L_ED, j], W[L_E1, j], W[L_E2, j], dt, mode, curves, gravity)
                W[L_NSAT, j] += 1.0 if sat else 0.0
        for j in range(m):
            i = b0 + j
            q_out[i], qd_out[i], a_out[i, 0], a_out[i, 1] = W[L_Q, j], W[L_QD, j], W[L_A1, j], W[L_A2, j]
            sat_count[i] = int(W[L_NSAT, j])
            if bad < 0 and not limb_sound(q_out[i], qd_out[i]):
                bad = i
    return bad


@njit(cache=True, fastmath=False, error_model="numpy")
def _lanes_thelen(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, q_out, qd_out, a_out, sat_count):
    return _lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, 0, 0, False, q_out, qd_out, a_out,
                  sat_count)


@njit(cache=True, fastmath=False, error_model="numpy")
def _lanes_thelen_gravity(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, q_out, qd_out, a_out, sat_count):
    return _lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, 0, 0, True, q_out, qd_out, a_out,
                  sat_count)


@njit(cache=True, fastmath=False, error_model="numpy")
def _lanes_degroote(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, q_out, qd_out, a_out, sat_count):
    return _lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, 0, 1, False, q_out, qd_out, a_out,
                  sat_count)


@njit(cache=True, fastmath=False, error_model="numpy")
def _lanes_degroote_gravity(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, q_out, qd_out, a_out, sat_count):
    return _lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, 0, 1, True, q_out, qd_out, a_out,
                  sat_count)


LANE_KERNELS = {(0, False): _lanes_thelen, (0, True): _lanes_thelen_gravity,
                (1, False): _lanes_degroote, (1, True): _lanes_degroote_gravity}
"""The lane loop (:func:`_lanes`) compiled per ``(curves, gravity)``: a :class:`~limbctl.plants.muscle.CurveSet`
value and whether any limb's plane has gravity (the horizontal plane's loop has no trigonometry)."""


def run_lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, curves, gravity,
              q_out, qd_out, a_out, sat_count):
    """:func:`_lanes` (the batch as lanes, see there) with the pulling-muscle allocation
    (:attr:`~limbctl.control.controller.Allocation.SELECT`) by its compiled kernel for ``curves,
    gravity`` (:data:`LANE_KERNELS`). Returns the first limb that diverged, or -1."""
    return LANE_KERNELS[(int(curves), bool(gravity))](P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps,
                                                      q_out, qd_out, a_out, sat_count)


def run_batch(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode, integrator,
              q_out, qd_out, a_out, sat_count):
    """Closed loop of ``n`` independent limbs; final states only.

    Shapes: ``P`` ``(n, N_PARAMS)`` (C-contiguous); ``q_start, q0, q1`` ``(n,)``; ``a_start``
    ``(n, 2)``; ``gains`` ``(n, 3)``; outputs ``q_out, qd_out`` ``(n,)``, ``a_out`` ``(n, 2)``,
    ``sat_count`` ``(n,)`` (periods with a clipped excitation); ``mode`` an :class:`Allocation`, ``integrator`` an
    :class:`Integrator` (their ints accepted; the kernels take ints). All limbs share the reference shape
    ``kind, prm``: its normalized profile (a move from 0 to 1) is tabulated once, and each limb
    scales it to its own start and target. Returns the index of the first limb that diverged, or -1.

    :attr:`~limbctl.plants.limb.Integrator.EULER` with the pulling-muscle allocation and one curve set
    runs as lanes (:func:`run_lanes`): the period vectorized across limbs, the muscles' ``exp`` a
    polynomial within 2 ulp of libm's, so the limbs agree with :func:`run_single` to rounding, not to
    the bit. RK4, the pseudo-inverse or mixed curve sets run limb by limb on the scalar kernels
    (:func:`run_batch_limbwise`).
    """
    if not P.flags.c_contiguous:
        raise ValueError("the packed parameter rows must be a C-contiguous array")
    curves = P[:, PR_CURVES]
    mode, integrator = int(Allocation(mode)), int(Integrator(integrator))  # the kernels take the enums' ints
    if integrator != Integrator.EULER or mode != Allocation.SELECT or P.shape[0] == 0 or np.any(curves != curves[0]):
        return run_batch_limbwise(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode,
                                  integrator, q_out, qd_out, a_out, sat_count)
    gravity = bool(np.any(P[:, P_GX] != 0.0) or np.any(P[:, P_GY] != 0.0))
    return run_lanes(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, int(curves[0]), gravity,
                     q_out, qd_out, a_out, sat_count)
