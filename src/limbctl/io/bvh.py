"""BVH (Biovision Hierarchy) export of a MuJoCo tree of hinge joints.

The file is written the way motion-capture tools write it, so that Blender's
importer (``io_anim_bvh``), MotionBuilder and the common BVH readers accept it.

Hierarchy
---------
* The world body is not written. The ROOT is the first body under the world
  that has children (or the only body under the world if none has any); its
  whole subtree is exported. Other bodies under the world must carry no joint
  (a BVH file holds one hierarchy; a dropped degree of freedom would be a
  silent loss), and are left out.
* Every body of the subtree is one BVH joint named after the body (blanks
  become ``_``; an unnamed body is ``body<id>``; a clash gets ``_<id>``).
  **A body without joints is kept** as a JOINT whose three rotation channels
  are always zero, so the offsets chain exactly as MuJoCo's ``body_pos`` do
  and the body's name stays visible in the rig.
* ``OFFSET`` of a joint is its body's ``body_pos`` (relative to the parent
  body), **in meters** (MuJoCo's unit; Blender's importer reads numbers as
  scene units, i.e. meters with ``global_scale = 1``).
* A leaf body ends with an ``End Site`` whose offset points from the body
  origin to the farthest face centre of the bounding boxes of its geoms
  (``geom_aabb``, e.g. the tip of a capsule, the toe of a foot box); without
  geoms: twice the body's centre of mass, else 0.05 m along the body's own
  offset (or along MuJoCo -z). It is never zero.

Axes
----
MuJoCo is z-up, BVH y-up. Every vector is mapped by the proper rotation
:data:`MJ_TO_BVH`: BVH ``(X, Y, Z) = MuJoCo (x, z, -y)``; the MuJoCo axes map
as x -> X, y -> -Z, z -> Y. A model that faces MuJoCo +x faces BVH +X.

Channels
--------
* ROOT: ``Xposition Yposition Zposition`` then three rotations. The
  positions are the root body's **world** position in BVH axes; they are
  absolute (they replace the ROOT ``OFFSET``, which holds the same rest
  position), as Blender reads and writes them. A root without joints (the
  fixed pelvis) has constant position and zero rotation in
  ``Zrotation Xrotation Yrotation`` order; a root with a free joint gets its
  position and orientation from ``qpos`` (intrinsic Z, X, Y Euler angles).
* Other joints: three rotation channels. MuJoCo composes the k hinges of a
  body (k = 0..3) intrinsically in declaration order
  (``mj_kinematics``: ``xquat = xquat * axisangle(axis_j, q_j - qpos0_j)``),
  and BVH composes rotation channels in listed order (first listed is
  outermost: ``R = R_1 R_2 R_3``). So the hinges' channels are listed first,
  in declaration order, followed by the unused axes (zeros) in Z, X, Y order.
  E.g. hinges about local y then x give ``Zrotation Xrotation Yrotation``
  with the Z value negated (y maps to -Z).
* A channel value is ``sign * degrees(qpos - qpos0)``, ``sign = -1`` when the
  hinge axis maps to a negative BVH axis (a mirrored joint about -x gives
  ``-q`` on ``Xrotation``). ``qpos0`` is the hinge's ``ref``, so references
  other than 0 are accounted for.
* Angles are written with ``%.6f`` degrees; offsets and positions with
  ``%.9f`` meters (so that forward kinematics from the file matches MuJoCo's
  to well under a micrometer).

Requirements (checked, :class:`~limbctl.errors.LimbctlError` naming the body
or joint otherwise): only hinge joints (a free joint is allowed on the root),
at most three per body on distinct axes, each axis +-x, +-y or +-z of the
body frame, hinge anchors at the body origin (``jnt_pos = 0``), and body
frames aligned with their parent at ``qpos = qpos0`` (``body_quat``
identity). These make the BVH an exact image of MuJoCo's kinematics.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import mujoco
import numpy as np

from limbctl.errors import LimbctlError, check_positive

MJ_TO_BVH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""Rotation matrix taking MuJoCo (z-up) vectors to BVH (y-up): ``v_bvh = MJ_TO_BVH @ v_mj``."""

AXIS_TOLERANCE = 1e-9
"""Largest deviation of a unit hinge axis from a principal axis, of ``body_quat``
from identity and of a hinge anchor from the body origin [m] still treated as
exact (compiler and scaling round-off)."""

