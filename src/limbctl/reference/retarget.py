"""Retargeting a BVH clip onto the avatar's hinge angles.

What is transferred: segment orientations
-----------------------------------------
Each avatar body (pelvis, torso, head, upper arm, ...) takes the orientation of
its mapped BVH joint (:mod:`limbctl.reference.maps`); the hinge chain of the
avatar joint between two bodies then gets their relative rotation. This is the
way biomechanics computes joint angles from segment frames (the ISB joint
coordinate systems, Wu et al. 2002, 2005, J Biomech 35:543, 38:981), in five steps:

1. **Axes.** The clip's up is the direction from its pelvis to its head (or
   torso) joint and its left the direction from its right to its left thigh (or
   upper arm), in the rest pose (OFFSETs only). The rotation ``A`` taking them
   to the avatar's (z up, +y left, +x forward) makes the clip's world the
   avatar's, whatever axes the exporter used (Y-up facing +Z, Z-up, ...).
2. **Rest-pose alignment.** For a body with a mapped child, the rest-pose bone
   direction of the clip (from the body's BVH joint to the child's, in the
   avatar's axes) and of the avatar (the child's ``body_pos``) differ, e.g. by
   90 degrees for the arms of a T-pose. ``C_b`` takes the avatar's bone onto
   the clip's, turned the least way from where the parent's ``C`` puts it
   (``Rotation.align_vectors``), so that down a chain the twist about the bone
   is the parent's. The child chosen is the mapped child with the longest rest
   offset (the torso's: the head). The torso's twist is the one that takes the
   avatar's left-right line of its upper arms onto the clip's. Leaves (head,
   hands, feet), whose End Site lengths and directions exporters choose freely,
   take their parent's ``C``: they are taken to be in line with it at rest, as
   in a T-pose or A-pose. The pelvis has ``C = I``.

   *A rest pose that does not stand* (a thigh's bone, or without legs an upper
   arm's, within 60 degrees of up; exporters that give every joint a frame with
   its bone along local X, MotionBuilder / HumanIK as in LaFAN1, string the bones
   along X at zero channels, legs and arms up, and carry the standing pose in the
   channel values) gives the bones' directions but not their twists. Then the
   twist of a branch (thigh, upper arm), and of any bone the rest pose turns more
   than 120 degrees from where its parent's ``C`` puts it, comes from the motion:
   the axis its child's first hinge (knee, elbow) turns about, the principal axis
   of that joint's rotations about their mean, onto the hinge's axis, of its two
   signs the one inside the hinge's range; where that joint turns less than
   :data:`MOTION_AXIS_MIN_DEG`, from the body's own joint, untwisted in its mean
   pose. A leaf takes its mean pose over the clip relative to its parent as the
   avatar's neutral; the clip's up and left (step 1, for the root) are their
   mean directions over the motion, and its size the first frame's extent.
3. **Orientations.** ``W_b(t) = A G_b(t) A^T C_b``, ``G_b`` the BVH joint's
   world orientation at frame ``t``. An avatar standing as the clip's actor
   stands results: the clip's rest pose itself (all channels zero) gives a T-pose
   clip's 90 degrees of shoulder abduction, and an actor with arms at the sides
   gives the avatar's anatomical pose (all hinges 0).
4. **Hinges.** ``L_b = W_parent^-1 W_b`` goes to the body's hinge chain, which
   MuJoCo composes intrinsically in declaration order
   (``L = R(a1, q1) R(a2, q2) R(a3, q3)``, :mod:`limbctl.io.bvh`):

   * three hinges: the exact Euler decomposition in the hinge order
     (``Rotation.as_euler``, intrinsic). Of the two solutions the one inside
     the joint's ranges (least violation) is kept; ties keep scipy's (middle
     angle within +-90 degrees). Over time the branch is kept continuous: of
     two consecutive frames, each frame takes the solution nearest the previous
     frame's, so a whole run of frames (a *segment*: frames whose nearest
     solutions lie within :data:`LINK_DEG` of each other) is on one branch,
     the one with the least range violation over the segment. Choosing per
     frame would jump between the branches (130-186 degrees in one frame)
     wherever their violations cross. At a middle angle of +-90 degrees (e.g. the
     shoulder abducted 90 degrees, the avatar's Cardan gimbal lock) the first
     and third hinges turn about one axis and only their sum (or difference) is
     defined: within :data:`GIMBAL_COS` of it the third is interpolated
     (linear in time) between the nearest well-defined frames and the first
     solved exactly. Near the lock the split is ill-conditioned (a 0.1 deg error of
     the clip moves flexion and rotation by 0.1 / cos(middle) deg, in
     opposite directions); the rotation itself stays exact;
   * one hinge about ``a``: the twist of the swing-twist decomposition
     ``L = S T(a)``; the swing ``S`` is dropped;
   * two hinges ``a1, a2`` (perpendicular): ``L = S T(a2)``, then ``S``'s twist
     about ``a1``; exact when ``L`` is such a pair.

   The **residual** is the angle of ``R_hinges(q)^-1 L`` per frame [deg]: what
   the avatar's joint cannot do (elbow abduction, wrist deviation, a neck's
   lateral bend, a knee's rotation, ...). It is measured before clipping.
5. **Ranges.** Each angle is unwrapped over a segment (no 360-degree jumps
   between linked frames), the segment taken by the multiple of 360 degrees
   that brings its mean nearest the range's centre, then clipped to the range;
   the fraction of frames clipped is reported per hinge. A change of more than
   :data:`JUMP_DEG` between two frames that remains in the clipped angles is
   reported (:meth:`Retargeted.jumps`): a discontinuity of the clip itself.

BVH joints that are not mapped are **folded** when a mapped joint lies below
them (clavicles into the shoulder, extra spine and neck links into the spine
and neck, a reference node above the hips into the root) or **dropped**
(toes, fingers, End Sites below a mapped leaf); both are listed.

Root and units
--------------
``RootMode.FOLLOW`` gives the pelvis trajectory: its orientation ``W_pelvis``
and the clip's pelvis position in metres in the avatar's axes. The unit is
detected from the skeleton's size: the rest pose's extent along the up axis
(joints and End Sites) against the avatar's measured the same way, choosing
among metre, centimetre, millimetre and inch (a 2.54 to 10x spacing, so a
skeleton 0.6 to 1.6 times the avatar's size is classified right).
``RootMode.FIXED`` gives none (the avatar's pelvis stays welded).

Use ``scipy.spatial.transform.Rotation`` throughout (vectorized over frames).
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

import mujoco
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, RotationSpline

from limbctl.errors import LimbctlError, check_enum, check_positive
from limbctl.reference.bvh_read import BvhClip
from limbctl.reference.maps import ResolvedMap, SkeletonMap, detect_map, load_map, resolve


GIMBAL_COS = 1e-5
"""|cos| of a three-hinge chain's middle angle below which its first and third hinges are taken as locked
(middle angle within 0.0006 deg of +-90 deg). Above it, a BVH file's 1e-6 deg rounding (1.7e-8 rad) splits
them within 1.7e-8 / |cos| rad, at most 0.1 deg; below it the split is set by continuity (see :func:`decompose`)."""


LINK_DEG = 90.0
"""Two consecutive frames are taken as one continuous motion (the branch and the whole turns of the second
follow the first) when the nearer of the second frame's Euler solutions lies within this distance of the first
frame's angles [deg, summed over the chain's hinges]. At 30 fps it takes 2700 deg/s summed over three hinges to
break a link; a branch flip moves the angles by 130-360 deg and independent poses are mostly further apart."""

JUMP_DEG = 45.0
"""A hinge angle changing by more than this between two frames [deg] is reported as a jump of the reference
(1350 deg/s at 30 fps, above the fastest joint rotations of walking, running and dancing; a branch flip or a
frame missing from the clip gives 100 deg and more)."""


MOTION_AXIS_MIN_DEG = 2.0
"""A joint's motion axis is estimated from the clip only when it turns at least this much RMS about its mean
[deg]; below it the parent joint's mean pose is taken as untwisted."""


