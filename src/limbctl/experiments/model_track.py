"""``limbctl track --model MODEL --mot FILE.mot`` (or ``--bvh CLIP``): an OpenSim motion, or a BVH clip,
tracked by a MuJoCo muscle model on the ground (issue 19, items 3, 6 and 7).

A BVH clip comes in through the avatar's retargeting as OpenSim coordinates
(:mod:`limbctl.reference.bvh_coordinates`), its root the free root's reference, and is tracked from there
on exactly as a ``.mot`` (the ``rajagopal`` mapping unless ``--map`` says otherwise).

``config()`` gives the task, :func:`prepare` reads and checks every input (the motion, its mapping onto
the model, the force plates and their ExternalLoads; nothing simulated, nothing written: every refusal is
one line), :func:`run` tracks it with the muscle law (:class:`limbctl.control.law.MuscleLoop` on
:class:`limbctl.plants.mujoco_model.MuJoCoModel`, as ``animate --model`` does,
:mod:`limbctl.experiments.model_motion`). Around it: :mod:`limbctl.experiments.track_setup` (below this module)
holds the analysis configuration, the body's mass and the start's settling; :mod:`limbctl.experiments.track_outputs`
(above it) what is written of a run: ``summarize`` gives ``summary.json``, ``plot`` the figures and
``write_outputs`` the whole output set.

The reference. The motion becomes the model's trajectory (:mod:`limbctl.reference.opensim.trajectory`:
mapping, frames, scale, the 6 Hz zero-phase low-pass), sampled at the control period by a C2 cubic
spline of the filtered coordinates through the file's frames (not-a-knot ends), whose first and second
derivatives are the fed-forward velocity and acceleration; hinge references are clipped to the joints'
ranges (the law refuses a reference outside them; the clipping is reported).

The root. The law runs on the ground (:mod:`limbctl.control.ground`, ``MuscleLoop(..., ground=
GroundParams(residuals=...))``): the free root is tracked toward the reference's pelvis (position, and
orientation on SO(3)) through the contacts MuJoCo reports, and with ``--residuals on`` (analysis, as
OpenSim's CMC) a heavily weighted residual wrench on the root, applied and reported; with ``off``
(animation) nothing else moves the root, and the wrench the contacts could not give is reported, not
applied. A fall (the law's: the root :attr:`ModelTrackConfig.fall_drop_m` below its reference, or turned
:attr:`ModelTrackConfig.fall_turn_deg` from it) ends the run: the outputs are written up to it, ``fell``
gives its time, and the command exits 2. What the reference itself needs is reported apart
(:func:`reference_residual`): the root wrench of MuJoCo's inverse dynamics of the reference with the
force plates' loads on the feet, OpenSim's inverse-dynamics residual.

Times are the motion file's (the example trial's IK runs 0.5-4.0 s), ``--start`` counting from its first
row.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from limbctl.control.contact_points import ContactModel, PointContacts
from limbctl.control.ground import (ActuatorSet, ContactConstraint, GroundParams, ResidualBound, ResidualMode,
                                   StanceSource, with_actuators)
from limbctl.errors import LimbctlError, check_enum, check_nonnegative, check_positive
from limbctl.experiments.track_setup import (BODY_MASS_RANGE_KG, AnalysisDefaults, BodyMass, analysis_applies,
                                             analysis_defaults, plates_mass_kg, scale_mass,
                                             settle_activations, start_law, start_state)
from limbctl.loop.muscle_loop import ControlPeriod, LawParams, MuscleLoop, Weights
from limbctl.loop.record import LoopResult
from limbctl.mjlib import JNT_BALL, JNT_FREE, copy_data, free_joint
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel
from limbctl.plants.skeleton import mujoco_log_off
from limbctl.reference.lowpass import LOWPASS_HZ
from limbctl.reference.opensim.forces import SIDES, FootLoads, foot_loads, read_external_loads, read_plates
from limbctl.reference.opensim.mapping import AUTO, detect, load_mapping
from limbctl.reference.opensim.storage import read_storage
from limbctl.reference.opensim.trajectory import (FLOOR_NOT_LEVEL, MotionTrajectory, RootScale, body_positions,
                                                  feet_clearance, motion_trajectory)
from limbctl.reference.stance_ik import (LEAVES_FLOOR, FootLock, foot_plan, lock_reference, reference_stance,
                                         stance_plan)
from limbctl.reference.walk_anchor import Anchor, FootPlacement, apply, follow

FOOT_PLACEMENT_MAX = 4.0
"""Bound on :attr:`ModelTrackConfig.foot_placement` [-]: the capture point's velocity term taken up to four times."""
CHUNK_S = 0.05
"""The run advances this much simulated time per call [s]; the fall is checked between calls (and found
to the period afterwards, in the replay)."""
REPLAY_ATOL = 1e-9
"""MuJoCo's bare replay of the run's excitations must reach its final ``qpos`` to this [rad, m]."""
LOOKAHEAD_MAX_S = 0.1
"""Bound on :attr:`ModelTrackConfig.lookahead_s` [s] (CMC's time windows are 0.01-0.02 s; 0.1 s is far past
the muscles' activation time constants, 10-40 ms)."""
MUJOCO_FLOOR_WARNINGS = (FLOOR_NOT_LEVEL, LEAVES_FLOOR)
"""The reference's warnings about the shape of MuJoCo's floor (:func:`~limbctl.reference.opensim.trajectory.
motion_trajectory`'s, :func:`~limbctl.reference.stance_ik.lock_reference`'s: a pedestal smaller than the walk),
dropped with ``--contacts points``: MuJoCo's contacts are off there, the law's points take a level floor."""