END_SITE_FALLBACK_M = 0.05
"""Length of an End Site [m] of a leaf body without geoms nor centre of mass offset."""


class Axis(Enum):
    """A BVH axis; the value is the letter used in channel names."""

    X = "X"
    Y = "Y"
    Z = "Z"

    @property
    def rotation_channel(self) -> str:
        return f"{self.value}rotation"


DEFAULT_ROTATION_ORDER: tuple[Axis, Axis, Axis] = (Axis.Z, Axis.X, Axis.Y)
"""Channel order of unused rotation axes (and of the root), as most mocap files write it."""


class RootMotion(Enum):
    """How the ROOT's six channels are obtained."""

    FIXED = "fixed"
    """No joint on the root body: constant position, rotations from its hinges (none: zero)."""
    HINGES = "hinges"
    """Hinges on the root body: constant position, rotation channels like any joint."""
    FREE = "free"
    """A free joint: position and orientation from ``qpos``."""


@dataclass(frozen=True)
class BvhChannel:
    """One rotation channel of a BVH joint.

    Attributes
    ----------
    axis : Axis
        BVH axis of the rotation.
    qpos_adr : int or None
        ``qpos`` address of the hinge driving the channel; ``None``: always 0.
    sign : float
        +1 or -1: the hinge axis maps to ``+axis`` or ``-axis``.
    joint : str or None
        MuJoCo joint name (``None`` for a constant channel).
    """

    axis: Axis
    qpos_adr: int | None = None
    sign: float = 1.0
    joint: str | None = None


@dataclass(frozen=True)
class BvhJoint:
    """One BVH joint (one MuJoCo body).

    Attributes
    ----------
    name : str
        BVH joint name (the body name, sanitized).
    body_id : int
        MuJoCo body id.
    parent : int
        Index of the parent in :attr:`BvhSkeleton.joints`; -1 for the root.
    offset : tuple of float, shape (3,)
        Offset from the parent joint in BVH axes [m] (root: its rest world position).
    rotations : tuple of BvhChannel, length 3
        Rotation channels in file order.
    end_site : tuple of float or None
        End Site offset in BVH axes [m] for a leaf, else ``None``.
    """

    name: str
    body_id: int
    parent: int
    offset: tuple[float, float, float]
    rotations: tuple[BvhChannel, BvhChannel, BvhChannel]
    end_site: tuple[float, float, float] | None


@dataclass(frozen=True)
class BvhSkeleton:
    """The BVH hierarchy of a model and how to fill its channels from ``qpos``.

    Attributes
    ----------
    joints : tuple of BvhJoint
        Depth-first (file) order; ``joints[0]`` is the ROOT.
    root_motion : RootMotion
        Source of the ROOT channels.
    root_qpos_adr : int or None
        ``qpos`` address of the root's free joint (``RootMotion.FREE`` only).
    nq : int
        Model ``nq``: the width ``qpos`` must have.
    qpos0 : tuple of float
        Model ``qpos0`` (hinge references) [rad, m].
    """

    joints: tuple[BvhJoint, ...]
    root_motion: RootMotion
    root_qpos_adr: int | None
    nq: int
    qpos0: tuple[float, ...]

    @property
    def channel_count(self) -> int:
        """Number of values on one frame line: 6 for the root, 3 for every other joint."""
        return 3 + 3 * len(self.joints)


# ----------------------------------------------------------------------------- hierarchy
def _to_bvh(v_mj: np.ndarray) -> tuple[float, float, float]:
    v = MJ_TO_BVH @ np.asarray(v_mj, dtype=float)
    return (float(v[0]), float(v[1]), float(v[2]))


def _body_label(model: mujoco.MjModel, b: int) -> str:
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b)
    return f"body {name!r}" if name else f"body #{b}"


def _joint_label(model: mujoco.MjModel, j: int) -> str:
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
    return f"joint {name!r}" if name else f"joint #{j}"


def _bvh_names(model: mujoco.MjModel, bodies: list[int]) -> dict[int, str]:
    names: dict[int, str] = {}
    used: set[str] = set()
    for b in bodies:
        raw = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
        name = re.sub(r"[\s{}]+", "_", raw.strip()) or f"body{b}"
        if name in used:
            name = f"{name}_{b}"
        used.add(name)
        names[b] = name
    return names


