"""Any MuJoCo model with muscle actuators, as a static description apart from its state.

:class:`MuJoCoModel` is built once from an ``MjModel`` whose actuators are
MuJoCo muscles (``mjDYN_MUSCLE`` / ``mjGAIN_MUSCLE`` / ``mjBIAS_MUSCLE``, any
transmission: joint or wrapping tendon). It holds names, the controlled
degrees of freedom and the arrays the compiled kernels read. The state is the
model's ``MjData`` (``qpos, qvel, act, time``); every kernel here is a
function of (model arrays, data arrays), and none keeps state of its own.

What the control law needs at the current state, per control period:

* **Inverse dynamics** on the controlled DOFs,
  ``tau_c = T^T (M(q) v + h D v + qfrc_bias - qfrc_passive)`` with
  ``v = T v_c + (curvature of the couplings)``. ``T`` ``(nv, n_c)`` maps the
  controlled DOFs' accelerations to all DOFs: 1 on each controlled DOF, the
  slope ``dq_dep/dq_indep`` of a ``mjEQ_JOINT`` polynomial on the dependent DOF
  (so ``T^T`` removes the equality's constraint forces by virtual work), 0 on
  DOFs no muscle crosses. ``h D v`` (``h`` the timestep, ``D`` the DOF damping)
  is there because MuJoCo's Euler integrator treats joint damping implicitly
  (the ``eulerdamp`` flag): it advances ``qvel`` by ``h (M + h D)^-1 f``, so
  ``qvel`` gains ``h v`` exactly when ``f = (M + h D) v``. (:mod:`limbctl.plants.skeleton`
  disables the flag on its copy instead; here the model's own integration is kept.)
* **Moment arms** ``R_c = T^T R`` with ``R = -actuator_moment^T`` ``(nv, nu)``,
  read from MuJoCo's sparse rows (``moment_rownnz``, ``moment_rowadr``,
  ``moment_colind``; MuJoCo 3.x/4).
* **Muscle force, affine in activation**: ``F = F_p + G a`` with
  ``G = -mju_muscleGain(L, V, lengthrange, acc0, gainprm)`` and
  ``F_p = -mju_muscleBias(L, lengthrange, acc0, biasprm)`` at the actuator's
  ``actuator_length``/``actuator_velocity`` (MuJoCo docs, "Muscles"; the C
  functions are called by symbol, so the curves are MuJoCo's own).

Sign convention (limbctl's, :mod:`limbctl.plants.plant`): MuJoCo's ``actuator_moment``
is ``dl/dq`` and its muscle force is negative (pulling); here ``r = -dl/dq`` and
``F = -force >= 0``, so the generalized force ``qfrc_actuator = R F`` is the same.

**Activation** (MuJoCo's ``mju_muscleDynamics``, after Millard et al. 2013,
J. Biomech. Eng. 135:021005, eq. 4 with the activation-dependent time constants):
``da/dt = (u - a) / tau`` with ``u = clip(ctrl, 0, 1)`` (``ctrl`` first clamped to
``ctrlrange``), ``tau = tau_act (0.5 + 1.5 a~)`` when ``u > a`` and
``tau_deact / (0.5 + 1.5 a~)`` otherwise, ``a~ = clip(a, 0, 1)``; with a smoothing
width ``dynprm[2] > 0`` the switch is MuJoCo's quintic sigmoid
``tau = tau_d + (tau_a - tau_d) sigmoid((u - a)/width + 1/2)``. The Euler
integrator advances ``a += h da/dt`` per timestep (then clamps to ``actrange``
if ``actlimited``). ``actearly`` makes a step's force use the activation after
that step. :func:`activation_after` predicts the activation after ``n_sub``
timesteps with the excitation held; :func:`activation_bounds` turns
``e_lo <= e <= e_hi`` into the box on the next activation; :func:`excitation_for`
inverts it.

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
from numba import njit, types

from limbctl.errors import LimbctlError, check_not_directory
from limbctl.mjlib import (  # also loads MuJoCo's C library into LLVM's symbol table
    mj_comPos,
    mj_kinematics,
    mj_mulM,
    mj_tendon,
    mj_transmission,
)

MJ_MINVAL = 1e-15
"""MuJoCo's ``mjMINVAL``: the floor on a time constant in ``mju_muscleDynamics``."""
MJ_MAXVAL = 1e10
"""MuJoCo's ``mjMAXVAL``: a state entry beyond it counts as diverged (MuJoCo's own ``mj_checkAcc`` bound)."""

