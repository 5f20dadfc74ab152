"""The paper's task on the OpenSim elbow as an OpenSim user would write it: the bench's OpenSim peers.

Both loops use the model of :class:`limbctl.peers.opensim_elbow.OpenSimElbowPlant` (two
``Thelen2003Muscle`` on pulleys, a ``PrescribedController``), started at rest from the same
state, and none runs limbctl's controller objects:

- :func:`lean_python`: the law written directly against OpenSim's API. Per control
  period: the coordinate's value and speed, each muscle's activation and its
  active-force-length, force-velocity and passive-force multipliers at the state the
  integrator reached, the feedback-linearizing PID and the pulling-muscle allocation in
  scalar Python, the excitations into the controller's ``Constant`` functions, then
  ``Manager.initialize`` and ``Manager.integrate`` to the end of the period. The
  integrator restarts each period, as :meth:`OpenSimElbowPlant.step` explains (a
  continuing one starts the period from derivatives cached with the old controls). What
  is constant for this model is read once, before the loop, as a user who knows the
  model would: the pulleys' moment arms (``computeMomentArm``), the joint inertia (the
  mass matrix of a pin joint) and the pennation (0: ``cos = 1``); the gravity torque is
  the forearm's ``m l_c (g_y cos q - g_x sin q)``. The integrator is the fastest of
  OpenSim's error-controlled ones on this task (:data:`FASTEST`), at the OpenSim plant's
  accuracy (:data:`ACCURACY`).
- :func:`floor`: no controller at all: ``Manager.integrate`` over the whole run once, the
  ``PrescribedController`` driving each muscle with a ``PiecewiseLinearFunction`` of the
  excitations the lean run held (knots at both ends of every period, the second
  :data:`KNOT_GAP` before the next period's: a held excitation, up to a ramp that short),
  the same integrator and accuracy. Open loop, it parts from the lean run (which restarts the
  integrator at every period) by the integrator's error, nothing correcting it. At accuracy 1e-5
  that error is chaotic in the last bits of the input (an ulp of ``wn``, excitations perturbed by
  1e-15, another CPU's code paths): its peak mid-move falls anywhere in 0.03-0.41 deg, the final
  angle in 0.004-0.052 deg (measured over 31 such runs). Integrated tightly (Runge-Kutta-Merson at
  1e-7) the same replay is the trajectory of the held excitations, and the lean run keeps within
  0.019-0.023 deg of it: the lean run is the accurate one (``tests/test_peer_opensim.py``).

The law and its activation inversion are :mod:`limbctl.peers.mujoco_loops`' (paper eq. 3-5),
with Thelen 2003's activation-dependent time constants, ``tau_act (0.5 + 1.5 a)`` rising and
``tau_deact / (0.5 + 1.5 a)`` falling (OpenSim's ``Thelen2003Muscle``).
"""

from __future__ import annotations

import enum
import math
import time

import numpy as np

from limbctl.control.controller import holding_activation
from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.plants.limb import ElbowParams
from limbctl.peers.mujoco_loops import Run, Task
from limbctl.peers.opensim_elbow import OpenSimElbowPlant, _floor_corrected_hold

KNOT_GAP = 1e-6
"""Width of the ramp between two periods' excitations in :func:`floor`'s controls [s]."""

ACCURACY = 1e-5
"""Relative accuracy of OpenSim's error-controlled integrator [-]: the OpenSim plant's
(:class:`~limbctl.peers.opensim_elbow.OpenSimElbowPlant`), so every OpenSim row integrates alike."""


class OpenSimIntegrator(enum.Enum):
    """OpenSim's error-controlled integrators (``Manager.IntegratorMethod_*``) the loops can use."""

    RUNGE_KUTTA_MERSON = "RungeKuttaMerson"
    """OpenSim's default, and the OpenSim plant's."""
    SEMI_EXPLICIT_EULER2 = "SemiExplicitEuler2"
    """The fastest of OpenSim's integrators on this task at :data:`ACCURACY` (measured on the
    2-core bench VM, lean loop: 0.28 s against Runge-Kutta-Merson's 0.5-0.6 s, RK3's 0.39 s,
    RK2's 0.42 s, Runge-Kutta-Feldberg's 0.63 s; final angles within 3e-5 deg of each other)."""


