"""The live avatar: the simulation state a server steps, pushes and reads.

Every engine call of ``limbctl serve`` is in this module, so the server can be
repointed at another core without touching the rest. Today it is the
Python-stepped path of :mod:`limbctl.experiments.avatar_motion`: a
:class:`limbctl.plants.skeleton.SkeletonPlant` (MuJoCo rigid bodies, one Hill
antagonist pair per hinge) under the whole-body
:class:`limbctl.control.controller.FeedbackLinearizingController` (Cruz Ruiz,
Pontonnier & Dumont 2014, eq. 3-5), its target from the pose FSM and
minimum-jerk generator of :mod:`limbctl.reference.motion`, one control period per
:meth:`LiveAvatar.step` iteration exactly as :func:`limbctl.simulation.simulate`
does. Pushes are forces on bodies held over whole control periods, written by
the plant to ``MjData.xfrc_applied`` (:class:`limbctl.perturbations.Perturbation`
of kind PUSH).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from limbctl.control.controller import Linearization, holding_activation
from limbctl.errors import LimbctlError
from limbctl.experiments import avatar_motion as am
from limbctl.reference.motion import Motion, MotionReference, load_motion, shipped_motions
from limbctl.perturbations import Kind, Perturbation

SHORT_RANGE_STIFFNESS = 23.4
"""``gamma`` of every muscle in the live avatar [-] (Cui et al. 2008, as
:class:`limbctl.plants.muscle.MuscleParams` documents): without short-range stiffness
a target joint stiffness cannot be reached (:mod:`limbctl.control.controller`), and
the page's stiffness sliders would do nothing."""

LOOP_PAUSE = 1.0
"""Time the last pose of a motion is held before the motion starts again [s]."""


class Group(enum.Enum):
    """Joint groups the page's co-contraction and stiffness sliders act on."""

    TRUNK = "trunk"
    """Spine and neck."""
    ARM_R = "arm_r"
    ARM_L = "arm_l"
    LEG_R = "leg_r"
    LEG_L = "leg_l"
    ALL = "all"


def group_of(joint: str) -> Group:
    """The :class:`Group` of an avatar joint name (``..._r`` / ``..._l`` arm or leg, else trunk)."""
    side = joint[-2:]
    arm = joint.split("_")[0] in ("shoulder", "elbow", "wrist")
    leg = joint.split("_")[0] in ("hip", "knee", "ankle")
    if side == "_r" and arm:
        return Group.ARM_R
    if side == "_l" and arm:
        return Group.ARM_L
    if side == "_r" and leg:
        return Group.LEG_R
    if side == "_l" and leg:
        return Group.LEG_L
    return Group.TRUNK


@dataclass(frozen=True)
class Frame:
    """What the page shows of one instant (arrays are copies).

    Attributes
    ----------
    t : float
        Simulated time [s].
    qpos, qpos_ref : (nq,) MuJoCo ``qpos`` of the body and of the reference pose (the ghost) [rad].
    body_pose, ghost_pose : (nb, 7) world position [m] and quaternion (w, x, y, z) of every body but the world.
    activation, excitation : (n_muscles,) [-], muscles ``2i`` (flexor) and ``2i+1`` (extensor) on joint ``i``.
    error : (n_dof,) tracking error ``q - q_ref`` [rad].
    saturated : (n_dof,) bool: an excitation was clipped in the last period.
    phase : str
        The FSM's current key pose.
    pushing : bool
        A push acts now.
    """

    t: float
    qpos: np.ndarray
    qpos_ref: np.ndarray
    body_pose: np.ndarray
    ghost_pose: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    error: np.ndarray
    saturated: np.ndarray
    phase: str
    pushing: bool

    def joint_excitation(self, joint: int) -> np.ndarray:
        """Excitations ``(flexor, extensor)`` [-] of joint ``joint``'s muscles."""
        return self.excitation[2 * joint:2 * joint + 2]


