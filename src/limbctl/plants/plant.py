"""The plant interface that every body implements, analytic or MuJoCo-backed.

Controllers and target generators see only this :class:`Plant` protocol, never
an engine. A plant has ``n_dof`` joints and ``n_muscles`` muscles; muscle ``j``
spans joint ``muscle_dof[j]`` with moment arm ``moment_arms()[j]`` (pose
dependent in general), so any number of muscles per degree of freedom can be
described. :meth:`Plant.moment_arm_matrix` gives the dense ``(n_dof,
n_muscles)`` form ``R`` with joint torque ``tau = R @ F``.

Sign convention (both backends): ``r = -dl/dq``, so a positive moment arm
shortens the muscle as ``q`` grows (a flexor when ``q`` is flexion).
"""

from __future__ import annotations

from collections import namedtuple
from typing import Protocol, runtime_checkable

import numpy as np

from limbctl.errors import LimbctlError, check_finite


def timesteps_per_period(timestep: float, dt: float) -> int:
    """MuJoCo timesteps per control period ``dt`` [s]: :class:`LimbctlError` (one line) unless ``dt`` is a
    whole multiple (>= 1) of the model's ``timestep`` [s], to 1e-9 relative. The one place a period's
    substeps are derived: by :class:`limbctl.loop.muscle_loop.MuscleLoop` (once, for its life), and by the
    MuJoCo plants' own Python steps (:meth:`limbctl.plants.skeleton.SkeletonPlant.step`,
    :meth:`limbctl.plants.joint_plant.JointPlant.step`)."""
    n = int(round(dt / timestep)) if np.isfinite(dt) and dt > 0 else 0
    if n < 1 or abs(n * timestep - dt) > 1e-9 * dt:
        raise LimbctlError(f"dt must be a whole multiple (>= 1) of the model timestep {timestep:g} s, got {dt!r}")
    return n


