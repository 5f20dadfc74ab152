"""The control law, compiled once, for any MuJoCo muscle model (:class:`~limbctl.plants.mujoco_model.MuJoCoModel`).

Per control period ``dt`` (``n_sub`` MuJoCo timesteps), at the current state
(Cruz Ruiz, Pontonnier & Dumont 2014, eqs. 3-5, generalized to many muscles per DOF):

1. reference ``(q*, qd*, qdd*)`` on the controlled DOFs;
2. PID with every pole at ``-omega_n`` (:meth:`limbctl.control.controller.PIDGains.critically_damped`):
   ``v = qdd* + K_d (qd* - qd) + K_p (q* - q) + K_i z``, ``z = integral of (q* - q)``;
3. inverse dynamics ``tau = M v + c - passive`` on the controlled DOFs
   (:func:`limbctl.plants.mujoco_terms.controlled_terms`), so the joints become ``qdd = v``;
4. activation bounds: ``0 <= e <= 1`` (within ``ctrlrange``) become a box ``lo <= a' <= hi`` on
   the activations after the period (:func:`~limbctl.plants.mujoco_terms.activation_bounds`);
5. allocation (eq. 3 with many muscles): ``a'`` in the box with ``R (F_p + G a') = tau``, the one
   of least ``sum w a'^2`` (static optimization, :func:`limbctl.control.allocation.static_optimization`);
   when no ``a'`` in the box gives ``tau``, the least-squares residual is reported and the
   integrator of each DOF whose torque is not met is held (conditional integration, Astrom &
   Hagglund 2006 section 3.5);
6. excitations from ``a'`` by inverting MuJoCo's activation dynamics over the period
   (:func:`~limbctl.plants.mujoco_terms.excitation_for`), written to ``ctrl``.

:func:`law_period` is that one period; :func:`run_periods` runs a whole segment with MuJoCo's
``mj_step1``/``mj_step2`` called by symbol, without returning to Python; the Python-stepped path
(``compiled=False``) calls :func:`law_period` once per period and MuJoCo's Python bindings to
step -- the same arithmetic, tested equal.

The same law drives limbctl's own Hill pairs on a MuJoCo body
(:class:`~limbctl.plants.hill_pairs.HillPairs`, the avatar): :func:`pair_law_period` is the
period with the allocation in closed form for one pair per DOF (PairSelect, or the paper's
pseudo-inverse; co-contraction and stiffness targets in the pair's null space), shared with the
elbow's loops (:func:`limbctl.control.controller.pair_excitations`), and :func:`run_pair_periods` its
compiled segment. :class:`limbctl.loop.muscle_loop.MuscleLoop` dispatches on the model's kind.

The loop that runs these kernels, owns ``dt`` and the state, and records them is
:class:`limbctl.loop.muscle_loop.MuscleLoop` (:mod:`limbctl.loop.record` its record).

With a muscle's ``actearly`` off (MyoSuite's default) a period's force comes from the activation
at its start, so the torque the law asks for acts one period later; with it on, and one timestep
per period, the force of the period is ``F_p + G a'`` itself and each step is exactly
``qvel' = qvel + h v``. Either way the remaining tracking error (about 0.15 deg on MyoSuite's
elbow at ``omega_n = 20``) is that of the Euler integration of the continuous reference, not of
the linearization.
"""


from __future__ import annotations

import enum
import math

import mujoco
import numpy as np
from numba import njit

from limbctl.control.allocation import (
    STATUS_EXACT,
    STATUS_INFEASIBLE,
    STATUS_ITERATION_LIMIT,
    make_work,
    static_optimization,
)
from limbctl.plants.activation import activation_update
from limbctl.control.controller import pair_excitations, pid_acceleration
from limbctl.numba_util import borrowed
from limbctl.mjlib import mj_mulM, mj_step1, mj_step2
from limbctl.plants.muscle import FAST, PR_R1, PR_R2, pair_stiffness_terms, pair_terms
from limbctl.plants.hill_pairs import pair_step
from limbctl.plants.skeleton import DIV_OK, state_check
from limbctl.plants.mujoco_model import MJ_MAXVAL, MuJoCoModel
from limbctl.plants.mujoco_terms import (
    activation_bounds,
    controlled_terms,
    dependent_curvature,
    excitation_for,
    muscle_terms,
    stiffness_rows,
)
from limbctl.control.qp import work_size
from limbctl.control.ground import contact_gap, fell, ground_allocation, root_acceleration
from limbctl.control.contact_points import points_off

class PeriodStatus(enum.IntEnum):
    """What a period's record ``status`` says (int8 in :class:`LoopResult`)."""

    EXACT = STATUS_EXACT
    """The allocation met the torque the law asked for."""
    INFEASIBLE = STATUS_INFEASIBLE
    """It could not (MuJoCo muscles: least-squares residual in ``residual``; Hill pairs: an excitation clipped)."""
    ITERATIONS = STATUS_ITERATION_LIMIT
    """The static-optimization solver stopped at its iteration limit."""
    DIVERGED = 3
    """The state stopped being finite (or passed ``mjMAXVAL``) after this period."""


