"""Clips shaped like real MotionBuilder exports, and forward kinematics of a BVH file, for the mocap tests.

What a MotionBuilder (HumanIK) BVH export looks like, as in Ubisoft's LaFAN1 walks (Harvey et al. 2020,
ACM TOG 39:60; 30 fps, exported from MotionBuilder) and what this generator writes:

* MotionBuilder's names: ``Hips, Spine, Spine1, Spine2, Neck, Head, LeftShoulder, LeftArm, LeftForeArm,
  LeftHand, LeftUpLeg, LeftLeg, LeftFoot, LeftToeBase`` and the right side, End Sites at the leaves;
* centimetres, Y up, the actor facing +Z; the root has 6 channels, every other joint 3, ``Zrotation
  Yrotation Xrotation``;
* **every joint's frame has its bone along local X**: the OFFSET of the next joint on a chain is
  ``(+length, 0, 0)`` in its parent's frame (on the right ``(-length, 0, 0)`` with mirrored joint frames, or
  ``+length`` as in LaFAN1). With all channels 0 the skeleton is therefore not a T-pose but bones strung along X
  (legs and arms pointing up along the spine); the standing pose is carried by the channel values (a thigh
  about 180 deg, a foot about 90 deg: LaFAN1's standing frames read ``LeftUpLeg (175.5, -3.8, 173.0)``,
  ``LeftFoot (76.1, -2.3, -2.4)`` deg). Each joint's frame is also rolled about its bone by its own angle
  (:data:`ROLL_DEG`), as rigs' joint orients are.

The motion is a walk made from known avatar angles (:func:`walk_angles`): the avatar's body orientations
come from the MuJoCo model's hinge axes (no limbctl code), each BVH joint rides with the avatar body it
belongs to (:data:`RIG`), and the clip's skeleton has its own proportions (about 1.74 m) and bone
directions that differ from the avatar's by a few degrees (the head's and the foot's).

:func:`fk` is forward kinematics of a BVH text parsed by the independent ``bvh`` package (PyPI), vectorized
over frames with scipy rotations.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from limbctl.models import avatar

MODEL = avatar.build_model()
NAMES = avatar.joint_names(MODEL)
J = {n: k for k, n in enumerate(NAMES)}

# Columns: where the avatar's x (forward), y (left), z (up) go in the clip's coordinates (Y up, facing +Z).
M = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])

# (joint, parent, offset from the parent in the standing pose [m, avatar axes], avatar body it rides with,
#  next joint on its chain (its bone) or the End Site's offset)
_L = lambda s, y: [  # noqa: E731
    (f"{s}Shoulder", "Spine2", (-0.01, y * 0.03, 0.18), "torso", f"{s}Arm"),
    (f"{s}Arm", f"{s}Shoulder", (0.0, y * 0.14, 0.0), f"upper_arm_{s[0].lower()}", f"{s}ForeArm"),
    (f"{s}ForeArm", f"{s}Arm", (0.0, 0.0, -0.28), f"forearm_{s[0].lower()}", f"{s}Hand"),
    (f"{s}Hand", f"{s}ForeArm", (0.0, 0.0, -0.25), f"hand_{s[0].lower()}", (0.0, 0.0, -0.08)),
    (f"{s}UpLeg", "Hips", (0.0, y * 0.09, -0.05), f"thigh_{s[0].lower()}", f"{s}Leg"),
    (f"{s}Leg", f"{s}UpLeg", (0.0, 0.0, -0.42), f"shank_{s[0].lower()}", f"{s}Foot"),
    (f"{s}Foot", f"{s}Leg", (0.0, 0.0, -0.41), f"foot_{s[0].lower()}", f"{s}ToeBase"),
    (f"{s}ToeBase", f"{s}Foot", (0.13, 0.0, -0.06), f"foot_{s[0].lower()}", (0.05, 0.0, 0.0)),
]
RIG = [
    ("Hips", None, (0.0, 0.0, 0.95), "pelvis", "Spine"),
    ("Spine", "Hips", (0.0, 0.0, 0.08), "pelvis", "Spine1"),
    ("Spine1", "Spine", (0.0, 0.0, 0.12), "pelvis", "Spine2"),
    ("Spine2", "Spine1", (0.0, 0.0, 0.12), "torso", "Neck"),
    ("Neck", "Spine2", (0.0, 0.0, 0.22), "torso", "Head"),
    ("Head", "Neck", (0.01, 0.0, 0.10), "head", (0.0, 0.0, 0.15)),
] + _L("Left", 1) + _L("Right", -1)

ROLL_DEG = {"Hips": 90.0, "Spine": 0.0, "Spine1": 10.0, "Spine2": -10.0, "Neck": 0.0, "Head": 20.0,
            "LeftShoulder": 30.0, "LeftArm": -40.0, "LeftForeArm": -40.0, "LeftHand": 90.0, "LeftUpLeg": 0.0,
            "LeftLeg": 0.0, "LeftFoot": 15.0, "LeftToeBase": 0.0}
"""Roll of each joint's frame about its bone [deg] (the right side mirrors the left)."""

