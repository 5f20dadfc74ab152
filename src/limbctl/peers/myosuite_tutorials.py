"""The training-free ways MyoSuite teaches to drive its models, on limbctl's elbow task: the bench's peers.

MyoSuite's documentation (``docs/source/tutorials`` of github.com/MyoHub/myosuite) shows two
controllers that need no training, both a per-step Python loop over MuJoCo's bindings:

- :func:`inverse_dynamics_qp` -- tutorial 6, "Inverse Dynamics" (``6_Inverse_Dynamics.ipynb``):
  per timestep, the generalized force that reaches the next target pose in one step
  (``mj_inverse`` at ``qpos = target``, ``qvel = (target - qpos)/h``, ``qacc = 0``), then a
  bounded QP ``min 1/2 x^T P x + q^T x, lb <= x <= ub`` with ``P = 2 AM^T AM``,
  ``q = 2 AM^T k`` over ``x = h gain (ctrl - act) / ((ctrl - act) t1 + t2)``, the activation
  dynamics linearized (MuJoCo's smoothing sigmoid replaced by ``1.875 x - 0.4375`` after
  setting ``tausmooth = 5``), solved with ``qpsolvers.solve_qp(..., solver="osqp")`` warm-started
  from the current control; ``ctrl = clip(act + x t2 / (gain h - x t1), 0, 1)``.
- :func:`computed_muscle_control` -- tutorial 9, "Computed muscle control"
  (``9_Computed_muscle_control.ipynb``, after Thelen, Anderson & Delp 2003): desired
  accelerations ``qdd_d = qdd* + k_v (qd* - qd) + k_p (q* - q)`` (``k_p = 100``,
  ``k_v = 2 sqrt(k_p)``), static optimization ``min 1/2 sum a^2`` s.t. the model's ``qacc``
  with activations ``a`` equals ``qdd_d`` (each evaluation ``mj_resetData`` + state + ``mj_step``
  on a copy), ``0 <= a <= 1``, by SciPy's SLSQP (``maxiter = 100``), then the excitation
  ``u = clip(a* + k_u (a* - act), 0, 1)``, ``k_u = 1``.

Both are written here as the tutorials write them (the same calls, the same constants), with
only what the task changes: the model is MyoSuite's ``elbow_1dof6muscles`` and the target is
limbctl's reference (the step 97 -> 41 deg shaped by ``omega_n^3/(s + omega_n)^3``), sampled
at every timestep. The tutorials step MuJoCo once per control (``h = dt = 0.002 s``).
"""

from __future__ import annotations

import enum
import time
import warnings
from copy import deepcopy
from dataclasses import dataclass

import mujoco
import numpy as np

from limbctl.errors import LimbctlError


class Copy(enum.Enum):
    """How a loop copies the state it evaluates (the only change from the tutorials this module allows)."""

    DEEPCOPY = "deepcopy"
    """``copy.deepcopy(data)`` per step, as both tutorials write it: with MuJoCo's bindings it copies the
    ``MjModel`` too (41 MB for MyoSuite's elbow, whose meshes are in the model), ~40 ms a step here."""
    MJ_COPYDATA = "mj_copyData"
    """``mujoco.mj_copyData`` into one preallocated ``MjData``: the same state, bit for bit, without the model
    copy (a user tuning the tutorial would do this first)."""


@dataclass(frozen=True)
class TutorialRun:
    """A run of one tutorial loop: ``N + 1`` instants (row ``k`` is the state before step ``k``).

    Attributes
    ----------
    angle : ndarray ``(N+1, n)`` [rad]
        The joint angles q.
    ctrl : ndarray ``(N, nu)`` [-]
        The controls the loop chose, one row per timestep.
    wall_s : float
        Wall time of the loop [s] (model loading excluded).
    """

    angle: np.ndarray
    ctrl: np.ndarray
    wall_s: float


def _need(module: str):
    try:
        return __import__(module, fromlist=["_"])
    except ImportError:
        raise LimbctlError(f"the MyoSuite tutorial peers need {module}: pip install 'limbctl[bench]'") from None


def _ref_table(reference, n_steps: int, h: float) -> np.ndarray:
    t = np.arange(n_steps + 1) * h
    q, qd, qdd = (np.asarray(a, float).reshape(t.size, -1) for a in reference(t))
    return np.stack([q, qd, qdd], axis=1)


