"""Any MuJoCo muscle model live: the simulation state ``limbctl serve --model`` steps, pushes and reads.

The general core: :class:`limbctl.loop.muscle_loop.MuscleLoop` on a
:class:`limbctl.plants.mujoco_model.MuJoCoModel` (static optimization over MuJoCo's own
muscles, Cruz Ruiz, Pontonnier & Dumont 2014 eqs. 3-5 generalized to many muscles per DOF),
stepped compiled by :meth:`MuscleLoop.advance` one chunk of reference rows per
:meth:`LiveModel.step`. The reference is the motion's minimum-jerk schedule tabulated once per
pass (:class:`limbctl.reference.motion.TabulatedReference`, as ``animate --model`` does), so a
live run with no pushes is ``animate --model``'s run period for period; after a pass and
:data:`LOOP_PAUSE` the motion starts again from where the reference ended. Pushes are
``xfrc_applied`` rows (force [N], world frame, at the body's centre of mass) over whole periods.

What the law has, and what it does not: MuJoCo muscles are allocated by static optimization
(least ``sum w a^2``) with an optional target joint stiffness per controlled DOF
(:attr:`limbctl.loop.muscle_loop.LoopState.stiffness`, an added equality row reached by co-activation
in the torque's null space), which the page's stiffness slider sets (:meth:`LiveModel.set_stiffness`,
on :attr:`LiveModel.group_choices`: all controlled DOFs, or one by its joint name); a target out of
reach is flagged per DOF in every frame (:attr:`ModelFrame.unreachable`). The law has no
co-contraction term for them, and the linearization choice of :class:`limbctl.loop.muscle_loop.LawParams`
applies to Hill pairs only: those two commands are refused with that reason, not mapped onto
something else.

The scene (:func:`describe_muscle_model`) draws the model as MuJoCo's default viewer shows it
(geom groups 0-2): primitive geoms, and mesh geoms from MuJoCo's compiled ``mesh_vert`` /
``mesh_face``, decimated by vertex clustering (Rossignac & Borrel 1993) on a
:data:`MESH_CELL` grid and quantized to int16, sent once at connect; each muscle as its
tendon's path (MuJoCo's ``wrap_xpos`` after the position stage) coloured by activation, sent
every frame (:func:`limbctl.serve.protocol.encode_model_frame`).
"""

from __future__ import annotations

import base64
import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from limbctl.control.controller import Linearization
from limbctl.control.law import ST_EXACT
from limbctl.loop.muscle_loop import ControlPeriod, LawParams, MuscleLoop
from limbctl.errors import LimbctlError
from limbctl.perturbations import check_push_body, push_bodies
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel
from limbctl.serve.live import GEOM_TYPES, LOOP_PAUSE, STIFFNESS_MAX, Group
from limbctl.serve.protocol import POINT_STEP
from limbctl.reference.motion import TabulatedReference, load_model_motion, is_motion_file, shipped_motions


MESH_CELL = 0.004
"""Grid cell of the mesh decimation [m]: vertices within one cell merge (vertex clustering). 4 mm keeps a
bone's shape at the page's scale and halves MyoSuite's meshes (elbow model: 84 698 -> 18 401 vertices)."""


VISIBLE_GROUPS = 3
"""Geom groups ``0 .. VISIBLE_GROUPS-1`` are drawn (MuJoCo's viewer shows groups 0, 1, 2 by default;
MyoSuite puts wrapping surfaces and collision shells in 3 and 4)."""

FORCE_PER_KG = 250.0
"""Bound on a push per kilogram of the model's moving mass [N/kg] (:attr:`LiveModel.force_max`; the
avatar's 5000 N is about 70 N/kg of its 73 kg). Measured, 0.2 s pushes: ``myo:elbow_1dof6muscles``
(1.53 kg forearm and hand, bound 380 N) is thrown 96 deg off its reference against its joint limit
and recovers; it diverges only at 1e10 N. ``myo:arm`` (4.6 kg, bound 1160 N) on ``thirdmc_r``: 130 deg
off, recovered; 1e6 N diverges it."""

