"""Fixed-pelvis humanoid avatar for gesture animation (MuJoCo), scaled by height and mass.

The reference body is the MJCF file ``avatar.xml`` beside this module (stature
1.75 m, mass 73 kg). :func:`build_model` loads it with :class:`mujoco.MjSpec`
and scales it uniformly to an :class:`AvatarParams`; :func:`load_joint_table`
reads the per-joint muscle table ``avatar_joints.toml``.

Frame and pose
--------------
World frame: **z up, the avatar faces +x**, so +y is the avatar's left and the
right side lies at -y. The floor is the plane z = 0 and the soles touch it at
q = 0. The pelvis (de Leva's lower trunk) is welded to the world at hip-joint
height: there is no free joint, because gesture animation needs no balance.
q = 0 is the anatomical position: standing, arms hanging at the sides, palms
facing forward (+x), thumbs lateral, feet flat and pointing forward.

Degrees of freedom
------------------
25 single-axis ``hinge`` joints, listed in qpos order by :data:`JOINT_NAMES`.
Positive angles are the flexion-named direction on both sides (left and right
axes are mirrored where the motion leaves the sagittal plane):

==================  ==========================================================
joint               positive direction
==================  ==========================================================
spine_flex          trunk bends forward (flexion)
spine_lateral       trunk bends to the avatar's right (right lateral flexion)
spine_twist         trunk turns to the avatar's left (seen from above: CCW)
neck_flex           chin towards chest (flexion)
neck_twist          face turns to the avatar's left
shoulder_flex_S     arm raised forward (flexion)
shoulder_abd_S      arm raised sideways away from the body (abduction)
shoulder_rot_S      internal (medial) rotation of the humerus
elbow_flex_S        forearm towards the upper arm (flexion)
wrist_flex_S        hand towards the palm side (palmar flexion)
hip_flex_S          thigh raised forward (flexion)
hip_abd_S           leg sideways away from the midline (abduction)
hip_rot_S           internal (medial) rotation of the femur
knee_flex_S         heel towards the buttock (flexion)
ankle_flex_S        toes up (dorsiflexion; plantarflexion is negative)
==================  ==========================================================

Each ball-like joint is three hinges in one body, applied proximal first
(flexion, then ab/adduction, then axial rotation about the segment's long
axis), i.e. a Cardan sequence whose last axis stays fixed in the segment.
Spine and neck joints sit between the pelvis (lower trunk) and the torso
(middle + upper trunk), and between the torso and the head.

Inertial data
-------------
Segment masses, centre-of-mass positions, radii of gyration and lengths are
those of de Leva (1996), "Adjustments to Zatsiorsky-Seluyanov's segment
inertia parameters", J Biomech 29(9):1223-1230, Table 4, male column
(:data:`DE_LEVA_MALE`, reference subject 1.741 m, 73.0 kg). Every body in the
MJCF has an explicit ``<inertial>`` and the compiler flag
``inertiafromgeom="false"``, so geoms carry no mass. The model's body masses,
COMs and inertias equal :func:`body_inertials` (the table scaled to the
params), which the tests check.

Scaling
-------
All de Leva lengths are multiplied by one factor so that the stacked vertical
chain (ankle height + shank + thigh + lower, middle and upper trunk + head)
equals the requested stature ``height``: the avatar is exactly ``height`` tall.
For de Leva's 1.741 m subject that factor is 0.980 (0.985 for the 1.75 m body
of ``avatar.xml``): the stacked segments of his landmarks overshoot the stature
by 2 %, because trunk and neck are not straight and vertical when standing. Masses scale
with ``mass``, inertias with ``mass * height**2``. Since every length of the
table scales with stature and every mass with body mass, this is the same as
a uniform scaling of the reference MJCF, which is what :func:`build_model`
does (``MjSpec``: body/geom/joint/camera/light positions, geom sizes,
inertial positions, masses and inertias).

Contacts and passive joint properties
-------------------------------------
Every body geom has ``contype = conaffinity = 0``: the body parts never
collide with each other or with the floor (gesture animation with a fixed
pelvis needs no contact; limbs may pass through each other in extreme
postures). Joints have damping 0.1 N m s/rad (a small viscous term that keeps
the explicit integrator well-behaved without shaping the motion) and armature
0.01 kg m^2 (reflected rotor-like inertia that regularizes the light distal
joints such as the wrist, whose own inertia is ~1e-3 kg m^2). There are no
actuators: muscle torques are applied by the caller through ``qfrc_applied``.

Visual aids: the right-side limbs are tinted red and the left-side limbs blue,
the head has a nose and eyes (face direction) and each hand a thumb.
"""

