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

import copy
import math
from collections import namedtuple

import mujoco
import numpy as np
from numba import njit

from limbctl.control.ground import (GIVE_HOLD, INFO_APPLIED, contact_gap, fell, ground_allocation, record_period_start,
                                    root_acceleration)
from limbctl.mjlib import mj_mulM, mj_step1, mj_step2
from limbctl.numba_util import borrowed
from limbctl.plants.activation import activation_box, activation_update, excitation_update
from limbctl.plants.hill_pairs import (PairArrays, PairModel, pair_period_end, pair_step, pair_substep_forces,
                                       pair_substep_state)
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


@njit(cache=True, fastmath=False)
def pair_period_plant(ma, da, PM, qpos, qvel, bias, passive, inertia, PW, A, LA, LAP, z, cc, kt, ref, kp, kd, ki,
                      dt, mode, planned):
    """:func:`pair_law_period` with no fast-math, for a Python-stepped plant of Hill pairs
    (:meth:`~limbctl.control.controller.FeedbackLinearizingController.update` over its
    :class:`~limbctl.plants.plant.LawTerms`): the paper's elbow (``inertia`` its diagonal, ``ma, da``
    unused) or the avatar's :class:`~limbctl.plants.skeleton.SkeletonPlant` (MuJoCo's ``M v``).
    ``ref`` ``(1, 3, n)``. Returns the period's status."""
    return pair_law_period(ma, da, PM, qpos, qvel, bias, passive, inertia, PW, A, LA, LAP, z, cc, kt, ref, 0,
                           kp, kd, ki, dt, mode, planned, False)


@njit(cache=True, fastmath=False)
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


@njit(cache=True, fastmath=False)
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


# --- the avatar on the ground: the pairs' columns in the ground law's one allocation -------------

PairGroundArrays = namedtuple("PairGroundArrays", (
    "dof_ctl", "dep_master", "slope", "damping", "A", "b", "lo", "hi", "w", "x", "r", "v"))
PairGroundArrays.__doc__ = """Scratch of :func:`pair_ground_period` (:func:`pair_ground_arrays`) for ``n`` joints on a
body of ``nv`` DOFs: ``dof_ctl`` ``(nv,)`` the law's row of each DOF (joint ``j``: ``j``; the free root's six:
``n .. n+5``; :func:`limbctl.control.ground.extended_dof_ctl`), ``dep_master``, ``slope``, ``damping`` ``(nv,)``
(no coupled DOFs, no implicit damping: ``-1``, 0, 0); the allocation's rows ``A`` ``(n+6, 2n)``, ``b``
``(n+6,)``; the activation box ``lo, hi`` and weights ``w`` ``(2n,)``; the next activations ``x`` ``(2n,)``; the
rows' residual ``r`` and accelerations ``v`` ``(n+6,)``."""


def pair_ground_arrays(dof_ctl: np.ndarray, n: int) -> PairGroundArrays:
    """Fresh :class:`PairGroundArrays` for ``n`` joints with the law's ``dof_ctl`` ``(nv,)`` (root rows in).
    ``dof_ctl`` is a writable copy: ``run_periods`` passes its own to ``ground.ground_allocation`` writable too
    (its ``borrowed_fields``), so the allocation compiles under one signature for both callers."""
    nv = dof_ctl.shape[0]
    z = np.zeros
    return PairGroundArrays(np.array(dof_ctl, dtype=np.int64), np.full(nv, -1, np.int64), z(nv), z(nv),
                            z((n + 6, 2 * n)), z(n + 6), z(2 * n), z(2 * n), np.ones(2 * n), z(2 * n), z(n + 6),
                            z(n + 6))


