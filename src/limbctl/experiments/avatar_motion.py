"""Articulated avatar: a muscle pair and a controller on every degree of freedom.

The paper's conclusion as a study: the shipped MuJoCo humanoid
(:mod:`limbctl.models.avatar`), one Hill antagonist pair per hinge joint,
the whole-body feedback-linearizing controller, and the pose FSM with its
minimum-jerk target generator (:mod:`limbctl.reference.motion`). ``config()``,
``run(cfg)``, ``summarize``, ``plot`` and ``write_outputs`` as for every
experiment.
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, replace

import numpy as np

from limbctl.loop import skeleton as skeleton_loop
from limbctl.plants.activation import ActivationParams
from limbctl.control.controller import (Allocation, FeedbackLinearizingController, Linearization, PIDGains,
                                        hold_pairs, holding_activation)
from limbctl.control.ground import BalanceTask, ContactConstraint, GroundParams, ResidualMode
from limbctl.errors import LimbctlError, check_enum, check_positive
from limbctl.io import OutputSet, factor_text, json_text
from limbctl.metrics import RANGE_TOLERANCE_DEG, REACH_TOLERANCE_DEG, left_range
from limbctl.models import avatar
from limbctl.reference.balance import (BalanceMode, BalanceParams, BalancePlan, LeanCorrection, LeanFeedback,
                                       plan_balance)
from limbctl.reference.motion import Motion, MotionReference, load_motion
from limbctl.reference.retarget import RootMode
from limbctl.plants.muscle import CurveSet
from limbctl.perturbations import onset
from limbctl.simulation import SimResult
from limbctl.plants.skeleton import SkeletonPlant


class LiftLaw(enum.Enum):
    """The ground law of a motion that lifts a foot (:attr:`AvatarTaskConfig.lift_law`; off by default, no flag)."""

    OFF = "off"
    """Default: the law as given (``contact_constraint``, ``balance_task``, ``balance``) whatever the motion."""
    AUTO = "auto"
    """A motion whose balance plan lifts a foot (:func:`balance_plan`) runs under the lift law, with
    ``contact_constraint``, ``balance_task`` at their defaults and the balance mode ``COM_OVER_SUPPORT``:
    :data:`LIFT_GROUND` (the contact constraint and the balance task), the plan's ``reach`` on and the lean corrected
    in the loop (:attr:`AvatarTaskConfig.lean_feedback`). A motion that lifts no foot (the stand, the wave, the
    pushes) runs as given, bit for bit. Not the default: on the throw it stands at the default gains but falls when
    a gain changes by 1e-6 (a chaotic run, README "The lean corrected in the loop")."""


@dataclass(frozen=True)
class AvatarTaskConfig:
    """One motion on the avatar.

    Attributes
    ----------
    motion : str
        A shipped motion name or a TOML file path.
    duration : float or None
        Simulated time [s]; default one pass through the motion's poses.
    dt : float
        Control period [s]; MuJoCo steps at the same period.
    wn : float
        Natural frequency of every joint's designed error dynamics [rad/s].
    fps : int
        Frame rate of the BVH and video [1/s].
    height, mass : float
        Body size [m], [kg] (:class:`limbctl.models.avatar.AvatarParams`).
    curves : CurveSet
    allocation : Allocation
    linearization : Linearization
        Where the muscles are inverted: the measured state (the paper) or the reference.
    compiled : bool
        Run the core loop (:class:`limbctl.loop.muscle_loop.MuscleLoop`, through
        :func:`limbctl.loop.skeleton.simulate_skeleton`) compiled, the default, or stepped from
        Python (the same period function per period); the results are the same.
    perturbations : tuple of limbctl.perturbations.Perturbation
        Pushes on bodies and torque pulses or steps on joints.
    short_range_stiffness : float
        ``gamma`` of every muscle [-] (:class:`limbctl.plants.muscle.MuscleParams`); a
        motion's per-pose joint stiffness needs it > 0 (e.g. 23.4, Cui et al. 2008).
    root : RootMode
        ``FIXED`` (default): the pelvis welded to the world. ``PHYSICS``: the pelvis on a free joint,
        standing on the floor through its feet's contacts (:data:`limbctl.models.avatar.PelvisJoint.FREE`),
        under the ground law with residuals off (:data:`GROUND`): the contact forces and the pairs'
        activations in one allocation per period, the root holding its start pose through the contacts
        alone; a fall ends the run (``summary["fell_s"]``).
    balance : BalanceParams
        ``root = PHYSICS`` only: the balance reference planned before the run
        (:func:`limbctl.reference.balance.plan_balance`: the centre of mass over the stance foot while a foot
        is lifted, by an offset on the lean joint; the motion starts later when a lift comes within the
        transfer time of the start, and the run lasts past the touch-down by the transfer back). A motion
        that lifts no foot is unchanged. ``BalanceParams(mode=BalanceMode.OFF)``: the motion as written.
        Times stay the run's: a given ``duration`` is lengthened by the delay, a push at ``t`` comes ``t - delay``
        into the motion.
    contact_constraint : ContactConstraint
        ``root = PHYSICS`` only: the stance contacts' acceleration constraint in the ground law's allocation
        (:attr:`limbctl.control.ground.GroundParams.contact_constraint`; default :data:`GROUND`'s).
    balance_task : BalanceTask
        ``root = PHYSICS`` with ``contact_constraint = SOFT`` only: the balance task of the allocation
        (:attr:`limbctl.control.ground.GroundParams.balance_task`: the centre of mass and the centroidal angular momentum
        with priority over the posture; default :data:`GROUND`'s).
    lift_law : LiftLaw
        ``root = PHYSICS`` only: ``OFF`` (default), the law as given; ``AUTO`` runs a motion that lifts a foot under
        the lift law (:class:`LiftLaw`, :func:`lift_law_applies`).
    lean_feedback : LeanFeedback
        The lift law's in-loop correction of the lean from the measured centre of mass
        (:class:`limbctl.reference.balance.LeanFeedback`).
    """

    motion: str = "wave"
    duration: float | None = None
    dt: float = 1e-3
    wn: float = 20.0
    fps: int = 30
    height: float = 1.75
    mass: float = 73.0
    curves: CurveSet = CurveSet.THELEN
    allocation: Allocation = Allocation.SELECT
    linearization: Linearization = Linearization.MEASURED
    compiled: bool = True
    perturbations: tuple = ()
    short_range_stiffness: float = 0.0
    root: RootMode = RootMode.FIXED
    balance: BalanceParams = BalanceParams()
    contact_constraint: ContactConstraint = ContactConstraint.NONE
    balance_task: BalanceTask = BalanceTask.NONE
    lift_law: LiftLaw = LiftLaw.OFF
    lean_feedback: LeanFeedback = LeanFeedback()

    def __post_init__(self) -> None:
        check_enum("root", self.root, RootMode)
        check_enum("lift_law", self.lift_law, LiftLaw)
        if not isinstance(self.lean_feedback, LeanFeedback):
            raise LimbctlError(f"lean_feedback must be a LeanFeedback, got {type(self.lean_feedback).__name__}")
        check_enum("contact_constraint", self.contact_constraint, ContactConstraint)
        check_enum("balance_task", self.balance_task, BalanceTask)
        if self.balance_task is not BalanceTask.NONE and self.contact_constraint is not ContactConstraint.SOFT:
            raise LimbctlError("balance_task=com needs contact_constraint=soft (root physics)")
        if not isinstance(self.balance, BalanceParams):
            raise LimbctlError(f"balance must be a BalanceParams, got {type(self.balance).__name__}")
        if self.root is RootMode.FOLLOW:
            raise LimbctlError("root must be fixed or physics for a motion (follow is for a clip's root: limbctl track)")
        if self.root is RootMode.PHYSICS and self.short_range_stiffness > 0:
            raise LimbctlError("root physics: stiffness targets are not taken on the ground; short_range_stiffness "
                               "must be 0")
        if self.lift_law is not LiftLaw.OFF and self.root is not RootMode.PHYSICS:
            raise LimbctlError("lift_law=auto is a law of the ground: it needs root=physics")
        if self.root is RootMode.PHYSICS and not self.compiled:
            raise LimbctlError("root physics runs compiled only (the pairs on the ground have no Python-stepped "
                               "loop); compiled must be True")
        if self.duration is not None:
            check_positive("duration", self.duration, "s")
            if self.dt > self.duration:
                raise LimbctlError(f"dt must be <= duration ({self.duration:g} s), got {self.dt:g}")
        check_positive("dt", self.dt, "s")
        check_positive("wn", self.wn, "rad/s")
        if not (isinstance(self.fps, int) and 1 <= self.fps <= 1000):
            raise LimbctlError(f"fps must be an integer within [1, 1000], got {self.fps!r}")
        if self.dt > 1.0 / self.fps:
            raise LimbctlError(f"dt must be <= 1/fps ({1.0 / self.fps:g} s), got {self.dt:g}")
        # the stability of the period (limbctl.stability) is the loop's to check, once, when it is made
        # (limbctl.loop.muscle_loop.ControlPeriod: MuJoCo steps once per period, forces at its start)


def config(**overrides) -> AvatarTaskConfig:
    return replace(AvatarTaskConfig(), **overrides)


GROUND = GroundParams(residuals=ResidualMode.OFF)
"""The ground law of ``root = PHYSICS``: residuals off (animation, physically honest: nothing but the
contacts moves the root; where they cannot give the root's reference acceleration, the root gives way
first), MuJoCo's contacts, the fall limits of :class:`~limbctl.control.ground.GroundParams` (the root 25 cm
below or 45 deg from its start pose)."""


LIFT_GROUND = replace(GROUND, contact_constraint=ContactConstraint.SOFT, balance_task=BalanceTask.COM, angmom_weight=3e8)
"""The lift law's ground law (:class:`LiftLaw`): :data:`GROUND` with the contact constraint (``SOFT``) and the balance
task (``COM``), the angular momentum's rows at 3e8 (against 1e6: measured on the throw with ``reach``, 1e8 / 1e9 fall at
4.03 / 3.86 s, 3e8 stands through the motion; README "On the ground")."""


def lift_law_applies(cfg: AvatarTaskConfig) -> bool:
    """Whether ``cfg`` takes the lift law for a motion that lifts a foot (:attr:`LiftLaw.AUTO`): ``root = PHYSICS``,
    the contact constraint and the balance task at their defaults (``NONE``), the balance mode ``COM_OVER_SUPPORT``."""
    return (cfg.root is RootMode.PHYSICS and cfg.lift_law is LiftLaw.AUTO
            and cfg.contact_constraint is ContactConstraint.NONE and cfg.balance_task is BalanceTask.NONE
            and cfg.balance.mode is BalanceMode.COM_OVER_SUPPORT)


def balance_params(cfg: AvatarTaskConfig) -> BalanceParams:
    """The balance reference's parameters of ``cfg``'s plan: ``cfg.balance``, with ``reach`` on under the lift law
    (:func:`lift_law_applies`; the plan of a motion that lifts no foot is none either way)."""
    return replace(cfg.balance, reach=True) if lift_law_applies(cfg) else cfg.balance


def pelvis(cfg: AvatarTaskConfig) -> avatar.PelvisJoint:
    """The avatar's pelvis joint for ``cfg.root``."""
    return avatar.PelvisJoint.FREE if cfg.root is RootMode.PHYSICS else avatar.PelvisJoint.WELDED