from __future__ import annotations

import enum
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import mujoco
import numpy as np

from limbctl.errors import LimbctlError, check_enum

MODEL_DIR = Path(__file__).resolve().parent
"""Directory holding ``avatar.xml`` and ``avatar_joints.toml``."""
AVATAR_XML = MODEL_DIR / "avatar.xml"
"""Reference MJCF (stature :data:`REFERENCE_HEIGHT_M`, mass :data:`REFERENCE_MASS_KG`)."""
JOINT_TABLE_TOML = MODEL_DIR / "avatar_joints.toml"
"""Per-joint range and muscle table for the reference body."""

REFERENCE_HEIGHT_M = 1.75
"""Stature of the body written in ``avatar.xml`` [m]."""
REFERENCE_MASS_KG = 73.0
"""Body mass of the body written in ``avatar.xml`` [kg]."""
HEIGHT_RANGE_M = (1.2, 2.3)
"""Accepted stature [m]: adults; the de Leva table is for young adults."""
MASS_RANGE_KG = (30.0, 200.0)
"""Accepted body mass [kg]."""

JOINT_NAMES: tuple[str, ...] = (
    "spine_flex", "spine_lateral", "spine_twist",
    "neck_flex", "neck_twist",
    "shoulder_flex_r", "shoulder_abd_r", "shoulder_rot_r", "elbow_flex_r", "wrist_flex_r",
    "shoulder_flex_l", "shoulder_abd_l", "shoulder_rot_l", "elbow_flex_l", "wrist_flex_l",
    "hip_flex_r", "hip_abd_r", "hip_rot_r", "knee_flex_r", "ankle_flex_r",
    "hip_flex_l", "hip_abd_l", "hip_rot_l", "knee_flex_l", "ankle_flex_l",
)  # fmt: skip
"""The avatar's 25 hinge joints in qpos order (depth-first body order of ``avatar.xml``)."""

BODY_NAMES: tuple[str, ...] = (
    "pelvis", "torso", "head",
    "upper_arm_r", "forearm_r", "hand_r", "upper_arm_l", "forearm_l", "hand_l",
    "thigh_r", "shank_r", "foot_r", "thigh_l", "shank_l", "foot_l",
)  # fmt: skip
"""The avatar's bodies in model order (the world body excluded)."""


# --------------------------------------------------------------------------
# de Leva (1996) Table 4, male
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class DeLevaSegment:
    """One male row of de Leva (1996) Table 4 (J Biomech 29:1223).

    Attributes
    ----------
    name : str
        Segment name.
    origin, end : str
        Landmarks bounding the segment (de Leva's abbreviations: VERT vertex,
        CERV cervicale (C7), XYPH xiphion, OMPH omphalion, MIDH mid-hip joint
        centre, SJC/EJC/WJC/HJC/KJC/AJC shoulder/elbow/wrist/hip/knee/ankle
        joint centre, MET3 3rd metacarpale, HEEL, TTIP tip of longest toe).
    length_mm : float
        Mean origin-to-end length of the reference subject [mm].
    mass_percent : float
        Segment mass [% of body mass].
    com_percent : float
        Centre of mass distance from ``origin`` [% of length].
    r_sagittal, r_transverse, r_longitudinal : float
        Radii of gyration about the sagittal (antero-posterior), transverse
        (medio-lateral) and longitudinal axes through the COM [% of length].
        "Sagittal" is read as the axis lying in the sagittal plane normal to
        the long axis (the trunk rows, much wider than deep, have their
        largest radius in this column).
    """

    name: str
    origin: str
    end: str
    length_mm: float
    mass_percent: float
    com_percent: float
    r_sagittal: float
    r_transverse: float
    r_longitudinal: float


DE_LEVA_REFERENCE_STATURE_M = 1.741
"""Mean stature of de Leva's (Zatsiorsky's) male sample [m]."""
DE_LEVA_REFERENCE_MASS_KG = 73.0
"""Mean body mass of de Leva's (Zatsiorsky's) male sample [kg]."""

