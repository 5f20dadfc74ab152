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

4. Optionally (:attr:`BalanceParams.zmp_iterations`), the zero-moment point of the planned reference
   (:func:`zmp_of`, by ``mj_inverse``) is brought inside the support polygon: the CoM shift whose cart-table
   ZMP shift is the one needed (Kajita et al. 2003, "Biped walking pattern generation by using preview
   control of zero-moment point", solved over the whole known motion, :func:`_preview`), by the lean and by
   :attr:`BalanceParams.joint_x` (``spine_flex``) fore and aft, repeated on the corrected reference's ZMP.
5. Optionally (:attr:`BalanceParams.slowdown`), the dynamics filter (Yamane & Nakamura 2003): each phase's move
   played as much slower as its reference's ground wrench needs to be carried by the support
   (:func:`support_scale`), the plan made again on the scaled motion.

Optionally (:attr:`BalanceParams.reach`) the lean's target over a lift is one value it reaches throughout. Or
(:attr:`BalanceMode.TOE_TOUCH`, :func:`plan_toe_touch`) no lean: the lifted foot kept on the floor by its toe.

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
    TOE_TOUCH = "toe"
    """A foot the motion lifts kept on the ground as a toe touch (:func:`plan_toe_touch`): its knee as written,
    its hip and ankle flexion solved so its toe edge stays where it starts (the heel rises); both feet carry."""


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
        Distance of the CoM's lateral reference inside the stance sole's inner edge [m] (3.5 cm: 1 cm
        short of the 9 cm-wide sole's centre, whose 4.5 cm needs the lean beyond its range in the throw's
        wind-up. Measured on the throw, transfer 1.5 s: 2.5 cm falls at 2.89 s, 3.5 and 4 cm at 3.37 s).
    transfer : float
        Minimum-jerk time of the CoM's move onto the stance foot before a lift and back after the
        touch-down [s] (1.5 s, measured on the throw: a lean is a rotation of half the body, whose zero-moment
        point (ZMP, by ``mj_inverse``) runs ~2.5x as far past the CoM as a point mass's ``z/g`` times its
        acceleration; at 0.8 s it reaches the stance sole's outer edge before the lift (the foot rolls, the
        pelvis drifts 3 cm, a fall at 2.1 s), at 1.0 s 1 cm inside it, at 1.5 s 4 cm inside).
    joint_x : str
        The joint that moves the CoM fore and aft for the ZMP's correction [-]: ``spine_flex``.
    zmp_margin : float
        Distance inside the support polygon's bounds the planned ZMP is kept at [m] (1.5 cm).
    zmp_iterations : int
        Passes of the ZMP correction (:func:`plan_balance` step 4) [-]. 0 (default): the quasi-static plan
        alone. The correction brings the planned ZMP inside the stance sole (the throw's quasi-static plan
        leaves it by up to 36 cm in the release, 0 after 10 passes), but the run falls sooner (at 2.69 s
        against 2.89 s, margin 2.5 cm): the law's contacts then differ more from MuJoCo's (gap 450 N mean)
        and nothing feeds the measured CoM back (see README).
    smoothing : float
        Standard deviation of a zero-phase Gaussian filter on each offset [s] (30 ms; 0: none): it rounds the
        corner where the lean reaches its range's end (the release), whose velocity step would otherwise put
        a one-period acceleration spike in the reference (the planned ZMP then jumps 1.5 m for a period).
    lift_height : float
        Rise of a foot's lowest sole corner above its start that counts as lifted [m] (1 mm: the soft
        contacts' penetration at rest is 0.8 mm, so the foot has let go of the floor; 5 mm detects the
        throw's lift 0.2 s after the foot unloads, and the transfer's end then overlaps it).
    slowdown : float
        The largest time scale of a phase's move the dynamics filter may apply [-] (:func:`plan_balance` step 5;
        1: off, the motion's timing as written). The run's length grows by the scaled moves unless it is given
        (``AvatarTaskConfig.duration``: then that, and the delay). Measured on the throw (README): every period carried
        with ``reach``, but no law stands it (the open-loop plan stands longer on one foot).
    torsion : float
        The fraction of the stance sole's Coulomb torsion bound ``mu F_z rho`` the filtered reference's vertical
        moment may use [-] (:func:`support_scale`).
    reach : bool
        Whether the CoM's lateral reference over a lift (and its transfers) is one value the lean reaches in every
        period of it (the stance-side target or, nearer the middle, the CoM the lean gives at its range's end less
        ``reach_margin``) [-]. False: the stance-side target per period, the lean clipped at its range's end.
    reach_margin : float
        How far short of the lean's reach (at its range's end less a degree) the ``reach`` target stays [m].
    """

    mode: BalanceMode = BalanceMode.COM_OVER_SUPPORT
    joint: str = "spine_lateral"
    joint_x: str = "spine_flex"
    zmp_margin: float = 0.015
    zmp_iterations: int = 0
    smoothing: float = 0.03
    margin: float = 0.035
    transfer: float = 1.5
    lift_height: float = 0.001
    slowdown: float = 1.0
    torsion: float = 0.5
    reach: bool = False
    reach_margin: float = 0.003

    def __post_init__(self) -> None:
        check_enum("mode", self.mode, BalanceMode)
        check_positive("transfer", self.transfer, "s")
        check_positive("lift_height", self.lift_height, "m")
        if not (isinstance(self.zmp_iterations, int) and 0 <= self.zmp_iterations <= 20):
            raise LimbctlError(f"zmp_iterations must be an integer within [0, 20], got {self.zmp_iterations!r}")
        if not (0.0 <= self.zmp_margin <= 0.04):
            raise LimbctlError(f"zmp_margin must be within [0, 0.04] m, got {self.zmp_margin!r}")
        if not (0.0 <= self.smoothing <= 0.5):
            raise LimbctlError(f"smoothing must be within [0, 0.5] s, got {self.smoothing!r}")
        if not (0.0 <= self.margin <= 0.05):
            raise LimbctlError(f"margin must be within [0, 0.05] m, got {self.margin!r}")
        if not (1.0 <= self.slowdown <= 10.0):
            raise LimbctlError(f"slowdown must be within [1, 10], got {self.slowdown!r}")
        if not (0.0 < self.torsion <= 1.0):
            raise LimbctlError(f"torsion must be within (0, 1], got {self.torsion!r}")
        if not (0.0 <= self.reach_margin <= 0.02):
            raise LimbctlError(f"reach_margin must be within [0, 0.02] m, got {self.reach_margin!r}")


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
    zmp : ndarray ``(N + 1, 2)``
        The planned reference's ZMP [m, world x y] (:func:`zmp_of`).
    zmp_quasi_static : ndarray ``(N + 1, 2)``
        The ZMP of the quasi-static plan, before the correction.
    support_rho : ndarray ``(N + 1,)``
        The support's contact points' (sole corners') mean distance from their centroid [m].
    time_scale : tuple of (str, float)
        The dynamics filter's time scale of each of the motion's phases, ``(name, scale)`` pairs [-] (1: as written).
    scale_needed : ndarray ``(N + 1,)``
        Per period, the time scale the planned reference would still need for the support to carry it
        (:func:`support_scale`; 1: carried) [-].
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
    zmp: np.ndarray
    zmp_quasi_static: np.ndarray
    support_rho: np.ndarray
    time_scale: tuple = ()
    scale_needed: np.ndarray | None = None

    def zmp_outside_m(self, zmp: np.ndarray | None = None) -> np.ndarray:
        """Per period, how far the ZMP (default the plan's) lies outside the support polygon's bounds [m] (0 inside)."""
        z = self.zmp if zmp is None else zmp
        out = np.maximum.reduce([self.support_y[:, 0] - z[:, 1], z[:, 1] - self.support_y[:, 1],
                                 self.support_x[:, 0] - z[:, 0], z[:, 0] - self.support_x[:, 1]])
        return np.maximum(out, 0.0)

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
    t = np.asarray(t, float)
    if t.size == 0:
        return np.zeros(0)
    y = evaluate_reference(REF_MINJERK, np.zeros(1), np.ones(1), T, 0.0, t)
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


def root_wrench(m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray, dadr: np.ndarray, table: np.ndarray,
                gravity_only: bool = False) -> np.ndarray:
    """The ground's wrench ``(N + 1, 6)`` that moves the body along the reference rows ``table`` ``(N + 1, 3, n)``
    with the root held at its pose in ``qpos0``: force [N] and moment about the root's origin [N m], both in the
    world (``mj_inverse`` without contacts, the free joint's six rows; its moment rotated to the world).
    ``gravity_only``: the joints' velocities and accelerations zeroed (the static wrench at each posture)."""
    import copy

    m2 = copy.copy(m)
    m2.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    d = mujoco.MjData(m2)
    root = int(np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0])
    ra, rd = int(m.jnt_qposadr[root]), int(m.jnt_dofadr[root])
    d.qpos[:] = qpos0
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, qpos0[ra + 3:ra + 7])
    R = R.reshape(3, 3)
    out = np.empty((table.shape[0], 6))
    for k in range(table.shape[0]):
        d.qpos[qadr] = table[k, 0]
        d.qvel[:] = 0.0
        d.qacc[:] = 0.0
        if not gravity_only:
            d.qvel[dadr] = table[k, 1]
            d.qacc[dadr] = table[k, 2]
        mujoco.mj_inverse(m2, d)
        out[k, :3] = d.qfrc_inverse[rd:rd + 3]
        out[k, 3:] = R @ d.qfrc_inverse[rd + 3:rd + 6]  # the free joint's moment in its own frame, to the world's
    return out