_F8 = types.float64
_P = types.uint64
mju_muscleGain = types.ExternalFunction("mju_muscleGain", _F8(_F8, _F8, _P, _F8, _P))
"""``mju_muscleGain(len, vel, lengthrange*, acc0, prm*)``: force per unit activation (negative) [N]."""
mju_muscleBias = types.ExternalFunction("mju_muscleBias", _F8(_F8, _P, _F8, _P))
"""``mju_muscleBias(len, lengthrange*, acc0, prm*)``: passive force (negative) [N]."""
mj_step = types.ExternalFunction("mj_step", types.void(_P, _P))
"""``mj_step(m, d)``: one whole timestep (the bare baseline of :mod:`limbctl.experiments.myo_elbow`)."""


# --- loading by name ----------------------------------------------------------------------------

MYO_MODELS = {
    "elbow_1dof6muscles": ("legacy/elbow/myoelbow_1dof6muscles.xml", None),
    "elbow_2dof6muscles": ("legacy/elbow/myoelbow_2dof6muscles.xml", None),
    "finger": ("legacy/finger/myofinger_v0.xml", None),
    "arm": (None, "myoarm_r"),
    "legs": (None, "myolegs"),
    "torso": (None, "myotorso"),
}
"""MyoSuite models shipped by the ``myo-sim`` wheel (extra ``myo``): short name -> (packaged XML, or
the name of ``myo_sim``'s composed model). ``arm``: the right arm, 38 DOFs, 63 muscles, 11 joint
equality constraints. ``legs``: both legs on a free pelvis (``root``) above a floor, 34 DOFs, 80
muscles; the law does not drive the free root (the run reports its drift and fails if it falls).
``torso``: the lumbar spine, 3 controlled DOFs (flexion-extension, lateral bending, axial rotation)
with 15 vertebral joints coupled to them, 210 muscles."""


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
        Their ``qpos`` addresses.
    controlled_names : tuple of str
        Their joints' names.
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
        """Limits of the controlled joints [rad], ``(n_c, 2)``."""
        m = self.mjmodel
        jid = m.dof_jntid[self.controlled]
        r = m.jnt_range[jid].copy()
        r[~m.jnt_limited[jid].astype(bool)] = (-np.inf, np.inf)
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
                    excluded.append(joint_names[m.dof_jntid[dof]])
                    continue
                jt = int(m.jnt_type[m.dof_jntid[dof]])
                if jt not in scalar:
                    raise LimbctlError(f"joint {joint_names[m.dof_jntid[dof]]!r} is crossed by a muscle but is not "
                                       f"a hinge or slide; only those can be controlled in this version")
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

    # --- state ---------------------------------------------------------------------------------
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
        """Set the controlled DOFs to ``q0`` [rad] (checked against their ranges) and their dependents."""
        q0 = np.asarray(q0, dtype=float).reshape(-1)
        if q0.shape != (self.n_c,):
            raise LimbctlError(f"q0 must give the {self.n_c} controlled DOFs ({', '.join(self.controlled_names)}), "
                               f"got {q0.shape[0]} values")
        check_in_range(self, "q0", q0)
        d.qpos[self.controlled_qpos] = q0
        for dof in np.nonzero(self.dep_master >= 0)[0]:
            jq = self.mjmodel.jnt_qposadr[self.mjmodel.dof_jntid[dof]]
            x = d.qpos[self.dep_master_qpos[dof]] - self.dep_master_qpos0[dof]
            d.qpos[jq] = self.dep_qpos0[dof] + np.polyval(self.dep_poly[dof][::-1], x)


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


# --- kernels over (model arrays, data arrays) ------------------------------------------------------

@njit(cache=True, inline="always")
def muscle_terms(L, V, lengthrange, acc0, gainprm, biasprm, G, Fp):
    """``G = -mju_muscleGain``, ``F_p = -mju_muscleBias`` [N] of each muscle at length ``L`` [m] and
    velocity ``V`` [m/s] (``actuator_length/velocity``), ``(nu,)`` out (MuJoCo's muscle model)."""
    for j in range(G.shape[0]):
        lr = lengthrange.ctypes.data + 16 * j
        G[j] = -mju_muscleGain(L[j], V[j], lr, acc0[j], gainprm.ctypes.data + 80 * j)
        Fp[j] = -mju_muscleBias(L[j], lr, acc0[j], biasprm.ctypes.data + 80 * j)