REFUSED_COCONTRACTION = ("co-contraction: not available for MuJoCo muscle models: the law's static optimization "
                         "over them (least sum of squared activations, control/law.py) has no co-contraction term; "
                         "set a target stiffness instead, which it reaches by co-activating the muscles")
REFUSED_LINEARIZATION = ("linearization: not available for MuJoCo muscle models: where the muscles are inverted "
                         "(measured or planned) is a choice of limbctl's Hill pairs only")

_GEOM_TYPES = {**GEOM_TYPES, int(mujoco.mjtGeom.mjGEOM_MESH): "mesh"}


@dataclass(frozen=True)
class ModelFrame:
    """What the page shows of one instant of a :class:`LiveModel` (arrays are copies).

    Attributes
    ----------
    t : float
        Simulated time [s].
    body_pose, ghost_pose : (nb, 7)
        World position [m] and quaternion (w, x, y, z) of each moving body (:attr:`LiveModel.moving`), of the
        state and of the reference pose (the ghost).
    activation, excitation : (nu,) [-], per muscle.
    error : (n_c,) tracking error ``q - q_ref`` of the controlled DOFs [rad] (a ball joint's three: ``log(q_ref^-1 q)``,
        :meth:`MuJoCoModel.controlled_errors`).
    saturated : (nu,) bool: the muscle's excitation is at its upper bound.
    infeasible : bool
        The last period's allocation could not give the torque asked for.
    points : (P, 3) the tendon paths' points [m], world frame, strand after strand.
    counts : (S,) points of each strand (:func:`strands`).
    pushing : bool
    origin : (3,) the scene's ``point_origin`` [m] (the frame's points are sent relative to it).
    unreachable : (n_c,) bool: the DOF's target stiffness (:meth:`LiveModel.set_stiffness`) was out of
        reach in the last period (:attr:`limbctl.loop.record.LoopResult.stiffness_unreachable`).
    """

    t: float
    body_pose: np.ndarray
    ghost_pose: np.ndarray
    activation: np.ndarray
    excitation: np.ndarray
    error: np.ndarray
    saturated: np.ndarray
    infeasible: bool
    points: np.ndarray
    counts: np.ndarray
    pushing: bool
    origin: tuple = (0.0, 0.0, 0.0)
    unreachable: np.ndarray | None = None


def moving_bodies(m: mujoco.MjModel) -> np.ndarray:
    """Indices (from 0 at MuJoCo's body 1) of the bodies that can move: not welded to the world, or mocap."""
    b = np.arange(1, m.nbody)
    return (b[(m.body_weldid[1:] != 0) | (m.body_mocapid[1:] >= 0)] - 1).astype(int)


def strands(m: mujoco.MjModel) -> tuple[np.ndarray, int]:
    """The drawable pieces of the tendons' paths: ``(tendon of each strand, most points)``.

    A spatial tendon's path is MuJoCo's ``wrap_xpos[ten_wrapadr : ten_wrapadr + ten_wrapnum]``; a pulley
    (``wrap_obj == -2``) ends one strand and starts the next (MuJoCo's viewer draws no segment across
    it). Fixed tendons have no path. ``most points``: an upper bound on the points of all strands (a
    site gives one, a wrapping geom up to two beside its sites).
    """
    ten = []
    most = 0
    for i in range(m.ntendon):
        if m.tendon_num[i] == 0 or m.wrap_type[m.tendon_adr[i]] == mujoco.mjtWrap.mjWRAP_JOINT:
            continue
        ten.append(i)
        for w in range(m.tendon_adr[i], m.tendon_adr[i] + m.tendon_num[i]):
            t = m.wrap_type[w]
            if t == mujoco.mjtWrap.mjWRAP_PULLEY:
                ten.append(i)
            most += 2 if t in (mujoco.mjtWrap.mjWRAP_SPHERE, mujoco.mjtWrap.mjWRAP_CYLINDER) else 1
    return np.array(ten, int), most