ST_EXACT, ST_INFEASIBLE, ST_ITERATIONS = STATUS_EXACT, STATUS_INFEASIBLE, STATUS_ITERATION_LIMIT
"""Allocation status per period (:class:`PeriodStatus`, as ints for the kernels)."""
INTEGRATE_RTOL = 1e-8
"""A DOF whose torque residual is below this fraction of its torque terms keeps integrating its error
when the allocation as a whole is infeasible (the hand's DOFs of MyoSuite's arm, say) [-]."""
DIVERGED = int(PeriodStatus.DIVERGED)
"""Recorded status of the period in which the state stopped being finite (or passed ``mjMAXVAL``)."""



# --- the compiled law --------------------------------------------------------------------------

def model_tuple(model: MuJoCoModel, dep_master_dof: np.ndarray) -> tuple:
    """The model's arrays in the order :func:`law_period` reads them."""
    return (model.controlled, model.controlled_qpos, model.dof_ctl, model.dep_master, dep_master_dof,
            model.dep_master_qpos, model.dep_master_qpos0, model.dep_poly, model.damping, model.e_lo, model.e_hi,
            model.tau_act, model.tau_deact, model.smooth, model.act_adr, model.act_limited, model.act_lo,
            model.act_hi, model.lengthrange, model.acc0, model.gainprm, model.biasprm)


def data_tuple(d: mujoco.MjData) -> tuple:
    """``MjData``'s arrays (views of its buffers, stable over its life) in the order the kernels read them."""
    return (d.qpos, d.qvel, d.act, d.ctrl, d.qfrc_bias, d.qfrc_passive, d.actuator_length, d.actuator_velocity,
            d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)


class LawWork:
    """Scratch arrays of :func:`law_period` (no state: overwritten every period)."""

    def __init__(self, model: MuJoCoModel, n_rows: int | None = None):
        nv, nu, n_c = model.mjmodel.nv, model.nu, model.n_c
        nr = n_c if n_rows is None else n_rows
        z = np.zeros
        self.dep_master_dof = np.where(
            model.dep_master >= 0, model.controlled[np.maximum(model.dep_master, 0)], 0).astype(np.int64)
        self.arrays = (z(nv), z(nv), z(nv), z(nv), z(nr), z((nr, nu)), z(nu), z(nu), z((nr, nu)), z(nr), z(nu),
                       z(nu), z(nu), z(nr), z(nu), make_work(n_c, nu), z(nr))
        """``(vfull, Mv, slope, curv2, tau, R, G, Fp, A, b, lo, hi, a_now, r, e, work, v)``; ``work`` is the
        allocation's (:func:`limbctl.control.allocation.make_work`), whose multipliers warm-start the next
        period's solve: cleared at the start of each run. ``n_rows``: the law's rows, the controlled
        DOFs and (a body on the ground, :mod:`limbctl.control.ground`) the free root's six after them."""
        m = model.mjmodel
        self.d2 = mujoco.MjData(m)
        """Scratch state of the stiffness rows' moved poses (:func:`~limbctl.plants.mujoco_terms.stiffness_rows`)."""
        d2 = self.d2
        dep_qpos = np.where(model.dep_master >= 0, m.jnt_qposadr[m.dof_jntid], 0).astype(np.int64)
        self.stiff = (d2._address, d2.qpos, d2.actuator_length, d2.actuator_moment, d2.moment_rownnz,
                      d2.moment_rowadr, d2.moment_colind, dep_qpos, model.dep_qpos0, z(nv), z(nv), z(nu), z(nu), z(nu),
                      z((n_c, nu)), z(n_c), z(2 * n_c * (nu + n_c)), z(2 * n_c), z(2 * n_c), z(nu + n_c), z(nu + n_c),
                      z(nu + n_c), z(nu + n_c))
        """``(da2, qpos2, alen2, moment2, rownnz2, rowadr2, colind2, dep_qpos, dep_qpos0, slope2, curv2, V2, G2,
        Fp2, krow, k0, Ab, bb, rb, xb, wb, lob, hib)``: :func:`stiffness_rows`' scratch and the
        stiffness-augmented problem (:func:`_stiffness_allocation`); :func:`law_period` takes them with ``(kt, unreach, work_k)`` appended."""
        self.unreach = np.zeros(n_c, np.bool_)
        """The period's per-DOF flag: the target stiffness was not met."""


def stiffness_work(n_c: int, nu: int) -> np.ndarray:
    """A zeroed warm start of the stiffness-augmented allocation (:func:`law_period`): the allocation's
    ``work`` for ``2 n_c`` rows and ``nu + n_c`` unknowns, and one slot more holding the row count of
    the last solve."""
    return np.zeros(work_size(2 * n_c, nu + n_c) + 1)


STIFFNESS_RTOL = 1e-6
"""A target joint stiffness counts as met within this fraction of it [-] ..."""
STIFFNESS_ATOL = 1e-4
"""... plus this much [N m/rad]."""
STIFFNESS_WEIGHT = 1e4
"""Weight ``rho`` of a stiffness miss ``s`` in the augmented allocation's cost ``sum w a'^2 + rho s^2``
[(N m/rad)^-2, with ``w`` of order 1]. A reachable target is missed by about ``w a' / (rho dK/da')``:
~1e-5 N m/rad on MyoSuite's elbow, inside :data:`STIFFNESS_ATOL`. Much larger weights make the
solver's Newton systems ill-conditioned (1e6-1e8 left the torque residual at 1e-6-1e-3 N m on the
elbow, flagged infeasible); 1e4 keeps it at the solver's tolerance (~1e-8 N m)."""