def _zmp_of_wrench(W: np.ndarray, r: np.ndarray, h: float) -> np.ndarray:
    """The ZMP ``(..., 2)`` [m] of ground wrenches ``W`` ``(..., 6)`` about ``r`` (world), the floor ``h`` below it."""
    F, M = W[..., :3], W[..., 3:]
    return np.stack([r[0] + (-h * F[..., 0] - M[..., 1]) / F[..., 2], r[1] + (M[..., 0] - h * F[..., 1]) / F[..., 2]], -1)


def zmp_of(m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray, dadr: np.ndarray, table: np.ndarray,
           floor_z: float = 0.0) -> np.ndarray:
    """The zero-moment point ``(N + 1, 2)`` [m, world x y] of the reference rows ``table`` ``(N + 1, 3, n)`` with the
    root held at its pose in ``qpos0``: the ground's wrench that moves the body so (:func:`root_wrench`) put at the
    point of the floor ``z = floor_z`` where its horizontal moment vanishes (Vukobratovic & Borovac 2004)."""
    root = int(np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0])
    r = np.asarray(qpos0)[int(m.jnt_qposadr[root]):int(m.jnt_qposadr[root]) + 3]
    return _zmp_of_wrench(root_wrench(m, qpos0, qadr, dadr, table), r, r[2] - floor_z)