@njit(cache=True, inline="always")
def controlled_terms(ma, da, controlled, dof_ctl, dep_master, dep_master_dof, slope, curv2, damp_h, damping,
                     qfrc_bias, qfrc_passive, qvel, v_c, moment, rownnz, rowadr, colind, vfull, Mv, tau_c, R_c):
    """Inverse dynamics and moment arms on the controlled DOFs at the current state.

    ``tau_c = T^T (M vfull + damp_h D vfull + qfrc_bias - qfrc_passive)`` [N m] ``(n_c,)`` out, with
    ``vfull = T v_c + curvature`` ``(nv,)`` (work); ``R_c = T^T (-actuator_moment^T)`` [m] ``(n_c, nu)``
    out. ``curv2[d]``: the coupling's second derivative ``d2q_d/dq_m2``; ``dep_master_dof[d]``: the DOF
    address of ``d``'s independent joint. ``mj_step1`` must have run for the state (``qM``,
    ``qfrc_bias``, ``qfrc_passive``, ``actuator_moment`` current). ``Mv`` ``(nv,)``: work.
    """
    nv = vfull.shape[0]
    for dof in range(nv):
        c = dof_ctl[dof]
        if c >= 0:
            vfull[dof] = v_c[c]
        elif dep_master[dof] >= 0:
            qdm = qvel[dep_master_dof[dof]]
            vfull[dof] = slope[dof] * v_c[dep_master[dof]] + curv2[dof] * qdm * qdm
        else:
            vfull[dof] = 0.0
    mj_mulM(ma, da, Mv.ctypes.data, vfull.ctypes.data)
    for c in range(tau_c.shape[0]):
        tau_c[c] = 0.0
    R_c[:, :] = 0.0
    for dof in range(nv):
        f = Mv[dof] + damp_h * damping[dof] * vfull[dof] + qfrc_bias[dof] - qfrc_passive[dof]
        c = dof_ctl[dof]
        if c >= 0:
            tau_c[c] += f
        elif dep_master[dof] >= 0:
            tau_c[dep_master[dof]] += slope[dof] * f
    for j in range(rownnz.shape[0]):
        for k in range(rowadr[j], rowadr[j] + rownnz[j]):
            dof = colind[k]
            c = dof_ctl[dof]
            if c >= 0:
                R_c[c, j] -= moment[k]
            elif dep_master[dof] >= 0:
                R_c[dep_master[dof], j] -= slope[dof] * moment[k]


@njit(cache=True, inline="always")
def dependent_curvature(qpos, dep_master, dep_master_qpos, dep_master_qpos0, dep_poly, slope, curv2):
    """``slope[d] = dq_d/dq_m`` and ``curv2[d] = d2q_d/dq_m2`` of each dependent DOF at ``qpos`` (0 elsewhere)."""
    for dof in range(slope.shape[0]):
        slope[dof] = 0.0
        curv2[dof] = 0.0
        if dep_master[dof] >= 0:
            x = qpos[dep_master_qpos[dof]] - dep_master_qpos0[dof]
            c = dep_poly[dof]
            slope[dof] = c[1] + x * (2.0 * c[2] + x * (3.0 * c[3] + x * 4.0 * c[4]))
            curv2[dof] = 2.0 * c[2] + x * (6.0 * c[3] + x * 12.0 * c[4])


STIFFNESS_EPS = 1e-6
"""Half-step of the central differences in :func:`stiffness_rows` [rad]: truncation ``O(eps^2)``
and rounding ``~1e-16 |tau| / eps`` both far below the 1e-6 relative tolerance the law reaches
the target to."""