@njit(cache=True, inline="always")
def _stiffness_allocation(ma, qpos, qvel, MD, S, A, b, lo, hi, w, x, r, work, n_k):
    """The allocation with stiffness targets (:func:`law_period`), lexicographic in two stages.

    Stage 1 is the allocation without targets, ``static_optimization(A, b, ...)`` with its own warm
    start ``work``: if the torque is out of reach, that (least-squares residual, status) is the
    answer and every target is flagged. Stage 2, from stage 1's point ``x1``, one static
    optimization over the activations and one miss ``s_c`` per targeted DOF::

        min  sum w_j a'_j^2 + rho sum_c s_c^2   s.t.  A a' = b,  k0_c + krow_c . a' - s_c = kt_c,  lo' <= a' <= hi'

    (``rho`` = :data:`STIFFNESS_WEIGHT`; ``s_c`` bounded by the largest miss the box allows, so the
    solver's tolerance stays that of the torques), where ``lo' = hi' = x1_j`` for a muscle that moves
    more than one controlled DOF or an untargeted one (``A[:, j]``'s nonzeros), the box elsewhere.
    ``x1`` with its miss is feasible, so stage 2 keeps the torque; if it does not end exact, ``x1``
    stands. Why the pinning: spent freely, the forearm's muscles that give ``myo:arm``'s elbow its
    stiffness co-contract the wrist until a later period's torque leaves the box (README, *Stiffness
    targets on MuJoCo's muscles*). A target out of reach is approached as closely as the box allows
    (the stiffness moves toward it over the next periods); ``unreach`` flags a miss beyond
    :data:`STIFFNESS_RTOL` and :data:`STIFFNESS_ATOL`. Returns the allocation status; ``r`` the torque residual."""
    (controlled, cq, dof_ctl, dep_master, dep_master_dof, dep_mq, dep_mq0, dep_poly, damping, e_lo, e_hi,
     tau_a, tau_d, smooth, act_adr, act_lim, act_lo, act_hi, lr, acc0, gainprm, biasprm) = MD
    (da2, qpos2, alen2, moment2, rownnz2, rowadr2, colind2, dep_qpos, dep_qpos0, slope2, curv2, V2, G2, Fp2, krow,
     k0, Ab, bb, rb, xb, wb, lob, hib, kt, unreach, work_k) = S
    n_c, nu = A.shape
    stiffness_rows(ma, da2, qpos, qvel, qpos2, alen2, moment2, rownnz2, rowadr2, colind2, cq, dof_ctl, dep_master,
                   dep_qpos, dep_qpos0, dep_mq, dep_mq0, dep_poly, lr, acc0, gainprm, biasprm, kt, slope2, curv2,
                   V2, G2, Fp2, krow, k0)
    # stage 1, the torque alone (exactly the allocation without targets); out of reach: that, flagged
    status = static_optimization(A, b, lo, hi, w, x, r, work)
    if status != STATUS_EXACT:
        for c in range(n_c):
            unreach[c] = kt[c] > 0.0
        return status
    # stage 2, the stiffness in the torque's null space, from stage 1's point (feasible: miss = its miss)
    n_row = n_c + n_k
    m = nu + n_k
    Ak = Ab[:n_row * m].reshape((n_row, m))
    bk, rk, xk, wk, lok, hik = bb[:n_row], rb[:n_row], xb[:m], wb[:m], lob[:m], hib[:m]
    for c in range(n_c):
        for j in range(nu):
            Ak[c, j] = A[c, j]
        for j in range(nu, m):
            Ak[c, j] = 0.0
        bk[c] = b[c]
    for j in range(nu):
        xk[j], wk[j], lok[j], hik[j] = x[j], w[j], lo[j], hi[j]
        n_mov, tgt = 0, True  # a muscle moving another controlled DOF (or an untargeted one) stays at stage 1's
        for c in range(n_c):
            if A[c, j] != 0.0:
                n_mov += 1
                tgt = tgt and kt[c] > 0.0
        if n_mov > 1 or not tgt:
            lok[j] = hik[j] = x[j]
    i = n_c
    for c in range(n_c):
        if kt[c] > 0.0:
            k = k0[c]
            span = abs(kt[c] - k0[c]) + 1.0
            for j in range(nu):
                Ak[i, j] = krow[c, j]
                k += krow[c, j] * x[j]
                span += abs(krow[c, j]) * max(abs(lo[j]), abs(hi[j]))
            for j in range(nu, m):
                Ak[i, j] = 0.0
            js = nu + i - n_c
            Ak[i, js] = -1.0
            bk[i] = kt[c] - k0[c]
            wk[js] = STIFFNESS_WEIGHT
            lok[js], hik[js] = -span, span
            xk[js] = min(max(k - kt[c], -span), span)
            i += 1
    last = work_k.shape[0] - 1
    if work_k[last] != n_row:  # the last solve's multipliers are of another problem: start cold
        work_k[0] = work_k[4] = work_k[5] = 0.0
        work_k[last] = n_row
    status_k = static_optimization(Ak, bk, lok, hik, wk, xk, rk, work_k)
    if status_k == STATUS_EXACT:  # else stage 1's point stands (the torque met), the targets flagged
        for j in range(nu):
            x[j] = xk[j]
        for c in range(n_c):
            r[c] = rk[c]
    for c in range(n_c):
        if kt[c] > 0.0:
            k = k0[c]
            for j in range(nu):
                k += krow[c, j] * x[j]
            unreach[c] = abs(k - kt[c]) > STIFFNESS_RTOL * kt[c] + STIFFNESS_ATOL
    return status