def _choose_root(model: mujoco.MjModel) -> int:
    parent = np.asarray(model.body_parentid)
    top = [b for b in range(1, model.nbody) if parent[b] == 0]
    if not top:
        raise LimbctlError("the model has no body under the world to export as BVH")
    with_children = [b for b in top if np.any(parent[1:] == b)]
    root = with_children[0] if with_children else top[0]
    for b in top:
        if b == root:
            continue
        sub = _subtree(model, b)
        for s in sub:
            if model.body_jntnum[s] > 0:
                raise LimbctlError(
                    f"{_body_label(model, s)} has joints but is outside the tree of the BVH ROOT "
                    f"{_body_label(model, root)}; a BVH file holds one hierarchy"
                )
    return root


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    """Bodies of the subtree at ``root`` in depth-first order (MuJoCo's body order)."""
    parent = np.asarray(model.body_parentid)
    out: list[int] = []

    def visit(b: int) -> None:
        out.append(b)
        for c in range(b + 1, model.nbody):
            if parent[c] == b:
                visit(c)

    visit(root)
    return out


def _principal_axis(model: mujoco.MjModel, j: int) -> tuple[Axis, float]:
    """BVH axis and sign of hinge ``j``'s axis, or raise."""
    axis = np.asarray(model.jnt_axis[j], dtype=float)
    k = int(np.argmax(np.abs(axis)))
    unit = np.zeros(3)
    unit[k] = math.copysign(1.0, axis[k])
    if np.max(np.abs(axis - unit)) > AXIS_TOLERANCE:
        b = int(model.jnt_bodyid[j])
        raise LimbctlError(
            f"{_joint_label(model, j)} of {_body_label(model, b)}: hinge axis {np.round(axis, 6).tolist()} "
            f"is not +-x, +-y or +-z of the body frame; BVH rotation channels need principal axes"
        )
    mapped = MJ_TO_BVH @ unit
    i = int(np.argmax(np.abs(mapped)))
    return Axis("XYZ"[i]), float(np.sign(mapped[i]))


def _end_site(model: mujoco.MjModel, b: int) -> np.ndarray:
    """End Site offset of leaf body ``b`` in MuJoCo body axes [m] (never zero)."""
    best = np.zeros(3)
    for g in range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b]):
        if model.geom_type[g] in (mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD):
            continue
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        rot = rot.reshape(3, 3)
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        for k in range(3):
            for s in (-1.0, 1.0):
                local = centre.copy()
                local[k] += s * half[k]
                p = model.geom_pos[g] + rot @ local
                if np.linalg.norm(p) > np.linalg.norm(best):
                    best = p
    if np.linalg.norm(best) > 1e-6:
        return best
    ipos = np.asarray(model.body_ipos[b], dtype=float)
    if np.linalg.norm(ipos) > 1e-6:
        return 2.0 * ipos
    own = np.asarray(model.body_pos[b], dtype=float)
    direction = own / np.linalg.norm(own) if np.linalg.norm(own) > 1e-9 else np.array([0.0, 0.0, -1.0])
    return END_SITE_FALLBACK_M * direction


def _rotation_channels(model: mujoco.MjModel, b: int) -> tuple[BvhChannel, BvhChannel, BvhChannel]:
    hinges: list[BvhChannel] = []
    for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
        if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
            kind = mujoco.mjtJoint(model.jnt_type[j]).name.removeprefix("mjJNT_").lower()
            raise LimbctlError(
                f"{_joint_label(model, j)} of {_body_label(model, b)} is a {kind} joint; "
                f"BVH export supports hinge joints (and a free joint on the root body) only"
            )
        if np.max(np.abs(model.jnt_pos[j])) > AXIS_TOLERANCE:
            raise LimbctlError(
                f"{_joint_label(model, j)} of {_body_label(model, b)}: hinge anchor pos "
                f"{np.asarray(model.jnt_pos[j]).tolist()} is not the body origin; BVH rotates about the joint offset"
            )
        axis, sign = _principal_axis(model, j)
        if any(c.axis is axis for c in hinges):
            raise LimbctlError(
                f"{_joint_label(model, j)} of {_body_label(model, b)} turns about the same axis as an earlier "
                f"hinge of that body; BVH has one channel per axis"
            )
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        hinges.append(BvhChannel(axis, int(model.jnt_qposadr[j]), sign, name))
    if len(hinges) > 3:  # unreachable: 4 hinges on 3 distinct axes fail above
        raise LimbctlError(f"{_body_label(model, b)} has more than 3 hinges")
    rest = [BvhChannel(a) for a in DEFAULT_ROTATION_ORDER if all(c.axis is not a for c in hinges)]
    return tuple(hinges + rest)  # type: ignore[return-value]