class LiveAvatar:
    """The avatar's simulation, stepped on demand; not thread-safe (one owner thread).

    Parameters
    ----------
    motion : str
        A shipped motion name or a motion TOML file.
    loop : bool
        Start the motion again :data:`LOOP_PAUSE` after its last pose.
    cfg : limbctl.experiments.avatar_motion.AvatarTaskConfig, optional
        Body, control period, gains; default ``avatar_motion.config`` with
        :data:`SHORT_RANGE_STIFFNESS`.
    """

    def __init__(self, motion: str = "wave", loop: bool = True, cfg: am.AvatarTaskConfig | None = None):
        base = cfg or am.config(short_range_stiffness=SHORT_RANGE_STIFFNESS, compiled=False)
        self.cfg = replace(base, motion=motion)
        self.loop = loop
        self.plant, self.controller, self.motion, self.reference = am.build(self.cfg)
        p = self.plant
        self.dt = self.cfg.dt
        self.joint_names = p.joint_names
        self.muscle_names = tuple(f"{j}_{s}" for j in p.joint_names for s in ("flexor", "extensor"))
        m = p.model
        self.body_names = tuple(m.body(i).name for i in range(1, m.nbody))
        self.groups = tuple(group_of(j) for j in self.joint_names)
        self.motions = tuple(shipped_motions()) + (() if motion in shipped_motions() else (motion,))
        self.motion_id = motion
        """The entry of :attr:`motions` now playing."""
        self._ghost = mujoco.MjData(m)
        self._user_cc = np.zeros(p.n_dof)
        self._user_k = np.zeros(p.n_dof)
        self._excitation = np.asarray(p.activation, float).copy()
        self._sat = np.zeros(p.n_dof, bool)
        self._q_ref = p.q.copy()
        self._push_end = -1.0
        self._refresh_reference()

    # --- reading -------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.plant.time

    @property
    def cocontraction(self) -> np.ndarray:
        return self._user_cc.copy()

    @property
    def stiffness(self) -> np.ndarray:
        return self._user_k.copy()

    @property
    def linearization(self) -> Linearization:
        return self.controller.linearization

    def deviation_deg(self) -> float:
        """Largest joint deviation from the reference now [deg]."""
        return math.degrees(float(np.max(np.abs(self.plant.q - self._q_ref))))

    def frame(self) -> Frame:
        """The instant the page shows (see :class:`Frame`)."""
        p, m, d = self.plant, self.plant.model, self.plant.data
        g = self._ghost
        g.qpos[:] = m.qpos0
        g.qpos[p.qadr] = self._q_ref
        mujoco.mj_kinematics(m, g)
        return Frame(
            t=self.time, qpos=d.qpos.copy(), qpos_ref=g.qpos.copy(),
            body_pose=np.hstack([d.xpos[1:], d.xquat[1:]]), ghost_pose=np.hstack([g.xpos[1:], g.xquat[1:]]),
            activation=p.activation.copy(), excitation=self._excitation.copy(), error=p.q - self._q_ref,
            saturated=self._sat.copy(), phase=self.motion.phases[self.reference.phase].name,
            pushing=self.time < self._push_end - 1e-12)

    # --- stepping ------------------------------------------------------------------
    def step(self, n_periods: int = 1) -> None:
        """Advance ``n_periods`` control periods (:meth:`limbctl.simulation.simulate`'s loop body).

        Raises :class:`limbctl.errors.SimulationDiverged` (from the plant's state check);
        the state is then unusable until :meth:`reset`.
        """
        p, c, dt = self.plant, self.controller, self.dt
        for _ in range(int(n_periods)):
            t = p.time
            if self.loop:
                self._maybe_loop(t)
            ref = self.reference
            ref.update(t, p.q)
            self._apply_stiffness()
            q_r, qd_r, qdd_r = ref(t)
            self._q_ref = np.asarray(q_r, float)
            out = c.update(p, q_r, qd_r, qdd_r)
            self._excitation, self._sat = out.excitation, out.saturated
            p.step(out.excitation, dt)
            if p.pushes and p.time >= self._push_end - 1e-12:
                p.pushes = ()
                p.data.xfrc_applied[:] = 0.0

    def push(self, body: str, force_N, duration_s: float) -> None:
        """A force [N] (world frame, ``(3,)``) on ``body`` from now for ``duration_s`` [s] (whole periods)."""
        if body not in self.body_names:
            raise LimbctlError(f"body must be one of {', '.join(self.body_names)}; got {body!r}")
        f = np.asarray(force_N, float).reshape(3)
        t0 = round(self.time / self.dt) * self.dt
        n = max(1, int(round(duration_s / self.dt)))
        self.plant.pushes = (Perturbation(Kind.PUSH, t0, n * self.dt, body=body, force=tuple(f.tolist())),)
        self._push_end = t0 + n * self.dt

    def set_cocontraction(self, group: Group, level: float) -> None:
        """Co-contraction [-] of the joints in ``group``: the activation of each pair's less active muscle."""
        self._user_cc[self._mask(group)] = level
        self.controller.cocontraction[:] = self._user_cc

    def set_stiffness(self, group: Group, k: float) -> None:
        """Target joint stiffness [N m/rad] of the joints in ``group`` (0: off); overrides co-contraction."""
        self._user_k[self._mask(group)] = k

    def set_linearization(self, mode: Linearization) -> None:
        """Where the controller inverts the muscles (:class:`limbctl.control.controller.Linearization`)."""
        self.controller.linearization = mode
        self.controller.planned_anchors = None

    def set_motion(self, name: str) -> None:
        """Switch to motion ``name`` (one of :attr:`motions`), from the current pose."""
        if name not in self.motions:
            raise LimbctlError(f"motion must be one of {', '.join(self.motions)}; got {name!r}")
        self.motion = load_motion(name, self.plant.joint_names, self.plant.joint_range)
        self.motion_id = name
        self.reference = MotionReference(self.motion)
        self._restart_reference(self.plant.q.copy())

    def reset(self) -> None:
        """The motion's start pose at rest, held; time 0; pushes, PID integral cleared."""
        p = self.plant
        p.pushes = ()
        self._push_end = -1.0
        p.reset(self.motion.start)
        p.data.xfrc_applied[:] = 0.0
        p.set_activation(holding_activation(p, self._user_cc))
        self.controller.reset()
        self.reference = MotionReference(self.motion)
        self._excitation = p.activation.copy()
        self._sat[:] = False
        self._refresh_reference()

    # --- internals -----------------------------------------------------------------
    def _mask(self, group: Group) -> np.ndarray:
        if not isinstance(group, Group):
            raise LimbctlError(f"group must be one of {[g.value for g in Group]}; got {group!r}")
        if group is Group.ALL:
            return np.ones(len(self.groups), bool)
        return np.array([g is group for g in self.groups])

    def _apply_stiffness(self) -> None:
        motion_k = self.reference.stiffness
        k = self._user_k if motion_k is None else np.where(self._user_k > 0, self._user_k, motion_k)
        self.controller.stiffness[:] = k

    def _refresh_reference(self) -> None:
        self._q_ref = np.asarray(self.reference(self.time)[0], float)

    def _restart_reference(self, start: np.ndarray) -> None:
        ref, t = self.reference, self.time
        ref.phase, ref.t_phase, ref.seg_start = 0, t, np.asarray(start, float).copy()
        ref.history = [(t, 0)]
        self._refresh_reference()

    def _maybe_loop(self, t: float) -> None:
        ref, mo = self.reference, self.motion
        ph = mo.phases[ref.phase]
        if ph.next == -1 and t - ref.t_phase >= ph.move + ph.hold + LOOP_PAUSE:
            self.reference = MotionReference(mo)
            self._restart_reference(ph.target)