def tendon_paths(m: mujoco.MjModel, d: mujoco.MjData, tendons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(P, 3)`` [m] and per-strand counts ``(len(tendons),)`` of the tendons' paths now
    (``mj_fwdPosition`` current); ``tendons``: :func:`strands`' first array (a tendon's strands consecutive)."""
    pts, counts = [], []
    last = -1
    wobj, wxp = d.wrap_obj.reshape(-1), d.wrap_xpos.reshape(-1, 3)  # (2 nwrap,) and (2 nwrap, 3) in C
    for i in tendons:
        if i == last:  # the strands of one tendon were emitted with its first
            continue
        last = i
        a, n = int(d.ten_wrapadr[i]), int(d.ten_wrapnum[i])
        obj, xp = wobj[a:a + n], wxp[a:a + n]
        start = 0
        for c in list(np.nonzero(obj == -2)[0]) + [n]:
            counts.append(c - start)
            pts.append(xp[start:c])
            start = c + 1
    return (np.concatenate(pts) if pts else np.zeros((0, 3))), np.asarray(counts, int)


def _cluster(v: np.ndarray, f: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering (Rossignac & Borrel 1993): vertices in one ``cell`` grid cell merge to their mean;
    faces that collapse are dropped."""
    if cell <= 0 or v.shape[0] == 0:
        return v, f
    key = np.floor(v / cell).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    cnt = np.bincount(inv)
    nv = np.stack([np.bincount(inv, v[:, k]) / cnt for k in range(3)], axis=1)
    ff = inv[f]
    ok = (ff[:, 0] != ff[:, 1]) & (ff[:, 1] != ff[:, 2]) & (ff[:, 0] != ff[:, 2])
    return nv, ff[ok]


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def encode_mesh(v: np.ndarray, f: np.ndarray) -> dict:
    """A mesh for the page: vertices int16 over their bounding box (``offset + q * scale`` [m]), faces
    uint16 (uint32 beyond 65 535 vertices), both base64, little-endian."""
    lo, hi = v.min(axis=0), v.max(axis=0)
    scale = np.maximum(hi - lo, 1e-9) / 65535.0
    q = (np.rint((v - lo) / scale) - 32768).astype("<i2")
    big = v.shape[0] > 65535
    return {"offset": (lo + 32768 * scale).tolist(), "scale": scale.tolist(), "vert": _b64(q),
            "face": _b64(f.astype("<u4" if big else "<u2")), "index": "u32" if big else "u16"}