ORDER = "ZYX"


def walk_angles(n: int, fps: float = 30.0, stride_hz: float = 0.9) -> np.ndarray:
    """Avatar hinge angles of a walk (n, 25) [rad]: hip, knee, ankle, shoulder, elbow swings, a little spine,
    neck and wrist; the two sides half a stride apart, the arms opposite the legs."""
    t = np.arange(n) / fps
    w = 2 * math.pi * stride_hz
    q = np.zeros((n, len(NAMES)))
    deg = lambda name, v: q.__setitem__((slice(None), J[name]), np.radians(v))  # noqa: E731
    for s, ph in (("l", 0.0), ("r", math.pi)):
        p = w * t + ph
        deg(f"hip_flex_{s}", 10.0 + 25.0 * np.sin(p))
        deg(f"hip_abd_{s}", 3.0 + 3.0 * np.sin(p + 1.0))
        deg(f"hip_rot_{s}", 5.0 * np.sin(p + 0.5))
        deg(f"knee_flex_{s}", 32.0 + 28.0 * np.sin(p - 1.2))
        deg(f"ankle_flex_{s}", -5.0 + 12.0 * np.sin(p - 2.0))
        deg(f"shoulder_flex_{s}", 5.0 - 20.0 * np.sin(p))
        deg(f"shoulder_abd_{s}", 8.0 + 3.0 * np.sin(p))
        deg(f"shoulder_rot_{s}", 5.0 * np.sin(p + 0.3))
        deg(f"elbow_flex_{s}", 25.0 - 15.0 * np.sin(p))
        deg(f"wrist_flex_{s}", 5.0 * np.sin(p - 0.5))
    deg("spine_flex", 5.0 + 2.0 * np.sin(2 * w * t))
    deg("spine_lateral", 3.0 * np.sin(w * t))
    deg("spine_twist", 6.0 * np.sin(w * t + 0.2))
    deg("neck_flex", 3.0 * np.sin(2 * w * t + 0.4))
    deg("neck_twist", -4.0 * np.sin(w * t + 0.2))
    return q


def _avatar_world(q: np.ndarray, pelvis: Rotation) -> dict[str, Rotation]:
    """Body orientations from hinge angles, straight from MuJoCo's joint axes: W_b = W_parent R(a1,q1)..."""
    world = {}
    for b in range(1, MODEL.nbody):
        name = MODEL.body(b).name
        p = int(MODEL.body_parentid[b])
        r = pelvis if p == 0 else world[MODEL.body(p).name]
        for j in range(MODEL.body_jntadr[b], MODEL.body_jntadr[b] + MODEL.body_jntnum[b]):
            r = r * Rotation.from_rotvec(q[:, [J[MODEL.joint(j).name]]] * MODEL.jnt_axis[j][None, :])
        world[name] = r
    return world