@njit(cache=True, inline="always")
def stiffness_rows(ma, da2, qpos, qvel, qpos2, alen2, moment2, rownnz2, rowadr2, colind2, cq, dof_ctl,
                   dep_master, dep_qpos, dep_qpos0, dep_master_qpos, dep_master_qpos0, dep_poly, lengthrange, acc0,
                   gainprm, biasprm, kt, slope2, curv2, V2, G2, Fp2, krow, k0):
    """Joint stiffness affine in the next activations: ``K_c = k0_c + sum_j krow_cj a'_j`` [N m/rad]
    on each controlled DOF ``c`` with a target ``kt[c] > 0`` (rows of the others are left as they are).

    With the muscle torque ``tau_c = sum_j R_cj(q) F_j(q, qd, a)`` and ``F = F_p + G a`` (MuJoCo's
    bias and gain), the stiffness ``K = -d tau / d q`` at frozen activation (Hogan 1985, J. Dyn. Syst.
    Meas. Control 107:1; as co-activation sets it, Cruz Ruiz et al. 2014) is
    ``K_c = -sum_j (dR_cj/dq_c F_j + R_cj dF_j/dq_c)``: the geometric term of the moment arm's change
    and the muscles' own ``R (dF/dl) R``, both affine in ``a``. Here
    ``krow_cj = -d(R_cj G_j)/dq_c`` and ``k0_c = -d(sum_j R_cj F_p,j)/dq_c`` by central differences
    (:data:`STIFFNESS_EPS`) of MuJoCo's own moment arms and muscle curves: ``qpos2`` is set to ``qpos``
    with ``q_c`` moved (its equality-coupled dependents moved along their couplings), and MuJoCo's
    position stages (``mj_kinematics``, ``mj_comPos``, ``mj_tendon``, ``mj_transmission``) run on
    the scratch data ``da2`` (whose ``qpos``, ``actuator_length`` and sparse moment are ``qpos2``,
    ``alen2``, ``moment2``...). The velocity is held: ``V = -R^T qd`` at the moved pose. The DOF
    moved is the controlled one; cross terms ``d tau_c / d q_c'`` are not formed.
    ``dep_qpos[d]``: ``qpos`` address of dependent DOF ``d``. ``slope2, curv2, V2, G2, Fp2``: work.
    """
    n_c = kt.shape[0]
    nu = G2.shape[0]
    eps = STIFFNESS_EPS
    for c in range(n_c):
        if not kt[c] > 0.0:
            continue
        for j in range(nu):
            krow[c, j] = 0.0
        k0[c] = 0.0
        for side in range(2):
            sgn = 1.0 if side == 0 else -1.0
            for i in range(qpos.shape[0]):
                qpos2[i] = qpos[i]
            qpos2[cq[c]] = qpos[cq[c]] + sgn * eps
            dependent_curvature(qpos2, dep_master, dep_master_qpos, dep_master_qpos0, dep_poly, slope2, curv2)
            for dof in range(dep_master.shape[0]):
                if dep_master[dof] == c:
                    x = qpos2[dep_master_qpos[dof]] - dep_master_qpos0[dof]
                    p = dep_poly[dof]
                    qpos2[dep_qpos[dof]] = dep_qpos0[dof] + p[0] + x * (p[1] + x * (p[2] + x * (p[3] + x * p[4])))
            mj_kinematics(ma, da2)
            mj_comPos(ma, da2)
            mj_tendon(ma, da2)
            mj_transmission(ma, da2)
            for j in range(nu):  # actuator velocity at the moved pose, qd held (MuJoCo: moment . qvel)
                acc = 0.0
                for k in range(rowadr2[j], rowadr2[j] + rownnz2[j]):
                    acc += moment2[k] * qvel[colind2[k]]
                V2[j] = acc
            muscle_terms(alen2, V2, lengthrange, acc0, gainprm, biasprm, G2, Fp2)
            w = -sgn / (2.0 * eps)
            for j in range(nu):
                r = 0.0  # R_cj = -(dl_j/dq_c + sum of coupled dependents' slope dl_j/dq_d)
                for k in range(rowadr2[j], rowadr2[j] + rownnz2[j]):
                    dof = colind2[k]
                    if dof_ctl[dof] == c:
                        r -= moment2[k]
                    elif dep_master[dof] == c:
                        r -= slope2[dof] * moment2[k]
                krow[c, j] += w * r * G2[j]
                k0[c] += w * r * Fp2[j]


# --- activation over one control period ------------------------------------------------------------

@njit(cache=True, inline="always")
def _sigmoid(x):
    """MuJoCo's ``mju_sigmoid``: the quintic smoothstep ``x^3 (6x^2 - 15x + 10)`` on [0, 1]."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@njit(cache=True, inline="always")
def activation_rate(u, a, tau_a, tau_d, smooth):
    """``da/dt`` [1/s] of MuJoCo's ``mju_muscleDynamics`` (Millard et al. 2013) for a clamped control ``u``."""
    ac = min(max(a, 0.0), 1.0)
    ta = tau_a * (0.5 + 1.5 * ac)
    td = tau_d / (0.5 + 1.5 * ac)
    du = u - a
    if smooth < MJ_MINVAL:
        tau = ta if du > 0.0 else td
    else:
        tau = td + (ta - td) * _sigmoid(du / smooth + 0.5)
    return du / max(MJ_MINVAL, tau)


