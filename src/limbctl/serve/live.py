"""The live avatar: the simulation state a server steps, pushes and reads.

Every engine call of ``limbctl serve`` is in this module, so the server can be
repointed at another core without touching the rest. The avatar runs on the
project's core loop, as ``limbctl animate`` and ``limbctl track`` do
(:func:`limbctl.loop.skeleton.simulate_skeleton`): the avatar's Hill pairs
(:class:`limbctl.plants.hill_pairs.HillPairs`, one antagonist pair per hinge on
MuJoCo's rigid bodies) under :class:`limbctl.loop.muscle_loop.MuscleLoop` (Cruz Ruiz,
Pontonnier & Dumont 2014, eqs. 3-5, compiled), its state one
:class:`~limbctl.loop.muscle_loop.LoopState`. :meth:`LiveAvatar.step` hands the loop
one chunk of reference rows per call of :meth:`~limbctl.loop.muscle_loop.MuscleLoop.advance`:
the pose FSM's minimum-jerk segments (:mod:`limbctl.reference.motion`,
:func:`limbctl.loop.skeleton.fsm_segment`; a chunk ends where the FSM could change
phase, and the FSM is asked there, as in ``simulate_skeleton``), or a retargeted
BVH clip (:func:`load_clip`, the pipeline of ``limbctl track``) played by
:class:`limbctl.reference.playback.ClipPlayback`. Pushes are body forces held
over whole control periods, handed to the loop as MuJoCo ``xfrc_applied`` rows.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from pathlib import Path

import mujoco
import numpy as np

from limbctl.control.controller import Linearization, hold_pairs
from limbctl.loop.record import LoopResult
from limbctl.loop.muscle_loop import MuscleLoop
from limbctl.errors import LimbctlError, check_enum
from limbctl.experiments import avatar_motion as am
from limbctl.loop.skeleton import fsm_segment
from limbctl.perturbations import check_push_body, push_bodies
from limbctl.reference.fsm import END
from limbctl.reference.lowpass import LOWPASS_HZ
from limbctl.reference.motion import Motion, MotionReference, load_motion, shipped_motions
from limbctl.reference.playback import ClipPlayback

SHORT_RANGE_STIFFNESS = 23.4
"""``gamma`` of every muscle in the live avatar [-] (Cui et al. 2008, as
:class:`limbctl.plants.muscle.MuscleParams` documents): without short-range stiffness
a target joint stiffness cannot be reached (:mod:`limbctl.control.controller`), and
the page's stiffness sliders would do nothing."""

GEOM_TYPES = {int(mujoco.mjtGeom.mjGEOM_PLANE): "plane", int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
              int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule", int(mujoco.mjtGeom.mjGEOM_BOX): "box",
              int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder", int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid"}
"""MuJoCo's primitive geom types the page draws, by the name three.js's side uses (scene.js)."""

LOOP_PAUSE = 1.0
"""Time the last pose of a motion is held before the motion starts again [s]."""

COCONTRACTION_MAX = 0.5
"""Largest co-contraction level [-] (activation of the less active muscle): above it the
pulling muscle has too little range left to hold the limbs against gravity and move them."""

STIFFNESS_MAX = 200.0
"""Largest target joint stiffness [N m/rad]; a target the muscles cannot reach is flagged
per joint (:attr:`limbctl.control.controller.ControlOutput.stiffness_unreachable`), not an error."""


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
        The FSM's current key pose, or the part of a clip's schedule
        (:attr:`limbctl.reference.playback.ClipPlayback.PHASES`).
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


CHUNK_MAX = 1000
"""Most control periods :meth:`LiveAvatar.step` records at once (1 s at 1 ms; the page's longest
``step``): the chunk record and the reference rows are buffers of this many rows, reused."""


@dataclass(frozen=True)
class Clip:
    """A BVH clip retargeted onto the avatar and sampled at the control period (:func:`load_clip`).

    Attributes
    ----------
    name : str
        Its entry in the page's motion picker: the file as given.
    label : str
        What the picker shows.
    q, qd, qdd : ndarray ``(N+1, n)``
        The retargeted reference at ``t_k = k dt`` in the avatar's joint order [rad, rad/s, rad/s^2].
    dt : float
        Control period [s].
    summary : dict
        The retargeting report (:meth:`limbctl.reference.retarget.Retargeted.summary`).
    """

    name: str
    label: str
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    dt: float
    summary: dict


