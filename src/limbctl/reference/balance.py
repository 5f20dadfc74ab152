"""A balance reference for a motion on the ground: the centre of mass over the stance foot while a foot is lifted.

A motion's key poses are joint angles only; on a free root (``--root physics``) a pose that lifts a foot
(the throw's wind-up) falls unless the centre of mass (CoM) is over the stance foot by then. The motion is
known before the run, so the CoM is planned from its joint trajectory (:func:`plan_balance`):

1. The motion's reference is sampled by time (:class:`~limbctl.reference.motion.TabulatedReference`); for each
   period the body's kinematics at its start root pose (``mj_kinematics``, ``subtree_com`` of the root) give
   the CoM and each foot's sole (the foot box's four bottom corners, as MuJoCo's box-plane contacts). A foot
   is lifted where its lowest corner is :attr:`BalanceParams.lift_height` above where it starts.
2. The CoM's lateral reference: the motion's own CoM in double support; over the stance foot while the
   other is lifted, :attr:`BalanceParams.margin` inside the stance sole's inner edge (the quasi-static
   criterion: the ground projection of the CoM inside the support polygon, where the zero-moment point is
   at slow motion; Vukobratovic & Borovac 2004, "Zero-moment point: thirty five years of its life"). The
   transfer to and from it is a minimum-jerk blend (Flash & Hogan 1985) over
   :attr:`BalanceParams.transfer` before the lift and after the touch-down; when a lift comes sooner than
   that after the start, the motion starts that much later (a hold of its start pose, :func:`delayed`).
3. The CoM is moved by the upper body (the "hip strategy" in the frontal plane, Horak & Nashner 1986):
   an offset on :attr:`BalanceParams.joint` (``spine_lateral``) solved per period by Newton's method on the
   kinematics, within the joint's range. Not by the pelvis: the avatar's ankle is one hinge (no
   inversion), so with both feet flat each leg below the hip stays in its foot's sagittal plane and the
   pelvis cannot translate or roll sideways; with the stance leg's joints tracked, the root's pose is that
   leg's kinematics (its reference, the start pose, stays right).

The plan's offsets (angle, velocity, acceleration of the lean joint) are added to the motion's reference
rows; the joints are then tracked as ever. Nothing here runs per period in the loop.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from limbctl.errors import LimbctlError, check_enum, check_positive
from limbctl.reference.fsm import END, Phase
from limbctl.reference.targets import REF_MINJERK, evaluate_reference


class BalanceMode(enum.Enum):
    """Whether a motion on the ground gets a balance reference (:attr:`BalanceParams.mode`)."""

    OFF = "off"
    """The motion's joint reference as written; the root holds its start pose."""
    COM_OVER_SUPPORT = "com"
    """The CoM planned over the stance foot while a foot is lifted (:func:`plan_balance`)."""


@dataclass(frozen=True)
class BalanceParams:
    """The balance reference's parameters (:mod:`limbctl.reference.balance`).

    Attributes
    ----------
    mode : BalanceMode
        ``COM_OVER_SUPPORT`` (default) or ``OFF``.
    joint : str
        The joint that moves the CoM sideways [-]: ``spine_lateral`` (the upper body, about half the
        body's mass, 0.3 m above the spine: 20 deg move the CoM ~4 cm).
    margin : float
        Distance of the CoM's lateral reference inside the stance sole's inner edge [m] (2.5 cm: 2 cm
        short of the 9 cm-wide sole's centre; the centre itself needs the lean joint at its 35 deg limit
        in the throw's wind-up).
    transfer : float
        Minimum-jerk time of the CoM's move onto the stance foot before a lift and back after the
        touch-down [s] (1.5 s, measured on the throw: a lean is a rotation of half the body, whose zero-moment
        point (ZMP, by ``mj_inverse``) runs ~2.5x as far past the CoM as a point mass's ``z/g`` times its
        acceleration; at 0.8 s it reaches the stance sole's outer edge before the lift (the foot rolls, the
        pelvis drifts 3 cm, a fall at 2.1 s), at 1.0 s 1 cm inside it, at 1.5 s 4 cm inside).
    lift_height : float
        Rise of a foot's lowest sole corner above its start that counts as lifted [m] (1 mm: the soft
        contacts' penetration at rest is 0.8 mm, so the foot has let go of the floor; 5 mm detects the
        throw's lift 0.2 s after the foot unloads, and the transfer's end then overlaps it).
    """

    mode: BalanceMode = BalanceMode.COM_OVER_SUPPORT
    joint: str = "spine_lateral"
    margin: float = 0.025
    transfer: float = 1.5
    lift_height: float = 0.001

    def __post_init__(self) -> None:
        check_enum("mode", self.mode, BalanceMode)
        check_positive("transfer", self.transfer, "s")
        check_positive("lift_height", self.lift_height, "m")
        if not (0.0 <= self.margin <= 0.05):
            raise LimbctlError(f"margin must be within [0, 0.05] m, got {self.margin!r}")