def ground_off(nv: int) -> tuple:
    """The ground argument ``G`` of :func:`law_period` for a model hanging from the world (no root, no
    contacts): the law is today's, bit for bit."""
    from limbctl.control.ground import GroundWork

    z = np.zeros
    GW = GroundWork(1, 1, nv, 1).arrays
    lay = np.zeros(10, np.int64)
    lay.setflags(write=False)  # as efc_layout's: the same types, so one compiled run_periods for both
    return (False, lay, GW, (False, False, 1.0, 1.0, 1.0, 1.0, 1.0, z(6), 0.0, 0.0, False), np.zeros(2, np.int64),
            z(6), z(6), z(6), z(6), points_off(nv))


@njit(cache=True, inline="always")
def law_period(ma, da, MD, D, W, S, x, w, qr, qdr, qddr, kp, kd, ki, z, damp_h, h, n_sub, dt, GR, rr):
    """One period of the law at the current state (``mj_step1`` has run): excitations into ``ctrl``.

    ``MD``: :func:`model_tuple`; ``D``: :func:`data_tuple`; ``W``: :attr:`LawWork.arrays`; ``S``:
    :attr:`LawWork.stiff` and ``(kt, unreach, work_k)``: the target joint stiffness ``kt`` ``(n_c,)``
    [N m/rad] (0: off), the per-DOF flag ``unreach`` ``(n_c,)`` out (bool; the target was not met),
    and the augmented allocation's warm start ``work_k`` (:func:`stiffness_work`).

    A DOF with ``kt > 0`` adds the row ``k0_c + krow_c . a' = kt_c`` (:func:`stiffness_rows`: the
    stiffness is affine in ``a'``) to the torque equality, with a heavily weighted miss, after the
    torque's own allocation (:func:`_stiffness_allocation`): the torque's null space in the box, over
    the muscles that move the targeted DOFs alone, goes to it, the torque keeping priority; a DOF whose stiffness misses its target by more than
    :data:`STIFFNESS_RTOL` (relative) plus :data:`STIFFNESS_ATOL` is flagged in ``unreach``.
    ``x`` ``(nu,)``: next activations, warm start in and solution out; ``w`` ``(nu,)``: weights;
    ``qr, qdr, qddr`` ``(n_c,)``: the reference; ``z`` ``(n_c,)``: PID integrals, updated in place.
    Returns the allocation status (:data:`ST_EXACT`, ...). After the call, ``W``'s ``e`` holds the
    excitations, ``a_now`` the activations, ``G``/``Fp`` the muscle terms and ``r`` the torque
    residual ``R (F_p + G a') - tau`` [N m].

    ``GR`` = ``(on, lay, GW, GP, root, zr, vr, er, tmp, PT)``: a body on the ground
    (:mod:`limbctl.control.ground`; ``on`` false: none, :func:`ground_off`). Then ``W``'s rows are the
    controlled DOFs and the free root's six (``MD``'s ``dof_ctl`` extended,
    :func:`~limbctl.control.ground.extended_dof_ctl`), the root tracked toward the row ``rr``
    (:data:`~limbctl.control.ground.ROOT_REF`) with its integrals ``zr`` (its PID acceleration in
    ``vr``, error in ``er``; ``root`` = ``(dof, qpos)`` addresses), and the allocation is
    :func:`~limbctl.control.ground.ground_allocation` over the muscles, MuJoCo's contact rows and the
    root (``GW``/``GP``: its work and parameters; ``PT``: the law's contact points,
    :mod:`~limbctl.control.contact_points`, in place of MuJoCo's rows when ``PT[0]``); stiffness targets
    are not taken then.
    """
    (controlled, cq, dof_ctl, dep_master, dep_master_dof, dep_mq, dep_mq0, dep_poly, damping, e_lo, e_hi,
     tau_a, tau_d, smooth, act_adr, act_lim, act_lo, act_hi, lr, acc0, gainprm, biasprm) = MD
    qpos, qvel, act, ctrl, qfrc_bias, qfrc_passive, alen, avel, moment, rownnz, rowadr, colind = D
    vfull, Mv, slope, curv2, tau, R, G, Fp, A, b, lo, hi, a_now, r, e, work, v = W
    n_c = controlled.shape[0]
    nr = tau.shape[0]
    ground = GR[0]
    for c in range(n_c):  # eq. 4: the PID on the linearized joint
        v[c] = pid_acceleration(qr[c], qdr[c], qddr[c], qpos[cq[c]], qvel[controlled[c]], z[c], kp, kd, ki)
    if ground:  # the free root, the same poles, its orientation on SO(3)
        GP, root, zr, vr, er, tmp = GR[3], GR[4], GR[5], GR[6], GR[7], GR[8]
        root_acceleration(qpos, qvel, root[1], root[0], rr, zr, kp, kd, ki, vr, er, tmp)
        for i in range(6):  # OFF: the root's acceleration is an unknown of the allocation, not in tau
            v[n_c + i] = 0.0 if GP[0] else vr[i]
    dependent_curvature(qpos, dep_master, dep_mq, dep_mq0, dep_poly, slope, curv2)
    controlled_terms(ma, da, controlled, dof_ctl, dep_master, dep_master_dof, slope, curv2, damp_h, damping,
                     qfrc_bias, qfrc_passive, qvel, v, moment, rownnz, rowadr, colind, vfull, Mv, tau, R)
    muscle_terms(alen, avel, lr, acc0, gainprm, biasprm, G, Fp)
    activation_bounds(act, act_adr, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, act_lim, act_lo, act_hi, lo, hi,
                      a_now)
    nu = G.shape[0]
    for c in range(nr):  # eq. 3: R (F_p + G a') = tau, as A a' = b
        s = tau[c]
        for j in range(nu):
            A[c, j] = R[c, j] * G[j]
            s -= R[c, j] * Fp[j]
        b[c] = s
    for j in range(nu):  # a warm start outside today's box is moved into it
        x[j] = min(max(x[j], lo[j]), hi[j])
    kt, unreach = S[23], S[24]
    n_k = 0
    for c in range(n_c):
        unreach[c] = False
        if kt[c] > 0.0 and not ground:
            n_k += 1
    if ground:
        status = ground_allocation(ma, da, GR[1], A, b, lo, hi, w, x, r, GR[2], GR[3], dof_ctl, dep_master, slope,
                                   damp_h, damping, GR[4][0], n_c, GR[6], v, GR[9])
    elif n_k == 0:
        status = static_optimization(A, b, lo, hi, w, x, r, work)
    else:
        status = _stiffness_allocation(ma, qpos, qvel, MD, S, A, b, lo, hi, w, x, r, work, n_k)
    excitation_for(x, a_now, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, act_lim, act_lo, act_hi, e)
    for j in range(nu):
        ctrl[j] = e[j]
    for c in range(n_c):  # conditional integration, per DOF: only where the torque is met
        if status == 0 or abs(r[c]) <= INTEGRATE_RTOL * (abs(b[c]) + abs(tau[c])):
            z[c] += (qr[c] - qpos[cq[c]]) * dt
    if ground:  # the root's integrals: where its rows are met (OFF: its acceleration did not give way)
        s, vr, er, zr = GR[2][14], GR[6], GR[7], GR[5]
        for i in range(6):
            met = status == 0 and (not GR[3][0] or abs(s[i] - vr[i]) <= 1e-6 * (1.0 + abs(vr[i])))
            if met:
                zr[i] += er[i] * dt
    return status