@njit(cache=True, fastmath=FAST, inline="always")
def pair_ground_period(ma, da, PM, qpos, qvel, bias, passive, PW, A, LA, z, ref, k, kp, kd, ki, dt, GR, rr, GX):
    """One period of the law on Hill pairs for a body on a free root with contacts (the avatar's
    ``--root physics``), toward ``ref[k]`` ``(3, n)`` for the joints and the root row ``rr``
    (:data:`~limbctl.control.ground.ROOT_REF`).

    The pairs' torque is affine in their next activations at the period's state (eq. 1 with constant
    moment arms): ``tau_j = r1 (F_p1 + G_1 a1') + r2 (F_p2 + G_2 a2')``, so their columns ``r G`` go into the
    ground law's one allocation (:func:`limbctl.control.ground.ground_allocation`, as MuJoCo's muscles'
    ``R G`` do in :func:`limbctl.control.law.law_period`) with the contact rows MuJoCo reports and the
    root's six unknowns, each pair's activation box (:func:`~limbctl.plants.activation.activation_box`) as
    its bounds and weight 1 (least ``sum a'^2``: within one pair, the pulling muscle of
    :func:`pair_targets`, the other at its box's lower end). The joints' PID is eq. 4, the root's
    :func:`~limbctl.control.ground.root_acceleration` (poles at ``-omega_n``, SO(3)). The excitations
    invert the activation step (:func:`~limbctl.plants.activation.excitation_update`); a joint counts
    saturated where the allocation was not met or an excitation was clipped, and holds its integral
    (:func:`integrate_error`). No co-contraction or stiffness targets here (as for MuJoCo's muscles on
    the ground). ``GR``: :class:`~limbctl.control.ground.GroundArgs`; ``GX``: :class:`PairGroundArrays`;
    ``PW`` as in :func:`pair_law_period` (``resid``: the allocation's row residual [N m]).
    Returns the allocation's status (0 met, 1 infeasible, 2 iteration limit)."""
    qadr, dadr, P, EA, ED = PM.qadr, PM.dadr, PM.rows, PM.EA, PM.ED
    q, qd, E, force, tau_m, sat, unreach, resid, Mv, vfull = (PW.position, PW.qd, PW.excitation, PW.force, PW.tau_m, PW.sat,
                                                               PW.unreach, PW.resid, PW.Mv, PW.vfull)
    Am, bm, lo, hi, x, r, v = GX.A, GX.b, GX.lo, GX.hi, GX.x, GX.r, GX.v
    n = q.shape[0]
    rdof = GR.root_dof
    off = GR.consts.off
    vr = GR.root_v
    for j in range(n):
        q[j] = qpos[qadr[j]]
        qd[j] = qvel[dadr[j]]
    for i in range(vfull.shape[0]):
        vfull[i] = 0.0
    for j in range(n):  # eq. 4
        vfull[dadr[j]] = pid_acceleration(ref[k, 0, j], ref[k, 1, j], ref[k, 2, j], q[j], qd[j], z[j], kp, kd, ki)
    root_acceleration(qpos, qvel, GR.root_qpos, rdof, rr, GR.root_integral, kp, kd, ki, vr, GR.root_error,
                      GR.root_tmp)
    for i in range(6):  # OFF: the root's acceleration is an unknown of the allocation, not in tau
        vfull[rdof + i] = 0.0 if off else vr[i]
    row_err, row_rate, row_acc = GR.work.row_err, GR.work.row_rate, GR.work.row_acc
    for j in range(n):  # each row's errors and reference acceleration, for the balance task (BalanceTask.COM)
        row_err[j], row_rate[j], row_acc[j] = ref[k, 0, j] - q[j], ref[k, 1, j] - qd[j], ref[k, 2, j]
    for i in range(6):
        row_err[n + i], row_rate[n + i], row_acc[n + i] = GR.root_error[i], rr[7 + i] - qvel[rdof + i], rr[13 + i]
    mj_mulM(ma, da, Mv.ctypes.data, vfull.ctypes.data)
    for j in range(n):
        p = P[j]
        dj = dadr[j]
        g1, g2, fp1, fp2 = pair_terms(q[j], qd[j], p, LA[j, 0], LA[j, 1])
        r1, r2 = p[PR_R1], p[PR_R2]
        for c in range(2 * n):
            Am[j, c] = 0.0
        Am[j, 2 * j], Am[j, 2 * j + 1] = r1 * g1, r2 * g2
        bm[j] = Mv[dj] + bias[dj] - passive[dj] - (r1 * fp1 + r2 * fp2)
        v[j] = vfull[dj]
        for c in range(2):
            lo[2 * j + c], hi[2 * j + c] = activation_box(A[j, c], EA[j, c], ED[j, c])
            x[2 * j + c] = min(max(A[j, c], lo[2 * j + c]), hi[2 * j + c])
        f1 = fp1 + A[j, 0] * g1
        f2 = fp2 + A[j, 1] * g2
        force[j, 0], force[j, 1] = f1, f2
        tau_m[j] = r1 * f1 + r2 * f2
    for i in range(6):  # the root's rows: no muscle
        for c in range(2 * n):
            Am[n + i, c] = 0.0
        bm[n + i] = Mv[rdof + i] + bias[rdof + i] - passive[rdof + i]
        v[n + i] = vfull[rdof + i]
    status = ground_allocation(ma, da, GR.layout, Am, bm, lo, hi, GX.w, x, r, GR.work, GR.consts, GX.dof_ctl,
                               GX.dep_master, GX.slope, 0.0, GX.damping, rdof, n, vr, v, GR.points)
    bal, give = GR.consts.balance, GR.work.joint_give
    for j in range(n):
        s = status != 0
        for c in range(2):
            e = excitation_update(A[j, c], x[2 * j + c], EA[j, c], ED[j, c])
            s = s or e < -SAT_TOL or e > 1.0 + SAT_TOL
            E[j, c] = min(max(e, 0.0), 1.0)
        sat[j], unreach[j] = s, False
        resid[j] = r[j]
        hold = s or (bal and abs(give[j]) > GIVE_HOLD)  # the balance task overrode the posture: no windup
        z[j] = integrate_error(z[j], ref[k, 0, j] - q[j], dt, hold)
    s_root, er, zr = GR.work.root_unknowns, GR.root_error, GR.root_integral
    for i in range(6):  # the root's integrals: where its rows are met (OFF: its acceleration did not give way)
        if status == 0 and (not off or abs(s_root[i] - vr[i]) <= 1e-6 * (1.0 + abs(vr[i]))):
            zr[i] += er[i] * dt
    return status


