"""An OpenSim motion (``.mot``/``.sto`` of coordinates) as a MuJoCo model's trajectory: ``qpos`` per frame,
with ``qvel`` and ``qacc``, and a report of every choice made.

Steps (:func:`motion_trajectory`):

1. Each file coordinate goes to the model joint its mapping names (:mod:`.mapping`): ``q = sign q_file +
   offset``, degrees to radians when ``inDegrees=yes`` (translations are metres either way). Coordinates
   the model lacks are listed and ignored (a warning); joints the file lacks are held at the model's
   neutral pose (``qpos0``); joints coupled by MuJoCo's joint equalities (MyoSuite's knee:
   ``knee_angle_translation*``, ``knee_angle_rotation*``, the patella's ``knee_angle_beta_*``) follow their
   polynomial of the driving joint, as MuJoCo's ``mjEQ_JOINT`` defines it:
   ``y - y0 = c0 + c1 (x - x0) + ... + c4 (x - x0)^4``.
2. The pelvis's six coordinates go to the free root. Frames: OpenSim's ground is X forward, Y up, Z to the
   right; the model's is found from the model (up: against gravity; forward: from heel to toe of its feet
   at the neutral pose, horizontal), so ``R = [forward, up, forward x up]`` maps ground to world. The
   pelvis's rotation ``R_p`` (body-fixed ``rotation_order``, OpenSim's ``ZXY``) turns the root from its
   neutral orientation ``Q0``: ``Q = R R_p R^T Q0`` (the neutral poses of OpenSim's pelvis and the model's
   root both stand upright, facing forward).
3. The root's translation: ``p = s R p_file + shift``; ``s`` scales the subject to the model
   (:class:`RootScale`; default ``FLOOR``: the smallest ``s`` at which no frame puts a foot below the
   floor, i.e. the deepest stance just touches it, reported with the subject's pelvis height it implies),
   the vertical shift puts OpenSim's ground (y = 0) on the model's floor, the horizontal one centres the
   walk's path on the model's neutral root. Force-plate points take the same transform
   (:meth:`MotionTrajectory.points_to_world`).
4. A zero-phase low-pass (:func:`limbctl.reference.lowpass.lowpass_angles`, default 6 Hz, the gait
   convention), on the file's coordinates (the pelvis's three angles unwrapped first) before anything is
   differentiated; refused at or above the Nyquist frequency.
5. Velocities and accelerations by central finite differences of the filtered ``qpos`` (second order,
   ``numpy.gradient``): hinges and slides directly; the free root in MuJoCo's convention, its linear
   velocity in the world frame and its angular velocity in the body frame, ``w = 2 Im(q* q')``
   (the quaternion's derivative differenced), and ``qacc`` the derivative of ``qvel``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from limbctl.errors import LimbctlError
from limbctl.mjlib import JNT_FREE, JNT_HINGE, JNT_SLIDE, free_joint
from limbctl.plants.mujoco_model import quat_conj, quat_mul
from limbctl.reference.lowpass import DESIGN, LOWPASS_HZ, check_cutoff, lowpass_angles, single_pass_cutoff
from limbctl.reference.opensim.mapping import Mapping
from limbctl.reference.opensim.storage import Storage, check_uniform

OPENSIM_FORWARD, OPENSIM_UP = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
"""OpenSim's ground: X forward (the walking direction of its example trials), Y up, Z to the right."""


class RootScale(enum.Enum):
    """How the root's translation is scaled to the model (:func:`motion_trajectory`)."""

    FLOOR = "floor"
    """The smallest scale at which no frame puts a foot below the floor (needs no subject's size)."""
    HEIGHT = "height"
    """The model's standing pelvis height over the mapping's ``source_height_m``."""
    NONE = "none"
    """1: the file's metres as they are."""


