"""The walk's reference re-anchored to the body as it walks (``track --mot --residuals off --root-follow``).

With MuJoCo's contacts alone moving the root (``--residuals off``), a tracked walk that falls behind its reference
(the example walk's pelvis 10 cm by 1.02 s, 40 cm by 1.74 s, turned 29 deg) is pulled back by the law toward a
root the joints and the planted foot cannot put it at: the root's reference and the stance foot's place disagree,
and the law's compromise between them ends in a fall. This module moves the root's reference in the floor's plane
(its horizontal position and its heading, the yaw about world z) toward the measured root between the run's chunks,
as a planar rigid motion of the whole reference path: the joints keep their reference, the root's height, pitch
and roll theirs, and the velocity and acceleration rows are rotated with the path (a walk in another direction is
the same walk). :func:`follow` is the update; the fall's turn check is then taken against the moved reference (with
the heading followed at gain 1 it sees the pitch and roll only: a walker turned is not a walker fallen), and the run
reports the heading's change from the original reference apart. The run's errors (``summary.json``, the figures, the
ghost) stay against the original reference, the motion asked for.

:func:`capture_offset` is the linear inverted pendulum's capture point offset (Pratt et al. 2006, "Capture point:
a step toward humanoid push recovery", Humanoids; Raibert 1986's foot placement): where a foot must land, from
where the reference would put it, to bring the centre of mass to rest over it as the reference's would.
:class:`FootPlacement` moves each swing foot's landing by it (``--foot-placement``), through the swing leg's hinges
in the law's joint reference (:func:`placement_change`, blended by :func:`smoothstep`).

Measured on OpenSim's example walk (README, "The residuals-off walk"): neither walked measurably longer than the
walk without them (both off by default).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from limbctl.errors import LimbctlError
from limbctl.plants.mujoco_model import quat_mul


@dataclass(frozen=True)
class Anchor:
    """A planar rigid motion of the reference: the path rotated by ``yaw`` [rad] about world z through ``pivot``
    ``(2,)`` [m] (the reference root's place where it was last re-anchored) and then moved by ``shift`` ``(2,)``
    [m, world]. The identity: ``Anchor()``."""

    yaw: float = 0.0
    pivot: tuple = (0.0, 0.0)
    shift: tuple = (0.0, 0.0)

    def rotation(self) -> np.ndarray:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, -s], [s, c]])

    def point(self, xy: np.ndarray) -> np.ndarray:
        """Points ``(..., 2)`` [m] of the reference path moved by the anchor."""
        p = np.asarray(self.pivot, float)
        return (np.asarray(xy, float) - p) @ self.rotation().T + p + np.asarray(self.shift, float)


def yaw_between(q: np.ndarray, q_ref: np.ndarray) -> float:
    """The rotation about world z [rad, in (-pi, pi]] that takes the orientation ``q_ref`` toward ``q`` (unit
    quaternions, w x y z, body to world): the twist about z of ``q q_ref^-1`` (swing-twist decomposition), so a
    pitch or roll of the body changes it at second order only."""
    qi = np.array([q_ref[0], -q_ref[1], -q_ref[2], -q_ref[3]], float)
    r = quat_mul(np.asarray(q, float), qi)
    return float(2.0 * math.atan2(r[3], r[0]) + math.pi) % (2 * math.pi) - math.pi if (r[0] or r[3]) else 0.0


def apply(rows: np.ndarray, anchor: Anchor) -> np.ndarray:
    """Root reference rows ``(n, 19)`` (:data:`limbctl.control.ground.ROOT_REF`: position, quaternion w x y z,
    velocity and acceleration, linear in the world frame, angular in the root's own) moved by ``anchor``: the
    horizontal position as :meth:`Anchor.point`, the orientation turned by the anchor's yaw about world z, the
    linear velocity and acceleration rotated with it; the height and the angular rows (the root's own frame) as
    they are. A copy."""
    out = np.array(rows, float)
    if anchor.yaw == 0.0 and anchor.shift == (0.0, 0.0):
        return out
    R = anchor.rotation()
    out[:, 0:2] = anchor.point(out[:, 0:2])
    h = 0.5 * anchor.yaw
    out[:, 3:7] = quat_mul(np.array([math.cos(h), 0.0, 0.0, math.sin(h)]), out[:, 3:7])
    out[:, 7:9] = out[:, 7:9] @ R.T
    out[:, 13:15] = out[:, 13:15] @ R.T
    return out


def follow(anchor: Anchor, ref_row: np.ndarray, qpos_root: np.ndarray, gain: float, heading: bool = True) -> Anchor:
    """The anchor moved toward the body: ``ref_row`` (19,) the original reference's root row at this instant,
    ``qpos_root`` (7,) the measured root (position, quaternion), ``gain`` in [0, 1] the fraction of the anchored
    reference's horizontal and heading error to the measured root taken out now (1: the anchored reference's root
    where the body's is, in the floor's plane). The new anchor pivots about the original reference's root here."""
    if not (0.0 <= gain <= 1.0):
        raise LimbctlError(f"root follow gain must be in [0, 1], got {gain!r}")
    cur = apply(ref_row[None], anchor)[0]
    dyaw = gain * yaw_between(np.asarray(qpos_root[3:7], float), cur[3:7]) if heading else 0.0
    dxy = gain * (np.asarray(qpos_root[0:2], float) - cur[0:2])
    piv = np.asarray(ref_row[0:2], float)
    # the new motion: the old, then a turn by dyaw about the anchored root's place, then dxy; written about piv
    return Anchor(yaw=anchor.yaw + dyaw, pivot=(float(piv[0]), float(piv[1])),
                  shift=(float(cur[0] + dxy[0] - piv[0]), float(cur[1] + dxy[1] - piv[1])))


def capture_offset(com: np.ndarray, vcom: np.ndarray, com_ref: np.ndarray, vcom_ref: np.ndarray,
                   height: float, g: float = 9.81) -> np.ndarray:
    """The capture point's offset from the reference's [m] (Pratt et al. 2006, eq. 7): on the linear inverted
    pendulum of height ``height`` [m] (``omega0 = sqrt(g / height)``, ``g`` [m/s^2]) the instantaneous capture
    point is ``x + v / omega0``, so a foot placed there brings the centre of mass ``com`` [m] moving at ``vcom``
    [m/s] to rest over it; the reference's is ``com_ref + vcom_ref / omega0``, and the landing point moves by the
    difference, ``(com - com_ref) + (vcom - vcom_ref) / omega0`` (horizontal components, ``(..., 2)``)."""
    if not (height > 0 and math.isfinite(height)):
        raise LimbctlError(f"capture point height must be a finite number > 0 m, got {height!r}")
    w0 = math.sqrt(g / height)
    return (np.asarray(com, float) - com_ref) + (np.asarray(vcom, float) - vcom_ref) / w0


def leg_hinges(m, foot_ids) -> list:
    """The hinges [joint ids] from a foot's first body up to the free root that a swing foot is placed by: each
    not driven by a joint equality (MyoSuite's coupled knee rotations and translations), foot's own hinges and
    the toes' excluded (myo:legs: ``hip_flexion``, ``hip_adduction``, ``hip_rotation``, ``knee_angle``,
    ``ankle_angle``, ``subtalar_angle``)."""
    import mujoco

    driven = {int(m.eq_obj1id[i]) for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT}
    out = []
    b = int(foot_ids[0])
    while b > 0:
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                return out
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE and j not in driven:
                out.append(int(j))
        b = int(m.body_parentid[b])
    return out


def placement_change(m, d, qpos: np.ndarray, foot: int, hinges: list, delta: np.ndarray, yaw: float = 0.0,
                     lever_m: float = 0.1, damping: float = 1e-3, iterations: int = 4) -> np.ndarray:
    """The change of the leg's ``hinges`` [rad] that moves the foot body ``foot``'s origin by ``delta`` ``(2,)`` [m,
    world, horizontal] from the pose ``qpos`` (the reference's at the landing), its height kept and its orientation
    turned by ``yaw`` [rad] about world z:
    damped least squares (Wampler 1986) on 6 rows (the origin's 3; the orientation's error, a rotation vector,
    scaled by ``lever_m`` [m]), Gauss-Newton ``iterations`` times (the rows are nearly linear over centimetres;
    the hinges' ranges are the caller's). ``d``: a scratch ``MjData``."""
    import mujoco

    adr = np.array([int(m.jnt_qposadr[j]) for j in hinges])
    cols = [int(m.jnt_dofadr[j]) for j in hinges]
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    target = d.xpos[foot].copy()
    target[:2] += delta
    q0 = quat_mul(np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]), d.xquat[foot])
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    dq = np.zeros(len(hinges))
    err = np.zeros(3)
    neg = np.zeros(4)
    rel = np.zeros(4)
    for _ in range(iterations):
        d.qpos[:] = qpos
        d.qpos[adr] += dq
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacBody(m, d, jp, jr, foot)
        mujoco.mju_negQuat(neg, d.xquat[foot])
        mujoco.mju_mulQuat(rel, q0, neg)  # world-frame rotation from the foot's now to its orientation before
        mujoco.mju_quat2Vel(err, rel, 1.0)
        r = np.r_[target - d.xpos[foot], lever_m * err]
        J = np.vstack([jp[:, cols], lever_m * jr[:, cols]])
        dq = dq + J.T @ np.linalg.solve(J @ J.T + damping ** 2 * np.eye(6), r)
    return dq