def ground_params(cfg: AvatarTaskConfig, lifted: bool = False) -> GroundParams | None:
    """:data:`GROUND` with ``cfg.contact_constraint`` and ``cfg.balance_task`` for ``root = PHYSICS``, else None;
    :data:`LIFT_GROUND` for a run whose balance plan lifts a foot (``lifted``) under the lift law
    (:func:`lift_law_applies`)."""
    if cfg.root is not RootMode.PHYSICS:
        return None
    if lifted and lift_law_applies(cfg):
        return LIFT_GROUND
    if cfg.contact_constraint is GROUND.contact_constraint and cfg.balance_task is GROUND.balance_task:
        return GROUND
    return replace(GROUND, contact_constraint=cfg.contact_constraint, balance_task=cfg.balance_task)


muscle_pairs = avatar.muscle_pairs
"""The avatar's Hill pairs (:func:`limbctl.models.avatar.muscle_pairs`; kept here for callers)."""


def build(cfg: AvatarTaskConfig):
    """Plant, controller, motion and reference for ``cfg``."""
    params = avatar.AvatarParams(height=cfg.height, mass=cfg.mass)
    plant = avatar.muscled_plant(params, cfg.short_range_stiffness, cfg.curves, ActivationParams(), timestep=cfg.dt,
                                 pelvis=pelvis(cfg))
    motion = load_motion(cfg.motion, plant.joint_names, plant.joint_range, cfg.dt)  # times in whole periods
    plant.reset(motion.start)  # a free pelvis: stood on the floor
    if plant.root is None:
        plant.set_activation(holding_activation(plant))
    else:  # standing: the weight through the legs (MuJoCo's contact forces at rest)
        plant.set_activation(hold_pairs(plant.pairs_model(), plant.data, plant.muscle_state, standing=True))
    controller = FeedbackLinearizingController(plant, PIDGains.critically_damped(cfg.wn), cfg.dt, cfg.allocation,
                                               cfg.linearization)
    return plant, controller, motion, MotionReference(motion)