@njit(cache=True)
def _finite_state(qpos, qvel, act):
    """Whether every entry of the state is finite and within MuJoCo's ``mjMAXVAL``."""
    for arr in (qpos, qvel, act):
        for i in range(arr.shape[0]):
            if not (abs(arr[i]) < MJ_MAXVAL):
                return False
    return True


CTL_DIVERGED, CTL_REF_NONFINITE, CTL_REF_RANGE = -1, -2, -3
""":func:`control_period`'s refusals: the state is not finite, ``ref`` is not finite, ``ref``'s ``q*`` of DOF
``c`` leaves its range (returned as ``CTL_REF_RANGE - c``; a stiffness target of DOF ``c`` negative or not
finite: ``CTL_REF_RANGE - n_c - c``)."""


@njit(cache=True)
def control_period(ma, da, MD, D, W, S, x, w, ref, rng, kp, kd, ki, z, damp_h, h, n_sub, dt, GR, rr):
    """One period of the law for a caller who steps MuJoCo (:meth:`MuscleLoop.control`): the state and
    the reference row ``ref`` ``(3, n_c)`` checked, ``mj_step1`` at the current state (the caller's
    ``mj_step`` left the position and velocity stages one substep behind), then :func:`law_period`.
    ``rng`` ``(n_c, 2)``: the controlled joints' ranges [rad]. Returns :func:`law_period`'s status, or a
    refusal (:data:`CTL_DIVERGED`, ...; nothing written)."""
    qpos, qvel, act = D[0], D[1], D[2]
    if not _finite_state(qpos, qvel, act):
        return CTL_DIVERGED
    n_c = ref.shape[1]
    for i in range(3):
        for c in range(n_c):
            if not math.isfinite(ref[i, c]):
                return CTL_REF_NONFINITE
    for c in range(n_c):
        if ref[0, c] < rng[c, 0] - 1e-12 or ref[0, c] > rng[c, 1] + 1e-12:  # as _reference_ok
            return CTL_REF_RANGE - c
    kt = S[23]
    for c in range(n_c):
        if not (math.isfinite(kt[c]) and kt[c] >= 0.0):
            return CTL_REF_RANGE - n_c - c
    if GR[0] and GR[2][16][9] == 1.0 and not GR[9][0]:  # MuJoCo's forces on the rows the law last planned
        contact_gap(da, GR[1], GR[2], n_c)
    mj_step1(ma, da)
    return law_period(ma, da, MD, D, W, S, x, w, ref[0], ref[1], ref[2], kp, kd, ki, z, damp_h, h, n_sub, dt, GR, rr)