@dataclass(frozen=True)
class GroundTransform:
    """OpenSim's ground to the model's world: ``x_world = scale R x + shift`` for points, ``R v`` for
    forces and torques (not scaled: a force plate's newtons are the subject's).

    Attributes
    ----------
    rotation : ndarray ``(3, 3)``
    scale : float [-]
    shift : ndarray ``(3,)`` [m]
    """

    rotation: np.ndarray
    scale: float
    shift: np.ndarray

    def points(self, p: np.ndarray) -> np.ndarray:
        """Points ``(..., 3)`` [m] in ground -> world."""
        return self.scale * np.asarray(p, float) @ self.rotation.T + self.shift

    def vectors(self, v: np.ndarray) -> np.ndarray:
        """Vectors ``(..., 3)`` in ground -> world (rotated only)."""
        return np.asarray(v, float) @ self.rotation.T


@dataclass(frozen=True)
class MotionTrajectory:
    """A motion file as the model's trajectory.

    Attributes
    ----------
    time : ndarray ``(F,)``
        The file's times [s].
    qpos : ndarray ``(F, nq)``
        Every coordinate of the model, the free root's position [m] and quaternion (w, x, y, z) included.
    qvel, qacc : ndarray ``(F, nv)``
        Their rates in MuJoCo's convention [rad/s, m/s; rad/s^2, m/s^2].
    ground : GroundTransform
        OpenSim's ground to the model's world.
    feet : dict
        ``"right"`` / ``"left"`` -> the model's body indices of that foot (with their subtrees).
    floor_z : float
        The floor's height under the neutral root [m] (world z).
    report : dict
        The mapping used, unknown / held / coupled coordinates, the scale, the filter, the frames.
    """

    time: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    qacc: np.ndarray
    ground: GroundTransform
    feet: dict
    floor_z: float
    report: dict

    @property
    def frame_time(self) -> float:
        return float((self.time[-1] - self.time[0]) / max(self.time.size - 1, 1))

    def rates_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``qvel`` and ``qacc`` at the times ``t`` ``(T,)`` [s], each ``(T, nv)``: linear interpolation between
        the file's frames (held at the ends)."""
        t = np.asarray(t, float)
        return (np.column_stack([np.interp(t, self.time, c) for c in self.qvel.T]),
                np.column_stack([np.interp(t, self.time, c) for c in self.qacc.T]))


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(F, 3, 3)`` -> unit quaternions ``(F, 4)`` (w, x, y, z), w >= 0 then made
    continuous along frames (each the sign nearer the one before)."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(R).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    s = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))
    s[s == 0] = 1.0
    q[1:] *= np.cumprod(s)[:, None]
    return q


def body_subtree(m: mujoco.MjModel, roots) -> np.ndarray:
    """Indices of the bodies ``roots`` (indices) and every body below them."""
    out = set(int(r) for r in roots)
    for b in range(1, m.nbody):
        a = b
        while a > 0 and a not in out:
            a = int(m.body_parentid[a])
        if a > 0:
            out.add(b)
    return np.array(sorted(out), dtype=int)


def foot_bodies(m: mujoco.MjModel, mapping: Mapping) -> dict:
    """The mapping's feet as body indices (each with its subtree); one line if a body is missing."""
    out = {}
    for side, names in mapping.feet.items():
        ids = []
        for n in names:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
            if i < 0:
                raise LimbctlError(f"--map {mapping.source}: [feet] {side}: the model has no body {n!r}; name its foot "
                                   "bodies in the mapping's [feet] table")
            ids.append(i)
        out[side] = body_subtree(m, ids)
    return out


FLOOR_NOT_LEVEL = "the floor under the pelvis's path is not level"
"""The start of :func:`motion_trajectory`'s warning about MuJoCo's floor under the path (matched by
:data:`limbctl.experiments.model_track.MUJOCO_FLOOR_WARNINGS`)."""