@dataclass(frozen=True)
class ModelTrackConfig:
    """An OpenSim motion on a MuJoCo muscle model.

    Attributes
    ----------
    model : str
        ``myo:NAME`` or an MJCF path with a free root (:func:`limbctl.plants.mujoco_model.load_mjmodel`).
    mot : str | None
        The coordinates (``.mot``/``.sto``, OpenSim's IK result); None with ``bvh``.
    bvh : str | None
        Instead of ``mot``, a BVH clip: retargeted onto the avatar with its root and given as OpenSim's
        Rajagopal coordinates (:func:`limbctl.reference.bvh_coordinates.bvh_storage`), then tracked as a
        ``.mot`` is (its root the free root's reference; ``map``'s ``auto`` is then ``rajagopal``).
    skeleton : str | None
        With ``bvh``: the skeleton map (name or TOML file; None: detected from the joint names).
    grf, grf_loads : str | None
        The force plates (``.mot``) and OpenSim's ExternalLoads XML naming each plate's body.
    residuals : ResidualMode
    map : str
        The coordinate mapping: ``auto`` (from the file's knee convention), a shipped name or a TOML file
        (:mod:`limbctl.reference.opensim.mapping`).
    lowpass_hz : float
        Zero-phase low-pass cutoff of the coordinates [Hz] (0: off). 6 Hz: the gait convention (Winter 2009).
    scale : RootScale
        How the root's translation is scaled to the model.
    start : float
        Motion time to start at [s], from the file's first row.
    duration : float | None
        Tracked time [s] (None: to the file's end), whole control periods.
    dt : float | None
        Control period [s], a whole multiple of the model's timestep (None: the timestep).
    omega_n : float
        Closed-loop poles [rad/s].
    fps : int
        Video frames per second [1/s].
    fall_drop_m : float
        The root this far [m] below its reference along gravity has fallen
        (:attr:`limbctl.control.ground.GroundParams.fall_drop`, whose default and reason this is).
    fall_turn_deg : float
        The root turned this far [deg] from its reference has fallen (``GroundParams.fall_turn_deg``).
    ground_depth_m : float | None
        Per frame, the root's reference moved vertically so the lowest foot point is this far below the
        floor [m] (None: off; :func:`~limbctl.reference.opensim.trajectory.motion_trajectory`'s
        ``ground_depth``). Off by default: on the example walk (1-2 s, residuals on) 3 mm made the right
        foot carry load in its stance (none without), but with the root and joints held to the reference
        MuJoCo's soft contacts then press 2 body weights too much (mean residual FY -1026 N, worst leg
        coordinate 31.8 deg RMS against 8.7 off; 0 mm: 32.4 deg).
    contacts : ContactModel
        ``MUJOCO`` (default): MuJoCo's soft contacts; ``POINTS`` (analysis, with residuals on): the law's own
        contact points, as the GRF prediction of Fluit et al. 2014 (:mod:`limbctl.control.contact_points`).
    actuators : ActuatorSet
        The residual and reserve actuators' optimal forces (``NONE``, default: residuals 1 N / 1 N m, no
        reserves; ``CMC``: OpenSim CMC's gait2392 set, :func:`limbctl.control.ground.with_actuators`).
    lookahead_s : float
        Look-ahead T [s] of the joints' feedforward acceleration: the law's target is
        ``qdd_ref(t + T) + kd (qd_ref(t) - qd) + kp (q_ref(t) - q)`` (CMC's time window takes the
        reference's acceleration at t + T, Thelen & Anderson 2006; CMC's setup on this walk has 0.01 s).
        0 (default): at t. In [0, :data:`LOOKAHEAD_MAX_S`].
    body_mass_kg : float | None
        The model's total mass scaled to this [kg] (``--mass``): every body's mass and rotational inertia by
        one factor, as OpenSim's Scale tool does with its mass distribution preserved (``preserve_mass_
        distribution``; Delp et al. 2007); the muscles are not scaled. A subject's mass (OpenSim's gait2392
        example subject: 72.6 kg, ``subject01_Setup_Scale.xml``) makes the body weight the force plates
        carry the model's, so the residual is not left the difference. :attr:`BodyMass.PLATES` (``--mass
        plates``, with ``grf``): the subject's mass read from the force plates (:func:`plates_mass_kg`; the example
        walk's: 72.9 kg against the subject's 72.6). None (default): the model's own.
    residual_bound_bw : float | None
        Bound on the residual's force [body weights], per axis or on its vector (:attr:`residual_bound_shape`)
        (``--residual-bound``; :attr:`limbctl.control.ground.GroundParams.residual_bound_bw`). None (default):
        unbounded.
    residual_bound_shape : ResidualBound
        What :attr:`residual_bound_bw` bounds (``--residual-peak``; :attr:`limbctl.control.ground.GroundParams.
        residual_bound_shape`): ``AXIS`` (default) each force, ``VECTOR`` the force vector's magnitude.
    contact_capacity_bw : float | None
        ``POINTS``: each pyramid edge's force capacity [body weights] (``--contact-capacity``;
        :attr:`limbctl.control.contact_points.PointContacts.capacity_bw`). None (default): off.
    contact_smoothing : float | None
        Weight of each contact edge force's deviation from last period's [body weights^-2]
        (``--contact-smoothing``; :attr:`limbctl.control.ground.GroundParams.contact_track_weight`). None
        (default): that field's default, 100. With the capacity the load no longer jumps at a threshold, and
        10 lets it move between the feet in double support as fast as the plates' (whole example walk,
        residual bound 0.05: vertical GRF RMS 8.0 / 10.6 % of body weight against 12.8 / 13.4 % at 100 with
        capacity 0.25; 5.6 / 7.3 % at 10, 6.8 / 8.4 % at 3 with capacity 0.5).
    residual_force_vertical_n : float | None
        Optimal force of the residual's vertical force [N] (``--residual-vertical``;
        :attr:`limbctl.control.ground.GroundParams.residual_force_vertical`), over the actuator set's (``CMC``:
        200 N, ``NONE``: 1 N). None (default): the set's. With residuals on only.
    start_settle_periods : int
        Control periods of the law run from the start state, each from its pose and velocity, to settle its
        activations to the motion's first instant before the run (``--start-settle``; :func:`settle_activations`)
        [-]. 0 (default): the activations holding the start pose at rest (:func:`start_state`). Measured on the
        example walk started at 0.6 s (analysis configuration): 0 gave a start transient (the left foot 1.28 kN at
        0.62 s, each residual force at its bound) and the vertical GRF 12.5 / 17.7 % of body weight RMS, correlation
        0.905 / 0.866; 10 (20 ms at 2 ms) gave 6.3 / 6.3 %, 0.976 / 0.982, and 30 the same to 0.1 %.
    reserves_nm : float | None
        Optimal torque [N m] of a reserve actuator on each controlled joint that :attr:`actuators` gives none
        (``--reserves``; :attr:`limbctl.control.ground.GroundParams.reserve_torque`; OpenSim CMC's reserves
        have 1 N m): with ``CMC`` the trunk's, arms' and hands' on ``myo:fullbody``, with ``NONE`` every
        joint's. ``summary.json`` ``actuators`` gives each reserve's peak and RMS. None (default): none.
    adjust_com_body : str | None
        With ``grf``: the body whose mass center is moved to zero the reference's mean residual moment about the
        horizontal axes, OpenSim RRA's ``adjust_com_to_reduce_residuals`` (``--adjust-com``;
        :func:`adjust_mass_center`; RRA adjusts ``torso``). None (default): the model as loaded.
    foot_lock : FootLock
        The reference's stance feet put on the floor before the run (``--foot-lock``;
        :func:`limbctl.reference.stance_ik.lock_reference`): ``OFF`` (default) none, ``HEIGHT`` onto the floor,
        ``ON`` onto it and not sliding (a treadmill walk made the walk over ground, from the tracked start).
    contact_constraint : ContactConstraint
        ``--residuals off``: the law's contact constraint (``--contact-constraint``;
        :attr:`GroundParams.contact_constraint`).
    stance_from : StanceSource
        ``--residuals off``: which feet's contact edges the plan loads (``--stance``; :attr:`GroundParams.stance_from`):
        ``REFERENCE`` those the reference plants (:func:`limbctl.reference.stance_ik.reference_stance`).
    joint_give_weight : float or None
        ``--contact-constraint soft``: the joints' acceleration give's weight [(s^2/rad)^2]
        (:attr:`GroundParams.joint_give_weight`; None: its default).
    root_follow : float
        ``--residuals off``: the fraction [0-1] of the root's horizontal and heading error to its reference taken
        out of the reference between the run's chunks (``--root-follow``; :func:`limbctl.reference.walk_anchor.follow`;
        0: off).
    stance_land_s : float
        ``--stance reference``: a foot planned planted from this long [s] before each of its reference heel strikes
        (:func:`limbctl.reference.stance_ik.stance_plan`'s ``land_s``; 0: at the heel strike; no flag).
    root_follow_heading : bool
        With :attr:`root_follow`: the heading followed too (False: the horizontal position only; no flag).
    foot_placement : float
        ``--stance reference``: the capture-point foot placement's gain [-] (``--foot-placement``;
        :class:`limbctl.reference.walk_anchor.FootPlacement`; 0: off), up to :data:`FOOT_PLACEMENT_MAX`.
    foot_placement_turn : float
        With :attr:`foot_placement`: the swing foot turned toward the reference's heading by this fraction [0-1] of
        the root's heading error (no flag; 0: off).
    """

    model: str
    mot: str | None
    grf: str | None = None
    grf_loads: str | None = None
    residuals: ResidualMode = ResidualMode.ON
    map: str = AUTO
    lowpass_hz: float = LOWPASS_HZ
    scale: RootScale = RootScale.FLOOR
    start: float = 0.0
    duration: float | None = None
    dt: float | None = None
    omega_n: float = 20.0
    fps: int = 30
    weights: Weights = Weights.UNIFORM
    fall_drop_m: float = GroundParams.fall_drop
    fall_turn_deg: float = GroundParams.fall_turn_deg
    ground_depth_m: float | None = None
    bvh: str | None = None
    skeleton: str | None = None
    contacts: ContactModel = ContactModel.MUJOCO
    actuators: ActuatorSet = ActuatorSet.NONE
    lookahead_s: float = 0.0
    residual_bound_bw: float | None = None
    residual_bound_shape: ResidualBound = ResidualBound.AXIS
    body_mass_kg: float | BodyMass | None = None
    contact_capacity_bw: float | None = None
    contact_smoothing: float | None = None
    residual_force_vertical_n: float | None = None
    start_settle_periods: int = 0
    reserves_nm: float | None = None
    adjust_com_body: str | None = None
    foot_lock: FootLock = FootLock.OFF
    contact_constraint: ContactConstraint = ContactConstraint.NONE
    stance_from: StanceSource = StanceSource.CONTACTS
    joint_give_weight: float | None = None
    root_follow: float = 0.0
    stance_land_s: float = 0.0
    foot_placement: float = 0.0
    root_follow_heading: bool = True
    foot_placement_turn: float = 0.0

    def __post_init__(self) -> None:
        check_enum("foot_lock (--foot-lock)", self.foot_lock, FootLock)
        check_enum("contact_constraint (--contact-constraint)", self.contact_constraint, ContactConstraint)
        check_enum("stance_from (--stance)", self.stance_from, StanceSource)
        if self.joint_give_weight is not None:
            check_positive("joint_give_weight", self.joint_give_weight, "(s^2/rad)^2")
            if self.contact_constraint is not ContactConstraint.SOFT:
                raise LimbctlError("joint_give_weight is the contact constraint's (--contact-constraint soft); "
                                   f"with {self.contact_constraint.value} it would weigh nothing")
        if self.adjust_com_body is not None and not (isinstance(self.adjust_com_body, str) and self.adjust_com_body):
            raise LimbctlError(f"adjust_com_body (--adjust-com) must be a body name (or None: off), "
                               f"got {self.adjust_com_body!r}")
        if self.adjust_com_body is not None and self.grf is None:
            raise LimbctlError("--adjust-com needs --grf (the force plates the reference's residual is computed with)")
        if self.reserves_nm is not None:
            check_positive("reserves_nm (--reserves)", self.reserves_nm, "N m")
        if not (isinstance(self.start_settle_periods, int) and not isinstance(self.start_settle_periods, bool)
                and 0 <= self.start_settle_periods <= 1000):
            raise LimbctlError(f"start_settle_periods (--start-settle) must be an integer in [0, 1000], "
                               f"got {self.start_settle_periods!r}")
        if self.residual_force_vertical_n is not None:
            if not (isinstance(self.residual_force_vertical_n, (int, float))
                    and math.isfinite(self.residual_force_vertical_n) and 0.0 < self.residual_force_vertical_n <= 1e4):
                raise LimbctlError(f"residual_force_vertical_n (--residual-vertical) must be in (0, 1e4] N, "
                                   f"got {self.residual_force_vertical_n!r}")
            if self.residuals is not ResidualMode.ON:
                raise LimbctlError("--residual-vertical goes with --residuals on (with off no residual is applied)")
        if self.contact_smoothing is not None and not (isinstance(self.contact_smoothing, (int, float))
                                                       and math.isfinite(self.contact_smoothing)
                                                       and self.contact_smoothing >= 0):
            raise LimbctlError(f"contact_smoothing (--contact-smoothing) must be >= 0 body weights^-2 (0: off), "
                               f"got {self.contact_smoothing!r}")
        if self.contact_capacity_bw is not None and self.contacts is not ContactModel.POINTS:
            raise LimbctlError("--contact-capacity goes with --contacts points (the law's own contact points)")
        if self.contact_capacity_bw is not None:
            try:
                PointContacts(capacity_bw=self.contact_capacity_bw)  # its range, one line
            except LimbctlError as e:
                raise LimbctlError(f"--contact-capacity: {e}") from None
        if self.body_mass_kg is BodyMass.PLATES and self.grf is None:
            raise LimbctlError("--mass plates needs --grf (the force plates whose mean vertical force is the weight)")
        if (self.body_mass_kg is not None and self.body_mass_kg is not BodyMass.PLATES
                and not (isinstance(self.body_mass_kg, (int, float)) and not isinstance(self.body_mass_kg, bool)
                         and BODY_MASS_RANGE_KG[0] <= self.body_mass_kg <= BODY_MASS_RANGE_KG[1])):
            raise LimbctlError(f"body_mass_kg (--mass) must be in [{BODY_MASS_RANGE_KG[0]:g}, "
                               f"{BODY_MASS_RANGE_KG[1]:g}] kg, got {self.body_mass_kg!r}")
        check_enum("residual_bound_shape (--residual-peak)", self.residual_bound_shape, ResidualBound)
        if self.residual_bound_shape is not ResidualBound.AXIS and self.residuals is not ResidualMode.ON:
            raise LimbctlError("--residual-peak goes with --residuals on (with off no residual is applied)")
        if self.residual_bound_bw is not None:
            if self.residuals is not ResidualMode.ON:
                raise LimbctlError("--residual-bound goes with --residuals on (with off no residual is applied)")
            check_positive("residual_bound_bw (--residual-bound)", self.residual_bound_bw, "body weights")
        if not (isinstance(self.lookahead_s, (int, float)) and 0.0 <= self.lookahead_s <= LOOKAHEAD_MAX_S):
            raise LimbctlError(f"lookahead_s (--lookahead) must be in [0, {LOOKAHEAD_MAX_S:g}] s, got {self.lookahead_s!r}")
        check_enum("actuators", self.actuators, ActuatorSet)
        check_enum("contacts", self.contacts, ContactModel)
        if self.contacts is ContactModel.POINTS and self.residuals is not ResidualMode.ON:
            raise LimbctlError("--contacts points is the analysis mode: it needs --residuals on (with off the "
                               "contacts are MuJoCo's)")
        if (self.mot is None) == (self.bvh is None):
            raise LimbctlError("give one motion: --mot FILE.mot or --bvh CLIP (not both, not neither)")
        if self.skeleton is not None and self.bvh is None:
            raise LimbctlError("--skeleton goes with --bvh; an OpenSim motion's mapping is --map")
        if self.bvh is not None and self.scale is RootScale.HEIGHT:
            raise LimbctlError("--scale height needs the source's standing pelvis height, which a BVH clip does not "
                               "give (the mapping's is Rajagopal's model's); use --scale floor or none")
        if self.bvh is not None and self.grf is not None:
            raise LimbctlError("--grf goes with --mot (force plates recorded with an OpenSim motion), not --bvh")
        check_nonnegative("start", self.start, "s")
        check_nonnegative("lowpass_hz", self.lowpass_hz, "Hz")
        if self.duration is not None:
            check_positive("duration", self.duration, "s")
        if self.dt is not None:
            check_positive("dt", self.dt, "s")
        check_positive("omega_n", self.omega_n, "rad/s")
        check_positive("fall_drop_m", self.fall_drop_m, "m")
        check_positive("fall_turn_deg", self.fall_turn_deg, "deg")
        if self.grf_loads is not None and self.grf is None:
            raise LimbctlError("--grf-loads needs --grf (the force plates it assigns)")
        if not isinstance(self.fps, int) or isinstance(self.fps, bool) or self.fps < 1:
            raise LimbctlError(f"fps must be a positive integer [1/s], got {self.fps!r}")
        for name, flag, none in (("contact_constraint", "--contact-constraint", ContactConstraint.NONE),
                                 ("stance_from", "--stance", StanceSource.CONTACTS)):
            if getattr(self, name) is not none and (self.residuals is not ResidualMode.OFF
                                                    or self.contacts is not ContactModel.MUJOCO):
                raise LimbctlError(f"{flag} {getattr(self, name).value} goes with --residuals off (MuJoCo's contacts "
                                   "under the law; with on the residual holds the root)")
        for name, flag, hi in (("root_follow", "--root-follow", 1.0), ("foot_placement", "--foot-placement",
                                                                         FOOT_PLACEMENT_MAX)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v <= hi):
                raise LimbctlError(f"{name} ({flag}) must be a gain in [0, {hi:g}] (0: off), got {v!r}")
            if v > 0 and (self.residuals is not ResidualMode.OFF or self.contacts is not ContactModel.MUJOCO):
                raise LimbctlError(f"{flag} goes with --residuals off (MuJoCo's contacts moving the root; with on "
                                   "the residual holds it to its reference)")
        if not (isinstance(self.foot_placement_turn, (int, float)) and not isinstance(self.foot_placement_turn, bool)
                and 0.0 <= self.foot_placement_turn <= 1.0):
            raise LimbctlError(f"foot_placement_turn must be a gain in [0, 1] (0: off), "
                               f"got {self.foot_placement_turn!r}")
        if self.foot_placement_turn > 0 and self.foot_placement == 0:
            raise LimbctlError("foot_placement_turn turns the placed swing foot: it needs foot_placement "
                               "(--foot-placement) > 0")
        if not isinstance(self.root_follow_heading, bool):
            raise LimbctlError(f"root_follow_heading must be True or False, got {self.root_follow_heading!r}")
        if not self.root_follow_heading and self.root_follow == 0:
            raise LimbctlError("root_follow_heading=False limits --root-follow to the position: it needs "
                               "root_follow (--root-follow) > 0")
        if not (isinstance(self.stance_land_s, (int, float)) and not isinstance(self.stance_land_s, bool)
                and 0.0 <= self.stance_land_s <= 0.2):
            raise LimbctlError(f"stance_land_s must be in [0, 0.2] s, got {self.stance_land_s!r}")
        if self.stance_land_s > 0 and self.stance_from is not StanceSource.REFERENCE:
            raise LimbctlError("stance_land_s plans the reference's stance early: it needs --stance reference")
        if self.foot_placement > 0 and self.stance_from is not StanceSource.REFERENCE:
            raise LimbctlError("--foot-placement plans each swing from the reference's stance: it needs --stance "
                               "reference")