def describe_muscle_model(m: mujoco.MjModel, d: mujoco.MjData, mesh_cell: float = MESH_CELL) -> dict:
    """The static scene of any MuJoCo model, for ``scene.js``.

    The fields of :func:`limbctl.serve.live.describe_model` (``bodies``, ``geoms`` in the body frame,
    ``markers``: none here), and: ``moving`` (the bodies a frame carries, :func:`moving_bodies`),
    ``pose0`` (every body's world pose in ``d``), ``meshes`` (:func:`encode_mesh`; a geom of type
    ``mesh`` names one by ``mesh``), ``strands`` (the tendon paths a frame carries: the muscle each
    is coloured by, or -1, and its width [m]), ``max_points``, ``point_origin`` / ``point_step`` [m]
    (a frame's int16 points are ``origin + step * p``), and ``camera`` (target [m], distance [m]).
    """
    geoms, meshes, mesh_of = [], [], {}
    for i in range(m.ngeom):
        t = _GEOM_TYPES.get(int(m.geom_type[i]))
        if t is None or m.geom_group[i] >= VISIBLE_GROUPS:
            continue
        mat = int(m.geom_matid[i])
        rgba = m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[i]
        if rgba[3] <= 0:
            continue
        g = {"body": int(m.geom_bodyid[i]) - 1, "type": t, "size": m.geom_size[i].round(5).tolist(),
             "pos": m.geom_pos[i].round(5).tolist(), "quat": m.geom_quat[i].round(6).tolist(),
             "rgba": np.asarray(rgba).round(3).tolist()}
        if t == "mesh":
            k = int(m.geom_dataid[i])
            if k not in mesh_of:
                a, n = m.mesh_vertadr[k], m.mesh_vertnum[k]
                fa, fn = m.mesh_faceadr[k], m.mesh_facenum[k]
                v, f = _cluster(np.asarray(m.mesh_vert[a:a + n], float), np.asarray(m.mesh_face[fa:fa + fn]),
                                mesh_cell)
                if f.shape[0] == 0:
                    continue
                mesh_of[k] = len(meshes)
                meshes.append(encode_mesh(v, f))
            g["mesh"] = mesh_of[k]
        geoms.append(g)
    ten, most = strands(m)
    act_of = {}
    for j in range(m.nu):
        if m.actuator_trntype[j] == mujoco.mjtTrn.mjTRN_TENDON:
            act_of[int(m.actuator_trnid[j, 0])] = j
    mov = moving_bodies(m)
    pose0 = np.hstack([d.xpos[1:], d.xquat[1:]])
    # the camera frames the moving bodies and their parents (the elbow and the upper arm it hangs from)
    near = set((1 + mov).tolist()) | {int(m.body_parentid[b]) for b in 1 + mov}
    gs = [i for i in range(m.ngeom) if int(m.geom_bodyid[i]) in near and m.geom_group[i] < VISIBLE_GROUPS]
    if gs:
        r = m.geom_rbound[gs][:, None]
        lo, hi = (d.geom_xpos[gs] - r).min(axis=0), (d.geom_xpos[gs] + r).max(axis=0)
    else:
        lo, hi = d.xpos[1:].min(axis=0), d.xpos[1:].max(axis=0)
    target = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2
    return {"kind": "model", "bodies": [m.body(i).name for i in range(1, m.nbody)], "geoms": geoms,
            "markers": [], "moving": mov.tolist(), "pose0": pose0.round(6).tolist(), "meshes": meshes,
            "strands": [{"muscle": act_of.get(int(i), -1), "width": float(m.tendon_width[i])} for i in ten],
            "max_points": int(most), "point_origin": list(point_origin(m)),
            "point_step": POINT_STEP,
            "camera": {"target": target.round(4).tolist(), "dist": round(max(0.3, 2.6 * radius), 3)}}


def point_origin(m: mujoco.MjModel) -> tuple:
    """The origin of a frame's path points [m]: MuJoCo's ``stat.center``, rounded to 0.1 mm."""
    return tuple(np.asarray(m.stat.center, float).round(4).tolist())


def crossing(model: MuJoCoModel, d: mujoco.MjData) -> list[list[int]]:
    """Per controlled DOF, the muscles crossing it: a nonzero moment arm on it (or on a DOF an equality
    couples to it) at ``qpos0``, at mid-range or in the state ``d`` (as :meth:`MuJoCoModel.from_mjmodel`
    decides which DOFs muscles cross)."""
    m = model.mjmodel
    w = mujoco.MjData(m)
    mid = m.qpos0.copy()
    for j in range(m.njnt):
        if m.jnt_limited[j] and m.jnt_type[j] in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            mid[m.jnt_qposadr[j]] = m.jnt_range[j].mean()
    hit = np.zeros((m.nu, m.nv), bool)
    for qpos in (m.qpos0, mid, d.qpos):
        w.qpos[:] = qpos
        mujoco.mj_forward(m, w)
        mom = np.zeros((m.nu, m.nv))
        mujoco.mju_sparse2dense(mom, w.actuator_moment, w.moment_rownnz, w.moment_rowadr, w.moment_colind)
        hit |= np.abs(mom) > 0
    out = []
    for c, dof in enumerate(model.controlled):
        cols = [int(dof)] + [int(x) for x in np.nonzero(np.asarray(model.dep_master) == c)[0]]
        out.append(np.nonzero(hit[:, cols].any(axis=1))[0].tolist())
    return out


