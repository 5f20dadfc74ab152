"""A MuJoCo model's own muscle actuators as a limbctl plant.

Where :mod:`limbctl.plants.skeleton` uses MuJoCo only for the rigid bodies and
limbctl's Hill muscles for the forces, this plant uses MuJoCo's native
``<muscle>`` actuators (their curves, activation dynamics and, for tendons
with wrapping, pose-dependent moment arms), read through MuJoCo's own
functions (``mju_muscleGain``, ``mju_muscleBias``). It is the way toward
controlling models users already have (e.g. MyoSuite's), and the MuJoCo peer
of ``limbctl bench``.

Conventions are converted to limbctl's (:mod:`limbctl.plants.plant`): MuJoCo's
actuator moment is ``dl/dq`` and its muscle force is negative (pulling), so
limbctl's moment arm is ``r = -moment`` and force ``F = -force``.

MuJoCo's muscle activation follows ``da/dt = (u - a)/tau`` with
``tau = tau_act (0.5 + 1.5 a)`` rising and ``tau_deact / (0.5 + 1.5 a)``
falling (MuJoCo docs, "Muscles"; Millard et al. 2013), integrated by the
model's integrator; :attr:`MuJoCoMusclePlant.tau_act` reports those
effective time constants at the current activation, so the controller's
inversion is exact to first order in ``dt / tau``.

Limits of this version: each muscle spans exactly one joint (checked);
``step`` uses the model's own timestep as substeps.
"""

from __future__ import annotations

import mujoco
import numpy as np

from limbctl.errors import LimbctlError
from limbctl.plants.plant import dense_moment_arms


class MuJoCoMusclePlant:
    """Implements :class:`limbctl.plants.plant.Plant` over a MuJoCo model with ``<muscle>`` actuators.

    Parameters
    ----------
    model : mujoco.MjModel
        Hinge joints only; every actuator a muscle spanning one joint. The
        plant's joints are the model's DOFs in order; muscles are the actuators in order.
    q0 : array_like
        Initial joint angles [rad], ``(nv,)``.
    """

    def __init__(self, model: mujoco.MjModel, q0):
        self.model = model
        self.data = mujoco.MjData(model)
        m = model
        if m.nu == 0 or np.any(m.actuator_dyntype != mujoco.mjtDyn.mjDYN_MUSCLE):
            raise LimbctlError("every actuator must be a MuJoCo <muscle>")
        if np.any(m.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
            raise LimbctlError("the model may have hinge joints only")
        self._gainprm = m.actuator_gainprm[:, :9].copy()
        self._biasprm = m.actuator_biasprm[:, :9].copy()
        self._dynprm = m.actuator_dynprm[:, :2].copy()
        self._range = m.jnt_range.copy()
        d = self.data
        d.qpos[:] = np.asarray(q0, float)
        mujoco.mj_forward(m, d)
        mujoco.mj_step1(m, d)
        self._muscle_dof = self._dofs()

    def _dofs(self) -> np.ndarray:
        mom = self._moment_dense()
        nz = np.abs(mom) > 1e-12
        if np.any(nz.sum(axis=0) != 1):
            raise LimbctlError("each muscle must span exactly one joint in this version")
        return np.argmax(nz, axis=0)

    def _moment_dense(self) -> np.ndarray:
        m, d = self.model, self.data
        M = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(M, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
        return M.T  # (nv, nu): d length / d q

    # --- Plant protocol ----------------------------------------------------
    @property
    def n_dof(self) -> int:
        return self.model.nv

    @property
    def n_muscles(self) -> int:
        return self.model.nu

    @property
    def muscle_dof(self) -> np.ndarray:
        return self._muscle_dof

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos.copy()

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel.copy()

    @property
    def activation(self) -> np.ndarray:
        return np.clip(self.data.act, 0.0, 1.0)

    @property
    def joint_range(self) -> np.ndarray:
        return self._range

    @property
    def tau_act(self) -> np.ndarray:
        return self._dynprm[:, 0] * (0.5 + 1.5 * self.activation)

    @property
    def tau_deact(self) -> np.ndarray:
        return self._dynprm[:, 1] / (0.5 + 1.5 * self.activation)

    def moment_arms(self) -> np.ndarray:
        return -self._moment_dense()[self._muscle_dof, np.arange(self.model.nu)]

    def moment_arm_matrix(self) -> np.ndarray:
        return dense_moment_arms(self.n_dof, self._muscle_dof, self.moment_arms())

    def muscle_gains(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        if q is not None or qd is not None or anchors is not None:
            raise LimbctlError("MuJoCo's native muscles are evaluated at the simulated state only; "
                               "linearization 'planned' needs limbctl's own muscles (SkeletonPlant, ElbowPlant)")
        m, d = self.model, self.data
        gain = np.empty(m.nu)
        passive = np.empty(m.nu)
        for j in range(m.nu):  # MuJoCo exposes these per actuator only
            L, V = d.actuator_length[j], d.actuator_velocity[j]
            lr, acc0 = m.actuator_lengthrange[j], m.actuator_acc0[j]
            gain[j] = -mujoco.mju_muscleGain(L, V, lr, acc0, self._gainprm[j])
            passive[j] = -mujoco.mju_muscleBias(L, lr, acc0, self._biasprm[j])
        return gain, passive

    def muscle_forces(self) -> np.ndarray:
        gain, passive = self.muscle_gains()
        return passive + self.activation * gain

    def inverse_dynamics(self, qdd) -> np.ndarray:
        m, d = self.model, self.data
        out = np.empty(m.nv)
        mujoco.mj_mulM(m, d, out, np.asarray(qdd, float))
        return out + d.qfrc_bias - d.qfrc_passive

    def set_activation(self, activation) -> None:
        self.data.act[:] = np.asarray(activation, float)

    def step(self, excitation, dt: float, external_torque=None) -> None:
        m, d = self.model, self.data
        n_sub = int(round(dt / m.opt.timestep))
        if n_sub < 1 or abs(n_sub * m.opt.timestep - dt) > 1e-9 * dt:
            raise LimbctlError(f"dt ({dt:g} s) must be a multiple of the model timestep ({m.opt.timestep:g} s)")
        d.ctrl[:] = excitation
        d.qfrc_applied[:] = 0.0 if external_torque is None else external_torque
        for _ in range(n_sub):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
