"""Mocap reference: BVH reading, skeleton maps and retargeting onto the avatar's hinges.

The synthetic clips are made here from known avatar angles by an independent
writer (:func:`_clip_text`): avatar forward kinematics straight from the
MuJoCo model's hinge axes, a skeleton with the extra joints real rigs have
(clavicles, spine and neck links, hip joints, toes, fingers), the clip's own
axes (Y-up facing +Z like Mixamo, Z-up facing -Y like Blender, the project's
own +X), a T-pose or anatomical rest, a unit, and any channel order. The rest
correction of a T-pose is written out by hand (the arm bones turn from -z to
+-y: +-90 deg about the forward axis), not taken from the code under test.

Tolerances
----------
ANGLE_TOL_DEG = 1e-3 deg. The issue asks for 0.5 deg; these clips carry no
error but the file's rounding of angles to 1e-6 deg and lengths to 1e-6 units,
so anything above ~1e-5 deg is a defect (a wrong axis, sign, channel order or
rest alignment gives degrees). Shoulder abduction is kept >= 20 deg from 90 deg,
the avatar's Cardan gimbal lock, where the decomposition amplifies the rounding
by 1/cos(20 deg) ~ 3.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limbctl.errors import LimbctlError
from limbctl.io import bvh as bvh_io
from limbctl.models import avatar
from limbctl.reference.motion import MotionReference, load_motion, shipped_motions
from limbctl.reference.bvh_read import parse_bvh, read_bvh
from limbctl.reference.maps import load_map, shipped_maps
from limbctl.reference.inverse import clip_motion
from limbctl.reference.retarget import LengthUnit, RootMode, retarget, retarget_file

import real_clips

ANGLE_TOL_DEG = 1e-3
"""Retargeted vs known angle [deg]; see the module docstring."""

MODEL = avatar.build_model()
NAMES = avatar.joint_names(MODEL)
RANGES = avatar.joint_ranges(MODEL)
J = {n: k for k, n in enumerate(NAMES)}

# ----------------------------------------------------------------------------- the clip's axes
# Columns: where the avatar's x (forward), y (left), z (up) go in the clip's coordinates.
AXES = {
    "mixamo_y_up": np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]]),  # forward +Z, up +Y, left +X
    "blender_z_up": np.array([[0.0, 1, 0], [-1, 0, 0], [0, 0, 1]]),  # forward -Y, up +Z, left +X
    "limbctl": bvh_io.MJ_TO_BVH,  # forward +X, up +Y, left -Z
}

# ----------------------------------------------------------------------------- a rig with extra joints
# (role, parent role, rest offset in avatar axes [m] for the anatomical rest, avatar body or None)
_LEG = lambda s, y: [  # noqa: E731
    (f"hipjoint_{s}", "pelvis", (0, y * 0.04, 0), None),
    (f"thigh_{s}", f"hipjoint_{s}", (0, y * 0.045747, 0), f"thigh_{s}"),
    (f"shank_{s}", f"thigh_{s}", (0, 0, -0.415879), f"shank_{s}"),
    (f"foot_{s}", f"shank_{s}", (0, 0, -0.433708), f"foot_{s}"),
    (f"toe_{s}", f"foot_{s}", (0.14, 0, -0.05), None),
]
_ARM = lambda s, y: [  # noqa: E731
    (f"clavicle_{s}", "torso", (0, y * 0.03, 0.05), None),
    (f"upper_arm_{s}", f"clavicle_{s}", (0, y * 0.141493, -0.05), f"upper_arm_{s}"),
    (f"forearm_{s}", f"upper_arm_{s}", (0, 0, -0.277482), f"forearm_{s}"),
    (f"hand_{s}", f"forearm_{s}", (0, 0, -0.264874), f"hand_{s}"),
    (f"finger_{s}", f"hand_{s}", (0, 0, -0.09), None),
]
RIG = (
    [("pelvis", None, (0, 0, 0.916469), "pelvis")]
    + _LEG("l", 1) + _LEG("r", -1)
    + [("spine0", "pelvis", (0, 0, 0.143519), None), ("spine1", "spine0", (0, 0, 0.15), None),
       ("torso", "spine1", (0, 0, 0.15), "torso"), ("neck0", "torso", (0, 0, 0.150749), None),
       ("neck1", "neck0", (0, 0, 0.05), None), ("head", "neck1", (0, 0, 0.1), "head")]
    + _ARM("l", 1) + _ARM("r", -1)
)  # fmt: skip
END_SITES = {"head": (0, 0, 0.2), "toe_l": (0.05, 0, 0), "toe_r": (0.05, 0, 0), "finger_l": (0, 0, -0.03),
             "finger_r": (0, 0, -0.03)}  # fmt: skip

_SIDE = {"l": ("Left", "L"), "r": ("Right", "R")}


def _cmu_names(prefix: str = "", hip_joints: bool = True) -> dict[str, str | None]:
    n = {"pelvis": "Hips", "spine0": "Spine", "spine1": "Spine1", "torso": "Spine2", "neck0": "Neck",
         "neck1": "Neck1", "head": "Head"}  # fmt: skip
    for s, (side, _) in _SIDE.items():
        n |= {f"hipjoint_{s}": f"{side[0]}HipJoint" if hip_joints else None, f"thigh_{s}": f"{side}UpLeg",
              f"shank_{s}": f"{side}Leg", f"foot_{s}": f"{side}Foot", f"toe_{s}": f"{side}ToeBase",
              f"clavicle_{s}": f"{side}Shoulder", f"upper_arm_{s}": f"{side}Arm", f"forearm_{s}": f"{side}ForeArm",
              f"hand_{s}": f"{side}Hand", f"finger_{s}": f"{side}HandIndex1"}  # fmt: skip
    return {k: (prefix + v if v else None) for k, v in n.items()}


def _rigify_names() -> dict[str, str | None]:
    n = {"pelvis": "pelvis", "spine0": "spine", "spine1": "spine.001", "torso": "spine.002", "neck0": "neck",
         "neck1": None, "head": "head"}  # fmt: skip
    for s, (_, c) in _SIDE.items():
        n |= {f"hipjoint_{s}": None, f"thigh_{s}": f"thigh.{c}", f"shank_{s}": f"shin.{c}", f"foot_{s}": f"foot.{c}",
              f"toe_{s}": f"toe.{c}", f"clavicle_{s}": f"shoulder.{c}", f"upper_arm_{s}": f"upper_arm.{c}",
              f"forearm_{s}": f"forearm.{c}", f"hand_{s}": f"hand.{c}", f"finger_{s}": f"f_index.01.{c}"}  # fmt: skip
    return n


def _arm_rest(side: str, arm_deg: float) -> Rotation:
    """How the rest pose turns the avatar's arm bones: arm_deg about the forward axis x (90 T-pose, 45 A-pose)."""
    return Rotation.from_euler("x", arm_deg if side == "l" else -arm_deg, degrees=True)


