"""Any MuJoCo model with muscle actuators, as a static description apart from its state.

:class:`MuJoCoModel` is built once from an ``MjModel`` whose actuators are
MuJoCo muscles (``mjDYN_MUSCLE`` / ``mjGAIN_MUSCLE`` / ``mjBIAS_MUSCLE``, any
transmission: joint or wrapping tendon). It holds names, the controlled
degrees of freedom and the arrays the compiled kernels read. The state is the
model's ``MjData`` (``qpos, qvel, act, time``); every kernel here is a
function of (model arrays, data arrays), and none keeps state of its own.

The kernels the law reads the model through (inverse dynamics, moment arms, muscle force, activation
over a control period) are :mod:`limbctl.plants.mujoco_terms`; the per-joint view for the paper's
controller is :class:`limbctl.plants.joint_plant.JointPlant`.

Only the Euler integrator is supported (the act update and the implicit
damping above are its); models must not use contacts with the controlled
bodies for the law to be exact (contact forces are not in the inverse dynamics).
"""

from __future__ import annotations

import copy
import enum
import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from limbctl.errors import LimbctlError, check_not_directory

MJ_MINVAL = 1e-15
"""MuJoCo's ``mjMINVAL``: the floor on a time constant in ``mju_muscleDynamics``."""
MJ_MAXVAL = 1e10
"""MuJoCo's ``mjMAXVAL``: a state entry beyond it counts as diverged (MuJoCo's own ``mj_checkAcc`` bound)."""


# --- loading by name ----------------------------------------------------------------------------

MYO_MODELS = {
    "elbow_1dof6muscles": ("legacy/elbow/myoelbow_1dof6muscles.xml", None),
    "elbow_2dof6muscles": ("legacy/elbow/myoelbow_2dof6muscles.xml", None),
    "finger": ("legacy/finger/myofinger_v0.xml", None),
    "arm": (None, "myoarm_r"),
    "legs": (None, "myolegs"),
    "torso": (None, "myotorso"),
    "fullbody": (None, "myofullbody"),
}
"""MyoSuite models shipped by the ``myo-sim`` wheel (extra ``myo``): short name -> (packaged XML, or
the name of ``myo_sim``'s composed model). ``arm``: the right arm, 38 DOFs, 63 muscles, 11 joint
equality constraints. ``legs``: both legs on a free pelvis (``root``) above a floor, 34 DOFs, 80
muscles; the law drives the free root with ``MuscleLoop(..., ground=GroundParams(...))``
(:mod:`limbctl.control.ground`), else not (the run reports its drift and fails if it falls).
``torso``: the lumbar spine, 3 controlled DOFs (flexion-extension, lateral bending, axial rotation)
with 15 vertebral joints coupled to them, 210 muscles. ``fullbody``: torso, both arms (the right one
mirrored) and legs on a free pelvis (``root``) above a floor, 128 DOFs, 416 muscles, 51 equality
constraints, dt 2 ms; its free root is driven or not as the legs' is. At its neutral pose (``qpos0``, where
``track --mot`` holds the arms and hands) its muscles cannot give every joint's torque (the shoulder's plane
of elevation is singular with the arm hanging), so its ``track --mot`` analysis configuration adds 1 N m reserves
and, at 84.3 kg, the subject's mass from the force plates (``limbctl.experiments.track_setup.ANALYSIS_MODELS``;
README, "What stands, the full body")."""


def load_mjmodel(spec: str) -> mujoco.MjModel:
    """An ``MjModel`` from ``myo:SHORT_NAME`` (:data:`MYO_MODELS`) or a path to an MJCF file.

    MuJoCo's log is off while it loads (:func:`limbctl.plants.skeleton.mujoco_log_off`): its warnings
    (``myo_sim``'s attach with an empty prefix) reach neither the console nor a ``MUJOCO_LOG.TXT`` in
    the working directory. A file that does not load is refused with MuJoCo's whole message on one line.
    """
    import warnings

    from limbctl.plants.skeleton import mujoco_log_off

    if not isinstance(spec, str) or not spec:
        raise LimbctlError(f"model must be 'myo:NAME' or an MJCF file path, got {spec!r}")
    if spec.startswith("myo:"):
        name = spec[4:]
        if name not in MYO_MODELS:
            raise LimbctlError(f"model {spec!r} is not a known MyoSuite model; allowed: "
                               f"{', '.join('myo:' + k for k in MYO_MODELS)}")
        try:
            import myo_sim
        except ImportError:
            raise LimbctlError(f"model {spec!r} needs the myo-sim package: pip install 'limbctl[myo]'") from None
        rel, composed = MYO_MODELS[name]
        with mujoco_log_off(), warnings.catch_warnings():  # myo_sim's attach with an empty prefix warns; harmless
            warnings.simplefilter("ignore")
            if composed is not None:
                return myo_sim.load_model(composed)
            return mujoco.MjModel.from_xml_path(str(myo_sim.MODELS_DIR / rel))
    path = Path(spec)
    check_not_directory("model file", path)
    if not path.is_file():
        raise LimbctlError(f"model file {spec!r} does not exist (or use 'myo:NAME': "
                           f"{', '.join('myo:' + k for k in MYO_MODELS)})")
    try:
        with mujoco_log_off():
            return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise LimbctlError(f"model file {spec!r} does not load: {' '.join(str(exc).split())}") from None


