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
(``compiled=False``) calls it one period at a time, unstepped, and MuJoCo's Python bindings to
step -- the same arithmetic, tested equal; ``MuscleLoop.control`` calls it on one checked row
(:data:`K_CONTROL`): one compiled kernel of the law.

The same law drives limbctl's own Hill pairs on a MuJoCo body
(:class:`~limbctl.plants.hill_pairs.HillPairs`, the avatar) and the paper's elbow: one period kernel,
:func:`limbctl.control.pair_law.pair_law_period`, with the allocation in closed form for one pair per DOF
(PairSelect, or the paper's pseudo-inverse; co-contraction and stiffness targets in the pair's null
space), and :func:`limbctl.control.pair_law.run_pair_periods` its compiled segment.
:class:`limbctl.loop.muscle_loop.MuscleLoop` dispatches on the model's kind.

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
from collections import namedtuple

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
from limbctl.numba_util import borrowed, borrowed_fields
from limbctl.mjlib import mj_mulM, mj_step1, mj_step2
from limbctl.plants.muscle import FAST, PR_R1, PR_R2, pair_stiffness_terms, pair_terms
from limbctl.plants.hill_pairs import pair_step
from limbctl.plants.divergence import NO_INDEX, NO_RANGE, NO_STATE, NO_WARNINGS, state_divergence
from limbctl.plants.mujoco_model import MJ_MAXVAL, MuJoCoModel
from limbctl.plants.mujoco_terms import (
    DataArrays,
    ModelArrays,
    activation_bounds,
    controlled_terms,
    dependent_curvature,
    excitation_for,
    inverse_dynamics,
    moment_arms_at_rows,
    muscle_terms,
    stiffness_rows,
)
from limbctl.control.qp import work_size
from limbctl.control.so3 import ball_acceleration, ball_positions
from limbctl.control.contact_points import points_off
from limbctl.control.ground import (
    GIVE_HOLD,
    INFO_APPLIED,
    INFO_PLANNED,
    GroundArgs,
    GroundConsts,
    GroundRecord,
    GroundWork,
    contact_gap,
    fell,
    ground_allocation,
    no_layout,
    record_period_start,
    root_acceleration,
)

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

LawArrays = namedtuple("LawArrays", (
    "vfull", "Mv", "slope", "curv2", "tau", "moment_arm", "gain", "passive", "alloc_matrix", "alloc_rhs", "lo", "hi",
    "a_now", "residual", "excitation", "work", "accel", "err", "ball_tmp"))
"""Scratch of :func:`law_period` (:attr:`LawWork.arrays`), ``nr`` the law's rows: ``vfull, Mv, slope, curv2``
``(nv,)`` the full acceleration, ``M vfull``, the couplings' slopes and curvatures; ``tau`` ``(nr,)`` the
inverse dynamics [N m]; ``moment_arm`` ``R`` ``(nr, nu)`` [m]; ``gain, passive`` ``G, F_p`` ``(nu,)`` the muscle
terms [N]; ``alloc_matrix, alloc_rhs`` the allocation's rows ``A a' = b`` (a body on the ground:
``moment_arm`` and ``alloc_matrix`` written at each muscle's rows only, ``GroundArrays.pat_rows``, the rest
stale); ``lo, hi`` ``(nu,)`` the activation box; ``a_now`` ``(nu,)`` the activations at the period's start;
``residual`` ``(nr,)`` the torque residual [N m]; ``excitation`` ``(nu,)``; ``work`` the allocation's warm start
(:func:`limbctl.control.allocation.make_work`, the state's); ``accel`` ``(nr,)`` the PID's accelerations of
the rows ``v``; ``err`` ``(n_c,)`` their position errors ``q* - q`` [rad or m] (a ball joint's three: its
rotation error ``log(q^-1 q*)``, :func:`limbctl.control.so3.ball_acceleration`), what the integrals take;
``ball_tmp`` ``(10,)`` a ball joint's work."""

StiffnessArrays = namedtuple("StiffnessArrays", (
    "da2", "qpos2", "alen2", "moment2", "rownnz2", "rowadr2", "colind2", "dep_qpos", "dep_qpos0", "slope2",
    "curv2", "V2", "G2", "Fp2", "krow", "k0", "Ab", "bb", "rb", "xb", "wb", "lob", "hib", "kt", "unreach",
    "work_k"))