DE_LEVA_MALE: tuple[DeLevaSegment, ...] = (
    # Alternative rows of Table 4 (CERV-based head and upper trunk, AJC-based
    # shank) are used so that the segments stack joint to joint.
    DeLevaSegment("head", "VERT", "CERV", 242.9, 6.94, 50.02, 30.3, 31.5, 26.1),
    DeLevaSegment("upper_trunk", "CERV", "XYPH", 242.1, 15.96, 50.66, 50.5, 32.0, 46.5),
    DeLevaSegment("middle_trunk", "XYPH", "OMPH", 215.5, 16.33, 45.02, 48.2, 38.3, 46.8),
    DeLevaSegment("lower_trunk", "OMPH", "MIDH", 145.7, 11.17, 61.15, 61.5, 55.1, 58.7),
    DeLevaSegment("upper_arm", "SJC", "EJC", 281.7, 2.71, 57.72, 28.5, 26.9, 15.8),
    DeLevaSegment("forearm", "EJC", "WJC", 268.9, 1.62, 45.74, 27.6, 26.5, 12.1),
    DeLevaSegment("hand", "WJC", "MET3", 86.2, 0.61, 79.00, 62.8, 51.3, 40.1),
    DeLevaSegment("thigh", "HJC", "KJC", 422.2, 14.16, 40.95, 32.9, 32.9, 14.9),
    DeLevaSegment("shank", "KJC", "AJC", 440.3, 4.33, 43.95, 25.1, 24.6, 10.2),
    DeLevaSegment("foot", "HEEL", "TTIP", 258.1, 1.37, 44.15, 25.7, 24.5, 12.4),
)
"""de Leva (1996) Table 4, male; masses sum to 100 % with two arms and two legs."""

HAND_LENGTH_TO_FINGERTIP_MM = 187.9
"""WJC to 3rd dactylion (fingertip) [mm], de Leva (1996) Table 4; sizes the hand geom."""


@dataclass(frozen=True)
class SkeletonProportions:
    """Landmark offsets that de Leva's table does not give, as fractions.

    Attributes
    ----------
    ankle_height : float
        Ankle joint centre above the floor [fraction of stature]; 0.039 H
        (Drillis & Contini 1966, in Winter 2009, Fig. 4.1).
    shoulder_half_width : float
        Lateral offset of each shoulder joint centre from the midline
        [fraction of stature]; 0.10 H (half the biacromial breadth, ~0.23 H in
        ANSUR II 2012 men, minus ~0.015 H from acromion to joint centre).
    shoulder_drop : float
        Shoulder joint centres below cervicale [fraction of stature]; 0.06 H,
        which puts them near Winter's (2009) shoulder height 0.818 H minus the
        acromion-to-joint-centre offset.
    hip_half_width : float
        Lateral offset of each hip joint centre [fraction of stature]; 0.05 H
        (inter-hip-centre distance 0.72 x inter-ASIS breadth, Bell et al. 1990,
        with an inter-ASIS breadth of ~0.14 H).
    heel_offset : float
        Heel behind the ankle joint centre [fraction of foot length]; 0.22.
    foot_com_height : float
        Foot COM above the sole [fraction of ankle height]; 0.5 (assumption).
    """

    ankle_height: float = 0.039
    shoulder_half_width: float = 0.10
    shoulder_drop: float = 0.06
    hip_half_width: float = 0.05
    heel_offset: float = 0.22
    foot_com_height: float = 0.5


PROPORTIONS = SkeletonProportions()
"""The proportions used to write ``avatar.xml``."""


def _segment(name: str) -> DeLevaSegment:
    for seg in DE_LEVA_MALE:
        if seg.name == name:
            return seg
    raise KeyError(name)


def _chain_height_mm() -> float:
    """Stacked floor-to-vertex height of the de Leva segments [mm]."""
    ankle = PROPORTIONS.ankle_height * DE_LEVA_REFERENCE_STATURE_M * 1000.0
    names = ("shank", "thigh", "lower_trunk", "middle_trunk", "upper_trunk", "head")
    return ankle + sum(_segment(n).length_mm for n in names)


# --------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------
def _check_real(owner: str, name: str, value: Any, lo: float, hi: float, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{owner}.{name} must be a real number in [{lo:g}, {hi:g}] {unit}, got {value!r}")
    v = float(value)
    if not (math.isfinite(v) and lo <= v <= hi):
        raise LimbctlError(f"{owner}.{name} must be a finite number in [{lo:g}, {hi:g}] {unit}, got {value!r}")
    return v


@dataclass(frozen=True)
class AvatarParams:
    """Body size of an avatar.

    Attributes
    ----------
    height : float
        Standing height (stature, floor to vertex) [m], in
        :data:`HEIGHT_RANGE_M`. Default 1.75 m.
    mass : float
        Total body mass [kg], in :data:`MASS_RANGE_KG`. Default 73 kg, the
        mean of de Leva's (1996) male sample.

    Raises
    ------
    LimbctlError
        (a ``ValueError``) if a value is not finite or outside its range; the
        message names the parameter and the allowed range.
    TypeError
        If a value is not a real number.
    """

    height: float = REFERENCE_HEIGHT_M
    mass: float = REFERENCE_MASS_KG

    def __post_init__(self) -> None:
        h = _check_real("AvatarParams", "height", self.height, *HEIGHT_RANGE_M, "m")
        m = _check_real("AvatarParams", "mass", self.mass, *MASS_RANGE_KG, "kg")
        object.__setattr__(self, "height", h)
        object.__setattr__(self, "mass", m)

    @property
    def length_scale(self) -> float:
        """Model lengths relative to ``avatar.xml`` [-]: ``height / 1.75 m``."""
        return self.height / REFERENCE_HEIGHT_M

    @property
    def mass_scale(self) -> float:
        """Model masses relative to ``avatar.xml`` [-]: ``mass / 73 kg``."""
        return self.mass / REFERENCE_MASS_KG


# --------------------------------------------------------------------------
# Table -> body properties (the specification the MJCF is checked against)
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class BodyInertial:
    """Inertial properties of one model body, in its body frame at q = 0.

    Attributes
    ----------
    mass : float
        [kg].
    com : tuple of float
        Centre of mass (x, y, z) in the body frame [m].
    inertia : tuple of float
        Principal moments about the COM along the body axes (x antero-
        posterior, y medio-lateral, z vertical at q = 0) [kg m^2].
    """

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]