FEET = ("foot_r", "foot_l")
"""The avatar's foot geoms (boxes), right then left."""


@dataclass(frozen=True)
class BalancePlan:
    """A planned balance reference over ``N + 1`` periods of ``dt``.

    Attributes
    ----------
    offset : ndarray ``(N + 1, 3, n)``
        Added to the motion's reference rows (angle [rad], velocity [rad/s], acceleration [rad/s^2]); nonzero
        in the lean joint's column only.
    delay : float
        The motion's start delayed by this much [s] (a hold of its start pose), to make the transfer before an
        early lift.
    com : ndarray ``(N + 1, 3)``
        The planned CoM [m, world] (at the root's start pose).
    com_motion : ndarray ``(N + 1, 3)``
        The CoM of the motion's own reference (delayed) [m].
    com_target_y : ndarray ``(N + 1,)``
        The lateral reference the lean was solved for [m].
    lifted : ndarray ``(N + 1, 2)`` bool
        Per period, whether the right, the left foot is lifted (the motion's own reference).
    support_y : ndarray ``(N + 1, 2)``
        The lateral extent (min, max) [m] of the support polygon (both soles, or the stance sole's) per period.
    support_x : ndarray ``(N + 1, 2)``
        Likewise fore-aft [m].
    shortfall : float
        Largest lateral distance [m] by which the lean, at its range's end, left the CoM short of its reference.
    """

    offset: np.ndarray
    delay: float
    com: np.ndarray
    com_motion: np.ndarray
    com_target_y: np.ndarray
    lifted: np.ndarray
    support_y: np.ndarray
    support_x: np.ndarray
    shortfall: float

    def margin_m(self) -> np.ndarray:
        """Per period, the planned CoM's least distance inside the support polygon's (axis-aligned) bounds [m]."""
        c = self.com
        return np.minimum.reduce([c[:, 1] - self.support_y[:, 0], self.support_y[:, 1] - c[:, 1],
                                  c[:, 0] - self.support_x[:, 0], self.support_x[:, 1] - c[:, 0]])


def delayed(motion, delay: float):
    """``motion`` with a first phase that holds its start pose for ``delay`` [s] (whole periods of its ``dt``)."""
    if delay <= 0.0:
        return motion
    hold = Phase("balance_transfer", motion.start.copy(), delay, 0.0, next=1)
    shifted = tuple(replace(p, next=p.next + 1 if p.next != END else END) for p in motion.phases)
    return replace(motion, phases=(hold,) + shifted, stiffness=(motion.stiffness[0],) + tuple(motion.stiffness)
                   if motion.stiffness else motion.stiffness)


def _sole_corners(m: mujoco.MjModel, d: mujoco.MjData, gid: int) -> np.ndarray:
    """The four bottom corners ``(4, 3)`` [m, world] of box geom ``gid``."""
    s = m.geom_size[gid]
    local = np.array([[sx * s[0], sy * s[1], -s[2]] for sx in (-1, 1) for sy in (-1, 1)])
    return d.geom_xpos[gid] + local @ d.geom_xmat[gid].reshape(3, 3).T