@njit(cache=True)
def run_periods(ma, da, MD, D, W, S, x, w, ref, kp, kd, ki, z, damp_h, h, n_sub, dt, k0, k1, k_last,
                rec_q, rec_qd, rec_e, rec_a, rec_f, rec_status, rec_resid, rec_unreach, xfrc_applied, xfrc,
                qfrc_applied, qfrc, GR, GREC):
    """Periods ``k0 .. k1-1`` of the law and the model, compiled: :func:`law_period`, then ``n_sub``
    times ``mj_step2``/``mj_step1`` (by symbol; ``mj_step1`` is current on entry and exit).

    ``ref`` ``(N+1, 3, n_c)``: ``q*, qd*, qdd*`` per period. Row ``k`` of each record is the state at
    ``t_k = k dt`` and what the law chose there (``rec_f``: the muscle forces ``F_p + G a`` at ``t_k``);
    ``rec_unreach``: :func:`law_period`'s ``unreach`` per row); the instant ``k_last`` is recorded but not stepped. ``xfrc`` ``(N, nbody, 6)`` / ``qfrc`` ``(N, nv)``:
    the applied body wrenches [N, N m] / generalized forces written to ``xfrc_applied`` / ``qfrc_applied``
    for period ``k`` (an array with no rows: left as they are). Returns -1, or the period after which the
    state stopped being finite (or passed ``mjMAXVAL``), or ``-2 - k`` when the body fell after period ``k``.

    A body on the ground (``GR[0]``, :func:`law_period`): ``GREC`` = ``(root_ref, rec_root, rec_cf,
    rec_cfa, rec_gap, rec_wrench, rec_nk, applied, fall)``: the root's reference rows ``(N+1, 19)``
    (:data:`~limbctl.control.ground.ROOT_REF`); per row its ``qpos`` (7), the planned and the applied
    total contact force [N] (3 each, world frame: MuJoCo's ``efc_force`` on the same rows after the
    first ``mj_step2``), their gap [N], the root wrench (6; residual applied, or unmet) and the
    contact rows taken; ``applied`` (6,): unused (kept for the record layout); with residuals ``ON`` the
    root's entries of ``qfrc_applied`` are the period's ``qfrc`` on them (or 0) plus the residual;
    ``fall`` ``(drop [m], cos of half the turn)`` (:func:`~limbctl.control.ground.fell`); ``rec_res``
    ``(N+1, n_c)`` the reserve torques (``GroundParams.reserve_torque``), applied like the residual;
    with the law's contact points (``GR[9][0]``) ``rec_pf`` ``(N+1, P, 3)`` each point's planned force [N]
    and ``rec_qc`` ``(N+1, nv)`` their generalized force, added to ``qfrc_applied`` (which the law then
    owns: 0 plus the residual, reserves and contacts, unless ``qfrc`` rows are given).
    """
    # every array without reference counts (numba_util.borrowed; all are arguments, alive for the call):
    # law_period is inlined, and each array it unpacks and each row view would otherwise cost an
    # atomic increment and decrement per period
    b = borrowed
    MD = (b(MD[0]), b(MD[1]), b(MD[2]), b(MD[3]), b(MD[4]), b(MD[5]), b(MD[6]), b(MD[7]), b(MD[8]), b(MD[9]),
          b(MD[10]), b(MD[11]), b(MD[12]), b(MD[13]), b(MD[14]), b(MD[15]), b(MD[16]), b(MD[17]), b(MD[18]),
          b(MD[19]), b(MD[20]), b(MD[21]))
    D = (b(D[0]), b(D[1]), b(D[2]), b(D[3]), b(D[4]), b(D[5]), b(D[6]), b(D[7]), b(D[8]), b(D[9]), b(D[10]),
         b(D[11]))
    W = (b(W[0]), b(W[1]), b(W[2]), b(W[3]), b(W[4]), b(W[5]), b(W[6]), b(W[7]), b(W[8]), b(W[9]), b(W[10]),
         b(W[11]), b(W[12]), b(W[13]), b(W[14]), b(W[15]), b(W[16]))
    S = (S[0], b(S[1]), b(S[2]), b(S[3]), b(S[4]), b(S[5]), b(S[6]), b(S[7]), b(S[8]), b(S[9]), b(S[10]),
         b(S[11]), b(S[12]), b(S[13]), b(S[14]), b(S[15]), b(S[16]), b(S[17]), b(S[18]), b(S[19]), b(S[20]),
         b(S[21]), b(S[22]), b(S[23]), b(S[24]), b(S[25]))
    x, w, ref, z = b(x), b(w), b(ref), b(z)
    rec_q, rec_qd, rec_e, rec_a, rec_f = b(rec_q), b(rec_qd), b(rec_e), b(rec_a), b(rec_f)
    rec_status, rec_resid, rec_unreach = b(rec_status), b(rec_resid), b(rec_unreach)
    unreach = S[24]
    xfrc_applied, xfrc, qfrc_applied, qfrc = b(xfrc_applied), b(xfrc), b(qfrc_applied), b(qfrc)
    controlled, cq = MD[0], MD[1]
    qpos, qvel, act = D[0], D[1], D[2]
    G, Fp, a_now, r, e = W[6], W[7], W[12], W[13], W[14]
    n_c = controlled.shape[0]
    nu = x.shape[0]
    ground = GR[0]
    root_ref, rec_root, rec_cf, rec_cfa, rec_gap, rec_wrench, rec_nk, applied, fall, rec_res, rec_pf, rec_qc = GREC
    GW = GR[2]
    pts = GR[9][0]  # the law's contact points: their force is the law's, applied through qfrc_applied
    qfrc_pt, fpt = GW[20], GW[21]
    nv = qfrc_applied.shape[0]
    reserve = GW[18]
    has_res = GR[3][9] > 0.0
    info, wrench = GW[16], GW[15]
    rdof, rq = GR[4][0], GR[4][1]
    off = GR[3][0]
    for k in range(k0, k1):
        for c in range(n_c):
            rec_q[k, c] = qpos[cq[c]]
            rec_qd[k, c] = qvel[controlled[c]]
        st = law_period(ma, da, MD, D, W, S, x, w, ref[k, 0], ref[k, 1], ref[k, 2], kp, kd, ki, z, damp_h, h,
                        n_sub, dt, GR, root_ref[k if ground else 0])
        rec_status[k] = st
        if ground:
            for i in range(7):
                rec_root[k, i] = qpos[rq + i]
            for i in range(3):
                rec_cf[k, i] = info[2 + i]
                rec_cfa[k, i] = 0.0
            for i in range(6):
                rec_wrench[k, i] = wrench[i]
            rec_nk[k] = int(info[0])
            rec_gap[k] = 0.0
            if has_res:
                for c in range(n_c):
                    rec_res[k, c] = reserve[c]
            if pts:
                rec_pf[k, :, :] = fpt
                rec_qc[k, :] = qfrc_pt
        for j in range(nu):
            rec_e[k, j] = e[j]
            rec_a[k, j] = a_now[j]
            rec_f[k, j] = Fp[j] + G[j] * a_now[j]
        for c in range(n_c):
            rec_resid[k, c] = r[c]
            rec_unreach[k, c] = unreach[c]
        if k == k_last:
            break
        if xfrc.shape[0] > 0:
            xfrc_applied[:, :] = xfrc[k]
        if qfrc.shape[0] > 0:
            qfrc_applied[:] = qfrc[k]
        if ground and pts and qfrc.shape[0] == 0:  # the law's points: qfrc_applied is the law's alone
            qfrc_applied[:] = 0.0
        if ground and not off:  # the residual on the root: its entries of qfrc_applied are the law's
            for i in range(6):
                qfrc_applied[rdof + i] = (qfrc[k, rdof + i] if qfrc.shape[0] > 0 else 0.0) + wrench[i]
        if ground and has_res:  # the reserve torques on the controlled DOFs, likewise
            for c in range(n_c):
                dof = controlled[c]
                qfrc_applied[dof] = (qfrc[k, dof] if qfrc.shape[0] > 0 else 0.0) + reserve[c]
        if ground and pts:  # the planned contact forces, J^T f, on top
            for i in range(nv):
                qfrc_applied[i] += qfrc_pt[i]
        for i_sub in range(n_sub):
            mj_step2(ma, da)
            if ground and i_sub == 0 and pts:  # applied = planned
                rec_gap[k] = 0.0
                for i in range(3):
                    rec_cfa[k, i] = info[5 + i]
            elif ground and i_sub == 0:  # what MuJoCo applied on the rows the law planned
                rec_gap[k] = contact_gap(da, GR[1], GW, n_c)
                for i in range(3):
                    rec_cfa[k, i] = info[5 + i]
            mj_step1(ma, da)
        if not _finite_state(qpos, qvel, act):
            rec_status[k] = DIVERGED
            return k + 1
        if ground and fell(qpos, rq, root_ref[min(k + 1, root_ref.shape[0] - 1)], fall[0], fall[1]):
            return -2 - k
    return -1