def segment_lengths(params: AvatarParams = AvatarParams()) -> dict[str, float]:
    """de Leva segment lengths scaled to a body [m].

    Parameters
    ----------
    params : AvatarParams
        Body size.

    Returns
    -------
    dict of str to float
        Segment name (as in :data:`DE_LEVA_MALE`) to origin-to-end length [m];
        lengths are ``length_mm / 1000 * height / chain height``, where the
        chain height is the stacked floor-to-vertex height of the table.
    """
    k = params.height / (_chain_height_mm() / 1000.0)
    return {seg.name: seg.length_mm / 1000.0 * k for seg in DE_LEVA_MALE}


def landmark_offsets(params: AvatarParams = AvatarParams()) -> dict[str, float]:
    """Scaled :class:`SkeletonProportions` offsets for a body [m].

    Returns
    -------
    dict of str to float
        ``ankle_height``, ``shoulder_half_width``, ``shoulder_drop``,
        ``hip_half_width``, ``heel_offset``, ``foot_com_height`` [m].
    """
    k = params.height / (_chain_height_mm() / 1000.0)
    stature = DE_LEVA_REFERENCE_STATURE_M * k  # the reference stature in model metres
    p = PROPORTIONS
    ankle = p.ankle_height * stature
    return {
        "ankle_height": ankle,
        "shoulder_half_width": p.shoulder_half_width * stature,
        "shoulder_drop": p.shoulder_drop * stature,
        "hip_half_width": p.hip_half_width * stature,
        "heel_offset": p.heel_offset * _segment("foot").length_mm / 1000.0 * k,
        "foot_com_height": p.foot_com_height * ankle,
    }