def support_scale(W_static: np.ndarray, W: np.ndarray, r: np.ndarray, h: float, support_x: np.ndarray,
                  support_y: np.ndarray, rho: np.ndarray, mu: float, torsion: float, margin: float,
                  scale_max: float, grid: int = 64) -> np.ndarray:
    """Per period, the least time scale ``s`` in ``[1, scale_max]`` that makes the reference's ground wrench one the
    support can carry (the dynamics filter's bound, Yamane & Nakamura 2003): played ``s`` times slower, a motion's
    joint velocities scale by ``1/s`` and accelerations by ``1/s^2``, so its inverse-dynamics wrench is exactly
    ``W_s + (W - W_s) / s^2`` (``W_s`` the static, gravity-only wrench at the same postures, :func:`root_wrench`).
    Carried: its ZMP (:func:`zmp_of`) inside the support polygon's bounds ``support_x``/``support_y`` ``(N + 1, 2)``
    [m] shrunk by ``margin`` [m]; its horizontal force within the friction cone ``mu F_z``; its vertical moment about
    the ZMP within ``torsion * mu * F_z * rho`` (Coulomb friction over the sole: ``rho`` ``(N + 1,)`` [m] the contact
    points' mean distance from their centroid; ``torsion`` the fraction of that bound used); ``F_z > 0`` (no flight).
    ``scale_max`` where even that is not carried (or the static wrench itself is not)."""
    lam = 1.0 / np.linspace(1.0, scale_max, grid) ** 2  # 1/s^2, s ascending
    Wd = W - W_static
    Wl = W_static[:, None, :] + lam[None, :, None] * Wd[:, None, :]  # (N + 1, grid, 6)
    F = Wl[..., :3]
    z = _zmp_of_wrench(Wl, r, h)
    with np.errstate(divide="ignore", invalid="ignore"):
        px, py = z[..., 0] - r[0], z[..., 1] - r[1]
        yaw = Wl[..., 5] - (px * F[..., 1] - py * F[..., 0])  # the vertical moment about the ZMP on the floor
        ok = ((F[..., 2] > 0.0)
              & (z[..., 0] >= support_x[:, :1] + margin) & (z[..., 0] <= support_x[:, 1:] - margin)
              & (z[..., 1] >= support_y[:, :1] + margin) & (z[..., 1] <= support_y[:, 1:] - margin)
              & (np.hypot(F[..., 0], F[..., 1]) <= mu * F[..., 2])
              & (np.abs(yaw) <= torsion * mu * F[..., 2] * rho[:, None]))
    s = np.linspace(1.0, scale_max, grid)
    first = np.argmax(ok, axis=1)
    return np.where(ok.any(axis=1), s[first], scale_max)


