"""The control law, compiled once, for any MuJoCo muscle model (:class:`~limbctl.plants.mujoco_model.MuJoCoModel`).

Per control period ``dt`` (``n_sub`` MuJoCo timesteps), at the current state
(Cruz Ruiz, Pontonnier & Dumont 2014, eqs. 3-5, generalized to many muscles per DOF):

1. reference ``(q*, qd*, qdd*)`` on the controlled DOFs;
2. PID with every pole at ``-omega_n`` (:meth:`limbctl.controller.PIDGains.critically_damped`):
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
(:meth:`MuscleLoop.run` with ``compiled=False``) calls :func:`law_period` once per period and
MuJoCo's Python bindings to step -- the same arithmetic, tested equal.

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
from limbctl.controller import PIDGains
from limbctl.errors import LimbctlError, SimulationDiverged, check_positive
from limbctl.mjlib import mj_step1, mj_step2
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
)

ST_EXACT, ST_INFEASIBLE, ST_ITERATIONS = STATUS_EXACT, STATUS_INFEASIBLE, STATUS_ITERATION_LIMIT
"""Allocation status per period (:func:`limbctl.control.allocation.static_optimization`)."""
INTEGRATE_RTOL = 1e-8
"""A DOF whose torque residual is below this fraction of its torque terms keeps integrating its error
when the allocation as a whole is infeasible (the hand's DOFs of MyoSuite's arm, say) [-]."""
DIVERGED = 3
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
    """

    omega_n: float = 20.0
    dt: float = 0.002
    weights: Weights = Weights.UNIFORM
    integral: bool = True

    def __post_init__(self) -> None:
        check_positive("omega_n", self.omega_n, "rad/s")
        check_positive("dt", self.dt, "s")
        if not isinstance(self.weights, Weights):
            raise LimbctlError(f"weights must be one of {', '.join(w.name for w in Weights)}, got {self.weights!r}")

    @property
    def gains(self) -> PIDGains:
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
    if mode is Weights.UNIFORM:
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