def _rest_offset(role: str, off, arm_deg: float) -> np.ndarray:
    """Rest offset of a rig joint: the forearm, hand and finger bones turned up by arm_deg (0: anatomical)."""
    off = np.asarray(off, dtype=float)
    if role.split("_")[0] in ("forearm", "hand", "finger"):
        return _arm_rest(role[-1], arm_deg).apply(off)
    return off


def _rest_correction(body: str, arm_deg: float) -> Rotation:
    """C_b written out by hand: the rest pose's arm bones are the avatar's turned by arm_deg about x."""
    if body.split("_")[0] in ("upper", "forearm", "hand"):
        return _arm_rest(body[-1], arm_deg)
    return Rotation.identity()


# Fixed rotations of the unmapped joints (local, avatar axes): they must be folded, or dropped, as the code says.
_EXTRA_LOCAL = {"spine0": (5, -3, 4), "spine1": (6, 2, -5), "neck0": (8, 0, 3), "neck1": (4, -2, 0),
                "clavicle_l": (0, 10, 12), "clavicle_r": (0, -10, -12), "hipjoint_l": (3, 2, 1),
                "hipjoint_r": (-3, 2, -1), "toe_l": (0, 25, 0), "toe_r": (0, 25, 0), "finger_l": (0, 30, 0),
                "finger_r": (0, 30, 0)}  # fmt: skip


def _avatar_world(q: np.ndarray, swing: dict[str, Rotation] | None = None, pelvis: Rotation | None = None):
    """Body orientations from hinge angles, straight from MuJoCo's joint axes: W_b = W_parent [swing] R(a1,q1)..."""
    n = q.shape[0]
    world = {}
    for b in range(1, MODEL.nbody):
        name = MODEL.body(b).name
        p = int(MODEL.body_parentid[b])
        r = (pelvis if pelvis is not None else Rotation.identity(n)) if p == 0 else world[MODEL.body(p).name]
        if swing and name in swing:
            r = r * swing[name]
        for j in range(MODEL.body_jntadr[b], MODEL.body_jntadr[b] + MODEL.body_jntnum[b]):
            r = r * Rotation.from_rotvec(q[:, [J[MODEL.joint(j).name]]] * MODEL.jnt_axis[j][None, :])
        world[name] = r
    return world


def _clip_text(q, names, *, axes="mixamo_y_up", arm_deg=0.0, unit=1.0, orders=None, six=False, interleave=False,
               frame_time=1 / 30, swing=None, root_pos=None, pelvis=None) -> str:
    """A BVH file of the rig posed by avatar angles ``q`` (F, 25) [rad] (see the module docstring)."""
    n = q.shape[0]
    M = AXES[axes]
    RM = Rotation.from_matrix(M)
    W = _avatar_world(q, swing, pelvis)
    roles = [r for r in RIG if names.get(r[0])]
    parent_of = {}
    for role, parent, _, _ in roles:  # skip unnamed joints: the next named ancestor
        while parent is not None and not names.get(parent):
            parent = next(r[1] for r in RIG if r[0] == parent)
        parent_of[role] = parent
    rest = {}
    for role, parent, off, _ in RIG:  # rest positions (avatar axes) of every role, named or not
        o = _rest_offset(role, off, arm_deg)
        rest[role] = o + (rest[parent] if parent else 0.0)
    G: dict[str, Rotation] = {}
    lines = ["HIERARCHY"]
    values = []
    orders = orders or {}
    children = {r[0]: [c[0] for c in roles if parent_of[c[0]] == r[0]] for r in roles}

    def write(role, depth):
        _, _, _, body = next(r for r in roles if r[0] == role)
        parent = parent_of[role]
        if body is not None:
            G[role] = RM * W[body] * _rest_correction(body, arm_deg).inv() * RM.inv()
        else:
            G[role] = G[parent] * RM * Rotation.from_euler("xyz", _EXTRA_LOCAL[role], degrees=True) * RM.inv()
        local = G[role] if parent is None else G[parent].inv() * G[role]
        order = orders.get(role, "ZXY")
        ang = local.as_euler(order, degrees=True)
        offset = M @ (rest[role] - (rest[parent] if parent else 0.0)) / unit
        rot = [f"{a}rotation" for a in order]
        if parent is None or six:
            pos_names = ["Xposition", "Yposition", "Zposition"]
            pos = (M @ root_pos.T).T / unit if (parent is None and root_pos is not None) else np.tile(offset, (n, 1))
            if interleave and parent is not None:
                chans = [rot[0], pos_names[0], rot[1], pos_names[1], rot[2], pos_names[2]]
                cols = [ang[:, 0], pos[:, 0], ang[:, 1], pos[:, 1], ang[:, 2], pos[:, 2]]
            else:
                chans, cols = pos_names + rot, [pos[:, 0], pos[:, 1], pos[:, 2], ang[:, 0], ang[:, 1], ang[:, 2]]
        else:
            chans, cols = rot, [ang[:, 0], ang[:, 1], ang[:, 2]]
        ind = "  " * depth
        lines.append(f"{ind}{'ROOT' if parent is None else 'JOINT'} {names[role]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET " + " ".join(f"{x:.6f}" for x in offset))
        lines.append(f"{ind}  CHANNELS {len(chans)} " + " ".join(chans))
        values.extend(cols)
        for c in children[role]:
            write(c, depth + 1)
        if role in END_SITES:
            e = M @ np.asarray(END_SITES[role], dtype=float) / unit
            lines.extend([f"{ind}  End Site", f"{ind}  {{", f"{ind}    OFFSET " + " ".join(f"{x:.6f}" for x in e),
                          f"{ind}  }}"])  # fmt: skip
        lines.append(f"{ind}}}")

    write("pelvis", 0)
    data = np.stack(values, axis=1)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {frame_time:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in data]
    return "\n".join(lines) + "\n"