FASTEST = OpenSimIntegrator.SEMI_EXPLICIT_EULER2
"""The integrator of the lean loop and the floor by default: the fastest a user could pick."""


def resting_plant(params: ElbowParams, task: Task, accuracy: float = ACCURACY) -> OpenSimElbowPlant:
    """The OpenSim elbow at rest at ``task.q0``, held by the pulling muscle with the other at its 0.01 floor
    (as :func:`limbctl.peers.opensim_elbow.run_task` starts)."""
    plant = OpenSimElbowPlant(params, task.q0, accuracy=accuracy)
    plant.set_activation(holding_activation(plant))
    plant.set_activation(_floor_corrected_hold(plant))
    return plant


def _manager(osim, model, accuracy: float, method: OpenSimIntegrator):
    mgr = osim.Manager(model)
    mgr.setIntegratorMethod(getattr(osim.Manager, "IntegratorMethod_" + method.value))
    mgr.setIntegratorAccuracy(accuracy)
    mgr.setWriteToStorage(False)
    mgr.setPerformAnalyses(False)
    mgr.setRecordStatesTrajectory(False)
    return mgr


def lean_python(params: ElbowParams, task: Task, accuracy: float = ACCURACY,
                method: OpenSimIntegrator = FASTEST) -> tuple[Run, np.ndarray]:
    """The law in scalar Python over OpenSim's API (module docstring).

    Returns the run and the initial state's ``Y`` vector (for :func:`floor` to start from).
    """
    plant = resting_plant(params, task, accuracy)
    osim = plant._osim
    model, coord = plant.model, plant.coordinate
    mf, me = plant.muscles
    f1, f2 = plant._f_muscle
    s0 = osim.State(plant._s)
    model.realizeDynamics(s0)
    r1, r2 = mf.computeMomentArm(s0, coord), me.computeMomentArm(s0, coord)
    if not (r1 > 0.0 > r2):
        raise LimbctlError(f"the OpenSim elbow's moment arms must be flexor > 0 > extensor, got {r1:g}, {r2:g} m")
    F1, F2 = mf.getMaxIsometricForce(), me.getMaxIsometricForce()
    ta1, td1 = mf.getActivationTimeConstant(), mf.getDeactivationTimeConstant()
    ta2, td2 = me.getActivationTimeConstant(), me.getDeactivationTimeConstant()
    inertia = plant.joint_inertia
    gx, gy = float(params.gravity[0]), float(params.gravity[1])
    mlc = params.forearm_mass * params.com_distance
    n, dt, wn = task.n_steps, task.dt, task.wn
    kp, kd, ki = 3.0 * wn**2, 3.0 * wn, wn**3
    mgr = _manager(osim, model, accuracy, method)
    exp, cos, sin = math.exp, math.cos, math.sin
    q_out = np.empty(n + 1)
    ctrl_out = np.empty((n, 2))

    t0 = time.perf_counter()
    q_r, qd_r, qdd_r = (x.tolist() for x in task.reference())
    s = osim.State(s0)
    z = 0.0
    for k in range(n):
        model.realizeVelocity(s)  # the multipliers' stage (a no-op if the integrator left it realized)
        q, qd = coord.getValue(s), coord.getSpeedValue(s)
        q_out[k] = q
        err = q_r[k] - q
        v = qdd_r[k] + kd * (qd_r[k] - qd) + kp * err + ki * z
        g1 = r1 * F1 * mf.getActiveForceLengthMultiplier(s) * mf.getForceVelocityMultiplier(s)
        g2 = r2 * F2 * me.getActiveForceLengthMultiplier(s) * me.getForceVelocityMultiplier(s)
        T = inertia * v - mlc * (gy * cos(q) - gx * sin(q)) \
            - r1 * F1 * mf.getPassiveForceMultiplier(s) - r2 * F2 * me.getPassiveForceMultiplier(s)
        a1, a2 = mf.getActivation(s), me.getActivation(s)
        s1, s2 = 0.5 + 1.5 * a1, 0.5 + 1.5 * a2
        t1, t2 = a1 * exp(-dt * s1 / td1), a2 * exp(-dt * s2 / td2)
        dT = T - g1 * t1 - g2 * t2
        e1 = e2 = 0.0
        if dT > 0.0:
            t1 += dT / g1
            E = exp(-dt / (ta1 * s1)) if t1 > a1 else exp(-dt * s1 / td1)
            e1 = a1 + (t1 - a1) / (1.0 - E)
        elif dT < 0.0:
            t2 += dT / g2
            E = exp(-dt / (ta2 * s2)) if t2 > a2 else exp(-dt * s2 / td2)
            e2 = a2 + (t2 - a2) / (1.0 - E)
        if 0.0 <= e1 <= 1.0 and 0.0 <= e2 <= 1.0:
            z += err * dt
        else:
            e1, e2 = min(max(e1, 0.0), 1.0), min(max(e2, 0.0), 1.0)
        f1.setValue(e1)
        f2.setValue(e2)
        ctrl_out[k, 0], ctrl_out[k, 1] = e1, e2
        mgr.initialize(s)
        try:
            s = mgr.integrate((k + 1) * dt)
        except RuntimeError as exc:
            raise SimulationDiverged(f"OpenSim failed to integrate from t={k * dt:.6g} s: {exc}") from exc
    q_out[n] = coord.getValue(s)
    wall = time.perf_counter() - t0
    if not np.all(np.isfinite(q_out)):
        raise SimulationDiverged(f"the OpenSim lean loop diverged: q = {q_out[-1]!r} rad at t = {n * dt:g} s")
    y0 = np.array([s0.getY().get(i) for i in range(s0.getNY())])
    return Run(q_out, ctrl_out, wall), y0