def display_names(m: mujoco.MjModel) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """``(joint_names, body_names)`` of ``m``: each object's own name, or for an unnamed one a stable
    display name built from its index (``body3 (unnamed)``; ``joint2 (unnamed, on body ball)``, as
    MyoSuite's baoding balls have a bare ``<freejoint/>``). limbctl looks joints up in these tuples
    (:meth:`MuJoCoModel.joint`), never by MuJoCo's name lookup, which an unnamed one would fail."""
    bodies = tuple(m.body(b).name or f"body{b} (unnamed)" for b in range(m.nbody))
    joints = tuple(m.joint(j).name or f"joint{j} (unnamed, on body {bodies[m.jnt_bodyid[j]].split(' (')[0]})"
                   for j in range(m.njnt))
    return joints, bodies


# --- the static description ---------------------------------------------------------------------

class DofRole(enum.Enum):
    """What the control law does with a degree of freedom."""

    CONTROLLED = "controlled"
    """Crossed by a muscle (itself or through the DOFs coupled to it), and independent."""
    DEPENDENT = "dependent"
    """Driven by a ``mjEQ_JOINT`` equality from another joint; its torque is projected onto that one."""
    UNCROSSED = "uncrossed"
    """No muscle crosses it: held by what the model has (passive forces, limits), not controlled."""
    EXCLUDED = "excluded"
    """Crossed by muscles but left out by the caller (``control=``): it moves under whatever acts on it."""


@dataclass(frozen=True)
class JointInfo:
    """One joint of a :class:`MuJoCoModel`, by name.

    Attributes
    ----------
    name : str
    dof : int
        Address of its (first) DOF in ``qvel``.
    qpos : int
        Address of its (first) coordinate in ``qpos``.
    range : tuple of float
        Joint limits [rad or m] (``(-inf, inf)`` if unlimited).
    role : DofRole
    index : int
        Position among the controlled DOFs (``-1`` unless controlled).
    id : int
    kind : mujoco.mjtJoint
    """

    name: str
    dof: int
    qpos: int
    range: tuple[float, float]
    role: DofRole
    index: int
    id: int
    """Its MuJoCo joint index."""
    kind: mujoco.mjtJoint
    """Its MuJoCo type (hinge and ball angles in rad, slide and free positions in m)."""

    @property
    def unit(self) -> str:
        """The unit limbctl reads and reports this joint's coordinate in: ``"m"`` for a slide, else ``"deg"``."""
        return "m" if self.kind == mujoco.mjtJoint.mjJNT_SLIDE else "deg"

    @property
    def scale(self) -> float:
        """Factor from MuJoCo's coordinate [rad or m] to :attr:`unit`."""
        return 1.0 if self.kind == mujoco.mjtJoint.mjJNT_SLIDE else math.degrees(1.0)