def load_clip(path: str, dt: float = 1e-3, skeleton: str | None = None, start: float = 0.0,
              duration: float | None = None, height: float = 1.75, mass: float = 73.0,
              lowpass_hz: float = LOWPASS_HZ) -> Clip:
    """Read, retarget and sample a BVH clip for the live avatar with ``limbctl track``'s pipeline
    (:func:`limbctl.experiments.mocap_track.prepare`: :mod:`limbctl.reference.bvh_read`,
    :mod:`limbctl.reference.retarget` with the skeleton map ``skeleton``, low-passed at ``lowpass_hz`` [Hz]
    (:mod:`limbctl.reference.lowpass`; 0: off), a C2 spline sampled every ``dt`` [s] from ``start`` [s] for
    ``duration`` [s]; the pelvis fixed), onto an avatar of ``height`` [m] and ``mass`` [kg] (as
    ``limbctl track``'s defaults). Bad input raises :class:`LimbctlError` in one line naming the file and
    the field."""
    from limbctl.experiments import mocap_track as mt
    from limbctl.models import avatar

    cfg = mt.config(bvh=str(path), skeleton=skeleton, start=start, duration=duration, dt=dt, height=height,
                    mass=mass, lowpass_hz=lowpass_hz)
    clip, ret, samples, _ = mt.prepare(cfg, playback=True)
    names = avatar.joint_names(avatar.build_model(avatar.AvatarParams(height=height, mass=mass)))
    cols = np.array([ret.joint_names.index(n) for n in names])
    q, qd, qdd = (np.ascontiguousarray(a[:, cols]) for a in (samples.q, samples.qd, samples.qdd))
    return Clip(name=str(path), label=f"clip: {Path(clip.source).name}", q=q, qd=qd, qdd=qdd, dt=dt,
                summary=ret.summary())


def _within(name: str, value, hi: float, unit: str) -> float:
    """``value`` as a float in ``[0, hi]``, or one line naming ``name`` and the range (the page's own
    messages are checked by :mod:`limbctl.serve.protocol` already; this guards a Python caller)."""
    v = float(value)
    if not (math.isfinite(v) and 0.0 <= v <= hi):
        raise LimbctlError(f"{name} must be within [0, {hi:g}]{unit}, got {value!r}")
    return v