def collision_geoms(m: mujoco.MjModel, bodies: np.ndarray) -> np.ndarray:
    """The indices of the geoms of ``bodies`` that take part in contacts (``contype | conaffinity`` > 0)."""
    g = np.nonzero(np.isin(m.geom_bodyid, bodies) & ((m.geom_contype | m.geom_conaffinity) > 0))[0]
    return g


def lowest_points(m: mujoco.MjModel, d: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """World z [m] of the lowest point of each geom (exact for spheres, capsules, ellipsoids, boxes and
    cylinders; the bounding sphere otherwise), at ``d``'s current kinematics."""
    c = d.geom_xpos[geoms, 2]
    R = d.geom_xmat[geoms].reshape(-1, 3, 3)
    s = m.geom_size[geoms]
    t = m.geom_type[geoms]
    rz = R[:, 2, :]  # world z of each local axis
    low = c - m.geom_rbound[geoms]
    G = mujoco.mjtGeom
    sph = t == G.mjGEOM_SPHERE
    low[sph] = c[sph] - s[sph, 0]
    cap = t == G.mjGEOM_CAPSULE
    low[cap] = c[cap] - np.abs(rz[cap, 2]) * s[cap, 1] - s[cap, 0]
    ell = t == G.mjGEOM_ELLIPSOID
    low[ell] = c[ell] - np.sqrt(np.sum((rz[ell] * s[ell]) ** 2, axis=1))
    box = t == G.mjGEOM_BOX
    low[box] = c[box] - np.sum(np.abs(rz[box]) * s[box], axis=1)
    cyl = t == G.mjGEOM_CYLINDER
    low[cyl] = c[cyl] - np.abs(rz[cyl, 2]) * s[cyl, 1] - s[cyl, 0] * np.sqrt(np.maximum(0.0, 1 - rz[cyl, 2] ** 2))
    return low


def floor_height(m: mujoco.MjModel, d: mujoco.MjData, xy) -> float:
    """The height [m] of the highest static collision geom (a floor, a pedestal) under the point ``xy``
    [m], by a ray cast down from 10 m above each; NaN where there is none."""
    pnt = np.array([xy[0], xy[1], 10.0])
    down = np.array([0.0, 0.0, -1.0])
    best = math.inf
    for g in np.nonzero((m.geom_bodyid == 0) & ((m.geom_contype | m.geom_conaffinity) > 0))[0]:
        dist = mujoco.mju_rayGeom(d.geom_xpos[g], d.geom_xmat[g], m.geom_size[g], pnt, down, int(m.geom_type[g]))
        if dist >= 0:
            best = min(best, dist)
    return 10.0 - best if math.isfinite(best) else math.nan


def equality_couplings(m: mujoco.MjModel) -> list:
    """MuJoCo's active joint equalities as ``(joint, driver or -1, polycoef (5,))``."""
    out = []
    for e in range(m.neq):
        if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT and m.eq_active0[e]:
            out.append((int(m.eq_obj1id[e]), int(m.eq_obj2id[e]), np.array(m.eq_data[e][:5])))
    return out


def motion_trajectory(st: Storage, m: mujoco.MjModel, mapping: Mapping, lowpass_hz: float = LOWPASS_HZ,
                      scale: RootScale = RootScale.FLOOR, center: bool = True,
                      ground_depth: float | None = None) -> MotionTrajectory:
    """The trajectory of the coordinates file ``st`` on the model ``m`` under ``mapping`` (module docstring).

    ``lowpass_hz``: the filter's cutoff [Hz] (0: off); ``scale``: :class:`RootScale`; ``center``: shift the
    walk's path horizontally so its middle is over the model's neutral root (else OpenSim's ground origin
    sits at the world's); ``ground_depth`` [m] (None: off): per frame, the root moved along the vertical so
    the lowest foot point is ``ground_depth`` below the floor (the model's feet are not the source's: after
    the scale the stance foot floats up to 1.6 cm above the floor on the example walk, and MuJoCo's soft
    contacts carry a load only at some penetration), the shift low-passed as the coordinates (zero
    phase, ``lowpass_hz``) so the root's acceleration stays smooth; reported. Raises
    :class:`LimbctlError` (one line) on a file the model cannot take."""
    if st.in_degrees is None:
        raise LimbctlError(f"{st.source}: the header has no inDegrees=yes|no (a coordinates file needs it)")
    ft = check_uniform(st, "the motion")
    check_cutoff(lowpass_hz, ft, st.source)
    F = st.time.size
    cols = list(st.columns)
    root_j = free_joint(m, "the pelvis's six coordinates need a free root") if mapping.rotation else None
    root_names = set(mapping.rotation) | set(mapping.translation)
    if mapping.rotation:
        miss = [c for c in (*mapping.rotation, *mapping.translation) if c not in cols]
        if miss:
            raise LimbctlError(f"{st.source}: no column {miss[0]!r}, a root coordinate of the mapping "
                               f"{mapping.name!r}; its columns: {', '.join(cols[:8])}{' ...' if len(cols) > 8 else ''}")
    joint_id = {m.joint(j).name: j for j in range(m.njnt)}
    unknown, mapped = [], []  # mapped: (column, joint index, CoordinateMap)
    for c in cols:
        if c in root_names:
            continue
        cm = mapping.coordinate(c)
        j = joint_id.get(cm.joint)
        if j is None or int(m.jnt_type[j]) not in (JNT_HINGE, JNT_SLIDE):
            unknown.append(c)
            continue
        mapped.append((c, j, cm))
    targets = [j for _, j, _ in mapped]
    dup = {m.joint(j).name for j in targets if targets.count(j) > 1}
    if dup:
        raise LimbctlError(f"--map {mapping.source}: two coordinates map onto the joint {sorted(dup)[0]!r}")
    # the file's values in SI (rad, m), filtered
    deg = math.pi / 180.0 if st.in_degrees else 1.0
    sel = list(mapping.rotation) + list(mapping.translation) + [c for c, _, _ in mapped]
    unit = np.array([deg] * len(mapping.rotation) + [1.0] * len(mapping.translation)
                    + [deg if m.jnt_type[j] == JNT_HINGE else 1.0 for _, j, _ in mapped])
    raw = np.column_stack([st.column(c) for c in sel]) * unit if sel else np.zeros((F, 0))
    if mapping.rotation:
        raw[:, :3] = np.unwrap(raw[:, :3], axis=0)
    if lowpass_hz > 0 and F > 3:
        x = lowpass_angles(raw, ft, lowpass_hz)
    else:
        x = raw.copy()
    qpos = np.tile(m.qpos0, (F, 1))
    out_of_range = {}
    for k, (c, j, cm) in enumerate(mapped):
        v = cm.sign * cm.gain * x[:, 6 * bool(mapping.rotation) + k] + cm.offset
        qpos[:, m.jnt_qposadr[j]] = v
        if m.jnt_limited[j]:
            lo, hi = m.jnt_range[j]
            beyond = np.maximum(lo - v, v - hi)
            if beyond.max() > 1e-9:
                s = 180 / math.pi if m.jnt_type[j] == JNT_HINGE else 1.0
                out_of_range[m.joint(j).name] = {
                    "max_beyond": float(beyond.max() * s), "unit": "deg" if s != 1.0 else "m",
                    "fraction": float(np.mean(beyond > 1e-9)), "range": [float(lo * s), float(hi * s)]}
    couplings = equality_couplings(m)
    coupled = set()
    for j1, j2, c in couplings:
        a1 = m.jnt_qposadr[j1]
        if j2 < 0:
            qpos[:, a1] = m.qpos0[a1] + c[0]
        else:
            a2 = m.jnt_qposadr[j2]
            dx = qpos[:, a2] - m.qpos0[a2]
            qpos[:, a1] = m.qpos0[a1] + c[0] + dx * (c[1] + dx * (c[2] + dx * (c[3] + dx * c[4])))
        coupled.add(j1)
    driven = set(targets) | coupled | ({root_j} if root_j is not None else set())
    held = [m.joint(j).name for j in range(m.njnt) if j not in driven and m.jnt_type[j] != JNT_FREE]
    free_other = [m.joint(j).name for j in range(m.njnt) if m.jnt_type[j] == JNT_FREE and j != root_j]
    # the frames and the root
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    feet = foot_bodies(m, mapping)
    g = np.asarray(m.opt.gravity, float)
    up = -g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, 1.0])
    heel_toe = np.zeros(3)
    for ids in feet.values():
        heel_toe += d.xpos[ids[-1]] - d.xpos[ids[0]]  # the subtree's last body (toes) from its first (heel)
    fwd = heel_toe - (heel_toe @ up) * up
    if np.linalg.norm(fwd) < 1e-6:
        raise LimbctlError("the model's feet give no forward direction (heel and toe bodies level and aligned)")
    fwd /= np.linalg.norm(fwd)
    Rg = np.column_stack([fwd, up, np.cross(fwd, up)])  # ground axes X, Y, Z in world
    report = {"source": st.source, "frames": F, "frame_time_s": ft, "t0_s": float(st.time[0]),
              "t1_s": float(st.time[-1]), "in_degrees": st.in_degrees, "mapping": mapping.describe(),
              "mapped": {c: {"joint": m.joint(j).name, "sign": cm.sign, "gain": cm.gain,
                             "offset": cm.offset * (180 / math.pi if m.jnt_type[j] == JNT_HINGE else 1.0),
                             "offset_unit": "deg" if m.jnt_type[j] == JNT_HINGE else "m"} for c, j, cm in mapped},
              "unknown": unknown, "held": held, "coupled": sorted(m.joint(j).name for j in coupled),
              "out_of_range": out_of_range, "other_free_joints": free_other,
              "model_forward": fwd.round(6).tolist(), "model_up": up.round(6).tolist(),
              "filter": ({"cutoff_hz": 0.0, "design": "off"} if lowpass_hz == 0 else
                         {"cutoff_hz": lowpass_hz, "design": DESIGN, "single_pass_cutoff_hz":
                          single_pass_cutoff(lowpass_hz, 1.0 / ft), "applied_to": "the file's coordinates"})}
    warnings = []
    if unknown:
        warnings.append(f"{len(unknown)} coordinate(s) of {st.source} are not the model's and are ignored: "
                        f"{', '.join(unknown)}")
    floor = math.nan
    shift = np.zeros(3)
    s = 1.0
    if root_j is not None:
        ra = m.jnt_qposadr[root_j]
        root_body = int(m.jnt_bodyid[root_j])
        from scipy.spatial.transform import Rotation

        Rp = Rotation.from_euler(mapping.rotation_order, x[:, :3]).as_matrix()  # uppercase: body-fixed
        Rw = Rg @ Rp @ Rg.T
        q0 = m.qpos0[ra + 3:ra + 7] / np.linalg.norm(m.qpos0[ra + 3:ra + 7])
        R0 = np.empty(9)
        mujoco.mju_quat2Mat(R0, q0)
        quat = _mat_to_quat(Rw @ R0.reshape(3, 3))
        # the root's position from the pelvis origin's: the pelvis's offset from the root, in the root's frame
        pelvis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
        pb = pelvis if pelvis >= 0 else root_body
        p_off = R0.reshape(3, 3).T @ (d.xpos[pb] - d.xpos[root_body])
        Rq = np.empty((F, 9))
        for k in range(F):
            mujoco.mju_quat2Mat(Rq[k], quat[k])
        off_w = Rq.reshape(F, 3, 3) @ p_off  # (F, 3)
        p_os = x[:, 3:6] @ Rg.T  # the pelvis's path in world axes, unscaled
        neutral_xy = d.xpos[pb, :2].copy()
        floor = floor_height(m, d, neutral_xy)
        if not math.isfinite(floor):
            raise LimbctlError(f"the model has no floor under its root at ({neutral_xy[0]:.3g}, "
                               f"{neutral_xy[1]:.3g}) m: the motion needs one to stand on")
        # the feet's lowest points below the pelvis origin, per frame, with the pelvis origin at 0
        geoms = np.concatenate([collision_geoms(m, ids) for ids in feet.values()])
        if geoms.size == 0:
            raise LimbctlError("the model's feet have no collision geoms: they cannot stand on the floor")
        drop = np.empty(F)  # pelvis origin minus the lowest foot point [m]
        qq = qpos.copy()
        for k in range(F):
            qq[k, ra:ra + 3] = -off_w[k]
            qq[k, ra + 3:ra + 7] = quat[k]
            d.qpos[:] = qq[k]
            mujoco.mj_kinematics(m, d)
            drop[k] = -lowest_points(m, d, geoms).min()
        y = p_os @ up
        d.qpos[:] = m.qpos0
        mujoco.mj_kinematics(m, d)
        model_height = float(d.xpos[pb] @ up - np.mean([d.xpos[ids[0]] @ up for ids in feet.values()]))
        if scale is RootScale.FLOOR:
            if np.any(y <= 0):
                raise LimbctlError(f"{st.source}: the pelvis is at or below OpenSim's ground (y <= 0) in a frame: "
                                   "scale floor needs it above")
            s = float(np.max(drop / y))
            implied = model_height / s
            how = (f"the smallest scale at which no frame puts a foot below the floor (the deepest stance touches "
                   f"it; implied source pelvis-over-calcaneus height {implied:.4g} m)")
        elif scale is RootScale.HEIGHT:
            if mapping.source_height_m is None:
                raise LimbctlError(f"--scale height: the mapping {mapping.source} has no [root] source_height_m")
            s = model_height / mapping.source_height_m
            implied = mapping.source_height_m
            how = f"the model's pelvis height {model_height:.4g} m over the source's {implied:.4g} m"
        else:
            s, implied, how = 1.0, model_height, "none: the file's metres"
        pel = s * p_os
        shift = floor * up
        if center:
            mid = 0.5 * (pel.min(axis=0) + pel.max(axis=0))
            h = neutral_xy - mid[:2]
            shift = shift + np.array([h[0], h[1], 0.0])
        pel = pel + shift
        qpos[:, ra:ra + 3] = pel - off_w
        qpos[:, ra + 3:ra + 7] = quat
        clearance = s * y - drop  # lowest foot point above the floor, per frame [m]
        if ground_depth is not None:
            dz = -(clearance + ground_depth)
            if lowpass_hz > 0 and F > 3:
                dz = lowpass_angles(dz[:, None], ft, lowpass_hz)[:, 0]
            qpos[:, ra:ra + 3] += dz[:, None] * up
            clearance = clearance + dz
            report["grounding"] = {"depth_m": ground_depth, "shift_m": {"min": float(dz.min()), "max": float(dz.max()),
                                                                        "rms": float(np.sqrt(np.mean(dz ** 2)))}}
        path_floor = np.array([floor_height(m, d, p[:2]) for p in pel])
        report.update({
            "root": {"joint": m.joint(root_j).name, "rotation_order": mapping.rotation_order,
                     "ground_to_world": Rg.round(6).tolist()},
            "scale": {"mode": scale.value, "value": s, "how": how, "model_pelvis_height_m": model_height,
                      "source_pelvis_height_m": implied, "horizontal_shift_m": shift[:2].tolist(),
                      "centered": center},
            "floor_z_m": floor,
            "feet_clearance_m": {"min": float(clearance.min()), "max": float(clearance.max()),
                                 "median": float(np.median(clearance))},
            "floor_under_path_m": {"min": float(np.nanmin(path_floor)) if np.isfinite(path_floor).any() else None,
                                   "max": float(np.nanmax(path_floor)) if np.isfinite(path_floor).any() else None}})
        off = ~np.isfinite(path_floor) | (np.abs(path_floor - floor) > 0.01)
        if off.any():
            k = int(np.argmax(off))
            warnings.append(f"{FLOOR_NOT_LEVEL}: at t={st.time[k]:.4g} s it is at "
                            f"{path_floor[k]:.3g} m, not {floor:.3g} m (the model's floor or pedestal is smaller than "
                            f"the walk, {np.ptp(pel[:, 0]):.3g} x {np.ptp(pel[:, 1]):.3g} m)")
    if out_of_range:
        jn = max(out_of_range, key=lambda k: out_of_range[k]["max_beyond"])
        warnings.append(f"{len(out_of_range)} joint(s) leave the model's range in the reference, most {jn} "
                        f"({out_of_range[jn]['max_beyond']:.3g} {out_of_range[jn]['unit']} beyond)")
    report["warnings"] = warnings
    qvel, qacc = rates(m, qpos, ft)
    for a in (qpos, qvel, qacc):
        a.flags.writeable = False
    return MotionTrajectory(st.time, qpos, qvel, qacc, GroundTransform(Rg, s, shift), feet, floor, report)