ESTIMATE_FRAMES = 1000
"""What is estimated from the motion (a joint's axis, a leaf's mean pose) is taken over at most this many frames
spread evenly over the clip [-]."""


class RootMode(Enum):
    """What the reference does with the clip's root."""

    FOLLOW = "follow"
    """Give the pelvis trajectory (position [m] and orientation) for a kinematic root."""
    FIXED = "fixed"
    """No root trajectory: the avatar's pelvis stays in place (the default for a gesture)."""
    PHYSICS = "physics"
    """The pelvis on a free joint, standing on the floor through its feet's contacts; the root holds its
    start pose through the contacts alone (``animate/track --root physics``; :mod:`limbctl.control.ground`)."""


class LengthUnit(Enum):
    """A BVH file's length unit; the value is metres per unit."""

    METRE = 1.0
    CENTIMETRE = 0.01
    MILLIMETRE = 0.001
    INCH = 0.0254
    CMU_ASF = 0.0254 / 0.45
    """The CMU database's ASF unit (``length 0.45``: 1/0.45 inch), which its BVH conversions keep. Never
    detected (it lies 2.2x from the inch): a CMU clip is read as inches unless given ``unit=LengthUnit.CMU_ASF``."""


DETECTED_UNITS = (LengthUnit.METRE, LengthUnit.CENTIMETRE, LengthUnit.MILLIMETRE, LengthUnit.INCH)
"""The units :func:`retarget` chooses from."""


@dataclass(frozen=True)
class Hinge:
    """One avatar hinge.

    Attributes
    ----------
    name : str
        MuJoCo joint name.
    index : int
        Column in the angle arrays (qpos order).
    axis : ndarray, shape (3,)
        Unit axis in the body frame (a signed principal axis).
    lo, hi : float
        Range [rad].
    """

    name: str
    index: int
    axis: np.ndarray
    lo: float
    hi: float


@dataclass(frozen=True)
class Segment:
    """One avatar body and the hinges that join it to its parent.

    Attributes
    ----------
    body : str
    parent : str or None
    rest_offset : ndarray, shape (3,)
        ``body_pos`` relative to the parent [m, avatar axes].
    hinges : tuple of Hinge
        In declaration (composition) order.
    joint : str
        Anatomical joint name (``shoulder_r`` for ``shoulder_flex_r``, ...; the body's name otherwise).
    """

    body: str
    parent: str | None
    rest_offset: np.ndarray
    hinges: tuple[Hinge, ...]
    joint: str


_DOF = re.compile(r"^(.+?)_(flex|abd|rot|lateral|twist|dev)(_[a-z])?$")


def _joint_label(body: str, hinge_names: list[str]) -> str:
    labels = set()
    for n in hinge_names:
        m = _DOF.match(n)
        labels.add(m.group(1) + (m.group(3) or "") if m else body)
    return labels.pop() if len(labels) == 1 else body