@njit(cache=True, fastmath=FAST, inline="always")
def pair_ground_step(ma, da, PM, qpos, qvel, qfrc_applied, PW, A, LA, LAP, ref, k, qfrc, n_sub, dt, planned, GR):
    """:func:`~limbctl.plants.hill_pairs.pair_step` for a body on the ground: the same substeps, with the
    residual wrench on the root's ``qfrc_applied`` (residuals ``ON``) and, after the first ``mj_step2``,
    the contact forces MuJoCo applied on the rows the law planned (:func:`~limbctl.control.ground.contact_gap`,
    before ``mj_step1`` makes the next rows). Returns the gap [N]."""
    h = dt / n_sub
    n = PW.position.shape[0]
    rdof = GR.root_dof
    wrench = GR.work.wrench
    has_ext = qfrc.shape[0] > 0
    gap = 0.0
    for s in range(n_sub):
        pair_substep_forces(PM, qfrc_applied, PW, A, LA, k, qfrc, s, h)
        if not GR.consts.off:
            for i in range(6):
                qfrc_applied[rdof + i] = (qfrc[k, rdof + i] if has_ext else 0.0) + wrench[i]
        mj_step2(ma, da)
        if s == 0:
            gap = contact_gap(da, GR.layout, GR.work, n)
        mj_step1(ma, da)
        if s + 1 < n_sub:
            pair_substep_state(PM, qpos, qvel, PW)
    pair_period_end(PM, PW, A, LA, LAP, ref, k, dt, planned)
    return gap


@njit(cache=True, fastmath=FAST)
def run_pair_ground_periods(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, PW, A, LA, LAP, z, ref,
                            kp, kd, ki, dt, n_sub, planned, k_last, k0, row0, rec_t, rec_q, rec_qd, rec_e, rec_a,
                            rec_f, rec_tau, rec_sat, rec_unreach, rec_status, rec_resid, rec_ref, xfrc_applied, xfrc,
                            qfrc, warn, lastinfo, warn0, div, GR, GX, GREC):
    """:func:`run_pair_periods` for a body on the ground: :func:`pair_ground_period` and
    :func:`pair_ground_step` per period, the records as there (row ``row0 + k``) and the ground's record
    ``GREC`` (:class:`~limbctl.control.ground.GroundRecord`, row ``k``: the root's pose, the planned and
    applied contact force, their gap, the root wrench, the contact rows), as
    :func:`limbctl.control.law.run_periods` keeps it. Returns -1, the period after which the state failed
    its check (``div`` its cause), or ``-2 - k`` when the body fell after period ``k``
    (:func:`~limbctl.control.ground.fell`)."""
    n = A.shape[0]
    rq = GR.root_qpos
    info, wrench = GR.work.info, GR.work.wrench
    has_resid = rec_resid.shape[0] > 0
    resid = PW.resid
    root_ref = GREC.root_ref
    rec_qr, rec_qdr, rec_qddr = rec_ref[0], rec_ref[1], rec_ref[2]
    rec_e2, rec_f2 = rec_e.reshape((rec_e.shape[0], n, 2)), rec_f.reshape((rec_f.shape[0], n, 2))
    for k in range(ref.shape[0]):
        r = row0 + k
        if has_resid:
            resid = rec_resid[r]
        PWr = PairArrays(rec_q[r], rec_qd[r], rec_e2[r], rec_f2[r], rec_tau[r], rec_sat[r], rec_unreach[r], resid,
                         PW.Mv, PW.vfull, PW.qs, PW.qds, PW.force_s, PW.tau_s)
        st = pair_ground_period(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, PWr, A, LA, z, ref, k, kp, kd, ki,
                                dt, GR, root_ref[k], GX)
        rec_status[r] = st
        rec_t[r] = (k0 + k) * dt
        for j in range(n):
            rec_a[r, 2 * j], rec_a[r, 2 * j + 1] = A[j, 0], A[j, 1]
            rec_qr[r, j], rec_qdr[r, j], rec_qddr[r, j] = ref[k, 0, j], ref[k, 1, j], ref[k, 2, j]
        record_period_start(GREC, k, qpos, rq, info, wrench)
        if k == k_last:
            break
        if xfrc.shape[0] > 0:
            xfrc_applied[:, :] = xfrc[k]
        GREC.contact_gap[k] = pair_ground_step(ma, da, PM, qpos, qvel, qfrc_applied, PWr, A, LA, LAP, ref, k, qfrc,
                                               n_sub, dt, planned, GR)
        for i in range(3):
            GREC.contact_force_applied[k, i] = info[INFO_APPLIED + i]
        cause, index = state_divergence((qpos[rq:rq + 7], qvel[GR.root_dof:GR.root_dof + 6]), math.inf, qpos, qvel,
                                        PM.qadr, PM.dadr, QD_MAX, PM.joint_range, Q_BEYOND_RANGE, warn, lastinfo,
                                        warn0)  # the root's pose and velocity too: finite
        if cause != DIV_OK:
            div[0], div[1] = cause, index
            rec_status[r] = DIVERGED
            return k + 1
        if fell(qpos, rq, root_ref[min(k + 1, root_ref.shape[0] - 1)], GREC.fall_drop, GREC.fall_cos_half_turn):
            return -2 - k
    return -1


