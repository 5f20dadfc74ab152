"""The reference's stance feet on the model's floor (``limbctl track --mot --foot-lock``): a foot-locking IK.

A motion captured on another body (OpenSim's Gait2392 IK, mapped and scaled onto a MuJoCo model,
:mod:`limbctl.reference.opensim.trajectory`) does not put the model's feet where the subject's were: on
OpenSim's example walk the floor scale leaves the right foot 1.2-2.2 cm above the floor through its stance,
and the walk is a treadmill's, its stance feet moving backward with the belt at 1.0 m/s over a floor that
MuJoCo holds at rest. With MuJoCo's contacts (``--residuals off``) such a foot carries nothing, or slides.
OpenSim's users adjust the kinematics to the model with RRA, animators with foot-locking IK; this is the
latter, run once before the run on the model's own kinematics (:func:`lock_feet`):

1. Stance per foot and frame (:func:`stance_frames`): from the force plates (their vertical force above
   :attr:`StanceParams.force_n`, per foot by the loads' assignment), and, at frames the plates do not cover or
   without plates, from the feet's heights (the lower foot, and the other within :attr:`StanceParams.height_m`
   of it: a walk has no flight phase).
2. ``ON`` only, no sliding: a treadmill walk made the same walk over ground. At a constant belt speed the
   treadmill is an inertial frame and its walk the overground one seen from a frame moving with the belt (van
   Ingen Schenau 1980, Med. Sci. Sports Exerc. 12:257), so the root's translation takes the belt's
   displacement, ``-v_b (t - t_anchor)``, with ``v_b`` the stance feet's median horizontal velocity
   (their foot bodies' origins, central differences) and ``t_anchor`` where the root stays where it was.
3. Per frame, a damped least-squares IK (Wampler 1986, IEEE SMC 16:93; Nakamura & Hanafusa 1986) on the
   model's kinematics (``mj_kinematics``, ``mj_comPos``, ``mj_jac``): each stance foot's lowest collision point
   onto the floor's height (one row per foot), and a foot on its toes (push-off) with its toes flat (their
   pitch, one row; :attr:`StanceParams.toes_flat`), over the root's vertical translation, each stance foot's
   two hinges nearest the shank (myo:legs: ``ankle_angle``, ``subtalar_angle``) and its toes' (``mtp_angle``), the
   weighted minimum-norm change from the reference (:attr:`StanceParams.angle_weight`: the root moves first,
   the ankles take what one height cannot give in double support), iterated to
   :attr:`StanceParams.tolerance_m`; a toes' hinge at its range's end drops its row. With
   :attr:`StanceParams.heading_hold`, each stance foot's heading (heel to toes, on the floor) at its mean over
   that stance too (one row), over the leg's hip rotation (:func:`_heading_hinge`): a planted foot does not twist,
   the mapped reference's turned 7-15 deg per stance.
4. The change per coordinate low-passed as the coordinates are (zero phase, the motion's cutoff), added to
   the reference, and its rates differenced again (:func:`limbctl.reference.opensim.trajectory.rates`).
5. ``ON`` (:func:`lock_reference`): the path over ground placed along the walk where its stance feet stay on
   the model's level floor longest (:data:`PLACE_RANGE_M`), and the plates' centres of pressure moved with it.

The report (:attr:`LockedMotion.report`, ``summary.json`` ``foot_lock``): the stance feet's heights above the
floor before and after [cm], their sliding speed before and after [m/s], the belt velocity, and the RMS and peak
of the change per coordinate [deg, cm], as RRA's users read its kinematics' change.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from limbctl.errors import LimbctlError, check_enum
from limbctl.mjlib import JNT_FREE, JNT_HINGE, free_joint
from limbctl.reference.lowpass import lowpass_angles
from limbctl.reference.opensim.trajectory import (MotionTrajectory, collision_geoms, body_positions, lowest_points,
                                                  rates)


LEAVES_FLOOR = "leaves the model's level floor"
"""The phrase of :func:`lock_reference`'s warning that the walk's path leaves MuJoCo's floor (a pedestal smaller than
the walk; matched by :data:`limbctl.experiments.model_track.MUJOCO_FLOOR_WARNINGS`)."""


class FootLock(enum.Enum):
    """What :func:`lock_feet` does to the reference (``--foot-lock``)."""

    OFF = "off"
    """Nothing: the mapped and scaled motion as it is."""
    HEIGHT = "height"
    """The stance feet's lowest points on the floor (step 3); a treadmill walk's feet keep sliding with its belt."""
    ON = "on"
    """Both: on the floor and not sliding (steps 2 and 3; a treadmill walk becomes the walk over ground)."""


@dataclass(frozen=True)
class StanceParams:
    """The foot-locking IK's parameters (:func:`lock_feet`).

    Attributes
    ----------
    force_n : float
        A foot is in stance where its plate's vertical force exceeds this [N]: the upper end of the 10-50 N
        thresholds gait labs detect foot contact from force plates with (below it the plate's noise and the
        heel's first touch, which carry nothing a position can be locked on).
    height_m : float
        Without plates: the foot whose lowest point is within this [m] of the lower foot's is in stance too (the
        lower foot always is). 1 cm: the example walk's feet differ by up to 2.2 cm in the stance the plates
        show, and by more than 3 cm in swing within 0.1 s of toe-off.
    angle_weight : float
        Cost of a hinge's change [rad] against the root's [m] in the IK's weighted norm [m^2/rad^2]: 1 makes the
        root's 1 cm cost what 0.01 rad (0.57 deg) of ankle does, whose lever to the sole (~0.1 m) moves the foot
        only 1 mm: the root moves first.
    damping_m : float
        The damped least squares' damping [m] (Wampler 1986): the step's size where a row is near singular.
    tolerance_m : float
        The IK stops when every stance foot is within this of the floor [m] (0.1 mm: below MuJoCo's contact
        margin by far).
    iterations : int
        At most this many Gauss-Newton steps per frame [-] (the rows are nearly linear: 3-5 suffice).
    toes_flat : bool
        A stance foot on its toes (their lowest point below the heel's: heel off, push-off) has its toes flat on
        the floor too (their pitch at the neutral pose's, by the toes' hinge, myo:legs' ``mtp_angle``): Gait2392's
        IK locks mtp at 0, so the reference pivots the rigid foot about the toe tip, and the toes' few muscles
        cannot hold the moment of the body's weight there (the walk's first failure, ``mtp_angle_l`` 34 deg off).
    toes_lever_m : float
        The toes' pitch row [rad] scaled by this [m] to weigh with the heights' rows (the toes' length to the
        order: a pitch of 0.02 rad there is 1 mm).
    heading_hold : bool
        Each stance foot's heading (the floor-plane direction from its first body to its last, heel to toes) held
        at its mean over that stance, through the leg's hip rotation (:func:`_heading_hinge`): a planted foot does
        not twist on the floor, but the mapped reference's do, by 7.2 / 12.3 deg on average per stance (right / left; 15.3 at most) on the example walk (toes
        turning in as the knee flexes: MyoSuite's knee couples a tibial rotation Gait2392's planar knee has not),
        and MuJoCo's friction holds the foot, so the hip rotation missed by as much from the walk's start
        (``hip_rotation_r`` -31 deg at 0.82 s).
    heading_lever_m : float
        The heading row [rad] scaled by this [m] to weigh with the heights' rows (half a foot's length: a heading
        error of 0.01 rad turns its toes 1 mm about its middle).
    swing_clearance : bool
        A foot not in stance, in a frame where the other is, keeps its lowest point at its height before the lock,
        through its knee (:func:`_knee_hinge`): the root's drop that puts the stance foot on the floor lowers the
        swing foot as much, and on the example walk left its toes at -0.2-0.4 cm in the 30 ms after the left
        toe-off at 0.77 s (1.1-1.9 cm before the lock), where the walk on MuJoCo's contacts caught them.
    root_lowpass_hz : float
        The root height's change low-passed at this cutoff [Hz] (zero phase) and the IK solved again with the root
        held there, the hinges taking the rest (0: one pass, the root's change at the coordinates' cutoff). The
        root's change steps where the stance changes (the example walk's right foot 1.3 cm up, the left 0.65 cm),
        and at the coordinates' 6 Hz such a step is a vertical acceleration of the whole body: the locked reference
        asked the ground for 18 % of body weight RMS (up to 70 %) more or less than the plates measured, which the
        analysis's contact points then gave (vertical GRF 20.7 % RMS from the plates against 6.5 % unlocked); at
        1 Hz (below a stride's 0.9 Hz: the feet's mean offset, not each stance's) 1.4 % g RMS, and the GRF 8.7 /
        7.6 % (``--foot-lock height``, residuals on). Off by default: with MuJoCo's contacts (``--residuals off``,
        the lock's default user) the ankles then put the feet down, plantarflexing the stance foot onto its toes,
        and the walk fell sooner (README, "The stance feet on the floor").
    """

    force_n: float = 50.0
    height_m: float = 0.01
    angle_weight: float = 1.0
    damping_m: float = 1e-4
    tolerance_m: float = 1e-4
    iterations: int = 20
    toes_flat: bool = True
    toes_lever_m: float = 0.05
    heading_hold: bool = True
    heading_lever_m: float = 0.1
    swing_clearance: bool = True
    root_lowpass_hz: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (("force_n", "N"), ("height_m", "m"), ("angle_weight", "m^2/rad^2"),
                           ("damping_m", "m"), ("tolerance_m", "m"), ("toes_lever_m", "m"),
                           ("heading_lever_m", "m")):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise LimbctlError(f"stance {name} must be a finite number > 0 {unit}, got {v!r}")
        r = self.root_lowpass_hz
        if not (isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and r >= 0):
            raise LimbctlError(f"stance root_lowpass_hz must be a finite number >= 0 Hz (0: off), got {r!r}")
        if not (isinstance(self.iterations, int) and not isinstance(self.iterations, bool)
                and 1 <= self.iterations <= 1000):
            raise LimbctlError(f"stance iterations must be an integer in [1, 1000], got {self.iterations!r}")


@dataclass(frozen=True)
class LockedMotion:
    """:func:`lock_feet`'s result.

    Attributes
    ----------
    trajectory : MotionTrajectory
        The adjusted trajectory (qpos, qvel, qacc; the rest as given), ``report["foot_lock"]`` its report.
    stance : ndarray ``(F, S)`` bool
        The stance per frame and foot (:attr:`MotionTrajectory.feet`' order).
    shift : ndarray ``(F, 3)``
        The root translation's change [m, world] (the belt's displacement and the IK's height).
    report : dict
    """

    trajectory: MotionTrajectory
    stance: np.ndarray
    shift: np.ndarray
    report: dict

    def shift_at(self, t: np.ndarray) -> np.ndarray:
        """The root's horizontal shift ``(K, 3)`` [m, world] at the times ``t`` ``(K,)`` (linear; held at the
        ends), to move points given on the floor with the feet (a force plate's centre of pressure)."""
        tr = self.trajectory
        out = np.column_stack([np.interp(t, tr.time, self.shift[:, c]) for c in range(3)])
        out[:, 2] = 0.0
        return out


def _foot_heights(m: mujoco.MjModel, qpos: np.ndarray, geoms: list, floor: float) -> np.ndarray:
    d = mujoco.MjData(m)
    h = np.empty((qpos.shape[0], len(geoms)))
    for k in range(qpos.shape[0]):
        d.qpos[:] = qpos[k]
        mujoco.mj_kinematics(m, d)
        for s, g in enumerate(geoms):
            h[k, s] = lowest_points(m, d, g).min() - floor
    return h


def stance_frames(heights: np.ndarray, params: StanceParams, plate_force: np.ndarray | None = None,
                  covered: np.ndarray | None = None) -> np.ndarray:
    """Stance ``(F, S)`` bool per frame and foot: where ``covered`` ``(F,)`` (the plates' times), the plates'
    vertical force per foot ``plate_force`` ``(F, S)`` [N] above :attr:`StanceParams.force_n`; elsewhere (or
    without plates) the lower foot by ``heights`` ``(F, S)`` [m], and any foot within
    :attr:`StanceParams.height_m` of it."""
    low = heights.min(axis=1, keepdims=True)
    st = heights - low <= params.height_m
    if plate_force is not None:
        cov = np.ones(heights.shape[0], bool) if covered is None else np.asarray(covered, bool)
        st[cov] = plate_force[cov] > params.force_n
    return st


def _foot_hinges(m: mujoco.MjModel, foot_ids: np.ndarray) -> list:
    """The two hinge DOFs nearest the shank of a foot: those of its first body and that body's parent
    (Gait2392 and MyoSuite: subtalar, ankle)."""
    out = []
    for b in (int(foot_ids[0]), int(m.body_parentid[int(foot_ids[0])])):
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if m.jnt_type[j] == JNT_HINGE:
                out.append(int(j))
    return out


def _heading_hinge(m: mujoco.MjModel, foot_ids: np.ndarray, exclude: list) -> int | None:
    """The leg's hinge that turns the foot about the vertical (myo:legs: ``hip_rotation``): of the hinges on the
    chain from the foot's first body up to the free root's body, not in ``exclude`` (the IK's foot hinges) and not
    driven by a joint equality (MyoSuite's coupled knee rotations), the one whose axis at the neutral pose is most
    vertical, if within 25 deg of it; None otherwise."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    driven = {int(m.eq_obj1id[i]) for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT}
    best, best_z = None, math.cos(math.radians(25.0))
    b = int(foot_ids[0])
    while b > 0:
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if m.jnt_type[j] == JNT_HINGE and j not in exclude and j not in driven and abs(d.xaxis[j, 2]) > best_z:
                best, best_z = int(j), abs(float(d.xaxis[j, 2]))
        b = int(m.body_parentid[b])
    return best


def _knee_hinge(m: mujoco.MjModel, foot_ids: np.ndarray) -> int | None:
    """The first hinge above the foot's two (:func:`_foot_hinges`) not driven by a joint equality (myo:legs:
    ``knee_angle``, not MyoSuite's coupled knee rotations and translations); None if there is none below the root."""
    driven = {int(m.eq_obj1id[i]) for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_JOINT}
    b = int(m.body_parentid[int(m.body_parentid[int(foot_ids[0])])])
    while b > 0:
        for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
            if m.jnt_type[j] == JNT_FREE:
                return None
            if m.jnt_type[j] == JNT_HINGE and j not in driven:
                return int(j)
        b = int(m.body_parentid[b])
    return None


def _headings(m: mujoco.MjModel, qpos: np.ndarray, heel: int, toes: int) -> np.ndarray:
    """The foot's heading per frame [rad, unwrapped]: the floor-plane angle of its toes body's origin from its
    first body's (world x toward y)."""
    p = body_positions(m, qpos, [heel, toes])
    v = p[:, 1, :2] - p[:, 0, :2]
    return np.unwrap(np.arctan2(v[:, 1], v[:, 0]))


def _runs(mask: np.ndarray) -> list:
    """The ``(start, stop)`` index pairs of the runs of True in ``mask`` ``(F,)``."""
    e = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(e[::2].tolist(), e[1::2].tolist()))


def lock_feet(m: mujoco.MjModel, tr: MotionTrajectory, mode: FootLock, lowpass_hz: float,
              params: StanceParams = StanceParams(), plate_force: np.ndarray | None = None,
              plate_covered: np.ndarray | None = None, t_anchor: float | None = None) -> LockedMotion:
    """The trajectory ``tr`` with its stance feet on the floor (module docstring; ``mode`` not ``OFF``).

    ``plate_force`` ``(F, S)`` [N]: each foot's plate vertical force at ``tr.time`` (``tr.feet``' order), and
    ``plate_covered`` ``(F,)`` the frames the plates cover (None: the feet's heights only); ``lowpass_hz``: the
    change's zero-phase cutoff (0: unfiltered); ``t_anchor`` [s]: ``ON``'s time where the root is not moved
    (None: the first frame)."""
    check_enum("foot_lock (--foot-lock)", mode, FootLock)
    if mode is FootLock.OFF:
        raise LimbctlError("lock_feet: mode OFF changes nothing (do not call it)")
    nyq = 0.5 / float(tr.frame_time)
    if params.root_lowpass_hz > 0 and not params.root_lowpass_hz < nyq * (1 - 1e-6):
        raise LimbctlError(f"stance root_lowpass_hz must be 0 (off) or within (0, {nyq:g}) Hz, below the motion's "
                           f"Nyquist frequency, got {params.root_lowpass_hz:g}")
    sides = list(tr.feet)
    F = tr.time.size
    free = free_joint(m, "the foot lock moves the free root")
    ra, rv = int(m.jnt_qposadr[free]), int(m.jnt_dofadr[free])
    geoms = [collision_geoms(m, tr.feet[s]) for s in sides]
    floor = float(tr.floor_z)
    up = np.asarray(tr.report.get("model_up", (0.0, 0.0, 1.0)), float)
    if abs(up[2]) < 0.999:
        raise LimbctlError("--foot-lock needs a model whose up is world z (gravity along -z)")
    h0 = _foot_heights(m, tr.qpos, geoms, floor)
    stance = stance_frames(h0, params, plate_force, plate_covered)
    qpos = np.array(tr.qpos)
    foot_pos = body_positions(m, tr.qpos, [int(tr.feet[s][0]) for s in sides])  # (F, S, 3)
    v = np.gradient(foot_pos, tr.time, axis=0)
    slide0 = np.linalg.norm(v[..., :2], axis=2)  # the feet's horizontal speed over a floor at rest
    belt = np.zeros(3)
    if mode is FootLock.ON and stance.any():
        belt[:2] = np.median(v[stance][:, :2], axis=0)
        ta = float(tr.time[0] if t_anchor is None else t_anchor)
        qpos[:, ra:ra + 3] -= (tr.time - ta)[:, None] * belt
    # the IK per frame: unknowns the root's height and each foot's hinges
    hinges = [_foot_hinges(m, tr.feet[s]) for s in sides]
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    fwd = np.asarray(tr.report.get("model_forward", (1.0, 0.0, 0.0)), float)
    toes = [None] * len(sides)  # per foot: (toes body, its geoms' mask in geoms[s], its forward axis in its frame)
    if params.toes_flat:
        for s, side in enumerate(sides):
            tb = int(tr.feet[side][-1])
            tj = [j for j in range(m.body_jntadr[tb], m.body_jntadr[tb] + m.body_jntnum[tb]) if m.jnt_type[j] == JNT_HINGE]
            mask = m.geom_bodyid[geoms[s]] == tb
            if len(tr.feet[side]) > 1 and tj and mask.any() and (~mask).any():
                hinges[s] = hinges[s] + tj[:1]
                toes[s] = (tb, mask, d.xmat[tb].reshape(3, 3).T @ fwd)  # flat at the neutral pose
    heading = [None] * len(sides)  # per foot: (its heading hinge's column, heel body, toes body, target per frame)
    if params.heading_hold:
        for s, side in enumerate(sides):
            ids = tr.feet[side]
            j = _heading_hinge(m, ids, hinges[s]) if len(ids) > 1 else None
            if j is None:
                continue
            psi = _headings(m, qpos, int(ids[0]), int(ids[-1]))
            target = np.full(F, np.nan)
            for a, e in _runs(stance[:, s]):
                target[a:e] = psi[a:e].mean()  # the stance's mean: the least change that holds it
            hinges[s] = hinges[s] + [j]
            heading[s] = (len(hinges[s]) - 1, int(ids[0]), int(ids[-1]), target)
    knees = [(_knee_hinge(m, tr.feet[side]) if params.swing_clearance else None) for side in sides]
    cols = [rv + 2] + [int(m.jnt_dofadr[j]) for hs in hinges for j in hs]
    cols += [int(m.jnt_dofadr[j]) for j in knees if j is not None]
    toes_col = {s: 1 + sum(len(h) for h in hinges[:s]) + len(hinges[s]) - 1 - (heading[s] is not None)
                for s in range(len(sides)) if toes[s] is not None}
    joints = [j for hs in hinges for j in hs] + [j for j in knees if j is not None]
    qadr = [ra + 2] + [int(m.jnt_qposadr[j]) for j in joints]
    SWING = len(sides)  # a knee's owner: SWING + its foot (free in the frames that foot swings)
    owner = [-1] + [s for s, hs in enumerate(hinges) for _ in hs] + [SWING + s for s, j in enumerate(knees)
                                                                     if j is not None]
    w = np.array([1.0] + [params.angle_weight] * (len(cols) - 1))
    lo = np.array([-np.inf] + [m.jnt_range[j][0] if m.jnt_limited[j] else -np.inf for j in joints])
    hi = np.array([np.inf] + [m.jnt_range[j][1] if m.jnt_limited[j] else np.inf for j in joints])
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    dx = np.zeros((F, len(cols)))
    base = qpos[:, qadr].copy()
    cols_a = np.asarray(cols)
    unmet = 0
    flat_frames = np.zeros((F, len(sides)), bool)
    two = params.root_lowpass_hz > 0 and F > 3
    for pass_ in range(2 if two else 1):
        root_held = None
        if pass_ == 1:  # the root's change smoothed, held, and the hinges solved again (root_lowpass_hz)
            root_held = lowpass_angles(dx[:, :1], tr.frame_time, params.root_lowpass_hz)[:, 0]
            dx = np.zeros_like(dx)
            dx[:, 0] = root_held
            unmet = 0
            flat_frames[:] = False
        for k in range(F):
            rows = [s for s in range(len(sides)) if stance[k, s]]
            if not rows:
                continue
            swing = [s for s in range(len(sides)) if not stance[k, s] and knees[s] is not None]
            free_cols = np.array([i for i, o in enumerate(owner) if (o < 0 and root_held is None) or o in rows
                                  or o - SWING in swing])
            x = np.zeros(len(cols))
            if root_held is not None:
                x[0] = root_held[k]
            jac2 = np.zeros((3, m.nv))
            flat = []  # stance feet on their toes (the toes' lowest point below the heel's): the toes flat
            for it in range(params.iterations):
                d.qpos[:] = qpos[k]
                d.qpos[qadr] = base[k] + x
                mujoco.mj_kinematics(m, d)
                mujoco.mj_comPos(m, d)  # mj_jac reads the DOFs' motion axes (cdof)
                c, J = [], []
                for s in swing:  # the swing foot's lowest point at its height before the lock, by its knee
                    low = lowest_points(m, d, geoms[s])
                    i = int(np.argmin(low))
                    c.append(low[i] - floor - h0[k, s])
                    g = int(geoms[s][i])
                    pt = np.array([d.geom_xpos[g, 0], d.geom_xpos[g, 1], low[i]])
                    mujoco.mj_jac(m, d, jacp, None, pt, int(m.geom_bodyid[g]))
                    J.append(jacp[2, cols_a[free_cols]])
                for s in rows:
                    low = lowest_points(m, d, geoms[s])
                    i = int(np.argmin(low))
                    c.append(low[i] - floor)
                    g = int(geoms[s][i])
                    pt = np.array([d.geom_xpos[g, 0], d.geom_xpos[g, 1], low[i]])
                    mujoco.mj_jac(m, d, jacp, None, pt, int(m.geom_bodyid[g]))
                    J.append(jacp[2, cols_a[free_cols]])
                    if toes[s] is not None and it == 0 and low[toes[s][1]].min() <= low[~toes[s][1]].min():
                        flat.append(s)
                    if s in flat:  # the toes' pitch: asin(f . up) of their forward axis f, to 0
                        tb = toes[s][0]
                        f = d.xmat[tb].reshape(3, 3) @ toes[s][2]
                        sp = float(np.clip(f[2], -1.0, 1.0))
                        c.append(math.asin(sp) * params.toes_lever_m)
                        mujoco.mj_jacBody(m, d, None, jacr, tb)
                        J.append(params.toes_lever_m * (np.cross(f, [0.0, 0.0, 1.0]) @ jacr[:, cols_a[free_cols]])
                                 / max(math.sqrt(1 - sp * sp), 1e-6))
                    if heading[s] is not None:  # the heading at its stance's mean: atan2 of heel-to-toes, d/dq
                        _, hb, tb, target = heading[s]
                        v = d.xpos[tb, :2] - d.xpos[hb, :2]
                        psi = math.atan2(v[1], v[0])
                        c.append(params.heading_lever_m * ((psi - target[k] + math.pi) % (2 * math.pi) - math.pi))
                        mujoco.mj_jacBody(m, d, jacp, None, tb)
                        mujoco.mj_jacBody(m, d, jac2, None, hb)
                        dv = (jacp - jac2)[:2, cols_a[free_cols]]
                        J.append(params.heading_lever_m * (v[0] * dv[1] - v[1] * dv[0]) / max(v @ v, 1e-12))
                c, J = np.array(c), np.array(J)
                if np.abs(c).max() <= params.tolerance_m:
                    break
                Wi = 1.0 / w[free_cols]
                A = (J * Wi) @ J.T + params.damping_m ** 2 * np.eye(len(c))
                xf = Wi * (J.T @ np.linalg.solve(A, J @ x[free_cols] - c))  # the weighted minimum-norm change
                x[free_cols] = np.clip(base[k, free_cols] + xf, lo[free_cols], hi[free_cols]) - base[k, free_cols]
                for s in list(flat):  # the toes' hinge at its range's end: flat no further, the height row alone
                    i = toes_col[s]
                    if not lo[i] < base[k, i] + x[i] < hi[i]:
                        flat.remove(s)
                        free_cols = free_cols[free_cols != i]
            else:
                unmet += 1
            flat_frames[k, flat] = True
            dx[k] = x
    if lowpass_hz > 0 and F > 3:
        dx = lowpass_angles(dx, tr.frame_time, lowpass_hz)
    qpos[:, qadr] = base + dx
    qpos[:, qadr[1:]] = np.clip(qpos[:, qadr[1:]], lo[1:], hi[1:])
    shift = qpos[:, ra:ra + 3] - tr.qpos[:, ra:ra + 3]
    qvel, qacc = rates(m, qpos, tr.frame_time)
    h1 = _foot_heights(m, qpos, geoms, floor)
    v1 = np.gradient(body_positions(m, qpos, [int(tr.feet[s][0]) for s in sides]), tr.time, axis=0)
    slide1 = np.linalg.norm(v1[..., :2], axis=2)
    change = {}
    for i, a in enumerate(qadr):
        j = int(np.searchsorted(m.jnt_qposadr, a, side="right") - 1)
        name = "pelvis_height" if i == 0 else m.joint(j).name
        unit, f = ("cm", 100.0) if i == 0 else ("deg", 180.0 / math.pi)
        dq = f * (qpos[:, a] - tr.qpos[:, a])
        change[name] = {"rms": float(np.sqrt(np.mean(dq ** 2))), "max": float(np.abs(dq).max()), "unit": unit}
    hz = 100.0 * shift[:, :2]
    change["pelvis_horizontal"] = {"rms": float(np.sqrt(np.mean(np.sum(hz ** 2, axis=1)))),
                                   "max": float(np.linalg.norm(hz, axis=1).max()), "unit": "cm"}

    def heights(h):
        return {s: (None if not stance[:, i].any() else
                    {"mean": float(100 * np.mean(h[stance[:, i], i])),
                     "rms": float(100 * np.sqrt(np.mean(h[stance[:, i], i] ** 2))),
                     "max_abs": float(100 * np.abs(h[stance[:, i], i]).max())}) for i, s in enumerate(sides)}

    def twist(q):  # the heading's range over each stance, its mean and max over the stances [deg]
        out = {}
        for i, side in enumerate(sides):
            ids = tr.feet[side]
            r = [] if len(ids) < 2 else [float(np.degrees(np.ptp(psi[a:e]))) for psi in
                                         [_headings(m, q, int(ids[0]), int(ids[-1]))] for a, e in _runs(stance[:, i])]
            out[side] = None if not r else {"mean": float(np.mean(r)), "max": float(np.max(r))}
        return out

    def sliding(sp):
        return {s: (None if not stance[:, i].any() else float(np.median(sp[stance[:, i], i])))
                for i, s in enumerate(sides)}

    report = {"mode": mode.value,
              "what": "the reference's stance feet on the model's floor: per frame a damped least-squares IK of each "
                      "stance foot's lowest collision point onto the floor over the root's height and the foot's "
                      "ankle/subtalar hinges" + (", its toes flat in push-off" if params.toes_flat else "")
                      + (", its heading held at the stance's mean by the hip rotation" if params.heading_hold else "")
                      + (", a swing foot at its height before by the knee" if params.swing_clearance else "")
                      + ("; a treadmill's belt displacement added to the root (no sliding)"
                         if mode is FootLock.ON else ""),
              "stance_from": "plates (vertical force > force_n), feet heights elsewhere" if plate_force is not None
              else "feet heights (the lower foot and any within height_m of it)",
              "params": {"force_n": params.force_n, "height_m": params.height_m, "angle_weight": params.angle_weight,
                         "toes_flat": params.toes_flat, "heading_hold": params.heading_hold,
                         "swing_clearance": params.swing_clearance, "root_lowpass_hz": params.root_lowpass_hz,
                         "lowpass_hz": lowpass_hz},
              "stance_fraction": {s: float(np.mean(stance[:, i])) for i, s in enumerate(sides)},
              "stance_height_cm": {"before": heights(h0), "after": heights(h1)},
              "stance_sliding_m_s": {"before": sliding(slide0), "after": sliding(slide1),
                                     "what": "median horizontal speed of the foot body over the floor (at rest) "
                                             "in stance"},
              "stance_twist_deg": {"before": twist(tr.qpos), "after": twist(qpos),
                                   "what": "the range of the foot's heading (heel to toes, on the floor) over each "
                                           "stance: its mean and max over the stances"},
              "belt_velocity_m_s": belt.tolist(), "frames_ik_unmet": unmet,
              "toes_flat_fraction": {s: float(np.mean(flat_frames[:, i])) for i, s in enumerate(sides)},
              "change": change}
    for a in (qpos, qvel, qacc):
        a.flags.writeable = False
    rep = {**tr.report, "foot_lock": report}
    return LockedMotion(replace(tr, qpos=qpos, qvel=qvel, qacc=qacc, report=rep), stance, shift, report)


def _plate_force(tr: MotionTrajectory, loads) -> tuple:
    """Each foot's plate vertical force at ``tr.time`` (``tr.feet``' order) and the frames the plates cover, or
    ``(None, None)`` without ``loads``."""
    if loads is None:
        return None, None
    order = [list(loads.sides).index(s) for s in tr.feet]
    pf = np.column_stack([np.interp(tr.time, loads.time, loads.force[i, :, 2]) for i in order])
    return pf, (tr.time >= loads.time[0]) & (tr.time <= loads.time[-1])


def reference_stance(m: mujoco.MjModel, tr: MotionTrajectory, loads, params: StanceParams = StanceParams()):
    """The stance ``(F, S)`` bool per frame of ``tr`` and foot (``tr.feet``' order) that :func:`lock_feet` locks
    (:func:`stance_frames`: the plates ``loads`` where they cover, the feet's heights elsewhere), for the law's
    stance set (:func:`stance_plan`). Of the trajectory before the lock (the lock keeps it)."""
    pf, cov = _plate_force(tr, loads)
    geoms = [collision_geoms(m, tr.feet[s]) for s in tr.feet]
    return stance_frames(_foot_heights(m, tr.qpos, geoms, float(tr.floor_z)), params, pf, cov)


def stance_plan(time: np.ndarray, stance: np.ndarray, ts: np.ndarray, lead_s: float, land_s: float = 0.0) -> np.ndarray:
    """``(K, S)`` float: each foot's flag at the law's periods ``ts`` ``(K,)`` [s] from the stance ``(F, S)`` bool at
    the frames ``time`` ``(F,)`` [s] (each period the frame at or before it): 1 where the foot is in stance from ``t``
    through ``t + lead_s`` [s] (every frame in between), else 0 (lifted, or lifting within ``lead_s``):
    :attr:`limbctl.control.ground.GroundParams.stance_from` ``REFERENCE``'s plan (:func:`~limbctl.control.ground.
    with_foot_plan`). With ``land_s`` [s] > 0 a foot is flagged 1 from ``land_s`` before each of its heel strikes
    (the frame its stance starts) too: a swing foot that touches the floor early, as the walk's do when the body
    lags, is then planned with the contacts MuJoCo reports for it (a lifted foot has none) rather than left out
    while MuJoCo loads it."""
    st = np.asarray(stance, bool)
    last = time.size - 1
    i0 = np.clip(np.searchsorted(time, ts, side="right") - 1, 0, last)
    i1 = np.clip(np.searchsorted(time, ts + lead_s, side="right") - 1, 0, last)
    lifted = np.cumsum(np.vstack([np.zeros((1, st.shape[1]), int), ~st]), axis=0)  # lifted frames before each
    plan = ((lifted[i1 + 1] - lifted[i0]) == 0).astype(np.float64)
    if land_s > 0:  # planted from land_s before each heel strike: MuJoCo's contacts decide there
        for s in range(st.shape[1]):
            for f in np.flatnonzero(~st[:-1, s] & st[1:, s]) + 1:
                plan[(ts >= time[f] - land_s) & (ts < time[f]), s] = 1.0
    return plan


def foot_plan(m: mujoco.MjModel, tr: MotionTrajectory, stance: np.ndarray, ts: np.ndarray, lead_s: float,
              land_s: float = 0.0):
    """The reference's stance per foot for the law (``GroundParams.stance_from`` ``REFERENCE``;
    :meth:`limbctl.loop.muscle_loop.MuscleLoop.set_foot_plan`): ``(plan, geom_foot)``, ``plan`` ``(K, S)`` the flags of
    :func:`stance_plan` at the periods ``ts`` [s] from ``stance`` ``(F, S)`` (:func:`reference_stance`, ``tr.feet``'
    order) with the lead ``lead_s`` [s] and the landing window ``land_s`` [s], ``geom_foot`` ``(ngeom,)`` int64 the
    column of ``plan`` of each of a foot's collision geoms (-1: none)."""
    plan = stance_plan(tr.time, stance, ts, lead_s, land_s)
    geom_foot = np.full(m.ngeom, -1, np.int64)
    for i, s in enumerate(tr.feet):
        geom_foot[collision_geoms(m, tr.feet[s])] = i
    return plan, geom_foot


def lock_reference(m: mujoco.MjModel, tr: MotionTrajectory, loads, mode: FootLock, lowpass_hz: float,
                   t_anchor: float, params: StanceParams = StanceParams()):
    """``track --mot --foot-lock``'s step: :func:`lock_feet` of ``tr`` with the stance from the force plates
    ``loads`` (:class:`~limbctl.reference.opensim.forces.FootLoads`, its vertical force per foot at the motion's
    frames; None: the feet's heights), anchored at ``t_anchor`` [s]; returns the adjusted trajectory and the
    loads with their centres of pressure moved with the root's horizontal shift (the plates' points stay under
    the feet), a warning in the report where the locked path leaves the floor's level."""
    pf, cov = _plate_force(tr, loads)
    lm = lock_feet(m, tr, mode, lowpass_hz, params, pf, cov, t_anchor)
    out = lm.trajectory
    if loads is not None and mode is FootLock.ON:
        loads = replace(loads, point=loads.point + lm.shift_at(loads.time)[None])
    from limbctl.reference.opensim.trajectory import floor_height

    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    free = free_joint(m, "the foot lock moves the free root")
    ra = int(m.jnt_qposadr[free])
    feet_xy = body_positions(m, out.qpos, [int(out.feet[s][0]) for s in out.feet])[..., :2]  # (F, S, 2)
    step = max(1, int(round(0.05 / out.frame_time)))  # every 50 ms of the path
    ks = np.arange(int(np.searchsorted(out.time, t_anchor - 1e-9)), out.time.size, step)

    def leaves(offset) -> float:  # the first time from t_anchor a foot is over no level floor [s] (inf: never)
        for k in ks:
            for xy in feet_xy[k]:
                z = floor_height(m, d, xy + offset)
                if not (math.isfinite(z) and abs(z - out.floor_z) <= 0.01):
                    return float(out.time[k])
        return math.inf

    placed = np.zeros(2)
    t_leave = leaves(placed)
    belt = np.asarray(lm.report["belt_velocity_m_s"][:2])
    if mode is FootLock.ON and math.isfinite(t_leave) and np.linalg.norm(belt) > 0:
        u = belt / np.linalg.norm(belt)  # the path placed along the walk to stay on the floor longest
        best = (t_leave, 0.0)
        for c in np.arange(-PLACE_RANGE_M, PLACE_RANGE_M + 1e-9, PLACE_STEP_M):
            t = leaves(c * u)
            if t > best[0] + 1e-9 or (t == best[0] and abs(c) < abs(best[1])):
                best = (t, float(c))
        t_leave, placed = best[0], best[1] * u
        if best[1] != 0.0:
            q = np.array(out.qpos)
            q[:, ra:ra + 2] += placed  # a constant shift: the rates stay
            q.flags.writeable = False
            out = replace(out, qpos=q)
            if loads is not None:
                pt = loads.point.copy()
                pt[..., :2] += placed
                loads = replace(loads, point=pt)
    lm.report["placed_m"] = placed.tolist()
    warnings = list(out.report["warnings"])
    if math.isfinite(t_leave):
        lm.report["leaves_floor_s"] = t_leave
        warnings.append(f"--foot-lock {mode.value}: a stance foot's path {LEAVES_FLOOR} at "
                        f"t={t_leave:.4g} s: MuJoCo's contacts hold up to there (a treadmill walk over ground needs a "
                        "floor as long as the walk; the law's contact points, --contacts points, take a level floor)")
    return replace(out, report={**out.report, "warnings": warnings}), loads


PLACE_RANGE_M, PLACE_STEP_M = 3.0, 0.1
"""``ON``: the locked path is moved along the walk by up to this [m], in these steps [m], to the place from which
its stance feet stay on the model's level floor longest (:func:`lock_reference`; none when they never leave it)."""