# --- the law on limbctl's Hill pairs (plants.hill_pairs.HillPairs) ------------------------------

@njit(cache=True, fastmath=FAST, inline="always")
def pair_law_period(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, PW, A, LA, LAP, z, cc, kt, ref, k,
                    kp, kd, ki, dt, mode, planned, want_resid):
    """One period of the law on Hill pairs at the current state (``mj_step1`` has run), toward the
    reference row ``ref[k]`` ``(3, n)`` (``q*, qd*, qdd*``; read in place: a row view per period
    would cost reference counting).

    The same steps as :func:`law_period`, with the allocation the closed form for one pair per DOF
    (:func:`limbctl.control.controller.allocate_pair`, ``mode`` an :class:`~limbctl.control.controller.Allocation`):
    PID (eq. 4), ``tau = M v + bias - passive`` (MuJoCo's ``mj_mulM``, ``qfrc_bias``,
    ``qfrc_passive``), the pairs' ``F = F_p + G a`` (eq. 1) at the measured state or, with
    ``planned``, at the reference with the reference lengths ``LAP``, then eq. 3 solved for the
    excitations with co-contraction ``cc`` / target stiffness ``kt`` ``(n,)`` in the pair's null
    space. Writes into ``PW``: the state ``q, qd``, the excitations ``E``, the forces ``force`` and
    torques ``tau_m`` at the period's start (activations ``A``), per joint ``sat`` (an excitation
    clipped) and ``unreach`` (``kt`` out of reach), and, if ``want_resid``, ``resid``: the active torque the
    chosen excitations give after the period minus the one asked [N m]. Integrates ``z`` where not
    saturated. Returns :data:`ST_EXACT`, or :data:`ST_INFEASIBLE` if any joint saturated.
    """
    qadr, dadr, P, EA, ED = PM[0], PM[1], PM[2], PM[3], PM[4]
    q, qd, E, force, tau_m, sat, unreach, resid, Mv, vfull = (PW[0], PW[1], PW[2], PW[3], PW[4], PW[5], PW[6],
                                                               PW[7], PW[8], PW[9])
    n = q.shape[0]
    for j in range(n):
        q[j] = qpos[qadr[j]]
        qd[j] = qvel[dadr[j]]
    for j in range(n):  # eq. 4
        vfull[dadr[j]] = pid_acceleration(ref[k, 0, j], ref[k, 1, j], ref[k, 2, j], q[j], qd[j], z[j], kp, kd, ki)
    mj_mulM(ma, da, Mv.ctypes.data, vfull.ctypes.data)
    status = ST_EXACT
    for j in range(n):
        p = P[j]
        dj = dadr[j]
        tau = Mv[dj] + qfrc_bias[dj] - qfrc_passive[dj]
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
        e1, e2, s, u, T = pair_excitations(tau, p[PR_R1], p[PR_R2], c1, c2, cp1, cp2, A[j, 0], A[j, 1], EA[j, 0],
                                           ED[j, 0], EA[j, 1], ED[j, 1], mode, cc[j], kt[j], dk1, dk2, k0)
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
        else:  # conditional integration
            z[j] += (ref[k, 0, j] - q[j]) * dt
    return status