class LiveAvatar:
    """The avatar's simulation on the core loop, stepped on demand; not thread-safe (one owner thread).

    Parameters
    ----------
    motion : str or None
        A shipped motion name, a motion TOML file, or ``clip.name``: what plays first (None: the clip
        if given, else ``wave``).
    loop : bool
        Start the motion again :data:`LOOP_PAUSE` after its last pose; play the clip again after a
        blend from its end to its start (:class:`~limbctl.reference.playback.ClipPlayback`).
    cfg : limbctl.experiments.avatar_motion.AvatarTaskConfig, optional
        Body, control period, gains, allocation, linearization; default ``avatar_motion.config`` with
        :data:`SHORT_RANGE_STIFFNESS`. ``cfg.compiled``: the core loop compiled (default) or
        Python-stepped (the same arithmetic).
    clip : Clip, optional
        A retargeted BVH clip (:func:`load_clip`), offered in :attr:`motions` beside the shipped ones.
    """

    def __init__(self, motion: str | None = None, loop: bool = True, cfg: am.AvatarTaskConfig | None = None,
                 clip: Clip | None = None):
        if motion is None:
            motion = clip.name if clip is not None else "wave"
        base = cfg or am.config(short_range_stiffness=SHORT_RANGE_STIFFNESS)
        self.cfg = replace(base, motion=motion if clip is None or motion != clip.name else base.motion)
        self.loop = loop
        self.model, core = am.build_core(self.cfg)
        self.core: MuscleLoop = core
        """The loop now driving the state (one per :class:`Linearization`, made when first asked for)."""
        self._loops = {core.params.linearization: core}
        mdl, m = self.model, self.model.mjmodel
        self.dt = core.dt
        """The loop's control period [s]: motions, clips and pushes are timed in it."""
        if clip is not None and abs(clip.dt - self.dt) > 1e-12 * self.dt:
            raise LimbctlError(f"clip: sampled every {clip.dt:g} s, the live avatar steps every {self.dt:g} s")
        self.joint_names = mdl.joint_names
        self.joint_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in self.joint_names])
        self.muscle_names = mdl.muscle_names
        self.body_names = tuple(m.body(i).name for i in range(1, m.nbody))
        self.push_bodies, self.welded_bodies = push_bodies(m)
        """The bodies a push may act on, and those welded to the world (the pelvis), refused with the reason."""
        self.groups = tuple(group_of(j) for j in self.joint_names)
        shipped = tuple(shipped_motions())
        extra = () if motion in shipped or (clip is not None and motion == clip.name) else (motion,)
        self.clip = clip
        self.motions = shipped + extra + ((clip.name,) if clip is not None else ())
        """Every motion the page may pick (its ``motion`` command is checked against these)."""
        self.motion_labels = tuple(clip.label if clip is not None and x == clip.name else x for x in self.motions)
        self.playback: ClipPlayback | None = None
        """The clip's schedule while the clip plays, else None (a motion on the pose FSM)."""
        self._playback_cache: ClipPlayback | None = None
        n = mdl.n_c
        self._ghost = mujoco.MjData(m)
        self._user_cc = np.zeros(n)
        self._user_k = np.zeros(n)
        self._rows = np.empty((CHUNK_MAX, 3, n))
        self._xfrc = np.zeros((CHUNK_MAX, m.nbody, 6))
        z = lambda *s: np.zeros((CHUNK_MAX,) + s)  # noqa: E731
        self._rec = LoopResult(time=z(), position=z(n), qd=z(n), q_ref=z(n), qd_ref=z(n), qdd_ref=z(n),
                               excitation=z(2 * n),
                               activation=z(2 * n), force=z(2 * n), status=np.zeros(CHUNK_MAX, np.int8),
                               residual=None, joint_names=mdl.joint_names, muscle_names=mdl.muscle_names,
                               torque=z(n), saturated=np.zeros((CHUNK_MAX, n), bool),
                               stiffness_unreachable=np.zeros((CHUNK_MAX, n), bool))
        self._done = 0  # rows of the record the last step wrote
        self.motion: Motion | None = None
        self.reference: MotionReference | None = None
        self._select(motion)
        self.reset()

    # --- reading -------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.state.time

    @property
    def q(self) -> np.ndarray:
        """Joint angles now [rad]."""
        return self.state.data.qpos[self.model.qadr]

    @property
    def activation(self) -> np.ndarray:
        """Muscle activations now ``(2 n,)`` [-] (flexor ``2i``, extensor ``2i+1``)."""
        return self.state.muscles.activation.reshape(-1)

    @property
    def cocontraction(self) -> np.ndarray:
        return self._user_cc.copy()

    @property
    def stiffness(self) -> np.ndarray:
        return self._user_k.copy()

    @property
    def linearization(self) -> Linearization:
        return self.core.params.linearization

    @property
    def compiled(self) -> bool:
        return self.cfg.compiled

    def q_ref(self) -> np.ndarray:
        """The reference angles now [rad] (the ghost's pose)."""
        if self.playback is not None:
            return self.playback.at(self.state.period_index)
        return np.asarray(self.reference(self.time)[0], float)

    def deviation_deg(self) -> float:
        """Largest joint deviation from the reference now [deg]."""
        return math.degrees(float(np.max(np.abs(self.q - self.q_ref()))))

    @property
    def last(self) -> LoopResult | None:
        """The periods of the last :meth:`step` (views of a reused buffer; None after :meth:`reset`)."""
        return self._rec.rows(0, self._done) if self._done else None

    def trace(self) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] and largest joint deviation from the reference [deg] at the start of each period
        of the last :meth:`step` (empty after :meth:`reset`)."""
        r = self.last
        if r is None:
            return np.zeros(0), np.zeros(0)
        return r.time.copy(), np.degrees(np.max(np.abs(r.position - r.q_ref), axis=1))

    def phase(self) -> str:
        """The FSM's current key pose, or the clip's part (:attr:`ClipPlayback.PHASES`)."""
        if self.playback is not None:
            return self.playback.phase(self.state.period_index)
        return self.motion.phases[self.reference.phase].name

    def frame(self) -> Frame:
        """The instant the page shows (see :class:`Frame`)."""
        mdl, d, g = self.model, self.state.data, self._ghost
        m = mdl.mjmodel
        q_ref = self.q_ref()
        g.qpos[:] = m.qpos0
        g.qpos[mdl.qadr] = q_ref
        mujoco.mj_kinematics(m, g)
        a = self.activation.copy()
        last = self.last
        exc = last.excitation[-1].copy() if last is not None else a.copy()
        sat = last.saturated[-1].copy() if last is not None else np.zeros(mdl.n_c, bool)
        return Frame(
            t=self.time, qpos=d.qpos.copy(), qpos_ref=g.qpos.copy(),
            body_pose=np.hstack([d.xpos[1:], d.xquat[1:]]), ghost_pose=np.hstack([g.xpos[1:], g.xquat[1:]]),
            activation=a, excitation=exc, error=self.q - q_ref, saturated=sat, phase=self.phase(),
            pushing=self._push is not None and self.state.period_index < self._push[2])

    # --- stepping ------------------------------------------------------------------
    def step(self, n_periods: int = 1) -> None:
        """Advance ``n_periods`` control periods on the core loop: one
        :meth:`~limbctl.loop.muscle_loop.MuscleLoop.advance` per chunk of reference rows (a motion's chunk
        ends where its FSM could change phase; a clip's is the whole step), pushes as ``xfrc`` rows.

        Raises :class:`limbctl.errors.SimulationDiverged` (time and state, from the loop's state check);
        the state is then unusable until :meth:`reset`.
        """
        n = int(n_periods)
        done = 0  # rows of the record this step has written (restarted every CHUNK_MAX)
        while n > 0:
            if done == CHUNK_MAX:
                done = 0
            k = self.state.period_index
            rows = self._reference_rows(k, min(n, CHUNK_MAX - done))
            m = rows.shape[0]
            self._apply_stiffness()
            xf = None
            if self._push is not None:
                bid, f, k1 = self._push
                xf = self._xfrc[:m]
                xf[:] = 0.0
                xf[:max(0, min(k1 - k, m)), bid, :3] = f
            self.core.advance(self.state, rows, xfrc=xf, compiled=self.compiled, out=self._rec.rows(done, done + m),
                              check=self.playback is not None)  # a motion's rows: between poses load_motion checked
            if self._push is not None and self.state.period_index >= self._push[2]:
                self._push = None
            done += m
            n -= m
            self._done = done

    def push(self, body: str, force_N, duration_s: float) -> None:
        """A force [N] (world frame, ``(3,)``) on ``body``'s centre of mass from now for ``duration_s``
        [s] (whole periods, at least one)."""
        check_push_body(body, self.push_bodies, self.welded_bodies)
        f = np.asarray(force_N, float).reshape(3)
        n = max(1, int(round(duration_s / self.dt)))
        self._push = (self.body_names.index(body) + 1, f, self.state.period_index + n)

    def set_cocontraction(self, group: Group, level: float) -> None:
        """Co-contraction [-] of the joints in ``group``: the activation of each pair's less active muscle,
        within [0, :data:`COCONTRACTION_MAX`]."""
        level = _within("co-contraction", level, COCONTRACTION_MAX, "")
        self._user_cc[self._mask(group)] = level
        self.core.set_cocontraction(self.state, self._user_cc)

    def set_stiffness(self, group: Group, k: float) -> None:
        """Target joint stiffness [N m/rad] of the joints in ``group`` (0: off), within [0,
        :data:`STIFFNESS_MAX`]; overrides co-contraction."""
        k = _within("stiffness", k, STIFFNESS_MAX, " N m/rad")
        self._user_k[self._mask(group)] = k
        self._apply_stiffness()

    def set_linearization(self, mode: Linearization) -> None:
        """Where the law inverts the muscles (:class:`limbctl.control.controller.Linearization`); the
        planned short-range state starts again from the muscles' own."""
        check_enum("linearization", mode, Linearization)
        if mode not in self._loops:
            self._loops[mode] = MuscleLoop(self.model, replace(self.core.params, linearization=mode),
                                           self.core.period)
        self.core = self._loops[mode]
        self.state.muscles.la_planned = None

    def set_motion(self, name: str) -> None:
        """Switch to motion ``name`` (one of :attr:`motions`, the clip too), from the current pose."""
        if name not in self.motions:
            raise LimbctlError(f"motion must be one of {', '.join(self.motions)}; got {name!r}")
        self._select(name)
        if self.playback is not None:  # the blend in starts at the current pose and joint rates
            self.playback.restart(self.state.period_index, self.q.copy(), self.state.data.qvel[self.model.dadr].copy())
        else:
            self._restart_reference(self.q.copy())

    def reset(self) -> None:
        """The motion's (or clip's) start pose at rest, held; time 0; pushes, PID integral cleared."""
        self._push = None
        self._done = 0
        start = self.clip.q[0] if self.playback is not None else self.motion.start
        self.state = self.core.start(q0=start, hold_start=False)
        st = self.state
        st.muscles.activation[:] = hold_pairs(self.model, st.data, st.muscles, self._user_cc).reshape(-1, 2)
        self.core.set_cocontraction(st, self._user_cc)
        if self.playback is not None:
            self.playback.restart(0, start)
        else:
            self.reference = MotionReference(self.motion)
        self._apply_stiffness()

    # --- internals -----------------------------------------------------------------
    def _select(self, name: str) -> None:
        if self.clip is not None and name == self.clip.name:
            if self._playback_cache is None:
                c = self.clip
                self._playback_cache = ClipPlayback(c.q, c.qd, c.qdd, self.dt, self.model.joint_range, loop=self.loop)
            self.motion, self.reference, self.playback = None, None, self._playback_cache
        else:
            mdl = self.model
            self.motion = load_motion(name, mdl.joint_names, mdl.joint_range, self.dt)  # times in whole periods
            self.reference = MotionReference(self.motion)
            self.playback = None
        self.motion_id = name
        """The entry of :attr:`motions` now playing."""

    def _reference_rows(self, k: int, n_max: int) -> np.ndarray:
        """Reference rows for periods ``k ..``, at most ``n_max``, as :func:`limbctl.loop.skeleton.simulate_skeleton`
        builds them: a clip's schedule, or the FSM asked at ``t_k`` and its segment up to the first period
        where it could change phase."""
        if self.playback is not None:
            return self.playback.rows(k, n_max, self._rows)
        dt = self.dt
        t = k * dt
        if self.loop:
            self._maybe_loop(t)
        ref = self.reference
        ref.update(t, self.q)
        k_end, _ = fsm_segment(ref, self.motion.phases, k, k + n_max, dt, self._rows,
                               LOOP_PAUSE if self.loop else None)
        return self._rows[:k_end - k]

    def _mask(self, group: Group) -> np.ndarray:
        check_enum("group", group, Group)
        if group is Group.ALL:
            return np.ones(len(self.groups), bool)
        return np.array([g is group for g in self.groups])

    def _apply_stiffness(self) -> None:
        motion_k = self.reference.stiffness if self.reference is not None else None
        k = self._user_k if motion_k is None else np.where(self._user_k > 0, self._user_k, motion_k)
        self.core.set_stiffness(self.state, k)

    def _restart_reference(self, start: np.ndarray) -> None:
        ref, t = self.reference, self.time
        ref.phase, ref.t_phase, ref.seg_start = 0, t, np.asarray(start, float).copy()
        ref.history = [(t, 0)]

    def _maybe_loop(self, t: float) -> None:
        ref, mo = self.reference, self.motion
        ph = mo.phases[ref.phase]
        if ph.next == END and t - ref.t_phase >= ph.move + ph.hold + LOOP_PAUSE - 1e-9:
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
    geoms = []
    for i in range(m.ngeom):
        t = GEOM_TYPES.get(int(m.geom_type[i]))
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
    return {"type": "scene", **describe_model(live.model.mjmodel, live.joint_ids),
            "joints": list(live.joint_names), "muscles": list(live.muscle_names),
            "push_bodies": list(live.push_bodies), "groups": [g.value for g in live.groups],
            "motions": list(live.motions), "motion_labels": list(live.motion_labels), "motion": live.motion_id,
            "dt": live.dt}