def _check_aligned(model: mujoco.MjModel, b: int) -> None:
    q = np.asarray(model.body_quat[b], dtype=float)
    q = q if q[0] >= 0 else -q
    if np.max(np.abs(q - [1.0, 0.0, 0.0, 0.0])) > AXIS_TOLERANCE:
        raise LimbctlError(
            f"{_body_label(model, b)}: body_quat {np.round(q, 6).tolist()} is not identity; BVH export needs body "
            f"frames aligned with their parent at qpos0 (rotate the geoms, not the body)"
        )


def skeleton_from_model(model: mujoco.MjModel) -> BvhSkeleton:
    """The BVH hierarchy of ``model`` (see the module docstring for the rules).

    Parameters
    ----------
    model : mujoco.MjModel
        A tree of bodies with hinge joints.

    Returns
    -------
    BvhSkeleton

    Raises
    ------
    LimbctlError
        (a ``ValueError``) naming the body or joint that BVH cannot represent.
    """
    root = _choose_root(model)
    bodies = _subtree(model, root)
    names = _bvh_names(model, bodies)
    index = {b: i for i, b in enumerate(bodies)}
    parent = np.asarray(model.body_parentid)

    root_motion = RootMotion.FIXED
    root_qpos_adr: int | None = None
    if model.body_mocapid[root] >= 0:
        raise LimbctlError(f"{_body_label(model, root)} is a mocap body; its position is not in qpos")
    jadr, jnum = int(model.body_jntadr[root]), int(model.body_jntnum[root])
    if jnum == 1 and model.jnt_type[jadr] == mujoco.mjtJoint.mjJNT_FREE:
        root_motion = RootMotion.FREE
        root_qpos_adr = int(model.jnt_qposadr[jadr])
    elif jnum > 0:
        root_motion = RootMotion.HINGES

    joints: list[BvhJoint] = []
    for b in bodies:
        is_root = b == root
        if is_root and root_motion is RootMotion.FREE:
            rotations = tuple(BvhChannel(a) for a in DEFAULT_ROTATION_ORDER)
            offset = _to_bvh(model.qpos0[root_qpos_adr : root_qpos_adr + 3])
        else:
            _check_aligned(model, b)
            rotations = _rotation_channels(model, b)
            # root: world position (its parent, the world, sits at the origin)
            offset = _to_bvh(model.body_pos[b])
        is_leaf = not np.any(parent[1:] == b)
        joints.append(
            BvhJoint(
                name=names[b],
                body_id=b,
                parent=-1 if is_root else index[int(parent[b])],
                offset=offset,
                rotations=rotations,  # type: ignore[arg-type]
                end_site=_to_bvh(_end_site(model, b)) if is_leaf else None,
            )
        )
    return BvhSkeleton(tuple(joints), root_motion, root_qpos_adr, int(model.nq), tuple(float(x) for x in model.qpos0))


