"""The law on antagonist Hill pairs, in one place: the period kernel every pair path calls and its pieces.

Per control period ``dt`` at the current state (Cruz Ruiz, Pontonnier & Dumont 2014, eqs. 3-5):

1. PID with every pole at ``-omega_n`` (eq. 4, :func:`pid_acceleration`);
2. the plant's rigid-body torque for that acceleration, ``tau = M v + bias - passive``: MuJoCo's
   ``mj_mulM``, ``qfrc_bias`` and ``qfrc_passive`` on a MuJoCo body (the avatar,
   :class:`~limbctl.plants.hill_pairs.HillPairs`), or ``I v + bias - passive`` with a diagonal
   inertia ``I`` (the paper's one-DOF elbow, ``bias = -G(q)``: :class:`~limbctl.plants.limb.ElbowPlant`);
3. the pair's muscle terms ``F = F_p + G a`` (eq. 1, :func:`limbctl.plants.muscle.pair_terms`), at the
   measured state or the planned one (:class:`~limbctl.control.controller.Linearization`);
4. eq. 3 solved for the excitations, the allocation the only part that depends on the muscle kind:
   here the closed form for one pair per DOF (:func:`allocate_pair`: the pulling muscle of Bonnet et al.
   2009 with the activation box of :func:`limbctl.plants.activation.activation_box` and the inverse
   activation :func:`limbctl.plants.activation.excitation_update`, or the paper's pseudo-inverse;
   co-contraction and stiffness targets in the pair's null space);
5. conditional integration of the PID's error (Astrom & Hagglund 2006 sec. 3.5, :func:`integrate_error`).

:func:`pair_law_period` is that period over arrays; :func:`pair_joint` is steps 4-5 for one joint,
which the elbow's scalar and SIMD-lane loops (:mod:`limbctl.loop.elbow`) and the controller over a
plant that evaluates its own muscles (:func:`pair_law_batch`: OpenSim's elbow, MuJoCo's) call
directly. :func:`run_pair_periods` is the compiled segment on a MuJoCo body;
:class:`limbctl.loop.muscle_loop.MuscleLoop`'s Python-stepped path calls :func:`pair_law_period` once
per period, and :class:`~limbctl.control.controller.FeedbackLinearizingController` calls it through
:func:`pair_period_plant` (the Python-stepped twins the tests compare against).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from limbctl.mjlib import mj_mulM
from limbctl.numba_util import borrowed
from limbctl.plants.activation import activation_box, activation_update, excitation_update
from limbctl.plants.hill_pairs import PairArrays, PairModel, pair_step
from limbctl.plants.muscle import FAST, PR_R1, PR_R2, pair_stiffness_terms, pair_terms
from limbctl.plants.divergence import DIV_OK, NO_STATE, Q_BEYOND_RANGE, QD_MAX, state_divergence

ST_EXACT, ST_INFEASIBLE = 0, 1
"""A pair period's status: every joint's excitations met the torque, or one was clipped
(:class:`limbctl.control.law.PeriodStatus`)."""
DIVERGED = 3
"""Recorded status of the period after which the state failed its check."""

SAT_TOL = 1e-12
"""How far beyond [0, 1] an excitation may fall by rounding before it counts as saturated [-]
(the inversion's 1/(1-E) ~ 40 lifts a 1e-16 rounding to ~1e-14)."""


# --- the pieces ----------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def pid_acceleration(qr, qdr, qddr, q, qd, z, kp, kd, ki):
    """Eq. 4: ``v = qdd_r + K_d (qd_r - qd) + K_p (q_r - q) + K_i z`` [rad/s^2] for one joint."""
    return qddr + kd * (qdr - qd) + kp * (qr - q) + ki * z


@njit(cache=True, inline="always")
def integrate_error(z, err, dt, saturated):
    """Conditional integration (Astrom & Hagglund 2006, sec. 3.5): the PID's integral ``z`` [rad s]
    advanced by the error ``err`` [rad] over ``dt`` [s], held where an excitation saturated."""
    return z if saturated else z + err * dt


@njit(cache=True, inline="always")
def pair_targets(T, g1, g2, a1, a2, ea1, ed1, ea2, ed2, cc=0.0, k_target=0.0, dk1=0.0, dk2=0.0, k0=0.0):
    """The activations ``(t1, t2)`` a pair must reach after one period to give active torque ``T``
    (:data:`Allocation.SELECT`: the pulling muscle, Bonnet et al. 2009, lifted along the null space
    ``(-g2, g1)`` to the co-contraction ``cc`` or the target stiffness ``k_target``).

    Arguments as :func:`allocate_pair`. Returns ``(t1, t2, pull, lifted, unreachable, blocked)``:
    ``pull`` the pulling muscle (0 none, 1 flexor, 2 extensor); ``lifted`` whether the null-space
    move was taken; ``blocked`` 1 or 2 when the pulling muscle cannot give force (``g = 0``), else 0.
    """
    unreachable = False
    t1, hi1 = activation_box(a1, ea1, ed1)  # both relaxed (e = 0): the box's lower end
    t2, hi2 = activation_box(a2, ea2, ed2)
    dT = T - g1 * t1 - g2 * t2
    pull = 0
    if dT > 0.0:
        if g1 <= 1e-12:
            return t1, t2, 1, False, unreachable, 1
        t1 += dT / g1
        pull = 1
    elif dT < 0.0:
        if g2 >= -1e-12:
            return t1, t2, 2, False, unreachable, 2
        t2 += dT / g2
        pull = 2
    if k_target > 0.0:
        # stiffness is affine in the activations: solve for the null-space amount
        n1, n2 = -g2, g1
        m = n1 if n1 > n2 else n2
        slope = (dk1 * n1 + dk2 * n2) / m if m > 0.0 else 0.0
        need = k_target - (k0 + dk1 * t1 + dk2 * t2)
        lam = 0.0
        # a slope within rounding of zero (antagonists' slopes cancelling) cannot stiffen the joint
        if slope > 1e-9 * (abs(dk1) + abs(dk2)) + 1e-12 and need >= 0.0:
            lam = need / slope
            # no further than full excitation of either muscle (the box's upper end) can take it this period
            lam_max = np.inf
            if n1 > 0.0:
                lam_max = min(lam_max, (hi1 - t1) * m / n1)
            if n2 > 0.0:
                lam_max = min(lam_max, (hi2 - t2) * m / n2)
            if lam > lam_max:
                lam = max(lam_max, 0.0)
                unreachable = True
        else:  # below the stiffness the net torque alone gives, or co-contraction cannot stiffen
            unreachable = abs(need) > 1e-9 * k_target
    elif cc > 0.0:
        # the least co-contraction that lifts the less active muscle of the pair to cc
        lam = 0.0
        n1, n2 = -g2, g1
        m = n1 if n1 > n2 else n2
        if m > 0.0:
            l1 = (cc - t1) * m / n1 if n1 > 0.0 else 0.0
            l2 = (cc - t2) * m / n2 if n2 > 0.0 else 0.0
            lam = max(0.0, max(l1, l2))
    else:
        lam = 0.0
    if lam > 0.0:
        n1, n2 = -g2, g1
        m = n1 if n1 > n2 else n2
        t1 += lam * n1 / m
        t2 += lam * n2 / m
    return t1, t2, pull, lam > 0.0, unreachable, 0


@njit(cache=True, inline="always")
def allocate_pair(T, g1, g2, a1, a2, ea1, ed1, ea2, ed2, mode, cc=0.0, k_target=0.0, dk1=0.0, dk2=0.0, k0=0.0):
    """Excitations of one antagonist pair that give active torque ``T`` after one period.

    Parameters
    ----------
    T : float
        Torque the active fibers must give at the end of the period [N m].
    g1, g2 : float
        Torque per unit activation ``r_j F0_j f_l,j f_v,j`` [N m]; ``g1 > 0``
        (flexor), ``g2 < 0`` (extensor).
    a1, a2 : float
        Current activations [-].
    ea1, ed1, ea2, ed2 : float
        ``exp(-dt/tau_act)`` and ``exp(-dt/tau_deact)`` of each muscle [-]
        (:func:`limbctl.plants.activation.period_decay`).
    mode : int
        An :class:`~limbctl.control.controller.Allocation` value.
    cc : float
        Co-contraction level [-]: the activation of the less active muscle of
        the pair. The exact (least-activation) solution is moved along the
        null space of the allocation, ``(-g2, g1)``, just far enough; the net
        torque does not change.
    k_target : float
        Joint stiffness to reach [N m/rad] (0: off). Overrides ``cc`` with the
        co-contraction that gives ``k0 + dk1 a1' + dk2 a2' = k_target``.
    dk1, dk2, k0 : float
        Stiffness per unit activation of each muscle and passive stiffness
        [N m/rad] (:func:`limbctl.plants.muscle.pair_stiffness_terms`).

    Returns
    -------
    (e1, e2, saturated, unreachable) : (float, float, bool, bool)
        Excitations in [0, 1]; whether any was clipped (or the pulling muscle
        could not give force: ``g = 0``, then it is fully excited); whether
        ``k_target`` cannot be reached by co-contraction at this state.
    """
    unreachable = False
    if mode == 1:
        # paper eq. 5 (consistent form, NOTES.md): u = A^T (A A^T)^-1 (T - b)
        A1 = (1.0 - ea1) * g1
        A2 = (1.0 - ea2) * g2
        rhs = T - g1 * a1 * ea1 - g2 * a2 * ea2
        den = A1 * A1 + A2 * A2
        if den <= 1e-300:
            return 1.0, 1.0, True, unreachable
        e1 = A1 * rhs / den
        e2 = A2 * rhs / den
    else:
        t1, t2, pull, lifted, unreachable, blocked = pair_targets(T, g1, g2, a1, a2, ea1, ed1, ea2, ed2, cc,
                                                                  k_target, dk1, dk2, k0)
        if blocked == 1:
            return 1.0, 0.0, True, unreachable
        if blocked == 2:
            return 0.0, 1.0, True, unreachable
        if lifted:
            e1 = excitation_update(a1, t1, ea1, ed1)
            e2 = excitation_update(a2, t2, ea2, ed2)
        else:
            # the relaxed muscle gets exactly e = 0
            e1 = excitation_update(a1, t1, ea1, ed1) if pull == 1 else 0.0
            e2 = excitation_update(a2, t2, ea2, ed2) if pull == 2 else 0.0
    # clip to [0, 1]; beyond rounding (SAT_TOL) that is saturation. A co-contraction capped at full
    # excitation lands on 1 in exact arithmetic, and must not be flagged by the last bit's luck
    sat = e1 < -SAT_TOL or e1 > 1.0 + SAT_TOL or e2 < -SAT_TOL or e2 > 1.0 + SAT_TOL
    e1 = min(max(e1, 0.0), 1.0)
    e2 = min(max(e2, 0.0), 1.0)
    return e1, e2, sat, unreachable


@njit(cache=True, inline="always")
def pair_excitations(tau, r1, r2, g1, g2, fp1, fp2, a1, a2, ea1, ed1, ea2, ed2, mode, cc=0.0, k_target=0.0,
                     dk1=0.0, dk2=0.0, k0=0.0):
    """Eq. 3 for one joint's pair: the active torque ``T = tau - (r1 fp1 + r2 fp2)`` the fibers must
    give (``tau``: the rigid-body torque of the PID's acceleration [N m]; ``r``: moment arms [m];
    ``g``, ``fp``: force per activation and passive force [N] at the state the muscles are inverted
    at), shared by :func:`allocate_pair` with torque per activation ``r g``. Returns
    ``(e1, e2, saturated, unreachable, T)``."""
    T = tau - (r1 * fp1 + r2 * fp2)
    e1, e2, sat, unreach = allocate_pair(T, r1 * g1, r2 * g2, a1, a2, ea1, ed1, ea2, ed2, mode, cc, k_target,
                                         dk1, dk2, k0)
    return e1, e2, sat, unreach, T


@njit(cache=True, inline="always")
def pair_joint(tau, r1, r2, g1, g2, fp1, fp2, a1, a2, ea1, ed1, ea2, ed2, mode, cc, k_target, dk1, dk2, k0,
               z, err, dt):
    """Steps 4-5 of the period for one joint: :func:`pair_excitations` and :func:`integrate_error` of the
    PID's integral ``z`` [rad s] by the angle error ``err`` [rad]. Every pair path calls it: the period
    kernel (:func:`pair_law_period`), the controller over its plant's own muscles (:func:`pair_law_batch`)
    and the elbow's scalar and lane loops. Returns ``(e1, e2, saturated, unreachable, T, z')``."""
    e1, e2, sat, unreach, T = pair_excitations(tau, r1, r2, g1, g2, fp1, fp2, a1, a2, ea1, ed1, ea2, ed2, mode,
                                               cc, k_target, dk1, dk2, k0)
    return e1, e2, sat, unreach, T, integrate_error(z, err, dt, sat)


# --- the period kernel ---------------------------------------------------------------------------

@njit(cache=True, fastmath=FAST, inline="always")
def pair_law_period(ma, da, PM, qpos, qvel, bias, passive, inertia, PW, A, LA, LAP, z, cc, kt, ref, k,
                    kp, kd, ki, dt, mode, planned, want_resid):
    """One period of the law on Hill pairs at the current state, toward the reference row ``ref[k]``
    ``(3, n)`` (``q*, qd*, qdd*``; read in place: a row view per period would cost reference counting).

    The plant's terms are read through arrays: ``qpos``/``qvel`` at ``PM.qadr``/``PM.dadr`` (a MuJoCo
    body's ``qpos``/``qvel``, or the elbow's ``q``/``qd`` with ``qadr = dadr = 0..n-1``), ``bias`` and
    ``passive`` at ``PM.dadr`` [N m] (MuJoCo's ``qfrc_bias``/``qfrc_passive``; the elbow's ``-G(q)`` and
    zeros), and the inertia: ``inertia`` ``(n,)`` [kg m^2] the diagonal of a plant whose joints are
    independent (the elbow; ``ma, da`` then unused), or, with no rows, MuJoCo's ``mj_mulM`` at the
    addresses ``ma, da`` (``mj_step1`` has run). ``PM``: :class:`~limbctl.plants.hill_pairs.PairModel`;
    ``PW``: :class:`~limbctl.plants.hill_pairs.PairArrays`, into which the kernel writes the state
    ``q, qd``, the excitations ``E``, the forces ``force`` and torques ``tau_m`` at the period's start
    (activations ``A``), per joint ``sat`` (an excitation clipped) and ``unreach`` (``kt`` out of reach),
    and, if ``want_resid``, ``resid``: the active torque the chosen excitations give after the period
    minus the one asked [N m]. The muscles are inverted at the measured state or, with ``planned``, at
    the reference with the reference lengths ``LAP``; co-contraction ``cc`` / target stiffness ``kt``
    ``(n,)`` in the pair's null space; ``mode`` an :class:`~limbctl.control.controller.Allocation`.
    Integrates ``z`` where not saturated. Returns :data:`ST_EXACT`, or :data:`ST_INFEASIBLE` if any
    joint saturated.

    Declared with the hot kernels' fast-math flags (:data:`~limbctl.plants.muscle.FAST`) and inlined:
    called from a compiled loop it takes that loop's flags (:func:`run_pair_periods`: ``FAST``;
    :func:`pair_period_plant`: none, the elbow's exact arithmetic).
    """
    qadr, dadr, P, EA, ED = PM.qadr, PM.dadr, PM.rows, PM.EA, PM.ED
    q, qd, E, force, tau_m, sat, unreach, resid, Mv, vfull = (PW.position, PW.qd, PW.excitation, PW.force, PW.tau_m,
                                                               PW.sat, PW.unreach, PW.resid, PW.Mv, PW.vfull)
    n = q.shape[0]
    for j in range(n):
        q[j] = qpos[qadr[j]]
        qd[j] = qvel[dadr[j]]
    for j in range(n):  # eq. 4
        vfull[dadr[j]] = pid_acceleration(ref[k, 0, j], ref[k, 1, j], ref[k, 2, j], q[j], qd[j], z[j], kp, kd, ki)
    if inertia.shape[0] == 0:  # a MuJoCo body: M v
        mj_mulM(ma, da, Mv.ctypes.data, vfull.ctypes.data)
    else:  # independent joints: I v
        for j in range(n):
            Mv[dadr[j]] = inertia[j] * vfull[dadr[j]]
    status = ST_EXACT
    for j in range(n):
        p = P[j]
        dj = dadr[j]
        tau = Mv[dj] + bias[dj] - passive[dj]
        g1, g2, fp1, fp2 = pair_terms(q[j], qd[j], p, LA[j, 0], LA[j, 1])  # the muscles as they are
        if planned:  # the state the controller inverts them at (Linearization)
            qc, qdc, la1, la2 = ref[k, 0, j], ref[k, 1, j], LAP[j, 0], LAP[j, 1]
            c1, c2, cp1, cp2 = pair_terms(qc, qdc, p, la1, la2)
        else:
            qc, qdc, la1, la2 = q[j], qd[j], LA[j, 0], LA[j, 1]
            c1, c2, cp1, cp2 = g1, g2, fp1, fp2
        dk1, dk2, k0 = 0.0, 0.0, 0.0
        if kt[j] > 0.0:
            dk1, dk2, k0 = pair_stiffness_terms(qc, qdc, p, la1, la2)
        e1, e2, s, u, T, z[j] = pair_joint(tau, p[PR_R1], p[PR_R2], c1, c2, cp1, cp2, A[j, 0], A[j, 1], EA[j, 0],
                                           ED[j, 0], EA[j, 1], ED[j, 1], mode, cc[j], kt[j], dk1, dk2, k0, z[j],
                                           ref[k, 0, j] - q[j], dt)
        E[j, 0], E[j, 1] = e1, e2
        sat[j], unreach[j] = s, u
        f1 = fp1 + A[j, 0] * g1
        f2 = fp2 + A[j, 1] * g2
        force[j, 0], force[j, 1] = f1, f2
        tau_m[j] = p[PR_R1] * f1 + p[PR_R2] * f2
        if want_resid:
            a1n = activation_update(A[j, 0], e1, EA[j, 0], ED[j, 0])
            a2n = activation_update(A[j, 1], e2, EA[j, 1], ED[j, 1])
            resid[j] = p[PR_R1] * c1 * a1n + p[PR_R2] * c2 * a2n - T
        if s:
            status = ST_INFEASIBLE
    return status


@njit(cache=True)
def pair_period_plant(ma, da, PM, qpos, qvel, bias, passive, inertia, PW, A, LA, LAP, z, cc, kt, ref, kp, kd, ki,
                      dt, mode, planned):
    """:func:`pair_law_period` with no fast-math, for a Python-stepped plant of Hill pairs
    (:meth:`~limbctl.control.controller.FeedbackLinearizingController.update` over its
    :class:`~limbctl.plants.plant.LawTerms`): the paper's elbow (``inertia`` its diagonal, ``ma, da``
    unused) or the avatar's :class:`~limbctl.plants.skeleton.SkeletonPlant` (MuJoCo's ``M v``).
    ``ref`` ``(1, 3, n)``. Returns the period's status."""
    return pair_law_period(ma, da, PM, qpos, qvel, bias, passive, inertia, PW, A, LA, LAP, z, cc, kt, ref, 0,
                           kp, kd, ki, dt, mode, planned, False)


@njit(cache=True)
def pair_law_batch(tau, R, G, FP, A, EA, ED, mode, CC, KT, DK, K0, err, dt, z, e_out, sat_out, unreach_out):
    """:func:`pair_joint` over ``n`` joints whose muscle terms the plant evaluated itself (OpenSim's,
    MuJoCo's muscles behind a :class:`~limbctl.plants.plant.Plant`), with the rigid-body torque ``tau`` of
    the PID's acceleration given.

    Shapes: ``tau, CC, KT, K0, err, z`` ``(n,)``; ``R, G, FP, A, EA, ED, DK, e_out`` ``(n, 2)``;
    ``sat_out, unreach_out`` ``(n,)`` bool.
    """
    for i in range(tau.shape[0]):
        e1, e2, s, u, _, z[i] = pair_joint(tau[i], R[i, 0], R[i, 1], G[i, 0], G[i, 1], FP[i, 0], FP[i, 1], A[i, 0],
                                           A[i, 1], EA[i, 0], ED[i, 0], EA[i, 1], ED[i, 1], mode, CC[i], KT[i],
                                           DK[i, 0], DK[i, 1], K0[i], z[i], err[i], dt)
        e_out[i, 0], e_out[i, 1], sat_out[i], unreach_out[i] = e1, e2, s, u


@njit(cache=True)
def hold_pairs_kernel(T, G, cc, out):
    """Holding activation, the one place: the activations ``out`` ``(n, 2)`` that give active torques
    ``T`` ``(n,)`` at once: :func:`pair_targets` from relaxed muscles (``a = 0``) with torque per
    activation ``G`` ``(n, 2)`` and co-contraction ``cc`` ``(n,)``. Returns the first joint that cannot
    be held (its pulling muscle gives no force, or it needs activation > 1, or a non-finite one), or -1."""
    bad = -1
    for i in range(T.shape[0]):
        t1, t2, _, _, _, blocked = pair_targets(T[i], G[i, 0], G[i, 1], 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, cc[i])
        out[i, 0], out[i, 1] = t1, t2
        if bad < 0 and (blocked != 0 or not (t1 <= 1.0 and t2 <= 1.0)):
            bad = i
    return bad


# --- the compiled segment on a MuJoCo body -------------------------------------------------------

@njit(cache=True, fastmath=FAST)
def run_pair_periods(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, PW, A, LA, LAP, z, cc, kt,
                     ref, kp, kd, ki, dt, n_sub, mode, planned, k_last, k0, row0, rec_t, rec_q, rec_qd, rec_e,
                     rec_a, rec_f, rec_tau, rec_sat, rec_unreach, rec_status, rec_resid, rec_ref, xfrc_applied, xfrc,
                     qfrc, warn, lastinfo, warn0, div):
    """Periods ``0 .. len(ref)-1`` of :func:`pair_law_period` and :func:`~limbctl.plants.hill_pairs.pair_step`,
    compiled (:func:`limbctl.control.law.run_periods` for Hill pairs). Period ``k`` (the state at
    ``t = (k0 + k) dt``) is recorded in row ``row0 + k`` of each record (``rec_t``, ``rec_ref``: the times
    and the reference rows too). After each period the state is checked
    (:func:`limbctl.plants.divergence.state_divergence`: MuJoCo's warnings, each
    joint's speed and range); returns -1, or the period after which it failed, with
    ``div`` ``(2,)`` set to the check's ``(cause, index)``."""
    # every array without reference counts (numba_util.borrowed; all are arguments, alive for the call):
    # the period functions are inlined, and each array they unpack or each row view (a pair row per
    # joint) would otherwise cost an atomic increment and decrement per period (~10 % of a step)
    b = borrowed
    PM = PairModel(b(PM.qadr), b(PM.dadr), b(PM.rows), b(PM.EA), b(PM.ED), b(PM.tau_act), b(PM.tau_deact),
                   b(PM.joint_range))
    Mv, vfull, qs, qds, force_s, tau_s = b(PW.Mv), b(PW.vfull), b(PW.qs), b(PW.qds), b(PW.force_s), b(PW.tau_s)
    qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied = b(qpos), b(qvel), b(qfrc_bias), b(qfrc_passive), b(qfrc_applied)
    A, LA, LAP, z, cc, kt, ref = b(A), b(LA), b(LAP), b(z), b(cc), b(kt), b(ref)
    rec_t, rec_q, rec_qd, rec_e, rec_a, rec_f = b(rec_t), b(rec_q), b(rec_qd), b(rec_e), b(rec_a), b(rec_f)
    rec_tau, rec_sat, rec_unreach, rec_status, rec_resid = b(rec_tau), b(rec_sat), b(rec_unreach), b(rec_status), b(rec_resid)
    rec_qr, rec_qdr, rec_qddr = b(rec_ref[0]), b(rec_ref[1]), b(rec_ref[2])
    xfrc_applied, xfrc, qfrc = b(xfrc_applied), b(xfrc), b(qfrc)
    qadr, dadr, jrange = PM.qadr, PM.dadr, PM.joint_range
    has_resid = rec_resid.shape[0] > 0
    resid = b(PW.resid)
    n = A.shape[0]
    no_inertia = vfull[:0]  # a MuJoCo body: M v by mj_mulM
    rec_e2, rec_f2 = rec_e.reshape((rec_e.shape[0], n, 2)), rec_f.reshape((rec_f.shape[0], n, 2))  # (flexor, extensor)
    for k in range(ref.shape[0]):
        r = row0 + k
        if has_resid:
            resid = rec_resid[r]
        # the law writes what it finds at the period's start straight into row r of the record (the
        # step only reads it): PairArrays' first eight, as views of the record
        PWr = PairArrays(rec_q[r], rec_qd[r], rec_e2[r], rec_f2[r], rec_tau[r], rec_sat[r], rec_unreach[r], resid, Mv,
                         vfull, qs, qds, force_s, tau_s)
        st = pair_law_period(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, no_inertia, PWr, A, LA, LAP, z, cc,
                             kt, ref, k, kp, kd, ki, dt, mode, planned, has_resid)
        rec_status[r] = st
        rec_t[r] = (k0 + k) * dt
        for j in range(n):
            rec_a[r, 2 * j], rec_a[r, 2 * j + 1] = A[j, 0], A[j, 1]
            rec_qr[r, j], rec_qdr[r, j], rec_qddr[r, j] = ref[k, 0, j], ref[k, 1, j], ref[k, 2, j]
        if k == k_last:
            break
        if xfrc.shape[0] > 0:
            xfrc_applied[:, :] = xfrc[k]
        pair_step(ma, da, PM, qpos, qvel, qfrc_applied, PWr, A, LA, LAP, ref, k, qfrc, n_sub, dt, planned)
        cause, index = state_divergence((NO_STATE,), math.inf, qpos, qvel, qadr, dadr, QD_MAX, jrange, Q_BEYOND_RANGE,
                                        warn, lastinfo, warn0)
        if cause != DIV_OK:
            div[0], div[1] = cause, index
            rec_status[r] = DIVERGED
            return k + 1
    return -1