def rates(m: mujoco.MjModel, qpos: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``qvel`` and ``qacc`` ``(F, nv)`` of ``qpos`` ``(F, nq)`` sampled every ``h`` [s], by second-order
    central differences (one-sided at the ends), in MuJoCo's convention: a free joint's linear velocity in
    the world frame, its angular velocity in the body frame (``2 Im(q* dq/dt)``); a ball joint's likewise."""
    F = qpos.shape[0]
    qvel = np.zeros((F, m.nv))
    edge = 2 if F > 2 else 1
    for j in range(m.njnt):
        a, v, t = int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), int(m.jnt_type[j])
        if t in (JNT_HINGE, JNT_SLIDE):
            qvel[:, v] = np.gradient(qpos[:, a], h, edge_order=edge)
            continue
        if t == JNT_FREE:
            qvel[:, v:v + 3] = np.gradient(qpos[:, a:a + 3], h, axis=0, edge_order=edge)
            a, v = a + 3, v + 3
        q = qpos[:, a:a + 4]
        dq = np.gradient(q, h, axis=0, edge_order=edge)
        qvel[:, v:v + 3] = 2.0 * quat_mul(quat_conj(q), dq)[:, 1:]
    qacc = np.gradient(qvel, h, axis=0, edge_order=edge)
    return qvel, qacc