def _frozen(a, dtype=float) -> np.ndarray:
    a = np.ascontiguousarray(np.asarray(a, dtype=dtype))
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MuJoCoModel:
    """A MuJoCo muscle model, frozen: names, controlled DOFs, and the kernels' arrays.

    Build with :meth:`from_mjmodel`. ``mjmodel`` is the caller's own ``MjModel``
    (a copy only when ``actearly`` is set; its ``mjDSBL_AUTORESET`` flag is set so
    that a diverging step is reported, not silently reset). Shapes: ``n_c``
    controlled DOFs, ``nu`` muscles.

    Attributes
    ----------
    mjmodel : mujoco.MjModel
    joint_names, muscle_names, body_names : tuple of str
        Names by index; unnamed joints and bodies have display names (:func:`display_names`).
    controlled : ndarray of int, ``(n_c,)``
        DOF addresses of the controlled DOFs.
    controlled_qpos : ndarray of int, ``(n_c,)``
        Their ``qpos`` addresses (a ball joint's three DOFs: its quaternion's, :attr:`ball_qpos`).
    controlled_names : tuple of str
        Each one's joint name (a ball joint's name on each of its three DOFs: lookups by joint); per-DOF
        labels are :attr:`dof_names`, the joints once :attr:`controlled_joints`.
    ball_names : tuple of str
        The controlled ball joints (``n_b``), in the order of their DOFs.
    ball_qpos : ndarray of int, ``(n_b,)``
        Each one's quaternion address in ``qpos`` (``w x y z``).
    ball_row : ndarray of int, ``(n_b,)``
        Its first DOF's index among the controlled DOFs: rows ``ball_row .. ball_row + 2`` of the law are its
        three (the angular velocity in its child frame, MuJoCo's ball ``qvel``), whose coordinates in a
        reference row or a record are the joint's rotation vector [rad] (:meth:`controlled_positions`).
    dependent : tuple of str
        Joints driven by an equality from another joint.
    uncrossed : tuple of str
        Joints no muscle crosses (reported, not controlled).
    excluded : tuple of str
        Joints muscles cross that the caller left out of control.
    dof_ctl : ndarray of int, ``(nv,)``
        Controlled index of each DOF, or -1.
    dep_master : ndarray of int, ``(nv,)``
        For a dependent DOF, the controlled index of its independent joint, else -1.
    dep_master_qpos, dep_qpos0, dep_master_qpos0 : ndarray ``(nv,)``
        Coordinates of the coupling ``q_d - q_d0 = sum_k c_k (q_m - q_m0)^k``.
    dep_poly : ndarray ``(nv, 5)``
        The equality's ``polycoef`` (MuJoCo ``eq_data[0:5]``).
    damp_h : float
        ``h`` if the Euler integrator treats DOF damping implicitly, else 0 [s].
    damping : ndarray ``(nv,)``
        DOF damping [N m s/rad].
    e_lo, e_hi : ndarray ``(nu,)``
        Bounds on the excitation as MuJoCo applies it (``ctrlrange`` within [0, 1]).
    tau_act, tau_deact, smooth : ndarray ``(nu,)``
        ``dynprm[0:3]`` [s, s, -].
    act_adr : ndarray of int ``(nu,)``
    act_limited : ndarray of bool ``(nu,)``; act_lo, act_hi : ndarray ``(nu,)``
    actearly : ndarray of bool ``(nu,)``
    lengthrange : ndarray ``(nu, 2)`` [m]; acc0 : ndarray ``(nu,)``; gainprm, biasprm : ndarray ``(nu, 10)``
    f_max : ndarray ``(nu,)``
        Peak isometric force [N] (``gainprm[2]``, or ``scale / acc0`` when that is negative, as MuJoCo sets it).
    l_opt : ndarray ``(nu,)``
        Actuator length at optimal fiber length [m]: ``(lengthrange[1] - lengthrange[0]) / (range[1] - range[0])``.
    timestep : float
        MuJoCo's integration step [s].
    """

    mjmodel: mujoco.MjModel
    joint_names: tuple[str, ...]
    muscle_names: tuple[str, ...]
    body_names: tuple[str, ...]
    controlled: np.ndarray
    controlled_qpos: np.ndarray
    controlled_names: tuple[str, ...]
    ball_names: tuple[str, ...]
    ball_qpos: np.ndarray
    ball_row: np.ndarray
    dependent: tuple[str, ...]
    uncrossed: tuple[str, ...]
    excluded: tuple[str, ...]
    dof_ctl: np.ndarray
    dep_master: np.ndarray
    dep_master_qpos: np.ndarray
    dep_qpos0: np.ndarray
    dep_master_qpos0: np.ndarray
    dep_poly: np.ndarray
    damp_h: float
    damping: np.ndarray
    e_lo: np.ndarray
    e_hi: np.ndarray
    tau_act: np.ndarray
    tau_deact: np.ndarray
    smooth: np.ndarray
    act_adr: np.ndarray
    act_limited: np.ndarray
    act_lo: np.ndarray
    act_hi: np.ndarray
    actearly: np.ndarray
    lengthrange: np.ndarray
    acc0: np.ndarray
    gainprm: np.ndarray
    biasprm: np.ndarray
    f_max: np.ndarray
    l_opt: np.ndarray
    timestep: float

    @property
    def n_c(self) -> int:
        """Number of controlled DOFs."""
        return int(self.controlled.shape[0])

    @property
    def nu(self) -> int:
        """Number of muscles."""
        return len(self.muscle_names)

    @property
    def controlled_range(self) -> np.ndarray:
        """Limits of the controlled joints [rad], ``(n_c, 2)`` (a ball's rotation vector: unlimited here; a limited
        ball's cone is MuJoCo's constraint)."""
        m = self.mjmodel
        jid = m.dof_jntid[self.controlled]
        r = m.jnt_range[jid].copy()
        r[~m.jnt_limited[jid].astype(bool) | (m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_BALL)] = (-np.inf, np.inf)
        return r

    def joint(self, name: str) -> JointInfo:
        """The joint called ``name``; unknown names raise :class:`LimbctlError` listing the joints."""
        m = self.mjmodel
        if name not in self.joint_names:
            raise LimbctlError(f"joint {name!r} is not in the model; joints: {', '.join(self.joint_names)}")
        j = self.joint_names.index(name)
        dof = int(m.jnt_dofadr[j])
        rng = tuple(float(x) for x in m.jnt_range[j]) if m.jnt_limited[j] else (-math.inf, math.inf)
        if self.dof_ctl[dof] >= 0:
            role, idx = DofRole.CONTROLLED, int(self.dof_ctl[dof])
        elif name in self.dependent:
            role, idx = DofRole.DEPENDENT, -1
        elif name in self.excluded:
            role, idx = DofRole.EXCLUDED, -1
        else:
            role, idx = DofRole.UNCROSSED, -1
        return JointInfo(name, dof, int(m.jnt_qposadr[j]), rng, role, idx, j, mujoco.mjtJoint(int(m.jnt_type[j])))

    def muscle(self, name: str) -> int:
        """Index of the muscle called ``name``."""
        if name not in self.muscle_names:
            raise LimbctlError(f"muscle {name!r} is not in the model; muscles: {', '.join(self.muscle_names)}")
        return self.muscle_names.index(name)

    @classmethod
    def from_mjmodel(cls, mjmodel: mujoco.MjModel, actearly: bool | None = None,
                     control=None, source: str | None = None) -> "MuJoCoModel":
        """Describe ``mjmodel``, kept (not copied): the loops run the caller's ``MjModel``, so a change
        made to it later (its gravity, say) is what they see. The one change made to it: its
        ``mjDSBL_AUTORESET`` flag is set (a diverging step is reported, not silently reset to ``qpos0``).
        What MuJoCo computes per step (mass matrix, bias and passive forces, moment arms) the law reads
        from it each period; the muscles' parameters, the couplings and the ranges are described here
        once (after changing those, describe the model again).

        ``source``: where the model came from (its file, or ``myo:NAME``); a model refused (an actuator
        that is not a muscle, an equality that is not a joint coupling, ...) is then refused naming it.

        ``control``: names of the joints to control (default: every independent joint a muscle
        crosses); the others that muscles cross are reported as :attr:`DofRole.EXCLUDED`.

        ``actearly``: ``None`` keeps each muscle's own flag; ``True``/``False`` sets it on a copy of
        ``mjmodel``, which the model then holds, the caller's left as it was (``True``: a step's force
        uses the activation after that step, so an excitation acts within the control period it is
        chosen for).
        """
        try:
            return cls._describe(mjmodel, actearly, control)
        except LimbctlError as exc:
            if source is None:
                raise
            raise LimbctlError(f"model {source}: {exc}") from None

    @classmethod
    def _describe(cls, mjmodel: mujoco.MjModel, actearly: bool | None, control) -> "MuJoCoModel":
        m = mjmodel if actearly is None else copy.copy(mjmodel)  # MjModel.__copy__ is a deep copy
        M = mujoco
        if m.nu == 0:
            raise LimbctlError("model has no actuators; it needs muscle actuators (<muscle> or "
                               "mjDYN_MUSCLE/mjGAIN_MUSCLE/mjBIAS_MUSCLE)")
        if m.opt.integrator != M.mjtIntegrator.mjINT_EULER:
            raise LimbctlError(f"model integrator must be Euler (the law inverts its activation and damping "
                               f"updates), got {M.mjtIntegrator(m.opt.integrator).name}")
        muscle = ((m.actuator_dyntype == M.mjtDyn.mjDYN_MUSCLE) & (m.actuator_gaintype == M.mjtGain.mjGAIN_MUSCLE)
                  & (m.actuator_biastype == M.mjtBias.mjBIAS_MUSCLE))
        names = tuple(m.actuator(i).name or f"actuator{i}" for i in range(m.nu))
        if not np.any(muscle):
            raise LimbctlError(f"model has no muscle actuators (mjDYN_MUSCLE/mjGAIN_MUSCLE/mjBIAS_MUSCLE); "
                               f"its {m.nu} actuators are of other types")
        if not np.all(muscle):
            bad = [names[i] for i in np.nonzero(~muscle)[0]]
            raise LimbctlError(f"every actuator must be a muscle in this version; not muscles: {', '.join(bad)}")
        for field, ok in (("actuator_outnum", 1), ("actuator_ctrlnum", 1), ("actuator_actnum", 1)):
            arr = getattr(m, field, None)
            if arr is not None and np.any(arr != ok):
                raise LimbctlError(f"every muscle must have {field} = {ok}")
        for field in ("actuator_delay", "actuator_damping"):
            arr = getattr(m, field, None)
            if arr is not None and np.any(arr != 0):
                raise LimbctlError(f"muscles with {field} != 0 are not supported in this version")
        if np.any(m.actuator_forcelimited):
            raise LimbctlError("muscles with forcerange (forcelimited) are not supported: the force is not "
                               "affine in activation under the clamp")
        if actearly is not None:
            m.actuator_actearly[:] = bool(actearly)
        nv = m.nv
        joint_names, body_names = display_names(m)
        # equality couplings between 1-DOF joints: q1 - q1_0 = poly(q2 - q2_0)
        scalar = (int(M.mjtJoint.mjJNT_HINGE), int(M.mjtJoint.mjJNT_SLIDE))
        dep_of = {}  # dependent dof -> (master dof or -1, qpos1, qpos2, poly)
        for i in range(m.neq):
            if not m.eq_active0[i]:
                continue
            if m.eq_type[i] != M.mjtEq.mjEQ_JOINT:
                raise LimbctlError(f"equality {i} is of type {M.mjtEq(m.eq_type[i]).name}; only mjEQ_JOINT "
                                   f"couplings are supported")
            j1, j2 = int(m.eq_obj1id[i]), int(m.eq_obj2id[i])
            if int(m.jnt_type[j1]) not in scalar or (j2 >= 0 and int(m.jnt_type[j2]) not in scalar):
                raise LimbctlError(f"equality {i} couples a joint that is not a hinge or slide")
            dep_of[int(m.jnt_dofadr[j1])] = (int(m.jnt_dofadr[j2]) if j2 >= 0 else -1, int(m.jnt_qposadr[j1]),
                                            int(m.jnt_qposadr[j2]) if j2 >= 0 else -1,
                                            np.array(m.eq_data[i, :5], dtype=float))
        for d1, (d2, *_rest) in dep_of.items():
            if d2 in dep_of:
                raise LimbctlError(f"joint {joint_names[m.dof_jntid[d1]]!r} is coupled to a joint that is itself "
                                   f"coupled; chains of equalities are not supported")
        # which DOFs the muscles cross: the moment matrix at qpos0 and at mid-range
        d = M.MjData(m)
        crossed = np.zeros(nv, dtype=bool)
        mid = m.qpos0.copy()
        for j in range(m.njnt):
            if m.jnt_limited[j] and int(m.jnt_type[j]) in scalar:
                mid[m.jnt_qposadr[j]] = m.jnt_range[j].mean()
        for qpos in (m.qpos0, mid):
            d.qpos[:] = qpos
            M.mj_forward(m, d)
            mom = np.zeros((m.nu, nv))
            M.mju_sparse2dense(mom, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
            crossed |= np.any(np.abs(mom) > 0.0, axis=0)
        ball = int(M.mjtJoint.mjJNT_BALL)
        for j in range(m.njnt):  # a ball joint is crossed as a whole: its three DOFs together
            if int(m.jnt_type[j]) == ball:
                a = int(m.jnt_dofadr[j])
                crossed[a:a + 3] = np.any(crossed[a:a + 3])
        masters_crossed = {dep_of[d1][0] for d1 in dep_of if crossed[d1] and dep_of[d1][0] >= 0}
        if control is not None:
            control = tuple(control)
            for name in control:
                if name not in joint_names:
                    raise LimbctlError(f"control names joint {name!r}, not in the model; joints: "
                                       f"{', '.join(joint_names)}")
        dof_ctl = -np.ones(nv, dtype=np.int64)
        ctl = []
        excluded = []
        for dof in range(nv):
            if dof in dep_of:
                continue
            if crossed[dof] or dof in masters_crossed:
                if control is not None and joint_names[m.dof_jntid[dof]] not in control:
                    if joint_names[m.dof_jntid[dof]] not in excluded:
                        excluded.append(joint_names[m.dof_jntid[dof]])
                    continue
                jt = int(m.jnt_type[m.dof_jntid[dof]])
                if jt not in scalar and jt != ball:
                    raise LimbctlError(f"joint {joint_names[m.dof_jntid[dof]]!r} is crossed by a muscle but is a free "
                                       f"joint; the law controls hinges, slides and ball joints (a free root: "
                                       f"MuscleLoop(ground=...))")
                dof_ctl[dof] = len(ctl)
                ctl.append(dof)
        if not ctl:
            raise LimbctlError("the model's muscles cross no degree of freedom" if control is None else
                               f"control must name joints that muscles cross, got {', '.join(control)}")
        if control is not None:
            named = {joint_names[m.dof_jntid[c]] for c in ctl}
            for name in control:
                if name not in named:
                    raise LimbctlError(f"control: joint {name!r} cannot be controlled (no muscle crosses it, or "
                                       f"an equality drives it)")
        dep_master = -np.ones(nv, dtype=np.int64)
        dep_mq = np.zeros(nv, dtype=np.int64)
        dep_q0 = np.zeros(nv)
        dep_mq0 = np.zeros(nv)
        dep_poly = np.zeros((nv, 5))
        for d1, (d2, q1, q2, poly) in dep_of.items():
            dep_master[d1] = dof_ctl[d2] if d2 >= 0 else -1
            dep_mq[d1] = q2 if q2 >= 0 else 0
            dep_q0[d1] = m.qpos0[q1]
            dep_mq0[d1] = m.qpos0[q2] if q2 >= 0 else 0.0
            dep_poly[d1] = poly
        ctl = np.array(ctl, dtype=np.int64)
        balls = [j for j in range(m.njnt) if int(m.jnt_type[j]) == ball and dof_ctl[m.jnt_dofadr[j]] >= 0]
        dependent = tuple(joint_names[m.dof_jntid[d1]] for d1 in sorted(dep_of))
        uncrossed = tuple(joint_names[m.dof_jntid[dof]] for dof in range(nv)
                          if dof_ctl[dof] < 0 and dof not in dep_of and joint_names[m.dof_jntid[dof]] not in excluded
                          and m.jnt_dofadr[m.dof_jntid[dof]] == dof)
        eulerdamp = not (m.opt.disableflags & int(M.mjtDisableBit.mjDSBL_EULERDAMP))
        if eulerdamp and np.any(m.tendon_damping > 0):
            raise LimbctlError("tendon damping with the Euler integrator's implicit damping is not supported; "
                               "set tendon damping to 0 or disable eulerdamp")
        lim = m.actuator_ctrllimited.astype(bool)
        e_lo = np.where(lim, np.clip(m.actuator_ctrlrange[:, 0], 0.0, 1.0), 0.0)
        e_hi = np.where(lim, np.clip(m.actuator_ctrlrange[:, 1], 0.0, 1.0), 1.0)
        gp = m.actuator_gainprm[:, :10].copy()
        f_max = np.where(gp[:, 2] > 0, gp[:, 2], gp[:, 3] / np.maximum(m.actuator_acc0, MJ_MINVAL))
        l_opt = (m.actuator_lengthrange[:, 1] - m.actuator_lengthrange[:, 0]) / (gp[:, 1] - gp[:, 0])
        m.opt.disableflags |= int(M.mjtDisableBit.mjDSBL_AUTORESET)  # set once the model is accepted
        return cls(
            mjmodel=m, joint_names=joint_names, muscle_names=names,
            body_names=body_names,
            controlled=_frozen(ctl, np.int64),
            controlled_qpos=_frozen(m.jnt_qposadr[m.dof_jntid[ctl]], np.int64),
            controlled_names=tuple(joint_names[m.dof_jntid[c]] for c in ctl),
            ball_names=tuple(joint_names[j] for j in balls),
            ball_qpos=_frozen([m.jnt_qposadr[j] for j in balls], np.int64),
            ball_row=_frozen([dof_ctl[m.jnt_dofadr[j]] for j in balls], np.int64),
            dependent=dependent, uncrossed=uncrossed, excluded=tuple(excluded),
            dof_ctl=_frozen(dof_ctl, np.int64), dep_master=_frozen(dep_master, np.int64),
            dep_master_qpos=_frozen(dep_mq, np.int64), dep_qpos0=_frozen(dep_q0), dep_master_qpos0=_frozen(dep_mq0),
            dep_poly=_frozen(dep_poly),
            damp_h=float(m.opt.timestep) if eulerdamp else 0.0, damping=_frozen(m.dof_damping),
            e_lo=_frozen(e_lo), e_hi=_frozen(e_hi),
            tau_act=_frozen(m.actuator_dynprm[:, 0]), tau_deact=_frozen(m.actuator_dynprm[:, 1]),
            smooth=_frozen(m.actuator_dynprm[:, 2]),
            act_adr=_frozen(m.actuator_actadr + m.actuator_actnum - 1, np.int64),
            act_limited=_frozen(m.actuator_actlimited.astype(bool), np.bool_),
            act_lo=_frozen(m.actuator_actrange[:, 0]), act_hi=_frozen(m.actuator_actrange[:, 1]),
            actearly=_frozen(m.actuator_actearly.astype(bool), np.bool_),
            lengthrange=_frozen(m.actuator_lengthrange), acc0=_frozen(m.actuator_acc0),
            gainprm=_frozen(gp), biasprm=_frozen(m.actuator_biasprm[:, :10]),
            f_max=_frozen(f_max), l_opt=_frozen(l_opt), timestep=float(m.opt.timestep),
        )

    @property
    def dof_names(self) -> tuple[str, ...]:
        """A name per controlled DOF ``(n_c,)``, for lists read per DOF (records' columns, the live page,
        messages naming a row): a hinge's or slide's joint name, a ball joint's three ``NAME:x``, ``NAME:y``,
        ``NAME:z`` (its rotation vector's components, :meth:`controlled_positions`; MuJoCo names no DOFs).
        :attr:`controlled_names` gives each DOF's joint instead, :attr:`controlled_joints` each joint once."""
        names = list(self.controlled_names)
        for c in self.ball_row:
            names[c:c + 3] = [f"{names[c]}:{a}" for a in "xyz"]
        return tuple(names)

    @property
    def controlled_joints(self) -> tuple[str, ...]:
        """The controlled joints, each once, in the order of their DOFs (a ball joint's name once)."""
        return tuple(dict.fromkeys(self.controlled_names))

    # --- state ---------------------------------------------------------------------------------
    def controlled_positions(self, qpos) -> np.ndarray:
        """The controlled DOFs' coordinates ``(..., n_c)`` [rad or m] at ``qpos`` ``(..., nq)`` (one state or a
        record's rows): ``qpos[controlled_qpos]``, a ball joint's three its rotation vector ``log(q)`` [rad]
        (MuJoCo's ``mju_quat2Vel(q, 1)``; angle at most pi), as the law's rows and records hold them. The
        one reader of a controlled coordinate from ``qpos``: a ball's ``qpos`` is a quaternion, not an angle."""
        qpos = np.asarray(qpos, float)
        q = np.array(qpos[..., self.controlled_qpos])
        for a, c in zip(self.ball_qpos, self.ball_row):
            q[..., c:c + 3] = quat_log(qpos[..., a:a + 4])
        return q

    def controlled_errors(self, q, q_ref) -> np.ndarray:
        """``q - q_ref`` per controlled DOF ``(..., n_c)`` [rad or m], both the coordinates
        :meth:`controlled_positions` gives; a ball joint's three: the rotation vector ``log(q_ref^-1 q)`` [rad]
        in the reference's frame (MuJoCo's ``mju_subQuat(q, q_ref)``, the shorter way round), whose norm is
        the angle of the error on SO(3) the law's ``log(q^-1 q*)`` has, whatever the rotation vectors' branch."""
        q, q_ref = np.asarray(q, float), np.asarray(q_ref, float)
        e = q - q_ref
        for c in self.ball_row:
            e[..., c:c + 3] = quat_log(quat_mul(quat_conj(quat_exp(q_ref[..., c:c + 3])),
                                                quat_exp(q[..., c:c + 3])))
        return e

    def joint_errors(self, q, q_ref) -> np.ndarray:
        """Each controlled joint's error ``(..., len(controlled_joints))`` in its unit (:attr:`JointInfo.unit`:
        deg for hinges and balls, m for slides), signed ``q - q_ref`` for a hinge or slide, a ball joint's the
        angle of its error on SO(3) (:meth:`controlled_errors`' norm, >= 0) [deg]."""
        e = self.controlled_errors(q, q_ref)
        cols = []
        for jn in self.controlled_joints:
            info = self.joint(jn)
            c = info.index
            if info.kind == mujoco.mjtJoint.mjJNT_BALL:
                cols.append(np.degrees(np.linalg.norm(e[..., c:c + 3], axis=-1)))
            else:
                cols.append(e[..., c] * info.scale)
        return np.stack(cols, axis=-1)

    def make_data(self, q0=None) -> mujoco.MjData:
        """A fresh state: ``qpos0`` with the controlled DOFs at ``q0`` [rad] ``(n_c,)`` (their
        dependents set by the couplings), zero velocity and activation, ``t = 0``; ``mj_forward``
        and ``mj_step1`` have run (the invariant of the loops: the position and velocity stages
        are current)."""
        m = self.mjmodel
        d = mujoco.MjData(m)
        if q0 is not None:
            self.set_pose(d, q0)
        mujoco.mj_forward(m, d)
        mujoco.mj_step1(m, d)
        return d

    def set_pose(self, d: mujoco.MjData, q0) -> None:
        """Set the controlled DOFs to ``q0`` [rad] (checked against their ranges; a ball joint's three: its
        rotation vector) and their dependents."""
        q0 = np.asarray(q0, dtype=float).reshape(-1)
        if q0.shape != (self.n_c,):
            raise LimbctlError(f"q0 must give the {self.n_c} controlled DOFs ({', '.join(self.dof_names)}), "
                               f"got {q0.shape[0]} values")
        check_in_range(self, "q0", q0)
        d.qpos[self.controlled_qpos] = q0
        for a, c in zip(self.ball_qpos, self.ball_row):  # a ball: its rotation vector as a quaternion
            angle = float(np.linalg.norm(q0[c:c + 3]))
            axis = q0[c:c + 3] / angle if angle > 0 else np.array([1.0, 0.0, 0.0])
            mujoco.mju_axisAngle2Quat(d.qpos[a:a + 4], axis, angle)
        for dof in np.nonzero(self.dep_master >= 0)[0]:
            jq = self.mjmodel.jnt_qposadr[self.mjmodel.dof_jntid[dof]]
            x = d.qpos[self.dep_master_qpos[dof]] - self.dep_master_qpos0[dof]
            d.qpos[jq] = self.dep_qpos0[dof] + np.polyval(self.dep_poly[dof][::-1], x)


def quat_exp(r) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` ``w x y z`` of rotation vectors ``r`` ``(..., 3)`` [rad] (MuJoCo's
    ``mju_axisAngle2Quat(q, r / |r|, |r|)``), vectorized."""
    r = np.asarray(r, float)
    a = np.linalg.norm(r, axis=-1, keepdims=True)
    s = np.where(a > 0, np.sin(a / 2) / np.where(a > 0, a, 1.0), 0.5)
    return np.concatenate([np.cos(a / 2), r * s], axis=-1)


def quat_log(q) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` [rad] of unit quaternions ``q`` ``(..., 4)``, the shorter way round
    (angle in ``[-pi, pi]``; MuJoCo's ``mju_quat2Vel(res, q, 1)``), vectorized."""
    q = np.asarray(q, float)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(s, q[..., :1])
    ang = np.where(ang > np.pi, ang - 2.0 * np.pi, ang)
    return np.where(s < 1e-15, 0.0, v * (ang / np.where(s < 1e-15, 1.0, s)))


def quat_conj(q) -> np.ndarray:
    """The conjugates ``(..., 4)`` of quaternions ``q`` ``(..., 4)`` ``w x y z``."""
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_mul(qa, qb) -> np.ndarray:
    """Hamilton's products ``qa qb`` ``(..., 4)`` (MuJoCo's ``mju_mulQuat``), vectorized."""
    w1, x1, y1, z1 = np.moveaxis(np.asarray(qa, float), -1, 0)
    w2, x2, y2, z2 = np.moveaxis(np.asarray(qb, float), -1, 0)
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def check_in_range(model: MuJoCoModel, name: str, q) -> None:
    """Raise :class:`LimbctlError` (one line; degrees for a hinge, metres for a slide) unless each
    controlled coordinate in ``q`` [rad or m] is in its range."""
    q = np.asarray(q, dtype=float).reshape(-1)
    rng = model.controlled_range
    slide = model.mjmodel.jnt_type[model.mjmodel.dof_jntid[model.controlled]] == mujoco.mjtJoint.mjJNT_SLIDE
    for i, v in enumerate(q):
        lo, hi = rng[i]
        if not (np.isfinite(v) and lo - 1e-12 <= v <= hi + 1e-12):
            s, u = (1.0, "m") if slide[i] else (math.degrees(1.0), "deg")
            raise LimbctlError(f"{name} for joint {model.controlled_names[i]} must be within "
                               f"[{lo * s:g}, {hi * s:g}] {u}, got {v * s:g}")