def avatar_segments(model: mujoco.MjModel) -> tuple[Segment, ...]:
    """The model's bodies (world excluded) as segments, parents first.

    Raises
    ------
    LimbctlError
        If a joint is not a hinge about a principal axis at the body origin, or a
        body frame is rotated from its parent's at qpos0 (as the BVH writer requires).
    """
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}" for b in range(model.nbody)]
    out = []
    for b in range(1, model.nbody):
        q = np.asarray(model.body_quat[b])
        if np.max(np.abs(np.abs(q) - [1, 0, 0, 0])) > 1e-9:
            raise LimbctlError(f"body {names[b]!r}: body_quat is not identity; retargeting needs aligned body frames")
        hinges = []
        for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
            jn = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
            axis = np.asarray(model.jnt_axis[j], dtype=float)
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or np.sort(np.abs(axis))[1] > 1e-9:
                raise LimbctlError(f"joint {jn!r}: retargeting needs hinges about +-x, +-y or +-z")
            lo, hi = (float(x) for x in model.jnt_range[j]) if model.jnt_limited[j] else (-math.pi, math.pi)
            hinges.append(Hinge(jn, int(model.jnt_qposadr[j]), axis / np.linalg.norm(axis), lo, hi))
        axes = [int(np.argmax(np.abs(h.axis))) for h in hinges]
        if len(set(axes)) != len(axes):
            raise LimbctlError(f"body {names[b]!r}: two hinges about one axis; retargeting needs distinct axes")
        parent = int(model.body_parentid[b])
        out.append(
            Segment(
                body=names[b],
                parent=names[parent] if parent > 0 else None,
                rest_offset=np.array(model.body_pos[b], dtype=float),
                hinges=tuple(hinges),
                joint=_joint_label(names[b], [h.name for h in hinges]),
            )
        )
    return tuple(out)


# ----------------------------------------------------------------------------- result records
def _frozen(a) -> np.ndarray:
    a = np.asarray(a, dtype=float)  # no copy of the (large) sampled arrays
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class RootTrajectory:
    """The clip's pelvis, per frame (``RootMode.FOLLOW``).

    Attributes
    ----------
    position_m : ndarray, shape (F, 3)
        Pelvis (root joint) position [m], avatar world axes (z up, +x forward).
    orientation : ndarray, shape (F, 4)
        Pelvis orientation in the avatar's world, unit quaternion (w, x, y, z) as MuJoCo stores it.
    scale : float
        Avatar size / clip skeleton size [-]: multiply displacements by it to move
        the avatar's pelvis in proportion to its own size.
    """

    position_m: np.ndarray
    orientation: np.ndarray
    scale: float


@dataclass(frozen=True, eq=False)
class Alignment:
    """What :func:`retarget` fixed from the rest pose, kept so the avatar's angles can be put back on the clip
    (:func:`limbctl.reference.inverse.clip_motion`).

    Attributes
    ----------
    axes : Rotation
        ``A``: the clip's rest-pose axes to the avatar's (step 1; the world's too unless the rest does not stand).
    corrections : dict of str to Rotation
        ``C_b`` of every avatar body (step 2).
    joint_of : dict of str to int
        Avatar body -> index of its BVH joint in the clip.
    segments : tuple of Segment
        The avatar's bodies and hinges, parents first.
    """

    axes: Rotation
    corrections: dict
    joint_of: dict
    segments: tuple