# ----------------------------------------------------------------------------- motion
def _check_qpos(qpos: np.ndarray, nq: int) -> np.ndarray:
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] != nq or q.shape[0] < 1:
        raise LimbctlError(f"qpos must have shape (T >= 1, nq = {nq}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise LimbctlError("qpos must be finite (no NaN or inf)")
    return q


def motion_channels(skeleton: BvhSkeleton, qpos: np.ndarray) -> np.ndarray:
    """Frame values in file order.

    Parameters
    ----------
    skeleton : BvhSkeleton
    qpos : ndarray, shape (T, nq)
        Joint positions [rad for hinges; m and unit quaternion for a free root].

    Returns
    -------
    ndarray, shape (T, skeleton.channel_count)
        Root position [m, BVH axes], then rotations [deg] joint by joint.
    """
    q = _check_qpos(qpos, skeleton.nq)
    qpos0 = np.asarray(skeleton.qpos0)
    T = q.shape[0]
    out = np.zeros((T, skeleton.channel_count))
    root = skeleton.joints[0]
    if skeleton.root_motion is RootMotion.FREE:
        from scipy.spatial.transform import Rotation

        a = skeleton.root_qpos_adr
        out[:, 0:3] = q[:, a : a + 3] @ MJ_TO_BVH.T
        wxyz = q[:, a + 3 : a + 7]
        norm = np.linalg.norm(wxyz, axis=1, keepdims=True)
        if np.any(norm < 1e-12):
            raise LimbctlError("qpos: the root free joint quaternion is zero")
        r_mj = Rotation.from_quat(wxyz[:, [1, 2, 3, 0]] / norm).as_matrix()
        r_bvh = MJ_TO_BVH @ r_mj @ MJ_TO_BVH.T
        order = "".join(a.value for a in DEFAULT_ROTATION_ORDER)  # upper case: intrinsic
        out[:, 3:6] = Rotation.from_matrix(r_bvh).as_euler(order, degrees=True)
    else:
        out[:, 0:3] = np.asarray(root.offset)
    col = 3
    for jt in skeleton.joints:
        if jt is root and skeleton.root_motion is RootMotion.FREE:
            col += 3
            continue
        for ch in jt.rotations:
            if ch.qpos_adr is not None:
                out[:, col] = ch.sign * np.degrees(q[:, ch.qpos_adr] - qpos0[ch.qpos_adr])
            col += 1
    return out + 0.0  # no "-0.000000" in the file


# ----------------------------------------------------------------------------- text
def _hierarchy_lines(skeleton: BvhSkeleton) -> list[str]:
    children: dict[int, list[int]] = {i: [] for i in range(len(skeleton.joints))}
    for i, jt in enumerate(skeleton.joints):
        if jt.parent >= 0:
            children[jt.parent].append(i)
    lines = ["HIERARCHY"]

    def vec(v) -> str:
        return " ".join(f"{x + 0.0:.9f}" for x in v)

    def write(i: int, depth: int) -> None:
        jt = skeleton.joints[i]
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if jt.parent < 0 else 'JOINT'} {jt.name}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {vec(jt.offset)}")
        rot = " ".join(c.axis.rotation_channel for c in jt.rotations)
        if jt.parent < 0:
            lines.append(f"{ind}\tCHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{ind}\tCHANNELS 3 {rot}")
        for c in children[i]:
            write(c, depth + 1)
        if jt.end_site is not None:
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t{{")
            lines.append(f"{ind}\t\tOFFSET {vec(jt.end_site)}")
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    write(0, 0)
    return lines


def bvh_text(model: mujoco.MjModel, qpos: np.ndarray, fps: float) -> str:
    """The BVH file of a motion of ``model``.

    Parameters
    ----------
    model : mujoco.MjModel
        Tree of hinge joints (see the module docstring for the requirements).
    qpos : ndarray, shape (T, nq)
        One row per frame [rad for hinges].
    fps : float
        Frame rate [1/s]; ``Frame Time`` is ``1/fps`` [s].

    Returns
    -------
    str
        The file: HIERARCHY (offsets in meters, Y up) and MOTION (``T`` lines,
        root position [m] then rotations [deg]), newline-terminated.

    Raises
    ------
    LimbctlError
        (a ``ValueError``) for bad ``qpos``/``fps`` or a model BVH cannot represent.
    """
    check_positive("fps", fps, "1/s")
    skeleton = skeleton_from_model(model)
    values = motion_channels(skeleton, qpos)
    lines = _hierarchy_lines(skeleton)
    lines += ["MOTION", f"Frames: {values.shape[0]}", f"Frame Time: {1.0 / fps:.9f}"]
    fmt = " ".join(["%.9f"] * 3 + ["%.6f"] * (values.shape[1] - 3))
    lines += [fmt % tuple(row) for row in values]
    return "\n".join(lines) + "\n"


def save_bvh(path: str | os.PathLike, model: mujoco.MjModel, qpos: np.ndarray, fps: float) -> Path:
    """Write :func:`bvh_text` to ``path`` atomically (temporary file + rename).

    Returns
    -------
    Path
        ``path``.
    """
    from limbctl.io import OutputSet

    p = Path(path)
    text = bvh_text(model, qpos, fps)  # fail before touching the disk
    with OutputSet(p.parent) as out:
        out.write_text(p.name, text)
    return p


# ----------------------------------------------------------------------------- a clip's own skeleton
def clip_text(clip, motion: np.ndarray, frame_time: float) -> str:
    """A BVH file on the hierarchy of a parsed clip (:class:`limbctl.reference.bvh_read.BvhClip`).

    The clip's joint names, ``OFFSET`` s, channel lists (order and case as the
    reader canonicalized them) and End Sites are written as read (a joint
    with several End Sites gets their mean, as the reader keeps it), so a
    motion computed for the clip (:func:`limbctl.reference.inverse.clip_motion`)
    drops into the pipeline the clip came from.

    Parameters
    ----------
    clip : BvhClip
    motion : ndarray, shape (F, C)
        Channel values in file order [file units, deg]; ``C`` is the clip's channel count.
    frame_time : float
        ``Frame Time`` [s].
    """
    check_positive("frame_time", frame_time, "s")
    m = np.asarray(motion, dtype=float)
    n_ch = sum(len(c) for c in clip.channels)
    if m.ndim != 2 or m.shape[1] != n_ch or m.shape[0] < 1:
        raise LimbctlError(f"motion must have shape (F >= 1, {n_ch}), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise LimbctlError("motion must be finite (no NaN or inf)")
    kids: dict[int, list[int]] = {j: [] for j in range(len(clip.names))}
    for j, p in enumerate(clip.parents):
        if p >= 0:
            kids[p].append(j)
    lines = ["HIERARCHY"]

    def vec(v) -> str:
        return " ".join(f"{float(x) + 0.0:.6f}" for x in v)

    def write(j: int, depth: int) -> None:
        ind = "\t" * depth
        lines.append(f"{ind}{'ROOT' if clip.parents[j] < 0 else 'JOINT'} {clip.names[j]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}\tOFFSET {vec(clip.offsets[j])}")
        ch = clip.channels[j]
        if ch or clip.parents[j] < 0:
            lines.append(f"{ind}\tCHANNELS {len(ch)}{' ' if ch else ''}{' '.join(ch)}")
        for c in kids[j]:
            write(c, depth + 1)
        if clip.end_sites[j] is not None:
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{", f"{ind}\t\tOFFSET {vec(clip.end_sites[j])}", f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    write(0, 0)
    lines += ["MOTION", f"Frames: {m.shape[0]}", f"Frame Time: {frame_time:.9f}"]
    fmt = " ".join(["%.6f"] * n_ch)
    lines += [fmt % tuple(row) for row in m + 0.0]
    return "\n".join(lines) + "\n"


def bvh_text_root(model: mujoco.MjModel, qpos: np.ndarray, fps: float, root_pos: np.ndarray,
                  root_quat: np.ndarray) -> str:
    """:func:`bvh_text` of a model whose fixed root body was moved kinematically (``limbctl track --root follow``).

    Parameters
    ----------
    model, qpos, fps
        As for :func:`bvh_text`; the root must be a body without joints.
    root_pos : ndarray, shape (T, 3)
        The root body's world position per frame [m, MuJoCo axes].
    root_quat : ndarray, shape (T, 4)
        Its world orientation per frame (w, x, y, z).
    """
    from scipy.spatial.transform import Rotation

    check_positive("fps", fps, "1/s")
    skeleton = skeleton_from_model(model)
    if skeleton.root_motion is not RootMotion.FIXED:
        raise LimbctlError("bvh_text_root: the root body has joints; its motion is in qpos (use bvh_text)")
    values = motion_channels(skeleton, qpos)
    T = values.shape[0]
    pos, quat = np.asarray(root_pos, float), np.asarray(root_quat, float)
    if pos.shape != (T, 3) or quat.shape != (T, 4) or not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
        raise LimbctlError(f"root_pos and root_quat must be finite with shapes ({T}, 3) and ({T}, 4)")
    values[:, 0:3] = pos @ MJ_TO_BVH.T
    r_bvh = MJ_TO_BVH @ Rotation.from_quat(quat[:, [1, 2, 3, 0]]).as_matrix() @ MJ_TO_BVH.T
    order = "".join(c.axis.value for c in skeleton.joints[0].rotations)
    values[:, 3:6] = np.unwrap(Rotation.from_matrix(r_bvh).as_euler(order, degrees=True), period=360.0, axis=0)
    lines = _hierarchy_lines(skeleton)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / fps:.9f}"]
    fmt = " ".join(["%.9f"] * 3 + ["%.6f"] * (values.shape[1] - 3))
    lines += [fmt % tuple(row) for row in values + 0.0]
    return "\n".join(lines) + "\n"