def balance_plan(cfg: AvatarTaskConfig, plant: SkeletonPlant, motion: Motion, duration: float
                 ) -> tuple[BalancePlan | None, Motion, float]:
    """``(plan, motion', duration')``: the balance reference of ``motion`` on the standing ``plant``
    (:func:`limbctl.reference.balance.plan_balance`) for ``root = PHYSICS`` with ``cfg.balance`` on, the motion
    delayed by ``plan.delay`` and the duration lengthened as the plan says; ``(None, motion, duration)``
    otherwise (a welded pelvis, balance off) and for a motion that lifts no foot."""
    if plant.root is None or cfg.balance.mode is BalanceMode.OFF:
        return None, motion, duration
    plan, motion2, duration2 = plan_balance(plant.model, plant.data.qpos.copy(), plant.qadr, plant.dadr, plant.joint_names,
                                            plant.joint_range, motion, cfg.dt, duration, balance_params(cfg))
    if not plan.lifted.any():
        return None, motion, duration
    if cfg.duration is not None:  # a given duration: the motion's own, started later when it is delayed
        duration2 = duration + plan.delay
    return plan, motion2, duration2


def run_motion(cfg: AvatarTaskConfig, plant: SkeletonPlant, motion: Motion
               ) -> tuple[BalancePlan | None, Motion, float]:
    """``(plan, motion', duration)`` that :func:`run` runs on the standing ``plant`` (:func:`build`): the balance
    plan and the motion it delays (:func:`balance_plan`), and the run's real length [s] (``cfg.duration`` or the
    motion's one pass, lengthened by the plan, in whole periods): the horizon a push's time is checked against
    (times are the run's, :attr:`AvatarTaskConfig.balance`)."""
    duration = cfg.duration if cfg.duration is not None else motion.one_pass_duration()
    plan, motion, duration = balance_plan(cfg, plant, motion, duration)
    if plan is not None:
        duration = round(duration / cfg.dt) * cfg.dt
    return plan, motion, duration