def _minjerk(t: np.ndarray, T: float) -> np.ndarray:
    """The minimum-jerk profile 0 -> 1 over ``[0, T]`` at times ``t`` [s] (0 before, 1 after)."""
    y = evaluate_reference(REF_MINJERK, np.zeros(1), np.ones(1), T, 0.0, np.asarray(t, float))
    return np.clip(np.asarray(y[0], float).reshape(-1), 0.0, 1.0)


def _intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[(a, b), ...]``: the runs of True in ``mask``, ``a`` the first index, ``b`` one past the last."""
    x = np.concatenate([[False], mask, [False]]).astype(np.int8)
    dx = np.diff(x)
    return list(zip(np.flatnonzero(dx == 1), np.flatnonzero(dx == -1)))


class _Kinematics:
    """The body's CoM and soles at a joint vector, the root at its start pose."""

    def __init__(self, m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray):
        self.m, self.d = m, mujoco.MjData(m)
        self.d.qpos[:] = qpos0
        self.qadr = np.asarray(qadr, dtype=np.int64)
        self.root = int(m.jnt_bodyid[np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0]])
        self.feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f) for f in FEET]
        if min(self.feet) < 0:
            raise LimbctlError(f"balance: the model needs the foot geoms {', '.join(FEET)}")

    def at(self, q: np.ndarray) -> np.ndarray:
        self.d.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)
        return self.d.subtree_com[self.root].copy()

    def soles(self) -> list[np.ndarray]:
        return [_sole_corners(self.m, self.d, g) for g in self.feet]