"""The stiffness targets of :func:`law_period` and their scratch: ``da2`` the scratch ``MjData``'s address and
``qpos2 .. colind2`` its arrays (:func:`~limbctl.plants.mujoco_terms.stiffness_rows`' moved poses);
``dep_qpos, dep_qpos0`` ``(nv,)`` the dependent DOFs' ``qpos`` addresses and ``qpos0``; ``slope2 .. k0``
:func:`stiffness_rows`' work and its rows ``K = k0 + krow a'``; ``Ab .. hib`` the stiffness-augmented
problem (:func:`_stiffness_allocation`); ``kt`` ``(n_c,)`` the target stiffness [N m/rad] (0: off), ``unreach``
``(n_c,)`` bool out (the target was not met), ``work_k`` the augmented allocation's warm start
(:func:`stiffness_work`): the last three the state's (:meth:`LawWork.stiffness`)."""


class LawWork:
    """Scratch arrays of :func:`law_period` (no state: overwritten every period)."""

    def __init__(self, model: MuJoCoModel, n_rows: int | None = None):
        nv, nu, n_c = model.mjmodel.nv, model.nu, model.n_c
        nr = n_c if n_rows is None else n_rows
        z = np.zeros
        self.dep_master_dof = np.where(
            model.dep_master >= 0, model.controlled[np.maximum(model.dep_master, 0)], 0).astype(np.int64)
        self.arrays = LawArrays(z(nv), z(nv), z(nv), z(nv), z(nr), z((nr, nu)), z(nu), z(nu), z((nr, nu)), z(nr),
                                z(nu), z(nu), z(nu), z(nr), z(nu), make_work(n_c, nu), z(nr), z(n_c), z(10))
        """:class:`LawArrays`; ``work`` is the allocation's (:func:`limbctl.control.allocation.make_work`), whose
        multipliers warm-start the next period's solve: each state's own (:meth:`with_state`). ``n_rows``: the
        law's rows, the controlled DOFs and (a body on the ground, :mod:`limbctl.control.ground`) the free
        root's six after them."""
        m = model.mjmodel
        self.d2 = mujoco.MjData(m)
        """Scratch state of the stiffness rows' moved poses (:func:`~limbctl.plants.mujoco_terms.stiffness_rows`)."""
        d2 = self.d2
        dep_qpos = np.where(model.dep_master >= 0, m.jnt_qposadr[m.dof_jntid], 0).astype(np.int64)
        self.unreach = np.zeros(n_c, np.bool_)
        """The period's per-DOF flag: the target stiffness was not met."""
        self.stiff = StiffnessArrays(
            d2._address, d2.qpos, d2.actuator_length, d2.actuator_moment, d2.moment_rownnz, d2.moment_rowadr,
            d2.moment_colind, dep_qpos, model.dep_qpos0, z(nv), z(nv), z(nu), z(nu), z(nu), z((n_c, nu)), z(n_c),
            z(2 * n_c * (nu + n_c)), z(2 * n_c), z(2 * n_c), z(nu + n_c), z(nu + n_c), z(nu + n_c), z(nu + n_c),
            z(n_c), self.unreach, stiffness_work(n_c, nu))
        """:class:`StiffnessArrays` with placeholder targets: :meth:`stiffness` puts a state's in."""

    def with_state(self, work: np.ndarray) -> LawArrays:
        """:attr:`arrays` with the state's allocation warm start ``work``."""
        return self.arrays._replace(work=work)

    def stiffness(self, kt: np.ndarray, work_k: np.ndarray) -> StiffnessArrays:
        """:attr:`stiff` with the state's targets ``kt`` and augmented warm start ``work_k``."""
        return self.stiff._replace(kt=kt, work_k=work_k)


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
    kt, unreach, krow, k0 = S.kt, S.unreach, S.krow, S.k0
    n_c, nu = A.shape
    stiffness_rows(ma, S.da2, qpos, qvel, S.qpos2, S.alen2, S.moment2, S.rownnz2, S.rowadr2, S.colind2,
                   MD.controlled_qpos, MD.dof_ctl, MD.dep_master, S.dep_qpos, S.dep_qpos0, MD.dep_master_qpos,
                   MD.dep_master_qpos0, MD.dep_poly, MD.lengthrange, MD.acc0, MD.gainprm, MD.biasprm, kt, S.slope2,
                   S.curv2, S.V2, S.G2, S.Fp2, krow, k0)
    # stage 1, the torque alone (exactly the allocation without targets); out of reach: that, flagged
    status = static_optimization(A, b, lo, hi, w, x, r, work)
    if status != STATUS_EXACT:
        for c in range(n_c):
            unreach[c] = kt[c] > 0.0
        return status
    # stage 2, the stiffness in the torque's null space, from stage 1's point (feasible: miss = its miss)
    n_row = n_c + n_k
    m = nu + n_k
    work_k = S.work_k
    Ak = S.Ab[:n_row * m].reshape((n_row, m))
    bk, rk, xk, wk, lok, hik = S.bb[:n_row], S.rb[:n_row], S.xb[:m], S.wb[:m], S.lob[:m], S.hib[:m]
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


