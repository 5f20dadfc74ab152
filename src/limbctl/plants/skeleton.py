"""MuJoCo bodies driven by limbctl's Hill muscles: the articulated plant.

Each controlled hinge joint gets an antagonist pair (:mod:`limbctl.plants.muscle`)
with constant moment arms, the abstract's simplification. MuJoCo is only the
rigid-body engine: the muscle forces become joint torques written to
``qfrc_applied``, activations follow :mod:`limbctl.plants.activation` exactly, and
the plant implements :class:`limbctl.plants.plant.Plant` so the same controller
drives it as drives the 1-DOF elbow.

Stepping follows MuJoCo's split step: the invariant is that ``mj_step1``
(positions and velocities: mass matrix, bias forces) has run for the current
state, so :meth:`SkeletonPlant.inverse_dynamics` can read ``M`` and
``qfrc_bias``; each step then sets the torques and calls ``mj_step2``
followed by ``mj_step1`` for the next state.
"""

from __future__ import annotations

import contextlib
import copy
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import mujoco
import numpy as np

from limbctl.plants.activation import ActivationParams
from limbctl.errors import LimbctlError, check_finite, check_positive
from limbctl.plants.divergence import (
    DIV_OK, NO_VALUES, Q_BEYOND_RANGE, QD_MAX, divergence_error, state_divergence)
from limbctl.plants.muscle import CurveSet, MuscleParams, anchors_at, pack_pair
from limbctl.plants.hill_pairs import pair_torques_at
from limbctl.plants.plant import AntagonistPairs, LawTerms, timesteps_per_period


@contextlib.contextmanager
def mujoco_log_off():
    """MuJoCo's default log handler silenced for the block, and restored after.

    MuJoCo reports a bad state on the console and appends it to ``MUJOCO_LOG.TXT``
    in the working directory (``mjLogConfig``); limbctl reads the warning counters
    instead (:func:`limbctl.plants.divergence.state_divergence`) and raises :class:`~limbctl.errors.SimulationDiverged`,
    so neither the file nor the console line is wanted.
    """
    cfg = mujoco.MjLogConfig.get()
    saved = (cfg.logto_file, cfg.logto_console)
    if not any(saved):  # already silenced (an enclosing block): nothing to set or restore
        yield
        return
    cfg.logto_file, cfg.logto_console = False, False
    cfg.set()
    try:
        yield
    finally:
        cfg = mujoco.MjLogConfig.get()
        cfg.logto_file, cfg.logto_console = saved
        cfg.set()


@dataclass(frozen=True)
class JointMuscles:
    """A flexor/extensor pair on one hinge joint, with constant moment arms.

    Attributes
    ----------
    joint : str
        MuJoCo joint name.
    moment_arm : float
        ``r`` [m]: the flexor has ``+r``, the extensor ``-r``.
    rest_angle : float
        Angle at which both fibers are at optimal length [rad].
    flexor, extensor : MuscleParams
    """

    joint: str
    moment_arm: float
    rest_angle: float
    flexor: MuscleParams = field(default_factory=MuscleParams)
    extensor: MuscleParams = field(default_factory=MuscleParams)

    def __post_init__(self) -> None:
        check_positive(f"{self.joint}.moment_arm", self.moment_arm, "m")
        check_finite(f"{self.joint}.rest_angle", self.rest_angle)


def free_root(model: mujoco.MjModel) -> tuple[int, int] | None:
    """``(qpos address, qvel address)`` of a free joint on a body of the world (a floating base), or None."""
    for j in range(model.njnt):
        if (int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)
                and int(model.body_parentid[model.jnt_bodyid[j]]) == 0):
            return int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
    return None


def standing_height(model: mujoco.MjModel, qpos, z_dof: int, span: float = 0.1, iters: int = 50) -> float:
    """The free root's height [m] at which MuJoCo's soft contacts carry the body's weight at rest in the pose
    ``qpos``: bisection (``iters`` halvings of ``span`` [m] below the pose's height, 0.1 m / 2**50 < 1e-15 m)
    for the root's vertical row of ``mj_inverse`` at ``qvel = qacc = 0`` (``m g`` minus the contacts' vertical
    force at their penetration; the qvel row ``z_dof``) to vanish: the static balance, where
    :func:`limbctl.plants.floor.rest_on_floor`'s ``mj_forward`` balances the falling body (0.14 mm lower on
    the avatar, its first step's contact force 6 % above m g)."""
    d = mujoco.MjData(model)
    z_adr = int(model.jnt_qposadr[model.dof_jntid[z_dof]]) + 2
    hi = float(qpos[z_adr])
    lo = hi - span

    def need(z):
        d.qpos[:] = qpos
        d.qpos[z_adr] = z
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        mujoco.mj_inverse(model, d)
        return d.qfrc_inverse[z_dof]

    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if need(mid) > 0.0 else (mid, hi)
    return hi


