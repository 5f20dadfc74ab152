"""A per-joint view of a :class:`~limbctl.plants.mujoco_model.MuJoCoModel` for the paper's controller
(:class:`JointPlant`, behind :class:`limbctl.plants.plant.Plant`)."""

from __future__ import annotations

import mujoco
import numpy as np

from limbctl.errors import LimbctlError
from limbctl.plants.mujoco_model import MuJoCoModel
from limbctl.plants.mujoco_terms import Work, evaluate, muscle_terms
from limbctl.plants.plant import timesteps_per_period


class JointPlant:
    """A :class:`MuJoCoModel` and its state behind :class:`limbctl.plants.plant.Plant`: each muscle
    on one controlled joint, for limbctl's per-joint controller
    (:class:`~limbctl.control.controller.FeedbackLinearizingController`) and
    :func:`limbctl.simulation.simulate` (the bench's "limbctl's Python controller over MuJoCo's
    muscles"). Everything is read through the model's kernels (:func:`evaluate`,
    :func:`muscle_terms`); :class:`limbctl.loop.muscle_loop.MuscleLoop` is the general way to drive it.

    ``tau_act``/``tau_deact`` report MuJoCo's effective time constants at the current activation
    (``tau_act (0.5 + 1.5 a)``, ``tau_deact / (0.5 + 1.5 a)``), so the controller's inversion of
    first-order dynamics is exact to first order in ``dt / tau``.

    Parameters
    ----------
    model : MuJoCoModel
    q0 : array_like ``(n_c,)``
        Initial angles of the controlled joints [rad].
    """

    def __init__(self, model: MuJoCoModel, q0):
        self.model = model
        self.data = model.make_data(q0)
        self._work = Work(model)
        R = evaluate(model, self.data, np.zeros(model.n_c), self._work).moment_arm
        nz = np.abs(R) > 1e-12
        if np.any(nz.sum(axis=0) != 1):
            raise LimbctlError("each muscle must span exactly one controlled joint for a per-joint plant "
                               "(drive models with biarticular muscles with MuscleLoop)")
        self._muscle_dof = np.argmax(nz, axis=0)
        self._cols = np.arange(model.nu)

    @property
    def n_dof(self) -> int:
        return self.model.n_c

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
        return self.model.controlled_positions(self.data.qpos)

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[self.model.controlled]

    @property
    def activation(self) -> np.ndarray:
        return np.clip(self.data.act[self.model.act_adr], 0.0, 1.0)

    @property
    def joint_range(self) -> np.ndarray:
        return self.model.controlled_range

    @property
    def tau_act(self) -> np.ndarray:
        return self.model.tau_act * (0.5 + 1.5 * self.activation)

    @property
    def tau_deact(self) -> np.ndarray:
        return self.model.tau_deact / (0.5 + 1.5 * self.activation)

    def moment_arms(self) -> np.ndarray:
        return self.moment_arm_matrix()[self._muscle_dof, self._cols]

    def moment_arm_matrix(self) -> np.ndarray:
        return evaluate(self.model, self.data, np.zeros(self.model.n_c), self._work).moment_arm

    def muscle_gains(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        if q is not None or qd is not None or anchors is not None:
            raise LimbctlError("MuJoCo's native muscles are evaluated at the simulated state only; "
                               "linearization 'planned' needs limbctl's own muscles (SkeletonPlant, ElbowPlant)")
        mdl, d, w = self.model, self.data, self._work
        muscle_terms(d.actuator_length, d.actuator_velocity, mdl.lengthrange, mdl.acc0, mdl.gainprm, mdl.biasprm,
                     w.gain, w.passive)
        return w.gain.copy(), w.passive.copy()

    def muscle_forces(self) -> np.ndarray:
        gain, passive = self.muscle_gains()
        return passive + self.activation * gain

    def inverse_dynamics(self, qdd) -> np.ndarray:
        return evaluate(self.model, self.data, qdd, self._work).tau

    def set_activation(self, activation) -> None:
        self.data.act[self.model.act_adr] = np.asarray(activation, float)

    def step(self, excitation, dt: float, external_torque=None) -> None:
        mdl, d = self.model, self.data
        m = mdl.mjmodel
        n_sub = timesteps_per_period(mdl.timestep, dt)
        d.ctrl[:] = excitation
        d.qfrc_applied[:] = 0.0
        if external_torque is not None:
            d.qfrc_applied[mdl.controlled] = external_torque
        for _ in range(n_sub):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