CONTACT_KINDS = (int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL),
                 int(mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS))
STANCE_ROOT_WEIGHT = 1e3
"""Weight of the root's six rows against the edge forces' deviation from MuJoCo's at rest in
:func:`standing_contacts` [1/m, 1/rad]: the rows are met to ~1e-6 N, the forces kept as close to MuJoCo's as they allow."""


def standing_contacts(m: mujoco.MjModel, d: mujoco.MjData, root_dof: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A body on a free root standing still at ``d``'s pose (``mj_step1`` current): the contact edge forces that
    hold its root at rest, and the joint torques they leave. ``(rows, f, tau)``: the ``efc`` indices of the contact
    rows ``(k,)``, their forces ``f >= 0`` ``(k,)`` [N] nearest MuJoCo's own at rest (``mj_inverse``, ``qacc = 0``:
    the soft contacts' force at their penetration) for which the root's six rows balance (``J_r^T f = bias_r``,
    a bounded least squares, ``scipy.optimize.lsq_linear``), and the generalized force ``tau = bias - passive - J^T f``
    ``(nv,)`` [N m] the muscles must give. At the avatar's flat-footed ``q = 0`` MuJoCo's forces at rest leave
    ~50 N m of pitch on the root (its centre of mass is not over their centre of pressure): held with those,
    the first periods' allocation cannot move the ankles' activations fast enough to shift the load."""
    from scipy.optimize import lsq_linear

    d2 = copy.copy(d)
    d2.qvel[:] = 0.0
    d2.qacc[:] = 0.0
    mujoco.mj_inverse(m, d2)
    rows = np.flatnonzero(np.isin(d2.efc_type[:d2.nefc], CONTACT_KINDS))
    nv = m.nv
    if mujoco.mj_isSparse(m):
        J = np.zeros((d2.nefc, nv))
        mujoco.mju_sparse2dense(J, d2.efc_J, d2.efc_J_rownnz, d2.efc_J_rowadr, d2.efc_J_colind)
    else:
        J = d2.efc_J[:d2.nefc * nv].reshape(d2.nefc, nv)
    J = J[rows]
    f0 = d2.efc_force[rows].copy()
    tau0 = d2.qfrc_inverse + J.T @ f0  # bias - passive, no contacts
    if rows.size == 0:
        return rows, f0, tau0
    Jr = J[:, root_dof:root_dof + 6].T
    w = STANCE_ROOT_WEIGHT
    sol = lsq_linear(np.vstack([w * Jr, np.eye(rows.size)]), np.concatenate([w * tau0[root_dof:root_dof + 6], f0]),
                     bounds=(0.0, np.inf), method="bvls")
    f = np.maximum(sol.x, 0.0)
    return rows, f, tau0 - J.T @ f