def ground_off(nv: int) -> GroundArgs:
    """The ground argument ``GR`` of :func:`law_period` for a model hanging from the world (no root, no
    contacts): the law is today's, bit for bit. Its fields have the types of a body on the ground's
    (:meth:`limbctl.loop.muscle_loop.MuscleLoop` builds those), so one compiled :func:`run_periods` serves both."""
    z = np.zeros
    consts = GroundConsts(off=False, sparse=False, body_weight=1.0, contact_weight=1.0, contact_max=1.0,
                          root_weight=1.0, unknown_max=1.0, residual_opt=z(6), track_weight=0.0, reserve_torque=0.0,
                          predict=False, reserve_opt=z(1), root_madr=np.full((nv, 6), -1, dtype=np.int64),
                          mass_size=0)
    return GroundArgs(on=False, layout=no_layout(), work=GroundWork(1, 1, nv, 1).arrays, consts=consts, root_dof=0,
                      root_qpos=0, root_integral=z(6), root_v=z(6), root_error=z(6), root_tmp=z(6),
                      points=points_off(nv))


@njit(cache=True, inline="always")
def law_period(ma, da, MD, D, W, S, x, w, qr, qdr, qddr, kp, kd, ki, z, damp_h, h, n_sub, dt, GR, rr):
    """One period of the law at the current state (``mj_step1`` has run): excitations into ``ctrl``.

    ``MD``: :class:`~limbctl.plants.mujoco_terms.ModelArrays`; ``D``: :class:`~limbctl.plants.mujoco_terms.DataArrays`;
    ``W``: :class:`LawArrays`; ``S``: :class:`StiffnessArrays`, with the target joint stiffness ``S.kt``
    ``(n_c,)`` [N m/rad] (0: off), the per-DOF flag ``S.unreach`` ``(n_c,)`` out (bool; the target was not
    met), and the augmented allocation's warm start ``S.work_k`` (:func:`stiffness_work`).

    A DOF with ``kt > 0`` adds the row ``k0_c + krow_c . a' = kt_c`` (:func:`stiffness_rows`: the
    stiffness is affine in ``a'``) to the torque equality, with a heavily weighted miss, after the
    torque's own allocation (:func:`_stiffness_allocation`): the torque's null space in the box, over
    the muscles that move the targeted DOFs alone, goes to it, the torque keeping priority; a DOF whose stiffness misses its target by more than
    :data:`STIFFNESS_RTOL` (relative) plus :data:`STIFFNESS_ATOL` is flagged in ``unreach``.
    ``x`` ``(nu,)``: next activations, warm start in and solution out; ``w`` ``(nu,)``: weights;
    ``qr, qdr, qddr`` ``(n_c,)``: the reference; ``z`` ``(n_c,)``: PID integrals, updated in place. A ball
    joint's three rows (``MD.ball_row``): ``qr`` its reference orientation as a rotation vector ``r*`` [rad]
    (``q* = exp(r*)``), ``qdr, qddr`` its angular velocity and acceleration in ``q*``'s frame [rad/s, rad/s^2];
    ``v = alpha* + K_d (omega* - omega) + K_p log(q^-1 q*) + K_i z`` in the child frame
    (:func:`limbctl.control.so3.ball_acceleration`), ``z`` the integral of ``log(q^-1 q*)``.
    Returns the allocation status (:data:`ST_EXACT`, ...). After the call, ``W.excitation`` holds the
    excitations, ``W.a_now`` the activations, ``W.gain``/``W.passive`` the muscle terms and ``W.residual``
    the torque residual ``R (F_p + G a') - tau`` [N m].

    ``GR``: :class:`~limbctl.control.ground.GroundArgs`, a body on the ground (:mod:`limbctl.control.ground`;
    ``GR.on`` false: none, :func:`ground_off`). Then ``W``'s rows are the controlled DOFs and the free
    root's six (``MD.dof_ctl`` extended, :func:`~limbctl.control.ground.extended_dof_ctl`), the root tracked
    toward the row ``rr`` (:data:`~limbctl.control.ground.ROOT_REF`) with its integrals ``GR.root_integral``
    (its PID acceleration in ``GR.root_v``, error in ``GR.root_error``), and the allocation is
    :func:`~limbctl.control.ground.ground_allocation` over the muscles, MuJoCo's contact rows and the
    root (``GR.work``/``GR.consts``: its work and parameters); stiffness targets are not taken then.
    """
    controlled, cq, dof_ctl, dep_master = MD.controlled, MD.controlled_qpos, MD.dof_ctl, MD.dep_master
    e_lo, e_hi, tau_a, tau_d, smooth = MD.e_lo, MD.e_hi, MD.tau_act, MD.tau_deact, MD.smooth
    act_lim, act_lo, act_hi = MD.act_limited, MD.act_lo, MD.act_hi
    qpos, qvel, ctrl = D.qpos, D.qvel, D.ctrl
    slope, tau, R, G, Fp, A, b = W.slope, W.tau, W.moment_arm, W.gain, W.passive, W.alloc_matrix, W.alloc_rhs
    lo, hi, a_now, r, e, work, v = W.lo, W.hi, W.a_now, W.residual, W.excitation, W.work, W.accel
    n_c = controlled.shape[0]
    nr = tau.shape[0]
    ground = GR.on
    err = W.err
    for c in range(n_c):  # eq. 4: the PID on the linearized joint
        err[c] = qr[c] - qpos[cq[c]]
        v[c] = pid_acceleration(qr[c], qdr[c], qddr[c], qpos[cq[c]], qvel[controlled[c]], z[c], kp, kd, ki)
    bq, brow = MD.ball_qpos, MD.ball_row
    for i in range(bq.shape[0]):  # a ball joint's three rows: the same poles, its orientation on SO(3)
        c = brow[i]
        ball_acceleration(qpos, qvel, bq[i], controlled[c], qr[c:c + 3], qdr[c:c + 3], qddr[c:c + 3], z[c:c + 3],
                          kp, kd, ki, v[c:c + 3], err[c:c + 3], W.ball_tmp)
    if ground:  # the free root, the same poles, its orientation on SO(3)
        vr = GR.root_v
        root_acceleration(qpos, qvel, GR.root_qpos, GR.root_dof, rr, GR.root_integral, kp, kd, ki, vr,
                          GR.root_error, GR.root_tmp)
        for i in range(6):  # OFF: the root's acceleration is an unknown of the allocation, not in tau
            v[n_c + i] = 0.0 if GR.consts.off else vr[i]
        row_err, row_rate, row_acc = GR.work.row_err, GR.work.row_rate, GR.work.row_acc  # for the balance task
        for c in range(n_c):
            row_err[c], row_rate[c], row_acc[c] = err[c], qdr[c] - qvel[controlled[c]], qddr[c]
        for i in range(6):
            row_err[n_c + i], row_rate[n_c + i] = GR.root_error[i], rr[7 + i] - qvel[GR.root_dof + i]
            row_acc[n_c + i] = rr[13 + i]
    dependent_curvature(qpos, dep_master, MD.dep_master_qpos, MD.dep_master_qpos0, MD.dep_poly, slope, W.curv2)
    pc, pr = GR.work.pat_cnt, GR.work.pat_rows
    if ground:  # the moment arms at their rows only, and those rows (the muscles' columns' sparsity, the solver's)
        inverse_dynamics(ma, da, dof_ctl, dep_master, MD.dep_master_dof, slope, W.curv2, damp_h, MD.damping,
                         D.qfrc_bias, D.qfrc_passive, qvel, v, W.vfull, W.Mv, tau)
        moment_arms_at_rows(D.actuator_moment, D.moment_rownnz, D.moment_rowadr, D.moment_colind, dof_ctl,
                            dep_master, slope, pc, pr, R)
    else:
        controlled_terms(ma, da, controlled, dof_ctl, dep_master, MD.dep_master_dof, slope, W.curv2, damp_h,
                         MD.damping, D.qfrc_bias, D.qfrc_passive, qvel, v, D.actuator_moment, D.moment_rownnz,
                         D.moment_rowadr, D.moment_colind, W.vfull, W.Mv, tau, R)
    muscle_terms(D.actuator_length, D.actuator_velocity, MD.lengthrange, MD.acc0, MD.gainprm, MD.biasprm, G, Fp)
    activation_bounds(D.act, MD.act_adr, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, act_lim, act_lo, act_hi, lo,
                      hi, a_now)
    nu = G.shape[0]
    if ground:  # eq. 3 at R's rows only: each row's terms in the dense loop's order (j ascending), A's other
        for c in range(nr):  # entries not written (ground_allocation reads A at these rows)
            b[c] = tau[c]
        for j in range(nu):
            g, fp = G[j], Fp[j]
            for p in range(pc[j]):
                c = pr[j, p]
                A[c, j] = R[c, j] * g
                b[c] -= R[c, j] * fp
    else:
        for c in range(nr):  # eq. 3: R (F_p + G a') = tau, as A a' = b
            s = tau[c]
            for j in range(nu):
                A[c, j] = R[c, j] * G[j]
                s -= R[c, j] * Fp[j]
            b[c] = s
    for j in range(nu):  # a warm start outside today's box is moved into it
        x[j] = min(max(x[j], lo[j]), hi[j])
    kt, unreach = S.kt, S.unreach
    n_k = 0
    for c in range(n_c):
        unreach[c] = False
        if kt[c] > 0.0 and not ground:
            n_k += 1
    if ground:
        status = ground_allocation(ma, da, GR.layout, A, b, lo, hi, w, x, r, GR.work, GR.consts, dof_ctl, dep_master,
                                   slope, damp_h, MD.damping, GR.root_dof, n_c, GR.root_v, v, GR.points)
    elif n_k == 0:
        status = static_optimization(A, b, lo, hi, w, x, r, work)
    else:
        status = _stiffness_allocation(ma, qpos, qvel, MD, S, A, b, lo, hi, w, x, r, work, n_k)
    excitation_for(x, a_now, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, act_lim, act_lo, act_hi, e)
    for j in range(nu):
        ctrl[j] = e[j]
    hold = ground and GR.consts.balance  # the balance task's override of a joint holds its integral (GIVE_HOLD)
    for c in range(n_c):  # conditional integration, per DOF: only where the torque is met
        if status == 0 or abs(r[c]) <= INTEGRATE_RTOL * (abs(b[c]) + abs(tau[c])):
            if not (hold and abs(GR.work.joint_give[c]) > GIVE_HOLD):
                z[c] += err[c] * dt
    if ground:  # the root's integrals: where its rows are met (OFF: its acceleration did not give way)
        s, vr, er, zr = GR.work.root_unknowns, GR.root_v, GR.root_error, GR.root_integral
        for i in range(6):
            met = status == 0 and (not GR.consts.off or abs(s[i] - vr[i]) <= 1e-6 * (1.0 + abs(vr[i])))
            if met:
                zr[i] += er[i] * dt
    return status


