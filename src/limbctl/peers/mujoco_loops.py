"""The paper's task on MuJoCo's native-muscle elbow, as a MuJoCo user would write it: the bench's MuJoCo peers.

Three loops over the same MJCF elbow (:func:`limbctl.peers.mujoco_elbow.elbow_mjcf`), none
using limbctl's controller objects:

- :func:`lean_python`: the law written directly against MuJoCo's Python API, once per
  control period: ``mj_step1`` (positions, velocities, ``qM``, ``qfrc_bias``, actuator
  lengths and velocities), the muscles' force per unit activation from ``mju_muscleGain``
  and passive force from ``mju_muscleBias``, the feedback-linearizing PID and the
  pulling-muscle allocation in scalar Python, ``d.ctrl``, then ``mj_step2``.
- :func:`compiled`: the same law in one ``@njit`` loop that calls ``mj_step1``,
  ``mj_step2``, ``mju_muscleGain`` and ``mju_muscleBias`` by symbol (MuJoCo's C library,
  loaded by :mod:`limbctl.mjlib`): the fastest a controller can drive MuJoCo on this task.
- :func:`floor`: no controller at all, MuJoCo replaying the controls a run produced
  (``mj_step`` per period with ``d.ctrl`` set, ``mujoco.rollout`` over the whole
  table, or a compiled loop setting ``d.ctrl`` around ``mj_step2``/``mj_step1`` by
  symbol; :func:`floor` times all three). It retraces the run: MuJoCo's ``mj_step`` is
  ``mj_step1`` then ``mj_step2`` for the Euler integrator.

The law (paper eq. 3-5, :mod:`limbctl.control.controller`; Cruz Ruiz et al. 2014):
``v = qdd_r + K_d (qd_r - qd) + K_p (q_r - q) + K_i z``,
``T = M v + bias - passive - sum_j r_j f_p,j``, and only the muscle whose moment arm has
the sign of ``T - sum_j g_j a_j E_deact,j`` is excited, through the inverse of
``a' = e (1 - E) + a E``, ``E = exp(-dt / tau)``, with MuJoCo's activation-dependent
``tau = tau_act (0.5 + 1.5 a)`` rising, ``tau_deact / (0.5 + 1.5 a)`` falling (MuJoCo docs,
"Muscles"; Millard et al. 2013). The integral ``z`` of the error does not grow in a period
whose excitation was clipped (conditional integration).

Conventions: MuJoCo's actuator moment is ``dl/dq`` and its muscle force negative, so the
moment arm is ``r = -moment`` and the force per unit activation ``-mju_muscleGain``.
One hinge DOF and two muscles (flexor, extensor), read from ``d.actuator_moment``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit, types

from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.mjlib import mj_step1, mj_step2

# mjtNum mju_muscleGain(mjtNum len, mjtNum vel, const mjtNum lengthrange[2], mjtNum acc0, const mjtNum prm[9])
# mjtNum mju_muscleBias(mjtNum len, const mjtNum lengthrange[2], mjtNum acc0, const mjtNum prm[9])
# (mujoco.h, MuJoCo 4.0); pointers are passed as addresses, as limbctl.mjlib passes mjModel*/mjData*.
mju_muscleGain = types.ExternalFunction(
    "mju_muscleGain", types.float64(types.float64, types.float64, types.uint64, types.float64, types.uint64))
mju_muscleBias = types.ExternalFunction(
    "mju_muscleBias", types.float64(types.float64, types.uint64, types.float64, types.uint64))


@dataclass(frozen=True)
class Task:
    """The tracking task of one run.

    Attributes
    ----------
    q0, q1 : float
        Start and target angles [rad].
    wn : float
        Bandwidth of the smooth-step reference and of the critically damped PID [rad/s]
        (``K_p = 3 wn^2, K_d = 3 wn, K_i = wn^3``: all poles at ``-wn``).
    dt : float
        Control period [s]; it is also the model's timestep (one physics step per period).
    n_steps : int
        Control periods.
    """

    q0: float
    q1: float
    wn: float
    dt: float
    n_steps: int

    def reference(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_r, qd_r, qdd_r)`` at ``k dt``, ``k = 0..n_steps``: the step shaped by ``wn^3/(s + wn)^3``
        (:class:`limbctl.reference.targets.SmoothStep`), vectorized."""
        x = self.wn * self.dt * np.arange(self.n_steps + 1)
        ex = np.exp(-x)
        D = self.q1 - self.q0
        return (self.q0 + D * (1.0 - ex * (1.0 + x + 0.5 * x * x)), D * self.wn * 0.5 * x * x * ex,
                D * self.wn**2 * ex * (x - 0.5 * x * x))