@njit(cache=True, inline="always")
def activation_after(a, e, h, n_sub, tau_a, tau_d, smooth, limited, lo, hi):
    """The activation after ``n_sub`` Euler timesteps ``h`` [s] with excitation ``e`` held (MuJoCo's
    ``ctrl``, already within ``ctrlrange``): ``a += h da/dt``, clamped to ``[lo, hi]`` if ``limited``."""
    u = min(max(e, 0.0), 1.0)
    for _ in range(n_sub):
        a = a + h * activation_rate(u, a, tau_a, tau_d, smooth)
        if limited:
            a = min(max(a, lo), hi)
    return a


@njit(cache=True, inline="always")
def activation_bounds(act, act_adr, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, limited, act_lo, act_hi,
                      lo, hi, a_now):
    """Box ``lo <= a' <= hi`` ``(nu,)`` out on the activations after one control period of ``n_sub``
    timesteps: the activations that ``e_lo`` and ``e_hi`` would reach (the map is increasing in
    ``e``). ``a_now`` ``(nu,)`` out: the current activations."""
    for j in range(lo.shape[0]):
        a = act[act_adr[j]]
        a_now[j] = a
        lo[j] = activation_after(a, e_lo[j], h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                 act_hi[j])
        hi[j] = activation_after(a, e_hi[j], h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                 act_hi[j])


@njit(cache=True, inline="always")
def excitation_for(a_next, a_now, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, limited, act_lo, act_hi, e):
    """Invert :func:`activation_after`: the excitation ``e`` ``(nu,)`` out that brings ``a_now`` to
    ``a_next`` in ``n_sub`` timesteps ``h``, within ``[e_lo, e_hi]``.

    One hard-switching Euler step (``n_sub == 1``, no smoothing) is inverted in closed form:
    ``e = a + (a' - a) tau / h`` with ``tau`` the activation (``a' > a``) or deactivation constant
    at ``a``. Otherwise the increasing map is solved by the Illinois variant of regula falsi
    (Dowell & Jarratt 1971) on the bracket ``[e_lo, e_hi]``, from the one-step closed form over
    ``n_sub h`` as the first guess, to ``|a_n(e) - a'| <= 1e-14`` (or a bracket of 1e-15).
    """
    for j in range(e.shape[0]):
        a = a_now[j]
        target = a_next[j]
        ac = min(max(a, 0.0), 1.0)
        if target > a:
            tau = tau_a[j] * (0.5 + 1.5 * ac)
        else:
            tau = tau_d[j] / (0.5 + 1.5 * ac)
        if n_sub == 1 and smooth[j] < MJ_MINVAL:
            x = a + (target - a) * max(MJ_MINVAL, tau) / h
        else:
            x0, x1 = e_lo[j], e_hi[j]
            f0 = activation_after(a, x0, h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                  act_hi[j]) - target
            f1 = activation_after(a, x1, h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                  act_hi[j]) - target
            if f0 >= 0.0:
                x = x0
            elif f1 <= 0.0:
                x = x1
            else:
                x = a + (target - a) * max(MJ_MINVAL, tau) / (n_sub * h)  # first guess
                if not (x0 < x < x1):
                    x = x0 - f0 * (x1 - x0) / (f1 - f0)
                side = 0
                for _ in range(100):
                    f = activation_after(a, x, h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                         act_hi[j]) - target
                    if abs(f) <= 1e-14:
                        break
                    if f < 0.0:
                        x0, f0 = x, f
                        if side == -1:
                            f1 *= 0.5
                        side = -1
                    else:
                        x1, f1 = x, f
                        if side == 1:
                            f0 *= 0.5
                        side = 1
                    if x1 - x0 <= 1e-15:
                        break
                    x = x0 - f0 * (x1 - x0) / (f1 - f0)
        e[j] = min(max(x, e_lo[j]), e_hi[j])


# --- Python-level evaluation (tests, inspection) ------------------------------------------------------