def build_core(cfg: AvatarTaskConfig):
    """The avatar as a model of the core loop: ``(HillPairs, MuscleLoop)`` for ``cfg`` (body size,
    curves, short-range stiffness, ``dt``, ``wn``, allocation, linearization). Drive it with
    ``state = loop.start(q0)`` and ``loop.advance(state, rows, xfrc=..., qfrc=...)``
    (:class:`limbctl.loop.muscle_loop.MuscleLoop`); ``state.stiffness`` / ``state.cocontraction`` set
    the per-joint impedance targets."""
    from limbctl.loop.muscle_loop import LawParams, MuscleLoop

    params = avatar.AvatarParams(height=cfg.height, mass=cfg.mass)
    model = avatar.muscled_plant(params, cfg.short_range_stiffness, cfg.curves, ActivationParams(),
                                 timestep=cfg.dt, pelvis=pelvis(cfg)).pairs_model()
    return model, MuscleLoop(model, LawParams(omega_n=cfg.wn, dt=cfg.dt, pair_allocation=cfg.allocation,
                                              linearization=cfg.linearization), ground=ground_params(cfg))


def run(cfg: AvatarTaskConfig, progress: bool = False, out: SimResult | None = None, warm_up: bool = True
        ) -> tuple[SimResult, SkeletonPlant, Motion]:
    """Simulate the motion; the result's ``meta`` holds the simulation's wall time ``wall_s`` [s].

    ``out``: an earlier result of the same motion to record over (compiled loop only; see
    :func:`limbctl.loop.skeleton.simulate_skeleton`). ``warm_up``: first run the same motion for
    two control periods, which compiles every Numba kernel it uses (or loads them from the
    cache), and record that time as ``meta["compile_load_s"]`` [s], apart from ``wall_s``.
    """
    compile_load = None
    if warm_up:
        t0 = time.perf_counter()
        run(replace(cfg, duration=2 * cfg.dt), warm_up=False)
        compile_load = time.perf_counter() - t0
    plant, controller, motion, reference = build(cfg)
    plan, motion, duration = run_motion(cfg, plant, motion)
    if plan is not None:
        reference = MotionReference(motion)
    names = plant.joint_names
    muscles = tuple(f"{j}_{side}" for j in names for side in ("flexor", "extensor"))
    meta = {"motion": motion.name, "source": motion.source}
    if out is not None and not cfg.compiled:
        raise LimbctlError("out: recording over an earlier result needs the compiled loop (compiled=True)")
    lift = plan is not None and lift_law_applies(cfg)  # the lift law: LIFT_GROUND and the lean corrected in the loop
    offset = None if plan is None else plan.offset[:int(round(duration / cfg.dt)) + 1]
    feedback = None
    if lift:
        offset = offset.copy()  # the correction writes the run's rows; the plan keeps its own
        feedback = LeanCorrection(plant.model, plan, plant.joint_names.index(cfg.balance.joint), cfg.lean_feedback, cfg.dt)
    t0 = time.perf_counter()
    res = skeleton_loop.simulate_skeleton(plant, controller, reference, duration, cfg.dt, joint_names=names,
                                    muscle_names=muscles, perturbations=cfg.perturbations, progress=progress,
                                    meta=meta, out=out, compiled=cfg.compiled, ground=ground_params(cfg, lift),
                                    offset=offset, feedback=feedback)
    wall = time.perf_counter() - t0
    if plant.root is not None:
        import mujoco

        res.meta["body_weight_N"] = float(mujoco.mj_getTotalmass(plant.model) * np.linalg.norm(plant.model.opt.gravity))
        res.meta["balance"] = balance_summary(plan, cfg, plant.joint_names)
        res.meta["lift_law"] = lift
        if feedback is not None:
            c = np.asarray(feedback.rec)
            res.meta["balance"]["lean_feedback"] = {"kp_rad_m": cfg.lean_feedback.kp, "kd_rad_s_m": cfg.lean_feedback.kd,
                                                    "every_s": cfg.lean_feedback.every,
                                                    "correction_max_deg": float(np.degrees(np.abs(c[:, 4]).max()))}
    res.meta.update(wall_s=wall, compile_load_s=compile_load,
                    phases=[(t, motion.phases[k].name) for t, k in reference.history],
                    joint_range_deg=np.degrees(plant.joint_range).tolist())
    return res, plant, motion