def plan_balance(m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray, joint_names, joint_range: np.ndarray,
                 motion, dt: float, duration: float, params: BalanceParams = BalanceParams()
                 ) -> tuple[BalancePlan, object, float]:
    """The balance reference of ``motion`` (:mod:`limbctl.reference.balance`) on a free-root body ``m`` standing
    at ``qpos0`` (its joints at ``qadr``, named ``joint_names``, ranges ``joint_range`` ``(n, 2)`` [rad]),
    ``duration`` [s] of periods ``dt``. Returns ``(plan, motion', duration')``: the motion delayed by
    ``plan.delay`` and the duration lengthened by it (and by the transfer back after a late touch-down)."""
    from limbctl.reference.motion import TabulatedReference

    if params.joint not in joint_names:
        raise LimbctlError(f"balance: joint must be one of the body's joints, got {params.joint!r}")
    jl = list(joint_names).index(params.joint)
    n = len(joint_names)
    kin = _Kinematics(m, qpos0, qadr)
    kin.at(np.asarray(qpos0)[qadr])
    z0 = np.array([s[:, 2].min() for s in kin.soles()])

    def lifts(table: np.ndarray) -> np.ndarray:
        out = np.zeros((table.shape[0], 2), bool)
        for k in range(table.shape[0]):
            kin.at(table[k, 0])
            out[k] = [s[:, 2].min() - z0[i] > params.lift_height for i, s in enumerate(kin.soles())]
        return out

    N = int(round(duration / dt))
    lifted = lifts(TabulatedReference(motion, dt, N).table)
    delay = 0.0
    if lifted.any():
        first = int(np.flatnonzero(lifted.any(axis=1))[0])
        delay = max(0.0, round((params.transfer - first * dt) / dt) * dt)
    motion2 = delayed(motion, delay)
    N2 = N + int(round(delay / dt))
    table = TabulatedReference(motion2, dt, N2).table
    lifted = lifts(table)
    if lifted.all(axis=1).any():
        raise LimbctlError("balance: the motion lifts both feet at once (a jump); no support to plan over")
    ends = [b for _, b in _intervals(lifted.any(axis=1))]
    if ends and ends[-1] <= N2 and (ends[-1] - 1) * dt + params.transfer > N2 * dt:  # the transfer back in the run
        N2 = int(np.ceil(((ends[-1] - 1) * dt + params.transfer) / dt))
        table = TabulatedReference(motion2, dt, N2).table
        lifted = lifts(table)
    t = np.arange(N2 + 1) * dt
    com_m = np.empty((N2 + 1, 3))
    sy, sx = np.empty((N2 + 1, 2)), np.empty((N2 + 1, 2))
    stance_y = np.zeros(N2 + 1)  # the lateral reference while a foot is lifted
    for k in range(N2 + 1):
        com_m[k] = kin.at(table[k, 0])
        soles = kin.soles()
        lf = lifted[k]
        pts = np.vstack([s for i, s in enumerate(soles) if not lf[i]])
        sy[k] = pts[:, 1].min(), pts[:, 1].max()
        sx[k] = pts[:, 0].min(), pts[:, 0].max()
        if lf.any():
            st = soles[int(np.flatnonzero(~lf)[0])]
            other = soles[int(np.flatnonzero(lf)[0])]
            lo, hi = st[:, 1].min(), st[:, 1].max()
            # the inner edge: the side of the stance sole toward the lifted foot
            stance_y[k] = hi - params.margin if other[:, 1].mean() > st[:, 1].mean() else lo + params.margin
    # the blend weight: 1 while a foot is lifted, minimum-jerk ramps over `transfer` before and after
    w = np.zeros(N2 + 1)
    target_side = np.zeros(N2 + 1)
    for a, b in _intervals(lifted.any(axis=1)):
        w[a:b] = 1.0
        target_side[a:b] = stance_y[a:b]
        pre = np.arange(max(0, a - int(round(params.transfer / dt))), a)
        w[pre] = np.maximum(w[pre], _minjerk(t[pre] - (t[a] - params.transfer), params.transfer))
        target_side[pre] = stance_y[a]
        post = np.arange(b, min(N2 + 1, b + int(round(params.transfer / dt))))
        w[post] = np.maximum(w[post], 1.0 - _minjerk(t[post] - t[b - 1], params.transfer))
        target_side[post] = stance_y[b - 1]
    ty = (1.0 - w) * com_m[:, 1] + w * target_side
    lo_q, hi_q = joint_range[jl] + np.radians([1.0, -1.0])  # a degree inside the range
    delta = np.zeros(N2 + 1)
    com = com_m.copy()
    shortfall = 0.0
    h = 1e-4
    for k in np.flatnonzero(w > 0.0):  # Newton on the lean's CoM, from the last period's solution
        q = table[k, 0].copy()
        x = delta[k - 1] if k > 0 else 0.0
        for _ in range(8):
            q[jl] = min(max(table[k, 0, jl] + x, lo_q), hi_q)
            x = q[jl] - table[k, 0, jl]
            c = kin.at(q)
            err = c[1] - ty[k]
            if abs(err) < 1e-6:
                break
            q2 = q.copy()
            q2[jl] += h
            slope = (kin.at(q2)[1] - c[1]) / h
            if abs(slope) < 1e-9:
                break
            x_new = x - err / slope
            if min(max(table[k, 0, jl] + x_new, lo_q), hi_q) - table[k, 0, jl] == x:
                break  # at the range's end
            x = x_new
        q[jl] = min(max(table[k, 0, jl] + x, lo_q), hi_q)
        delta[k] = q[jl] - table[k, 0, jl]
        com[k] = kin.at(q)
        shortfall = max(shortfall, abs(com[k, 1] - ty[k]))
    offset = np.zeros((N2 + 1, 3, n))
    offset[:, 0, jl] = delta
    offset[:, 1, jl] = np.gradient(delta, dt)
    offset[:, 2, jl] = np.gradient(offset[:, 1, jl], dt)
    plan = BalancePlan(offset, delay, com, com_m, ty, lifted, sy, sx, shortfall)
    return plan, motion2, N2 * dt