@njit(cache=True, inline="always")
def law_divergence(qpos, qvel, act, warn, lastinfo, warn0):
    """The law's kinds of the divergence check (:func:`limbctl.plants.divergence.state_divergence`):
    every entry of ``qpos``, ``qvel`` and ``act`` below MuJoCo's ``mjMAXVAL`` (a NaN or inf is not),
    and MuJoCo's warning counters when ``warn0`` has entries (at a chunk's end; after each period
    :data:`~limbctl.plants.divergence.NO_WARNINGS`). Returns its ``(cause, index)``."""
    return state_divergence((qpos, qvel, act), MJ_MAXVAL, NO_STATE, NO_STATE, NO_INDEX, NO_INDEX, 0.0, NO_RANGE, 0.0,
                            warn, lastinfo, warn0)


CTL_DIVERGED, CTL_REF_NONFINITE, CTL_REF_RANGE = -2, -3, -4
""":func:`run_periods`' refusals of :data:`K_CONTROL`'s row (below -1, its return when the period ran): the state
is not finite, the row is not finite, the row's ``q*`` of DOF ``c`` leaves its range (returned as
``CTL_REF_RANGE - c``; a stiffness target of DOF ``c`` negative or not finite: ``CTL_REF_RANGE - n_c - c``)."""