def _frames(mirrored: bool) -> tuple[dict[str, np.ndarray], dict[str, Rotation]]:
    """Standing-pose joint positions [m] and joint frames (local -> avatar axes): X along the bone (-X on the
    right if ``mirrored``), rolled about it by ROLL_DEG."""
    pos: dict[str, np.ndarray] = {}
    for name, parent, off, _, _ in RIG:
        pos[name] = np.asarray(off, float) + (pos[parent] if parent else 0.0)
    frames = {}
    for name, _, _, _, nxt in RIG:
        bone = pos[nxt] - pos[name] if isinstance(nxt, str) else np.asarray(nxt, float)
        right = name.startswith("Right") and mirrored
        x = bone / np.linalg.norm(bone) * (-1.0 if right else 1.0)
        ref = np.array([0.0, 1.0, 0.0]) if abs(x[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        z = ref - (ref @ x) * x
        z /= np.linalg.norm(z)
        base = Rotation.from_matrix(np.stack([x, np.cross(z, x), z], axis=1))
        roll = ROLL_DEG[name.replace("Right", "Left")] * (-1.0 if right else 1.0)
        frames[name] = base * Rotation.from_euler("x", roll, degrees=True)
    return pos, frames


def walk_clip(n: int = 120, fps: float = 30.0, q: np.ndarray | None = None, mirrored: bool = True
              ) -> tuple[str, np.ndarray]:
    """A MotionBuilder-shaped BVH text of :func:`walk_angles` (or ``q``), and the avatar angles it was made from.

    ``mirrored``: the right side's bones along -X (else +X, as LaFAN1's)."""
    q = walk_angles(n, fps) if q is None else q
    n = q.shape[0]
    t = np.arange(n) / fps
    pos, frames = _frames(mirrored)
    pelvis = Rotation.from_euler("z", 4.0 * np.sin(2 * math.pi * 0.9 * t)[:, None], degrees=True)
    W = _avatar_world(q, pelvis)
    root = np.stack([1.2 * t, 0.02 * np.sin(2 * math.pi * 0.9 * t), 0.95 + 0.02 * np.sin(4 * math.pi * 0.9 * t)], 1)
    RM = Rotation.from_matrix(M)
    G = {name: RM * W[body] * frames[name] for name, _, _, body, _ in RIG}
    lines, cols = ["HIERARCHY"], []

    def write(name: str, depth: int) -> None:
        _, parent, _, _, nxt = next(r for r in RIG if r[0] == name)
        ind = "\t" * depth
        if parent is None:
            off = np.zeros(3)
            chans = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
            cols.extend(M @ root.T * 100.0)
            local = G[name]
        else:
            off = frames[parent].inv().apply(pos[name] - pos[parent]) * 100.0
            chans = "CHANNELS 3 Zrotation Yrotation Xrotation"
            local = G[parent].inv() * G[name]
        cols.extend(local.as_euler(ORDER, degrees=True).T)
        lines.extend([f"{ind}{'ROOT' if parent is None else 'JOINT'} {name}", f"{ind}{{",
                      f"{ind}\tOFFSET " + " ".join(f"{x:.6f}" for x in off), f"{ind}\t{chans}"])
        for child in (r[0] for r in RIG if r[1] == name):
            write(child, depth + 1)
        if not isinstance(nxt, str):
            end = frames[name].inv().apply(np.asarray(nxt, float)) * 100.0
            lines.extend([f"{ind}\tEnd Site", f"{ind}\t{{",
                          f"{ind}\t\tOFFSET " + " ".join(f"{x:.6f}" for x in end), f"{ind}\t}}"])
        lines.append(f"{ind}}}")

    write("Hips", 0)
    lines += ["MOTION", f"Frames: {n}", f"Frame Time: {1.0 / fps:.8f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in np.stack(cols, axis=1)]
    return "\n".join(lines) + "\n", q


def fk(text: str) -> dict[str, np.ndarray]:
    """World position of every joint per frame, (F, 3) [file units, file axes], from a BVH text parsed by the
    ``bvh`` package alone: root position channels are absolute, a child is at ``p_parent + R_parent OFFSET``,
    a joint's rotation is its channels composed in listed order, intrinsically (``R = R_1 R_2 R_3``)."""
    from bvh import Bvh

    mocap = Bvh(text)
    data = np.array(mocap.frames, dtype=float)
    pos: dict[str, np.ndarray] = {}
    rot: dict[str, Rotation] = {}
    col = 0
    for node in mocap.get_joints():
        name = node.name
        chans = mocap.joint_channels(name)
        vals = data[:, col : col + len(chans)]
        col += len(chans)
        r = [(c[0], vals[:, i]) for i, c in enumerate(chans) if c.endswith("rotation")]
        local = Rotation.from_euler("".join(a for a, _ in r), np.stack([v for _, v in r], axis=1), degrees=True)
        parent = mocap.joint_parent(name)
        if parent is None:
            pos[name] = np.stack([vals[:, chans.index(c)] for c in ("Xposition", "Yposition", "Zposition")], 1)
            rot[name] = local
        else:
            pos[name] = pos[parent.name] + rot[parent.name].apply(np.array(mocap.joint_offset(name), dtype=float))
            rot[name] = rot[parent.name] * local
    return pos


def height(text: str) -> float:
    """The skeleton's standing height in the file's units: FK of its first frame, along the clip's up (Y)."""
    p = fk(text)
    ys = np.array([v[0, 1] for v in p.values()])
    return float(ys.max() - ys.min())