def config(model: str, mot: str | None, **overrides) -> ModelTrackConfig:
    """The task of ``track --model MODEL --mot MOT`` (``mot`` None and ``bvh=CLIP``: ``--bvh CLIP``)."""
    return ModelTrackConfig(model, mot, **overrides)


def analysis_config(model: str, mot: str | None, **overrides) -> ModelTrackConfig:
    """:func:`config` with the model's analysis configuration (:func:`analysis_defaults`) for each of its fields
    ``overrides`` does not give, where :func:`analysis_applies` (residuals on, the default, with ``mot``);
    otherwise exactly :func:`config`."""
    if analysis_applies(mot, overrides.get("residuals", ResidualMode.ON), overrides.get("contacts")):
        a = analysis_defaults(model, overrides.get("grf"))
        for k in AnalysisDefaults.__dataclass_fields__:
            overrides.setdefault(k, getattr(a, k))
    return config(model, mot, **overrides)


@dataclass(frozen=True)
class Prepared:
    """Every input read and checked (:func:`prepare`); nothing simulated.

    Attributes
    ----------
    mj : mujoco.MjModel
    model : MuJoCoModel
        Controlling every muscle-crossed hinge and slide.
    trajectory : MotionTrajectory
    loads : FootLoads | None
        The plates per foot, in the world frame (with ``--grf``).
    t0 : float
        Motion time of the first period [s].
    n : int
        Periods tracked.
    dt : float
        Control period [s].
    period : ControlPeriod
        The loop's period, checked (a whole multiple of the timestep, stable).
    mapping_choice : str
        Which mapping and why.
    com_adjustment : dict | None
        With :attr:`ModelTrackConfig.adjust_com_body`: :func:`adjust_mass_center`'s report.
    retarget : dict | None
        With ``bvh``: the clip's retarget (:attr:`limbctl.reference.bvh_coordinates.BvhCoordinates.report`).
    table : ndarray ``(n+1, 3, n_c)``
        The law's reference rows (q*, qd*, qdd*) at ``t0 + k dt``.
    qpos_ref : ndarray ``(n+1, nq)``
        The reference's every coordinate there (the root's quaternion normalized).
    root_pos, root_quat, root_vel, root_acc : ndarray ``(n+1, 3 | 4 | 6 | 6)``
        The free root's reference there: position [m, world], orientation (w, x, y, z), velocity and
        acceleration (linear in the world frame, angular in the root's frame, as MuJoCo's ``qvel``).
    clipped : dict
        Controlled joints whose reference was clipped to the range: the largest excess [deg] and fraction.
    stance : ndarray ``(F, S)`` bool or None
        With :attr:`ModelTrackConfig.stance_from` ``REFERENCE``: the reference's stance per frame of ``trajectory``
        and foot (its ``feet``' order; :func:`~limbctl.reference.stance_ik.reference_stance`).
    load_s : float
        Wall time of reading and preparing [s].
    """

    mj: mujoco.MjModel
    model: MuJoCoModel
    trajectory: MotionTrajectory
    loads: FootLoads | None
    t0: float
    n: int
    dt: float
    period: ControlPeriod
    mapping_choice: str
    table: np.ndarray
    qpos_ref: np.ndarray
    root_pos: np.ndarray
    root_quat: np.ndarray
    root_vel: np.ndarray
    root_acc: np.ndarray
    clipped: dict
    load_s: float
    warnings: list = field(default_factory=list)
    retarget: dict | None = None
    com_adjustment: dict | None = None
    stance: np.ndarray | None = None