@runtime_checkable
class Plant(Protocol):
    """A musculoskeletal body stepped at a fixed control period.

    Shapes: ``q, qd`` are ``(n_dof,)``; muscle arrays are ``(n_muscles,)``.
    """

    @property
    def n_dof(self) -> int: ...

    @property
    def n_muscles(self) -> int: ...

    @property
    def muscle_dof(self) -> np.ndarray:
        """Index of the joint each muscle spans, ``(n_muscles,)`` int."""
        ...

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        ...

    @property
    def q(self) -> np.ndarray:
        """Joint angles [rad]."""
        ...

    @property
    def qd(self) -> np.ndarray:
        """Joint velocities [rad/s]."""
        ...

    @property
    def activation(self) -> np.ndarray:
        """Muscle activations [-] in [0, 1]."""
        ...

    @property
    def joint_range(self) -> np.ndarray:
        """Joint limits [rad], ``(n_dof, 2)``."""
        ...

    @property
    def tau_act(self) -> np.ndarray:
        """Activation time constants [s], ``(n_muscles,)``."""
        ...

    @property
    def tau_deact(self) -> np.ndarray:
        """Deactivation time constants [s], ``(n_muscles,)``."""
        ...

    def moment_arms(self) -> np.ndarray:
        """Moment arm of each muscle about its joint at the current pose [m]."""
        ...

    def moment_arm_matrix(self) -> np.ndarray:
        """Dense moment-arm matrix ``R`` [m], ``(n_dof, n_muscles)``."""
        ...

    def muscle_gains(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        """``(F0 f_l f_v, F0 f_p)`` [N]: force per unit activation and passive force, at the
        current state, or at joint state ``(q, qd)`` [rad, rad/s] with the muscles' internal state
        ``anchors`` (short-range reference lengths, :attr:`AntagonistPairs.anchors`) if given (what
        :attr:`limbctl.control.controller.Linearization.PLANNED` needs; a plant that cannot evaluate its
        muscles away from its state raises :class:`~limbctl.errors.LimbctlError`)."""
        ...

    def muscle_forces(self) -> np.ndarray:
        """Total muscle forces [N] at the current state (eq. 1)."""
        ...

    def inverse_dynamics(self, qdd: np.ndarray) -> np.ndarray:
        """Joint torque [N m] that gives acceleration ``qdd`` [rad/s^2] now, gravity and bias included."""
        ...

    def step(self, excitation: np.ndarray, dt: float, external_torque: np.ndarray | None = None) -> None:
        """Advance ``dt`` [s] with ``excitation`` held, and optional external joint torques [N m]."""
        ...


LawTerms = namedtuple("LawTerms", ("ma", "da", "qpos", "qvel", "qadr", "dadr", "bias", "passive", "inertia",
                                   "anchors"))
LawTerms.__doc__ = """What the pair law's period kernel reads of a plant driven by limbctl's Hill pairs
(:func:`limbctl.control.pair_law.pair_law_period`), as a plant's ``law_terms()`` gives it: the state
``qpos``/``qvel`` at the joints' addresses ``qadr``/``dadr`` ``(n,)``, the bias and passive generalized
forces [N m] at ``dadr``, and the inertia: ``inertia`` ``(n,)`` [kg m^2] the diagonal of independent
joints (the paper's elbow), or no rows and MuJoCo's ``mj_mulM`` at the ``MjModel``/``MjData`` addresses
``ma``/``da``; ``anchors`` ``(n, 2)`` the muscles' short-range reference lengths [l_opt] (the plant's own
array). The rigid-body torque of an acceleration ``v`` is then ``M v + bias - passive``."""


def dense_moment_arms(n_dof: int, muscle_dof: np.ndarray, arms: np.ndarray) -> np.ndarray:
    """Build ``R`` ``(n_dof, n_muscles)`` from per-muscle joint indices and moment arms."""
    R = np.zeros((n_dof, arms.shape[0]))
    R[muscle_dof, np.arange(arms.shape[0])] = arms
    return R


class AntagonistPairs:
    """The muscle side of a plant whose joint ``i`` has one pair of limbctl Hill muscles
    (``2i`` flexor, ``2i+1`` extensor) with constant moment arms.

    Shared by :class:`limbctl.plants.limb.ElbowPlant` and
    :class:`limbctl.plants.skeleton.SkeletonPlant`. The host provides ``pair_rows`` (packed pair
    rows, :func:`limbctl.plants.muscle.pack_pair`, ``(n_dof, >= N_PAIR)``), ``_la``
    (short-range reference lengths ``(n_dof, 2)``), ``_gain`` and ``_passive``
    buffers ``(n_dof, 2)``, ``_muscle_dof``, and the ``q``, ``qd``, ``activation``
    and ``n_dof`` of the protocol.
    """

    def moment_arms(self) -> np.ndarray:
        from limbctl.plants.muscle import pair_view

        v = pair_view(self.pair_rows)
        return np.stack([v["r1"], v["r2"]], axis=1).reshape(-1)

    def moment_arm_matrix(self) -> np.ndarray:
        return dense_moment_arms(self.n_dof, self._muscle_dof, self.moment_arms())

    def _state(self, q, qd, anchors) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if q is None and qd is None and anchors is None:
            return self.q, self.qd, self._la
        if q is None or qd is None or anchors is None:
            raise LimbctlError("give q, qd and anchors, or none of them (the plant's own state)")
        q = np.broadcast_to(np.asarray(q, dtype=float), (self.n_dof,))
        qd = np.broadcast_to(np.asarray(qd, dtype=float), (self.n_dof,))
        check_finite("q", q)
        check_finite("qd", qd)
        la = np.asarray(anchors, dtype=float)
        if la.shape != (self.n_dof, 2):
            raise LimbctlError(f"anchors must have shape ({self.n_dof}, 2), got {la.shape}")
        return np.ascontiguousarray(q), np.ascontiguousarray(qd), np.ascontiguousarray(la)

    @property
    def anchors(self) -> np.ndarray:
        """A copy of the muscles' short-range reference lengths [l_opt], ``(n_dof, 2)``: the state
        their short-range stiffness acts from (:func:`limbctl.plants.muscle.anchor_update`)."""
        return self._la.copy()

    def advance_anchors(self, anchors: np.ndarray, q, dt: float) -> None:
        """Advance reference lengths ``anchors`` ``(n_dof, 2)`` in place by ``dt`` [s] toward the fibers
        at angles ``q`` [rad], as the plant advances its own (a controller's internal model of them)."""
        from limbctl.plants.muscle import anchors_update

        anchors_update(np.ascontiguousarray(q, dtype=float), self.pair_rows, anchors, float(dt))

    def muscle_gains(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        from limbctl.plants.muscle import pair_terms_batch

        q, qd, la = self._state(q, qd, anchors)
        pair_terms_batch(q, qd, self.pair_rows, la, self._gain, self._passive)
        return self._gain.reshape(-1).copy(), self._passive.reshape(-1).copy()

    def muscle_forces(self) -> np.ndarray:
        gain, passive = self.muscle_gains()
        return passive + self.activation * gain

    def stiffness_terms(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        """``(dk, k0)``: stiffness per unit activation of each muscle ``(n_muscles,)`` and passive
        stiffness of each joint ``(n_dof,)`` [N m/rad] (:func:`limbctl.plants.muscle.pair_stiffness_terms`),
        at the plant's state or at ``(q, qd)`` with short-range reference lengths ``anchors``."""
        from limbctl.plants.muscle import pair_stiffness_batch

        q, qd, la = self._state(q, qd, anchors)
        dk = np.empty((self.n_dof, 2))
        k0 = np.empty(self.n_dof)
        pair_stiffness_batch(q, qd, self.pair_rows, la, dk, k0)
        return dk.reshape(-1), k0

    def joint_stiffness(self) -> np.ndarray:
        """Joint stiffness ``K = -d tau/d q`` at the current state and activations [N m/rad], ``(n_dof,)``."""
        dk, k0 = self.stiffness_terms()
        return (dk * self.activation).reshape(self.n_dof, 2).sum(axis=1) + k0