def time_scaled(motion, scales):
    """``motion`` with each phase's ``move`` time multiplied by ``scales[i]`` (whole periods of its ``dt`` when set); the
    poses and holds as written. A phase is a minimum-jerk move from rest to rest, so a phase played ``s`` times slower
    has the same path, its velocities ``1/s`` and its accelerations ``1/s^2`` as written."""
    ph = []
    for p, s in zip(motion.phases, scales):
        mv = p.move * float(s)
        if motion.dt is not None:
            mv = round(mv / motion.dt) * motion.dt
        ph.append(replace(p, move=mv))
    return replace(motion, phases=tuple(ph))


def _preview(u: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """The CoM shift ``c`` whose cart-table ZMP shift ``c - tau^2 c''`` is ``u`` (Kajita et al. 2003): ``u``
    convolved with ``exp(-|t|/tau) / (2 tau)`` (the bounded solution; non-causal: the motion is known ahead)."""
    half = int(np.ceil(6.0 * tau / dt))
    s = np.arange(-half, half + 1) * dt
    ker = np.exp(-np.abs(s) / tau) / (2.0 * tau) * dt
    return np.convolve(u, ker, mode="same") if u.size >= ker.size else np.convolve(np.pad(u, half), ker, "valid")


def plan_balance(m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray, dadr: np.ndarray, joint_names, joint_range: np.ndarray,
                 motion, dt: float, duration: float, params: BalanceParams = BalanceParams()
                 ) -> tuple[BalancePlan, object, float]:
    """The balance reference of ``motion`` (:func:`_plan_once`, steps 1-4), then, with ``params.slowdown > 1``, the
    dynamics filter (step 5, after Yamane & Nakamura 2003, "Dynamics filter", IEEE TRA 19(3)): each phase of a motion
    that lifts a foot is played as much slower as its planned reference's ground wrench needs to be carried by the
    support (:func:`support_scale`: the ZMP in the sole with ``zmp_margin``, the friction cone, the torsion bound),
    at most ``slowdown``; the plan is made again on the scaled motion (three passes at most). Returns
    ``(plan, motion', duration')`` as :func:`_plan_once` (``duration'`` lengthened by the scaled moves)."""
    args = (m, qpos0, qadr, dadr, joint_names, joint_range)
    once = plan_toe_touch if params.mode is BalanceMode.TOE_TOUCH else _plan_once
    plan, motion2, dur2 = once(*args, motion, dt, duration, params)
    if params.slowdown <= 1.0 or not plan.lifted.any():
        return plan, motion2, dur2
    from limbctl.reference.fsm import Advance

    if motion.loop or any(p.advance is not Advance.TIME for p in motion.phases):
        raise LimbctlError("balance: slowdown needs a motion timed throughout (no loop, every pose advancing by time)")
    root = int(np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0])
    r = np.asarray(qpos0)[int(m.jnt_qposadr[root]):int(m.jnt_qposadr[root]) + 3]
    foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, FEET[0])
    mu = float(m.geom_friction[foot, 0])
    scales = np.ones(len(motion.phases))
    for it in range(4):
        table = _table(motion2, dt, plan.offset.shape[0] - 1) + plan.offset
        need = support_scale(root_wrench(m, qpos0, qadr, dadr, table, gravity_only=True),
                             root_wrench(m, qpos0, qadr, dadr, table), r, float(r[2]), plan.support_x, plan.support_y,
                             plan.support_rho, mu, params.torsion, params.zmp_margin, params.slowdown)
        plan = replace(plan, time_scale=tuple((p.name, float(x)) for p, x in zip(motion.phases, scales)), scale_needed=need)
        # each period's need to its phase (the plan's hold first when the motion is delayed)
        ends = np.cumsum([p.move + p.hold for p in motion2.phases])
        idx = np.minimum(np.searchsorted(ends, np.arange(need.size) * dt, side="right"), len(ends) - 1)
        idx -= len(motion2.phases) - len(motion.phases)
        grow = np.ones(len(motion.phases))
        for i in range(len(motion.phases)):
            if (idx == i).any():
                grow[i] = need[idx == i].max()
        new = np.minimum(scales * grow, params.slowdown)
        if it == 3 or np.all(new <= scales * (1.0 + 1e-3)):
            break
        scales = new
        scaled = time_scaled(motion, scales)
        plan, motion2, dur2 = once(*args, scaled, dt,
                                         duration + scaled.one_pass_duration() - motion.one_pass_duration(), params)
    return plan, motion2, dur2


TOE_JOINTS = ("hip_flex_{}", "knee_flex_{}", "ankle_flex_{}")
"""The sagittal joints of a leg (the avatar's names, ``r``/``l``), hip to ankle: one plane, the toe's (x, z)."""
TOE_MISS_MAX = 1e-3
"""The toe touch's largest miss [m] of the toe edge's start position after its 20 Newton steps (a millimetre: the
sole's contact margin is coarser), past which the plan is refused (hip and ankle at their ranges' ends)."""