def _spline(t: np.ndarray, x: np.ndarray):
    from scipy.interpolate import CubicSpline

    return CubicSpline(t, x, axis=0, bc_type="not-a-knot")


def prepare(cfg: ModelTrackConfig) -> Prepared:
    """Read and check the inputs of ``cfg`` (one-line :class:`LimbctlError` on anything wrong)."""
    t_load = time.perf_counter()
    mj = load_mjmodel(cfg.model)  # a bad --model is refused before the motion is read
    plates = None
    mass = cfg.body_mass_kg
    if mass is BodyMass.PLATES:  # --mass plates: the plates read first
        plates = read_plates(read_storage(cfg.grf, "--grf"))
        mass = plates_mass_kg(plates, float(np.linalg.norm(mj.opt.gravity)), cfg.grf)
    scale_mass(mj, mass)  # --mass: the subject's, before anything reads the bodies
    if cfg.adjust_com_body is not None and mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, cfg.adjust_com_body) <= 0:
        raise LimbctlError(f"--adjust-com: the model has no body {cfg.adjust_com_body!r} (RRA adjusts the torso's "
                           "mass center)")
    retarget = None
    if cfg.bvh is not None:
        from limbctl.reference.bvh_coordinates import MAPPING, bvh_storage

        bc = bvh_storage(cfg.bvh, cfg.skeleton)
        st, retarget = bc.storage, bc.report
    else:
        st = read_storage(cfg.mot, "--mot", coordinates=True)
    if cfg.map == AUTO and cfg.bvh is not None:
        mapping = load_mapping(MAPPING)
        choice = f"{MAPPING} (auto: a BVH clip is retargeted to Rajagopal's coordinates)"
    elif cfg.map == AUTO:
        name, why = detect(st.columns, st.column, st.in_degrees)
        mapping, choice = load_mapping(name), f"{name} (auto: {why})"
    else:
        mapping = load_mapping(cfg.map)
        choice = f"{mapping.name} (--map {cfg.map})"
    if not mapping.rotation:
        raise LimbctlError(f"--map {cfg.map}: the mapping names no root coordinates ([root] rotation and "
                           "translation): track needs the pelvis's six")
    model = MuJoCoModel.from_mjmodel(mj, source=cfg.model)
    tr = motion_trajectory(st, mj, mapping, cfg.lowpass_hz, cfg.scale, ground_depth=cfg.ground_depth_m)
    loads = None
    if cfg.grf is not None:
        if plates is None:
            plates = read_plates(read_storage(cfg.grf, "--grf"))
        side_of_body = {mj.body(int(ids[0])).name: s for s, ids in tr.feet.items()}
        if cfg.grf_loads is not None:
            loads = foot_loads(plates, tr.ground, tr.time, None, read_external_loads(cfg.grf_loads),
                               side_of_body, cfg.grf_loads)
        else:
            fc = feet_clearance(mj, tr)
            loads = foot_loads(plates, tr.ground, tr.time, {s: fc[s][1] for s in fc})
    stance = None
    if cfg.stance_from is StanceSource.REFERENCE:  # the feet the reference plants, for the law's stance set
        stance = reference_stance(mj, tr, loads)
    if cfg.foot_lock is not FootLock.OFF:  # the stance feet on the floor (reference/stance_ik.py)
        tr, loads = lock_reference(mj, tr, loads, cfg.foot_lock, cfg.lowpass_hz, float(tr.time[0] + cfg.start))
    if cfg.contacts is ContactModel.POINTS:  # MuJoCo's floor is not used: its warnings do not apply
        tr = replace(tr, report={**tr.report, "warnings": [w for w in tr.report["warnings"]
                                                           if not any(s in w for s in MUJOCO_FLOOR_WARNINGS)]})
    dt = cfg.dt if cfg.dt is not None else model.timestep
    period = ControlPeriod.of(model, LawParams(omega_n=cfg.omega_n, dt=dt, weights=cfg.weights))  # one line if bad
    span = float(tr.time[-1] - tr.time[0])
    if cfg.start >= span:
        raise LimbctlError(f"--start ({cfg.start:g} s) must be before the motion's end ({span:g} s after its first "
                           f"row, {tr.time[0]:g}-{tr.time[-1]:g} s)")
    duration = span - cfg.start if cfg.duration is None else cfg.duration
    if cfg.start + duration > span + 1e-9:
        raise LimbctlError(f"--start + --duration ({cfg.start + duration:g} s) must be within the motion's "
                           f"{span:g} s")
    n = int(math.floor(duration / dt + 1e-9))
    if n < 1:
        raise LimbctlError(f"--duration ({duration:g} s) must be at least one control period ({dt:g} s)")
    t0 = float(tr.time[0] + cfg.start)
    ts = t0 + dt * np.arange(n + 1)
    ts[-1] = min(ts[-1], float(tr.time[-1]))
    sp = _spline(tr.time, tr.qpos)
    qpos_ref = sp(ts)
    for j in range(mj.njnt):
        if mj.jnt_type[j] in (JNT_FREE, JNT_BALL):
            a = mj.jnt_qposadr[j] + (3 if mj.jnt_type[j] == JNT_FREE else 0)
            qpos_ref[:, a:a + 4] /= np.linalg.norm(qpos_ref[:, a:a + 4], axis=1, keepdims=True)
    fj = free_joint(mj)
    ra, rv = int(mj.jnt_qposadr[fj]), int(mj.jnt_dofadr[fj])
    lin = sp(ts, 1)[:, ra:ra + 3], sp(ts, 2)[:, ra:ra + 3]
    spw = _spline(tr.time, tr.qvel[:, rv + 3:rv + 6])  # the angular velocity (root frame) and its rate
    root_vel = np.column_stack([lin[0], spw(ts)])
    root_acc = np.column_stack([lin[1], spw(ts, 1)])
    adr = np.asarray(model.controlled_qpos)
    t_ff = np.minimum(ts + cfg.lookahead_s, float(tr.time[-1]))
    # the joints' feedforward acceleration from t + T (CMC's time window; T = 0: at t), held at the end
    q, qd, qdd = model.controlled_positions(qpos_ref), sp(ts, 1)[:, adr], sp(t_ff, 2)[:, adr]
    for c in model.ball_row:  # a ball: its rotation vector, its angular velocity (child frame) and rate
        dof = int(model.controlled[c])
        spb = _spline(tr.time, tr.qvel[:, dof:dof + 3])
        qd[:, c:c + 3], qdd[:, c:c + 3] = spb(ts), spb(t_ff, 1)
    lo, hi = np.asarray(model.controlled_range, float).T
    clipped = {}
    beyond = np.maximum(lo - q, q - hi)
    for i in np.nonzero(beyond.max(axis=0) > 0)[0]:
        clipped[model.dof_names[i]] = {"max_beyond_deg": float(np.degrees(beyond[:, i].max())),
                                       "fraction": float(np.mean(beyond[:, i] > 0))}
    q = np.clip(q, lo, hi)  # a ball's rows are unlimited here (its cone is MuJoCo's): its quaternion stays
    scalar = np.ones(model.n_c, bool)
    for c in model.ball_row:
        scalar[c:c + 3] = False
    qpos_ref[:, adr[scalar]] = q[:, scalar]
    table = np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))
    warnings = list(tr.report["warnings"])
    if clipped:
        jn = max(clipped, key=lambda k: clipped[k]["max_beyond_deg"])
        warnings.append(f"the reference of {len(clipped)} joint(s) was clipped to the model's range, most {jn} "
                        f"({clipped[jn]['max_beyond_deg']:.3g} deg beyond in {100 * clipped[jn]['fraction']:.0f} % "
                        "of periods)")
    if cfg.grf is not None:
        if plates.time[-1] <= t0 or plates.time[0] >= ts[-1]:
            raise LimbctlError(f"--grf {cfg.grf}: its times ({plates.time[0]:g}-{plates.time[-1]:g} s) do not overlap "
                               f"the tracked motion's ({t0:g}-{ts[-1]:g} s)")
        if plates.time[0] > t0 or plates.time[-1] < ts[-1]:
            lo_, hi_ = max(plates.time[0], t0), min(plates.time[-1], ts[-1])
            warnings.append(f"the force plates cover {lo_:.4g}-{hi_:.4g} s "
                            f"of the tracked {t0:.4g}-{ts[-1]:.4g} s: the GRF comparison is over that overlap")
    p = Prepared(mj, model, tr, loads, t0, n, dt, period, choice, table, qpos_ref, qpos_ref[:, ra:ra + 3].copy(),
                 qpos_ref[:, ra + 3:ra + 7].copy(), root_vel, root_acc, clipped, time.perf_counter() - t_load,
                 warnings, retarget, stance=stance)
    if cfg.adjust_com_body is not None:
        p = replace(p, com_adjustment=adjust_mass_center(p, cfg.adjust_com_body))
    return p


