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
                rec_q, rec_qd, rec_e, rec_a, rec_f, rec_status, rec_resid):
    """Periods ``k0 .. k1-1`` of the law and the model, compiled: :func:`law_period`, then ``n_sub``
    times ``mj_step2``/``mj_step1`` (by symbol; ``mj_step1`` is current on entry and exit).

    ``ref`` ``(N+1, 3, n_c)``: ``q*, qd*, qdd*`` per period. Row ``k`` of each record is the state at
    ``t_k = k dt`` and what the law chose there (``rec_f``: the muscle forces ``F_p + G a`` at ``t_k``);
    the instant ``k_last`` is recorded but not stepped. Returns -1, or the period after which the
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
    """A run of :class:`MuscleLoop`: ``N + 1`` instants ``t_k = k dt``.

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

    def arrays(self) -> dict:
        """The record as named arrays (what ``joints.npz`` holds)."""
        return {"t": self.t, "q": self.q, "qd": self.qd, "q_ref": self.q_ref, "qd_ref": self.qd_ref,
                "qdd_ref": self.qdd_ref, "excitation": self.excitation, "activation": self.activation,
                "force": self.force, "status": self.status, "residual": self.residual,
                "joint_names": np.array(self.joint_names), "muscle_names": np.array(self.muscle_names)}


