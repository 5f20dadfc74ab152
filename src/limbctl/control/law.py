"""The control law, compiled once, for any MuJoCo muscle model (:class:`~limbctl.plants.mujoco_model.MuJoCoModel`).

Per control period ``dt`` (``n_sub`` MuJoCo timesteps), at the current state
(Cruz Ruiz, Pontonnier & Dumont 2014, eqs. 3-5, generalized to many muscles per DOF):

1. reference ``(q*, qd*, qdd*)`` on the controlled DOFs;
2. PID with every pole at ``-omega_n`` (:meth:`limbctl.control.controller.PIDGains.critically_damped`):
   ``v = qdd* + K_d (qd* - qd) + K_p (q* - q) + K_i z``, ``z = integral of (q* - q)``;
3. inverse dynamics ``tau = M v + c - passive`` on the controlled DOFs
   (:func:`limbctl.plants.mujoco_model.controlled_terms`), so the joints become ``qdd = v``;
4. activation bounds: ``0 <= e <= 1`` (within ``ctrlrange``) become a box ``lo <= a' <= hi`` on
   the activations after the period (:func:`~limbctl.plants.mujoco_model.activation_bounds`);
5. allocation (eq. 3 with many muscles): ``a'`` in the box with ``R (F_p + G a') = tau``, the one
   of least ``sum w a'^2`` (static optimization, :func:`limbctl.control.allocation.static_optimization`);
   when no ``a'`` in the box gives ``tau``, the least-squares residual is reported and the
   integrator of each DOF whose torque is not met is held (conditional integration, Astrom &
   Hagglund 2006 section 3.5);
6. excitations from ``a'`` by inverting MuJoCo's activation dynamics over the period
   (:func:`~limbctl.plants.mujoco_model.excitation_for`), written to ``ctrl``.

:func:`law_period` is that one period; :func:`run_periods` runs a whole segment with MuJoCo's
``mj_step1``/``mj_step2`` called by symbol, without returning to Python; the Python-stepped path
(``compiled=False``) calls :func:`law_period` once per period and MuJoCo's Python bindings to
step -- the same arithmetic, tested equal.

The same law drives limbctl's own Hill pairs on a MuJoCo body
(:class:`~limbctl.plants.hill_pairs.HillPairs`, the avatar): :func:`pair_law_period` is the
period with the allocation in closed form for one pair per DOF (PairSelect, or the paper's
pseudo-inverse; co-contraction and stiffness targets in the pair's null space), shared with the
elbow's loops (:func:`limbctl.control.controller.pair_excitations`), and :func:`run_pair_periods` its
compiled segment. :class:`MuscleLoop` dispatches on the model's kind.

State apart from model: :meth:`MuscleLoop.start` makes a :class:`LoopState` (``MjData``, PID
integrals, the allocation's warm start, the pairs' muscle state, the period index) and
:meth:`MuscleLoop.advance` steps it by a chunk of reference rows, with applied body wrenches
(``xfrc``) and generalized forces (``qfrc``) per period and observers called per chunk or per
period; :meth:`MuscleLoop.run` is one start and one advance. :meth:`MuscleLoop.control` is one period's
excitations for a caller who steps MuJoCo themselves (:func:`control_period`: ``mj_step1``, then
:func:`law_period`).

:func:`measure_overhead` times the compiled loop against MuJoCo's bare ``mj_step`` replaying the
loop's excitations (the figure of issue 11: the law's cost over the model's own).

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
import weakref
from dataclasses import dataclass, field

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
from limbctl.control.controller import Allocation, Linearization, PIDGains, pair_excitations, pid_acceleration
from limbctl.errors import LimbctlError, check_positive, diverged
from limbctl.numba_util import borrowed
from limbctl.mjlib import mj_mulM, mj_step1, mj_step2
from limbctl.plants.muscle import FAST, PR_R1, PR_R2, pair_stiffness_terms, pair_terms
from limbctl.plants.hill_pairs import HillPairs, PairState, PairWork, pair_model_tuple, pair_step, pair_step_python
from limbctl.plants.skeleton import DIV_OK, divergence_cause, mujoco_log_off, state_check
from limbctl.plants.mujoco_model import (
    MJ_MAXVAL,
    MuJoCoModel,
    mj_step,
    activation_bounds,
    controlled_terms,
    dependent_curvature,
    evaluate,
    excitation_for,
    muscle_terms,
    stiffness_rows,
)
from limbctl.control.qp import work_size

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


class Weights(enum.Enum):
    """Weights ``w`` of the static-optimization cost ``sum w_j a_j^2``."""

    UNIFORM = "uniform"
    """``w = 1``: least sum of squared activations (Crowninshield & Brand 1981, with exponent 2)."""
    VOLUME = "volume"
    """``w`` proportional to muscle volume ``F_max l_opt`` (Happee 1994), normalized to mean 1."""


@dataclass(frozen=True)
class LawParams:
    """Parameters of the control law.

    Attributes
    ----------
    omega_n : float
        Closed-loop pole [rad/s]: every pole of the PID loop at ``-omega_n`` (default 20, the paper's
        reproduction in limbctl).
    dt : float
        Control period [s]; a whole multiple of the model's timestep (default 0.002 s, MyoSuite's timestep).
    weights : Weights
        Static-optimization weights.
    integral : bool
        Integral action (poles ``(s + omega_n)^3``) or none (``(s + omega_n)^2``).
    pid : PIDGains or None
        Explicit PID gains instead of the critically damped ones of ``omega_n``.
    pair_allocation : Allocation
        Hill pairs only (:class:`~limbctl.plants.hill_pairs.HillPairs`): the pulling muscle (exact) or
        the paper's pseudo-inverse (:func:`limbctl.control.controller.allocate_pair`).
    linearization : Linearization
        Hill pairs only: invert the muscles at the measured state (the paper) or along the reference.
    """

    omega_n: float = 20.0
    dt: float = 0.002
    weights: Weights = Weights.UNIFORM
    integral: bool = True
    pid: PIDGains | None = None
    pair_allocation: Allocation = Allocation.SELECT
    linearization: Linearization = Linearization.MEASURED

    def __post_init__(self) -> None:
        check_positive("omega_n", self.omega_n, "rad/s")
        check_positive("dt", self.dt, "s")
        if not isinstance(self.weights, Weights):
            raise LimbctlError(f"weights must be one of {', '.join(w.name for w in Weights)}, got {self.weights!r}")
        if not isinstance(self.pair_allocation, Allocation):
            raise LimbctlError(f"pair_allocation must be one of {', '.join(a.name for a in Allocation)}, "
                               f"got {self.pair_allocation!r}")
        if not isinstance(self.linearization, Linearization):
            raise LimbctlError(f"linearization must be one of {', '.join(x.name for x in Linearization)}, "
                               f"got {self.linearization!r}")

    @property
    def gains(self) -> PIDGains:
        if self.pid is not None:
            return self.pid
        return PIDGains.critically_damped(self.omega_n, integral=self.integral)


def substeps(model: MuJoCoModel, dt: float) -> int:
    """Timesteps per control period; :class:`LimbctlError` unless ``dt`` is a whole multiple (>= 1) of it."""
    h = model.timestep
    n = int(round(dt / h)) if np.isfinite(dt) and dt > 0 else 0
    if n < 1 or abs(n * h - dt) > 1e-9 * dt:
        raise LimbctlError(f"dt must be a whole multiple (>= 1) of the model timestep {h:g} s, got {dt!r}")
    return n


def weights_for(model: MuJoCoModel, mode: Weights) -> np.ndarray:
    """The cost weights ``w`` ``(nu,)`` of ``mode``."""
    if mode is Weights.UNIFORM or isinstance(model, HillPairs):
        return np.ones(model.nu)
    vol = model.f_max * model.l_opt
    return vol / vol.mean()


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

    def __init__(self, model: MuJoCoModel):
        nv, nu, n_c = model.mjmodel.nv, model.nu, model.n_c
        z = np.zeros
        self.dep_master_dof = np.where(
            model.dep_master >= 0, model.controlled[np.maximum(model.dep_master, 0)], 0).astype(np.int64)
        self.arrays = (z(nv), z(nv), z(nv), z(nv), z(n_c), z((n_c, nu)), z(nu), z(nu), z((n_c, nu)), z(n_c), z(nu),
                       z(nu), z(nu), z(n_c), z(nu), make_work(n_c, nu), z(n_c))
        """``(vfull, Mv, slope, curv2, tau, R, G, Fp, A, b, lo, hi, a_now, r, e, work, v)``; ``work`` is the
        allocation's (:func:`limbctl.control.allocation.make_work`), whose multipliers warm-start the next
        period's solve: cleared at the start of each run."""
        m = model.mjmodel
        self.d2 = mujoco.MjData(m)
        """Scratch state of the stiffness rows' moved poses (:func:`~limbctl.plants.mujoco_model.stiffness_rows`)."""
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