def _rod(seg: DeLevaSegment, length: float, mass_kg: float, com_sign: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Mass, COM (on the z axis) and inertia (x=AP, y=ML, z=long) of one vertical segment."""
    m = seg.mass_percent / 100.0 * mass_kg
    com = np.array([0.0, 0.0, com_sign * seg.com_percent / 100.0 * length])
    r = np.array([seg.r_sagittal, seg.r_transverse, seg.r_longitudinal]) / 100.0 * length
    return m, com, m * r**2


def body_inertials(params: AvatarParams = AvatarParams()) -> dict[str, BodyInertial]:
    """Body masses, COMs and inertias from de Leva (1996) for a body size.

    Body frames: each body's origin is its proximal joint centre (pelvis:
    mid-hip point; torso: omphalion; head: cervicale; foot: ankle joint
    centre). Combined bodies use the parallel-axis theorem: the torso is
    de Leva's middle + upper trunk. The foot's long axis is x; its sagittal
    radius is applied about the medio-lateral axis and its transverse radius
    about the vertical axis (the two differ by 5 %).

    Parameters
    ----------
    params : AvatarParams
        Body size.

    Returns
    -------
    dict of str to BodyInertial
        Keyed by :data:`BODY_NAMES`; the masses sum to ``params.mass``.
    """
    L = segment_lengths(params)
    off = landmark_offsets(params)
    M = params.mass
    out: dict[str, BodyInertial] = {}

    def put(name: str, m: float, com: np.ndarray, inertia: np.ndarray) -> None:
        out[name] = BodyInertial(float(m), tuple(float(c) for c in com), tuple(float(i) for i in inertia))

    # pelvis = lower trunk, origin at MIDH, segment runs upward to OMPH; COM given from OMPH
    lt = _segment("lower_trunk")
    m, com, inertia = _rod(lt, L["lower_trunk"], M, -1.0)
    put("pelvis", m, com + np.array([0.0, 0.0, L["lower_trunk"]]), inertia)

    # torso = middle trunk (XYPH->OMPH, origin XYPH) + upper trunk (CERV->XYPH, origin CERV)
    mt, ut = _segment("middle_trunk"), _segment("upper_trunk")
    m1, c1, i1 = _rod(mt, L["middle_trunk"], M, -1.0)
    c1 = c1 + np.array([0.0, 0.0, L["middle_trunk"]])
    m2, c2, i2 = _rod(ut, L["upper_trunk"], M, -1.0)
    c2 = c2 + np.array([0.0, 0.0, L["middle_trunk"] + L["upper_trunk"]])
    mc = m1 + m2
    cc = (m1 * c1 + m2 * c2) / mc
    steiner = m1 * (c1[2] - cc[2]) ** 2 + m2 * (c2[2] - cc[2]) ** 2  # COMs offset along z only
    ic = i1 + i2 + np.array([steiner, steiner, 0.0])
    put("torso", mc, cc, ic)

    # head: VERT->CERV, origin VERT; body origin at CERV
    hd = _segment("head")
    m, com, inertia = _rod(hd, L["head"], M, -1.0)
    put("head", m, com + np.array([0.0, 0.0, L["head"]]), inertia)

    for side in ("r", "l"):
        for body, seg_name in (("upper_arm", "upper_arm"), ("forearm", "forearm"), ("hand", "hand"),
                               ("thigh", "thigh"), ("shank", "shank")):
            m, com, inertia = _rod(_segment(seg_name), L[seg_name], M, -1.0)
            put(f"{body}_{side}", m, com, inertia)
        ft = _segment("foot")
        m = ft.mass_percent / 100.0 * M
        com = np.array([-off["heel_offset"] + ft.com_percent / 100.0 * L["foot"], 0.0,
                        -off["ankle_height"] + off["foot_com_height"]])
        r = np.array([ft.r_longitudinal, ft.r_sagittal, ft.r_transverse]) / 100.0 * L["foot"]
        put(f"foot_{side}", m, com, m * r**2)
    return {name: out[name] for name in BODY_NAMES}


# --------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------
def _scale_vec(obj: Any, attr: str, k: float) -> None:
    v = np.array(getattr(obj, attr), dtype=float)
    if np.all(np.isnan(v[:1])):  # NaN in slot 0 marks an unused MjSpec vector (fromto, fullinertia)
        return
    setattr(obj, attr, v * k)


class PelvisJoint(enum.Enum):
    """How the avatar's pelvis hangs from the world (``animate/track --root fixed|physics``)."""

    WELDED = "welded"
    """Welded to the world at hip height (gesture animation; the default, every earlier figure)."""
    FREE = "free"
    """On a free joint, standing on the floor through contacts at its feet (issue 19 item 4)."""


FOOT_GEOMS = ("foot_r", "foot_l")
"""The collision geoms of :data:`PelvisJoint.FREE`: the feet's boxes (de Leva foot length, 9 cm wide),
whose four bottom corners MuJoCo's box-plane collision turns into contacts."""
FOOT_FRICTION = 1.0
"""Sliding friction of the feet on the floor [-] (MuJoCo's default 1; rubber sole on floor 0.6-1.0)."""


def _stand_on_floor(spec: mujoco.MjSpec) -> None:
    """:data:`PelvisJoint.FREE` on ``spec``: a free joint on the pelvis, the floor and the feet colliding
    (floor ``contype = conaffinity = 1``, feet ``contype = 2, conaffinity = 1``: each foot touches the floor,
    never the other foot; every other geom stays visual), and MuJoCo's pyramidal friction cone
    (``condim`` 3, 4 edges per contact, as MyoSuite's legs), whose edges the ground law's allocation takes
    as unknowns (:mod:`limbctl.control.ground`)."""
    spec.body("pelvis").add_freejoint(name="root")
    floor = spec.geom("floor")
    floor.contype, floor.conaffinity = 1, 1
    for name in FOOT_GEOMS:
        g = spec.geom(name)
        g.contype, g.conaffinity, g.condim = 2, 1, 3
        g.friction[0] = FOOT_FRICTION
    spec.option.cone = int(mujoco.mjtCone.mjCONE_PYRAMIDAL)