@njit(cache=True, fastmath=FAST)
def run_pair_periods(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, PW, A, LA, LAP, z, cc, kt,
                     ref, kp, kd, ki, dt, n_sub, mode, planned, k_last, k0, row0, rec_t, rec_q, rec_qd, rec_e,
                     rec_a, rec_f, rec_tau, rec_sat, rec_unreach, rec_status, rec_resid, rec_ref, xfrc_applied, xfrc,
                     qfrc, warn, lastinfo, warn0, div):
    """Periods ``0 .. len(ref)-1`` of :func:`pair_law_period` and :func:`~limbctl.plants.hill_pairs.pair_step`,
    compiled (:func:`run_periods` for Hill pairs). Period ``k`` (the state at ``t = (k0 + k) dt``) is
    recorded in row ``row0 + k`` of each record (``rec_t``, ``rec_ref``: the times and the reference rows
    too). After each period the state is checked (:func:`limbctl.plants.skeleton.state_check`); returns
    -1, or the period after which it failed, with ``div`` ``(2,)`` set to the check's ``(cause, index)``."""
    # every array without reference counts (numba_util.borrowed; all are arguments, alive for the call):
    # the period functions are inlined, and each array they unpack or each row view (a pair row per
    # joint) would otherwise cost an atomic increment and decrement per period (~10 % of a step)
    b = borrowed
    PM = (b(PM[0]), b(PM[1]), b(PM[2]), b(PM[3]), b(PM[4]), b(PM[5]), b(PM[6]), b(PM[7]))
    Mv, vfull, qs, qds, force_s, tau_s = b(PW[8]), b(PW[9]), b(PW[10]), b(PW[11]), b(PW[12]), b(PW[13])
    qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied = b(qpos), b(qvel), b(qfrc_bias), b(qfrc_passive), b(qfrc_applied)
    A, LA, LAP, z, cc, kt, ref = b(A), b(LA), b(LAP), b(z), b(cc), b(kt), b(ref)
    rec_t, rec_q, rec_qd, rec_e, rec_a, rec_f = b(rec_t), b(rec_q), b(rec_qd), b(rec_e), b(rec_a), b(rec_f)
    rec_tau, rec_sat, rec_unreach, rec_status, rec_resid = b(rec_tau), b(rec_sat), b(rec_unreach), b(rec_status), b(rec_resid)
    rec_qr, rec_qdr, rec_qddr = b(rec_ref[0]), b(rec_ref[1]), b(rec_ref[2])
    xfrc_applied, xfrc, qfrc = b(xfrc_applied), b(xfrc), b(qfrc)
    qadr, dadr, jrange = PM[0], PM[1], PM[7]
    has_resid = rec_resid.shape[0] > 0
    resid = b(PW[7])
    n = A.shape[0]
    rec_e2, rec_f2 = rec_e.reshape((rec_e.shape[0], n, 2)), rec_f.reshape((rec_f.shape[0], n, 2))  # (flexor, extensor)
    for k in range(ref.shape[0]):
        r = row0 + k
        if has_resid:
            resid = rec_resid[r]
        # the law writes what it finds at the period's start straight into row r of the record (the
        # step only reads it): PairWork's first eight arrays, as views of the record
        PWr = (rec_q[r], rec_qd[r], rec_e2[r], rec_f2[r], rec_tau[r], rec_sat[r], rec_unreach[r], resid, Mv, vfull, qs,
               qds, force_s, tau_s)
        st = pair_law_period(ma, da, PM, qpos, qvel, qfrc_bias, qfrc_passive, PWr, A, LA, LAP, z, cc, kt, ref, k,
                             kp, kd, ki, dt, mode, planned, has_resid)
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
        cause, index = state_check(qpos, qvel, qadr, dadr, jrange, warn, lastinfo, warn0)
        if cause != DIV_OK:
            div[0], div[1] = cause, index
            rec_status[r] = DIVERGED
            return k + 1
    return -1



@njit(cache=True)
def _reference_ok(ref, rng):
    """``(finite, c)``: whether ``ref`` ``(n, 3, n_c)`` is finite, and the first DOF whose ``q*`` leaves
    its range ``rng`` ``(n_c, 2)`` [rad] (beyond 1e-12 rad of rounding), or -1."""
    bad = -1
    for k in range(ref.shape[0]):
        for i in range(3):
            for c in range(ref.shape[2]):
                x = ref[k, i, c]
                if not math.isfinite(x):
                    return False, -1
                if i == 0 and bad < 0 and (x < rng[c, 0] - 1e-12 or x > rng[c, 1] + 1e-12):
                    bad = c
    return True, bad