K_CONTROL = -2
"""``k_last`` of :func:`run_periods` for a caller who steps MuJoCo (:meth:`MuscleLoop.control`): the state and the
row ``ref[k0]`` checked (``rng`` ``(n_c, 2)``: the controlled joints' ranges [rad]), ``mj_step1`` at the current
state (the caller's ``mj_step`` left the position and velocity stages one substep behind), then period ``k0``
alone, recorded and not stepped; a refusal (:data:`CTL_DIVERGED`, ...) returned with nothing written. One
compiled kernel for the loop, ``control`` and the Python-stepped path (``k_last = k0``: the law alone at the
current state, ``mj_step1`` has run): a second entry inlining :func:`law_period` (``control_period``, before)
was a second compile of the whole law (~115 s of CPU in the tests)."""


@njit(cache=True, inline="always")
def _control_checks(ma, da, D, S, ref, rng, GR):
    """:data:`K_CONTROL`'s checks of the state and the row, and ``mj_step1``: 0, or its refusal."""
    if law_divergence(D.qpos, D.qvel, D.act, NO_WARNINGS, NO_WARNINGS, NO_WARNINGS)[0] != 0:
        return CTL_DIVERGED
    n_c = ref.shape[1]
    for i in range(3):
        for c in range(n_c):
            if not math.isfinite(ref[i, c]):
                return CTL_REF_NONFINITE
    for c in range(n_c):
        if ref[0, c] < rng[c, 0] - 1e-12 or ref[0, c] > rng[c, 1] + 1e-12:  # as _reference_ok
            return CTL_REF_RANGE - c
    kt = S.kt
    for c in range(n_c):
        if not (math.isfinite(kt[c]) and kt[c] >= 0.0):
            return CTL_REF_RANGE - n_c - c
    if GR.on and GR.work.info[INFO_PLANNED] == 1.0 and not GR.points.on:  # MuJoCo's forces on the rows last planned
        contact_gap(da, GR.layout, GR.work, n_c)
    mj_step1(ma, da)
    return 0