@njit(cache=True, inline="always")
def law_period(ma, da, MD, D, W, S, x, w, qr, qdr, qddr, kp, kd, ki, z, damp_h, h, n_sub, dt):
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
    """
    (controlled, cq, dof_ctl, dep_master, dep_master_dof, dep_mq, dep_mq0, dep_poly, damping, e_lo, e_hi,
     tau_a, tau_d, smooth, act_adr, act_lim, act_lo, act_hi, lr, acc0, gainprm, biasprm) = MD
    qpos, qvel, act, ctrl, qfrc_bias, qfrc_passive, alen, avel, moment, rownnz, rowadr, colind = D
    vfull, Mv, slope, curv2, tau, R, G, Fp, A, b, lo, hi, a_now, r, e, work, v = W
    n_c = controlled.shape[0]
    for c in range(n_c):  # eq. 4: the PID on the linearized joint
        v[c] = pid_acceleration(qr[c], qdr[c], qddr[c], qpos[cq[c]], qvel[controlled[c]], z[c], kp, kd, ki)
    dependent_curvature(qpos, dep_master, dep_mq, dep_mq0, dep_poly, slope, curv2)
    controlled_terms(ma, da, controlled, dof_ctl, dep_master, dep_master_dof, slope, curv2, damp_h, damping,
                     qfrc_bias, qfrc_passive, qvel, v, moment, rownnz, rowadr, colind, vfull, Mv, tau, R)
    muscle_terms(alen, avel, lr, acc0, gainprm, biasprm, G, Fp)
    activation_bounds(act, act_adr, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, act_lim, act_lo, act_hi, lo, hi,
                      a_now)
    nu = G.shape[0]
    for c in range(n_c):  # eq. 3: R (F_p + G a') = tau, as A a' = b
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
        if kt[c] > 0.0:
            n_k += 1
    if n_k == 0:
        status = static_optimization(A, b, lo, hi, w, x, r, work)
    else:
        status = _stiffness_allocation(ma, qpos, qvel, MD, S, A, b, lo, hi, w, x, r, work, n_k)
    excitation_for(x, a_now, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, act_lim, act_lo, act_hi, e)
    for j in range(nu):
        ctrl[j] = e[j]
    for c in range(n_c):  # conditional integration, per DOF: only where the torque is met
        if status == 0 or abs(r[c]) <= INTEGRATE_RTOL * (abs(b[c]) + abs(tau[c])):
            z[c] += (qr[c] - qpos[cq[c]]) * dt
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
def control_period(ma, da, MD, D, W, S, x, w, ref, rng, kp, kd, ki, z, damp_h, h, n_sub, dt):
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
    mj_step1(ma, da)
    return law_period(ma, da, MD, D, W, S, x, w, ref[0], ref[1], ref[2], kp, kd, ki, z, damp_h, h, n_sub, dt)


@njit(cache=True)
def run_periods(ma, da, MD, D, W, S, x, w, ref, kp, kd, ki, z, damp_h, h, n_sub, dt, k0, k1, k_last,
                rec_q, rec_qd, rec_e, rec_a, rec_f, rec_status, rec_resid, rec_unreach, xfrc_applied, xfrc,
                qfrc_applied, qfrc):
    """Periods ``k0 .. k1-1`` of the law and the model, compiled: :func:`law_period`, then ``n_sub``
    times ``mj_step2``/``mj_step1`` (by symbol; ``mj_step1`` is current on entry and exit).

    ``ref`` ``(N+1, 3, n_c)``: ``q*, qd*, qdd*`` per period. Row ``k`` of each record is the state at
    ``t_k = k dt`` and what the law chose there (``rec_f``: the muscle forces ``F_p + G a`` at ``t_k``);
    ``rec_unreach``: :func:`law_period`'s ``unreach`` per row); the instant ``k_last`` is recorded but not stepped. ``xfrc`` ``(N, nbody, 6)`` / ``qfrc`` ``(N, nv)``:
    the applied body wrenches [N, N m] / generalized forces written to ``xfrc_applied`` / ``qfrc_applied``
    for period ``k`` (an array with no rows: left as they are). Returns -1, or the period after which the
    state stopped being finite (or passed ``mjMAXVAL``).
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
    for k in range(k0, k1):
        for c in range(n_c):
            rec_q[k, c] = qpos[cq[c]]
            rec_qd[k, c] = qvel[controlled[c]]
        st = law_period(ma, da, MD, D, W, S, x, w, ref[k, 0], ref[k, 1], ref[k, 2], kp, kd, ki, z, damp_h, h,
                        n_sub, dt)
        rec_status[k] = st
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
        for _ in range(n_sub):
            mj_step2(ma, da)
            mj_step1(ma, da)
        if not _finite_state(qpos, qvel, act):
            rec_status[k] = DIVERGED
            return k + 1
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


# --- the loop object -----------------------------------------------------------------------------