COM_PROBE_M = 0.01
"""The mass-center shift [m] :func:`adjust_mass_center` probes the residual's slope with (the mean moment is
linear in the shift but for terms of its square times the body's angular velocity, ~1e-4 of it here)."""


def _mean_reference_moment(p: Prepared, tt: np.ndarray, fr, ptr, tqr, qv, qa) -> np.ndarray:
    k = np.rint((tt - p.t0) / p.dt).astype(int)
    return reference_residual(p, tt, p.qpos_ref[k], qv, qa, fr, ptr, tqr)[1].mean(axis=0)


def adjust_mass_center(p: Prepared, body: str) -> dict:
    """OpenSim RRA's mass-center adjustment (``adjust_com_to_reduce_residuals``, on ``torso`` in OpenSim's
    gait setups; Delp et al. 2007, IEEE TBME 54:1940; CMC's figures are on RRA's adjusted model): the body
    ``body``'s mass center moved, in place in ``p.mj`` (``body_ipos``, then ``mj_setConst``), along the two
    axes of its frame most horizontal at the reference's mean pose, by the shift that zeroes the mean of the
    reference's inverse-dynamics residual moment (:func:`reference_residual`, the plates on the feet) about
    the two horizontal world axes over the plates' time (gravity on the body's mass then gives that mean
    moment; the vertical one no shift changes). The shift is solved from the moment's slope, probed by
    :data:`COM_PROBE_M`, and the result re-measured. Returns the report: the shift [m] in the body's frame,
    the mean moments before and after [N m, world]."""
    m = p.mj
    b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
    if b <= 0 or p.loads is None:
        raise LimbctlError(f"--adjust-com: needs a body of the model ({body!r} is not) and the force plates")
    tt = p.t0 + p.dt * np.arange(p.n + 1)
    tt = tt[(tt >= p.loads.time[0]) & (tt <= p.loads.time[-1])]
    if tt.size < 2:
        raise LimbctlError("--adjust-com: the force plates do not cover the tracked time")
    fr, ptr, tqr, _ = plates_at(p.loads, tt)
    qv, qa = p.trajectory.rates_at(tt)
    d = mujoco.MjData(m)
    k = np.rint((tt - p.t0) / p.dt).astype(int)
    R = np.zeros((3, 3))
    for q in p.qpos_ref[k]:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        R += d.xmat[b].reshape(3, 3)
    up = (R / k.size)[2]  # the world's up in the body's frame, on average
    axes = [int(i) for i in np.argsort(np.abs(up))[:2]]  # the body axes most horizontal
    ipos0 = m.body_ipos[b].copy()
    before = _mean_reference_moment(p, tt, fr, ptr, tqr, qv, qa)
    G = np.zeros((2, 2))
    for j, a in enumerate(axes):
        m.body_ipos[b] = ipos0
        m.body_ipos[b, a] += COM_PROBE_M
        G[:, j] = (_mean_reference_moment(p, tt, fr, ptr, tqr, qv, qa)[:2] - before[:2]) / COM_PROBE_M
    shift = np.zeros(3)
    if abs(np.linalg.det(G)) < 1e-12 * max(1.0, float(np.abs(G).max()) ** 2):
        raise LimbctlError(f"--adjust-com {body}: moving its mass center does not change the reference's mean "
                           "horizontal moments (pick a body the stance carries, as RRA's torso)")
    shift[axes] = np.linalg.solve(G, -before[:2])
    m.body_ipos[b] = ipos0 + shift
    mujoco.mj_setConst(m, mujoco.MjData(m))
    after = _mean_reference_moment(p, tt, fr, ptr, tqr, qv, qa)
    return {"what": "OpenSim RRA's mass-center adjustment: the body's mass center moved to zero the mean of the "
                    "reference's inverse-dynamics residual moment about the horizontal axes (the plates on the feet)",
            "body": body, "shift_m": shift.tolist(), "frame": f"{body}'s", "t_s": [float(tt[0]), float(tt[-1])],
            "mean_moment_before_Nm": before.tolist(), "mean_moment_after_Nm": after.tolist(),
            "moment_frame": "MuJoCo world (z up), about the root's origin"}