def summarize(result: SimResult, cfg: AvatarTaskConfig) -> dict:
    """DOFs, muscles, per-joint tracking errors [deg], saturation and speed."""
    err = np.degrees(result.position - result.q_ref)
    sim_s = float(result.time[-1])
    wall = float(result.meta.get("wall_s", float("nan")))
    return {
        "motion": result.meta.get("motion"),
        "n_dof": len(result.joint_names),
        "n_muscles": len(result.muscle_names),
        "rms_error_deg": {j: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, j in enumerate(result.joint_names)},
        "max_error_deg": {j: float(np.max(np.abs(err[:, i]))) for i, j in enumerate(result.joint_names)},
        "saturated_fraction": float(np.any(result.saturated[:-1], axis=1).mean()),
        "stiffness_unreachable_fraction": (float(np.any(result.stiffness_unreachable[:-1], axis=1).mean())
                                           if result.stiffness_unreachable is not None else 0.0),
        "simulated_s": sim_s,
        "wall_s": wall,
        "real_time_factor": sim_s / wall if wall > 0 else float("nan"),
        "compile_load_s": result.meta.get("compile_load_s"),
        "dt_s": cfg.dt,
        "wn_rad_s": cfg.wn,
        "linearization": cfg.linearization.value,
        "phases": result.meta.get("phases", []),
        # the key pose of the run's last period: at the final instant the FSM may move on (a loop,
        # a branch) to a pose that no period of this run plays
        **outcome(result, pose_row=-2),
        **_perturbation_summary(result, cfg),
        **ground_summary(result, ground_params(cfg, bool(result.meta.get("lift_law"))) or GROUND),
    }