def _toe(kin: _Kinematics, i: int) -> np.ndarray:
    """The midpoint of foot ``i``'s two front bottom corners (its toe edge) [m, world]."""
    c = _sole_corners(kin.m, kin.d, kin.feet[i])
    gid = kin.feet[i]
    fwd = kin.d.geom_xmat[gid].reshape(3, 3)[:, 0]
    front = np.argsort(c @ fwd)[-2:]
    return c[front].mean(axis=0)


def plan_toe_touch(m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray, dadr: np.ndarray, joint_names,
                   joint_range: np.ndarray, motion, dt: float, duration: float, params: BalanceParams
                   ) -> tuple[BalancePlan, object, float]:
    """The toe-touch variant of a motion on the ground (:attr:`BalanceMode.TOE_TOUCH`): every foot the motion lifts
    (its lowest corner :attr:`BalanceParams.lift_height` above its start) is kept on the floor by its toe: per period
    its knee as written and its hip and ankle flexion solved (Newton on the kinematics at the root's start pose, from
    the last period's solution) so that its toe edge's fore-aft and vertical position stay at the start's; the heel
    rises as the knee bends (a toe touch, the foot's front corners on the floor). The sagittal leg is planar (hip,
    knee and ankle hinges parallel while the hip's abduction and rotation are as written), so two angles meet the two
    coordinates. The other joints as written; the motion not delayed. Returns ``(plan, motion, duration)`` as
    :func:`plan_balance` (``offset`` in the hip and ankle columns; ``lifted`` the motion's own feet, ``support_*``
    the stance sole with the toe edge)."""
    n = len(joint_names)
    kin = _Kinematics(m, qpos0, qadr)
    q0 = np.asarray(qpos0)[qadr]
    kin.at(q0)
    z0 = np.array([s[:, 2].min() for s in kin.soles()])
    toe0 = [_toe(kin, i) for i in range(2)]
    N = int(round(duration / dt))
    table = _table(motion, dt, N)
    lifted = np.zeros((N + 1, 2), bool)
    for k in range(N + 1):
        kin.at(table[k, 0])
        lifted[k] = [s[:, 2].min() - z0[i] > params.lift_height for i, s in enumerate(kin.soles())]
    offset = np.zeros((N + 1, 3, n))
    names = list(joint_names)
    for i in np.flatnonzero(lifted.any(axis=0)):
        side = FEET[i][-1]
        try:
            jh, _, ja = (names.index(j.format(side)) for j in TOE_JOINTS)
        except ValueError:
            raise LimbctlError(f"balance: toe touch needs the joints {', '.join(j.format(side) for j in TOE_JOINTS)}")
        cols = np.array([jh, ja])
        lo, hi = joint_range[cols, 0], joint_range[cols, 1]
        x = np.zeros(2)
        h = 1e-6
        for k in range(N + 1):
            q = table[k, 0].copy()
            for _ in range(20):
                q[cols] = np.clip(table[k, 0, cols] + x, lo, hi)
                kin.at(q)
                e = (_toe(kin, i) - toe0[i])[[0, 2]]
                if np.abs(e).max() < 1e-7:
                    break
                Jt = np.empty((2, 2))
                for c in range(2):
                    q2 = q.copy()
                    q2[cols[c]] += h
                    kin.at(q2)
                    Jt[:, c] = ((_toe(kin, i) - toe0[i])[[0, 2]] - e) / h
                x = x - np.linalg.lstsq(Jt, e, rcond=None)[0]  # a singular Jacobian: the least-norm step
                x = np.clip(table[k, 0, cols] + x, lo, hi) - table[k, 0, cols]  # no wind-up past a range's end
            else:
                if np.abs(e).max() > TOE_MISS_MAX:
                    raise LimbctlError(f"balance: toe touch cannot hold the {side} toe at t={k * dt:.3f} s (missed "
                                       f"by {1e3 * np.abs(e).max():.3g} mm, limit {1e3 * TOE_MISS_MAX:g} mm; "
                                       "hip and ankle flexion at their ranges?)")
            offset[k, 0, cols] = np.clip(table[k, 0, cols] + x, lo, hi) - table[k, 0, cols]
        for c in cols:
            offset[:, 1, c] = np.gradient(offset[:, 0, c], dt)
            offset[:, 2, c] = np.gradient(offset[:, 1, c], dt)
    com = np.empty((N + 1, 3))
    sy, sx, rho = np.empty((N + 1, 2)), np.empty((N + 1, 2)), np.empty(N + 1)
    for k in range(N + 1):
        com[k] = kin.at(table[k, 0] + offset[k, 0])
        soles = kin.soles()
        pts = np.vstack([s[s[:, 2] - z0[j] <= params.lift_height] for j, s in enumerate(soles)])
        sy[k] = pts[:, 1].min(), pts[:, 1].max()
        sx[k] = pts[:, 0].min(), pts[:, 0].max()
        rho[k] = np.linalg.norm(pts[:, :2] - pts[:, :2].mean(axis=0), axis=1).mean()
    com_m = np.array([kin.at(table[k, 0]) for k in range(N + 1)])
    zmp = zmp_of(m, qpos0, qadr, np.asarray(dadr, dtype=np.int64), table + offset)
    plan = BalancePlan(offset, 0.0, com, com_m, com[:, 1].copy(), lifted, sy, sx, 0.0, zmp, zmp.copy(), rho)
    return plan, motion, N * dt