@dataclass(frozen=True, eq=False)
class ReferenceSamples:
    """The reference at the control period.

    Attributes
    ----------
    t : ndarray, shape (N,)
        Time from the clip's first frame [s].
    q, qd, qdd : ndarray, shape (N, n_joints)
        Angles [rad], rates [rad/s], accelerations [rad/s^2]. Where the spline
        overshoots a range between frames, ``q`` is clipped and ``qd``, ``qdd`` are 0.
    root_position_m, root_velocity_m_s : ndarray, shape (N, 3) or None
        Pelvis position [m] and velocity [m/s] (cubic spline), ``RootMode.FOLLOW`` only.
    root_orientation : ndarray, shape (N, 4) or None
        Pelvis orientation (w, x, y, z) (``scipy`` RotationSpline), ``RootMode.FOLLOW`` only.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    root_position_m: np.ndarray | None = None
    root_velocity_m_s: np.ndarray | None = None
    root_orientation: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Retargeted:
    """A clip retargeted onto the avatar.

    Attributes
    ----------
    source : str
        The clip's file.
    map_name : str
        The skeleton map used.
    joint_names : tuple of str
        The avatar's hinges, in column (qpos) order.
    angles : ndarray, shape (F, n_joints)
        Hinge angles per frame, clipped to the ranges [rad].
    frame_time : float
        [s].
    ranges : ndarray, shape (n_joints, 2)
        Hinge ranges [rad].
    joints : tuple of str
        Anatomical joints (hinge chains), columns of :attr:`residual_deg`.
    residual_deg : ndarray, shape (F, len(joints))
        Rotation the hinge chain cannot make, per frame [deg] (before clipping).
    clip_fraction : ndarray, shape (n_joints,)
        Fraction of frames whose angle was clipped to the range [-].
    folded : tuple of (str, str)
        Unmapped BVH joints and the anatomical joint (or ``"root"``) their rotation went into.
    dropped : tuple of str
        Unmapped BVH joints with no mapped joint below: their rotation is lost.
    undriven : tuple of str
        Anatomical joints the map does not drive (their hinges stay 0).
    missing : tuple of str
        Extremities (avatar bodies: head, hands, feet) the map names but the clip lacks; their joints are undriven.
    unit : LengthUnit
        The clip's length unit (detected or given).
    clip_height_m : float
        The clip's rest-pose extent along its up axis [m].
    root : RootTrajectory or None
        ``RootMode.FOLLOW`` only.
    alignment : Alignment or None
        The rest-pose alignment, for writing angles back on the clip's skeleton.
    """

    source: str
    map_name: str
    joint_names: tuple[str, ...]
    angles: np.ndarray
    frame_time: float
    ranges: np.ndarray
    joints: tuple[str, ...]
    residual_deg: np.ndarray
    clip_fraction: np.ndarray
    folded: tuple[tuple[str, str], ...]
    dropped: tuple[str, ...]
    undriven: tuple[str, ...]
    unit: LengthUnit
    clip_height_m: float
    root: RootTrajectory | None = None
    alignment: Alignment | None = None
    missing: tuple[str, ...] = ()
    _splines: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_frames(self) -> int:
        return int(self.angles.shape[0])

    @property
    def times(self) -> np.ndarray:
        """Frame times from the first frame [s]."""
        return np.arange(self.n_frames) * self.frame_time

    def residual_rms_deg(self) -> dict[str, float]:
        """RMS over frames of each joint's residual [deg]."""
        return {j: float(np.sqrt(np.mean(self.residual_deg[:, k] ** 2))) for k, j in enumerate(self.joints)}

    def residual_max_deg(self) -> dict[str, float]:
        """Largest residual of each joint [deg]."""
        return {j: float(np.max(self.residual_deg[:, k])) for k, j in enumerate(self.joints)}

    def jumps(self, threshold_deg: float = JUMP_DEG) -> dict[str, dict]:
        """Changes of a hinge angle above ``threshold_deg`` [deg] between two frames of :attr:`angles`, per hinge
        that has any: ``{"count", "times_s"`` (the later frame's, the first 20), ``"max_deg"}``."""
        d = np.degrees(np.abs(np.diff(self.angles, axis=0)))
        out = {}
        for k in np.flatnonzero((d > threshold_deg).any(axis=0)):
            at = np.flatnonzero(d[:, k] > threshold_deg)
            out[self.joint_names[k]] = {"count": int(at.size), "times_s": [float(t) for t in self.times[at[:20] + 1]],
                                        "max_deg": float(d[:, k].max())}
        return out

    def summary(self) -> dict:
        """JSON-ready report: map, unit, per-joint residual (RMS, max) [deg], clipped fraction per hinge, joint lists,
        the reference's jumps (:meth:`jumps`)."""
        return {
            "source": self.source,
            "skeleton_map": self.map_name,
            "frames": self.n_frames,
            "frame_time_s": self.frame_time,
            "unit": self.unit.name.lower(),
            "clip_height_m": self.clip_height_m,
            "residual_rms_deg": self.residual_rms_deg(),
            "residual_max_deg": self.residual_max_deg(),
            "clip_fraction": {n: float(f) for n, f in zip(self.joint_names, self.clip_fraction)},
            "folded": {b: j for b, j in self.folded},
            "dropped": list(self.dropped),
            "undriven": list(self.undriven),
            "missing": list(self.missing),
            "jump_threshold_deg": JUMP_DEG,
            "jumps": self.jumps(),
        }

    def spline(self) -> CubicSpline:
        """Cubic spline (not-a-knot) through the frames' angles, ``t`` from the first frame [s] -> [rad]."""
        if self.n_frames < 2:
            raise LimbctlError(f"{self.source}: a reference spline needs at least 2 frames, the clip has 1")
        if "q" not in self._splines:
            self._splines["q"] = CubicSpline(self.times, self.angles, axis=0)
        return self._splines["q"]

    def sample(self, dt: float, t_start: float = 0.0, duration: float | None = None) -> ReferenceSamples:
        """The reference at control period ``dt`` [s] from ``t_start`` [s] for ``duration`` [s] (default: to the end).

        Angles, rates and accelerations come from :meth:`spline` (C2: the
        acceleration fed forward is continuous).
        """
        check_positive("dt", dt, "s")
        end = self.times[-1]
        if not (np.isfinite(t_start) and 0.0 <= t_start <= end):
            raise LimbctlError(f"--start must be within [0, {end:g}] s (the clip's length), got {t_start!r}")
        if duration is None:
            duration = end - t_start
        elif not (np.isfinite(duration) and 0.0 < duration <= end - t_start + 1e-9):
            raise LimbctlError(f"--duration must be within (0, {end - t_start:g}] s after --start, got {duration!r}")
        n = int(math.floor(duration / dt + 1e-6)) + 1  # a last period short by round-off still counts
        t = np.minimum(t_start + np.arange(n) * dt, end)
        sp = self.spline()
        q, qd, qdd = sp(t), sp(t, 1), sp(t, 2)
        lo, hi = self.ranges[:, 0], self.ranges[:, 1]
        out = (q < lo) | (q > hi)
        q = np.clip(q, lo, hi)
        qd[out] = 0.0
        qdd[out] = 0.0
        kw = {}
        if self.root is not None:
            ps = CubicSpline(self.times, self.root.position_m, axis=0)
            rs = RotationSpline(self.times, Rotation.from_quat(self.root.orientation[:, [1, 2, 3, 0]]))
            kw = dict(
                root_position_m=_frozen(ps(t)),
                root_velocity_m_s=_frozen(ps(t, 1)),
                root_orientation=_frozen(rs(t).as_quat()[:, [3, 0, 1, 2]]),
            )
        return ReferenceSamples(_frozen(t), _frozen(q), _frozen(qd), _frozen(qdd), **kw)