@njit(cache=True, inline="always")
def law_period(ma, da, MD, D, W, x, w, qr, qdr, qddr, kp, kd, ki, z, damp_h, h, n_sub, dt):
    """One period of the law at the current state (``mj_step1`` has run): excitations into ``ctrl``.

    ``MD``: :func:`model_tuple`; ``D``: :func:`data_tuple`; ``W``: :attr:`LawWork.arrays`.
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
        err = qr[c] - qpos[cq[c]]
        v[c] = qddr[c] + kd * (qdr[c] - qvel[controlled[c]]) + kp * err + ki * z[c]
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
    status = static_optimization(A, b, lo, hi, w, x, r, work)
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


@njit(cache=True)
def run_periods(ma, da, MD, D, W, x, w, ref, kp, kd, ki, z, damp_h, h, n_sub, dt, k0, k1, k_last,
                rec_q, rec_qd, rec_e, rec_a, rec_f, rec_status, rec_resid, xfrc_applied, xfrc, qfrc_applied, qfrc):
    """Periods ``k0 .. k1-1`` of the law and the model, compiled: :func:`law_period`, then ``n_sub``
    times ``mj_step2``/``mj_step1`` (by symbol; ``mj_step1`` is current on entry and exit).

    ``ref`` ``(N+1, 3, n_c)``: ``q*, qd*, qdd*`` per period. Row ``k`` of each record is the state at
    ``t_k = k dt`` and what the law chose there (``rec_f``: the muscle forces ``F_p + G a`` at ``t_k``);
    the instant ``k_last`` is recorded but not stepped. ``xfrc`` ``(N, nbody, 6)`` / ``qfrc`` ``(N, nv)``:
    the applied body wrenches [N, N m] / generalized forces written to ``xfrc_applied`` / ``qfrc_applied``
    for period ``k`` (an array with no rows: left as they are). Returns -1, or the period after which the
    state stopped being finite (or passed ``mjMAXVAL``).
    """
    controlled, cq = MD[0], MD[1]
    qpos, qvel, act = D[0], D[1], D[2]
    G, Fp, a_now, r, e = W[6], W[7], W[12], W[13], W[14]
    n_c = controlled.shape[0]
    nu = x.shape[0]
    for k in range(k0, k1):
        for c in range(n_c):
            rec_q[k, c] = qpos[cq[c]]
            rec_qd[k, c] = qvel[controlled[c]]
        st = law_period(ma, da, MD, D, W, x, w, ref[k, 0], ref[k, 1], ref[k, 2], kp, kd, ki, z, damp_h, h, n_sub,
                        dt)
        rec_status[k] = st
        for j in range(nu):
            rec_e[k, j] = e[j]
            rec_a[k, j] = a_now[j]
            rec_f[k, j] = Fp[j] + G[j] * a_now[j]
        for c in range(n_c):
            rec_resid[k, c] = r[c]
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

    _ROWS = ("t", "q", "qd", "q_ref", "qd_ref", "qdd_ref", "excitation", "activation", "force", "status",
             "residual")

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
        return LoopResult(**{k: getattr(self, k)[start:stop] for k in self._ROWS},
                          joint_names=self.joint_names, muscle_names=self.muscle_names, wall=0.0, meta=self.meta)

    @classmethod
    def concatenate(cls, chunks) -> LoopResult:
        """Consecutive chunks of one run as one record (``wall`` summed; ``meta`` the first's)."""
        chunks = list(chunks)
        if not chunks:
            raise LimbctlError("chunks must hold at least one LoopResult, got none")
        c0 = chunks[0]
        return cls(**{k: np.concatenate([getattr(c, k) for c in chunks]) for k in cls._ROWS},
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
        Index of the current period: the state is at ``t = k dt``.
    dt : float
        The loop's control period [s].
    diverged : bool
        The state left the finite numbers (:class:`SimulationDiverged` was raised); it cannot be advanced.
    """

    d: mujoco.MjData
    z: np.ndarray
    x: np.ndarray
    work: np.ndarray
    k: int
    dt: float
    diverged: bool = False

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


class MuscleLoop:
    """The law driving one :class:`MuJoCoModel`: the single owner of ``dt`` and the substeps.

    Two ways to drive it: :meth:`run` (a whole reference from rest), or :meth:`start` once then
    :meth:`advance` a chunk of periods at a time (references computed on the fly, pushes, observers
    such as a recorder or a live viewer called after each chunk).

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
        if not np.all(np.isfinite(ref)):
            raise LimbctlError("ref must be finite, got non-finite entries")
        q = ref[:, 0]
        lo, hi = self.model.controlled_range.T
        bad = np.nonzero(np.any((q < lo - 1e-12) | (q > hi + 1e-12), axis=0))[0]
        if bad.size:
            c = bad[0]
            raise LimbctlError(f"reference for joint {self.model.controlled_names[c]} must stay within "
                               f"[{math.degrees(lo[c]):g}, {math.degrees(hi[c]):g}] deg, reaches "
                               f"{math.degrees(q[:, c].min()):g}..{math.degrees(q[:, c].max()):g}")

    def reference_table(self, reference, n_periods: int, k0: int = 0) -> np.ndarray:
        """``(N+1, 3, n_c)``: ``reference(t)`` (a callable returning ``(q, qd, qdd)`` for an array of
        times, as :mod:`limbctl.targets`' references do) at ``t_k = k dt``, ``k = k0 .. k0+N``; checked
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
        within ``[e_lo, e_hi]``, the activations a held excitation can keep), and the allocation status."""
        mdl = self.model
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
        model's reference pose), or the given state ``d`` (``mj_step1`` current), which then advances
        in place. ``hold_start``: a state made here starts with the activations that hold it
        (:meth:`holding_activation`), not relaxed. ``x0``: the allocation's first warm start (default
        the current activations). The PID integrals start at 0, the allocation cold."""
        mdl = self.model
        if d is None:
            d = mdl.make_data(q0)
            if hold_start:
                d.act[mdl.act_adr] = self.holding_activation(d)[0]
        x = np.array(d.act[mdl.act_adr], dtype=float) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (mdl.nu,):
            raise LimbctlError(f"x0 must have shape ({mdl.nu},) (one activation per muscle), got {x.shape}")
        return LoopState(d=d, z=np.zeros(mdl.n_c), x=x, work=make_work(mdl.n_c, mdl.nu), k=0, dt=self.dt)

    def advance(self, state: LoopState, ref, xfrc=None, qfrc=None, observers=(), compiled: bool = True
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

        Returns
        -------
        LoopResult
            ``n`` rows: the state at ``t_k .. t_{k+n-1}`` and what the law chose there.

        Raises :class:`SimulationDiverged` (time and state) if the state stops being finite or MuJoCo
        warns of a bad acceleration; the state is then marked ``diverged`` and cannot be advanced.
        """
        ref = np.ascontiguousarray(np.asarray(ref, dtype=float))
        self._check_reference(ref)
        return self._advance(state, ref, xfrc, qfrc, observers, compiled, final=False)

    def _advance(self, state, ref, xfrc, qfrc, observers, compiled, final) -> LoopResult:
        """``advance``; ``final``: the last row is recorded but not stepped (:meth:`run`'s end instant)."""
        import time

        if state.diverged:
            raise LimbctlError("state has diverged (SimulationDiverged was raised); start a new one")
        if abs(state.dt - self.dt) > 1e-15:
            raise LimbctlError(f"state.dt must be this loop's dt = {self.dt:g} s, got {state.dt!r}")
        mdl = self.model
        m, d = mdl.mjmodel, state.d
        n = ref.shape[0]
        n_step = n - 1 if final else n
        xf = _period_rows(xfrc, n_step, (m.nbody, 6), "xfrc", state.k)
        qf = _period_rows(qfrc, n_step, (m.nv,), "qfrc", state.k)
        n_c, nu = mdl.n_c, mdl.nu
        rec = {"q": np.empty((n, n_c)), "qd": np.empty((n, n_c)), "e": np.empty((n, nu)),
               "a": np.empty((n, nu)), "f": np.empty((n, nu)), "status": np.zeros(n, np.int8),
               "resid": np.empty((n, n_c))}
        arrays = self._work.arrays
        W = arrays[:15] + (state.work,) + arrays[16:]
        D = data_tuple(d)
        kp, kd, ki = self.gains
        h = mdl.timestep
        k_last = n - 1 if final else -1
        warn_idx = int(mujoco.mjtWarning.mjWARN_BADQACC)
        warn0 = d.warning[warn_idx].number
        t0 = time.perf_counter()
        if compiled:
            bad = run_periods(m._address, d._address, self._MD, D, W, state.x, self.w, ref, kp, kd, ki, state.z,
                              mdl.damp_h, h, self.n_sub, self.dt, 0, n, k_last, rec["q"], rec["qd"], rec["e"],
                              rec["a"], rec["f"], rec["status"], rec["resid"], d.xfrc_applied, xf,
                              d.qfrc_applied, qf)
        else:
            bad = self._run_python(m, d, D, W, state.x, ref, state.z, n, k_last, rec, xf, qf)
        wall = time.perf_counter() - t0
        if xf.shape[0]:
            d.xfrc_applied[:] = 0.0
        if qf.shape[0]:
            d.qfrc_applied[:] = 0.0
        warned = d.warning[warn_idx].number > warn0
        n_rows = n if bad < 0 else bad
        k0 = state.k
        chunk = LoopResult(
            t=(k0 + np.arange(n_rows)) * self.dt, q=rec["q"][:n_rows], qd=rec["qd"][:n_rows],
            q_ref=ref[:n_rows, 0].copy(), qd_ref=ref[:n_rows, 1].copy(), qdd_ref=ref[:n_rows, 2].copy(),
            excitation=rec["e"][:n_rows], activation=rec["a"][:n_rows], force=rec["f"][:n_rows],
            status=rec["status"][:n_rows], residual=rec["resid"][:n_rows], joint_names=mdl.controlled_names,
            muscle_names=mdl.muscle_names, wall=wall, meta=self.meta)
        state.k = k0 + (bad if bad >= 0 else n_step)
        if bad >= 0 or warned:
            state.diverged = True
        for obs in observers:
            if getattr(obs, "per_period", False):
                for i in range(len(chunk)):
                    obs(chunk.rows(i, i + 1), state)
            else:
                obs(chunk, state)
        if state.diverged:
            tb = (k0 + (bad if bad >= 0 else n_step)) * self.dt
            raise SimulationDiverged(
                f"state diverged by t={tb:.6g} s (MuJoCo's bad-qacc warnings: "
                f"{d.warning[warn_idx].number - warn0}): "
                f"q={np.degrees(d.qpos[mdl.controlled_qpos]).tolist()} deg, "
                f"qd={np.degrees(d.qvel[mdl.controlled]).tolist()} deg/s, act={d.act.tolist()}")
        return chunk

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

    def _run_python(self, m, d, D, W, x, ref, z, n, k_last, rec, xf, qf) -> int:
        """The Python-stepped path: :func:`law_period` per period, MuJoCo's bindings to step."""
        mdl = self.model
        kp, kd, ki = self.gains
        G, Fp, a_now, r, e = W[6], W[7], W[12], W[13], W[14]
        for k in range(n):
            rec["q"][k] = d.qpos[mdl.controlled_qpos]
            rec["qd"][k] = d.qvel[mdl.controlled]
            st = law_period(m._address, d._address, self._MD, D, W, x, self.w, ref[k, 0], ref[k, 1], ref[k, 2],
                            kp, kd, ki, z, mdl.damp_h, mdl.timestep, self.n_sub, self.dt)
            rec["status"][k] = st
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