def balance_summary(plan: BalancePlan | None, cfg: AvatarTaskConfig, joint_names) -> dict:
    """The balance reference of a run on the ground (``summary["balance"]``): the mode, whether it changed the
    motion (``applied``: a foot lifts), the delay [s], the lean joint and its largest offset from the motion's
    own angle [deg], the planned CoM's least distance inside the support polygon [cm] (the soles' bounds), how far
    the planned reference's ZMP leaves it at most [cm], the lateral shortfall where the lean reached its range's end [cm], and the lifted time per foot [s]."""
    b = balance_params(cfg)
    out = {"mode": b.mode.value, "applied": plan is not None, "joint": b.joint, "margin_cm": 100.0 * b.margin,
           "transfer_s": b.transfer}
    if plan is None:
        return out
    j = list(joint_names).index(b.joint)
    out.update(delay_s=plan.delay, offset_max_deg=float(np.degrees(np.abs(plan.offset[:, 0, j]).max())),
               com_margin_min_cm=float(100.0 * plan.margin_m().min()), shortfall_cm=float(100.0 * plan.shortfall),
               zmp_outside_max_cm=float(100.0 * plan.zmp_outside_m().max()),
               lifted_s={"foot_r": float(plan.lifted[:, 0].sum() * cfg.dt), "foot_l": float(plan.lifted[:, 1].sum() * cfg.dt)})
    if b.reach:
        out["reach"] = True
    if plan.scale_needed is not None:  # the dynamics filter: each phase's time scale, what the plan still needs
        out.update(slowdown=b.slowdown, torsion=b.torsion, time_scale=dict(plan.time_scale),
                   scale_needed_max=float(plan.scale_needed.max()))
    return out