def floor(params: ElbowParams, task: Task, y0: np.ndarray, ctrl: np.ndarray, accuracy: float = ACCURACY,
          method: OpenSimIntegrator = FASTEST, record_every: int = 100) -> Run:
    """OpenSim alone: ``Manager.integrate`` over ``ctrl`` ``(n_steps, 2)`` replayed, from state ``y0``.

    The integrator runs on through the whole table, stopping every ``record_every`` periods to
    read the angle (``Run.angle`` holds ``q`` at ``k dt`` for ``k = 0, record_every, ..., n_steps``).
    """
    ctrl = np.asarray(ctrl, dtype=float)
    if ctrl.shape != (task.n_steps, 2):
        raise LimbctlError(f"ctrl must be ({task.n_steps}, 2) excitations, got shape {ctrl.shape}")
    if not (isinstance(record_every, int) and 1 <= record_every and task.n_steps % record_every == 0):
        raise LimbctlError(f"record_every must be a whole divisor of n_steps ({task.n_steps}), got {record_every!r}")
    plant = OpenSimElbowPlant(params, task.q0, accuracy=accuracy)
    osim = plant._osim
    model = plant.model
    t = np.arange(task.n_steps + 1) * task.dt
    for j, mus in enumerate(plant.muscles):
        f = osim.PiecewiseLinearFunction()
        for k in range(task.n_steps):
            f.addPoint(float(t[k]), float(ctrl[k, j]))
            f.addPoint(float(t[k + 1] - KNOT_GAP), float(ctrl[k, j]))
        plant._brain.prescribeControlForActuator(mus.getName(), f)
    s = model.initSystem()
    if s.getNY() != y0.size:
        raise LimbctlError(f"the replayed model has {s.getNY()} states, the run's start {y0.size}")
    y = osim.Vector(int(y0.size), 0.0)
    for i, v in enumerate(y0):
        y.set(i, float(v))
    s.setY(y)
    s.setTime(0.0)
    mgr = _manager(osim, model, accuracy, method)
    coord = plant.coordinate
    q = np.empty(task.n_steps // record_every + 1)
    t0 = time.perf_counter()
    mgr.initialize(s)
    q[0] = coord.getValue(s)
    try:
        for i in range(1, q.size):
            s = mgr.integrate(i * record_every * task.dt)
            q[i] = coord.getValue(s)
    except RuntimeError as exc:
        raise SimulationDiverged(f"OpenSim failed to replay the controls: {exc}") from exc
    wall = time.perf_counter() - t0
    return Run(q, np.empty((0, 2)), wall)