@dataclass
class Run:
    """What one loop did: the final angle, the controls it applied and the wall time of its loop.

    Attributes
    ----------
    angle : numpy.ndarray
        Angle q at every period [rad], ``(n_steps + 1,)``.
    ctrl : numpy.ndarray
        Excitations applied over each period [-], ``(n_steps, 2)`` (empty for a replay).
    wall_s : float
        Wall time of the stepped loop [s] (building the model and data excluded).
    """

    angle: np.ndarray
    ctrl: np.ndarray
    wall_s: float

    @property
    def final_deg(self) -> float:
        return math.degrees(float(self.angle[-1]))


def _check_model(m: mujoco.MjModel, dt: float) -> None:
    if m.nv != 1 or m.nu != 2 or np.any(m.actuator_dyntype != mujoco.mjtDyn.mjDYN_MUSCLE):
        raise LimbctlError("the MuJoCo peer loops need one hinge DOF and two <muscle> actuators (flexor, extensor)")
    if abs(m.opt.timestep - dt) > 1e-12 * dt:
        raise LimbctlError(f"dt ({dt:g} s) must be the model timestep ({m.opt.timestep:g} s) in the peer loops")


def start(m: mujoco.MjModel, task: Task, a0) -> mujoco.MjData:
    """Fresh data at rest at ``task.q0`` with activations ``a0``, after ``mj_step1``."""
    d = mujoco.MjData(m)
    d.qpos[0] = task.q0
    d.act[:] = np.asarray(a0, float)
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    return d


def lean_python(m: mujoco.MjModel, task: Task, a0) -> Run:
    """The law in scalar Python over MuJoCo's API, once per period (module docstring)."""
    _check_model(m, task.dt)
    d = start(m, task, a0)
    n, dt = task.n_steps, task.dt
    wn = task.wn
    kp, kd, ki = 3.0 * wn**2, 3.0 * wn, wn**3
    lr1, lr2 = m.actuator_lengthrange[0].copy(), m.actuator_lengthrange[1].copy()
    acc1, acc2 = float(m.actuator_acc0[0]), float(m.actuator_acc0[1])
    gp1, gp2 = m.actuator_gainprm[0, :9].copy(), m.actuator_gainprm[1, :9].copy()
    bp1, bp2 = m.actuator_biasprm[0, :9].copy(), m.actuator_biasprm[1, :9].copy()
    ta1, td1 = float(m.actuator_dynprm[0, 0]), float(m.actuator_dynprm[0, 1])
    ta2, td2 = float(m.actuator_dynprm[1, 0]), float(m.actuator_dynprm[1, 1])
    qpos, qvel, act, ctrl = d.qpos, d.qvel, d.act, d.ctrl
    alen, avel, amom = d.actuator_length, d.actuator_velocity, d.actuator_moment
    qM, bias, passive = d.M, d.qfrc_bias, d.qfrc_passive
    gain, mbias, exp = mujoco.mju_muscleGain, mujoco.mju_muscleBias, math.exp
    step1, step2 = mujoco.mj_step1, mujoco.mj_step2
    q_out = np.empty(n + 1)
    ctrl_out = np.empty((n, 2))

    t0 = time.perf_counter()
    q_r, qd_r, qdd_r = task.reference()
    q_r, qd_r, qdd_r = q_r.tolist(), qd_r.tolist(), qdd_r.tolist()
    z = 0.0
    for k in range(n):
        q, qd = qpos[0], qvel[0]
        q_out[k] = q
        err = q_r[k] - q
        v = qdd_r[k] + kd * (qd_r[k] - qd) + kp * err + ki * z
        r1, r2 = -amom[0], -amom[1]
        L1, L2, V1, V2 = alen[0], alen[1], avel[0], avel[1]
        g1 = -r1 * gain(L1, V1, lr1, acc1, gp1)  # torque per unit activation [N m]
        g2 = -r2 * gain(L2, V2, lr2, acc2, gp2)
        T = qM[0] * v + bias[0] - passive[0] + r1 * mbias(L1, lr1, acc1, bp1) + r2 * mbias(L2, lr2, acc2, bp2)
        a1, a2 = min(max(act[0], 0.0), 1.0), min(max(act[1], 0.0), 1.0)
        s1, s2 = 0.5 + 1.5 * a1, 0.5 + 1.5 * a2
        t1, t2 = a1 * exp(-dt * s1 / td1), a2 * exp(-dt * s2 / td2)  # activations after dt relaxed
        dT = T - g1 * t1 - g2 * t2
        e1 = e2 = 0.0
        if dT > 0.0:  # the flexor pulls
            t1 += dT / g1
            E = exp(-dt / (ta1 * s1)) if t1 > a1 else exp(-dt * s1 / td1)
            e1 = a1 + (t1 - a1) / (1.0 - E)
        elif dT < 0.0:  # the extensor pulls
            t2 += dT / g2
            E = exp(-dt / (ta2 * s2)) if t2 > a2 else exp(-dt * s2 / td2)
            e2 = a2 + (t2 - a2) / (1.0 - E)
        if 0.0 <= e1 <= 1.0 and 0.0 <= e2 <= 1.0:
            z += err * dt  # conditional integration: no wind-up while saturated
        else:
            e1, e2 = min(max(e1, 0.0), 1.0), min(max(e2, 0.0), 1.0)
        ctrl[0] = e1
        ctrl[1] = e2
        ctrl_out[k, 0], ctrl_out[k, 1] = e1, e2
        step2(m, d)
        step1(m, d)
    q_out[n] = qpos[0]
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(q_out)):
        raise SimulationDiverged(f"the MuJoCo lean loop diverged: q = {q_out[-1]!r} rad at t = {d.time:g} s")
    return Run(q_out, ctrl_out, wall)