def body_positions(m: mujoco.MjModel, qpos: np.ndarray, bodies) -> np.ndarray:
    """World positions ``(F, len(bodies), 3)`` [m] of ``bodies`` (indices) over ``qpos`` ``(F, nq)``
    (forward kinematics)."""
    d = mujoco.MjData(m)
    out = np.empty((qpos.shape[0], len(bodies), 3))
    for k in range(qpos.shape[0]):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(m, d)
        out[k] = d.xpos[list(bodies)]
    return out


def feet_clearance(m: mujoco.MjModel, tr: MotionTrajectory) -> dict:
    """Per foot, the height [m] of its lowest collision point above the floor (:attr:`MotionTrajectory.floor_z`)
    at each frame, and its collision geoms' centres ``(F, G, 3)`` [m]:
    ``{"right": (height (F,), points (F, G, 3)), ...}``."""
    d = mujoco.MjData(m)
    geoms = {s: collision_geoms(m, ids) for s, ids in tr.feet.items()}
    out = {s: (np.empty(tr.time.size), np.empty((tr.time.size, g.size, 3))) for s, g in geoms.items()}
    for k in range(tr.time.size):
        d.qpos[:] = tr.qpos[k]
        mujoco.mj_kinematics(m, d)
        for s, g in geoms.items():
            out[s][0][k] = lowest_points(m, d, g).min() - tr.floor_z
            out[s][1][k] = d.geom_xpos[g]
    return out