@dataclass(frozen=True)
class LoopResult:
    """Records of :class:`MuscleLoop`: one row per instant ``t_k = k dt`` (the state at ``t_k`` and what
    the law chose there). :meth:`MuscleLoop.run` gives ``N + 1`` rows ``k = 0 .. N``;
    :meth:`MuscleLoop.advance` the ``n`` rows of the periods it stepped (the end state is the next
    chunk's first row); :meth:`concatenate` joins consecutive chunks.

    Attributes
    ----------
    t : ndarray ``(N+1,)`` [s]
    q, qd : ndarray ``(N+1, n_c)`` [rad, rad/s]
    q_ref, qd_ref, qdd_ref : ndarray ``(N+1, n_c)``
    excitation, activation, force : ndarray ``(N+1, nu)`` [-, -, N]
    status : ndarray of int8 ``(N+1,)``
        Allocation status per period (:data:`ST_EXACT`, :data:`ST_INFEASIBLE`, :data:`ST_ITERATIONS`).
    residual : ndarray ``(N+1, n_c)``
        Torque residual ``R (F_p + G a') - tau`` [N m] (0 when exact).
    joint_names, muscle_names : tuple of str
    wall : float
        Wall-clock seconds of the stepping.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    excitation: np.ndarray
    activation: np.ndarray
    force: np.ndarray
    status: np.ndarray
    residual: np.ndarray
    joint_names: tuple[str, ...]
    muscle_names: tuple[str, ...]
    wall: float = 0.0
    meta: dict = field(default_factory=dict)
    torque: np.ndarray | None = None
    """Hill pairs: ``(N+1, n_c)`` the muscles' net joint torque at ``t_k`` [N m] (else None)."""
    saturated: np.ndarray | None = None
    """Hill pairs: ``(N+1, n_c)`` bool, an excitation of the joint's pair was clipped."""
    stiffness_unreachable: np.ndarray | None = None
    """``(N+1, n_c)`` bool: the joint's target stiffness (:attr:`LoopState.stiffness`) was out of reach."""

    _ROWS = ("t", "q", "qd", "q_ref", "qd_ref", "qdd_ref", "excitation", "activation", "force", "status",
             "residual", "torque", "saturated", "stiffness_unreachable")

    def arrays(self) -> dict:
        """The record as named arrays (what ``joints.npz`` holds)."""
        return {"t": self.t, "q": self.q, "qd": self.qd, "q_ref": self.q_ref, "qd_ref": self.qd_ref,
                "qdd_ref": self.qdd_ref, "excitation": self.excitation, "activation": self.activation,
                "force": self.force, "status": self.status, "residual": self.residual,
                "joint_names": np.array(self.joint_names), "muscle_names": np.array(self.muscle_names)}

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def rows(self, start: int, stop: int) -> LoopResult:
        """Rows ``start .. stop-1`` (views)."""
        return LoopResult(**{k: (None if getattr(self, k) is None else getattr(self, k)[start:stop])
                             for k in self._ROWS},
                          joint_names=self.joint_names, muscle_names=self.muscle_names, wall=0.0, meta=self.meta)

    @classmethod
    def concatenate(cls, chunks) -> LoopResult:
        """Consecutive chunks of one run as one record (``wall`` summed; ``meta`` the first's)."""
        chunks = list(chunks)
        if not chunks:
            raise LimbctlError("chunks must hold at least one LoopResult, got none")
        c0 = chunks[0]
        return cls(**{k: (None if getattr(c0, k) is None else np.concatenate([getattr(c, k) for c in chunks]))
                      for k in cls._ROWS},
                   joint_names=c0.joint_names, muscle_names=c0.muscle_names,
                   wall=float(sum(c.wall for c in chunks)), meta=c0.meta)


@dataclass
class LoopState:
    """What :meth:`MuscleLoop.advance` advances: everything that changes over a run.

    Attributes
    ----------
    d : mujoco.MjData
        The model's state (``qpos, qvel, act, ctrl, time``; ``mj_step1`` current).
    z : ndarray ``(n_c,)``
        The PID integrals of the tracking error [rad s].
    x : ndarray ``(nu,)``
        The last allocation's activations, the next period's warm start [-].
    work : ndarray
        The allocation's multipliers (:func:`limbctl.control.allocation.make_work`), the next solve's warm start.
    k : int
        Index of the current period: the state is at ``t = k dt``. Written by the loop alone
        (:meth:`MuscleLoop.advance`, :meth:`MuscleLoop.control`).
    dt : float
        The loop's control period [s].
    diverged : bool
        The state left the finite numbers (:class:`SimulationDiverged` was raised); it cannot be advanced.
    muscles : PairState or None
        Hill pairs: the muscles' state (activations, short-range reference lengths); MuJoCo's muscles
        keep theirs in ``d.act``.
    cocontraction : ndarray ``(n_c,)``
        Hill pairs: per joint, the co-contraction level [-] the allocation reaches in the pair's null
        space (:func:`limbctl.control.controller.allocate_pair`); set it between chunks.
    stiffness : ndarray ``(n_c,)``
        Per controlled DOF, the target joint stiffness ``K = -d tau / d q`` of the muscles [N m/rad]
        (0: off), reached in the torque equality's null space within the activation box: Hill pairs in
        closed form (:func:`limbctl.control.controller.allocate_pair`), MuJoCo's muscles as an added
        equality row of the static optimization (:func:`law_period`). A target out of reach is flagged
        per period in :attr:`LoopResult.stiffness_unreachable`. Set it between chunks.
    stiffness_work : ndarray or None
        MuJoCo's muscles: the stiffness-augmented allocation's warm start (:func:`stiffness_work`).
    """

    d: mujoco.MjData
    z: np.ndarray
    x: np.ndarray
    work: np.ndarray
    k: int
    dt: float
    diverged: bool = False
    muscles: PairState | None = None
    cocontraction: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    stiffness_work: np.ndarray | None = None

    @property
    def t(self) -> float:
        """Time of the state, ``k dt`` [s]."""
        return self.k * self.dt