@njit(cache=True, fastmath=False)
def _compiled_loop(ma, da, qpos, qvel, act, ctrl, alen, avel, amom, qM, bias, passive, lr, acc0, gp, bp, dyn,
                   q0, q1, wn, dt, n, q_out, ctrl_out):
    """:func:`lean_python`'s loop, statement for statement, compiled; the arrays are views of the
    MjModel/MjData buffers (``lr, gp, bp`` C-contiguous rows of 2, 10 and 10 doubles)."""
    kp, kd, ki = 3.0 * wn * wn, 3.0 * wn, wn * wn * wn
    D = q1 - q0
    lr_a, gp_a, bp_a = lr.ctypes.data, gp.ctypes.data, bp.ctypes.data
    ng, nb = gp.shape[1] * 8, bp.shape[1] * 8
    z = 0.0
    for k in range(n):
        x = wn * dt * k
        ex = math.exp(-x)
        qr = q0 + D * (1.0 - ex * (1.0 + x + 0.5 * x * x))
        qdr = D * wn * 0.5 * x * x * ex
        qddr = D * wn * wn * ex * (x - 0.5 * x * x)
        q, qd = qpos[0], qvel[0]
        q_out[k] = q
        err = qr - q
        v = qddr + kd * (qdr - qd) + kp * err + ki * z
        r1, r2 = -amom[0], -amom[1]
        g1 = -r1 * mju_muscleGain(alen[0], avel[0], lr_a, acc0[0], gp_a)
        g2 = -r2 * mju_muscleGain(alen[1], avel[1], lr_a + 16, acc0[1], gp_a + ng)
        T = qM[0] * v + bias[0] - passive[0] + r1 * mju_muscleBias(alen[0], lr_a, acc0[0], bp_a) \
            + r2 * mju_muscleBias(alen[1], lr_a + 16, acc0[1], bp_a + nb)
        a1, a2 = min(max(act[0], 0.0), 1.0), min(max(act[1], 0.0), 1.0)
        s1, s2 = 0.5 + 1.5 * a1, 0.5 + 1.5 * a2
        t1, t2 = a1 * math.exp(-dt * s1 / dyn[0, 1]), a2 * math.exp(-dt * s2 / dyn[1, 1])
        dT = T - g1 * t1 - g2 * t2
        e1 = 0.0
        e2 = 0.0
        if dT > 0.0:
            t1 += dT / g1
            E = math.exp(-dt / (dyn[0, 0] * s1)) if t1 > a1 else math.exp(-dt * s1 / dyn[0, 1])
            e1 = a1 + (t1 - a1) / (1.0 - E)
        elif dT < 0.0:
            t2 += dT / g2
            E = math.exp(-dt / (dyn[1, 0] * s2)) if t2 > a2 else math.exp(-dt * s2 / dyn[1, 1])
            e2 = a2 + (t2 - a2) / (1.0 - E)
        if 0.0 <= e1 <= 1.0 and 0.0 <= e2 <= 1.0:
            z += err * dt
        else:
            e1, e2 = min(max(e1, 0.0), 1.0), min(max(e2, 0.0), 1.0)
        ctrl[0] = e1
        ctrl[1] = e2
        ctrl_out[k, 0] = e1
        ctrl_out[k, 1] = e2
        mj_step2(ma, da)
        mj_step1(ma, da)
    q_out[n] = qpos[0]