def inverse_dynamics_qp(model: mujoco.MjModel, data: mujoco.MjData, reference, n_steps: int,
                        copy: Copy = Copy.DEEPCOPY) -> TutorialRun:
    """MyoSuite tutorial 6's loop from the state ``data`` (advanced in place) for ``n_steps`` timesteps.

    ``model`` is changed as the tutorial changes it (``actuator_dynprm[:, 2] = 5``, its
    ``tausmooth``): pass a copy. ``reference(t)`` gives ``(q, qd, qdd)`` of the model's joints.
    """
    solve_qp = _need("qpsolvers").solve_qp
    _need("osqp")
    model.actuator_dynprm[:, 2] = 5  # tausmooth, as the tutorial sets it
    ref = _ref_table(reference, n_steps, model.opt.timestep)
    scratch = mujoco.MjData(model)

    def get_ctrl(model, data, target_qpos):
        """Tutorial 6's ``get_ctrl``: the control that reaches ``target_qpos`` in the next step."""
        if copy is Copy.DEEPCOPY:
            data_copy = deepcopy(data)
        else:
            mujoco.mj_copyData(scratch, model, data)
            data_copy = scratch
        # ---- qfrc computation
        data_copy.qpos = target_qpos.copy()
        data_copy.qvel = (target_qpos - data.qpos) / model.opt.timestep
        mujoco.mj_forward(model, data_copy)
        data_copy.qacc = 0
        mujoco.mj_inverse(model, data_copy)
        qfrc = data_copy.qfrc_inverse
        # ---- params computation
        gain = np.array([])
        bias = np.array([])
        for idx_actuator in range(model.nu):
            length = data_copy.actuator_length[idx_actuator]
            lengthrange = model.actuator_lengthrange[idx_actuator]
            velocity = data_copy.actuator_velocity[idx_actuator]
            acc0 = model.actuator_acc0[idx_actuator]
            prmb = model.actuator_biasprm[idx_actuator, :9]
            prmg = model.actuator_gainprm[idx_actuator, :9]
            bias = np.append(bias, mujoco.mju_muscleBias(length, lengthrange, acc0, prmb))
            gain = np.append(gain, min(-1, mujoco.mju_muscleGain(length, velocity, lengthrange, acc0, prmg)))
        tA = model.actuator_dynprm[:, 0] * (0.5 + 1.5 * data.act)
        tD = model.actuator_dynprm[:, 1] / (0.5 + 1.5 * data.act)
        tausmooth = model.actuator_dynprm[:, 2]
        AM = _dense_moment(model, data_copy).T  # the tutorial's (dense, pre-3.1) data_copy.actuator_moment.T
        ts = model.opt.timestep
        act = data.act
        ctrl0 = data.ctrl
        # ---- ctrl computation
        t1 = (tA - tD) * 1.875 / tausmooth
        t2 = (tA + tD) * 0.5
        P = 2 * AM.T @ AM
        k = AM @ (gain * act) + AM @ bias - qfrc
        q = 2 * k @ AM
        lb = gain * (1 - act) * ts / (t2 + t1 * (1 - act))
        ub = -gain * act * ts / (t2 - t1 * act)
        x0 = (gain * (ctrl0 - act) * ts) / ((ctrl0 - act) * t1 + t2)
        with warnings.catch_warnings():  # qpsolvers' advice to pass P sparse; the tutorial passes it dense
            warnings.simplefilter("ignore")
            x = solve_qp(P, q, lb=lb, ub=ub, initvals=x0, solver="osqp")
        ctrl = act + x * t2 / (gain * ts - x * t1)
        return np.clip(ctrl, 0, 1)

    qadr = _joint_qpos(model)
    qs = np.empty((n_steps + 1, qadr.size))
    ctrls = np.empty((n_steps, model.nu))
    t0 = time.perf_counter()
    for idx in range(n_steps):  # the tutorial's main loop; its target is the next step's pose
        qs[idx] = data.qpos[qadr]
        target_qpos = data.qpos.copy()
        target_qpos[qadr] = ref[idx + 1, 0]
        data.ctrl = get_ctrl(model, data, target_qpos)
        ctrls[idx] = data.ctrl
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    qs[n_steps] = data.qpos[qadr]
    return TutorialRun(qs, ctrls, wall)