def _known_angles(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random poses 10 % inside every range; shoulder abduction >= 20 deg from the 90 deg gimbal lock."""
    lo, hi = RANGES[:, 0], RANGES[:, 1]
    q = rng.uniform(lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo), size=(n, len(NAMES)))
    for s in ("r", "l"):
        k = J[f"shoulder_abd_{s}"]
        a = np.radians(rng.uniform(-24.0, 70.0, n))
        high = rng.random(n) < 0.3  # some above 90: the other Euler branch
        q[:, k] = np.where(high, np.radians(rng.uniform(110.0, 160.0, n)), a)
    return q


def _assert_angles(res, q, tol=ANGLE_TOL_DEG):
    err = np.degrees(np.abs(res.angles - q)).max(axis=0)
    worst = int(np.argmax(err))
    assert err[worst] < tol, f"{res.joint_names[worst]}: {err[worst]:.3g} deg"


# ----------------------------------------------------------------------------- retargeting known angles
@pytest.mark.parametrize("order", ["ZYX", "XYZ", "YXZ", "ZXY", "YZX", "XZY"])
def test_each_channel_order_retargets_known_angles(order):
    q = _known_angles(np.random.default_rng(12), 40)
    orders = {r[0]: order for r in RIG}
    res = retarget(parse_bvh(_clip_text(q, _cmu_names(), orders=orders), "cmu.bvh"))
    assert res.map_name == "cmu"
    _assert_angles(res, q)
    # every avatar joint is a 3-, 2- or 1-hinge chain fed a rotation it can make: residual only rounding
    assert max(res.residual_max_deg().values()) < ANGLE_TOL_DEG


def test_mixed_orders_per_joint_and_frame_time():
    q = _known_angles(np.random.default_rng(3), 20)
    cycle = ["ZYX", "XYZ", "YXZ", "ZXY", "YZX", "XZY"]
    orders = {r[0]: cycle[k % 6] for k, r in enumerate(RIG)}
    clip = parse_bvh(_clip_text(q, _cmu_names(), orders=orders, frame_time=1 / 120), "mixed.bvh")
    res = retarget(clip)
    assert res.frame_time == pytest.approx(1 / 120, abs=5e-9)  # printed with 8 decimals
    _assert_angles(res, q)


@pytest.mark.parametrize("arm_deg", [90.0, 45.0], ids=["T-pose", "A-pose"])
def test_tpose_and_apose_rest_land_on_the_anatomical_pose(arm_deg):
    q = _known_angles(np.random.default_rng(5), 30)
    res = retarget(parse_bvh(_clip_text(q, _cmu_names(), arm_deg=arm_deg), "rest.bvh"))
    _assert_angles(res, q)

    # independent of the writer's rest correction: the clip's rest itself (every channel 0) is arm_deg of
    # shoulder abduction and nothing else (its clavicles and spine links are not rotated either) ...
    text = _clip_text(np.zeros((1, len(NAMES))), _cmu_names(), arm_deg=arm_deg)
    head, body = text.split("MOTION\n")
    n_ch = len(body.splitlines()[2].split())
    zero = head + "MOTION\nFrames: 1\nFrame Time: 0.033333\n" + " ".join(["0"] * n_ch) + "\n"
    r0 = retarget(parse_bvh(zero, "zero.bvh"))
    expect = np.zeros(len(NAMES))
    expect[[J["shoulder_abd_l"], J["shoulder_abd_r"]]] = math.radians(arm_deg)
    assert np.degrees(np.abs(r0.angles[0] - expect)).max() < ANGLE_TOL_DEG
    # ... and the frame that turns the arms down to the sides is the anatomical pose, q = 0
    assert np.degrees(np.abs(res.angles[0] - q[0])).max() < ANGLE_TOL_DEG
    down = retarget(parse_bvh(text, "down.bvh"))
    assert np.degrees(np.abs(down.angles[0])).max() < ANGLE_TOL_DEG


def test_centimetres_six_channel_joints_and_root_follow():
    rng = np.random.default_rng(8)
    n = 30
    q = _known_angles(rng, n)
    t = np.arange(n) / 30
    root_pos = np.stack([0.4 * t, 0.1 * np.sin(t), 0.916469 + 0.02 * np.cos(3 * t)], axis=1)
    heading = Rotation.from_euler("zyx", np.stack([0.8 * t, 0.1 * np.sin(2 * t), 0.05 * t], axis=1))
    text = _clip_text(q, _cmu_names(), unit=0.01, six=True, interleave=True, root_pos=root_pos, pelvis=heading)
    clip = parse_bvh(text, "cm.bvh")
    assert clip.channels[1][:2] == ("Zrotation", "Xposition")  # interleaved positions on a non-root joint
    res = retarget(clip, root=RootMode.FOLLOW)
    assert res.unit is LengthUnit.CENTIMETRE
    _assert_angles(res, q)
    # root position: printed to 1e-6 cm = 1e-8 m
    np.testing.assert_allclose(res.root.position_m, root_pos, atol=1e-7)
    got = Rotation.from_quat(res.root.orientation[:, [1, 2, 3, 0]])
    assert np.degrees((got.inv() * heading).magnitude()).max() < ANGLE_TOL_DEG
    # scale: the avatar's extent over the rig's, both from the lowest to the highest joint or End Site at rest
    rest = {}
    for role, parent, off, _ in RIG:
        rest[role] = np.asarray(off, dtype=float) + (rest[parent] if parent else 0.0)
    z = [p[2] for p in rest.values()] + [rest[r][2] + e[2] for r, e in END_SITES.items()]
    assert res.clip_height_m == pytest.approx(max(z) - min(z), abs=1e-7)  # lengths printed to 1e-6 cm
    own = retarget(parse_bvh(bvh_io.bvh_text(MODEL, np.tile(MODEL.qpos0, (2, 1)), 30), "own.bvh"))
    assert own.unit is LengthUnit.METRE
    assert res.root.scale == pytest.approx(own.clip_height_m / res.clip_height_m, rel=1e-9)
    assert retarget(clip).root is None  # FIXED: no root trajectory
    forced = retarget(clip, unit=LengthUnit.METRE)  # a given unit is not second-guessed
    assert forced.unit is LengthUnit.METRE and forced.clip_height_m == pytest.approx(100 * res.clip_height_m, rel=1e-12)
    _assert_angles(forced, q)  # angles do not depend on the unit


@pytest.mark.parametrize(
    "names, axes, expect",
    [(_cmu_names("mixamorig:", hip_joints=False), "mixamo_y_up", "mixamo"),
     (_rigify_names(), "blender_z_up", "rigify"),
     (_cmu_names(), "limbctl", "cmu")],
    ids=["mixamo", "rigify", "cmu-x-forward"],
)  # fmt: skip
def test_named_skeletons_are_detected_and_retargeted(names, axes, expect):
    q = _known_angles(np.random.default_rng(21), 25)
    res = retarget(parse_bvh(_clip_text(q, names, axes=axes, arm_deg=90.0), f"{expect}.bvh"))
    assert res.map_name == expect
    _assert_angles(res, q)


def test_a_partial_rigify_clip_holds_its_missing_hands_at_neutral():
    # a Blender Rigify clip that names its head "face" and has no hand bones (and so no fingers): refused before
    # ("3 bodies unmatched"); now the head is known by its alias and the wrists are held at neutral, listed
    names = _rigify_names() | {"head": "face", "hand_l": None, "hand_r": None, "finger_l": None, "finger_r": None}
    q = _known_angles(np.random.default_rng(5), 20)
    res = retarget(parse_bvh(_clip_text(q, names, axes="blender_z_up"), "rigify.bvh"))
    assert res.map_name == "rigify" and res.missing == ("hand_r", "hand_l")
    assert set(res.undriven) == {"wrist_r", "wrist_l"}
    s = res.summary()
    assert s["missing"] == ["hand_r", "hand_l"] and set(s["undriven"]) == {"wrist_r", "wrist_l"}
    wrists = [J["wrist_flex_r"], J["wrist_flex_l"]]
    assert np.all(res.angles[:, wrists] == 0.0)
    q_held = q.copy()
    q_held[:, wrists] = 0.0
    _assert_angles(res, q_held)  # the head ("face") and every other joint: the known angles


def test_a_prefix_on_every_joint_is_matched_or_named():
    q = _known_angles(np.random.default_rng(6), 10)
    res = retarget(parse_bvh(_clip_text(q, _cmu_names("Character1_")), "prefixed.bvh"))
    assert res.map_name == "cmu"
    _assert_angles(res, q)
    # names no map knows, behind a common prefix: the error says the prefix was tried
    odd = {k: (f"Character1_b_joint{i}" if v else None) for i, (k, v) in enumerate(_cmu_names().items())}
    with pytest.raises(LimbctlError) as exc:
        retarget(parse_bvh(_clip_text(q, odd), "odd.bvh"))
    _one_line(exc, "odd.bvh", "match no skeleton map", "prefix 'Character1_b_'")


def test_folded_and_dropped_joints_are_listed():
    q = _known_angles(np.random.default_rng(2), 5)
    res = retarget(parse_bvh(_clip_text(q, _cmu_names()), "fold.bvh"))
    folded = dict(res.folded)
    assert folded == {"LHipJoint": "hip_l", "RHipJoint": "hip_r", "Spine": "spine", "Spine1": "spine",
                      "Neck": "neck", "Neck1": "neck", "LeftShoulder": "shoulder_l", "RightShoulder": "shoulder_r"}
    assert set(res.dropped) == {"LeftToeBase", "RightToeBase", "LeftHandIndex1", "RightHandIndex1"}
    assert res.undriven == ()


def test_rotation_the_avatar_cannot_make_is_reported_as_residual():
    n = 20
    q = _known_angles(np.random.default_rng(4), n)
    beta = np.radians(np.linspace(-25.0, 25.0, n))  # elbow abduction (about the forward axis x)
    gamma = np.radians(np.linspace(0.0, 30.0, n))  # neck lateral bend: the neck has flexion and twist only
    q[:, [J["neck_flex"], J["neck_twist"]]] = 0.0  # so that the bend is the whole swing of L = S T(z)
    swing = {"forearm_l": Rotation.from_rotvec(beta[:, None] * [1.0, 0, 0]),
             "head": Rotation.from_rotvec(gamma[:, None] * [1.0, 0, 0])}  # fmt: skip
    res = retarget(parse_bvh(_clip_text(q, _cmu_names(), swing=swing), "abd.bvh"))
    # the swing precedes the hinge (L = S T(a)): the twist is exactly the known flexion, the swing exactly beta
    _assert_angles(res, q)
    k = res.joints.index
    np.testing.assert_allclose(res.residual_deg[:, k("elbow_l")], np.degrees(np.abs(beta)), atol=ANGLE_TOL_DEG)
    np.testing.assert_allclose(res.residual_deg[:, k("neck")], np.degrees(gamma), atol=ANGLE_TOL_DEG)
    others = [j for j in res.joints if j not in ("elbow_l", "neck")]
    assert max(res.residual_max_deg()[j] for j in others) < ANGLE_TOL_DEG
    assert res.residual_max_deg()["elbow_l"] == pytest.approx(25.0, abs=ANGLE_TOL_DEG)


def test_a_shoulder_past_its_rotation_range_stays_on_one_euler_branch():
    # the arm raised forward (flexion 95, abduction 20 deg) and turned out past the 70 deg rotation limit and
    # back: from 80 deg on the other Euler solution (-85, 160, rot - 180) violates the ranges less, and a
    # choice per frame jumped to it and back (155 deg of flexion in one frame). One branch for the whole motion:
    # flexion and abduction stay what the clip says, rotation is clipped at its bound.
    n = 60
    q = np.zeros((n, len(NAMES)))
    rot = np.radians(60.0 + 40.0 * np.sin(np.pi * np.linspace(0.0, 1.0, n)))  # 60 -> 100 -> 60 deg
    q[:, J["shoulder_flex_l"]], q[:, J["shoulder_abd_l"]], q[:, J["shoulder_rot_l"]] = math.radians(95.0), \
        math.radians(20.0), rot
    res = retarget(parse_bvh(_clip_text(q, _cmu_names()), "flip.bvh"))
    cols = [J[f"shoulder_{d}_l"] for d in ("flex", "abd", "rot")]
    np.testing.assert_allclose(np.degrees(res.angles[:, cols[:2]]), [[95.0, 20.0]] * n, atol=ANGLE_TOL_DEG)
    np.testing.assert_allclose(res.angles[:, cols[2]], np.minimum(rot, RANGES[cols[2], 1]), atol=1e-5)
    # the largest step between frames is the clip's own (40 deg * pi / 59 = 2.1 deg), not a flip
    assert np.degrees(np.abs(np.diff(res.angles, axis=0))).max() < 2.2
    assert res.summary()["jumps"] == {}


def test_a_hinge_crossing_half_a_turn_from_its_range_is_unwrapped_not_jumped():
    # the elbow bent on past 180 deg (to 280): taken per frame nearest the range's centre (70 deg) it read
    # -110 deg from 250 on and was clipped to the other bound; unwrapped it stays at the upper bound
    n = 40
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_r"]] = np.radians(np.linspace(120.0, 280.0, n))
    res = retarget(parse_bvh(_clip_text(q, _cmu_names()), "wrap.bvh"))
    hi = RANGES[J["elbow_flex_r"], 1]
    np.testing.assert_allclose(res.angles[:, J["elbow_flex_r"]], np.minimum(q[:, J["elbow_flex_r"]], hi), atol=1e-5)


def test_a_jump_in_the_clip_is_reported():
    # a frame missing from a clip: the elbow 20 -> 110 deg between frames 15 and 16
    n = 30
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_l"]] = np.radians(np.where(np.arange(n) < 16, 20.0, 110.0))
    res = retarget(parse_bvh(_clip_text(q, _cmu_names()), "jump.bvh"))
    s = res.summary()
    assert s["jump_threshold_deg"] == 45.0 and list(s["jumps"]) == ["elbow_flex_l"]
    j = s["jumps"]["elbow_flex_l"]
    assert j["count"] == 1 and j["times_s"] == [pytest.approx(16 * res.frame_time, abs=1e-12)]  # the later frame
    assert j["max_deg"] == pytest.approx(90.0, abs=ANGLE_TOL_DEG)


EXTREMITIES = ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")


def _extremity_error(clip_text_in: str, clip_text_out: str) -> dict[str, float]:
    """RMS distance per extremity between two BVH texts of one skeleton, relative to the root, by forward kinematics
    from the ``bvh`` package (tests/real_clips.fk) [% of the skeleton's standing height, joints only]."""
    a, b = real_clips.fk(clip_text_in), real_clips.fk(clip_text_out)
    h = real_clips.height(clip_text_in)
    n = min(a["Hips"].shape[0], b["Hips"].shape[0])  # the frames both have
    rel = lambda p, j: (p[j] - p["Hips"])[:n]  # noqa: E731
    return {j: float(100.0 * np.sqrt(np.mean(np.sum((rel(a, j) - rel(b, j)) ** 2, axis=1))) / h) for j in EXTREMITIES}


@pytest.mark.parametrize("mirrored", [True, False], ids=["right-side-mirrored", "all-along-plus-x"])
def test_a_motionbuilder_shaped_walk_puts_hands_feet_and_head_where_the_clip_does(mirrored):
    # tests/real_clips.py: bones along local X, centimetres, ZYX 3-channel joints, clavicles and extra spine
    # links, the standing pose carried by the channel values (legs and arms strung up along X at zero). The
    # shortest arc from such a rest (a thigh turned 180 deg) left the twist of thighs and upper arms to chance:
    # hip rotation 50 deg off, knee residual 37 deg, wrist residual 130 deg, and, written back on the clip,
    # feet 16-17 % and hands 13-18 % of the height from where the clip puts them (the issue: 14-16 %)
    text, q = real_clips.walk_clip(120, mirrored=mirrored)
    clip = parse_bvh(text, "walk.bvh")
    res = retarget(clip)
    assert res.map_name == "cmu" and res.unit is LengthUnit.CENTIMETRE
    back = bvh_io.clip_text(clip, clip_motion(clip, res, res.angles, np.arange(clip.n_frames)), clip.frame_time)
    err = _extremity_error(text, back)
    assert max(err.values()) < 3.0, err  # the issue's goal
    # measured 2e-6 %: the file's rounding. The avatar's hinges are the clip's walk itself, but for the leaves
    # (wrists, ankles, neck), whose neutral such a rest cannot give: they are taken at their mean over the clip
    assert max(err.values()) < 1e-3, err
    leaves = [J[n] for n in NAMES if n.startswith(("wrist", "ankle", "neck"))]
    others = [k for k in range(len(NAMES)) if k not in leaves]
    assert np.degrees(np.abs(res.angles - q)[:, others]).max() < ANGLE_TOL_DEG
    # no residual, wrists and knees included; the neck's 0.005 deg: its two hinges (flexion, twist) about their
    # mean is not quite a flexion-twist pair
    assert max(res.residual_max_deg().values()) < 0.01, res.residual_max_deg()
    # the motion's world: the avatar's pelvis upright (the clip's pelvis only yaws, 4 deg), the size standing
    fol = retarget(clip, root=RootMode.FOLLOW)
    tilt = np.degrees(np.arccos(np.clip(Rotation.from_quat(fol.root.orientation[:, [1, 2, 3, 0]]).apply(
        [0.0, 0.0, 1.0])[:, 2], -1.0, 1.0)))
    assert tilt.max() < 5.0  # measured 3.4 deg: the mean head-over-pelvis direction leans (spine flexion 5 deg mean)
    speed = np.diff(fol.root.position_m, axis=0) / clip.frame_time  # the clip walks 1.2 m/s forward
    np.testing.assert_allclose(speed[:, 0].mean(), 1.2, atol=0.1)  # 3.4 deg of tilt: cos 3.4 deg = 0.998
    assert np.abs(speed[:, 1:].mean(axis=0)).max() < 0.1  # the tilt's sin 3.4 deg * 1.2 m/s = 0.07 m/s
    # the first frame's extent along the motion's up: toe tip 0.01 m to the head's End Site 1.74 m, knees bent a little
    # (from the rest, strung along X, it read 2.32 m)
    assert res.clip_height_m == pytest.approx(1.73, abs=0.02)


def test_a_motionbuilder_shaped_walk_with_a_stiff_elbow_and_knee_still_lands():
    # a left elbow held at 25 deg and a right knee at 10 deg give no axis to turn about: the upper arm's and the
    # thigh's twists then come from the shoulder's and hip's own mean pose, taken untwisted (the walk's mean
    # shoulder and hip rotation are 0.4 and 0.7 deg: 5 deg sines over a clip of 3.6 strides)
    q = real_clips.walk_angles(120)
    q[:, J["elbow_flex_l"]], q[:, J["knee_flex_r"]] = math.radians(25.0), math.radians(10.0)
    text, q = real_clips.walk_clip(q=q, mirrored=False)
    clip = parse_bvh(text, "stiff.bvh")
    res = retarget(clip)
    back = bvh_io.clip_text(clip, clip_motion(clip, res, res.angles, np.arange(clip.n_frames)), clip.frame_time)
    err = _extremity_error(text, back)
    assert max(err.values()) < 3.0, err  # measured 0.06 % (the shortest arc from the rest: 11.6 %)
    assert np.degrees(np.abs(res.angles - q)[:, [J["hip_rot_r"], J["shoulder_rot_l"]]]).max() < 1.0  # 0.74 deg


def test_clip_fraction_of_a_clip_beyond_range():
    n = 40
    q = np.zeros((n, len(NAMES)))
    elbow = np.radians(np.linspace(100.0, 178.0, n))  # range [-5, 145]: 145 < x from frame 23 on (2 deg steps)
    q[:, J["elbow_flex_r"]] = elbow
    q[:, J["knee_flex_l"]] = np.radians(np.where(np.arange(n) % 4 == 0, -20.0, 30.0))  # hyperextension, 1 in 4
    res = retarget(parse_bvh(_clip_text(q, _cmu_names()), "beyond.bvh"))
    beyond = np.degrees(elbow) > 145.0
    assert res.clip_fraction[J["elbow_flex_r"]] == beyond.mean()  # exact: a count of frames
    assert res.clip_fraction[J["knee_flex_l"]] == 0.25
    assert np.all(res.angles[beyond, J["elbow_flex_r"]] == RANGES[J["elbow_flex_r"], 1])  # clipped: the bound itself
    assert res.angles[0, J["knee_flex_l"]] == RANGES[J["knee_flex_l"], 0]
    others = [k for k in range(len(NAMES)) if k not in (J["elbow_flex_r"], J["knee_flex_l"])]
    assert np.all(res.clip_fraction[others] == 0.0)


def test_user_map(tmp_path):
    names = {k: (f"b_{k}" if v else None) for k, v in _cmu_names().items()}
    bodies = "\n".join(f'{r[3]} = "b_{r[0]}"' for r in RIG if r[3])
    (tmp_path / "mine.toml").write_text(f'name = "mine"\n[bodies]\n{bodies}\n')
    q = _known_angles(np.random.default_rng(9), 10)
    clip = parse_bvh(_clip_text(q, names), "mine.bvh")
    res = retarget(clip, skeleton=tmp_path / "mine.toml")
    assert res.map_name == "mine"
    _assert_angles(res, q)


# ----------------------------------------------------------------------------- round trip through `animate`'s BVH
def _motion_angles(name: str, dt: float):
    motion = load_motion(name, NAMES, RANGES)
    ref = MotionReference(motion)
    n = int(round(motion.one_pass_duration() / dt)) + 1
    q = np.empty((n, len(NAMES)))
    cur = motion.start.copy()
    for k in range(n):  # the controller's perfect tracking: the FSM sees the reference itself
        ref.update(k * dt, cur)
        cur = ref(k * dt)[0]
        q[k] = cur
    return q


@pytest.mark.parametrize("motion", shipped_motions())
def test_round_trip_of_the_animate_bvh(tmp_path, motion):
    dt, fps = 1e-3, 30
    q = _motion_angles(motion, dt)
    # as limbctl animate writes motion.bvh (avatar_motion.frames + limbctl.io.bvh), without running the controller
    tf = np.arange(0.0, (q.shape[0] - 1) * dt + 1e-9, 1.0 / fps)
    idx = np.rint(tf / dt).astype(int)
    qpos = np.tile(MODEL.qpos0, (tf.size, 1))
    qpos[:, : len(NAMES)] = q[idx]
    path = bvh_io.save_bvh(tmp_path / "motion.bvh", MODEL, qpos, fps)
    res = retarget_file(path)
    assert res.map_name == "limbctl" and res.folded == () and res.dropped == ()
    summary = json.loads(json.dumps(res.summary()))  # JSON-ready, for a tracker's summary.json
    assert summary["unit"] == "metre" and summary["clip_fraction"]["elbow_flex_r"] == 0.0
    # at the frames: the file's rounding only, except near a shoulder's gimbal lock (the throw's wind-up
    # holds abduction at exactly 90 deg with rotation -75). There only flexion - rotation is defined and the
    # same arm pose results from any split: the retarget interpolates the rotation from the frames around.
    # Within 0.06 deg of the lock (|cos| < 1e-3) the file's rounding (1.7e-8 rad) moves the split by up to
    # 1.7e-8 / |cos| rad, so there the pose is checked, and the angles to 0.1 deg.
    known = q[idx]
    lock = np.zeros(known.shape, dtype=bool)
    for s_ in ("r", "l"):
        cols = [J[f"shoulder_{d}_{s_}"] for d in ("flex", "abd", "rot")]
        at = np.abs(np.cos(known[:, cols[1]])) < 1e-3
        lock[np.ix_(at, cols)] = True
        if at.any():  # the pose is the same: the shoulder's rotation matches to the file's rounding
            axes = [MODEL.jnt_axis[MODEL.joint(NAMES[c]).id] for c in cols]
            rot = lambda qq: Rotation.from_rotvec(qq[:, [0]] * axes[0]) * Rotation.from_rotvec(  # noqa: E731
                qq[:, [1]] * axes[1]) * Rotation.from_rotvec(qq[:, [2]] * axes[2])
            diff = rot(known[at][:, cols]).inv() * rot(res.angles[at][:, cols])
            assert np.degrees(diff.magnitude()).max() < ANGLE_TOL_DEG
    err = np.degrees(np.abs(res.angles - known))
    assert err[~lock].max() < ANGLE_TOL_DEG
    assert err[lock].max(initial=0.0) < 0.1  # measured 0.05 deg (the throw)
    s = res.sample(dt)
    ref = q[: s.t.size]
    # between frames: the cubic spline through 30 fps samples of minimum-jerk moves. The issue's bound is
    # 0.5 deg RMS per joint; the spline's error here is two orders smaller.
    rms = np.degrees(np.sqrt(np.mean((s.q - ref) ** 2, axis=0)))
    assert rms.max() < 0.5
    # measured 0.032 deg (right elbow, the wave's fastest joint; max 0.095 deg between frames)
    assert rms.max() < 0.05


def test_sample_gives_rates_and_accelerations_of_the_spline():
    # one joint on a known sine: q = A sin(w t), 30 fps, sampled at 1 kHz
    n, fps = 61, 30
    t = np.arange(n) / fps
    A, w = math.radians(40.0), 2 * math.pi * 0.5
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_l"]] = math.radians(60.0) + A * np.sin(w * t)
    res = retarget(parse_bvh(_clip_text(q, _cmu_names()), "sine.bvh"))
    s = res.sample(1e-3)
    k = J["elbow_flex_l"]
    inner = (s.t > 0.2) & (s.t < t[-1] - 0.2)  # away from the not-a-knot ends
    h = 1 / fps
    f4 = A * w**4  # largest fourth derivative of q [rad/s^4]
    # Hall & Meyer (1976, J Approx Theory 16:105) bound a complete cubic spline's errors in q, qd and qdd by
    # 5/384 h^4, 1/24 h^3 and 3/8 h^2 times f4; away from its ends the not-a-knot spline meets them (measured:
    # 0.41, 0.20 and 0.22 of each). Linear interpolation or a one-frame shift miss them by orders of magnitude.
    assert np.abs(s.q[inner, k] - (math.radians(60) + A * np.sin(w * s.t[inner]))).max() < 5 / 384 * h**4 * f4
    assert np.abs(s.qd[inner, k] - A * w * np.cos(w * s.t[inner])).max() < h**3 * f4 / 24
    assert np.abs(s.qdd[inner, k] + A * w * w * np.sin(w * s.t[inner])).max() < 3 / 8 * h**2 * f4
    assert res.times[-1] - 1e-3 < s.t[-1] <= res.times[-1]  # up to the last frame
    with pytest.raises(LimbctlError, match="dt"):
        res.sample(0.0)


# ----------------------------------------------------------------------------- bad input: one line each
GOOD = _clip_text(np.zeros((3, len(NAMES))), _cmu_names())


def _offset(text: str, xyz: str) -> str:
    """``text`` with its first JOINT's OFFSET set to ``xyz``."""
    i = text.index("OFFSET", text.index("JOINT"))
    return text[:i] + "OFFSET " + xyz + text[text.index("\n", i):]


def _frames(text: str, edit) -> str:
    """``text`` with each frame line's values ``v`` (strings) replaced by ``edit(k, v)`` (``k``: from 0)."""
    head, motion = text.split("MOTION\n")
    lines = motion.rstrip("\n").split("\n")
    rows = [" ".join(edit(k, row.split())) for k, row in enumerate(lines[2:])]
    return head + "MOTION\n" + "\n".join(lines[:2] + rows) + "\n"


def test_a_utf8_byte_order_mark_is_skipped(tmp_path):
    path = tmp_path / "bom.bvh"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())  # as Windows tools write UTF-8
    clip, plain = read_bvh(path), parse_bvh(GOOD)
    assert clip.names == plain.names and np.array_equal(clip.motion, plain.motion)  # the same text: exact


def _one_line(exc: pytest.ExceptionInfo, *parts: str) -> None:
    msg = str(exc.value)
    assert "\n" not in msg
    for p in parts:
        assert p in msg, msg


@pytest.mark.parametrize(
    "edit, parts",
    [
        (lambda s: s.replace("HIERARCHY\n", "", 1), ["bad.bvh", "no HIERARCHY"]),
        (lambda s: s.split("MOTION")[0], ["bad.bvh", "no MOTION"]),
        (lambda s: s.replace("Frames: 3", "Frames: 4"), ["bad.bvh", "Frames: 4", "3 frame lines"]),
        (lambda s: s.rstrip("\n").rsplit("\n", 1)[0] + "\n", ["bad.bvh", "Frames: 3", "2 frame lines"]),
        (lambda s: s.rstrip("\n").rsplit(" ", 1)[0] + "\n", ["bad.bvh", "frame 3 has", "channels"]),
        (lambda s: s.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrot Yrotation", 1),
         ["bad.bvh", "unknown channel 'Xrot'", "allowed: Xposition"]),
        (lambda s: s.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Zrotation", 1), ["bad.bvh", "CHANNELS 4"]),
        (lambda s: s[: s.rindex("\n", 0, -1)] + "\n" + " ".join(["nan"] + s.rstrip().rsplit("\n", 1)[1].split()[1:])
         + "\n", ["bad.bvh", "frame 3", "Xposition is nan", "finite"]),
        (lambda s: s.rstrip("\n") + "x\n", ["bad.bvh", "is not a number"]),
        (lambda s: s.replace("Frame Time: 0.03333333", "Frame Time: 0"), ["bad.bvh", "Frame Time", "> 0"]),
        # finite but absurd (issue 17): a frame time of weeks, a skeleton of no unit, angles and positions no
        # body has, and Python's lax number syntax (1_0 is 10 to float() and numpy)
        (lambda s: s.replace("Frame Time: 0.03333333", "Frame Time: 1e300"),
         ["bad.bvh", "line 159", "Frame Time must be within [0.0001, 1] s", "got 1e300"]),
        (lambda s: s.replace("Frame Time: 0.03333333", "Frame Time: 1e6"), ["bad.bvh", "[0.0001, 1] s", "got 1e6"]),
        (lambda s: _offset(s, "0 1e308 0"), ["bad.bvh", "rest skeleton spans 1e+308 file units", "'LHipJoint'",
                                             "spans 0.1 to 10000"]),
        (lambda s: _offset(s, "1e30 0 0"), ["bad.bvh", "rest skeleton spans 1e+30 file units"]),
        (lambda s: _frames(s, lambda k, v: ["1e308"] * len(v)),
         ["bad.bvh", "line 160: frame 1, joint 'Hips'", "is 1e+308 deg", "within +-1e+06 deg"]),
        (lambda s: _frames(s, lambda k, v: [str(1e6 * k)] + v[1:]),  # metres: 1e6 m per frame
         ["bad.bvh", "frame 2, joint 'Hips' Xposition is 1e+06", "within +-1000 rest skeleton sizes"]),
        (lambda s: _frames(s, lambda k, v: [str(100.0 * (k == 1))] + v[1:]),  # 100 m there and back
         ["bad.bvh", "frame 2, joint 'Hips' Xposition moves 100", "at most 10 rest skeleton sizes", "per frame"]),
        (lambda s: _frames(s, lambda k, v: v[:4] + ["1_0"] + v[5:] if k == 1 else v), ["line 161: frame 2: '1_0'",
                                                                                      "not a number"]),
        (lambda s: _frames(s, lambda k, v: v[:4] + ["\uff11\uff10"] + v[5:] if k == 2 else v),  # fullwidth 10
         ["frame 3", "not a number"]),
        (lambda s: _offset(s, "0 1_0 0"), ["bad.bvh", "OFFSET y must be a number, got '1_0'"]),
        (lambda s: s.replace("Frame Time: 0.03333333", "Frame Time: 0.0_3"), ["Frame Time", "'0.0_3'"]),
        (lambda s: s.replace("Frames: 3", "Frames: 0_3"), ["Frames must be a whole number", "'0_3'"]),
    ],
    ids=["no-hierarchy", "no-motion", "frames-more", "frames-fewer", "short-line", "channel-name",
         "channel-count", "nan", "not-a-number", "frame-time", "frame-time-1e300", "frame-time-1e6",
         "offset-1e308", "offset-1e30", "channels-1e308", "root-1e6-m", "root-jump", "underscore",
         "fullwidth-digits", "offset-underscore", "frame-time-underscore", "frames-underscore"],
)  # fmt: skip
def test_bad_bvh_is_one_line(edit, parts):
    with pytest.raises(LimbctlError) as exc:
        parse_bvh(edit(GOOD), "bad.bvh")
    _one_line(exc, *parts)


def test_bad_file_and_maps_are_one_line(tmp_path):
    bodies = avatar.BODY_NAMES
    with pytest.raises(LimbctlError) as exc:
        read_bvh(tmp_path / "none.bvh")
    _one_line(exc, "none.bvh", "no such file")

    (tmp_path / "unknown_body.toml").write_text('name = "x"\n[bodies]\npelvis = "Hips"\nshoulder_l = "LeftArm"\n')
    with pytest.raises(LimbctlError) as exc:
        load_map(tmp_path / "unknown_body.toml", bodies)
    _one_line(exc, "unknown_body.toml", "bodies.shoulder_l", "unknown avatar body", "allowed: pelvis, torso")

    (tmp_path / "field.toml").write_text('name = "x"\nprefix = "a"\n[bodies]\npelvis = "Hips"\n')
    with pytest.raises(LimbctlError) as exc:
        load_map(tmp_path / "field.toml", bodies)
    _one_line(exc, "field.toml", "unknown field 'prefix'", "allowed: name, description, prefixes, bodies")

    (tmp_path / "broken.toml").write_text('name = "x\n')
    with pytest.raises(LimbctlError) as exc:
        load_map(tmp_path / "broken.toml", bodies)
    _one_line(exc, "broken.toml", "malformed TOML")

    (tmp_path / "value.toml").write_text('name = "x"\n[bodies]\npelvis = 3\n')
    with pytest.raises(LimbctlError) as exc:
        load_map(tmp_path / "value.toml", bodies)
    _one_line(exc, "value.toml", "bodies.pelvis", "BVH joint name")

    with pytest.raises(LimbctlError) as exc:
        load_map("nosuchmap", bodies)
    _one_line(exc, "--skeleton", "nosuchmap", ", ".join(shipped_maps()))

    # a map naming BVH joints the clip does not have
    clip = parse_bvh(GOOD, "good.bvh")
    (tmp_path / "absent.toml").write_text('name = "absent"\n[bodies]\npelvis = "Hips"\ntorso = "Chest"\n')
    with pytest.raises(LimbctlError) as exc:
        retarget(clip, skeleton=tmp_path / "absent.toml")
    _one_line(exc, "good.bvh", "absent.toml", "bodies.torso", "'Chest'")

    # a map that crosses the clip's tree
    (tmp_path / "cross.toml").write_text('name = "cross"\n[bodies]\npelvis = "Hips"\ntorso = "Spine2"\n'
                                         'upper_arm_l = "LeftUpLeg"\n')  # fmt: skip
    with pytest.raises(LimbctlError) as exc:
        retarget(clip, skeleton=tmp_path / "cross.toml")
    _one_line(exc, "cross.toml", "bodies.upper_arm_l = 'LeftUpLeg'", "not below bodies.torso")

    # a clip whose names match no map
    odd = GOOD.replace("Hips", "Root").replace("LeftArm", "L_Arm")
    with pytest.raises(LimbctlError) as exc:
        retarget(parse_bvh(odd, "odd.bvh"))
    _one_line(exc, "odd.bvh", "match no skeleton map", "--skeleton")


def test_shipped_maps_parse():
    assert shipped_maps() == ["cmu", "limbctl", "mixamo", "rigify"]
    for name in shipped_maps():
        m = load_map(name, avatar.BODY_NAMES)
        assert {b for b, _ in m.bodies} == set(avatar.BODY_NAMES)  # every shipped map drives every body


def test_reader_takes_crlf_tabs_and_the_avatar_writer_layout():
    q = _known_angles(np.random.default_rng(6), 4)
    text = bvh_io.bvh_text(MODEL, np.tile(MODEL.qpos0, (4, 1)) + np.pad(q, ((0, 0), (0, MODEL.nq - q.shape[1]))), 30)
    a = parse_bvh(text, "lf.bvh")
    b = parse_bvh(text.replace("\n", "\r\n").replace(" ", "\t"), "crlf.bvh")
    assert a.names == b.names and a.channels == b.channels
    np.testing.assert_array_equal(a.motion, b.motion)  # the same numbers, parsed alike: exact
    assert a.names == avatar.BODY_NAMES and a.n_frames == 4
    assert a.end_sites[a.names.index("hand_r")] is not None and a.end_sites[0] is None


@pytest.mark.parametrize("convention", ["mixamo", "rigify"])
def test_writer_clip_of_a_renamed_avatar(tmp_path, convention):
    """The project's own writer on the avatar with its bodies renamed after a convention: the same angles back."""
    names = _cmu_names("mixamorig:", hip_joints=False) if convention == "mixamo" else _rigify_names()
    spec = mujoco.MjSpec.from_file(str(avatar.AVATAR_XML))
    for b in spec.bodies:
        if b.name in avatar.BODY_NAMES:
            b.name = names[b.name]
    model = spec.compile()
    q = _known_angles(np.random.default_rng(31), 30)
    path = bvh_io.save_bvh(tmp_path / "renamed.bvh", model, np.pad(q, ((0, 0), (0, model.nq - q.shape[1]))), 60)
    res = retarget_file(path)  # retargeted onto the shipped avatar (its default model)
    assert res.map_name == convention and res.dropped == () and res.folded == ()
    _assert_angles(res, q)