def _table(motion, dt: float, N: int) -> np.ndarray:
    """The reference rows ``(N + 1, 3, n)`` of ``motion`` sampled every ``dt`` [s]."""
    from limbctl.reference.motion import TabulatedReference

    return TabulatedReference(motion, dt, N).table


def _plan_once(m: mujoco.MjModel, qpos0: np.ndarray, qadr: np.ndarray, dadr: np.ndarray, joint_names, joint_range: np.ndarray,
               motion, dt: float, duration: float, params: BalanceParams = BalanceParams()
               ) -> tuple[BalancePlan, object, float]:
    """The balance reference of ``motion`` (:mod:`limbctl.reference.balance`) on a free-root body ``m`` standing
    at ``qpos0`` (its joints at ``qadr`` in ``qpos``, ``dadr`` in ``qvel``, named ``joint_names``, ranges ``joint_range`` ``(n, 2)`` [rad]),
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
    if not lifted.any():  # nothing to plan: the motion as written
        z2, f = np.zeros((N + 1, 2)), np.full((N + 1, 2), np.nan)
        return (BalancePlan(np.zeros((N + 1, 3, n)), 0.0, np.full((N + 1, 3), np.nan), np.full((N + 1, 3), np.nan),
                            np.full(N + 1, np.nan), lifted, f, f.copy(), 0.0, z2, z2.copy(), np.full(N + 1, np.nan)),
                motion, N * dt)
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
    rho = np.empty(N2 + 1)
    stance_y = np.zeros(N2 + 1)  # the lateral reference while a foot is lifted
    for k in range(N2 + 1):
        com_m[k] = kin.at(table[k, 0])
        soles = kin.soles()
        lf = lifted[k]
        pts = np.vstack([s for i, s in enumerate(soles) if not lf[i]])
        sy[k] = pts[:, 1].min(), pts[:, 1].max()
        sx[k] = pts[:, 0].min(), pts[:, 0].max()
        rho[k] = np.linalg.norm(pts[:, :2] - pts[:, :2].mean(axis=0), axis=1).mean()
        if lf.any():
            st = soles[int(np.flatnonzero(~lf)[0])]
            other = soles[int(np.flatnonzero(lf)[0])]
            lo, hi = st[:, 1].min(), st[:, 1].max()
            # the inner edge: the side of the stance sole toward the lifted foot
            stance_y[k] = hi - params.margin if other[:, 1].mean() > st[:, 1].mean() else lo + params.margin
    # the blend weight: 1 while a foot is lifted, minimum-jerk ramps over `transfer` before and after
    w = np.zeros(N2 + 1)
    target_side = np.zeros(N2 + 1)
    lo_q, hi_q = joint_range[jl] + np.radians([1.0, -1.0])  # a degree inside the range
    for a, b in _intervals(lifted.any(axis=1)):
        w[a:b] = 1.0
        target_side[a:b] = stance_y[a:b]
        pre = np.arange(max(0, a - int(round(params.transfer / dt))), a)
        w[pre] = np.maximum(w[pre], _minjerk(t[pre] - (t[a] - params.transfer), params.transfer))
        target_side[pre] = stance_y[a]
        post = np.arange(b, min(N2 + 1, b + int(round(params.transfer / dt))))
        w[post] = np.maximum(w[post], 1.0 - _minjerk(t[post] - t[b - 1], params.transfer))
        target_side[post] = stance_y[b - 1]
        if params.reach:
            # one target the lean reaches in every period of the lift and its transfers: the stance-side target or,
            # nearer the middle, the least CoM the lean at its range's end gives (so the lean never meets its range's
            # end moving: that corner is an acceleration spike whose ZMP leaves the support, unloading the lifted
            # foot before its lift)
            span = np.arange(pre[0] if pre.size else a, post[-1] + 1 if post.size else b)
            side = np.sign(stance_y[a] - com_m[a, 1])
            reach = []
            for k in span[::max(1, int(round(0.01 / dt)))]:
                q = table[k, 0].copy()
                ys = []
                for lim in (lo_q, hi_q):
                    q[jl] = lim
                    ys.append(kin.at(q)[1])
                reach.append(max(ys) if side > 0 else min(ys))
            far = (min(reach) if side > 0 else max(reach)) - side * params.reach_margin
            target_side[span] = far if side * (stance_y[a] - far) > 0 else stance_y[a]
    ty = (1.0 - w) * com_m[:, 1] + w * target_side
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

    def fill(col, x):
        if params.smoothing > 0.0:
            from scipy.ndimage import gaussian_filter1d

            x = gaussian_filter1d(x, params.smoothing / dt, mode="nearest")
        offset[:, 0, col] = x
        offset[:, 1, col] = np.gradient(x, dt)
        offset[:, 2, col] = np.gradient(offset[:, 1, col], dt)

    fill(jl, delta)
    dadr = np.asarray(dadr, dtype=np.int64)
    zmp0 = zmp_of(m, qpos0, qadr, dadr, table + offset)
    zmp = zmp0
    if params.zmp_iterations > 0 and lifted.any():
        # 4. the ZMP into the support polygon (its bounds less zmp_margin): the CoM shift c whose cart-table ZMP
        # shift is the one needed, by the lean (y) and the flexion (x) at their CoM slopes; repeated on the
        # ZMP of the corrected reference (the lean is a rotation, not a point mass)
        jx = list(joint_names).index(params.joint_x)
        mz = params.zmp_margin
        tau = np.sqrt(float(np.mean(com[:, 2])) / 9.81)
        dx = np.zeros(N2 + 1)
        slope = np.empty((N2 + 1, 2))
        for k in range(N2 + 1):
            q = table[k, 0] + offset[k, 0]
            c0 = kin.at(q)
            for i, col in enumerate((jl, jx)):
                q2 = q.copy()
                q2[col] += h
                slope[k, i] = (kin.at(q2)[1 - i] - c0[1 - i]) / h
        lo_x, hi_x = joint_range[jx] + np.radians([1.0, -1.0])
        for _ in range(params.zmp_iterations):
            uy = np.clip(zmp[:, 1], sy[:, 0] + mz, sy[:, 1] - mz) - zmp[:, 1]
            ux = np.clip(zmp[:, 0], sx[:, 0] + mz, sx[:, 1] - mz) - zmp[:, 0]
            if max(np.abs(uy).max(), np.abs(ux).max()) < 1e-4:
                break
            delta = np.clip(table[:, 0, jl] + delta + _preview(uy, dt, tau) / slope[:, 0], lo_q, hi_q) - table[:, 0, jl]
            dx = np.clip(table[:, 0, jx] + dx + _preview(ux, dt, tau) / slope[:, 1], lo_x, hi_x) - table[:, 0, jx]
            fill(jl, delta)
            fill(jx, dx)
            zmp = zmp_of(m, qpos0, qadr, dadr, table + offset)
    for k in range(N2 + 1):  # the CoM of the reference the run tracks (smoothed, corrected)
        com[k] = kin.at(table[k, 0] + offset[k, 0])
    plan = BalancePlan(offset, delay, com, com_m, ty, lifted, sy, sx, shortfall, zmp, zmp0, rho)
    return plan, motion2, N2 * dt


@dataclass(frozen=True)
class LeanFeedback:
    """The lean's reference corrected in the loop from the measured centre of mass (:class:`LeanCorrection`).

    SIMBICON's balance feedback (Yin, Loken & van de Panne 2007, SIGGRAPH, eq. 1: a joint target
    ``theta_d = theta_d0 + c_d d + c_v v`` from the CoM's measured horizontal distance ``d`` and velocity ``v``), here on
    the lean joint of :class:`BalanceParams` (the upper body, the frontal hip strategy) and toward the plan's CoM
    (:attr:`BalancePlan.com`) rather than the stance ankle: ``dq = s (kp (c_y - c_y*) + kd c_y')``, ``s = -sign(dc_y/dq)``
    (the lean's kinematic slope, :class:`LeanCorrection`), held over ``every`` and bounded by ``limit``.

    Attributes
    ----------
    kp : float
        Gain of the CoM's lateral error to the plan's [rad/m] (3: 0.03 rad, 1.7 deg, per cm, about a third of the lean's
        own static slope, ~20 deg per 4 cm. Measured on the throw under the lift law, README: 1.5 and 3 with ``kd`` 1
        stand, 2 falls, and so does 3 +- 1e-6: the run is chaotic there, its outcome no property of the gains). At most
        100 rad/m (a guard against a unit slip, 1 cm giving 57 deg, far past ``limit``; not a physical bound).
    kd : float
        Gain of the CoM's lateral velocity [rad s/m] (1; the velocity a finite difference over ``every``). By choice, as
        SIMBICON's ``c_v v``, on the CoM's velocity itself, not on the error's rate: it damps the plan's own transfer
        too (at most 100 rad s/m, the same guard).
    every : float
        The correction's period [s] (10 ms, ten control periods: the loop runs in chunks of it, the correction written
        into the reference rows between them; Python, outside the compiled period).
    limit : float
        Bound on the correction [rad] (0.35, 20 deg).

    ``every`` must be a whole number of control periods (checked by :class:`LeanCorrection`, which knows ``dt``).
    """

    kp: float = 3.0
    kd: float = 1.0
    every: float = 0.01
    limit: float = 0.35

    def __post_init__(self) -> None:
        for name in ("kp", "kd"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v <= 100.0):
                unit = "rad/m" if name == "kp" else "rad s/m"
                raise LimbctlError(f"{name} must be within [0, 100] {unit}, got {v!r}")
        check_positive("every", self.every, "s")
        if not (0.0 < self.limit <= 1.0):
            raise LimbctlError(f"limit must be within (0, 1] rad, got {self.limit!r}")


class LeanCorrection:
    """:class:`LeanFeedback` on a run (``feedback`` of :func:`limbctl.loop.skeleton.simulate_skeleton`): called before
    each chunk of ``every`` periods from period ``k`` with the plant's ``MjData``, it sets the lean's offset rows of the
    chunk (:attr:`BalancePlan.offset`, rows ``k`` to ``k + every - 1``: the most a chunk reads) to the plan's plus the
    correction; a shorter chunk's leftover rows are reset by the next call, which starts there. The CoM is MuJoCo's
    ``subtree_com`` of the root (``mj_kinematics``, ``mj_comPos`` at the chunk's start: the state the loop left, the
    same values as its own period computes). ``s`` is ``-sign(dc_y/dq)``, the lean's kinematic slope's sign read off the
    plan at its first lifted period (the CoM's move ``com - com_motion`` over the lean's offset there), so a correction moves
    the CoM back toward the plan whichever foot carries (a plan whose lean moves no CoM there is refused).
    ``rec``: per call, ``(k, c_y, c_y', c_y*, dq)``."""

    def __init__(self, model: mujoco.MjModel, plan: BalancePlan, joint: int, params: LeanFeedback, dt: float):
        self.m, self.plan, self.j, self.p, self.dt = model, plan, int(joint), params, float(dt)
        every = params.every / dt
        if abs(every - round(every)) > 1e-9 * max(1.0, every) or round(every) < 1:
            raise LimbctlError(f"lean_feedback.every must be a whole number (>= 1) of control periods of {dt!r} s, "
                               f"got {params.every!r} s")
        self.every = int(round(every))
        self.base = plan.offset.copy()
        self.root = int(model.jnt_bodyid[np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0]])
        first = int(np.flatnonzero(plan.lifted.any(axis=1))[0])
        slope = (plan.com[first, 1] - plan.com_motion[first, 1]) * plan.offset[first, 0, self.j]
        if not (np.isfinite(slope) and slope != 0.0):
            raise LimbctlError("lean correction: the plan's lean moves no CoM at its first lifted period "
                               f"(t = {first * dt:.3f} s), so the correction's sign is undefined")
        self.sign = -float(np.sign(slope))
        self.prev: tuple[int, float] | None = None
        self.rec: list[tuple[int, float, float, float, float]] = []

    def __call__(self, k: int, d: mujoco.MjData, offset: np.ndarray) -> None:
        mujoco.mj_kinematics(self.m, d)
        mujoco.mj_comPos(self.m, d)
        cy = float(d.subtree_com[self.root, 1])
        vy = 0.0 if self.prev is None else (cy - self.prev[1]) / ((k - self.prev[0]) * self.dt)
        self.prev = (k, cy)
        ref = self.plan.com[min(k, self.plan.com.shape[0] - 1), 1]
        dq = float(np.clip(self.sign * (self.p.kp * (cy - ref) + self.p.kd * vy), -self.p.limit, self.p.limit))
        rows = slice(k, min(k + self.every, offset.shape[0]))
        offset[rows, 0, self.j] = self.base[rows, 0, self.j] + dq
        self.rec.append((k, cy, vy, float(ref), dq))