class MuscleLoop:
    """The law driving one :class:`MuJoCoModel`: the single owner of ``dt`` and the substeps.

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

    def reference_table(self, reference, n_periods: int) -> np.ndarray:
        """``(N+1, 3, n_c)``: ``reference(t)`` (a callable returning ``(q, qd, qdd)`` for an array of
        times, as :mod:`limbctl.targets`' references do) at ``t_k = k dt``; checked against the joint ranges."""
        t = np.arange(n_periods + 1) * self.dt
        q, qd, qdd = (np.asarray(a, float).reshape(t.size, -1) for a in reference(t))
        if q.shape[1] != self.model.n_c:
            raise LimbctlError(f"reference must give the {self.model.n_c} controlled DOFs "
                               f"({', '.join(self.model.controlled_names)}), got {q.shape[1]}")
        lo, hi = self.model.controlled_range.T
        bad = np.nonzero(np.any((q < lo - 1e-12) | (q > hi + 1e-12), axis=0))[0]
        if bad.size:
            c = bad[0]
            raise LimbctlError(f"reference for joint {self.model.controlled_names[c]} must stay within "
                               f"[{math.degrees(lo[c]):g}, {math.degrees(hi[c]):g}] deg, reaches "
                               f"{math.degrees(q[:, c].min()):g}..{math.degrees(q[:, c].max()):g}")
        return np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))

    def holding_activation(self, d: mujoco.MjData) -> tuple[np.ndarray, int]:
        """Activations ``(nu,)`` that hold the state ``d`` still (``v = 0``: static optimization at rest,
        within ``[e_lo, e_hi]``, the activations a held excitation can keep), and the allocation status."""
        mdl = self.model
        T = evaluate(mdl, d, np.zeros(mdl.n_c))
        A = np.ascontiguousarray(T.R * T.G)
        b = T.tau - T.R @ T.Fp
        x = np.ascontiguousarray(np.clip(d.act[mdl.act_adr], mdl.e_lo, mdl.e_hi))
        r = np.zeros(mdl.n_c)
        self._work.arrays[15][:] = 0.0
        status = static_optimization(A, b, np.array(mdl.e_lo), np.array(mdl.e_hi), self.w, x, r,
                                     self._work.arrays[15])
        return x, int(status)

    def run(self, reference, duration: float, q0=None, d: mujoco.MjData | None = None, compiled: bool = True,
            x0=None, hold_start: bool = True) -> LoopResult:
        """Drive the model along ``reference`` for ``duration`` [s] from rest at ``q0`` [rad] (default: the
        reference's start), or from the state ``d`` (``mj_step1`` current) if given, which then advances.
        ``hold_start``: a fresh state starts with the activations that hold it
        (:meth:`holding_activation`), not relaxed.

        Raises :class:`SimulationDiverged` with the time and state if the state stops being finite.
        """
        import time

        check_positive("duration", duration, "s")
        N = int(round(duration / self.dt))
        if N < 1 or abs(N * self.dt - duration) > 1e-9 * duration:
            raise LimbctlError(f"duration must be a whole number (>= 1) of control periods dt = {self.dt:g} s, "
                               f"got {duration!r}")
        ref = self.reference_table(reference, N)
        mdl = self.model
        if d is None:
            d = mdl.make_data(ref[0, 0] if q0 is None else q0)
            if hold_start:
                d.act[mdl.act_adr] = self.holding_activation(d)[0]
        m = mdl.mjmodel
        n_c, nu = mdl.n_c, mdl.nu
        rec = {"q": np.empty((N + 1, n_c)), "qd": np.empty((N + 1, n_c)), "e": np.empty((N + 1, nu)),
               "a": np.empty((N + 1, nu)), "f": np.empty((N + 1, nu)), "status": np.zeros(N + 1, np.int8),
               "resid": np.empty((N + 1, n_c))}
        z = np.zeros(n_c)
        x = np.array(d.act[mdl.act_adr], dtype=float) if x0 is None else np.array(x0, dtype=float)
        W = self._work.arrays
        W[15][:] = 0.0  # a cold start of the allocation: each run is a function of its inputs alone
        D = data_tuple(d)
        kp, kd, ki = self.gains
        h = mdl.timestep
        warn0 = d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number
        t0 = time.perf_counter()
        if compiled:
            bad = run_periods(m._address, d._address, self._MD, D, W, x, self.w, ref, kp, kd, ki, z, mdl.damp_h, h,
                              self.n_sub, self.dt, 0, N + 1, N, rec["q"], rec["qd"], rec["e"], rec["a"], rec["f"],
                              rec["status"], rec["resid"])
        else:
            bad = self._run_python(m, d, D, W, x, ref, z, N, rec)
        wall = time.perf_counter() - t0
        warned = d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number > warn0
        if bad >= 0 or warned:
            tb = (bad if bad >= 0 else N) * self.dt
            raise SimulationDiverged(
                f"state diverged by t={tb:.6g} s (MuJoCo's bad-qacc warnings: "
                f"{d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)].number - warn0}): "
                f"q={np.degrees(d.qpos[mdl.controlled_qpos]).tolist()} deg, "
                f"qd={np.degrees(d.qvel[mdl.controlled]).tolist()} deg/s, act={d.act.tolist()}")
        return LoopResult(
            t=np.arange(N + 1) * self.dt, q=rec["q"], qd=rec["qd"], q_ref=ref[:, 0].copy(), qd_ref=ref[:, 1].copy(),
            qdd_ref=ref[:, 2].copy(), excitation=rec["e"], activation=rec["a"], force=rec["f"],
            status=rec["status"], residual=rec["resid"], joint_names=mdl.controlled_names,
            muscle_names=mdl.muscle_names, wall=wall,
            meta={"dt": self.dt, "n_sub": self.n_sub, "omega_n": self.params.omega_n,
                  "weights": self.params.weights.value})

    def _run_python(self, m, d, D, W, x, ref, z, N, rec) -> int:
        """The Python-stepped path: :func:`law_period` per period, MuJoCo's bindings to step."""
        mdl = self.model
        kp, kd, ki = self.gains
        G, Fp, a_now, r, e = W[6], W[7], W[12], W[13], W[14]
        for k in range(N + 1):
            rec["q"][k] = d.qpos[mdl.controlled_qpos]
            rec["qd"][k] = d.qvel[mdl.controlled]
            st = law_period(m._address, d._address, self._MD, D, W, x, self.w, ref[k, 0], ref[k, 1], ref[k, 2],
                            kp, kd, ki, z, mdl.damp_h, mdl.timestep, self.n_sub, self.dt)
            rec["status"][k] = st
            rec["e"][k] = e
            rec["a"][k] = a_now
            rec["f"][k] = Fp + G * a_now
            rec["resid"][k] = r
            if k == N:
                break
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