def ground_summary(result: SimResult, ground: GroundParams = GROUND) -> dict:
    """A run on the ground (``root = PHYSICS``): ``root`` (``physics``), ``fell_s`` (None or the time [s]),
    the root's drift from its start pose (``root_drift_cm``: the horizontal and vertical offset at the end,
    ``root_max_error_cm``/``root_max_turn_deg`` the largest position and orientation error to its
    reference over the run), the applied vertical contact force's mean over body weight
    (``contact_vertical_bw``), the planned-applied gap (``contact_gap_N``: mean, max) and the largest unmet
    root wrench (``unmet_root_force_N``, ``unmet_root_moment_Nm``); with the contact constraint's record the largest
    joint give (``joint_give_max_rad_s2``) and the periods whose stance passes ran out (``stance_passes_out``,
    :data:`limbctl.control.ground.STANCE_PASSES`); which law ran: ``contact_constraint`` and ``balance_task``
    (``ground``'s, the run's :class:`~limbctl.control.ground.GroundParams`). ``{}`` for a welded pelvis."""
    g = result.ground
    if g is None:
        return {}
    rq, rr = g["root_q"], g["root_q_ref"]
    d = (rq[:, :3] - rr[:, :3]) * 100.0
    dot = np.clip(np.abs(np.sum(rq[:, 3:] * rr[:, 3:], axis=1)), 0.0, 1.0)
    bw = result.meta.get("body_weight_N")
    fz = g["contact_force_applied"][:-1, 2]
    bal = result.meta.get("balance")  # animate's balance reference (track has none)
    soft = ground.contact_constraint is ContactConstraint.SOFT
    return {"root": "physics", "fell_s": result.meta.get("fell_s"), **({} if bal is None else {"balance": bal}),
            **({"ground_law": "lift" if result.meta.get("lift_law") else "given"} if bal is not None else {}),
            "contact_constraint": ground.contact_constraint.value, "balance_task": ground.balance_task.value,
            "root_drift_cm": {"horizontal": float(np.hypot(*d[-1, :2])), "vertical": float(d[-1, 2])},
            "root_max_error_cm": float(np.max(np.linalg.norm(d, axis=1))),
            "root_max_turn_deg": float(np.degrees(2.0 * np.arccos(dot.min()))),
            "contact_vertical_bw": float(fz.mean() / bw) if bw and fz.size else None,
            "contact_gap_N": {"mean": float(g["contact_gap"][:-1].mean()) if fz.size else 0.0,
                              "max": float(g["contact_gap"][:-1].max()) if fz.size else 0.0},
            "unmet_root_force_N": float(np.abs(g["root_wrench"][:, :3]).max()),
            "unmet_root_moment_Nm": float(np.abs(g["root_wrench"][:, 3:]).max()),
            **({} if not soft else {  # the contact constraint's records (no joint gives without it)
                "joint_give_max_rad_s2": float(g["joint_give_max"][:-1].max()) if fz.size else 0.0,
                "stance_passes_out": int(np.count_nonzero(g["stance_passes_out"][:-1]))})}


def outcome(result: SimResult, pose_row: int = -1) -> dict:
    """Did the avatar end on its pose, and did every joint stay in its range.

    ``final_error_deg``: the largest joint error [deg] to the pose commanded at the end
    (``final_error_joint``; row ``pose_row`` of ``result.target``), against
    :data:`limbctl.metrics.REACH_TOLERANCE_DEG` (``reached_target``; a run cut short of its last
    pose ends away from it too); ``left_range``: ``None``, or the first joint more than
    :data:`~limbctl.metrics.RANGE_TOLERANCE_DEG` past its range. ``warnings``: one line each.
    """
    err = np.degrees(np.abs(result.position[-1] - result.target[pose_row]))
    j = int(np.argmax(err))
    o = {"final_error_deg": float(err[j]), "final_error_joint": result.joint_names[j],
         "reached_target": bool(err[j] <= REACH_TOLERANCE_DEG), "reach_tolerance_deg": REACH_TOLERANCE_DEG,
         "left_range": None, "warnings": []}
    if not o["reached_target"]:
        o["warnings"].append(f"the run ends {err[j]:.3g} deg from its last pose on {result.joint_names[j]} "
                             f"(tolerance {REACH_TOLERANCE_DEG:g} deg): it did not reach the pose")
    rng = result.meta.get("joint_range_deg")
    if rng is not None:
        rng = np.asarray(rng)
        lr = left_range(result.time, np.degrees(result.position), rng[:, 0], rng[:, 1], RANGE_TOLERANCE_DEG)
        if lr is not None:
            name, (lo, hi) = result.joint_names[lr["joint"]], rng[lr["joint"]]
            o["left_range"] = {"joint": name, "t_s": lr["t_s"], "angle_deg": lr["extreme"],
                               "angle_t_s": lr["extreme_t_s"], "range_deg": [float(lo), float(hi)],
                               "tolerance_deg": RANGE_TOLERANCE_DEG}
            o["warnings"].append(f"{name} left its range [{lo:g}, {hi:g}] deg at t={lr['t_s']:.4g} s and reached "
                                 f"{lr['extreme']:.1f} deg at t={lr['extreme_t_s']:.4g} s")
    return o