def smoothstep(u: np.ndarray) -> np.ndarray:
    """The quintic smoothstep ``6u^5 - 15u^4 + 10u^3`` on [0, 1] (0 and 1 outside): zero first and second
    derivatives at both ends, so a blend by it adds no step to the reference's velocity or acceleration."""
    u = np.clip(np.asarray(u, float), 0.0, 1.0)
    return u * u * u * (u * (6 * u - 15) + 10)


def smoothstep_rates(u: np.ndarray, span: float) -> tuple:
    """:func:`smoothstep`'s first and second time derivatives for ``u = (t - t0) / span`` [1/s, 1/s^2]."""
    u = np.asarray(u, float)
    inside = (u > 0) & (u < 1)
    uc = np.clip(u, 0.0, 1.0)
    d1 = np.where(inside, 30 * uc ** 2 * (uc - 1) ** 2, 0.0) / span
    d2 = np.where(inside, 60 * uc * (uc - 1) * (2 * uc - 1), 0.0) / span ** 2
    return d1, d2


class FootPlacement:
    """Capture-point foot placement on a tracked walk's joint reference (``track --mot --residuals off
    --foot-placement``): at each swing's start (the first of the run's chunks at or after the reference's
    toe-off, at least ``min_swing_s`` before its heel strike), the swing foot's landing moved by the capture
    point's offset (:func:`capture_offset`, the centre of mass measured against the reference's), through the
    leg's hinges (:func:`placement_change` at the landing pose), blended in over the rest of the swing and out over
    the stance that follows (:func:`smoothstep`), the rates with it. The position part of the offset is the
    body's own: a foot whose joints track their reference lands where the root is; so the joints move the foot by
    the velocity part and the change of the centre of mass's place relative to the root.

    ``table`` ``(n+1, 3, n_c)`` (q*, qd*, qdd* per period) is changed in place from the period of each plan on.
    """

    def __init__(self, m, qpos_ref: np.ndarray, dt: float, stance: np.ndarray, feet: list, controlled: np.ndarray,
                 ranges: np.ndarray, table: np.ndarray, root_body: int, min_swing_s: float = 0.1,
                 max_offset_m: float = 0.15, gain: float = 1.0, heading_gain: float = 0.0,
                 max_turn_rad: float = 0.35):
        import mujoco

        self.m, self.dt, self.table = m, float(dt), table
        self.d = mujoco.MjData(m)
        self.root_body = int(root_body)
        self.qadr = int(m.jnt_qposadr[m.body_jntadr[self.root_body]])
        self.qpos_ref = qpos_ref
        self.min_swing = max(1, int(round(min_swing_s / dt)))
        self.max_offset, self.gain = float(max_offset_m), float(gain)
        self.heading_gain, self.max_turn = float(heading_gain), float(max_turn_rad)
        n1 = qpos_ref.shape[0]
        com = np.empty((n1, 3))
        root = np.empty((n1, 3))
        for k in range(n1):
            self.d.qpos[:] = qpos_ref[k]
            mujoco.mj_kinematics(m, self.d)
            mujoco.mj_comPos(m, self.d)
            com[k] = self.d.subtree_com[self.root_body]
            root[k] = self.d.xpos[self.root_body]
        self.com_ref, self.vcom_ref, self.root_ref = com, np.gradient(com, dt, axis=0), root
        ctl = {int(c): i for i, c in enumerate(controlled)}
        self.legs = []
        for s, ids in enumerate(feet):
            hinges = [j for j in leg_hinges(m, ids) if int(m.jnt_dofadr[j]) in ctl]
            cols = np.array([ctl[int(m.jnt_dofadr[j])] for j in hinges])
            st = np.asarray(stance[:, s], bool)
            e = np.flatnonzero(np.diff(np.r_[1, st.astype(np.int8), 1]))  # swings: runs of not-stance
            swings = []
            for a, b in zip(e[::2], e[1::2]):
                if b >= n1:  # a swing past the reference's end: nothing to land
                    continue
                nxt = np.flatnonzero(~st[b:])
                swings.append((int(a), int(b), int(b + nxt[0]) if nxt.size else n1 - 1))
            self.legs.append({"foot": int(ids[0]), "hinges": hinges, "cols": cols, "swings": swings,
                              "lo": ranges[cols, 0], "hi": ranges[cols, 1]})
        self.planned = set()
        self.log = []

    def measured_com(self, data) -> tuple:
        import mujoco

        self.d.qpos[:] = data.qpos
        self.d.qvel[:] = data.qvel
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)
        mujoco.mj_comVel(self.m, self.d)
        mujoco.mj_subtreeVel(self.m, self.d)
        b = self.root_body
        return (self.d.subtree_com[b].copy(), self.d.subtree_linvel[b].copy(), self.d.xpos[b].copy())

    def step(self, k: int, data, anchor: Anchor, g: float | None = None) -> None:
        """Plan the swings starting by period ``k`` (the chunk's first) from the measured state ``data`` and the
        reference moved by ``anchor`` (:func:`apply`); ``g`` [m/s^2] the pendulum's gravity (None: the model's
        ``|opt.gravity|``)."""
        if g is None:
            g = float(np.linalg.norm(self.m.opt.gravity))
        meas = None
        for s, leg in enumerate(self.legs):
            for i, (a, e, a2) in enumerate(leg["swings"]):
                if (s, i) in self.planned or not (a <= k <= e - self.min_swing):
                    continue
                self.planned.add((s, i))
                if meas is None:
                    meas = self.measured_com(data)
                com, vcom, root = meas
                R = anchor.rotation()
                com_r = anchor.point(self.com_ref[k, :2])
                root_r = anchor.point(self.root_ref[k, :2])
                v_r = self.vcom_ref[k, :2] @ R.T
                # capture point offset, less the root's own error (the foot follows the root)
                dw = capture_offset(com[:2], vcom[:2], com_r, v_r, float(self.com_ref[k, 2]), g) - (root[:2] - root_r)
                dw *= self.gain
                nrm = float(np.linalg.norm(dw))
                if nrm > self.max_offset:
                    dw *= self.max_offset / nrm
                delta = dw @ R  # into the reference's own frame
                turn = 0.0
                if self.heading_gain > 0:  # the swing foot turned toward the reference's heading
                    ref_q = apply(np.r_[np.zeros(3), self.qpos_ref[k, self.qadr + 3:self.qadr + 7], np.zeros(12)][None],
                                  anchor)[0, 3:7]
                    turn = -self.heading_gain * yaw_between(data.qpos[self.qadr + 3:self.qadr + 7], ref_q)
                    turn = float(np.clip(turn, -self.max_turn, self.max_turn))
                dq = placement_change(self.m, self.d, self.qpos_ref[e], leg["foot"], leg["hinges"], delta, turn)
                self._blend(leg, dq, k, e, a2)
                self.log.append((k, s, dw.tolist(), dq.tolist(), turn))

    def _blend(self, leg, dq, k, e, a2):
        idx = np.arange(k, a2 + 1)
        t = idx.astype(float)
        up = (t - k) / max(e - k, 1)
        down = (t - e) / max(a2 - e, 1)
        s = np.where(idx <= e, smoothstep(up), 1.0 - smoothstep(down))
        d1u, d2u = smoothstep_rates(up, max(e - k, 1) * self.dt)
        d1d, d2d = smoothstep_rates(down, max(a2 - e, 1) * self.dt)
        s1 = np.where(idx <= e, d1u, -d1d)
        s2 = np.where(idx <= e, d2u, -d2d)
        cols = leg["cols"]
        tb = self.table
        tb[idx[:, None], 0, cols] = np.clip(tb[idx[:, None], 0, cols] + s[:, None] * dq, leg["lo"], leg["hi"])
        tb[idx[:, None], 1, cols] += s1[:, None] * dq
        tb[idx[:, None], 2, cols] += s2[:, None] * dq