def _period_rows(arr, n: int, shape: tuple, name: str, k0: int) -> np.ndarray:
    """``arr`` as ``(n,) + shape`` float rows for periods ``k0 .. k0+n-1`` (a callable is called per index)."""
    if arr is None:
        return np.zeros((0,) + shape)
    if callable(arr):
        arr = [arr(k) for k in range(k0, k0 + n)]
    out = np.ascontiguousarray(np.asarray(arr, dtype=float))
    if out.shape != (n,) + shape:
        raise LimbctlError(f"{name} must have shape {(n,) + shape} (one row per period), got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise LimbctlError(f"{name} must be finite, got non-finite entries")
    return out


_REC_FIELDS = (("t", "t"), ("q", "q"), ("qd", "qd"), ("qr", "q_ref"), ("qdr", "qd_ref"), ("qddr", "qdd_ref"),
               ("e", "excitation"), ("a", "activation"), ("f", "force"), ("status", "status"),
               ("resid", "residual"), ("tau", "torque"), ("sat", "saturated"), ("unreach", "stiffness_unreachable"))


_F8, _I1, _B1 = np.dtype(np.float64), np.dtype(np.int8), np.dtype(np.bool_)
_REC_KINDS = {"t": ("", _F8), "q": ("c", _F8), "qd": ("c", _F8), "qr": ("c", _F8), "qdr": ("c", _F8),
              "qddr": ("c", _F8), "e": ("u", _F8), "a": ("u", _F8), "f": ("u", _F8), "status": ("", _I1),
              "resid": ("c", _F8), "unreach": ("c", _B1)}
_REC_PAIRS = {"tau": ("c", _F8), "sat": ("c", _B1)}
"""Record arrays: row shape (``c``: one column per controlled DOF, ``u``: per muscle) and dtype."""


def _record(out, n: int, n_c: int, nu: int, pairs: bool, row: int = 0) -> dict:
    """Record arrays of a chunk of ``n`` rows: fresh (``row`` 0), or ``out``'s (checked: at least
    ``row + n`` rows) to write rows ``row .. row+n-1`` of."""
    kinds = {**_REC_KINDS, **_REC_PAIRS} if pairs else _REC_KINDS
    cols = {"": (), "c": (n_c,), "u": (nu,)}
    if out is None:
        if row != 0:
            raise LimbctlError(f"out_row must be 0 without a record to write into (out), got {row!r}")
        rec = {k: np.empty((n,) + cols[c], dt) for k, (c, dt) in kinds.items()}
        rec["status"][:] = 0
        return rec
    if not (isinstance(row, (int, np.integer)) and row >= 0):
        raise LimbctlError(f"out_row must be an integer >= 0, got {row!r}")
    names = dict(_REC_FIELDS)
    rec = {}
    for k, (c, dt) in kinds.items():
        a = getattr(out, names[k])
        if k == "resid" and pairs and a is None:  # Hill pairs: residuals not wanted, not recorded
            rec[k] = np.empty((0, n_c))
            continue
        if k == "unreach" and not pairs and a is None:  # stiffness flags not wanted: written, not kept
            rec[k] = np.zeros((row + n,) + cols[c], dt)
            continue
        if (a is None or a.ndim != 1 + len(cols[c]) or a.shape[0] < row + n or a.shape[1:] != cols[c]
                or a.dtype != dt or not a.flags.c_contiguous or not a.flags.writeable):
            raise LimbctlError(f"out: a record of {row + n} rows, {n_c} joints and {nu} muscles is needed to write "
                               f"over; its {names[k]!r} array does not fit")
        rec[k] = a
    rec["status"][row:row + n] = 0
    return rec


def _rows(rec: dict, row: int, n: int) -> dict:
    """Rows ``row .. row+n-1`` of the record arrays (views); an empty array stays empty."""
    return {k: (a[row:row + n] if a.shape[0] else a) for k, a in rec.items()}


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


def _notify(observers, chunk, state) -> None:
    for obs in observers:
        if getattr(obs, "per_period", False):
            for i in range(len(chunk)):
                obs(chunk.rows(i, i + 1), state)
        else:
            obs(chunk, state)


class MuscleLoop:
    """The law driving one :class:`MuJoCoModel`: the single owner of ``dt`` and the substeps.

    Three ways to drive it: :meth:`run` (a whole reference from rest), :meth:`start` once then
    :meth:`advance` a chunk of periods at a time (references computed on the fly, pushes, observers
    such as a recorder or a live viewer called after each chunk), or :meth:`start` then
    :meth:`control` once per period in the caller's own ``mj_step`` loop.

    Parameters
    ----------
    model : MuJoCoModel
    params : LawParams
    """

    def __init__(self, model: MuJoCoModel, params: LawParams = LawParams()):
        self.model = model
        self.params = params
        self.n_sub = substeps(model, params.dt)
        self.dt = params.dt
        g = params.gains
        self.gains = (float(g.kp), float(g.kd), float(g.ki))
        self.w = weights_for(model, params.weights)
        self._range = np.ascontiguousarray(model.controlled_range, dtype=float)
        self.pairs = isinstance(model, HillPairs)
        """Whether the model is limbctl's Hill pairs (else MuJoCo's muscles)."""
        self._out_checked = None
        """``(weakref to out, rows, arrays)``: the last record :meth:`advance` checked (:meth:`_record`)."""
        self._views = None
        """``(d, views)``: the last ``MjData``'s buffers the Hill-pair kernel takes (:meth:`_advance_pairs`)."""
        self._control = None
        """The last state :meth:`control` checked, and the kernel's arguments for it (:meth:`_control_setup`)."""
        if self.pairs:
            self._PM = pair_model_tuple(model, self.dt)
            self._pwork = PairWork(model)
        else:
            self._work = LawWork(model)
            self._MD = model_tuple(model, self._work.dep_master_dof)

    @property
    def meta(self) -> dict:
        return {"dt": self.dt, "n_sub": self.n_sub, "omega_n": self.params.omega_n,
                "weights": self.params.weights.value}

    def reference_rows(self, q, qd, qdd) -> np.ndarray:
        """``(n, 3, n_c)`` reference rows from arrays ``(n, n_c)`` [rad, rad/s, rad/s^2], checked
        against the joint ranges."""
        q, qd, qdd = (np.asarray(a, float) for a in (q, qd, qdd))
        n = q.shape[0] if q.ndim else 1
        q, qd, qdd = (a.reshape(n, -1) for a in (q, qd, qdd))
        if q.shape[1] != self.model.n_c or qd.shape != q.shape or qdd.shape != q.shape:
            raise LimbctlError(f"reference must give the {self.model.n_c} controlled DOFs "
                               f"({', '.join(self.model.controlled_names)}), got {q.shape[1]}")
        ref = np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))
        self._check_reference(ref)
        return ref

    def _check_reference(self, ref: np.ndarray) -> None:
        n_c = self.model.n_c
        if ref.ndim != 3 or ref.shape[1:] != (3, n_c):
            raise LimbctlError(f"ref must have shape (n, 3, {n_c}) (q*, qd*, qdd* rows of the controlled DOFs "
                               f"{', '.join(self.model.controlled_names)}), got {ref.shape}")
        ref = np.ascontiguousarray(ref, dtype=float)
        rng = self._range
        fin, c = _reference_ok(ref, rng)
        if not fin:
            raise LimbctlError("ref must be finite, got non-finite entries")
        if c >= 0:
            q = ref[:, 0]
            lo, hi = rng.T
            raise LimbctlError(f"reference for joint {self.model.controlled_names[c]} must stay within "
                               f"[{math.degrees(lo[c]):g}, {math.degrees(hi[c]):g}] deg, reaches "
                               f"{math.degrees(q[:, c].min()):g}..{math.degrees(q[:, c].max()):g}")

    def reference_table(self, reference, n_periods: int, k0: int = 0) -> np.ndarray:
        """``(N+1, 3, n_c)``: ``reference(t)`` (a callable returning ``(q, qd, qdd)`` for an array of
        times, as :mod:`limbctl.reference.targets`' references do) at ``t_k = k dt``, ``k = k0 .. k0+N``; checked
        against the joint ranges."""
        t = (k0 + np.arange(n_periods + 1)) * self.dt
        q, qd, qdd = (np.asarray(a, float).reshape(t.size, -1) for a in reference(t))
        if q.shape[1] != self.model.n_c:
            raise LimbctlError(f"reference must give the {self.model.n_c} controlled DOFs "
                               f"({', '.join(self.model.controlled_names)}), got {q.shape[1]}")
        ref = np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))
        self._check_reference(ref)
        return ref

    def holding_activation(self, d: mujoco.MjData) -> tuple[np.ndarray, int]:
        """Activations ``(nu,)`` that hold the state ``d`` still (``v = 0``: static optimization at rest,
        within ``[e_lo, e_hi]``, the activations a held excitation can keep), and the allocation status.
        Hill pairs: :func:`limbctl.control.controller.holding_activation` (the pulling muscle of each pair), flat ``(nu,)``."""
        mdl = self.model
        if self.pairs:
            from limbctl.control.controller import hold_pairs

            return hold_pairs(mdl, d, mdl.rest_state(d)), int(ST_EXACT)
        T = evaluate(mdl, d, np.zeros(mdl.n_c))
        A = np.ascontiguousarray(T.R * T.G)
        b = T.tau - T.R @ T.Fp
        x = np.ascontiguousarray(np.clip(d.act[mdl.act_adr], mdl.e_lo, mdl.e_hi))
        r = np.zeros(mdl.n_c)
        work = make_work(mdl.n_c, mdl.nu)
        status = static_optimization(A, b, np.array(mdl.e_lo), np.array(mdl.e_hi), self.w, x, r, work)
        return x, int(status)

    def start(self, q0=None, d: mujoco.MjData | None = None, hold_start: bool = True, x0=None) -> LoopState:
        """A fresh :class:`LoopState` at period 0: at rest at ``q0`` [rad] (controlled DOFs; default the
        model's reference pose), or the given state ``d`` (``mj_step1`` current, or any state for
        :meth:`control`, which runs ``mj_step1`` itself), which then advances in place, not copied.
        ``hold_start``: a state made here starts with the activations that hold it
        (:meth:`holding_activation`), not relaxed. ``x0``: the allocation's first warm start (default
        the current activations). The PID integrals start at 0, the allocation cold."""
        mdl = self.model
        if self.pairs:
            if d is None:
                d = mdl.make_data(q0)
            muscles = mdl.rest_state(d)
            if hold_start:
                muscles.a[:] = self.holding_activation(d)[0].reshape(-1, 2)
            z = np.zeros(mdl.n_c)
            return LoopState(d=d, z=z, x=np.zeros(0), work=np.zeros(0), k=0, dt=self.dt, muscles=muscles,
                             cocontraction=np.zeros(mdl.n_c), stiffness=np.zeros(mdl.n_c))
        if d is None:
            d = mdl.make_data(q0)
            if hold_start:
                d.act[mdl.act_adr] = self.holding_activation(d)[0]
        x = np.array(d.act[mdl.act_adr], dtype=float) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (mdl.nu,):
            raise LimbctlError(f"x0 must have shape ({mdl.nu},) (one activation per muscle), got {x.shape}")
        return LoopState(d=d, z=np.zeros(mdl.n_c), x=x, work=make_work(mdl.n_c, mdl.nu), k=0, dt=self.dt,
                         stiffness=np.zeros(mdl.n_c), stiffness_work=stiffness_work(mdl.n_c, mdl.nu))

    def advance(self, state: LoopState, ref, xfrc=None, qfrc=None, observers=(), compiled: bool = True,
                final: bool = False, out: LoopResult | None = None, check: bool = True, out_row: int = 0
                ) -> LoopResult:
        """Step ``state`` by ``n`` control periods, compiled (or Python-stepped: the same arithmetic).

        Parameters
        ----------
        state : LoopState
            From :meth:`start`; advanced in place to period ``k + n``.
        ref : array ``(n, 3, n_c)``
            Reference rows ``(q*, qd*, qdd*)`` [rad, rad/s, rad/s^2] for periods ``k .. k+n-1``
            (:meth:`reference_rows` builds them from arrays, :meth:`reference_table` from a reference).
        xfrc : array ``(n, nbody, 6)`` or callable ``k -> (nbody, 6)``, optional
            Applied body wrenches (MuJoCo's ``xfrc_applied``: force [N] then torque [N m], world frame,
            at the body's centre of mass) held over period ``k``; zeroed after the chunk. ``None``:
            ``xfrc_applied`` is left as it is.
        qfrc : array ``(n, nv)`` or callable ``k -> (nv,)``, optional
            Applied generalized forces [N m or N] (MuJoCo's ``qfrc_applied``: joint torque pulses),
            likewise. The law does not see either: they are disturbances.
        observers : iterable of callables
            Each called as ``observer(chunk, state)`` after the chunk; one whose attribute
            ``per_period`` is true is called once per period with that period's one-row chunk.
            On divergence they are called with the rows before it, then :class:`SimulationDiverged` is raised.
        final : bool
            The last row is the run's end instant: recorded (the law is evaluated there) but not
            stepped; the state then stays at period ``k + n - 1``.
        out : LoopResult, optional
            A record (views allowed) whose rows ``out_row .. out_row+n-1`` this chunk writes over and
            the returned chunk shares: a host recording a long run into memory it already has, one
            chunk after the other into the same record. Hill pairs: its ``residual`` may be None (not
            recorded).
        out_row : int
            The first row of ``out`` this chunk writes (default 0); ``out`` must have at least
            ``out_row + n`` rows.
        check : bool
            Check ``ref`` (finite, within the joint ranges). ``False``: the caller vouches for rows it
            built from checked poses (the pose FSM's minimum-jerk segments), saving a pass over them.

        Returns
        -------
        LoopResult
            ``n`` rows: the state at ``t_k .. t_{k+n-1}`` and what the law chose there.

        Raises :class:`SimulationDiverged` (time and state) if the state stops being finite or MuJoCo
        warns of a bad acceleration; the state is then marked ``diverged`` and cannot be advanced.
        """
        ref = np.ascontiguousarray(np.asarray(ref, dtype=float))
        if check:
            self._check_reference(ref)
        elif ref.ndim != 3 or ref.shape[1:] != (3, self.model.n_c):
            raise LimbctlError(f"ref must have shape (n, 3, {self.model.n_c}), got {ref.shape}")
        return self._advance(state, ref, xfrc, qfrc, observers, compiled, final=final, out=out, out_row=out_row)

    def control(self, state: LoopState, reference_row) -> np.ndarray:
        """One period's excitations for a caller who steps MuJoCo themselves.

        The caller's loop, on their own ``MjModel`` ``m`` (the one this loop's model was described
        from, :meth:`MuJoCoModel.from_mjmodel`) and ``MjData`` ``d`` (:meth:`start` with ``d=d``)::

            for row in ref:                          # (n, 3, n_c) rows, :meth:`reference_rows`
                d.ctrl[:] = loop.control(state, row)
                mujoco.mj_step(m, d, nstep=loop.n_sub)

        gives the trajectory :meth:`run` gives (the same arithmetic, bit for bit). Per call: MuJoCo's
        ``mj_step1`` at the current state (``d``'s position and velocity stages made current), then the
        law (:func:`law_period`: PID, inverse dynamics, activation box, static optimization, inverse
        activation dynamics), compiled, on ``d`` in place.

        Parameters
        ----------
        state : LoopState
            From :meth:`start` (MuJoCo's muscles). This call advances what the law owns: the PID
            integrals ``z`` (conditional integration, as :meth:`advance`), the allocation's warm start
            ``x`` and ``work``, and the period index ``k`` by one. ``state.d`` is read, and its ``ctrl``
            written; stepping it is the caller's.
        reference_row : array ``(3, n_c)``
            ``(q*, qd*, qdd*)`` [rad, rad/s, rad/s^2] of the controlled DOFs for this period; ``q*``
            within the joint ranges.

        Returns
        -------
        ndarray ``(nu,)``
            The excitations [-] for the next ``n_sub`` timesteps, in ``ctrlrange`` (also written to
            ``state.d.ctrl``); a fresh array.

        Raises :class:`LimbctlError` for a bad row or state (nothing written), :class:`SimulationDiverged`
        when the state is not finite (the state is then marked ``diverged``). Hill pairs cannot be
        stepped by MuJoCo alone (their forces and activations are limbctl's): drive them with :meth:`advance`.
        """
        c = self._control
        if (c is None or c[0] is not state or c[1] is not state.d or c[2] is not state.z or c[3] is not state.x
                or c[4] is not state.work or c[5] is not state.stiffness or c[6] is not state.stiffness_work
                or state.diverged):
            c = self._control_setup(state)
        row = reference_row
        if type(row) is not np.ndarray or row.shape != c[7] or row.dtype != _F8 or not row.flags.c_contiguous:
            row = self._control_row(row)
        st = control_period(*c[8], row, *c[9])
        if st < 0:
            self._control_refused(state, row, st)
        state.k += 1
        return c[10].copy()

    def _control_setup(self, state) -> tuple:
        """:meth:`control`'s checks of a state it has not seen (or whose arrays were replaced), and the
        kernel's arguments: ``(state, d, z, x, work, stiffness, stiffness_work, row shape, args before
        the row, args after it, e)``."""
        self._control = None
        if self.pairs:
            raise LimbctlError("control: Hill pairs are stepped by limbctl (their forces and activations are its "
                               "own), not by mj_step alone; drive them with MuscleLoop.advance")
        if not isinstance(state, LoopState):
            raise LimbctlError(f"state must be a LoopState (MuscleLoop.start), got {type(state).__name__}")
        self._check_live(state)
        mdl = self.model
        m, d = mdl.mjmodel, state.d
        if not isinstance(d, mujoco.MjData) or d.qpos.shape != (m.nq,) or d.act.shape != (m.na,):
            raise LimbctlError("state.d must be an MjData of this loop's MjModel (MuscleLoop.start(d=...))")
        for name, n in (("z", mdl.n_c), ("x", mdl.nu)):
            a = getattr(state, name)
            if (not isinstance(a, np.ndarray) or a.shape != (n,) or a.dtype != _F8 or not a.flags.c_contiguous
                    or not a.flags.writeable):
                raise LimbctlError(f"state.{name} must be a writable float64 array of shape ({n},), got "
                                   f"{np.asarray(a).shape}")
        kt = self._stiffness_targets(state)
        arrays = self._work.arrays
        W = arrays[:15] + (state.work,) + arrays[16:]
        S = self._work.stiff + (kt, self._work.unreach, state.stiffness_work)
        kp, kd, ki = self.gains
        c = (state, d, state.z, state.x, state.work, kt, state.stiffness_work, (3, mdl.n_c),
             (m._address, d._address, self._MD, data_tuple(d), W, S, state.x, self.w),
             (self._range, kp, kd, ki, state.z, mdl.damp_h, mdl.timestep, self.n_sub, self.dt), W[14])
        self._control = c
        return c

    def _control_row(self, row) -> np.ndarray:
        """:meth:`control`'s ``reference_row`` as a ``(3, n_c)`` float64 array, or :class:`LimbctlError`."""
        n_c = self.model.n_c
        out = np.ascontiguousarray(np.asarray(row, dtype=float))
        if out.shape != (3, n_c):
            raise LimbctlError(f"reference_row must have shape (3, {n_c}) (q*, qd*, qdd* of the controlled DOFs "
                               f"{', '.join(self.model.controlled_names)}), got {out.shape}")
        return out

    def _control_refused(self, state, row, st: int) -> None:
        """Raise what :func:`control_period`'s refusal ``st`` means."""
        mdl = self.model
        if st == CTL_DIVERGED:
            state.diverged = True
            self._control = None
            d = state.d
            raise diverged(state.t, "the state is not finite or passed mjMAXVAL", state.t, mdl.controlled_names,
                           np.degrees(d.qpos[mdl.controlled_qpos]), np.degrees(d.qvel[mdl.controlled]),
                           activation=d.act.copy())
        if st == CTL_REF_NONFINITE:
            raise LimbctlError("reference_row must be finite, got non-finite entries")
        c = CTL_REF_RANGE - st
        if c < mdl.n_c:
            lo, hi = np.degrees(self._range[c])
            raise LimbctlError(f"reference for joint {mdl.controlled_names[c]} must stay within [{lo:g}, {hi:g}] "
                               f"deg, got {math.degrees(row[0, c]):g}")
        c -= mdl.n_c
        raise LimbctlError(f"stiffness for joint {mdl.controlled_names[c]} must be >= 0 N m/rad (0: off), got "
                           f"{state.stiffness[c]!r}")

    def _check_live(self, state) -> None:
        """A state this loop can go on with: not diverged, and made for this loop's ``dt``."""
        if state.diverged:
            raise LimbctlError("state has diverged (SimulationDiverged was raised); start a new one")
        if abs(state.dt - self.dt) > 1e-15:
            raise LimbctlError(f"state.dt must be this loop's dt = {self.dt:g} s, got {state.dt!r}")

    def _advance(self, state, ref, xfrc, qfrc, observers, compiled, final, out=None, out_row=0) -> LoopResult:
        """``advance``; ``final``: the last row is recorded but not stepped (:meth:`run`'s end instant)."""
        import time

        self._check_live(state)
        mdl = self.model
        m, d = mdl.mjmodel, state.d
        n = ref.shape[0]
        n_step = n - 1 if final else n
        xf = _period_rows(xfrc, n_step, (m.nbody, 6), "xfrc", state.k)
        qf = _period_rows(qfrc, n_step, (m.nv,), "qfrc", state.k)
        rec = self._record(out, n, out_row)
        if self.pairs:
            return self._advance_pairs(state, ref, xf, qf, observers, compiled, final, rec, out_row)
        if out is not None:
            rec = _rows(rec, out_row, n)
        arrays = self._work.arrays
        W = arrays[:15] + (state.work,) + arrays[16:]
        S = self._work.stiff + (self._stiffness_targets(state), self._work.unreach, state.stiffness_work)
        D = data_tuple(d)
        kp, kd, ki = self.gains
        h = mdl.timestep
        k_last = n - 1 if final else -1
        warn_idx = int(mujoco.mjtWarning.mjWARN_BADQACC)
        warn0 = d.warning[warn_idx].number
        t0 = time.perf_counter()
        if compiled:
            bad = run_periods(m._address, d._address, self._MD, D, W, S, state.x, self.w, ref, kp, kd, ki, state.z,
                              mdl.damp_h, h, self.n_sub, self.dt, 0, n, k_last, rec["q"], rec["qd"], rec["e"],
                              rec["a"], rec["f"], rec["status"], rec["resid"], rec["unreach"], d.xfrc_applied, xf,
                              d.qfrc_applied, qf)
        else:
            bad = self._run_python(m, d, D, W, S, state.x, ref, state.z, n, k_last, rec, xf, qf)
        wall = time.perf_counter() - t0
        if xf.shape[0]:
            d.xfrc_applied[:] = 0.0
        if qf.shape[0]:
            d.qfrc_applied[:] = 0.0
        warned = d.warning[warn_idx].number > warn0
        n_rows = n if bad < 0 else bad
        k0 = state.k
        chunk = self._chunk(rec, ref, k0, n_rows, wall)
        state.k = k0 + (bad if bad >= 0 else n_step)
        if bad >= 0 or warned:
            state.diverged = True
        _notify(observers, chunk, state)
        if state.diverged:
            tb = (k0 + (bad if bad >= 0 else n_step)) * self.dt
            raise diverged(tb, f"MuJoCo's bad-qacc warnings: {d.warning[warn_idx].number - warn0}", tb,
                           mdl.controlled_names, np.degrees(d.qpos[mdl.controlled_qpos]),
                           np.degrees(d.qvel[mdl.controlled]), activation=d.act.copy())
        return chunk

    def _record(self, out, n: int, row: int) -> dict:
        """:func:`_record` for this loop's model. A record once checked is not checked again while it is
        the same object and the rows fit (a host recording chunk after chunk into one record)."""
        seen = self._out_checked
        if (out is not None and seen is not None and seen[0]() is out and isinstance(row, int) and row >= 0
                and row + n <= seen[1]):
            rec = seen[2]
            rec["status"][row:row + n] = 0
            return rec
        rec = _record(out, n, self.model.n_c, self.model.nu, self.pairs, row)
        if out is not None:
            self._out_checked = (weakref.ref(out), min(a.shape[0] for a in rec.values() if a.shape[0]), rec)
        return rec

    def _chunk(self, rec, ref, k0, n_rows, wall, recorded=False, row=0) -> LoopResult:
        """The chunk's :class:`LoopResult` over rows ``row .. row+n_rows-1`` of ``rec`` (unless the kernel
        did (``recorded``), the times and the reference rows written in)."""
        if not recorded:
            rec["t"][:] = (k0 + np.arange(rec["t"].shape[0])) * self.dt
            rec["qr"][:n_rows], rec["qdr"][:n_rows], rec["qddr"][:n_rows] = (ref[:n_rows, 0], ref[:n_rows, 1],
                                                                              ref[:n_rows, 2])
        mdl = self.model
        end = row + n_rows
        return LoopResult(**{f: (rec[k][row:end] if k in rec and rec[k].shape[0] else None)
                             for k, f in _REC_FIELDS},
                          joint_names=mdl.controlled_names, muscle_names=mdl.muscle_names, wall=wall,
                          meta=self.meta)

    def _stiffness_targets(self, state) -> np.ndarray:
        """``state.stiffness`` checked: ``(n_c,)`` finite targets >= 0 [N m/rad] (0: off); the augmented
        allocation's warm start made if missing."""
        n_c = self.model.n_c
        if state.stiffness is None:
            state.stiffness = np.zeros(n_c)
        kt = state.stiffness
        if (not isinstance(kt, np.ndarray) or kt.shape != (n_c,) or kt.dtype != np.float64
                or not kt.flags.c_contiguous):
            raise LimbctlError(f"state.stiffness must be a float64 array of shape ({n_c},) (one target per "
                               f"controlled DOF, N m/rad), got {np.asarray(kt).shape}")
        if not np.all(np.isfinite(kt)) or np.any(kt < 0):
            bad = int(np.nonzero(~(np.isfinite(kt) & (kt >= 0)))[0][0])
            raise LimbctlError(f"stiffness for joint {self.model.controlled_names[bad]} must be >= 0 N m/rad "
                               f"(0: off), got {kt[bad]!r}")
        if state.stiffness_work is None:
            state.stiffness_work = stiffness_work(n_c, self.model.nu)
        return kt

    def _advance_pairs(self, state, ref, xf, qf, observers, compiled, final, rec, row) -> LoopResult:
        """:meth:`advance` on Hill pairs: :func:`run_pair_periods` (or its Python-stepped twin)."""
        import time

        mdl = self.model
        m, d = mdl.mjmodel, state.d
        mus = state.muscles
        if mus is None:
            raise LimbctlError("state.muscles must hold the pairs' PairState (start the state with this loop)")
        n = ref.shape[0]
        n_step = n - 1 if final else n
        planned = self.params.linearization is Linearization.PLANNED
        if planned and mus.la_planned is None:
            mus.la_planned = mus.la.copy()
        LAP = mus.la_planned if planned else mus.la
        kp, kd, ki = self.gains
        mode = int(self.params.pair_allocation)
        if self._views is None or self._views[0] is not d:  # views of d's buffers, stable over its life
            w = d.warning
            self._views = (d, (m._address, d._address, d.qpos, d.qvel, d.qfrc_bias, d.qfrc_passive, d.qfrc_applied,
                               d.xfrc_applied, w.number, w.lastinfo))
        ma, da, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, xfrc_applied, warn, lastinfo = self._views[1]
        warn0 = warn.copy()
        div = np.zeros(2, np.int64)
        PW = self._pwork.arrays
        k_last = n - 1 if final else -1
        k0 = state.k
        if not compiled:
            rec, row = _rows(rec, row, n), 0
        t0 = time.perf_counter()
        with mujoco_log_off():
            if compiled:
                bad = run_pair_periods(
                    ma, da, self._PM, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, PW, mus.a, mus.la, LAP,
                    state.z, state.cocontraction, state.stiffness, ref, kp, kd, ki, self.dt, self.n_sub, mode,
                    planned, k_last, k0, row, rec["t"], rec["q"], rec["qd"], rec["e"], rec["a"], rec["f"], rec["tau"],
                    rec["sat"], rec["unreach"], rec["status"], rec["resid"], (rec["qr"], rec["qdr"], rec["qddr"]),
                    xfrc_applied, xf, qf, warn, lastinfo, warn0, div)
            else:
                bad = self._run_pairs_python(m, d, mus, LAP, state, ref, xf, qf, planned, mode, k_last, rec, warn,
                                             lastinfo, warn0, div)
        wall = time.perf_counter() - t0
        if xf.shape[0]:
            xfrc_applied[:] = 0.0
        n_rows = n if bad < 0 else bad
        chunk = self._chunk(rec, ref, k0, n_rows, wall, recorded=compiled, row=row)
        state.k = k0 + (bad if bad >= 0 else n_step)
        if bad >= 0:
            state.diverged = True
        _notify(observers, chunk, state)
        if bad >= 0:
            cause = divergence_cause(int(div[0]), int(div[1]), mdl, d.qpos, d.qvel)
            i = bad - 1
            raise diverged((k0 + bad) * self.dt, cause, (k0 + i) * self.dt, mdl.joint_names,
                           np.degrees(rec["q"][row + i]), np.degrees(rec["qd"][row + i]))
        return chunk

    def _run_pairs_python(self, m, d, mus, LAP, state, ref, xf, qf, planned, mode, k_last, rec, warn, lastinfo,
                          warn0, div) -> int:
        """The Python-stepped path on Hill pairs: :func:`pair_law_period` per period, MuJoCo's bindings to step."""
        mdl = self.model
        kp, kd, ki = self.gains
        PW = self._pwork.arrays
        q, qd, E, force, tau_m, sat, unreach, resid = PW[:8]
        none = np.zeros(0)
        has_resid = rec["resid"].shape[0] > 0
        for k in range(ref.shape[0]):
            st = pair_law_period(m._address, d._address, self._PM, d.qpos, d.qvel, d.qfrc_bias, d.qfrc_passive, PW,
                                 mus.a, mus.la, LAP, state.z, state.cocontraction, state.stiffness, ref, k,
                                 kp, kd, ki, self.dt, mode, planned, has_resid)
            rec["status"][k] = st
            rec["q"][k], rec["qd"][k] = q, qd
            rec["e"][k], rec["a"][k], rec["f"][k] = E.reshape(-1), mus.a.reshape(-1), force.reshape(-1)
            rec["tau"][k], rec["sat"][k], rec["unreach"][k] = tau_m, sat, unreach
            if has_resid:
                rec["resid"][k] = resid
            if k == k_last:
                break
            if xf.shape[0]:
                d.xfrc_applied[:] = xf[k]
            pair_step_python(m, d, self._PM, PW, mus.a, mus.la, LAP, ref[k, 0], qf[k] if qf.shape[0] else none,
                             self.n_sub, self.dt, planned)
            cause, index = state_check(d.qpos, d.qvel, mdl.qadr, mdl.dadr, mdl.joint_range, warn, lastinfo, warn0)
            if cause != DIV_OK:
                div[0], div[1] = cause, index
                rec["status"][k] = DIVERGED
                return k + 1
        return -1

    def run(self, reference, duration: float, q0=None, d: mujoco.MjData | None = None, compiled: bool = True,
            x0=None, hold_start: bool = True, xfrc=None, qfrc=None, observers=()) -> LoopResult:
        """Drive the model along ``reference`` for ``duration`` [s] from rest at ``q0`` [rad] (default: the
        reference's start), or from the state ``d`` (``mj_step1`` current) if given, which then advances:
        :meth:`start`, then one :meth:`advance` of ``N`` periods and the end instant ``t_N`` recorded
        (``N + 1`` rows). ``hold_start``: a fresh state starts with the activations that hold it
        (:meth:`holding_activation`), not relaxed. ``xfrc``/``qfrc``/``observers``: as in :meth:`advance`.

        Raises :class:`SimulationDiverged` with the time and state if the state stops being finite.
        """
        check_positive("duration", duration, "s")
        N = int(round(duration / self.dt))
        if N < 1 or abs(N * self.dt - duration) > 1e-9 * duration:
            raise LimbctlError(f"duration must be a whole number (>= 1) of control periods dt = {self.dt:g} s, "
                               f"got {duration!r}")
        ref = self.reference_table(reference, N)
        state = self.start(q0=ref[0, 0] if (q0 is None and d is None) else q0, d=d, hold_start=hold_start, x0=x0)
        return self._advance(state, ref, xfrc, qfrc, observers, compiled, final=True)

    def _run_python(self, m, d, D, W, S, x, ref, z, n, k_last, rec, xf, qf) -> int:
        """The Python-stepped path: :func:`law_period` per period, MuJoCo's bindings to step."""
        mdl = self.model
        kp, kd, ki = self.gains
        G, Fp, a_now, r, e = W[6], W[7], W[12], W[13], W[14]
        for k in range(n):
            rec["q"][k] = d.qpos[mdl.controlled_qpos]
            rec["qd"][k] = d.qvel[mdl.controlled]
            st = law_period(m._address, d._address, self._MD, D, W, S, x, self.w, ref[k, 0], ref[k, 1], ref[k, 2],
                            kp, kd, ki, z, mdl.damp_h, mdl.timestep, self.n_sub, self.dt)
            rec["status"][k] = st
            rec["unreach"][k] = S[24]
            rec["e"][k] = e
            rec["a"][k] = a_now
            rec["f"][k] = Fp + G * a_now
            rec["resid"][k] = r
            if k == k_last:
                break
            if xf.shape[0]:
                d.xfrc_applied[:] = xf[k]
            if qf.shape[0]:
                d.qfrc_applied[:] = qf[k]
            for _ in range(self.n_sub):
                mujoco.mj_step2(m, d)
                mujoco.mj_step1(m, d)
            if not _finite_state(d.qpos, d.qvel, d.act):
                rec["status"][k] = DIVERGED
                return k + 1
        return -1