def _perturbation_summary(result: SimResult, cfg: AvatarTaskConfig) -> dict:
    """Max deviation from the reference over all joints after the first perturbation, and recovery."""
    if not cfg.perturbations:
        return {}
    t0 = onset(cfg.perturbations)
    dev = np.degrees(np.max(np.abs(result.position - result.q_ref), axis=1))
    after = result.time >= t0
    i = int(np.argmax(np.where(after, dev, -1.0)))
    from limbctl.metrics import recovery_time

    worst = int(np.argmax(np.abs(result.position[i] - result.q_ref[i])))
    return {"perturbation": {"onset_s": t0, "max_deviation_deg": float(dev[i]),
                             "worst_joint": result.joint_names[worst],
                             "recovery_time_s": recovery_time(result.time, dev, np.zeros_like(dev), t0, 0.5),
                             "recovery_tolerance_deg": 0.5}}


def frames(result: SimResult, plant: SkeletonPlant, fps: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample the run at ``fps``: times ``(F,)`` [s] and MuJoCo ``qpos`` ``(F, nq)``."""
    tf = np.arange(0.0, result.time[-1] + 1e-9, 1.0 / fps)
    idx = np.minimum(np.rint(tf / result.dt).astype(int), result.time.size - 1)
    qpos = np.tile(plant.model.qpos0, (tf.size, 1))
    qpos[:, plant.qadr] = result.position[idx]
    if result.ground is not None and plant.root is not None:  # the free root's pose
        qpos[:, plant.root[0]:plant.root[0] + 7] = result.ground["root_q"][idx]
    return tf, qpos


def plot(result: SimResult, out: OutputSet) -> None:
    from limbctl import plotting

    plotting.save_figure(plotting.tracking_figure(result), out, "tracking.png")  # the joints that move most
    plotting.save_figure(plotting.excitation_heatmap(result), out, "excitations.png")


def write_outputs(result: SimResult, plant: SkeletonPlant, summary: dict, cfg: AvatarTaskConfig,
                  out: OutputSet, video: bool = True, log=print, progress: bool = False) -> None:
    """``motion.bvh``, ``motion.mp4`` (or ``.gif``), ``joints.npz``, the figures and ``summary.json``."""
    from limbctl.io import bvh

    _, qpos = frames(result, plant, cfg.fps)
    out.write_text("motion.bvh", bvh.bvh_text(plant.model, qpos, cfg.fps))
    result.write_to(out, "joints.npz")
    plot(result, out)
    if video:
        from limbctl.io import video as vid

        ok, why = vid.offscreen_gl_available()
        if ok:
            summary["video"] = vid.write_video(out, "motion", plant.model, qpos, cfg.fps, progress=progress)
        else:
            log(f"no offscreen OpenGL ({why}); skipping the video, writing everything else")
            summary["video"] = None
    out.write_text("summary.json", json_text(summary))


def summary_table(summary: dict) -> str:
    """A short human-readable table of an avatar run."""
    rms, mx = summary["rms_error_deg"], summary["max_error_deg"]
    worst = max(mx, key=mx.get)
    rows = [
        ("motion", str(summary["motion"])),
        ("DOFs / muscles", f"{summary['n_dof']} / {summary['n_muscles']}"),
        ("worst RMS tracking error", f"{max(rms.values()):.3f} deg ({max(rms, key=rms.get)})"),
        ("worst max tracking error", f"{mx[worst]:.3f} deg ({worst})"),
        ("saturated fraction", f"{summary['saturated_fraction']:.3f}"),
        ("simulated / wall", f"{summary['simulated_s']:.2f} s / {summary['wall_s']:.3f} s"),
        ("real-time factor", f"{factor_text(summary['real_time_factor'])} (the simulation alone)"),
        *([("Numba compile / cache load", f"{summary['compile_load_s']:.2f} s, before the simulation and not "
                                          "in its wall time")] if summary.get("compile_load_s") is not None else []),
        ("video", summary.get("video") or "not written"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