def describe_model(model: mujoco.MjModel, joint_ids) -> dict:
    """The static scene a page builds once: bodies, geoms (body frame) and muscle markers.

    ``geoms``: MuJoCo type name, size [m], position [m] and quaternion (w, x, y, z) in
    the body's frame, RGBA; ``markers``: two per joint of ``joint_ids`` (its flexor then its
    extensor), the body they ride on and a position in that body's frame [m] beside the joint.
    Body indices count from 0 at MuJoCo's body 1 (the world is not a body here; -1 is the world).
    """
    m = model
    types = {int(mujoco.mjtGeom.mjGEOM_PLANE): "plane", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
             int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule", int(mujoco.mjtGeom.mjGEOM_BOX): "box",
             int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}
    geoms = []
    for i in range(m.ngeom):
        t = types.get(int(m.geom_type[i]))
        if t is None:
            continue
        mat = int(m.geom_matid[i])
        rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[i]
        geoms.append({"body": int(m.geom_bodyid[i]) - 1, "type": t, "size": m.geom_size[i].round(5).tolist(),
                      "pos": m.geom_pos[i].round(5).tolist(), "quat": m.geom_quat[i].round(6).tolist(),
                      "rgba": np.asarray(rgba).round(3).tolist()})
    markers = []
    seen: dict[int, int] = {}
    for jid in joint_ids:
        b = int(m.jnt_bodyid[jid])
        k = seen.get(b, 0)
        seen[b] = k + 1
        axis = m.jnt_axis[jid]
        u = np.cross(axis, [0.0, 0.0, 1.0])
        if np.linalg.norm(u) < 1e-6:
            u = np.cross(axis, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        centre = m.jnt_pos[jid] + np.array([0.0, 0.0, -0.03 * k])  # joints of one body stacked down it
        for side in (1.0, -1.0):
            markers.append({"body": b - 1, "pos": (centre + side * 0.03 * u).round(5).tolist()})
    return {"bodies": [m.body(i).name for i in range(1, m.nbody)], "geoms": geoms, "markers": markers}


def body_poses(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """World position [m] and quaternion (w, x, y, z) of every body but the world, ``(F, nb, 7)``,
    for each row of ``qpos`` ``(F, nq)`` (MuJoCo's forward kinematics)."""
    d = mujoco.MjData(model)
    out = np.empty((qpos.shape[0], model.nbody - 1, 7))
    for i, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        out[i, :, :3], out[i, :, 3:] = d.xpos[1:], d.xquat[1:]
    return out


def describe(live: LiveAvatar) -> dict:
    """:func:`describe_model` of the live avatar, with its joints, muscles, groups and motions."""
    return {"type": "scene", **describe_model(live.plant.model, live.plant.joint_ids),
            "joints": list(live.joint_names), "muscles": list(live.muscle_names),
            "groups": [g.value for g in live.groups], "motions": list(live.motions),
            "motion": live.motion_id, "dt": live.dt}