def build_model(params: AvatarParams = AvatarParams(), pelvis: PelvisJoint = PelvisJoint.WELDED) -> mujoco.MjModel:
    """Compile the avatar scaled to a body size.

    Loads ``avatar.xml`` (stature 1.75 m, 73 kg) into a :class:`mujoco.MjSpec`
    and scales it uniformly: every position and geom size by
    ``s = height / 1.75 m``, every mass by ``k = mass / (sum of reference
    masses)`` and every inertia by ``k s^2``. Joint ranges, damping and
    armature are not scaled.

    Parameters
    ----------
    params : AvatarParams
        Body size.
    pelvis : PelvisJoint
        ``WELDED`` (default): the pelvis welded to the world. ``FREE``: on a free joint ``root``
        (qpos 0..6, qvel 0..5, before the hinges), with foot contacts on the floor
        (:func:`_stand_on_floor`), the soles at z = 0 at ``qpos0``.

    Returns
    -------
    mujoco.MjModel
        The compiled model (25 hinge DOFs, pelvis fixed or free, no actuators).
    """
    check_enum("pelvis", pelvis, PelvisJoint)
    spec = mujoco.MjSpec.from_file(str(AVATAR_XML))
    if pelvis is PelvisJoint.FREE:
        _stand_on_floor(spec)
    s = params.length_scale
    bodies = [b for b in spec.bodies if b.name != "world"]
    k = params.mass / sum(b.mass for b in bodies)
    for b in bodies:
        _scale_vec(b, "pos", s)
        _scale_vec(b, "ipos", s)
        b.mass = b.mass * k
        _scale_vec(b, "inertia", k * s * s)
        _scale_vec(b, "fullinertia", k * s * s)
    for g in spec.geoms:
        _scale_vec(g, "pos", s)
        _scale_vec(g, "size", s)
        _scale_vec(g, "fromto", s)
    for group in (spec.joints, spec.sites, spec.cameras, spec.lights):
        for el in group:
            _scale_vec(el, "pos", s)
    for site in spec.sites:
        _scale_vec(site, "size", s)
    return spec.compile()


def joint_names(model: mujoco.MjModel) -> tuple[str, ...]:
    """Joint names in qpos order.

    Parameters
    ----------
    model : mujoco.MjModel
        A model whose joints are all 1-DOF (hinge or slide), so that joint
        ``i`` of the result owns ``qpos[i]`` and ``qvel[i]``.

    Returns
    -------
    tuple of str

    Raises
    ------
    LimbctlError
        If the model has a free or ball joint.
    """
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    bad = [model.joint(j).name for j in range(model.njnt) if int(model.jnt_type[j]) not in one_dof]
    if bad:
        raise LimbctlError(f"joint_names needs 1-DOF (hinge/slide) joints only; got multi-DOF joints {bad}")
    order = sorted(range(model.njnt), key=lambda j: int(model.jnt_qposadr[j]))
    return tuple(model.joint(j).name for j in order)


def joint_ranges(model: mujoco.MjModel) -> np.ndarray:
    """Joint ranges in qpos order [rad] (hinge) or [m] (slide).

    Returns
    -------
    numpy.ndarray, shape (n, 2)
        ``[lower, upper]`` per joint in :func:`joint_names` order;
        ``[-inf, inf]`` for an unlimited joint.
    """
    names = joint_names(model)
    out = np.empty((len(names), 2))
    for i, name in enumerate(names):
        j = model.joint(name).id
        out[i] = model.jnt_range[j] if model.jnt_limited[j] else (-np.inf, np.inf)
    return out


# --------------------------------------------------------------------------
# Joint muscle table
# --------------------------------------------------------------------------
FIBER_LENGTH_BOUNDS = (0.5, 1.6)
"""Allowed normalized fiber length ``l / l_opt`` over the joint range [-]."""

_TOML_FIELDS: Mapping[str, str] = MappingProxyType({
    "range_deg": "list [lo, hi] of two finite numbers with lo < hi [deg]",
    "moment_arm_m": "finite number > 0 [m]",
    "max_isometric_force_N": "finite number > 0 [N]",
    "optimal_fiber_length_m": "finite number > 0 [m]",
    "tendon_slack_length_m": "finite number > 0 [m]",
    "rest_angle_deg": "finite number inside range_deg [deg]",
})
"""The fields of one joint table in ``avatar_joints.toml`` and what each allows (read-only)."""