class SkeletonPlant(AntagonistPairs):
    """A MuJoCo model of hinge joints, each driven by one Hill antagonist pair.

    Parameters
    ----------
    model : mujoco.MjModel
        Every degree of freedom must be a hinge listed in ``pairs``, but those
        of a free root (the avatar's ``--root physics``; the pelvis otherwise
        fixed to the world), which is stood on the floor at :meth:`reset`. ``model.opt.timestep`` must
        divide the control period. The plant works on its own copy
        (``self.model``); the caller's model is left as it was.
    pairs : sequence of JointMuscles
        One per joint; their order is the plant's joint order.
    curves : CurveSet
    activation : ActivationParams
    q0 : mapping of joint name to angle [rad], optional
        Initial pose; joints not named start at 0.
    timestep : float, optional
        MuJoCo integration step [s], set on the plant's copy; the control period
        must be a multiple of it. Default: the model's own.
    """

    def __init__(self, model: mujoco.MjModel, pairs: Sequence[JointMuscles], curves: CurveSet = CurveSet.THELEN,
                 activation: ActivationParams | None = None, q0: Mapping[str, float] | None = None,
                 timestep: float | None = None):
        activation = activation or ActivationParams()
        model = copy.copy(model)  # a deep copy (MjModel.__copy__): the settings below stay ours
        if timestep is not None:
            check_positive("timestep", timestep, "s")
            model.opt.timestep = timestep
        self.model = model
        self.data = mujoco.MjData(model)
        names = [p.joint for p in pairs]
        if len(set(names)) != len(names):
            raise LimbctlError("pairs name a joint twice")
        jids = []
        for nm in names:
            j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, nm)
            if j < 0:
                raise LimbctlError(f"joint {nm!r} is not in the model")
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise LimbctlError(f"joint {nm!r} must be a hinge")
            jids.append(j)
        self.root = free_root(model)
        """``(qpos address, qvel address)`` of the free joint the body stands on (the avatar's
        ``--root physics``), or None: the pelvis welded. The root has no muscle: contacts move it
        (:mod:`limbctl.control.ground`)."""
        n_root = 0 if self.root is None else 6
        if len(jids) + n_root != model.nv:
            raise LimbctlError(f"every degree of freedom needs a muscle pair: model has {model.nv}"
                               f"{' (6 of them the free root)' if n_root else ''}, pairs {len(jids)}")
        self.joint_names = tuple(names)
        self.joint_ids = np.array(jids)
        self.qadr = model.jnt_qposadr[self.joint_ids].copy()
        self.dadr = model.jnt_dofadr[self.joint_ids].copy()
        self.pair_rows = np.stack([pack_pair(p.moment_arm, -p.moment_arm, p.rest_angle, p.flexor, p.extensor,
                                             curves) for p in pairs])
        n = len(pairs)
        self._ta = np.full((n, 2), activation.tau_act)
        self._td = np.full((n, 2), activation.tau_deact)
        self._range = model.jnt_range[self.joint_ids].copy()
        if not np.all(model.jnt_limited[self.joint_ids]):
            raise LimbctlError("every controlled joint needs a range (limited=\"true\")")
        # explicit Euler with explicit damping, so M qdd + bias = tau + passive holds exactly
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        self._a = np.zeros((n, 2))
        self._la = np.zeros((n, 2))
        self._gain = np.empty((n, 2))
        self._passive = np.empty((n, 2))
        self._force = np.empty((n, 2))
        self._tau = np.empty(n)
        self._Mv = np.empty(model.nv)
        self._muscle_dof = np.repeat(np.arange(n), 2)
        self._core = None
        self._step_arrays = None
        self.pushes: tuple = ()
        """Body pushes (:class:`limbctl.perturbations.Perturbation` of kind PUSH), applied in :meth:`step`."""
        q_init = np.zeros(n)
        for k, v in dict(q0 or {}).items():
            if k not in names:
                raise LimbctlError(f"initial pose names unknown joint {k!r}")
            q_init[names.index(k)] = v
        self.reset(q_init)

    # --- the core's view: model apart from state --------------------------------
    def pairs_model(self):
        """The static description of this plant (:class:`limbctl.plants.hill_pairs.HillPairs`, sharing
        its ``MjModel``), for :class:`limbctl.loop.muscle_loop.MuscleLoop`."""
        if self._core is None:
            from limbctl.plants.hill_pairs import HillPairs

            self._core = HillPairs.from_plant(self)
        return self._core

    @property
    def muscle_state(self):
        """The muscles' state (:class:`limbctl.plants.hill_pairs.PairState` over this plant's own
        activation and reference-length arrays: a run of the core on it advances this plant)."""
        from limbctl.plants.hill_pairs import PairState

        return PairState(activation=self._a, la=self._la)

    # --- state -------------------------------------------------------------
    def reset(self, q, qd=None, activation=None) -> None:
        """Set the pose [rad], velocities [rad/s] and activations [-]; time to 0."""
        q = np.asarray(q, float)
        lo, hi = self._range[:, 0], self._range[:, 1]
        bad = np.nonzero(~np.isfinite(q) | (q < lo - 1e-9) | (q > hi + 1e-9))[0]
        if bad.size:
            j = bad[0]
            raise LimbctlError(
                f"initial angle of {self.joint_names[j]} must be within [{math.degrees(lo[j]):g}, "
                f"{math.degrees(hi[j]):g}] deg, got {math.degrees(q[j]):g}")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self.qadr] = q
        if qd is not None:
            self.data.qvel[self.dadr] = qd
        self._a[:] = 0.0 if activation is None else np.asarray(activation, float).reshape(-1, 2)
        anchors_at(q, self.pair_rows, self._la)  # cross-bridges unstretched at the start
        if self.root is not None:  # standing: lowered to where the feet's soft contacts carry m g at rest
            self.data.qpos[self.root[0] + 2] = standing_height(self.model, self.data.qpos, self.root[1] + 2)
            mujoco.mj_forward(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)

    def set_activation(self, activation) -> None:
        a = np.asarray(activation, float).reshape(self._a.shape)
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 1):
            raise LimbctlError("activation must be finite and within [0, 1]")
        self._a[:] = a

    # --- Plant protocol ----------------------------------------------------
    @property
    def n_dof(self) -> int:
        return self.pair_rows.shape[0]

    @property
    def n_muscles(self) -> int:
        return 2 * self.pair_rows.shape[0]

    @property
    def muscle_dof(self) -> np.ndarray:
        return self._muscle_dof

    @property
    def time(self) -> float:
        return float(self.data.time)

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.qadr]

    @property
    def qd(self) -> np.ndarray:
        return self.data.qvel[self.dadr]

    @property
    def activation(self) -> np.ndarray:
        return self._a.reshape(-1)

    @property
    def joint_range(self) -> np.ndarray:
        return self._range

    @property
    def tau_act(self) -> np.ndarray:
        return self._ta.reshape(-1)

    @property
    def tau_deact(self) -> np.ndarray:
        return self._td.reshape(-1)


    def mass_matrix(self) -> np.ndarray:
        """Dense joint-space inertia ``M(q)`` [kg m^2] in the plant's joint order."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M[np.ix_(self.dadr, self.dadr)]

    def law_terms(self) -> LawTerms:
        """What the pair law's period kernel reads of this plant (:class:`~limbctl.plants.plant.LawTerms`):
        MuJoCo's state, ``qfrc_bias``, ``qfrc_passive`` and ``mj_mulM`` (``mj_step1`` current), as the
        avatar's compiled loop reads them."""
        m, d = self.model, self.data
        return LawTerms(m._address, d._address, d.qpos, d.qvel, self.qadr, self.dadr, d.qfrc_bias, d.qfrc_passive,
                        np.zeros(0), self._la)

    def inverse_dynamics(self, qdd) -> np.ndarray:
        """``M(q) qdd + c(q, qd) + g(q) - passive`` [N m]: MuJoCo's ``qfrc_bias`` and ``qfrc_passive``."""
        d = self.data
        v = np.zeros(self.model.nv)
        v[self.dadr] = qdd
        mujoco.mj_mulM(self.model, d, self._Mv, v)
        return (self._Mv + d.qfrc_bias - d.qfrc_passive)[self.dadr]

    def step(self, excitation, dt: float, external_torque=None) -> None:
        """Advance one control period ``dt`` with ``excitation`` ``(2 n,)`` held: the core's pair step
        (:func:`limbctl.plants.hill_pairs.pair_step_python`, the Python-stepped twin of the compiled
        loop's), with ``external_torque`` ``(n,)`` [N m] added on the joints and :attr:`pushes` held
        from the period's start. Raises :class:`SimulationDiverged` with the time and state."""
        from limbctl.plants.hill_pairs import pair_step_python

        m, d = self.model, self.data
        n_sub = timesteps_per_period(float(m.opt.timestep), dt)
        PM, PW = self._pair_step_arrays(dt)
        q, qd, E, force, tau_m = PW.position, PW.qd, PW.excitation, PW.force, PW.tau_m
        E[:] = np.asarray(excitation, float).reshape(self._a.shape)
        ext = np.zeros(0)
        if external_torque is not None:
            ext = np.zeros(m.nv)
            ext[self.dadr] = np.asarray(external_torque, float)
        if self.pushes:  # held over the period from its start, as the compiled loop does
            t = self.time
            ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, push.body) for push in self.pushes]
            d.xfrc_applied[ids, :3] = 0.0
            for b, push in zip(ids, self.pushes):
                if push.active(t, dt):
                    d.xfrc_applied[b, :3] += push.force
        q[:], qd[:] = self.q, self.qd
        q_start, qd_start, t_start = q.copy(), qd.copy(), self.time
        # the period's first torques (what the core's law records before its step)
        pair_torques_at(q, qd, self._a, E, 0.0, self._ta, self._td, self.pair_rows, self._la, force, tau_m)
        warn = d.warning.number
        warn0 = warn.copy()
        with mujoco_log_off():
            pair_step_python(m, d, PM, PW, self._a, self._la, self._la, q, ext, n_sub, dt, False)
        root = {}
        if self.root is not None:  # a free root: its pose and velocity finite, as the ground kernel checks
            rq, rd = self.root
            root = dict(values=(d.qpos[rq:rq + 7], d.qvel[rd:rd + 6]), labels=("root qpos", "root qvel"))
        cause, index = state_divergence(root.get("values", NO_VALUES), math.inf, d.qpos, d.qvel, self.qadr, self.dadr,
                                        QD_MAX, self._range, Q_BEYOND_RANGE, warn, d.warning.lastinfo, warn0)
        if cause != DIV_OK:
            raise divergence_error(cause, index, t_start + dt, t_start, self.joint_names, np.degrees(q_start),
                                   np.degrees(qd_start), joints=self, qpos=d.qpos, qvel=d.qvel, **root)

    def _pair_step_arrays(self, dt: float) -> tuple:
        """The core's pair arrays (:func:`limbctl.plants.hill_pairs.pair_model_tuple`) for period ``dt``
        and its scratch (:class:`~limbctl.plants.hill_pairs.PairWork`), made once per ``dt``."""
        from limbctl.plants.hill_pairs import PairWork, pair_model_tuple

        if self._step_arrays is None or self._step_arrays[0] != dt:
            core = self.pairs_model()
            self._step_arrays = (dt, pair_model_tuple(core, dt), PairWork(core).arrays)
        return self._step_arrays[1:]


class IndependentJointsView:
    """A :class:`SkeletonPlant` as a naive per-joint controller sees it.

    Each joint is taken as its own 1-DOF limb: its inverse dynamics use only
    the diagonal of ``M(q)`` (plus the joint's own gravity and bias torque),
    ignoring the inertial coupling between joints. Everything else is the
    plant's. Used to show that whole-body linearization decouples the joints.
    """

    def __init__(self, plant: SkeletonPlant):
        self._plant = plant

    def __getattr__(self, name):
        return getattr(self._plant, name)

    def law_terms(self) -> LawTerms:
        """The plant's :meth:`SkeletonPlant.law_terms` with the diagonal of ``M(q)`` as the inertia."""
        return self._plant.law_terms()._replace(ma=0, da=0, inertia=np.ascontiguousarray(np.diag(self._plant.mass_matrix())))

    def inverse_dynamics(self, qdd) -> np.ndarray:
        p = self._plant
        diag = np.diag(p.mass_matrix())
        d = p.data
        return diag * np.asarray(qdd, float) + (d.qfrc_bias - d.qfrc_passive)[p.dadr]