@njit(cache=True, fastmath=False)
def run_periods(ma, da, MD, D, W, S, x, w, ref, kp, kd, ki, z, damp_h, h, n_sub, dt, k0, k1, k_last,
                rec_q, rec_qd, rec_e, rec_a, rec_f, rec_status, rec_resid, rec_unreach, xfrc_applied, xfrc,
                qfrc_applied, qfrc, GR, GREC, rng):
    """Periods ``k0 .. k1-1`` of the law and the model, compiled: :func:`law_period`, then ``n_sub``
    times ``mj_step2``/``mj_step1`` (by symbol; ``mj_step1`` is current on entry and exit).

    ``ref`` ``(N+1, 3, n_c)``: ``q*, qd*, qdd*`` per period. Row ``k`` of each record is the state at
    ``t_k = k dt`` and what the law chose there (``rec_f``: the muscle forces ``F_p + G a`` at ``t_k``);
    ``rec_unreach``: :func:`law_period`'s ``unreach`` per row); the instant ``k_last`` is recorded but not stepped
    (:data:`K_CONTROL`: ``control``'s row, checked against the joints' ranges ``rng`` ``(n_c, 2)`` [rad] first). ``xfrc`` ``(N, nbody, 6)`` / ``qfrc`` ``(N, nv)``:
    the applied body wrenches [N, N m] / generalized forces written to ``xfrc_applied`` / ``qfrc_applied``
    for period ``k`` (an array with no rows: left as they are). Returns -1, or the period after which the
    state stopped being finite (or passed ``mjMAXVAL``), or ``-2 - k`` when the body fell after period ``k`` (or
    :data:`K_CONTROL`'s refusal).

    A body on the ground (``GR.on``, :func:`law_period`): ``GREC`` a :class:`~limbctl.control.ground.GroundRecord`
    (the root's reference rows and its record per row); with residuals ``ON`` the root's entries of
    ``qfrc_applied`` are the period's ``qfrc`` on them (or 0) plus the residual; the reserve torques
    (``GroundParams.reserve_torque``) are applied likewise on the controlled DOFs; with the law's contact
    points (``GR.points.on``) ``qfrc_applied`` is the law's: 0 (or the period's ``qfrc``) plus the residual,
    the reserves and the contacts' ``J^T f``, and ``GREC.point_force``/``point_qfrc`` record them.
    """
    # every array without reference counts (numba_util.borrowed; all are arguments, alive for the call):
    # law_period is inlined, and each array it unpacks and each row view would otherwise cost an
    # atomic increment and decrement per period
    b = borrowed
    MD, D, W, S = borrowed_fields(MD), borrowed_fields(D), borrowed_fields(W), borrowed_fields(S)
    x, w, ref, z = b(x), b(w), b(ref), b(z)
    rec_q, rec_qd, rec_e, rec_a, rec_f = b(rec_q), b(rec_qd), b(rec_e), b(rec_a), b(rec_f)
    rec_status, rec_resid, rec_unreach = b(rec_status), b(rec_resid), b(rec_unreach)
    unreach = S.unreach
    xfrc_applied, xfrc, qfrc_applied, qfrc = b(xfrc_applied), b(xfrc), b(qfrc_applied), b(qfrc)
    controlled, cq = MD.controlled, MD.controlled_qpos
    qpos, qvel, act = D.qpos, D.qvel, D.act
    G, Fp, a_now, r, e = W.gain, W.passive, W.a_now, W.residual, W.excitation
    n_c = controlled.shape[0]
    nu = x.shape[0]
    ground = GR.on
    root_ref = GREC.root_ref
    GW = GR.work
    reserve = GW.reserve
    has_res = GR.consts.reserve_torque > 0.0
    info, wrench = GW.info, GW.wrench
    rdof, rq = GR.root_dof, GR.root_qpos
    off = GR.consts.off
    pts = GR.points.on  # the law's contact points: their force is the law's, applied through qfrc_applied
    qfrc_pt, fpt = GW.qfrc_points, GW.point_force
    nv = qfrc_applied.shape[0]
    if k_last == K_CONTROL:  # MuscleLoop.control: its row and the state checked, mj_step1, then period k0 alone
        chk = _control_checks(ma, da, D, S, ref[k0], rng, GR)
        if chk < 0:
            return chk
        k_last = k0
    for k in range(k0, k1):
        for c in range(n_c):
            rec_q[k, c] = qpos[cq[c]]
            rec_qd[k, c] = qvel[controlled[c]]
        ball_positions(qpos, MD.ball_qpos, MD.ball_row, rec_q[k])  # a ball's: its rotation vector
        st = law_period(ma, da, MD, D, W, S, x, w, ref[k, 0], ref[k, 1], ref[k, 2], kp, kd, ki, z, damp_h, h,
                        n_sub, dt, GR, root_ref[k if ground else 0])
        rec_status[k] = st
        if ground:
            record_period_start(GREC, k, qpos, rq, info, wrench)
            if has_res:
                for c in range(n_c):
                    GREC.reserve[k, c] = reserve[c]
            if pts:
                GREC.point_force[k, :, :] = fpt
                GREC.point_qfrc[k, :] = qfrc_pt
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
                GREC.contact_gap[k] = 0.0
                for i in range(3):
                    GREC.contact_force_applied[k, i] = info[INFO_APPLIED + i]
            elif ground and i_sub == 0:  # what MuJoCo applied on the rows the law planned
                GREC.contact_gap[k] = contact_gap(da, GR.layout, GW, n_c)
                for i in range(3):
                    GREC.contact_force_applied[k, i] = info[INFO_APPLIED + i]
            mj_step1(ma, da)
        if law_divergence(qpos, qvel, act, NO_WARNINGS, NO_WARNINGS, NO_WARNINGS)[0] != 0:
            rec_status[k] = DIVERGED
            return k + 1
        if ground and fell(qpos, rq, root_ref[min(k + 1, root_ref.shape[0] - 1)], GREC.fall_drop,
                           GREC.fall_cos_half_turn):
            return -2 - k
    return -1


# --- the law on limbctl's Hill pairs: limbctl.control.pair_law (pair_law_period, run_pair_periods) ---


@njit(cache=True, fastmath=False)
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