@dataclass(frozen=True)
class Terms:
    """What the law needs at one state, on the controlled DOFs.

    Attributes
    ----------
    tau : ndarray ``(n_c,)``
        Joint torque [N m] giving acceleration ``v`` (inverse dynamics).
    R : ndarray ``(n_c, nu)``
        Moment arms [m], ``r = -dl/dq``.
    G : ndarray ``(nu,)``
        Muscle force per unit activation [N].
    Fp : ndarray ``(nu,)``
        Passive muscle force [N].
    """

    tau: np.ndarray
    R: np.ndarray
    G: np.ndarray
    Fp: np.ndarray


class Work:
    """Scratch arrays of the kernels for one model (allocated once; no state kept between calls)."""

    def __init__(self, model: MuJoCoModel):
        nv, nu, n_c = model.mjmodel.nv, model.nu, model.n_c
        self.vfull = np.zeros(nv)
        self.Mv = np.zeros(nv)
        self.slope = np.zeros(nv)
        self.curv2 = np.zeros(nv)
        self.dep_master_dof = np.where(
            model.dep_master >= 0, model.controlled[np.maximum(model.dep_master, 0)], 0).astype(np.int64)
        self.tau = np.zeros(n_c)
        self.R = np.zeros((n_c, nu))
        self.G = np.zeros(nu)
        self.Fp = np.zeros(nu)


def evaluate(model: MuJoCoModel, d: mujoco.MjData, v, work: Work | None = None) -> Terms:
    """:class:`Terms` at the state ``d`` (``mj_step1`` has run) for controlled accelerations ``v`` [rad/s^2]."""
    w = work or Work(model)
    m = model.mjmodel
    v = np.ascontiguousarray(np.broadcast_to(np.asarray(v, float), (model.n_c,)))
    dependent_curvature(d.qpos, model.dep_master, model.dep_master_qpos, model.dep_master_qpos0, model.dep_poly,
                        w.slope, w.curv2)
    controlled_terms(m._address, d._address, model.controlled, model.dof_ctl, model.dep_master, w.dep_master_dof,
                     w.slope, w.curv2, model.damp_h, model.damping, d.qfrc_bias, d.qfrc_passive, d.qvel, v,
                     d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind, w.vfull, w.Mv, w.tau, w.R)
    muscle_terms(d.actuator_length, d.actuator_velocity, model.lengthrange, model.acc0, model.gainprm,
                 model.biasprm, w.G, w.Fp)
    return Terms(w.tau.copy(), w.R.copy(), w.G.copy(), w.Fp.copy())


# --- a per-joint view for the paper's controller ------------------------------------------------

class JointPlant:
    """A :class:`MuJoCoModel` and its state behind :class:`limbctl.plants.plant.Plant`: each muscle
    on one controlled joint, for limbctl's per-joint controller
    (:class:`~limbctl.control.controller.FeedbackLinearizingController`) and
    :func:`limbctl.simulation.simulate` (the bench's "limbctl's Python controller over MuJoCo's
    muscles"). Everything is read through the model's kernels (:func:`evaluate`,
    :func:`muscle_terms`); :class:`limbctl.control.law.MuscleLoop` is the general way to drive it.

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
        R = evaluate(model, self.data, np.zeros(model.n_c), self._work).R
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
        return self.data.qpos[self.model.controlled_qpos]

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
        return evaluate(self.model, self.data, np.zeros(self.model.n_c), self._work).R

    def muscle_gains(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        if q is not None or qd is not None or anchors is not None:
            raise LimbctlError("MuJoCo's native muscles are evaluated at the simulated state only; "
                               "linearization 'planned' needs limbctl's own muscles (SkeletonPlant, ElbowPlant)")
        mdl, d, w = self.model, self.data, self._work
        muscle_terms(d.actuator_length, d.actuator_velocity, mdl.lengthrange, mdl.acc0, mdl.gainprm, mdl.biasprm,
                     w.G, w.Fp)
        return w.G.copy(), w.Fp.copy()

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
        n_sub = int(round(dt / mdl.timestep))
        if n_sub < 1 or abs(n_sub * mdl.timestep - dt) > 1e-9 * dt:
            raise LimbctlError(f"dt must be a whole multiple (>= 1) of the model timestep {mdl.timestep:g} s, "
                               f"got {dt!r}")
        d.ctrl[:] = excitation
        d.qfrc_applied[:] = 0.0
        if external_torque is not None:
            d.qfrc_applied[mdl.controlled] = external_torque
        for _ in range(n_sub):
            mujoco.mj_step2(m, d)
            mujoco.mj_step1(m, d)