@dataclass(frozen=True)
class JointMuscleSpec:
    """Range and antagonist muscle pair of one joint (SI units).

    The flexor has moment arm ``+moment_arm`` and the extensor
    ``-moment_arm``; both share the other parameters. With a rigid tendon the
    fiber lengths are ``l_opt - r (q - q_rest)`` (flexor) and
    ``l_opt + r (q - q_rest)`` (extensor), as in :func:`limbctl.plants.muscle.fiber_state`.

    Attributes
    ----------
    name : str
        Joint name.
    range : tuple of float
        ``(lower, upper)`` joint limits [rad].
    moment_arm : float
        Constant moment arm ``r`` > 0 [m].
    max_isometric_force : float
        ``F0`` of each muscle of the pair [N].
    optimal_fiber_length : float
        ``l_opt`` [m].
    tendon_slack_length : float
        Rigid tendon length [m].
    rest_angle : float
        Angle at which both fibers are at ``l_opt`` [rad].
    """

    name: str
    range: tuple[float, float]
    moment_arm: float
    max_isometric_force: float
    optimal_fiber_length: float
    tendon_slack_length: float
    rest_angle: float

    @property
    def peak_torque(self) -> float:
        """Peak isometric torque of each muscle ``F0 r`` [N m]."""
        return self.max_isometric_force * self.moment_arm

    def normalized_fiber_lengths(self, q: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalized fiber lengths ``l / l_opt`` of (flexor, extensor) at angle(s) ``q`` [rad]."""
        d = self.moment_arm * (np.asarray(q, dtype=float) - self.rest_angle) / self.optimal_fiber_length
        return 1.0 - d, 1.0 + d


def _number(path: Path, joint: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LimbctlError(f"{path}: [{joint}] {key} must be a {_TOML_FIELDS[key]}; got {value!r}")
    return float(value)


def _parse_joint(path: Path, joint: str, table: Any) -> JointMuscleSpec:
    if not isinstance(table, dict):
        raise LimbctlError(f"{path}: {joint} must be a table [{joint}] with fields {sorted(_TOML_FIELDS)}")
    unknown = sorted(set(table) - set(_TOML_FIELDS))
    if unknown:
        raise LimbctlError(f"{path}: [{joint}] unknown field(s) {unknown}; allowed fields are {sorted(_TOML_FIELDS)}")
    missing = sorted(set(_TOML_FIELDS) - set(table))
    if missing:
        raise LimbctlError(f"{path}: [{joint}] missing field(s) {missing}; required fields are {sorted(_TOML_FIELDS)}")
    rng = table["range_deg"]
    if not isinstance(rng, list) or len(rng) != 2:
        raise LimbctlError(f"{path}: [{joint}] range_deg must be a list [lo, hi] of two finite numbers in degrees "
                           f"with lo < hi; got {rng!r}")
    lo, hi = (_number(path, joint, "range_deg", v) for v in rng)
    if not lo < hi:
        raise LimbctlError(f"{path}: [{joint}] range_deg must have lo < hi; got {rng!r}")
    vals = {}
    for key in ("moment_arm_m", "max_isometric_force_N", "optimal_fiber_length_m", "tendon_slack_length_m"):
        v = _number(path, joint, key, table[key])
        if not v > 0.0:
            raise LimbctlError(f"{path}: [{joint}] {key} must be a {_TOML_FIELDS[key]}; got {table[key]!r}")
        vals[key] = v
    rest = _number(path, joint, "rest_angle_deg", table["rest_angle_deg"])
    if not lo <= rest <= hi:
        raise LimbctlError(f"{path}: [{joint}] rest_angle_deg must lie within range_deg [{lo:g}, {hi:g}]; got {rest!r}")
    spec = JointMuscleSpec(
        name=joint,
        range=(math.radians(lo), math.radians(hi)),
        moment_arm=vals["moment_arm_m"],
        max_isometric_force=vals["max_isometric_force_N"],
        optimal_fiber_length=vals["optimal_fiber_length_m"],
        tendon_slack_length=vals["tendon_slack_length_m"],
        rest_angle=math.radians(rest),
    )
    # feasibility of the constant-moment-arm fiber model over the whole range
    flex, ext = spec.normalized_fiber_lengths(np.array(spec.range))
    lmin, lmax = FIBER_LENGTH_BOUNDS
    lengths = np.concatenate([flex, ext])
    if lengths.min() < lmin or lengths.max() > lmax:
        worst = max(abs(spec.range[0] - spec.rest_angle), abs(spec.range[1] - spec.rest_angle))
        need = spec.moment_arm * worst / (1.0 - lmin)
        raise LimbctlError(
            f"{path}: [{joint}] optimal_fiber_length_m = {spec.optimal_fiber_length:g} lets a fiber leave "
            f"{lmin:g}..{lmax:g} l_opt over range_deg (reaches {lengths.min():.3f}..{lengths.max():.3f}); "
            f"it must be >= {need:.4f} m for moment_arm_m = {spec.moment_arm:g} and rest_angle_deg = {rest:g}")
    return spec


def load_joint_table(path: str | Path | None = None) -> dict[str, JointMuscleSpec]:
    """Read and validate the per-joint range and muscle table.

    Parameters
    ----------
    path : str or Path, optional
        TOML file; default :data:`JOINT_TABLE_TOML` (``avatar_joints.toml``
        beside this module, for the 1.75 m / 73 kg reference body).

    Returns
    -------
    dict of str to JointMuscleSpec
        One entry per joint of :data:`JOINT_NAMES`, in that order, in SI units.

    Raises
    ------
    LimbctlError
        (a ``ValueError``) naming the file, the joint, the field and the
        allowed values, for a malformed file, a missing or unknown joint, an
        unknown or missing field, a bad value, or a fiber that would leave
        :data:`FIBER_LENGTH_BOUNDS` of ``l_opt`` within the joint range.
    """
    p = Path(path) if path is not None else JOINT_TABLE_TOML
    try:
        with p.open("rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise LimbctlError(f"{p}: not valid TOML ({exc})") from exc
    missing = [j for j in JOINT_NAMES if j not in data]
    unknown = sorted(set(data) - set(JOINT_NAMES))
    if missing or unknown:
        raise LimbctlError(f"{p}: joint tables must be exactly {list(JOINT_NAMES)}; "
                           f"missing {missing}, unknown {unknown}")
    return {j: _parse_joint(p, j, data[j]) for j in JOINT_NAMES}


def scale_joint_table(table: dict[str, JointMuscleSpec], params: AvatarParams) -> dict[str, JointMuscleSpec]:
    """Scale a reference-body joint table to another body size.

    Moment arms, optimal fiber lengths and tendon slack lengths scale with
    stature (``height / 1.75 m``) and forces with body mass
    (``mass / 73 kg``). This keeps the normalized fiber-length excursions
    unchanged and the ratio of peak muscle torque (``F0 r``, ~ mass x height)
    to gravity torque (~ mass x height) unchanged, so the torque headroom
    verified for the reference body holds for every size. (Physiological
    allometry would scale F0 with mass^(2/3); the linear law is a control
    design choice.) Ranges and rest angles are not scaled.

    Parameters
    ----------
    table : dict of str to JointMuscleSpec
        Reference table, e.g. from :func:`load_joint_table`.
    params : AvatarParams
        Target body size.

    Returns
    -------
    dict of str to JointMuscleSpec
        A new table with the same keys.
    """
    s, k = params.length_scale, params.mass_scale
    return {
        name: JointMuscleSpec(
            name=j.name,
            range=j.range,
            moment_arm=j.moment_arm * s,
            max_isometric_force=j.max_isometric_force * k,
            optimal_fiber_length=j.optimal_fiber_length * s,
            tendon_slack_length=j.tendon_slack_length * s,
            rest_angle=j.rest_angle,
        )
        for name, j in table.items()
    }


# --- the avatar with its muscles ------------------------------------------------------------------

def muscle_pairs(params: AvatarParams = AvatarParams(), short_range_stiffness: float = 0.0):
    """The joint table (``avatar_joints.toml``) as Hill pairs (:class:`limbctl.plants.skeleton.JointMuscles`),
    scaled to the body; ``short_range_stiffness``: ``gamma`` of every muscle [-]."""
    from limbctl.plants.muscle import MuscleParams
    from limbctl.plants.skeleton import JointMuscles

    table = scale_joint_table(load_joint_table(), params)
    pairs = []
    for spec in table.values():
        m = MuscleParams(spec.max_isometric_force, spec.optimal_fiber_length, spec.tendon_slack_length,
                         short_range_stiffness=short_range_stiffness)
        pairs.append(JointMuscles(spec.name, spec.moment_arm, spec.rest_angle, m, m))
    return pairs


def muscled_plant(params: AvatarParams = AvatarParams(), short_range_stiffness: float = 0.0, curves=None,
                  activation=None, timestep: float = 1e-3, pelvis: PelvisJoint = PelvisJoint.WELDED):
    """The avatar as a :class:`limbctl.plants.skeleton.SkeletonPlant`: the body of :func:`build_model` with one
    Hill pair per hinge (:func:`muscle_pairs`), MuJoCo stepping at ``timestep`` [s]. Its model apart from
    state, for the core loop, is ``plant.pairs_model()`` (:class:`limbctl.plants.hill_pairs.HillPairs`)."""
    from limbctl.plants.activation import ActivationParams
    from limbctl.plants.muscle import CurveSet
    from limbctl.plants.skeleton import SkeletonPlant

    return SkeletonPlant(build_model(params, pelvis), muscle_pairs(params, short_range_stiffness),
                         CurveSet.THELEN if curves is None else curves, activation or ActivationParams(),
                         timestep=timestep)