@dataclass(frozen=True)
class TrackRun:
    """A run of :func:`run`.

    Attributes
    ----------
    result : LoopResult
        The law's record (times from 0; motion time ``prepared.t0 + t``), up to the fall.
    prepared : Prepared
    qpos : ndarray ``(K, nq)``
        Every coordinate at each recorded period (MuJoCo's bare replay of the excitations).
    contact_force : ndarray ``(K, S, 3)``
        The floor's force on each foot [N], world frame (MuJoCo's contacts, the replay's last substep).
    fell : float | None
        Motion time of the fall [s], or None.
    fall_cause : str | None
    compile_s : float
        Numba compiling the kernels or loading its cache [s].
    """

    result: LoopResult
    prepared: Prepared
    qpos: np.ndarray
    contact_force: np.ndarray
    fell: float | None
    fall_cause: str | None
    compile_s: float
    anchors: list = field(default_factory=list)
    placements: list = field(default_factory=list)


def foot_contact_force(m: mujoco.MjModel, d: mujoco.MjData, foot_of_body: np.ndarray) -> np.ndarray:
    """The force ``(S, 3)`` [N, world] that static geoms (the floor) exert on each foot through ``d``'s
    contacts. ``foot_of_body`` ``(nbody,)``: a body's foot index, -1 for none."""
    out = np.zeros((len(SIDES), 3))
    f6 = np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
        if b1 == 0 and foot_of_body[b2] >= 0:
            s, sign = foot_of_body[b2], 1.0  # the force on geom2, along the normal from geom1 to geom2
        elif b2 == 0 and foot_of_body[b1] >= 0:
            s, sign = foot_of_body[b1], -1.0
        else:
            continue
        mujoco.mj_contactForce(m, d, i, f6)
        out[s] += sign * (c.frame.reshape(3, 3).T @ f6[:3])
    return out