# ----------------------------------------------------------------------------- decomposition
def _wrap_to(q: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``q`` plus the multiple of 2 pi that brings it nearest ``centre``."""
    return centre + np.mod(q - centre + math.pi, 2 * math.pi) - math.pi


def _violation(q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.sum(np.maximum(lo - q, 0.0) + np.maximum(q - hi, 0.0), axis=-1)


def _ang(d: np.ndarray) -> np.ndarray:
    """Angle differences taken into [-pi, pi)."""
    return np.mod(d + math.pi, 2 * math.pi) - math.pi


def _segments(link: np.ndarray) -> np.ndarray:
    """Segment index of each frame from ``link`` (F,): frame ``t`` continues frame ``t - 1`` where ``link[t]``."""
    return np.cumsum(~link)  # link[0] is False: frame 0 opens segment 1


def _branches(q1: np.ndarray, q2: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which of two Euler solutions ``q1``, ``q2`` (F, 3) [rad] each frame takes (True: ``q2``), continuous over time.

    The two solutions of a frame are the same distance apart from those of the previous frame crosswise as
    straight (``q2`` is ``q1`` turned half a turn about the first and third hinges and mirrored in the middle
    one), so whether the nearest solution *switches* branch between two frames does not depend on the branch
    taken: the branch is a running parity of the switches (vectorized), flipped as a whole per segment (linked
    frames, :data:`LINK_DEG`) to the least range violation (ties: ``q1`` at the segment's first frame).
    """
    same = np.abs(_ang(q1[1:] - q1[:-1])).sum(axis=1)
    cross = np.abs(_ang(q1[1:] - q2[:-1])).sum(axis=1)
    link = np.concatenate([[False], np.minimum(same, cross) < math.radians(LINK_DEG)])
    parity = np.cumsum(np.concatenate([[False], link[1:] & (cross < same)])) % 2 == 1
    seg = _segments(link)
    first = np.flatnonzero(~link)
    rel = parity ^ parity[first][seg - 1]  # parity from the segment's first frame (which takes q1)
    v1, v2 = _violation(q1, lo, hi), _violation(q2, lo, hi)
    m = seg.max() + 1
    stay = np.bincount(seg, np.where(rel, v2, v1), m)
    flip = np.bincount(seg, np.where(rel, v1, v2), m)
    return rel ^ (flip < stay - 1e-12)[seg]


def _unwrap(q: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``q`` (F, k) [rad] without whole-turn jumps between linked frames (changes within :data:`LINK_DEG` summed
    over the hinges), each segment moved by the whole turns that bring its mean nearest ``centre``."""
    if q.shape[0] < 2 or q.shape[1] == 0:
        return q
    turn = 2 * math.pi
    d = q[1:] - q[:-1]
    link = np.concatenate([[False], np.abs(_ang(d)).sum(axis=1) < math.radians(LINK_DEG)])
    seg = _segments(link)
    k = np.zeros_like(q)
    k[1:] = np.where(link[1:, None], np.round((q[:-1] - q[1:]) / turn), 0.0)  # whole turns added at each frame
    cs = np.cumsum(k, axis=0)
    first = np.flatnonzero(~link)
    out = q + turn * (cs - cs[first][seg - 1])
    m = seg.max() + 1
    mean = np.stack([np.bincount(seg, out[:, j], m) / np.maximum(np.bincount(seg, None, m), 1)
                     for j in range(q.shape[1])], axis=1)
    return out + turn * np.round((centre - mean) / turn)[seg]


def _twist(rot: Rotation, axis: np.ndarray) -> np.ndarray:
    """Twist angle about ``axis`` (unit, body frame) of the swing-twist split ``rot = S T(axis)`` [rad]."""
    xyzw = rot.as_quat()
    return 2.0 * np.arctan2(xyzw[:, :3] @ axis, xyzw[:, 3])


def _chain(hinges: tuple[Hinge, ...], q: np.ndarray) -> Rotation:
    """``R(a1, q1) R(a2, q2) ...`` per frame."""
    out = Rotation.from_rotvec(q[:, :1] * hinges[0].axis[None, :])
    for k, h in enumerate(hinges[1:], start=1):
        out = out * Rotation.from_rotvec(q[:, k : k + 1] * h.axis[None, :])
    return out


def decompose(local: Rotation, hinges: tuple[Hinge, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Hinge angles [rad] (wrapped nearest each range's centre, not clipped) and residual [deg] of ``local``.

    See the module docstring for the three cases.
    """
    n = len(local)
    k = len(hinges)
    lo = np.array([h.lo for h in hinges])
    hi = np.array([h.hi for h in hinges])
    centre = 0.5 * (lo + hi)
    if k == 0:
        return np.zeros((n, 0)), np.degrees(local.magnitude())
    if k == 1:
        q = _twist(local, hinges[0].axis)[:, None]
    elif k == 2:
        t2 = _twist(local, hinges[1].axis)
        swing = local * Rotation.from_rotvec(-t2[:, None] * hinges[1].axis[None, :])
        q = np.stack([_twist(swing, hinges[0].axis), t2], axis=1)
    elif k == 3:
        idx = [int(np.argmax(np.abs(h.axis))) for h in hinges]
        sign = np.array([np.sign(h.axis[i]) for h, i in zip(hinges, idx)])
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Gimbal lock detected")
            th = local.as_euler("".join("XYZ"[i] for i in idx), degrees=False)
        alt = np.stack([th[:, 0] + math.pi, math.pi - th[:, 1], th[:, 2] + math.pi], axis=1)
        q1 = _wrap_to(th * sign, centre)
        q2 = _wrap_to(alt * sign, centre)
        use_alt = _branches(q1, q2, lo, hi)
        q = np.where(use_alt[:, None], q2, q1)
        # At the gimbal lock only q1 +- q3 is defined; scipy's q3 = 0 would jump. Interpolate q3 (linear in
        # time) between the nearest well-defined frames and solve q1 exactly: R(a1, q1) = L (R(a2, q2) R(a3, q3))^-1.
        lock = np.abs(np.cos(th[:, 1])) < GIMBAL_COS
        if lock.any() and not lock.all():
            good = np.flatnonzero(~lock)
            bad = np.flatnonzero(lock)
            q[bad, 2] = np.interp(bad, good, q[good, 2])
            rest = _chain(hinges[1:], q[bad, 1:])
            q[bad, 0] = _twist(local[bad] * rest.inv(), hinges[0].axis)
    else:  # pragma: no cover - avatar_segments refuses it
        raise LimbctlError("more than three hinges in one body")
    q = _unwrap(_wrap_to(q, centre), centre)
    residual = np.degrees((_chain(hinges, q).inv() * local).magnitude())
    return q, residual


# ----------------------------------------------------------------------------- retarget
def _shortest_arc(src: np.ndarray, dst: np.ndarray) -> Rotation:
    """Smallest rotation taking direction ``src`` onto direction ``dst`` (scipy: one pair of vectors)."""
    rot, _ = Rotation.align_vectors(np.asarray(dst, dtype=float)[None, :], np.asarray(src, dtype=float)[None, :])
    return rot


def _avatar_extent(model: mujoco.MjModel) -> float:
    """The avatar's rest-pose extent along z of body origins and BVH End Sites [m] (as measured for a clip)."""
    from limbctl.io.bvh import MJ_TO_BVH, skeleton_from_model

    sk = skeleton_from_model(model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    zs = [float(data.xpos[j.body_id][2]) for j in sk.joints]
    for j in sk.joints:
        if j.end_site is not None:
            zs.append(float(data.xpos[j.body_id][2] + (MJ_TO_BVH.T @ np.asarray(j.end_site))[2]))
    return max(zs) - min(zs)


def _resolve_map(skeleton, clip: BvhClip, segments: tuple[Segment, ...]) -> ResolvedMap:
    bodies = tuple(s.body for s in segments)
    parent_body = {s.body: s.parent for s in segments}
    if skeleton is None:
        return detect_map(clip, bodies, parent_body)
    smap = skeleton if isinstance(skeleton, SkeletonMap) else load_map(skeleton, bodies)
    return resolve(smap, clip, parent_body)


def _axis_joints(clip: BvhClip, joint_of: dict[str, int], rest: np.ndarray, src: str) -> tuple[int, int, int]:
    """BVH joints giving the clip's up (pelvis to head or torso) and left (a right-to-left pair): top, left, right."""
    top = next((joint_of[b] for b in ("head", "torso") if b in joint_of), None)
    pairs = [("thigh_l", "thigh_r"), ("upper_arm_l", "upper_arm_r"), ("shank_l", "shank_r"), ("forearm_l", "forearm_r")]
    side = next(((joint_of[l], joint_of[r]) for l, r in pairs if l in joint_of and r in joint_of
                 and np.linalg.norm(rest[joint_of[l]] - rest[joint_of[r]]) > 1e-9), None)  # fmt: skip
    if top is None or side is None:
        raise LimbctlError(
            f"{clip.source}: map {src!r} must name the head or torso and a left/right pair (thighs or upper arms) "
            f"to find the clip's up and left"
        )
    return top, side[0], side[1]


def _axes(clip: BvhClip, up: np.ndarray, left: np.ndarray) -> Rotation:
    """The rotation taking the clip's ``up`` and ``left`` (orthogonalized) to the avatar's z and y."""
    if not np.linalg.norm(up) >= 1e-9:
        raise LimbctlError(f"{clip.source}: the head/torso joint sits at the pelvis in the rest pose; no up direction")
    z = up / np.linalg.norm(up)
    y = left - np.dot(left, z) * z
    if not np.linalg.norm(y) >= 1e-9 * np.linalg.norm(left):
        raise LimbctlError(f"{clip.source}: the clip's left-right direction is parallel to its up direction")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return Rotation.from_matrix(np.stack([x, y, z]))  # rows: the avatar's axes in the clip's coordinates


def _frame(u: np.ndarray, a: np.ndarray, d: np.ndarray, k: np.ndarray) -> Rotation | None:
    """The rotation taking ``u`` onto ``d`` exactly and ``a`` (its part normal to ``u``) onto ``k``'s part normal to
    ``d``; None where a secondary direction is (nearly) parallel to its primary."""

    def basis(x, y):
        x = x / np.linalg.norm(x)
        y = y - np.dot(y, x) * x
        if np.linalg.norm(y) < 1e-6:
            return None
        y = y / np.linalg.norm(y)
        return np.stack([x, y, np.cross(x, y)], axis=1)

    src, dst = basis(u, a), basis(d, k)
    return None if src is None or dst is None else Rotation.from_matrix(dst @ src.T)


def _motion_axis(rel: Rotation) -> np.ndarray | None:
    """Principal axis of a joint's motion ``rel`` (F rotations, child in parent): the axis about which it turns
    most about its mean (eigenvector of the rotation vectors' second moment); None if it turns less than
    :data:`MOTION_AXIS_MIN_DEG` RMS."""
    rv = (rel * rel.mean().inv()).as_rotvec()
    w, v = np.linalg.eigh(rv.T @ rv / max(len(rel), 1))
    return v[:, -1] if math.sqrt(max(w[-1], 0.0)) >= math.radians(MOTION_AXIS_MIN_DEG) else None


def _pair_direction(segments, body: str, joint_of: dict[str, int], rest: np.ndarray, R_A: Rotation):
    """A left/right pair of mapped children of ``body`` (the torso's upper arms): their rest offset difference in
    the avatar and the clip (avatar axes), or None."""
    kids = {c.body: c for c in segments if c.parent == body and c.body in joint_of}
    for l_ in kids:
        r_ = l_[:-2] + "_r"
        if l_.endswith("_l") and r_ in kids:
            d = R_A.apply(rest[joint_of[l_]] - rest[joint_of[r_]])
            return kids[l_].rest_offset - kids[r_].rest_offset, d
    return None


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 0 else v


def _positions(clip: BvhClip, G: dict[int, Rotation], joints: list[int]) -> dict[int, np.ndarray]:
    """World positions per frame (F, 3) [file units] of ``joints`` (parents first, with their ancestors)."""
    pos: dict[int, np.ndarray] = {}
    for j in joints:
        t = clip.local_translations(j)
        p = clip.parents[j]
        pos[j] = t if p < 0 else pos[p] + G[p].apply(t)
    return pos


def _pose(clip: BvhClip, frame: int) -> np.ndarray:
    """World positions of every joint and End Site at one frame [file units], shape (J + E, 3)."""
    rots: list[Rotation] = []
    pts = []
    for j, p in enumerate(clip.parents):
        cols = [clip.channel_start[j] + k for k, c in enumerate(clip.channels[j]) if c.endswith("rotation")]
        loc = (Rotation.from_euler(clip.rotation_order(j), clip.motion[frame, cols], degrees=True) if cols
               else Rotation.identity())
        t = clip.local_translations(j)[frame]
        rots.append(loc if p < 0 else rots[p] * loc)
        pts.append(t if p < 0 else pts[p] + rots[p].apply(t))
    ends = [pts[j] + rots[j].apply(np.asarray(e)) for j, e in enumerate(clip.end_sites) if e is not None]
    return np.array(pts + ends)


def _correction(s: Segment, segments, joint_of, rest, R_A: Rotation, G, C_parent: Rotation, V_parent: Rotation,
                standing: bool) -> Rotation:
    """``C_b`` of a mapped body (step 2): its bone onto the clip's, the twist about it from the parent's correction,
    from a left/right pair of children (the torso's upper arms), or, for a branch (thigh, upper arm) of a rest
    pose that does not stand and wherever the rest pose turns the bone more than 120 degrees from where the
    parent's correction puts it (legs and arms strung up along X), from the axis its child's joint turns about
    in the motion (or, if that joint barely turns, so that the body's own joint has no twist about the bone in
    its mean pose); a leaf in line with its parent at a standing rest, or its mean pose over the clip relative
    to the parent where the rest does not stand (estimates over :data:`ESTIMATE_FRAMES` frames)."""
    b = joint_of[s.body]
    kids = [c for c in segments if c.parent == s.body and c.body in joint_of]
    kids = [c for c in kids if np.linalg.norm(rest[joint_of[c.body]] - rest[b]) > 1e-9]
    sub = np.unique(np.linspace(0, len(G[b]) - 1, ESTIMATE_FRAMES).round().astype(int))
    if not kids:
        if standing:
            return C_parent
        return R_A * (V_parent[sub].inv() * G[b][sub]).mean().inv()  # the mean of V_parent^-1 V_b is the identity
    c = max(kids, key=lambda c: float(np.linalg.norm(c.rest_offset)))
    d = R_A.apply(rest[joint_of[c.body]] - rest[b])
    u = C_parent.apply(c.rest_offset)
    arc = _shortest_arc(u, d) * C_parent  # the bone turned the least way from where the parent puts it
    pair = _pair_direction(segments, s.body, joint_of, rest, R_A)
    framed = None if pair is None else _frame(c.rest_offset, pair[0], d, pair[1])
    if framed is not None:
        return framed
    # a branch (a thigh or upper arm: not the longest child of its parent) of a rest pose that does not stand has
    # a twist about its bone that nothing in the rest pose gives; down a chain it follows the parent's
    siblings = [x for x in segments if x.parent == s.parent and x.body in joint_of]
    branch = max(siblings, key=lambda x: float(np.linalg.norm(x.rest_offset))) is not s
    if (np.dot(_unit(u), _unit(d)) > -0.5 and (standing or not branch)) or not c.hinges:  # within 120 deg
        return arc
    rel = G[b][sub].inv() * G[joint_of[c.body]][sub]
    k = _motion_axis(rel)
    if k is None:  # the child's joint barely turns: the body's own joint at its mean pose, without twist
        mean = (V_parent[sub].inv() * G[b][sub]).mean()  # the clip joint's local frame -> the parent body's
        return R_A * mean.inv() * _shortest_arc(c.rest_offset, (mean * R_A.inv()).apply(d))
    h = c.hinges[0]
    best = None
    for sign in (1.0, -1.0):
        cand = _frame(c.rest_offset, h.axis, d, sign * R_A.apply(k))
        if cand is None:
            continue
        child = cand.inv() * R_A * rel * R_A.inv() * cand
        v = float(_violation(_twist(child, h.axis)[:, None], np.array([h.lo]), np.array([h.hi])).sum())
        if best is None or v < best[0] - 1e-12:
            best = (v, cand)
    return arc if best is None else best[1]


def retarget(
    clip: BvhClip,
    skeleton: str | Path | SkeletonMap | None = None,
    model: mujoco.MjModel | None = None,
    root: RootMode = RootMode.FIXED,
    unit: LengthUnit | None = None,
) -> Retargeted:
    """Retarget ``clip`` onto ``model``'s hinges (see the module docstring).

    Parameters
    ----------
    clip : BvhClip
        From :func:`limbctl.reference.bvh_read.read_bvh`.
    skeleton : str, Path, SkeletonMap or None
        A shipped map's name, a map file, a parsed map, or None to detect it from the joint names.
    model : mujoco.MjModel or None
        The avatar (default: :func:`limbctl.models.avatar.build_model` at its reference size).
    root : RootMode
        ``FOLLOW`` adds the pelvis trajectory; ``FIXED`` (default) none.
    unit : LengthUnit or None
        The clip's length unit; None detects it from the skeleton's size.

    Raises
    ------
    LimbctlError
        No map fits, a map names joints the clip lacks or crosses its tree, or
        the rest pose gives no up/left direction (one line naming the file).
    """
    check_enum("root", root, RootMode)
    if model is None:
        from limbctl.models import avatar

        model = avatar.build_model()
    segments = avatar_segments(model)
    seg_of = {s.body: s for s in segments}
    res = _resolve_map(skeleton, clip, segments)
    joint_of = res.as_dict()
    if "pelvis" not in joint_of:
        raise LimbctlError(f"{clip.source}: map {res.map.name!r} must name the pelvis")
    rest = clip.rest_positions()
    top, side_l, side_r = _axis_joints(clip, joint_of, rest, res.map.name)
    R_A = _axes(clip, rest[top] - rest[joint_of["pelvis"]], rest[side_l] - rest[side_r])

    # world orientations of the BVH joints that lead to a mapped joint
    needed: set[int] = set()
    for j in joint_of.values():
        while j >= 0 and j not in needed:
            needed.add(j)
            j = clip.parents[j]
    G: dict[int, Rotation] = {}
    for j in sorted(needed):  # depth-first order: parents first
        loc = clip.local_rotations(j)
        p = clip.parents[j]
        G[j] = loc if p < 0 else G[p] * loc

    # Does the rest pose stand (legs down)? Exporters whose joint frames have their bones along local X
    # (MotionBuilder / HumanIK: LaFAN1) string all bones along X at zero channels, legs and arms up; the standing
    # pose is then in the channel values, and the world's up, the size and the leaves' neutral come from the motion.
    limbs = [[(joint_of[t], joint_of[k]) for t, k in pairs if t in joint_of and k in joint_of] for pairs in (
        (("thigh_l", "shank_l"), ("thigh_r", "shank_r")), (("upper_arm_l", "forearm_l"), ("upper_arm_r", "forearm_r")))]
    limbs = limbs[0] or limbs[1]  # the legs, else the arms: standing if none points within 60 deg of up
    standing = all(R_A.apply(_unit(rest[k] - rest[t]))[2] < 0.5 for t, k in limbs)
    R_W = R_A
    if standing:
        pts = [rest]
        for j, e in enumerate(clip.end_sites):
            if e is not None:
                pts.append(rest[j] + np.asarray(e)[None, :])
        heights = R_A.apply(np.vstack(pts))[:, 2]
    else:
        world = _positions(clip, G, sorted(needed))
        unit_dir = lambda v: v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)  # noqa: E731
        R_W = _axes(clip, unit_dir(world[top] - world[joint_of["pelvis"]]).mean(axis=0),
                    unit_dir(world[side_l] - world[side_r]).mean(axis=0))
        heights = R_W.apply(_pose(clip, 0))[:, 2]  # the first frame's extent along the motion's up

    # unit from the extent along the up axis
    extent = float(heights.max() - heights.min())
    if not extent > 0:
        raise LimbctlError(f"{clip.source}: the rest pose has no height along the clip's up axis")
    avatar_extent = _avatar_extent(model)
    if unit is None:
        unit = min(DETECTED_UNITS, key=lambda u: abs(math.log(extent * u.value / avatar_extent)))
    clip_height = extent * unit.value

    # rest-pose alignment; V_b = G_b A^T C_b is W_b = A V_b without the constant left factor, which cancels in
    # W_parent^-1 W_b: the hinges see V_parent^-1 V_b
    C: dict[str, Rotation] = {}
    V: dict[str, Rotation] = {}
    n = clip.n_frames
    R_A_inv = R_A.inv()
    for s in segments:
        if s.parent is None or s.body not in joint_of:
            C[s.body] = Rotation.identity() if s.parent is None else C[s.parent]
        else:
            C[s.body] = _correction(s, segments, joint_of, rest, R_A, G, C[s.parent], V[s.parent], standing)
        if s.body in joint_of:
            V[s.body] = G[joint_of[s.body]] * (R_A_inv * C[s.body])
        else:
            V[s.body] = V[s.parent] if s.parent is not None else R_A_inv * Rotation.identity(n)

    names = [""] * model.nq
    ranges = np.zeros((model.nq, 2))
    angles = np.zeros((n, model.nq))
    joints, residual, undriven = [], [], []
    for s in segments:
        if not s.hinges:
            continue
        for h in s.hinges:
            names[h.index] = h.name
            ranges[h.index] = (h.lo, h.hi)
        joints.append(s.joint)
        if s.body not in joint_of:
            undriven.append(s.joint)
            residual.append(np.zeros(n))
            continue
        local = V[s.parent].inv() * V[s.body] if s.parent is not None else R_A * V[s.body]
        q, r = decompose(local, s.hinges)
        for k, h in enumerate(s.hinges):
            angles[:, h.index] = q[:, k]
        residual.append(r)
    lo, hi = ranges[:, 0], ranges[:, 1]
    clipped = (angles < lo) | (angles > hi)
    angles = np.clip(angles, lo, hi)

    # unmapped BVH joints: folded into the joint below them, or dropped
    mapped = {j: b for b, j in joint_of.items()}
    depth = [0] * len(clip.names)
    for j, p in enumerate(clip.parents):
        depth[j] = depth[p] + 1 if p >= 0 else 0
    folded, dropped = [], []
    for j, name in enumerate(clip.names):
        if j in mapped:
            continue
        below = []
        for m, body in mapped.items():
            k = clip.parents[m]
            while k >= 0 and k != j:
                k = clip.parents[k]
            if k == j:
                below.append((depth[m], m, body))
        if below:
            body = min(below)[2]
            folded.append((name, "root" if seg_of[body].parent is None else seg_of[body].joint))
        else:
            dropped.append(name)

    root_traj = None
    if root is RootMode.FOLLOW:
        pj = joint_of["pelvis"]
        chain = []
        k = pj
        while k >= 0:
            chain.append(k)
            k = clip.parents[k]
        pos = np.zeros((n, 3))
        for k in reversed(chain):  # forward kinematics down to the pelvis joint
            t = clip.local_translations(k)
            p = clip.parents[k]
            pos = t if p < 0 else pos + G[p].apply(t)
        quat = (R_W * V["pelvis"]).as_quat()[:, [3, 0, 1, 2]]
        root_traj = RootTrajectory(
            position_m=_frozen(R_W.apply(pos) * unit.value),
            orientation=_frozen(quat * np.sign(quat[:, :1] + (quat[:, :1] == 0))),
            scale=avatar_extent / clip_height,
        )

    return Retargeted(
        source=clip.source,
        map_name=res.map.name,
        joint_names=tuple(names),
        angles=_frozen(angles),
        frame_time=clip.frame_time,
        ranges=_frozen(ranges),
        joints=tuple(joints),
        residual_deg=_frozen(np.stack(residual, axis=1)),
        clip_fraction=_frozen(clipped.mean(axis=0)),
        folded=tuple(folded),
        dropped=tuple(dropped),
        undriven=tuple(undriven),
        unit=unit,
        clip_height_m=clip_height,
        root=root_traj,
        alignment=Alignment(axes=R_A, corrections=dict(C), joint_of=dict(joint_of), segments=segments),
        missing=res.missing,
    )


def retarget_file(
    path: str | Path,
    skeleton: str | Path | SkeletonMap | None = None,
    model: mujoco.MjModel | None = None,
    root: RootMode = RootMode.FIXED,
    unit: LengthUnit | None = None,
) -> Retargeted:
    """:func:`limbctl.reference.bvh_read.read_bvh` then :func:`retarget`."""
    from limbctl.reference.bvh_read import read_bvh

    return retarget(read_bvh(path), skeleton, model, root, unit)