def compiled(m: mujoco.MjModel, task: Task, a0) -> Run:
    """:func:`lean_python`'s law in one compiled loop calling MuJoCo's C functions by symbol."""
    _check_model(m, task.dt)
    d = start(m, task, a0)
    q_out = np.empty(task.n_steps + 1)
    ctrl_out = np.empty((task.n_steps, 2))
    lr, gp, bp = m.actuator_lengthrange, m.actuator_gainprm, m.actuator_biasprm
    if not (lr.flags.c_contiguous and gp.flags.c_contiguous and bp.flags.c_contiguous):
        raise LimbctlError("MuJoCo's actuator parameter arrays are not C-contiguous")
    t0 = time.perf_counter()
    _compiled_loop(m._address, d._address, d.qpos, d.qvel, d.act, d.ctrl, d.actuator_length, d.actuator_velocity,
                   d.actuator_moment, d.M, d.qfrc_bias, d.qfrc_passive, lr, m.actuator_acc0, gp, bp,
                   m.actuator_dynprm, task.q0, task.q1, task.wn, task.dt, task.n_steps, q_out, ctrl_out)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(q_out)):
        raise SimulationDiverged(f"the compiled MuJoCo loop diverged: q = {q_out[-1]!r} rad at t = {d.time:g} s")
    return Run(q_out, ctrl_out, wall)


class FloorMethod:
    """Names of the replays :func:`floor` times."""

    MJ_STEP = "mj_step per period, d.ctrl set"
    ROLLOUT = "mujoco.rollout over the whole control table"
    COMPILED = "compiled replay: Numba, d.ctrl set, mj_step2/mj_step1 by symbol"


@njit(cache=True, fastmath=False)
def _replay_loop(ma, da, qpos, ctrl, table, q_out):
    """The controls of ``table`` ``(n, nu)`` replayed from a state after ``mj_step1``: the compiled loop's
    stepping without its controller."""
    q_out[0] = qpos[0]
    for k in range(table.shape[0]):
        for j in range(table.shape[1]):
            ctrl[j] = table[k, j]
        mj_step2(ma, da)
        mj_step1(ma, da)
        q_out[k + 1] = qpos[0]


def floor(m: mujoco.MjModel, task: Task, a0, ctrl: np.ndarray) -> dict[str, Run]:
    """MuJoCo alone replaying ``ctrl`` ``(n_steps, 2)`` from the run's start, every way, keyed by :class:`FloorMethod`.

    ``mj_step(m, d, nstep)`` takes ``nstep = dt / timestep = 1`` per period here. ``rollout``
    steps the whole table in C from the state ``mj_getState`` gives (``mjSTATE_FULLPHYSICS``).
    """
    from mujoco import rollout

    _check_model(m, task.dt)
    ctrl = np.ascontiguousarray(ctrl, dtype=float)
    nstep = int(round(task.dt / m.opt.timestep))
    out = {}
    d = start(m, task, a0)
    q = np.empty(task.n_steps + 1)
    t0 = time.perf_counter()
    q[0] = d.qpos[0]
    for k in range(task.n_steps):
        d.ctrl[:] = ctrl[k]
        mujoco.mj_step(m, d, nstep=nstep)
        q[k + 1] = d.qpos[0]
    out[FloorMethod.MJ_STEP] = Run(q, np.empty((0, 2)), time.perf_counter() - t0)

    d = start(m, task, a0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, state0, spec)
    states = np.empty((1, task.n_steps, state0.size))
    t0 = time.perf_counter()
    rollout.rollout(m, d, state0, ctrl[None], state=states)
    wall = time.perf_counter() - t0
    q = np.concatenate([[task.q0], states[0, :, 1]])  # mjSTATE_FULLPHYSICS: time, then qpos
    out[FloorMethod.ROLLOUT] = Run(q, np.empty((0, 2)), wall)

    d = start(m, task, a0)
    q = np.empty(task.n_steps + 1)
    t0 = time.perf_counter()
    _replay_loop(m._address, d._address, d.qpos, d.ctrl, ctrl, q)
    out[FloorMethod.COMPILED] = Run(q, np.empty((0, 2)), time.perf_counter() - t0)
    return out