def computed_muscle_control(model: mujoco.MjModel, data: mujoco.MjData, reference, n_steps: int,
                            max_iter: int = 100, copy: Copy = Copy.DEEPCOPY) -> TutorialRun:
    """MyoSuite tutorial 9's loop (CMC with SciPy's SLSQP) from ``data`` (advanced) for ``n_steps`` timesteps."""
    from scipy.optimize import minimize

    ref = _ref_table(reference, n_steps, model.opt.timestep)
    qadr, dadr = _joint_qpos(model), _joint_dof(model)
    model0 = deepcopy(model)  # "for static optimization"; ``model`` does the forward dynamics
    scratch = mujoco.MjData(model0)
    kp = 100
    kv = 2 * np.sqrt(kp)

    def get_des_acc(data, exp_pos, exp_vel, exp_acc):
        q = data.qpos[qadr]
        qvel = data.qvel[dadr]
        return exp_acc + kv * (exp_vel - qvel) + kp * (exp_pos - q)

    def StaticOpt(model, data, qacc_d, max_iter=100):  # noqa: N802 - the tutorial's name
        initial_state = np.concatenate([data.qpos, data.qvel])
        initial_act = data.act.copy()
        n_actuators = model.nu

        def loss_fn(act):
            return 0.5 * np.sum(act**2)

        def acceleration_constraint(act):
            mujoco.mj_resetData(model, data)
            data.qpos[:] = initial_state[:model.nq]
            data.qvel[:] = initial_state[model.nq:]
            data.act[:] = act
            mujoco.mj_step(model, data)
            return data.qacc[dadr] - qacc_d

        constraints = {"type": "eq", "fun": acceleration_constraint, "tol": 1e-6}
        bounds = [(0, 1.0) for _ in range(n_actuators)]
        result = minimize(loss_fn, x0=initial_act, method="SLSQP", bounds=bounds, constraints=constraints,
                          options={"maxiter": max_iter, "disp": False})
        return result.x, result

    def compute_u(opt_a, act):
        ku = 1
        u = opt_a + ku * (opt_a - act)
        return np.clip(u, 0, 1.0)

    qs = np.empty((n_steps + 1, qadr.size))
    ctrls = np.empty((n_steps, model.nu))
    t0 = time.perf_counter()
    for idx in range(n_steps):
        qs[idx] = data.qpos[qadr]
        qacc_d = get_des_acc(data, ref[idx, 0], ref[idx, 1], ref[idx, 2])
        if copy is Copy.DEEPCOPY:
            data0 = deepcopy(data)
        else:
            mujoco.mj_copyData(scratch, model0, data)
            data0 = scratch
        opt_a, _ = StaticOpt(model0, data0, qacc_d, max_iter=max_iter)
        u = compute_u(opt_a, data.act)
        data.ctrl = u
        ctrls[idx] = u
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - t0
    qs[n_steps] = data.qpos[qadr]
    return TutorialRun(qs, ctrls, wall)


def _dense_moment(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """``actuator_moment`` as the dense ``(nu, nv)`` array the tutorial reads (MuJoCo >= 3.1 stores it
    sparse: ``moment_rownnz``, ``moment_rowadr``, ``moment_colind``)."""
    dense = np.zeros((model.nu, model.nv))
    mujoco.mju_sparse2dense(dense, data.actuator_moment, data.moment_rownnz, data.moment_rowadr,
                            data.moment_colind)
    return dense


def _joint_qpos(model: mujoco.MjModel) -> np.ndarray:
    """``qpos`` addresses of the model's hinge and slide joints (the tutorials' ``qpos[:n]``)."""
    j = np.nonzero(model.jnt_type >= int(mujoco.mjtJoint.mjJNT_SLIDE))[0]
    return model.jnt_qposadr[j].astype(int)


def _joint_dof(model: mujoco.MjModel) -> np.ndarray:
    j = np.nonzero(model.jnt_type >= int(mujoco.mjtJoint.mjJNT_SLIDE))[0]
    return model.jnt_dofadr[j].astype(int)