def run(cfg: ModelTrackConfig, prepared: Prepared | None = None, progress: bool = False) -> TrackRun:
    """Track ``cfg``'s motion; stops at a fall (module docstring). MuJoCo's log is off meanwhile."""
    p = prepare(cfg) if prepared is None else prepared
    with mujoco_log_off():
        return _run(cfg, p, progress)


def floor_velocity(p: Prepared, band: float = PointContacts.height) -> tuple:
    """The floor's velocity under the reference's stance foot, world frame [m/s]: per frame the lower foot
    (its lowest collision point within ``band`` [m] of the floor), the median over those frames of its
    body's horizontal velocity (central differences), vertical 0. A walk over ground gives ~0; a treadmill
    walk its belt (OpenSim's example walk, centred on the model: 1.01 m/s backward, along +y on
    ``myo:legs``). The law's contact points take their speed threshold relative to it."""
    tr = p.trajectory
    fc = feet_clearance(p.mj, tr)
    sides = list(tr.feet)
    h = np.stack([fc[s][0] for s in sides])
    lower = np.argmin(h, axis=0)
    vel = []
    for i, s in enumerate(sides):
        pos = body_positions(p.mj, tr.qpos, [int(tr.feet[s][0])])[:, 0]
        v = np.gradient(pos, tr.time, axis=0)
        pick = (lower == i) & (h[i] <= band)
        vel.append(v[pick])
    v = np.concatenate(vel)
    if v.shape[0] == 0:
        return (0.0, 0.0, 0.0)
    med = np.median(v[:, :2], axis=0)
    return (float(med[0]), float(med[1]), 0.0)


def make_loop(cfg: ModelTrackConfig, p: Prepared) -> MuscleLoop:
    """The law on the ground for ``cfg``: :class:`MuscleLoop` with :func:`ground_params`."""
    params = LawParams(omega_n=cfg.omega_n, dt=p.dt, weights=cfg.weights)
    return MuscleLoop(p.model, params, p.period, ground=ground_params(cfg, p))


def ground_params(cfg: ModelTrackConfig, p: Prepared) -> GroundParams:
    """The law's :class:`GroundParams` for ``cfg`` on the prepared motion ``p``: residuals, fall limits, contacts
    (``POINTS``: the floor's velocity under the stance foot, :func:`floor_velocity`, and the points' capacity), the
    residual's bound, the residual and reserve optimal forces of ``cfg.actuators`` (:func:`with_actuators`),
    ``cfg.reserves_nm`` on each controlled joint that set leaves without a reserve, the vertical residual's
    ``cfg.residual_force_vertical_n`` and the contact smoothing: what :func:`make_loop` builds the law with and
    :func:`limbctl.experiments.track_outputs.actuators_summary` reports."""
    points = PointContacts()
    if cfg.contacts is ContactModel.POINTS:
        points = PointContacts(floor_velocity=floor_velocity(p), capacity_bw=cfg.contact_capacity_bw)
    ground = GroundParams(residuals=cfg.residuals, fall_drop=cfg.fall_drop_m, fall_turn_deg=cfg.fall_turn_deg,
                          contacts=cfg.contacts, points=points, residual_bound_bw=cfg.residual_bound_bw,
                          residual_bound_shape=cfg.residual_bound_shape, contact_constraint=cfg.contact_constraint,
                          stance_from=cfg.stance_from)
    ground = with_actuators(ground, cfg.actuators, p.model.controlled_names)
    if cfg.reserves_nm is not None:
        ground = replace(ground, reserve_torque=float(cfg.reserves_nm))
    if cfg.residual_force_vertical_n is not None:
        ground = replace(ground, residual_force_vertical=float(cfg.residual_force_vertical_n))
    if cfg.contact_smoothing is not None:
        ground = replace(ground, contact_track_weight=float(cfg.contact_smoothing))
    if cfg.joint_give_weight is not None and cfg.contact_constraint is ContactConstraint.SOFT:
        ground = replace(ground, joint_give_weight=float(cfg.joint_give_weight))
    return ground


def _run(cfg: ModelTrackConfig, p: Prepared, progress: bool) -> TrackRun:
    from tqdm import tqdm

    from limbctl.loop.precompile import warm_mujoco_law

    m = p.mj
    t_c = time.perf_counter()
    warm_mujoco_law()
    loop = make_loop(cfg, p)
    rows = loop.root_reference_rows(p.root_pos, p.root_quat, p.root_vel, p.root_acc)
    start = start_state(p, loop)
    warm = loop.start(d=copy_data(m, start), hold_start=False)
    loop.advance(warm, p.table[:1], final=True, check=False, root_ref=rows[:1])  # compiles, or loads the cache
    compile_s = time.perf_counter() - t_c
    start, history = settle_activations(loop, start, p.table[:1], rows[:1], cfg.start_settle_periods)
    state = start_law(loop, copy_data(m, start), history)
    if p.stance is not None and loop.ground.stance_from is StanceSource.REFERENCE:  # the feet the reference plants
        plan, geom_foot = foot_plan(m, p.trajectory, p.stance, p.t0 + p.dt * np.arange(p.n + 1),
                                    loop.ground.stance_lead_s, cfg.stance_land_s)
        loop.set_foot_plan(state, plan, p.dt, geom_foot)
    chunk = max(1, int(round(CHUNK_S / p.dt)))
    chunks, k, starts = [], 0, []
    anchor, anchors = Anchor(), []
    ra = loop.root.qpos
    table, placement = p.table, None
    if cfg.foot_placement > 0 and p.stance is not None:  # capture-point foot placement (reference/walk_anchor.py)
        table = p.table.copy()
        ts = p.t0 + p.dt * np.arange(p.n + 1)
        placement = FootPlacement(m, p.qpos_ref, p.dt, stance_plan(p.trajectory.time, p.stance, ts, 0.0) > 0.5,
                                  [p.trajectory.feet[s] for s in p.trajectory.feet], p.model.controlled,
                                  np.asarray(p.model.controlled_range, float), table,
                                  int(m.jnt_bodyid[free_joint(m)]), gain=cfg.foot_placement,
                                  heading_gain=cfg.foot_placement_turn)
    with tqdm(total=p.n, disable=not progress, unit="period", desc="track", leave=False) as bar:
        while k <= p.n:
            last = k + chunk > p.n
            stop = p.n + 1 if last else k + chunk
            starts.append(copy_data(m, state.data))  # the replay starts each chunk from the run's own state
            rr = rows[k:stop]
            if cfg.root_follow > 0:  # the reference's path moved toward the body (reference/walk_anchor.py)
                anchor = follow(anchor, rows[k], state.data.qpos[ra:ra + 7], cfg.root_follow,
                                cfg.root_follow_heading)
                anchors.append((p.t0 + k * p.dt, anchor))
                rr = apply(rr, anchor)
            if placement is not None:
                placement.step(k, state.data, anchor)
            c = loop.advance(state, table[k:stop], final=last, check=False, root_ref=rr)
            chunks.append(c)
            k += len(c)
            bar.update(len(c) - (1 if last else 0))
            if state.fell is not None or last:
                break
    res = LoopResult.concatenate(chunks)
    qpos, cf = _replay(loop, starts, [len(c) for c in chunks], res, cfg.residuals,
                       [p.trajectory.feet[s] for s in SIDES], ended=state.fell is None)
    if state.fell is None and np.abs(qpos[-1] - state.data.qpos).max() > REPLAY_ATOL:
        raise RuntimeError("the bare replay did not reach the run's final state")
    fell = None if state.fell is None else p.t0 + float(state.fell)
    cause = None
    if fell is not None:
        drop = float(p.root_pos[min(len(res), p.n), 2] - state.data.qpos[loop.root.qpos + 2])
        q, qr = state.data.qpos[loop.root.qpos + 3:loop.root.qpos + 7], p.root_quat[min(len(res), p.n)]
        if anchors:  # the fall's check is against the anchored reference (its heading the body's)
            qr = apply(rows[min(len(res), p.n)][None], anchor)[0, 3:7]
        turn = math.degrees(2 * math.acos(min(1.0, abs(float(q @ qr)) / np.linalg.norm(q))))
        cause = (f"the root {loop.root.name!r} was {100 * drop:.3g} cm below its reference and turned {turn:.3g} deg "
                 f"from it (limits {100 * cfg.fall_drop_m:g} cm, {cfg.fall_turn_deg:g} deg)")
        if anchors:
            r0 = p.root_pos[min(len(res), p.n), :2]
            cause += (f"; its reference re-anchored by {math.degrees(anchor.yaw):.3g} deg of heading and "
                      f"{100 * np.linalg.norm(anchor.point(r0) - r0):.3g} cm")
    return TrackRun(res, p, qpos, cf, fell, cause, compile_s, anchors, [] if placement is None else placement.log)