class LiveModel:
    """A MuJoCo muscle model under the core loop, stepped on demand; not thread-safe (one owner thread).

    The interface :class:`limbctl.serve.server.Runner` uses of :class:`limbctl.serve.live.LiveAvatar`:
    :meth:`frame`, :meth:`step`, :meth:`push`, :meth:`reset`, :meth:`set_motion`, the tuning setters
    (:meth:`set_stiffness`; co-contraction and linearization refused, see the module docstring),
    :attr:`time`, :meth:`deviation_deg`, :meth:`describe`.

    Parameters
    ----------
    model : str
        ``myo:NAME`` or an MJCF file (:func:`limbctl.plants.mujoco_model.load_mjmodel`).
    motion : str, optional
        A shipped model motion (``myo_elbow``, ``myo_arm``) or a motion TOML file naming the model's
        joints (:func:`limbctl.reference.motion.load_model_motion`); default the first shipped one that fits.
    omega_n : float
        Closed-loop poles [rad/s] (:class:`limbctl.loop.muscle_loop.LawParams`).
    dt : float, optional
        Control period [s], a whole multiple of the model's timestep (default the timestep).
    loop : bool
        Start the motion again :data:`LOOP_PAUSE` after its last pose.
    """

    def __init__(self, model: str, motion: str | None = None, omega_n: float = 20.0, dt: float | None = None,
                 loop: bool = True):
        self.spec = model
        mj = load_mjmodel(model)
        self._mj = mj
        self._full = MuJoCoModel.from_mjmodel(mj)
        self.omega_n = omega_n
        self._params = LawParams(omega_n=omega_n, dt=dt if dt is not None else self._full.timestep)
        self.period = ControlPeriod.of(self._full, self._params)
        """The loops' period, validated once (whole timesteps, stable at ``omega_n``): every motion's loop
        takes it, and the motions' times are rounded to its ``dt``."""
        self.loop = loop
        fits = []
        for name in shipped_motions(model_motions=True):
            try:
                load_model_motion(name, self._full, self.dt)
            except LimbctlError:
                continue
            fits.append(name)
        if motion is None:
            if not fits:
                raise LimbctlError(f"--motion is required with --model {model}: no shipped motion fits it (a motion "
                                   "TOML naming its joints; `limbctl model MODEL` lists them)")
            motion = fits[0]
        self.motions = tuple(fits) + (() if motion in fits else (motion,))
        if not is_motion_file(motion) and motion not in fits:
            load_model_motion(motion, self._full, self.dt)  # says why it does not fit, in one line
        self._take_model(self._full.mjmodel)
        self._load(motion)
        self.reset()

    def _take_model(self, m: mujoco.MjModel) -> None:
        """What the page draws and pushes of the model ``m`` (this class's and :class:`~limbctl.serve.live_track.
        LiveTrack`'s): the ghost's data, the moving bodies, the push's bodies and bound, the muscles' tendon paths,
        the points' origin; the page's stiffness targets, none yet."""
        self._ghost = mujoco.MjData(m)
        self.moving = moving_bodies(m)
        self.push_bodies, self.welded_bodies = push_bodies(m)
        """The bodies a push may act on, and those welded to the world, refused with the reason."""
        self._tendons = strands(m)[0]
        longest = int(2 * m.tendon_num[self._tendons].max()) if self._tendons.size else 0
        if longest > 255:  # a site gives one path point, a wrapping geom up to two; a frame counts them in a byte
            raise LimbctlError(f"model: a muscle's tendon path may have up to {longest} points; the live page "
                               "draws at most 255 per path")
        self._origin = point_origin(m)
        self._user_k: dict[str, float] = {}
        """The page's target stiffness per joint name [N m/rad] (kept across resets and motion switches)."""
        mass = float(np.sum(m.body_mass[1 + self.moving])) if self.moving.size else 0.0
        self.force_max = max(1.0, round(FORCE_PER_KG * mass, -1))
        """Bound on a push's magnitude [N]: :data:`FORCE_PER_KG` times the moving mass."""
        self._scene = None

    # --- the motion --------------------------------------------------------------------
    def _load(self, name: str) -> None:
        mm = load_model_motion(name, self._full, self.dt)
        if mm.control == self._full.controlled_names:
            model = self._full
        else:
            model = MuJoCoModel.from_mjmodel(self._mj, control=mm.control)
        self.model = model
        self.mm = mm
        self.motion_id = name
        self.joint_names = model.dof_names
        """A name per controlled DOF (:attr:`MuJoCoModel.dof_names`: a ball joint's three ``NAME:x/y/z``)."""
        self.muscle_names = model.muscle_names
        self.mloop = MuscleLoop(model, self._params, self.period)
        self._n_pass = int(round((mm.motion.one_pass_duration() + (LOOP_PAUSE if self.loop else 0.0)) / self.dt))

    def _table(self, start=None) -> np.ndarray:
        """One pass of the motion (from ``start`` [rad], default its own), ``(n_pass + 1, 3, n_c)``, checked."""
        mo = self.mm.motion if start is None else replace(self.mm.motion, start=np.asarray(start, float).copy())
        tab = TabulatedReference(mo, self.dt, self._n_pass).table
        return self.mloop.reference_rows(tab[:, 0], tab[:, 1], tab[:, 2])

    def _start_data(self) -> mujoco.MjData:
        """The motion's start at rest with the activations that hold it (as ``animate --model`` starts)."""
        model, m = self.model, self.model.mjmodel
        d = mujoco.MjData(m)
        model.set_pose(d, self.mm.motion.start)
        for jn, q in self.mm.initial.items():
            d.qpos[model.joint(jn).qpos] = q
        mujoco.mj_forward(m, d)
        mujoco.mj_step1(m, d)
        d.act[model.act_adr] = self.mloop.holding_activation(d)[0]
        return d

    # --- reading -------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """The loop's control period [s] (:attr:`period`)."""
        return self.period.dt

    @property
    def time(self) -> float:
        """Simulated time [s]."""
        return self.state.period_index * self.dt

    @property
    def q(self) -> np.ndarray:
        """Controlled DOFs now [rad] (a ball joint's three: its rotation vector, :meth:`MuJoCoModel.controlled_positions`)."""
        return self.model.controlled_positions(self.state.data.qpos)

    @property
    def q_ref(self) -> np.ndarray:
        """Their reference now [rad]."""
        return self._ref[min(self._kp, self._ref.shape[0] - 1), 0].copy()

    @property
    def cocontraction(self) -> np.ndarray:
        """Always zeros: the law has no co-contraction term for MuJoCo's muscles."""
        return np.zeros(self.model.n_c)

    @property
    def stiffness(self) -> np.ndarray:
        """Target joint stiffness of each controlled DOF [N m/rad] (0: off), as the law gets it."""
        return self.state.stiffness.copy()

    @property
    def stiffness_unreachable(self) -> np.ndarray:
        """Per controlled DOF: its target stiffness was out of reach in the last period stepped."""
        return self._unreach.copy()

    @property
    def group_choices(self) -> tuple[str, ...]:
        """The joint groups :meth:`set_stiffness` takes: ``"all"`` (every controlled hinge and slide), then each
        of them by its joint name (a model has no arms and legs to group by; a ball joint takes no stiffness,
        :meth:`MuscleLoop.set_stiffness`)."""
        return (Group.ALL.value,) + tuple(j for j in self.joint_names if j != Group.ALL.value and j in self._stiff)

    @property
    def _stiff(self) -> frozenset:
        """The controlled DOFs a stiffness target applies to: all but ball joints'."""
        return frozenset(jn for jn, j in zip(self.joint_names, self.model.controlled_names) if jn == j)

    @property
    def linearization(self) -> Linearization:
        return Linearization.MEASURED

    def deviation_deg(self) -> float:
        """Largest controlled joint deviation from the reference now [deg] (a ball joint's: the angle of its
        error on SO(3), :meth:`MuJoCoModel.joint_errors`)."""
        return float(np.max(np.abs(self.model.joint_errors(self.q, self.q_ref))))

    def frame(self) -> ModelFrame:
        """The instant the page shows (see :class:`ModelFrame`)."""
        model, m, d = self.model, self.model.mjmodel, self.state.data
        g = self._ghost
        g.qpos[:] = d.qpos
        model.set_pose(g, np.clip(self.q_ref, *model.controlled_range.T))
        mujoco.mj_kinematics(m, g)
        b = 1 + self.moving
        pts, counts = tendon_paths(m, d, self._tendons)
        e = self._excitation
        return ModelFrame(
            t=self.time, body_pose=np.hstack([d.xpos[b], d.xquat[b]]), ghost_pose=np.hstack([g.xpos[b], g.xquat[b]]),
            activation=d.act[model.act_adr].copy(), excitation=e.copy(),
            error=model.controlled_errors(self.q, self.q_ref),
            saturated=e >= model.e_hi - 1e-9, infeasible=self._status != ST_EXACT, points=pts, counts=counts,
            pushing=self.state.period_index < self._push[1], origin=self._origin, unreachable=self._unreach.copy())

    # --- stepping ------------------------------------------------------------------
    def step(self, n_periods: int = 1) -> None:
        """Advance ``n_periods`` control periods: :meth:`MuscleLoop.advance` (compiled) on the motion's rows.

        Raises :class:`limbctl.errors.SimulationDiverged` (time and state); the state is then unusable
        until :meth:`reset`.
        """
        n = int(n_periods)
        self._trace = []
        while n > 0:
            if self._kp >= self._n_pass:
                if not self.loop:
                    return
                self._ref = self._table(self._ref[-1, 0])
                self._kp = 0
            c = min(n, self._n_pass - self._kp)
            rows = self._ref[self._kp:self._kp + c]
            chunk = self.mloop.advance(self.state, rows, xfrc=self._push_rows(c), compiled=True, check=False)
            self._excitation = chunk.excitation[-1].copy()
            self._status = int(chunk.status[-1])
            self._unreach = np.asarray(chunk.stiffness_unreachable[-1], bool).copy()
            self._trace.append((chunk.time, np.max(np.abs(self.model.joint_errors(chunk.position, chunk.q_ref)),
                                                   axis=1)))
            self._kp += c
            n -= c

    def trace(self) -> tuple[np.ndarray, np.ndarray]:
        """Times [s] and largest controlled joint deviation from the reference [deg] at the start of each
        period of the last :meth:`step` (empty after :meth:`reset`), as :meth:`LiveAvatar.trace`."""
        if not self._trace:
            return np.zeros(0), np.zeros(0)
        return np.concatenate([t for t, _ in self._trace]), np.concatenate([d for _, d in self._trace])

    def _push_rows(self, n: int):
        k0, k1 = self.state.period_index, self.state.period_index + n
        p0, p1 = self._push
        if p1 <= k0 or p0 >= k1:
            return None
        rows = np.zeros((n, self.model.mjmodel.nbody, 6))
        rows[max(p0, k0) - k0:min(p1, k1) - k0, self._push_body, :3] = self._push_force
        return rows

    def push(self, body: str, force_N, duration_s: float) -> None:
        """A force [N] (world frame, ``(3,)``) on ``body`` from now for ``duration_s`` [s] (whole periods)."""
        check_push_body(body, self.push_bodies, self.welded_bodies)
        f = np.asarray(force_N, float).reshape(3)
        n = max(1, int(round(duration_s / self.dt)))
        self._push = (self.state.period_index, self.state.period_index + n)
        self._push_body = mujoco.mj_name2id(self.model.mjmodel, mujoco.mjtObj.mjOBJ_BODY, body)
        self._push_force = f

    def set_cocontraction(self, group, level: float) -> None:
        """Refused (:data:`REFUSED_COCONTRACTION`)."""
        raise LimbctlError(REFUSED_COCONTRACTION)

    def set_stiffness(self, group, k: float) -> None:
        """Target joint stiffness ``k`` [N m/rad] (0: off; at most :data:`limbctl.serve.live.STIFFNESS_MAX`)
        of the controlled DOFs in ``group`` (one of :attr:`group_choices`, or :attr:`Group.ALL`), from the
        next period: :attr:`limbctl.loop.muscle_loop.LoopState.stiffness`."""
        k = float(k)
        if not (math.isfinite(k) and 0.0 <= k <= STIFFNESS_MAX):
            raise LimbctlError(f"stiffness must be within [0, {STIFFNESS_MAX:g}] N m/rad, got {k!r}")
        for jn, on in zip(self.joint_names, self._mask(group)):
            if on:
                self._user_k[jn] = k
        self._apply_stiffness()

    def set_linearization(self, mode) -> None:
        """Refused (:data:`REFUSED_LINEARIZATION`)."""
        raise LimbctlError(REFUSED_LINEARIZATION)

    def _mask(self, group) -> np.ndarray:
        g = group.value if isinstance(group, Group) else group
        if g == Group.ALL.value:
            return np.array([jn in self._stiff for jn in self.joint_names])
        if isinstance(g, str) and g in self._stiff:
            return np.array([jn == g for jn in self.joint_names])
        raise LimbctlError(f"group must be one of {', '.join(self.group_choices)}; got {group!r}")

    def _apply_stiffness(self) -> None:
        self.mloop.set_stiffness(self.state, [self._user_k.get(jn, 0.0) for jn in self.joint_names])

    def set_motion(self, name: str) -> None:
        """Switch to motion ``name`` (one of :attr:`motions`): from the current pose when it controls the
        same joints, else from its own start (a fresh state)."""
        if name not in self.motions:
            raise LimbctlError(f"motion must be one of {', '.join(self.motions)}; got {name!r}")
        before = self.joint_names
        q = self.q
        self._load(name)
        if self.joint_names != before:
            self.reset()
            return
        self._ref = self._table(np.clip(q, *self.model.controlled_range.T))
        self._kp = 0
        self._apply_stiffness()

    def reset(self) -> None:
        """The motion's start at rest, held; time 0; pushes, PID integrals and warm start cleared (the
        stiffness targets kept)."""
        self.state = self.mloop.start(d=self._start_data())
        self._ref = self._table()
        self._kp = 0
        self._push = (-1, -1)
        self._push_body, self._push_force = 0, np.zeros(3)
        self._excitation = self.state.data.act[self.model.act_adr].copy()
        self._status = int(ST_EXACT)
        self._unreach = np.zeros(self.model.n_c, bool)
        self._trace = []
        self._apply_stiffness()

    # --- the scene -------------------------------------------------------------------
    def describe(self) -> dict:
        """The scene message (:func:`describe_muscle_model`), with the controlled joints, the muscles, which
        muscles cross each joint, the motions, the push bound, the stiffness slider's groups
        (``group_choices``) and ``tuning``: the page's tuning controls the model takes (stiffness only; the
        page hides co-contraction and linearization)."""
        if self._scene is None:
            base = describe_muscle_model(self.model.mjmodel, self._start_data())
            m = self.model.mjmodel
            last = m.body(int(m.jnt_bodyid[m.dof_jntid[self.model.controlled[-1]]])).name
            self._scene = {"type": "scene", **base, "push_bodies": list(self.push_bodies),
                           "push_default": last if last in self.push_bodies else self.push_bodies[0],
                           "joints": list(self.joint_names), "muscles": list(self.muscle_names),
                           "crossing": crossing(self.model, self.state.data), "tuning": ["stiffness"],
                           "force_max": self.force_max}
        return {**self._scene, "motions": list(self.motions), "motion": self.motion_id, "dt": self.dt,
                "groups": list(self.joint_names), "group_choices": list(self.group_choices)}