# --- cost against MuJoCo's bare step -----------------------------------------------------------------

@njit(cache=True)
def replay_bare(ma, da, ctrl, E, n_sub):
    """MuJoCo's bare ``mj_step`` with the excitations ``E`` ``(N, nu)`` replayed, ``n_sub`` steps per row."""
    for k in range(E.shape[0]):
        for j in range(E.shape[1]):
            ctrl[j] = E[k, j]
        for _ in range(n_sub):
            mj_step(ma, da)


def measure_overhead(loop: MuscleLoop, reference, duration: float, start: mujoco.MjData | None = None,
                     repeats: int = 15) -> dict:
    """Wall time per simulated second [us/s] of the compiled loop, and of MuJoCo's bare ``mj_step``
    replaying the loop's excitations from the same start, best of ``repeats`` each (interleaved,
    after a warm-up); ``overhead = law / bare - 1``.

    ``start``: the initial state (copied for each run; default: rest at the reference's start,
    holding activations). The replay must reach the loop's final state to 1e-9 (checked): the two
    do the same physics and the loop adds only the law.
    """
    import time

    m = loop.model.mjmodel
    if start is None:
        start = loop.model.make_data(np.asarray(reference(0.0)[0], float).reshape(-1))
        start.act[loop.model.act_adr] = loop.holding_activation(start)[0]
    d = mujoco.MjData(m)
    best_law = best_bare = math.inf
    E = None
    for i in range(repeats + 1):
        mujoco.mj_copyData(d, m, start)
        res = loop.run(reference, duration, d=d)
        q_end = d.qpos.copy()
        if E is None:
            E = np.ascontiguousarray(res.excitation[:-1])
        mujoco.mj_copyData(d, m, start)
        t0 = time.perf_counter()
        replay_bare(m._address, d._address, d.ctrl, E, loop.n_sub)
        bare = time.perf_counter() - t0
        if np.abs(d.qpos - q_end).max() > 1e-9:
            raise RuntimeError("the replay of bare mj_step did not reach the loop's final state")
        if i > 0:  # the first pair warms up (compilation, caches)
            best_law, best_bare = min(best_law, res.wall), min(best_bare, bare)
    sim = float(res.t[-1])
    steps = sim / loop.model.timestep
    return {"law_us_per_sim_s": best_law / sim * 1e6, "bare_us_per_sim_s": best_bare / sim * 1e6,
            "law_us_per_step": best_law / steps * 1e6, "bare_us_per_step": best_bare / steps * 1e6,
            "overhead": best_law / best_bare - 1.0}