def _replay(loop: MuscleLoop, starts: list, lengths: list, res: LoopResult, residuals: ResidualMode, feet,
            ended: bool):
    """MuJoCo's bare ``mj_step`` under the run's excitations (and, ``ON``, its residual on the root): every
    coordinate ``(K, nq)`` and the floor's force on each foot ``(K, S, 3)`` per period (the contacts of the
    period's last step). Each chunk of the run (``lengths``, the periods of each :meth:`MuscleLoop.advance`)
    is replayed from the run's own state at its start (``starts``, residual taken off as the chunk ends it),
    and must reach the next one to :data:`REPLAY_ATOL`: replayed from the first state alone, a whole walk on contacts amplified one ulp
    past 1e-9 within seconds and then drifted chaotically (its summary came out as nonsense, so it was
    refused). ``feet``: each foot's body indices, in :data:`SIDES`' order; ``ended``: the record's last row
    is the run's end instant (not stepped). The residual goes into ``qfrc_applied`` as
    :meth:`MuscleLoop.advance` puts it there, to the bit: each period adds its change from the one before,
    and each chunk ends by taking it off (``x + (w - x)`` is not always ``w`` in floating point)."""
    m = loop.model.mjmodel
    K = len(res)
    qpos = np.empty((K, m.nq))
    cf = np.zeros((K, len(SIDES), 3))
    foot_of_body = -np.ones(m.nbody, dtype=int)
    rdof = loop.root.dof
    return_rows = K - 1 if ended else K
    for s, ids in enumerate(feet):
        foot_of_body[ids] = s
    on = residuals is ResidualMode.ON and res.root_wrench is not None
    pts = res.contact_qfrc is not None  # the law's contact points: their force is the record's, applied as the run did
    res_on = res.reserve is not None  # the reserve torques (GroundParams.reserve_torques), as the run applied them
    ctl = loop.model.controlled
    if pts:
        point_foot = foot_of_body[loop.points.body]
        for s in range(len(SIDES)):
            cf[:, s] = res.contact_point_force[:, point_foot == s].sum(axis=1)
    k0 = 0
    for c, (snap, n) in enumerate(zip(starts, lengths)):
        if c > 0 and np.abs(r.qpos - snap.qpos).max() > REPLAY_ATOL:
            raise RuntimeError(f"the bare replay did not reach the run's state at t = {k0 * loop.dt:.4g} s")
        r = copy_data(m, snap)
        applied = np.zeros(6)
        for kk in range(k0, k0 + n):
            qpos[kk] = r.qpos
            if not pts:
                cf[kk] = foot_contact_force(m, r, foot_of_body)
            if kk == return_rows:
                break
            r.ctrl[:] = res.excitation[kk]
            if pts:  # as the run: 0, the residual on the root, then J^T f on top
                r.qfrc_applied[:] = 0.0
                if on:
                    r.qfrc_applied[rdof:rdof + 6] = res.root_wrench[kk]
                if res_on:  # the reserves on the controlled DOFs, set as the law sets them
                    r.qfrc_applied[ctl] = 0.0 + res.reserve[kk]
                r.qfrc_applied += res.contact_qfrc[kk]
            else:
                if on:
                    r.qfrc_applied[rdof:rdof + 6] += res.root_wrench[kk] - applied
                    applied[:] = res.root_wrench[kk]
                if res_on:
                    r.qfrc_applied[ctl] = 0.0 + res.reserve[kk]
            for _ in range(loop.n_sub):
                mujoco.mj_step(m, r)
        k0 += n
    return qpos, cf



def plates_at(loads: FootLoads, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plates' force, point and torque per foot ``(S, K, 3)`` at the motion times ``t`` ``(K,)``
    (linear interpolation; a point where a foot carries nothing is NaN) and which times they cover ``(K,)``."""
    inside = (t >= loads.time[0]) & (t <= loads.time[-1])

    def at(x):
        return np.stack([np.column_stack([np.interp(t, loads.time, x[s, :, c]) for c in range(3)])
                         for s in range(x.shape[0])])

    return at(loads.force), at(np.where(np.isfinite(loads.point), loads.point, np.nan)), at(loads.torque), inside


def reference_residual(p: Prepared, t: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, qacc: np.ndarray,
                       force: np.ndarray, point: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenSim's inverse-dynamics residual of the reference: the root wrench MuJoCo's inverse dynamics
    (``mj_inverse``, constraints off: the joints' own forces are not the root's) needs, at each row, beyond
    the plates' loads on the feet (``mj_applyFT`` at their centres of pressure). Returns force [N] and
    moment [N m] about the root's origin ``(K, 3)`` each, in the world frame.

    ``qpos`` ``(K, nq)``, ``qvel``/``qacc`` ``(K, nv)``: the reference; ``force``, ``point``, ``torque``
    ``(S, K, 3)``: the plates per foot (:func:`plates_at`)."""
    m = p.mj
    d = mujoco.MjData(m)
    flags = m.opt.disableflags
    m.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    free = free_joint(m)
    v = m.jnt_dofadr[free]
    K = t.size
    F, M = np.zeros((K, 3)), np.zeros((K, 3))
    ext = np.zeros(m.nv)
    bodies = [int(p.trajectory.feet[s][0]) for s in SIDES]
    try:
        for k in range(K):
            d.qpos[:], d.qvel[:], d.qacc[:] = qpos[k], qvel[k], qacc[k]
            mujoco.mj_inverse(m, d)
            ext[:] = 0.0
            for s, b in enumerate(bodies):
                pt = point[s, k] if np.all(np.isfinite(point[s, k])) else d.xpos[b]
                mujoco.mj_applyFT(m, d, force[s, k], torque[s, k], pt, b, ext)
            g = d.qfrc_inverse - ext
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, qpos[k, m.jnt_qposadr[free] + 3:m.jnt_qposadr[free] + 7])
            F[k] = g[v:v + 3]
            M[k] = R.reshape(3, 3) @ g[v + 3:v + 6]  # a free joint's rotational forces are body-frame torques
    finally:
        m.opt.disableflags = flags
    return F, M
