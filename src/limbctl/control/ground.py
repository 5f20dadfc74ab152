"""Whole bodies on the ground: the free root, the contacts and the residual wrench of the one law.

A body on a free root (MyoSuite's legs: the pelvis on a ``<freejoint>``) has six DOFs no muscle
moves. The law (:func:`limbctl.control.law.law_period`) tracks them with the same poles as every
joint and moves them through what can move them:

* **Root error on SO(3)** (:func:`root_acceleration`). Position in 3D, in the world frame of the free
  joint's first three ``qvel``; orientation by the quaternion difference ``e = log(q^-1 q*)``, MuJoCo's
  ``mju_subQuat(q*, q)``, a rotation vector in the root's own frame, the frame MuJoCo's free-joint
  angular velocity ``qvel[3:6]`` is expressed in (checked against ``mj_integratePos`` in the tests).
  The reference's angular velocity and acceleration, given in the reference's frame, are carried into
  the current one by ``q^-1 q*``. The PID is the joints' (``v = a* + K_d (v* - v) + K_p e + K_i z``),
  no Euler angles anywhere.
* **Inverse dynamics over the controlled DOFs and the root**: the root's six DOFs are rows of ``tau``
  (the law's ``dof_ctl`` extended by :func:`extended_dof_ctl`, so one ``controlled_terms`` computes
  both).
* **One allocation per period** (:func:`ground_allocation`) over the muscles' next activations (their
  box), the contact forces, and six root unknowns::

      R (F_p + G a') + J_c^T f + S s = tau,   lo <= a' <= hi,   0 <= f <= f_max
      min  sum w_j a'_j^2 + w_f sum f_k^2 + w_s sum (s_i - s*_i)^2

  ``J_c`` are the contact rows MuJoCo reports at the period's start (``efc_J`` after ``mj_step1``'s
  position stage, rows of type ``mjCNSTR_CONTACT_PYRAMIDAL`` or ``..._FRICTIONLESS``): with the
  pyramidal cone (MyoSuite's legs use it) each row is one edge of the friction pyramid, its force
  ``>= 0``, so the friction cone is exactly MuJoCo's own. ``efc_J`` is read in its sparse (CSR) form,
  which MuJoCo 4 keeps for dense and sparse models alike (:func:`efc_layout`).
* ``s`` by :class:`ResidualMode`:

  - ``ON`` (analysis, OpenSim CMC): ``s`` is a residual wrench on the root DOFs (``S`` = ``F_opt`` on
    the root rows), of optimal force :attr:`GroundParams.residual_force` 1 N: a residual of ``F_opt``
    costs as much as a muscle at full activation, so residuals are used only where muscles and contacts
    cannot (OpenSim's example CMC setups give their residual actuators 1-200 N / 1-80 N m against
    muscles' hundreds of newtons: Gait10dof18musc 1/2 N, 1 N m; gait2392 100/200 N, 80 N m,
    :class:`ActuatorSet`). It is applied through ``qfrc_applied`` on the root and
    reported.
  - ``OFF`` (animation, physically honest): nothing moves the root but contacts. ``s`` is the root's
    acceleration itself (``S = -(M + h D)`` on the root's columns), its target ``s*`` the PID's, with a
    heavy weight :attr:`GroundParams.root_weight`: when the reference acceleration is out of reach
    (a foot would have to pull on the floor) the root gives way first, by the least weighted amount,
    and the joint rows are still met exactly (they are equalities). The unmet root wrench
    ``M_rr (s* - s)`` is reported; nothing is applied.

* **The contact constraint** (:attr:`GroundParams.contact_constraint` ``SOFT``, ``OFF`` only): each stance
  edge's force is MuJoCo's soft contact's at the planned acceleration, ``f = D (aref - J qdd)``, substituted
  into the rows (:func:`constraint_columns`), with an acceleration give ``g`` on each joint (weight
  :attr:`GroundParams.joint_give_weight`): the root's acceleration and then the joints' give so that the
  stance feet move as MuJoCo's contacts will move them (whole-body inverse dynamics, Righetti et al. 2013).

After ``mj_step2`` the forces MuJoCo applied on the same rows (``efc_force``) are compared with the
planned ones: the gap of the total contact force [N] (the root's translational rows of ``J^T f``, the
world-frame sum of every contact force on the body) per period (:func:`contact_gap`).

A fall (:func:`fell`) is the root below its reference by :attr:`GroundParams.fall_drop` or turned
from it by :attr:`GroundParams.fall_turn_deg`; it ends the run with its time.
"""

from __future__ import annotations

import ctypes
import enum
import math
from collections import namedtuple
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from numba import carray, njit

from limbctl.control.allocation import static_optimization_toward
from limbctl.control.qp import solve_pattern
from limbctl.control.balance_task import (  # noqa: F401 (BAL_*, GIVE_HOLD, BalanceTask: re-exported)
    BAL_ACC, BAL_ANGMOM, BAL_COM, BAL_ERR, BAL_HREF, BAL_PREV, BAL_SAT, BAL_VEL, BAL_ZMP, GIVE_HOLD, NB, NT,
    ZMP_MIN_HEIGHT, BalanceTask, balance_targets, task_rows)
from limbctl.control.contact_points import ContactModel, PointContacts, point_columns, point_forces
from limbctl.control.mjdata import _i4, _ptr_f8, _ptr_i4, _ptr_u8, _u8  # noqa: F401
from limbctl.errors import LimbctlError, check_enum, check_nonnegative, check_positive
from limbctl.control.so3 import quat_rel_rotate, quat_sub, rotation_pid  # noqa: F401 (quat_*: re-exported)


class ResidualMode(enum.Enum):
    """What moves the free root besides the contacts (``--residuals on|off``)."""

    ON = "on"
    """A residual wrench on the root, heavily weighted, applied and reported (OpenSim's CMC)."""
    OFF = "off"
    """Nothing: the root's acceleration gives way where contacts cannot give it (animation)."""


class ContactConstraint(enum.Enum):
    """Whether the stance contacts' acceleration is a constraint of the allocation
    (:attr:`GroundParams.contact_constraint`; residuals ``OFF``, MuJoCo's contacts)."""

    NONE = "none"
    """None: the joints' accelerations are prescribed and the root's gives way alone, so a plan may make a
    stance foot accelerate (slide or roll) where MuJoCo's contacts answer otherwise."""
    SOFT = "soft"
    """Each stance pyramid edge's force is MuJoCo's soft contact's at the planned acceleration,
    ``f_k = D_k (aref_k - J_k qdd)`` (:func:`constraint_columns`): whole-body inverse dynamics with the contact
    constraint (Righetti et al. 2013, IJRR 32:280; Sentis & Khatib 2005), ``J_c qdd = -J_c' q'`` in MuJoCo's
    form (its constraint acceleration is ``J qacc``, stabilized toward ``aref = -b J q' - k r``). The root's
    acceleration (weight :attr:`GroundParams.root_weight`) and then the joints' (``qdd = qdd* + g``, weight
    :attr:`GroundParams.joint_give_weight`) give, so that the foot moves as MuJoCo's contacts move it."""


class StanceSource(enum.Enum):
    """Which of MuJoCo's contact edges the plan may load (:attr:`GroundParams.stance_from`; residuals ``OFF``)."""

    CONTACTS = "contacts"
    """Every edge MuJoCo reports (with ``SOFT``, less those the plan would pull on)."""
    REFERENCE = "reference"
    """Those of the feet the reference plants: an edge of a foot the reference lifts, or lifts within
    :attr:`GroundParams.stance_lead_s`, carries no planned force (``NONE``) and is not constrained (``SOFT``):
    its toes may leave the floor as the reference's do (:func:`planned_stance`)."""


class ContactTarget(enum.Enum):
    """Toward which force each contact row's planned force is drawn (:attr:`GroundParams.contact_target`)."""

    PREDICTED = "predicted"
    """MuJoCo's own soft-contact force at the period's planned acceleration (:func:`contact_prediction`)."""
    APPLIED = "applied"
    """The force MuJoCo applied on the same row the period before (none on a change of rows)."""


class ResidualBound(enum.Enum):
    """What :attr:`GroundParams.residual_bound_bw` bounds (``--residual-peak axis|vector``): ``AXIS``, each of the
    residual's three forces (OpenSim's per-actuator reading); ``VECTOR``, the force vector's magnitude, by a box
    inscribed in its ball (each axis at the bound over ``sqrt(3)``: a bound of the allocation's own kind, no row)."""

    AXIS = "axis"
    VECTOR = "vector"


@dataclass(frozen=True)
class GroundParams:
    """Parameters of the law on a free root with contacts (:mod:`limbctl.control.ground`).

    Attributes
    ----------
    residuals : ResidualMode
        ``ON`` (default, analysis) or ``OFF`` (animation).
    residual_force : float
        Optimal force of each residual force on the root [N]: the residual unknown is ``F / F_opt``
        at weight 1, as a muscle's activation. 1 N (the FX of OpenSim's Gait10dof18musc example,
        ``gait10dof_Reserve_Actuators.xml``; gait2392's CMC set is 100 N, :class:`ActuatorSet`), so a
        residual is ~1000x as costly per newton as a muscle of 1000 N.
    residual_moment : float
        Optimal moment of each residual moment [N m] (1 N m, likewise MX, MY, MZ).
    residual_max : float
        Bound on each residual unknown, in optimal forces [-] (1e4: no bound in practice; it only keeps
        the problem bounded).
    contact_weight : float
        Weight of each pyramid-edge force, the force in units of body weight ``m g`` [-]: 1e-3, a
        regularization (a standing body's load over its contacts costs ~1e-4, below the muscles'
        ~1e-2), so the contacts take what the dynamics ask and the muscles' effort decides.
    contact_max_bw : float
        Bound on each pyramid-edge force [body weights] (10: an upper bound of no physical reach,
        running loads are 2-3 body weights; it keeps the problem bounded).
    root_weight : float
        ``OFF``: weight of the root acceleration's deviation from the PID's [(s^2/m)^2, (s^2/rad)^2]:
        1e4, a deviation of 1 cm/s^2 costs as much as a muscle at full activation.
    contact_track_weight : float
        Weight of each pyramid-edge force's deviation from the force MuJoCo applied on the same row the
        period before [body weights^-2] (with the law's points, ``POINTS``: toward the law's own force on
        the same point edge the period before, 0 for an edge just activated: a smoothing that keeps the
        allocation from switching the load between points period to period), when the rows are the same (0: off, the edge forces then at
        :attr:`contact_weight` toward 0). MuJoCo's soft contacts decide how the load spreads under a
        foot (by penetration); planned freely, the spread differs and the foot joints miss the torques
        (4.2 deg at the toes of MyoSuite's standing legs with 0, against 0.2 deg at hips and knees).
        100 (a deviation of 0.1 body weight costs as much as a muscle at full activation): the largest
        error standing 1 s is then 0.74 deg (0.68 at the toes); 10 leaves 3.1 deg, 1000 the same 0.74.
    contact_target : ContactTarget
        Toward which force :attr:`contact_track_weight` draws each edge force. ``APPLIED`` (default):
        the force MuJoCo applied on the same row the period before. ``PREDICTED``: the force MuJoCo's
        constraint solver gives that row when the model reaches the planned acceleration ``a*`` (the
        joints' and the root's PID), ``max(0, D (aref - J a*))`` per pyramid edge
        (:func:`contact_prediction`, exact against ``efc_force`` at MuJoCo's own ``qacc``). Not the
        default: on the example walk (1-2 s, residuals on) it changed nothing that matters (worst leg
        coordinate 9.1 deg RMS against 8.9, residual peak 1.9 against 1.7 body weights, weight 100; at
        weights 1e3-1e7 the same or worse), because with the root and joints held to the reference the
        soft contacts' force is set by the feet's penetration, which neither target changes.
    reserve_torque : float
        Optimal torque of a reserve actuator on each controlled joint [N m] (0: none, the default): the
        torque a joint's muscles cannot give is then given, at the cost of a muscle at full activation
        per ``reserve_torque``, applied through ``qfrc_applied`` and recorded (OpenSim CMC's reserve
        actuators; 1 N m as their optimal force in OpenSim's example setups, so they are a last resort).
    reserve_torques : tuple of (str, float)
        Per-DOF optimal reserve torques [N m] by controlled joint name (each of its DOFs) or DOF name (a ball
        joint's ``NAME:x/y/z``, :func:`reserve_optimal`), overriding :attr:`reserve_torque` on those DOFs (a
        mapping is accepted and stored as sorted pairs; each value >= 0, 0: none on that DOF; a name the model does
        not control is refused when the law is built). Default ``()``: :attr:`reserve_torque` everywhere. OpenSim
        CMC's gait2392 set (:data:`CMC_RESERVES`): 1 N m on hips, knees, ankles, subtalar, 100 N m on ``mtp``.
    residual_force_vertical : float or None
        Optimal force of the residual force along gravity [N] (None, the default: :attr:`residual_force`,
        as on the horizontal axes). OpenSim CMC's gait2392 residuals: FY (vertical) 200 N, FX and FZ 100 N
        (``gait2392_CMC_Actuators.xml``).
    residual_bound_bw : float or None
        ``ON``: bound on each of the residual's three forces (world axes) [body weights] (None, the default:
        :attr:`residual_max` optimal forces, no bound in practice). OpenSim's CMC bounds each actuator by
        its ``min_control``/``max_control``; here the bound is issue 19 item 7's "peak residual forces
        <= 5 % of body weight", 0.05, made a constraint: what the residual may not give, the contacts,
        muscles and reserves must. Unbounded, with the law's points the residual was used against them
        (at each heel strike / toe-off the stance foot's points pushed 1.2 kN while the residual pulled down
        380 N: the extra ground reaction gave the ankle the torque its muscles could not), peak 0.54 body
        weights on OpenSim's example walk; bounded at 0.05 the reserves carry that torque (README, "What
        stands, analysis mode"). Per axis, or on the force vector's magnitude (:attr:`residual_bound_shape`).
    residual_bound_shape : ResidualBound
        ``ON``, with :attr:`residual_bound_bw`: what it bounds. ``AXIS`` (default): each world axis's force, as
        OpenSim reports its residual actuators (one per axis), the force vector's magnitude then up to ``sqrt(3)``
        times the bound; ``VECTOR``: each axis within ``residual_bound_bw / sqrt(3)``, the box inscribed in the
        ball of the bound, so the vector's magnitude is within it (README, "The analysis configuration").
    max_contact_rows : int
        Contact rows (pyramid edges) the allocation takes per period [-]; more are reported and the
        period flagged (default 256: 64 contacts of condim 3).
    fall_drop : float
        The root below its reference by more than this along gravity has fallen [m] (0.25: a
        pelvis's vertical excursion in gait is ~5 cm, a squat's ~30 cm is in the reference; 25 cm
        below it is a buckled knee).
    fall_turn_deg : float
        The root turned from its reference by more than this has fallen [deg] (45).
    contacts : ContactModel
        Where the contact forces come from. ``MUJOCO`` (default): MuJoCo's soft contacts, the rows it
        reports planned and its own force applied (the only mode for ``--residuals off``, animation:
        physically honest). ``POINTS``: analysis mode, the contacts computed by the law as the GRF
        prediction of Fluit et al. 2014 (:mod:`limbctl.control.contact_points`): points on the feet,
        active within a height band and below a speed, their pyramid edges unknowns of this allocation,
        applied by the law through ``qfrc_applied`` (planned = applied); MuJoCo's contacts are off.
    points : PointContacts
        The points' height band, speed threshold, friction and pyramid (``POINTS``).
    contact_constraint : ContactConstraint
        ``NONE`` (default: the joints' accelerations prescribed, the root's alone gives way) or ``SOFT`` (the
        stance contacts' acceleration constraint, MuJoCo's soft contact, :func:`constraint_columns`; residuals
        ``OFF`` and MuJoCo's contacts only). Every contact edge MuJoCo reports starts in the stance; one the
        plan would pull on (a negative force at the planned acceleration, :func:`stance_forces`) leaves it and
        carries no force in the plan.
    joint_give_weight : float
        ``SOFT``: weight of each controlled joint's acceleration give ``g`` (``qdd = qdd* + g``)
        [(s^2/rad)^2]: 1e6, 100x the root's :attr:`root_weight`, so the root gives first and a joint by a
        tenth as much (per unit) when the root alone cannot keep the stance foot still.
    balance_task : BalanceTask
        ``SOFT`` only: ``NONE`` (default) or ``COM``, the centre-of-mass and angular-momentum rows
        (:class:`BalanceTask`, :func:`balance_targets`).
    com_weight : float
        ``COM``: weight of the centre of mass's acceleration error [(s^2/m)^2]: 1e11, 1e5x the joints' give per unit
        (:attr:`joint_give_weight`), so the posture gives before the centre of mass does. Measured on the avatar's
        150 N torso push (before :data:`GIVE_HOLD`, as the figures below): 1e8 and 1e9 fall as without the task (the posture wins), 1e10 stands but rocks (5 deg),
        1e11 stands (with the angular momentum's rows below), 1e12 the same rocking as 1e10.
    com_frequency : float
        ``COM``: natural frequency of the centre of mass's PD toward the reference posture's [rad/s], critically
        damped (``a = w^2 e_c + 2 w e_c'``, ``e_c = J_com (q* - q)`` to first order): 3, about the inverted
        pendulum's own ``sqrt(g / z_c)`` (3.3 rad/s at 0.9 m; Englsberger et al. 2015's DCM gains are of that order).
        On the torso push 1.5 and 2 fall (2.6-2.8 s), 4 falls at 2.27 s (sideways).
    zmp_margin : float
        ``COM``: the desired ZMP (of the CoM PD, on the linear inverted pendulum, Kajita et al. 2003) is held inside the
        box of the stance contacts' points by this [m] (0.02; a box narrower than twice it: its centre), the
        acceleration then that of the saturated ZMP.
    zmp_soft : float
        ``COM``: 0 (default) holds the desired ZMP in that box by a hard clamp, whose slope in the state jumps from 1
        to 0 at the bound; > 0 saturates it smoothly (tanh) over a band this wide [m] inside the bound
        (:func:`~limbctl.control.balance_task._held`; README "The lean corrected in the loop" for what it does on
        the throw).
    angmom_weight : float
        ``COM``: weight of the centroidal angular momentum rate's error [(N m)^-2]: 1e6 (0: no rows), an error of
        1 N m costing as a joint's give of 1 rad/s^2, far below the centre of mass. Without it (or at 1e3) the torso
        push is held by the trunk as a flywheel (the hip strategy) and the posture rocks 5-14 deg in the centre of
        mass's null space; 1e5-1e7 at a rate of 10 leave 2.0, 1.7, 1.8 deg RMS.
    stance_from : StanceSource
        Residuals ``OFF``, MuJoCo's contacts: which contact edges the plan loads. ``CONTACTS`` (default): every edge
        MuJoCo reports; ``REFERENCE``: only a planted foot's, by the reference's stance per foot (the foot lock's,
        :func:`limbctl.reference.stance_ik.foot_plan`), given to the loop by
        :meth:`limbctl.loop.muscle_loop.MuscleLoop.set_foot_plan` (which refuses it under ``CONTACTS``); until it is
        given (the settling periods before a run) the law takes MuJoCo's stance.
    stance_lead_s : float
        ``REFERENCE``: a foot whose stance the reference ends within this is lifted already [s] (0.01: the plan's
        toe-off five of the legs' 2 ms periods before MuJoCo's; the reference's frames are 16.7 ms apart at 60 Hz, so
        the flag changes one frame early or not at all; with the joints' give at 1e6, 0 / 0.03 s walked 0.85 / 0.90 s on
        average against 0.88 s, at 1e4 0.03 s walked 1.09 against 1.21 s: README "The residuals-off walk").
    angmom_rate : float
        ``COM``: the centroidal angular momentum's gain toward the reference's [1/s], its rate's target
        ``h_ref' - k (h_G - h_ref)`` (Orin & Goswami 2013's ``h_G``, MuJoCo's ``subtree_angmom`` of the root;
        ``h_ref = A_G(q) q'*`` the reference velocities' momentum, Wensing & Orin 2016;
        :func:`~limbctl.control.balance_task.balance_targets`; standing, ``q'* = 0``, a damping): 10 (a 0.1 s time
        constant; with the damping toward zero, 2 and 5 rocked 3-4 deg RMS on the torso push, 20 left 2.2 deg at
        the end).
    """

    residuals: ResidualMode = ResidualMode.ON
    residual_force: float = 1.0
    residual_moment: float = 1.0
    residual_max: float = 1e4
    contact_weight: float = 1e-3
    contact_max_bw: float = 10.0
    root_weight: float = 1e4
    contact_track_weight: float = 100.0
    contact_target: ContactTarget = ContactTarget.APPLIED
    reserve_torque: float = 0.0
    reserve_torques: tuple = ()
    residual_force_vertical: float | None = None
    residual_bound_bw: float | None = None
    residual_bound_shape: ResidualBound = ResidualBound.AXIS
    max_contact_rows: int = 256
    fall_drop: float = 0.25
    fall_turn_deg: float = 45.0
    contacts: ContactModel = ContactModel.MUJOCO
    points: PointContacts = PointContacts()
    contact_constraint: ContactConstraint = ContactConstraint.NONE
    joint_give_weight: float = 1e6
    balance_task: BalanceTask = BalanceTask.NONE
    com_weight: float = 1e11
    com_frequency: float = 3.0
    zmp_margin: float = 0.02
    zmp_soft: float = 0.0
    angmom_weight: float = 1e6
    angmom_rate: float = 10.0
    stance_from: StanceSource = StanceSource.CONTACTS
    stance_lead_s: float = 0.01

    def __post_init__(self) -> None:
        check_enum("contacts", self.contacts, ContactModel)
        if not isinstance(self.points, PointContacts):
            raise LimbctlError(f"points must be a PointContacts, got {type(self.points).__name__}")
        check_enum("residuals", self.residuals, ResidualMode)
        if self.contacts is ContactModel.POINTS and self.residuals is not ResidualMode.ON:
            raise LimbctlError("ground: contacts=points is the analysis mode (the law's own contact forces, "
                               "with residuals on); with residuals off the contacts are MuJoCo's")
        for name, unit in (("residual_force", "N"), ("residual_moment", "N m"), ("residual_max", "N"),
                           ("contact_weight", "-"), ("contact_max_bw", "body weights"), ("root_weight", "-"),
                           ("fall_drop", "m"), ("fall_turn_deg", "deg")):
            check_positive(name, getattr(self, name), unit)
        check_enum("contact_target", self.contact_target, ContactTarget)
        check_enum("contact_constraint", self.contact_constraint, ContactConstraint)
        check_positive("joint_give_weight", self.joint_give_weight, "(s^2/rad)^2")
        check_enum("balance_task", self.balance_task, BalanceTask)
        check_enum("stance_from", self.stance_from, StanceSource)
        check_nonnegative("stance_lead_s", self.stance_lead_s, "s")
        if self.stance_from is not StanceSource.CONTACTS and (
                self.residuals is not ResidualMode.OFF or self.contacts is not ContactModel.MUJOCO):
            raise LimbctlError("stance_from=reference is the animation mode's (residuals off, MuJoCo's contacts)")
        for name, unit in (("com_weight", "(s^2/m)^2"), ("com_frequency", "rad/s")):
            check_positive(name, getattr(self, name), unit)
        for name, unit in (("zmp_margin", "m"), ("zmp_soft", "m"), ("angmom_weight", "(N m)^-2"), ("angmom_rate", "1/s")):
            check_nonnegative(name, getattr(self, name), unit)
        if self.balance_task is not BalanceTask.NONE and self.contact_constraint is not ContactConstraint.SOFT:
            raise LimbctlError("balance_task=com needs contact_constraint=soft (its rows are the stance contacts' forces)")
        if self.zmp_soft > 0 and self.balance_task is BalanceTask.NONE:
            raise LimbctlError(f"zmp_soft ({self.zmp_soft!r} m) is the balance task's ZMP bound: it needs balance_task=com")
        if self.contact_constraint is not ContactConstraint.NONE and (
                self.residuals is not ResidualMode.OFF or self.contacts is not ContactModel.MUJOCO):
            raise LimbctlError("contact_constraint=soft is the animation mode's (residuals off, MuJoCo's contacts)")
        if not (math.isfinite(self.reserve_torque) and self.reserve_torque >= 0):
            raise LimbctlError(f"reserve_torque must be >= 0 N m (0: none), got {self.reserve_torque!r}")
        rt = self.reserve_torques
        if isinstance(rt, Mapping):
            rt = tuple(sorted(rt.items()))
            object.__setattr__(self, "reserve_torques", rt)
        if not isinstance(rt, tuple):
            raise LimbctlError(f"reserve_torques must be a mapping or pairs (joint name, N m), got {type(rt).__name__}")
        for pair in rt:
            if not (isinstance(pair, tuple) and len(pair) == 2 and isinstance(pair[0], str)):
                raise LimbctlError(f"reserve_torques: each entry must be (joint name, N m), got {pair!r}")
            if not (isinstance(pair[1], (int, float)) and math.isfinite(pair[1]) and pair[1] >= 0):
                raise LimbctlError(f"reserve_torques[{pair[0]!r}] must be >= 0 N m (0: none), got {pair[1]!r}")
        if self.residual_bound_bw is not None:
            check_positive("residual_bound_bw", self.residual_bound_bw, "body weights")
            if self.residuals is not ResidualMode.ON:
                raise LimbctlError("residual_bound_bw bounds the residual, which only residuals on applies")
        check_enum("residual_bound_shape", self.residual_bound_shape, ResidualBound)
        if self.residual_force_vertical is not None:
            check_positive("residual_force_vertical", self.residual_force_vertical, "N")
        if not (math.isfinite(self.contact_track_weight) and self.contact_track_weight >= 0):
            raise LimbctlError(f"contact_track_weight must be >= 0 (0: off), got {self.contact_track_weight!r}")
        if not (isinstance(self.max_contact_rows, int) and self.max_contact_rows >= 1):
            raise LimbctlError(f"max_contact_rows must be an integer >= 1, got {self.max_contact_rows!r}")


class ActuatorSet(enum.Enum):
    """The residual and reserve actuators' optimal forces (:func:`with_actuators`). ``NONE``: the
    :class:`GroundParams` defaults (residuals 1 N / 1 N m, no reserves). ``CMC``: OpenSim CMC's on the
    gait2392 example (opensim-models ``Pipelines/Gait2392_Simbody/gait2392_CMC_Actuators.xml``):
    residuals FX 100, FY (vertical) 200, FZ 100 N, MX/MY/MZ 80 N m; reserves :data:`CMC_RESERVES`."""

    NONE = "none"
    CMC = "cmc"


CMC_RESERVES = tuple((f"{c}_{side}", 100.0 if c == "mtp_angle" else 1.0)
                     for side in ("r", "l") for c in ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle",
                                                      "ankle_angle", "subtalar_angle", "mtp_angle"))
"""OpenSim CMC's reserve CoordinateActuators on gait2392 [N m optimal force] by coordinate name: 1 N m
on each hip, knee, ankle and subtalar coordinate, 100 N m on ``mtp_angle`` (``gait2392_CMC_Actuators.xml``)."""

CMC_RESIDUALS = (100.0, 200.0, 80.0)
"""OpenSim CMC's residual actuators on gait2392: horizontal force [N], vertical force [N], moment [N m]
(FX/FZ 100, FY 200 N, MX/MY/MZ 80 N m, ``gait2392_CMC_Actuators.xml``)."""


def with_actuators(params: GroundParams, actuators: ActuatorSet, controlled: Sequence[str]) -> GroundParams:
    """``params`` with the residual and reserve optimal forces of ``actuators``; ``CMC``'s reserves are
    mapped by name onto the model's ``controlled`` joints (a CMC coordinate the model lacks is left out)."""
    check_enum("actuators", actuators, ActuatorSet)
    if actuators is ActuatorSet.NONE:
        return params
    names = set(controlled)
    horizontal, vertical, moment = CMC_RESIDUALS
    return replace(params, residual_force=horizontal, residual_force_vertical=vertical, residual_moment=moment,
                   reserve_torque=0.0, reserve_torques=tuple((n, t) for n, t in CMC_RESERVES if n in names))


# --- the free root ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Root:
    """The free joint a body stands on: its ``qpos``/``qvel`` addresses and name."""

    joint: int
    qpos: int
    dof: int
    name: str


def find_root(m: mujoco.MjModel) -> Root | None:
    """The model's free root: a free joint whose body hangs from the world, with the muscles' joints
    below it (the first such), or None."""
    free = int(mujoco.mjtJoint.mjJNT_FREE)
    for j in range(m.njnt):
        if int(m.jnt_type[j]) == free and int(m.body_parentid[m.jnt_bodyid[j]]) == 0:
            b = int(m.jnt_bodyid[j])
            below = [k for k in range(m.njnt) if k != j and _descends(m, int(m.jnt_bodyid[k]), b)]
            if below:
                return Root(j, int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j]), m.joint(j).name or f"joint{j}")
    return None


def _descends(m, b: int, root: int) -> bool:
    while b > 0:
        if b == root:
            return True
        b = int(m.body_parentid[b])
    return False


def extended_dof_ctl(dof_ctl: np.ndarray, root_dof: int, n_c: int) -> np.ndarray:
    """The law's ``dof_ctl`` ``(nv,)`` with the root's six DOFs as rows ``n_c .. n_c+5``."""
    out = np.array(dof_ctl, dtype=np.int64)
    if np.any(out[root_dof:root_dof + 6] >= 0):
        raise LimbctlError("the free root's DOFs are already controlled")
    out[root_dof:root_dof + 6] = n_c + np.arange(6)
    out.setflags(write=False)  # frozen as the model's own: the law compiles once for both
    return out


# --- SO(3): limbctl.control.so3 (quat_sub, quat_rel_rotate, rotation_pid; shared with the ball joints) ---


ROOT_REF = 19
"""Columns of a root reference row: position [m] (3, world), quaternion (4, ``w x y z``), velocity
(6: linear [m/s] in the world frame, angular [rad/s] in the reference's frame, as MuJoCo's free-joint
``qvel``), acceleration (6, likewise [m/s^2, rad/s^2])."""


@njit(cache=True, inline="always")
def root_acceleration(qpos, qvel, qadr, dadr, rr, z, kp, kd, ki, v, e, tmp):
    """The root's PID acceleration ``v`` (6,) out and its error ``e`` (6,) out (position [m] world,
    rotation vector [rad] in the root's frame, :func:`quat_sub`), from the reference row ``rr``
    (:data:`ROOT_REF`) and the integrals ``z`` (6,) [m s, rad s]. ``tmp`` (6,): work."""
    for i in range(3):
        e[i] = rr[i] - qpos[qadr + i]
        v[i] = rr[13 + i] + kd * (rr[7 + i] - qvel[dadr + i]) + kp * e[i] + ki * z[i]
    rotation_pid(qpos[qadr + 3:qadr + 7], rr[3:7], rr[10:13], rr[16:19], qvel, dadr + 3, z[3:6], kp, kd, ki,
                 v[3:6], e[3:6], tmp)  # the orientation on SO(3), as a ball joint's


@njit(cache=True, inline="always")
def fell(qpos, qadr, rr, drop_max, cos_half_turn_max):
    """Whether the root has fallen: below its reference by more than ``drop_max`` [m] (world z), or
    turned from it by more than the angle whose half's cosine is ``cos_half_turn_max``."""
    if rr[2] - qpos[qadr + 2] > drop_max:
        return True
    dot = 0.0
    for i in range(4):
        dot += rr[3 + i] * qpos[qadr + 3 + i]
    return abs(dot) < cos_half_turn_max


# --- MuJoCo's constraint rows, read from MjData in compiled code ----------------------------------------

EfcLayout = namedtuple("EfcLayout", ("nefc", "nJ", "efc_type", "efc_J_rownnz", "efc_J_rowadr", "efc_J_colind",
                                     "efc_J", "efc_force", "efc_D", "efc_aref", "M", "efc_id", "subtree_com",
                                     "subtree_linvel", "subtree_angmom", "qvel", "contact", "contact_size",
                                     "contact_pos", "contact_geom", "time"))
"""Byte offsets in MuJoCo's ``mjData`` struct of the fields of these names (:func:`efc_layout`): the two
sizes (``int``) and the pointers (``mjtNum*`` / ``int*``) of the constraint rows, the pointer of the
mass matrix ``M`` (MuJoCo 4's sparse lower triangle, row ``i``'s entries at ``M_rowadr[i]`` ...,
columns ``M_colind``; :func:`root_mass_index`), of each row's contact (``efc_id``), the subtrees' centres of
mass, velocities and angular momenta, the velocities and the contacts (``mjContact*``); the size of
``mjContact`` and the offsets of its ``pos`` and ``geom`` in it (of ``mjContact``, not ``mjData``); and the
offset of ``mjData.time`` (a double, not a pointer)."""
_DATA_FIELDS = 17
"""The first fields of :data:`EfcLayout` that are ``mjData``'s."""
_PROBE_XML = """<mujoco><option cone="pyramidal"/><worldbody><geom type="plane" size="1 1 .1"/>
<body pos="0 0 .099"><freejoint/><geom type="box" size=".1 .2 .1"/></body></worldbody></mujoco>"""

_C_SCALARS = {"int": ctypes.c_int, "mjtNum": ctypes.c_double, "mjtSize": ctypes.c_int64, "size_t": ctypes.c_size_t,
              "uintptr_t": ctypes.c_size_t, "uint64_t": ctypes.c_uint64, "mjtBool": ctypes.c_bool,
              "mjtByte": ctypes.c_ubyte, "float": ctypes.c_float}
"""The C types of the scalars in ``mjData``'s declaration (``mjtype.h``: ``mjtNum`` double, ``mjtSize``
int64_t, ``mjtBool`` bool, ``mjtByte`` unsigned char)."""


def _c_struct(name: str, structs: dict, made: dict):
    """The ``ctypes.Structure`` of MuJoCo's struct ``name`` from its declaration in ``structs``
    (``mujoco.introspect.structs.STRUCTS``: every field's name, type and extents, in order)."""
    if name in made:
        return made[name]
    from mujoco.introspect import ast_nodes as an

    def ctype(t):
        if isinstance(t, an.PointerType):
            return ctypes.c_void_p
        if isinstance(t, an.ArrayType):
            out = ctype(t.inner_type)
            for n in reversed(t.extents):
                if not isinstance(n, int):
                    raise LimbctlError(f"efc_layout: {name} has an array of symbolic extent {n!r}")
                out = out * n
            return out
        if t.name in _C_SCALARS:
            return _C_SCALARS[t.name]
        if t.name in structs:
            return _c_struct(t.name, structs, made)
        raise LimbctlError(f"efc_layout: unknown C type {t.name!r} in MuJoCo's {name}")

    fields = []
    for f in structs[name].fields:
        if not isinstance(f, an.StructFieldDecl):
            raise LimbctlError(f"efc_layout: {name} has an anonymous struct or union (MuJoCo's library changed?)")
        fields.append((f.name, ctype(f.type)))
    made[name] = type(name, (ctypes.Structure,), {"_fields_": fields})
    return made[name]


def efc_layout() -> EfcLayout:
    """Byte offsets in MuJoCo's ``mjData`` struct of ``nefc``, ``nJ`` and the pointers ``efc_type``,
    ``efc_J_rownnz``, ``efc_J_rowadr``, ``efc_J_colind``, ``efc_J``, ``efc_force``, ``efc_D``, ``efc_aref``
    and ``M`` (an :class:`EfcLayout`), for the compiled law to read the constraint rows and the mass
    matrix of any state.

    The struct's layout is the library's, the same for every model; the efc arrays live in the
    arena and move between steps, so the kernels read the pointers from the struct each period.
    The offsets are MuJoCo's own declaration of ``mjData``, ``mujoco.introspect.structs`` (the field
    list the Python bindings are generated from, shipped with them), laid out by ``ctypes`` with the
    C ABI, and checked on a probe state (a box resting on a plane: contacts and efc rows exist): every
    pointer the bindings give (``qpos`` ... ``efc_aref``) and the sizes ``ncon, nefc, nJ`` must be at
    their offsets, else :class:`LimbctlError` names the first that is not. No state is kept: each call
    computes them (~ms); a loop keeps its own (:class:`limbctl.loop.muscle_loop.MuscleLoop`)."""
    try:
        from mujoco.introspect import structs
    except ImportError as exc:  # pragma: no cover - shipped with every mujoco wheel since 2.2
        raise LimbctlError(f"efc_layout: MuJoCo's struct declarations (mujoco.introspect) are missing: {exc}")
    made = {}
    cls = _c_struct("mjData", structs.STRUCTS, made)
    con = _c_struct("mjContact", structs.STRUCTS, made)
    off = {name: getattr(cls, name).offset for name in EfcLayout._fields[:_DATA_FIELDS] + ("ncon", "qpos")}
    off["contact_size"], off["contact_pos"], off["contact_geom"] = ctypes.sizeof(con), con.pos.offset, con.geom.offset
    off["time"] = cls.time.offset
    m = mujoco.MjModel.from_xml_string(_PROBE_XML)
    d = mujoco.MjData(m)
    d.time = 0.125
    mujoco.mj_forward(m, d)
    if d.nefc == 0:
        raise LimbctlError("efc_layout: the probe has no constraint rows (MuJoCo's library changed?)")
    base = d._address
    for name in ("ncon", "nefc", "nJ"):
        if ctypes.c_int32.from_address(base + off[name]).value != getattr(d, name):
            raise LimbctlError(f"efc_layout: mjData.{name} is not at its declared offset (MuJoCo's library changed?)")
    for name in ("qpos",) + EfcLayout._fields[2:_DATA_FIELDS - 1]:
        if ctypes.c_uint64.from_address(base + off[name]).value != getattr(d, name).ctypes.data:
            raise LimbctlError(f"efc_layout: mjData.{name} is not at its declared offset (MuJoCo's library changed?)")
    adr = ctypes.c_uint64.from_address(base + off["contact"]).value  # the last contact's pos, by the layout
    pos = (ctypes.c_double * 3).from_address(adr + (d.ncon - 1) * off["contact_size"] + off["contact_pos"])
    if d.ncon < 2 or not np.array_equal(np.array(pos[:]), d.contact.pos[d.ncon - 1]):
        raise LimbctlError("efc_layout: mjContact's pos is not at its declared offset (MuJoCo's library changed?)")
    geom = (ctypes.c_int32 * 2).from_address(adr + (d.ncon - 1) * off["contact_size"] + off["contact_geom"])
    if not np.array_equal(np.array(geom[:]), d.contact.geom[d.ncon - 1]):
        raise LimbctlError("efc_layout: mjContact's geom is not at its declared offset (MuJoCo's library changed?)")
    if ctypes.c_double.from_address(base + off["time"]).value != d.time:
        raise LimbctlError("efc_layout: mjData.time is not at its declared offset (MuJoCo's library changed?)")
    return EfcLayout(*(int(off[name]) for name in EfcLayout._fields))


@njit(cache=True, inline="always")
def efc_force_view(da, lay):
    """``efc_force`` ``(nefc,)`` of the state at ``da`` (a view; valid until the next ``mj_step1``)."""
    nefc = _i4(da + lay.nefc)
    return carray(_ptr_f8(_u8(da + lay.efc_force)), nefc)


CONTACT_PYRAMIDAL = int(mujoco.mjtConstraint.mjCNSTR_CONTACT_PYRAMIDAL)
CONTACT_FRICTIONLESS = int(mujoco.mjtConstraint.mjCNSTR_CONTACT_FRICTIONLESS)


@njit(cache=True, inline="always")
def contact_columns(da, lay, sparse, dof_ctl, dep_master, slope, nr, rows, J):
    """The contact rows of the state at ``da`` (``mj_step1``'s position stage current) as columns of
    the law's rows: ``J`` ``(nr, kmax)`` out, column ``k`` the row ``rows[k]`` of ``efc_J`` projected as
    the law's ``tau`` is (``T^T J_row^T``: a controlled or root DOF its own row, a dependent DOF onto
    its master by the coupling's slope). ``sparse``: ``mj_isSparse`` (``efc_J`` in CSR form; else dense
    ``(nefc, nv)``, its ``rownnz/rowadr/colind`` unused). Returns the number of contact rows found (more than ``kmax``:
    only the first ``kmax`` are taken)."""
    nefc = _i4(da + lay.nefc)
    nJ = _i4(da + lay.nJ)
    nv = dof_ctl.shape[0]
    typ = carray(_ptr_i4(_u8(da + lay.efc_type)), nefc)
    val = carray(_ptr_f8(_u8(da + lay.efc_J)), nJ)
    n_row = nefc if sparse else 0  # dense: the CSR arrays are not MuJoCo's to fill
    rownnz = carray(_ptr_i4(_u8(da + lay.efc_J_rownnz)), n_row)
    rowadr = carray(_ptr_i4(_u8(da + lay.efc_J_rowadr)), n_row)
    colind = carray(_ptr_i4(_u8(da + lay.efc_J_colind)), nJ if sparse else 0)
    kmax = rows.shape[0]
    k = 0
    for e in range(nefc):
        if typ[e] == CONTACT_PYRAMIDAL or typ[e] == CONTACT_FRICTIONLESS:
            k += 1
    for i in range(nr):  # the columns taken zeroed along J's rows (a column's entries lie kmax apart)
        for q in range(min(k, kmax)):
            J[i, q] = 0.0
    k = 0
    for e in range(nefc):
        if typ[e] != CONTACT_PYRAMIDAL and typ[e] != CONTACT_FRICTIONLESS:
            continue
        if k < kmax:
            rows[k] = e
            n_a = rownnz[e] if sparse else nv
            a0 = rowadr[e] if sparse else e * nv
            for a in range(a0, a0 + n_a):
                dof = colind[a] if sparse else a - a0
                c = dof_ctl[dof]
                if c >= 0:
                    J[c, k] += val[a]
                elif dep_master[dof] >= 0:
                    J[dep_master[dof], k] += slope[dof] * val[a]
        k += 1
    return k


@njit(cache=True, inline="always")
def contact_rows(da, lay, dof_ctl, dep_master, rows, nk, j0, cnt, out):
    """The law's rows each contact column ``J[:, k]`` of :func:`contact_columns` (``k < nk``, the same state and
    ``rows``) can be nonzero on, from the sparsity of ``efc_J``'s row ``rows[k]`` (each DOF's row ``dof_ctl``, or
    its independent joint's, ``dep_master``): into ``out[j0 + k, :cnt[j0 + k]]`` ascending, without repeats
    (:func:`limbctl.plants.mujoco_terms.moment_arms_at_rows`' form, for the solver's ``qp.solve_pattern``). ``J`` is
    zero at the other rows, whatever ``efc_J``'s values. MuJoCo's sparse ``efc_J`` only (a dense one has every DOF in
    every row: its caller scans those columns instead)."""
    nefc = _i4(da + lay.nefc)
    nJ = _i4(da + lay.nJ)
    rownnz = carray(_ptr_i4(_u8(da + lay.efc_J_rownnz)), nefc)
    rowadr = carray(_ptr_i4(_u8(da + lay.efc_J_rowadr)), nefc)
    colind = carray(_ptr_i4(_u8(da + lay.efc_J_colind)), nJ)
    for k in range(nk):
        e = rows[k]
        j = j0 + k
        n = 0
        for a in range(rowadr[e], rowadr[e] + rownnz[e]):
            dof = colind[a]
            i = dof_ctl[dof]
            if i < 0:
                i = dep_master[dof]
                if i < 0:
                    continue
            p = n  # insertion into the sorted list (the DOFs mostly come in their rows' order)
            while p > 0 and out[j, p - 1] > i:
                p -= 1
            if p > 0 and out[j, p - 1] == i:
                continue
            for q in range(n, p, -1):
                out[j, q] = out[j, q - 1]
            out[j, p] = i
            n += 1
        cnt[j] = n


def root_mass_index(m: mujoco.MjModel, root_dof: int) -> np.ndarray:
    """``(nv, 6)`` int64: the index into ``MjData.M`` (MuJoCo 4's sparse lower triangle of the mass
    matrix: row ``i``'s entries ``M_rowadr[i] ... + M_rownnz[i]``, their columns ``M_colind``) of the
    entry ``M[dof, root_dof + i]`` (the matrix is symmetric: the lower triangle's ``(dof, r)`` or
    ``(r, dof)``), -1 where it is structurally zero (a DOF of another tree), for
    :func:`root_mass_columns`."""
    nv = m.nv
    out = np.full((nv, 6), -1, dtype=np.int64)
    for row in range(nv):
        for a in range(int(m.M_rowadr[row]), int(m.M_rowadr[row]) + int(m.M_rownnz[row])):
            col = int(m.M_colind[a])
            if root_dof <= col < root_dof + 6:
                out[row, col - root_dof] = a
            if root_dof <= row < root_dof + 6 and col != row:
                out[col, row - root_dof] = a
    return out


def mass_index(m: mujoco.MjModel) -> np.ndarray:
    """``(nv, nv)`` int64: the index into ``MjData.M`` (the sparse lower triangle, :func:`root_mass_index`) of
    the entry ``M[i, j]`` (the lower triangle's ``(max, min)``), -1 where it is structurally zero."""
    nv = m.nv
    out = np.full((nv, nv), -1, dtype=np.int64)
    for row in range(nv):
        a0 = int(m.M_rowadr[row])
        cols = np.asarray(m.M_colind[a0:a0 + int(m.M_rownnz[row])], dtype=np.int64)
        adr = np.arange(a0, a0 + cols.size, dtype=np.int64)
        out[row, cols] = adr
        out[cols, row] = adr
    return out


@njit(cache=True, inline="always")
def joint_mass_columns(da, lay, madr, n_mass, dof_ctl, dep_master, slope, damp_h, damping, n_c, Mc):
    """``Mc`` ``(nr, n_c)`` out: the law's rows of ``(M + h D)`` times a unit acceleration of each controlled joint
    (``T^T (M + h D) T`` over the joints' columns, a dependent DOF by its coupling's slope; the root's columns are
    :func:`root_mass_columns`'), from ``MjData.M`` (``madr`` :func:`mass_index`; ``mj_step1`` current)."""
    M = carray(_ptr_f8(_u8(da + lay.M)), n_mass)
    for i in range(Mc.shape[0]):
        for c in range(n_c):
            Mc[i, c] = 0.0
    nv = madr.shape[0]
    for e in range(nv):
        c, te = dof_ctl[e], 1.0
        if c < 0:
            c, te = dep_master[e], slope[e]
        if c < 0 or c >= n_c:  # not a controlled joint's (the root's are root_mass_columns')
            continue
        for d in range(nv):
            a = madr[d, e]
            me = M[a] if a >= 0 else 0.0
            if d == e:
                me += damp_h * damping[d]
            if me == 0.0:
                continue
            i, td = dof_ctl[d], 1.0
            if i < 0:
                i, td = dep_master[d], slope[d]
            if i >= 0:
                Mc[i, c] += td * me * te


@njit(cache=True, inline="always")
def root_mass_columns(da, lay, madr, n_mass, root_dof, dof_ctl, dep_master, slope, damp_h, damping, C):
    """``C`` ``(nr, 6)`` out: the law's rows of ``(M + h D)`` times a unit acceleration of each root DOF
    (``T^T`` projected as ``tau``): the root's columns of the mass matrix read from ``MjData.M``
    (``madr`` ``(nv, 6)``, :func:`root_mass_index`; ``n_mass`` its length; ``mj_step1`` current), the
    same numbers ``mj_mulM`` gives for a unit vector (its one nonzero product is the entry itself),
    without its six products over every nonzero of ``M``."""
    nr = C.shape[0]
    M = carray(_ptr_f8(_u8(da + lay.M)), n_mass)
    for i in range(6):
        for c in range(nr):
            C[c, i] = 0.0
        for dof in range(madr.shape[0]):
            a = madr[dof, i]
            me = M[a] if a >= 0 else 0.0
            if dof == root_dof + i:
                me += damp_h * damping[dof]
            c = dof_ctl[dof]
            if c >= 0:
                C[c, i] += me
            elif dep_master[dof] >= 0:
                C[dep_master[dof], i] += slope[dof] * me


@njit(cache=True, inline="always")
def contact_prediction(da, lay, rows, J, nk, v, n_c, v_root, off, f_pred):
    """``f_pred`` ``(nk,)`` out [N]: the force MuJoCo's soft contacts give each pyramid edge ``rows[k]``
    when the model's acceleration is the law's ``v`` (its rows; ``off``: the root's six from ``v_root``),
    ``max(0, D_k (aref_k - J_k a))``: the minimizer of MuJoCo's primal constraint cost
    ``sum_k D_k/2 min(J_k a - aref_k, 0)^2`` gives each pyramidal row that force (Todorov 2014,
    *Convex and analytically-invertible dynamics with contacts and constraints*; ``mj_inverse``'s
    contact force), ``efc_D``/``efc_aref`` of the state at ``da`` (``mj_step1`` current). ``J`` ``(nr, kmax)``
    the rows' columns in the law's rows (:func:`contact_columns`)."""
    nefc = _i4(da + lay.nefc)
    Dv = carray(_ptr_f8(_u8(da + lay.efc_D)), nefc)
    aref = carray(_ptr_f8(_u8(da + lay.efc_aref)), nefc)
    nr = J.shape[0]
    for k in range(nk):
        ja = 0.0
        for i in range(nr):
            vi = v_root[i - n_c] if (off and i >= n_c) else v[i]
            ja += J[i, k] * vi
        e = rows[k]
        f_pred[k] = max(Dv[e] * (aref[e] - ja), 0.0)


# --- the allocation ----------------------------------------------------------------------------------

GroundArrays = namedtuple("GroundArrays", (
    "Ab", "lob", "hib", "wb", "cb", "xb", "rb", "work", "rows", "contact_cols", "root_cols", "force",
    "root_unknowns", "wrench", "info", "f_applied", "reserve", "edge_qfrc", "qfrc_points", "point_force", "edge_scale",
    "f_prev", "edge_cap", "joint_cols", "joint_give", "b_ext", "stance", "row_err", "row_rate", "row_acc", "jac_com",
    "jac_prev", "task_cols", "task_target", "balance", "qvel_save", "pat_cnt", "pat_rows", "foot_plan", "geom_foot"))
"""Scratch and warm start of :func:`ground_allocation` (:class:`GroundWork`): ``Ab, lob, hib, wb, cb, xb, rb``
the problem's flat matrix, bounds, weights, targets, unknowns and residual; ``work`` the solver's warm
start (:func:`limbctl.control.allocation.static_optimization_toward`; its last slot the contact rows it was
for); ``rows`` ``(kmax,)`` int the contact rows' ``efc`` indices; ``contact_cols`` ``J`` ``(nr, kmax)`` their
columns; ``root_cols`` ``C`` ``(nr, 6)`` the root mass columns (read from ``MjData.M``, :func:`root_mass_index`);
``force`` ``(kmax,)`` the planned contact forces [N]; ``root_unknowns`` ``s`` (6,); ``wrench`` (6,) the
residual applied (``ON``) or the root wrench unmet
(``OFF``) [N, N m]; ``info`` (10,) indexed by ``INFO_*`` (:data:`INFO_FOUND` ...); ``f_applied``
``(kmax,)`` the forces MuJoCo applied on last period's rows [N] (:func:`contact_gap`), the targets of this
period's (:attr:`GroundParams.contact_track_weight`); ``reserve`` ``(n_c,)`` the reserve torques [N m]
(:attr:`GroundParams.reserve_torque`); the law's contact points (:mod:`~limbctl.control.contact_points`):
``edge_qfrc`` ``(kmax, nv)`` each edge's generalized force, ``qfrc_points`` ``(nv,)`` the planned contact
force applied [N, N m], ``point_force`` ``(n_points, 3)`` each point's world force [N], ``edge_scale``
``(kmax,)`` each edge's weight factor (the points' strength ramp), ``f_prev`` ``(n_points * n_edges,)`` last
period's planned force on each point edge [N] (the target of :attr:`GroundParams.contact_track_weight` with
points), ``edge_cap`` ``(kmax,)`` each edge's capacity [body weights] (:attr:`PointContacts.capacity_bw`; inf:
none); the contact constraint (:func:`constraint_columns`): ``joint_cols`` ``(nr, n_c)`` the
law's rows of ``M + h D`` times a unit acceleration of each controlled joint, ``joint_give`` ``(n_c,)`` each
joint's acceleration give ``g`` [rad/s^2] (0 without the constraint), ``b_ext`` ``(nr,)`` the rows' right-hand
side with the stance forces' known part, ``stance`` ``(kmax,)`` 1 for an edge in the stance, else 0; the balance
task (:attr:`GroundParams.balance_task`, :func:`balance_targets`): ``row_err``, ``row_rate``, ``row_acc`` ``(nr,)`` each
row's position and velocity error (reference - state) and reference acceleration (filled by the law before the
allocation: a joint's, the root's as :func:`root_acceleration`'s), ``jac_com`` ``(3, nv)`` the centre of mass's Jacobian and ``jac_prev`` last period's (``J_com' q'`` by
their difference), ``task_cols`` ``(NT, kmax)``
each task row's coefficient of each edge force [1/kg; m], ``task_target`` ``(NT,)`` the rows' targets, ``balance``
``(NB,)`` indexed by ``BAL_*`` (the period's centre of mass, its reference and acceleration, the ZMP, the
reference's angular momentum; :mod:`~limbctl.control.balance_task`), ``qvel_save`` ``(nv,)`` the state's ``qvel``
while :func:`~limbctl.control.balance_task.balance_targets` sets the reference's; ``pat_cnt``
``(m,)``, ``pat_rows`` ``(m, nr)`` int the rows each column of the allocation can have nonzero, ascending (a muscle's
filled by the law before the allocation, :func:`limbctl.plants.mujoco_terms.moment_arms_at_rows`; -1: not known, all
rows),
so that the solver reads only those (:func:`limbctl.control.qp.solve_pattern`); the reference's stance
(:attr:`GroundParams.stance_from` ``REFERENCE``, :func:`with_foot_plan`): ``foot_plan`` ``(P, S)`` each foot's flag per
period (1: planted, 0: lifted or about to lift, another value: no say; no rows: MuJoCo's stance, the default), read at
the period of the state's time (``info[INFO_PLAN_T0]``, ``info[INFO_PLAN_RATE]``), ``geom_foot`` ``(ngeom,)`` int the
foot of each geom (-1: none); :func:`planned_stance`."""

INFO_FOUND, INFO_TAKEN, INFO_PLAN, INFO_APPLIED, INFO_APPLIED_ROWS, INFO_PLANNED = 0, 1, 2, 5, 8, 9
INFO_PASSES_OUT, INFO_GIVE_MAX, INFO_PLAN_T0, INFO_PLAN_RATE = 10, 11, 12, 13
"""Slots of :attr:`GroundArrays.info`: the contact rows found and taken, the planned total contact force
[N] (3 from :data:`INFO_PLAN`), the applied one [N] (3 from :data:`INFO_APPLIED`), the rows of
``f_applied`` (-1: none), 1 once a period was planned; with the contact constraint, 1 when the period's
:data:`STANCE_PASSES` ran out with an edge still leaving the stance, and the largest joint give [rad/s^2]; the time of
``foot_plan``'s first row [s] and its rows per second [1/s]."""


class GroundWork:
    """Scratch and warm start of :func:`ground_allocation` for ``nr`` rows, ``nu`` muscles and at most
    ``kmax`` contact rows: :attr:`arrays`, a :class:`GroundArrays`."""

    def __init__(self, nr: int, nu: int, nv: int, kmax: int, n_points: int = 1, n_edges: int = 1,
                 constrain: bool = False):
        from limbctl.control.qp import work_size

        n_c = max(nr - 6, 1)
        m = nu + kmax + 6 + n_c
        n = nr
        if constrain:  # the joints' acceleration gives, the balance task's rows and their slacks
            m += n_c + NT
            n += NT
        z = np.zeros
        self.arrays = GroundArrays(z(n * m), z(m), z(m), z(m), z(m), z(m), z(n), z(work_size(n, m) + 1),
                                   z(kmax, np.int64), z((nr, kmax)), z((nr, 6)), z(kmax), z(6), z(6),
                                   z(14), z(kmax), z(n_c), z((kmax, nv)), z(nv), z((max(n_points, 1), 3)),
                                   np.ones(kmax), z(max(n_points, 1) * n_edges), np.full(kmax, np.inf),
                                   z((nr, n_c)), z(n_c), z(n), z(kmax), z(nr), z(nr), z(nr), z((3, nv)), z((3, nv)), z((NT, kmax)),
                                   z(NT), z(NB), z(nv), np.full(m, -1, np.int64), np.zeros((m, nr), np.int64),
                                   z((0, 1)), np.full(1, -1, np.int64))
        self.arrays.info[INFO_APPLIED_ROWS] = -1.0


GroundConsts = namedtuple("GroundConsts", (
    "off", "sparse", "body_weight", "contact_weight", "contact_max", "root_weight", "unknown_max", "residual_opt",
    "track_weight", "reserve_torque", "predict", "reserve_opt", "root_madr", "mass_size", "residual_box",
    "constrain", "give_weight", "mass_adr", "balance", "com_weight", "com_kp", "com_kd", "zmp_margin", "am_weight",
    "am_rate", "root_body", "gravity", "mass", "period", "zmp_soft"),
    defaults=(np.full(6, 1e4), False, 1.0, np.full((1, 1), -1, dtype=np.int64), False, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
              0, 9.81, 1.0, 0.0, 0.0))
""":class:`GroundParams` for the kernels on one model (:func:`ground_consts`): ``off`` residuals ``OFF``;
``sparse`` ``mj_isSparse``; ``body_weight`` ``m g`` [N]; ``contact_weight``, ``contact_max`` [body weights]
each edge force's weight and bound; ``root_weight`` ``OFF``'s root-acceleration weight; ``unknown_max`` the
bound of each root unknown; ``residual_opt`` (6,) the residuals' optimal forces [N, N m]; ``track_weight``
:attr:`GroundParams.contact_track_weight`; ``reserve_torque`` [N m] the largest reserve's optimal torque
(0: none); ``predict`` the contact target is ``PREDICTED``; ``reserve_opt`` ``(n_c,)`` each controlled
joint's reserve optimal torque [N m] (0: none on it; :attr:`GroundParams.reserve_torques`); ``root_madr``
``(nv, 6)`` the free root's columns of the mass matrix in ``MjData.M`` (:func:`root_mass_index`; -1 entries
without a root) and ``mass_size`` the length of ``M`` [-]; ``residual_box``
(6,) ``ON``: each residual unknown's bound, in optimal forces (:attr:`GroundParams.residual_bound_bw`);
``constrain`` the stance contacts' acceleration rows (:attr:`GroundParams.contact_constraint` ``SOFT``, a
runtime value: one kernel for both), ``give_weight`` the joints' give weight, ``mass_adr`` ``(nv, nv)`` the index into ``MjData.M`` of each entry of the
mass matrix (-1: structurally zero; :func:`mass_index`); the balance task (:attr:`GroundParams.balance_task`, a runtime
value): ``balance`` on, ``com_weight``, ``com_kp`` [1/s^2], ``com_kd`` [1/s], ``zmp_margin`` [m], ``am_weight``,
``am_rate`` [1/s], ``root_body`` the free root's body (its subtree's centre of mass), ``gravity`` ``|g|`` [m/s^2],
``mass`` the subtree's [kg], ``period`` the control period [s] (0: no ``J_com' q'`` term), ``zmp_soft`` [m]
:attr:`GroundParams.zmp_soft`."""

GroundArgs = namedtuple("GroundArgs", (
    "on", "layout", "work", "consts", "root_dof", "root_qpos", "root_integral", "root_v", "root_error",
    "root_tmp", "points"))
"""The ground argument of :func:`limbctl.control.law.law_period`: ``on`` (false: a hanging body,
:func:`limbctl.control.law.ground_off`), the :class:`EfcLayout`, the state's :class:`GroundArrays`, the
:class:`GroundConsts`, the free root's ``qvel`` and ``qpos`` addresses, and its PID integrals [m s, rad s],
acceleration, error and work (6 each; :func:`root_acceleration`), and the law's contact points
(:class:`limbctl.control.contact_points.PointArgs`; ``points.on`` false: MuJoCo's contacts)."""

GroundRecord = namedtuple("GroundRecord", (
    "root_ref", "root_q", "contact_force", "contact_force_applied", "contact_gap", "root_wrench", "contact_rows",
    "fall_drop", "fall_cos_half_turn", "reserve", "point_force", "point_qfrc", "give_max", "passes_out"))
"""A chunk's ground record (:func:`limbctl.control.law.run_periods`): the root's reference rows ``(N, 19)``
(:data:`ROOT_REF`); per row its ``qpos`` (7), the planned and the applied total contact force [N] (3
each, world frame: MuJoCo's ``efc_force`` on the same rows after the first ``mj_step2``), their gap [N],
the root wrench (6; residual applied, or unmet), the contact rows found; the fall limits (:func:`fell`:
drop [m], cosine of half the turn); ``reserve`` ``(N, n_c)`` the reserve torques [N m] (or no rows); with
the law's contact points ``point_force`` ``(N, P, 3)`` each point's planned force [N] and ``point_qfrc``
``(N, nv)`` their generalized force (or no rows); with the contact constraint, per row the largest joint give
``|g|`` [rad/s^2] and 1 where the :data:`STANCE_PASSES` ran out (an edge still leaving the stance; else 0)."""


@njit(cache=True, fastmath=False)  # not inline="always": Numba's IR inlining of this whole allocation cost a quarter of the
# law's compile (warm_mujoco_law 375 -> 286 s of CPU, the records the same to the bit; README, "Compile time of the law")
def ground_allocation(ma, da, lay, A, b, lo, hi, w, x, r, GW, GP, dof_ctl, dep_master, slope, damp_h, damping,
                      root_dof, n_c, v_root, v, PT):
    """The period's allocation with contacts and the root (module docstring): ``x`` (nu,) the next
    activations (warm start in, solution out), ``r`` (nr,) the rows' residual; ``A`` ``(nr, nu)``,
    ``b`` (nr,) the muscles' rows as :func:`limbctl.control.law.law_period` builds them (the root's
    rows: zero columns, ``tau`` of the root with ``v_root`` in it for ``ON``, without for ``OFF``); ``A`` is
    read at each muscle's rows ``GW.pat_rows[j, :GW.pat_cnt[j]]`` only (``pat_cnt[j] < 0``: all rows), zero
    elsewhere.
    ``GW``: the state's :class:`GroundArrays`; ``GP``: the :class:`GroundConsts`; ``lay``: the
    :class:`EfcLayout`; ``v_root`` (6,) the PID's root acceleration, ``v`` (nr,) the law's accelerations
    of its rows (:func:`contact_prediction`). ``PT``: the law's contact points
    (:func:`limbctl.control.contact_points.point_columns`; ``PT.on`` false: MuJoCo's rows); with them the
    edge forces are drawn toward the law's own last period's (no MuJoCo target) and their generalized force
    is left in ``GW.qfrc_points`` for the loop to apply. ``GP.constrain`` (``OFF``, MuJoCo's rows): the
    contact constraint (:func:`constraint_columns`, the joints' gives in ``GW.joint_give``, the stance in
    ``GW.stance``), the allocation repeated while an edge leaves the stance (:data:`STANCE_PASSES`).
    Returns the solver's status."""
    Ab, lob, hib, wb, cb, xb, rb, work = GW.Ab, GW.lob, GW.hib, GW.wb, GW.cb, GW.xb, GW.rb, GW.work
    rows, J, C, f, s = GW.rows, GW.contact_cols, GW.root_cols, GW.force, GW.root_unknowns
    wrench, info, f_app = GW.wrench, GW.info, GW.f_applied
    off, bw, w_f, f_max, w_s, s_max = (GP.off, GP.body_weight, GP.contact_weight, GP.contact_max, GP.root_weight,
                                       GP.unknown_max)
    fopt, w_t, t_res = GP.residual_opt, GP.track_weight, GP.reserve_torque
    nr, nu = A.shape
    kmax = rows.shape[0]
    pts = PT.on
    if pts:
        n_found = point_columns(ma, da, PT, dof_ctl, dep_master, slope, nr, rows, J, GW.edge_qfrc, GW.edge_scale,
                                GW.f_prev, GW.edge_cap)
    else:
        n_found = contact_columns(da, lay, GP.sparse, dof_ctl, dep_master, slope, nr, rows, J)
    nk = min(n_found, kmax)
    n_res = n_c if t_res > 0.0 else 0
    cons = GP.constrain and off and not pts  # the stance contacts' acceleration constraint (ContactConstraint.SOFT)
    stance = GW.stance
    plan = off and not pts and GW.foot_plan.shape[0] > 0  # the reference's stance per foot (StanceSource.REFERENCE)
    if plan:  # a foot the reference lifts gives no edge; SOFT's passes take out those the plan would pull on
        planned_stance(da, lay, GW, rows, nk, stance)
    elif cons:  # every edge MuJoCo reports starts in the stance; the passes take out those the plan would pull on
        for k in range(nk):
            stance[k] = 1.0
    n_g = n_c if cons else 0
    n_t = 0  # the balance task's rows (BalanceTask.COM), each with its slack column
    if cons and GP.balance:
        n_t = NT if GP.am_weight > 0.0 else 2
    m0 = nu + nk + 6 + n_res + n_g
    m = m0 + n_t
    n_rows = nr + n_t
    Ag = Ab[:n_rows * m].reshape((n_rows, m))
    bb = GW.b_ext
    pc, pr = GW.pat_cnt, GW.pat_rows  # the muscles' rows: their moment arms' (law_period's; -1: all rows)
    for i in range(nr):
        for j in range(nu):
            Ag[i, j] = 0.0
        for k in range(nk):
            Ag[i, nu + k] = J[i, k] * bw
        for t in range(n_t):
            Ag[i, m0 + t] = 0.0
    for j in range(nu):  # A's muscle columns at their rows only (law_period writes A there alone)
        if pc[j] < 0:
            for i in range(nr):
                Ag[i, j] = A[i, j]
        else:
            for p in range(pc[j]):
                i = pr[j, p]
                Ag[i, j] = A[i, j]
    if off:
        root_mass_columns(da, lay, GP.root_madr, GP.mass_size, root_dof, dof_ctl, dep_master, slope, damp_h, damping,
                          C)
        for i in range(nr):
            for q in range(6):
                Ag[i, nu + nk + q] = -C[i, q]
    else:
        for i in range(nr):
            for q in range(6):
                Ag[i, nu + nk + q] = fopt[q] if i == n_c + q else 0.0
    for j in range(nu):
        lob[j], hib[j], wb[j], cb[j], xb[j] = lo[j], hi[j], w[j], 0.0, x[j]
    fprev = GW.f_prev
    if pts:  # the law's points: toward the law's own force on the same point edge the period before
        track = False
    elif GP.predict:  # toward MuJoCo's own force at the planned acceleration
        contact_prediction(da, lay, rows, J, nk, v, n_c, v_root, off, f_app)
        track = w_t > 0.0
    else:  # the same rows as last period: toward what MuJoCo applied
        track = w_t > 0.0 and info[INFO_APPLIED_ROWS] == nk
    for k in range(nk):
        j = nu + k
        lob[j], hib[j] = 0.0, f_max
        if cons:  # not an unknown: a stance edge's force is MuJoCo's D (aref - J qdd), another's 0
            hib[j], wb[j], cb[j] = 0.0, w_f, 0.0
        elif track:
            wb[j], cb[j] = w_t, min(max(f_app[k] / bw, 0.0), f_max)
        elif pts:  # the points' strength ramp, and w_t toward last period's force on the same edge (0: new)
            wr = w_f * GW.edge_scale[k]
            hib[j] = min(f_max, GW.edge_cap[k] if GW.edge_cap[k] >= 0.0 else 0.0)
            wb[j] = wr + w_t
            cb[j] = min(max(w_t * fprev[rows[k]] / bw / (wr + w_t), 0.0), hib[j])
        else:
            wb[j], cb[j] = w_f, 0.0
        if plan and stance[k] == 0.0:  # NONE: a lifted foot's edge carries no planned force
            hib[j], cb[j] = 0.0, 0.0
        xb[j] = cb[j]
    for q in range(6):
        j = nu + nk + q
        s_box = s_max if off else GP.residual_box[q]
        lob[j], hib[j], wb[j] = -s_box, s_box, (w_s if off else 1.0)
        cb[j] = v_root[q] if off else 0.0
        xb[j] = cb[j]
    for i in range(nr):  # reserve torques: optimal torque t_res on its joint's row (written along Ag's rows)
        for c in range(n_res):
            Ag[i, nu + nk + 6 + c] = GP.reserve_opt[c] if i == c else 0.0
    for c in range(n_res):  # weight 1 (as a muscle's activation)
        j = nu + nk + 6 + c
        t_c = GP.reserve_opt[c]
        lob[j], hib[j], wb[j], cb[j], xb[j] = (-s_max if t_c > 0.0 else 0.0), (s_max if t_c > 0.0 else 0.0), 1.0, 0.0, 0.0
    last = work.shape[0] - 1
    if work[last] != nk:  # another set of columns: the least-squares starts are of another problem
        work[4] = work[5] = 0.0
        work[last] = nk
    if cons:  # the stance edges' forces in the dynamics; an edge the plan would pull on leaves the stance
        joint_mass_columns(da, lay, GP.mass_adr, GP.mass_size, dof_ctl, dep_master, slope, damp_h, damping, n_c,
                           GW.joint_cols)
        for c in range(n_c):
            j = nu + nk + 6 + n_res + c
            lob[j], hib[j], wb[j], cb[j], xb[j] = -s_max, s_max, GP.give_weight, 0.0, 0.0
        if n_t > 0:
            balance_targets(ma, da, lay, GW, GP, rows, J, nk, dof_ctl, dep_master, slope)
            for t in range(n_t):
                j = m0 + t
                lob[j], hib[j], cb[j], xb[j] = -s_max, s_max, 0.0, 0.0
                wb[j] = GP.com_weight if t < 2 else GP.am_weight
        status = 0
        left = 0
        for _ in range(STANCE_PASSES):
            constraint_columns(da, lay, rows, J, nk, stance, v, b, n_c, nu, n_res, C, GW.joint_cols, Ag, bb)
            if n_t > 0:
                task_rows(da, lay, rows, J, nk, stance, v, n_c, nu, n_res, n_t, GW.task_cols, GW.task_target, m0,
                          Ag, bb)
            status = static_optimization_toward(Ag, bb[:n_rows], lob[:m], hib[:m], wb[:m], cb[:m], xb[:m],
                                                rb[:n_rows], work)
            left = stance_forces(da, lay, rows, J, nk, stance, v, n_c, nu, n_res, bw, xb)
            if left == 0:
                break
        info[INFO_PASSES_OUT] = 1.0 if left > 0 else 0.0
    else:
        if pts or not GP.sparse:  # the law's points' edges, or a dense efc_J (every DOF: all rows): scanned
            for j in range(nu, nu + nk):
                pc[j] = -1
        else:  # MuJoCo's sparse edges: their Jacobian rows' DOFs' (the full body's: 16 DOFs, ~12 of 77 rows)
            contact_rows(da, lay, dof_ctl, dep_master, rows, nk, nu, pc, pr)
        for j in range(nu + nk, nu + nk + 6):  # the root's: all rows
            pc[j] = -1
        for c in range(n_res):  # a reserve's: its joint's
            pc[nu + nk + 6 + c] = 1
            pr[nu + nk + 6 + c, 0] = c
        jd = nu + nk  # OFF: the root's six columns are dense (-C), summed into the Hessian by rows
        status = solve_pattern(Ag, b, lob[:m], hib[:m], wb[:m], cb[:m], xb[:m], rb, work, pc, pr, jd,
                               jd + 6 if off else jd)
    for j in range(nu):
        x[j] = xb[j]
    for i in range(nr):
        r[i] = rb[i]
    for k in range(nk):
        f[k] = xb[nu + k] * bw
    for q in range(6):
        s[q] = xb[nu + nk + q]
    reserve = GW.reserve
    for c in range(reserve.shape[0]):
        reserve[c] = GP.reserve_opt[c] * xb[nu + nk + 6 + c] if c < n_res else 0.0
    give = GW.joint_give
    give_max = 0.0
    for c in range(give.shape[0]):
        give[c] = xb[nu + nk + 6 + n_res + c] if c < n_g else 0.0
        give_max = max(give_max, abs(give[c]))
    info[INFO_GIVE_MAX] = give_max
    if off:  # the root wrench the contacts could not give: M_rr (s* - s), not applied
        for q in range(6):
            acc = 0.0
            for p in range(6):
                acc += C[n_c + q, p] * (v_root[p] - s[p])
            wrench[q] = acc
    else:
        for q in range(6):
            wrench[q] = fopt[q] * s[q]
    info[INFO_FOUND], info[INFO_TAKEN], info[INFO_PLANNED] = n_found, nk, 1.0
    for i in range(3):  # the planned total contact force [N], world frame (the root's translational rows)
        acc = 0.0
        for k in range(nk):
            acc += J[n_c + i, k] * f[k]
        info[INFO_PLAN + i] = acc
    if pts:  # applied = planned: the record's applied force is the plan, its gap 0
        point_forces(PT, rows, f, nk, GW.edge_qfrc, GW.qfrc_points, GW.point_force)
        for i in range(fprev.shape[0]):
            fprev[i] = 0.0
        for k in range(nk):
            fprev[rows[k]] = f[k]
        for i in range(3):
            info[INFO_APPLIED + i] = info[INFO_PLAN + i]
    return status


@njit(cache=True, inline="always")
def planned_stance(da, lay, GW, rows, nk, stance):
    """``stance`` ``(nk,)`` out: 0 for each contact edge ``rows[k]`` of a geom on a foot the reference lifts (or is
    about to lift) at the state's period, 1 for any other (:attr:`GroundParams.stance_from` ``REFERENCE``). The
    period's row of ``GW.foot_plan`` is the state's time ``mjData.time`` from ``info[INFO_PLAN_T0]`` at
    ``info[INFO_PLAN_RATE]`` rows a second (held at its ends); each edge's contact (``efc_id``) names its two geoms
    (``mjContact.geom``), ``GW.geom_foot`` their feet: a foot flagged 0 (lifted) drops the edge, 1 (planted) or
    another value keeps it (:func:`with_foot_plan`)."""
    plan, geom_foot, info = GW.foot_plan, GW.geom_foot, GW.info
    t = carray(_ptr_f8(da + lay.time), 1)[0]
    i = min(max(int(round((t - info[INFO_PLAN_T0]) * info[INFO_PLAN_RATE])), 0), plan.shape[0] - 1)
    nefc = _i4(da + lay.nefc)
    efc_id = carray(_ptr_i4(_u8(da + lay.efc_id)), nefc)
    con = _u8(da + lay.contact)
    ng, nf = geom_foot.shape[0], plan.shape[1]
    for k in range(nk):
        stance[k] = 1.0
        g = carray(_ptr_i4(con + efc_id[rows[k]] * lay.contact_size + lay.contact_geom), 2)
        for side in range(2):
            foot = geom_foot[g[side]] if 0 <= g[side] < ng else -1
            if 0 <= foot < nf and plan[i, foot] == 0.0:
                stance[k] = 0.0


def with_foot_plan(work, plan: np.ndarray, t0: float, dt: float, geom_foot: np.ndarray):
    """The ground work ``work`` (a :class:`GroundArrays`) with the reference's stance per foot: ``plan`` ``(P, S)``
    [-] each foot's flag per period (1 planted, 0 lifted; :func:`planned_stance`), its first row at the state's time
    ``t0`` [s] and one row every ``dt`` [s]; ``geom_foot`` ``(ngeom,)`` int the foot (column of ``plan``) of each geom
    (-1: none). An empty ``plan`` restores MuJoCo's stance."""
    plan = np.ascontiguousarray(np.asarray(plan, dtype=np.float64))
    geom_foot = np.ascontiguousarray(np.asarray(geom_foot, dtype=np.int64))
    if plan.ndim != 2 or geom_foot.ndim != 1 or geom_foot.size == 0:
        raise LimbctlError(f"foot plan must be (periods, feet) with a (ngeom,) foot index, got {plan.shape} and "
                           f"{geom_foot.shape}")
    if not (math.isfinite(dt) and dt > 0 and math.isfinite(t0)):
        raise LimbctlError(f"foot plan: dt must be > 0 s and t0 finite, got dt={dt!r}, t0={t0!r}")
    work.info[INFO_PLAN_T0], work.info[INFO_PLAN_RATE] = float(t0), 1.0 / float(dt)
    return work._replace(foot_plan=plan, geom_foot=geom_foot)


STANCE_PASSES = 4
""":attr:`ContactConstraint.SOFT`: allocations per period at most [-]; after each, a stance edge whose force the
plan makes negative (a pull) leaves the stance (an active-set step on MuJoCo's complementarity ``f >= 0``)."""


@njit(cache=True, inline="always")
def constraint_columns(da, lay, rows, J, nk, stance, v, b, n_c, nu, n_res, C, Mc, Ag, bb):
    """The contact constraint of :attr:`ContactConstraint.SOFT` in the allocation's rows ``Ag`` ``(nr, m)``, ``bb``.

    A loaded pyramid edge ``k`` of MuJoCo's soft contact has the force ``f_k = D_k (aref_k - J_k qacc)`` (its
    constraint acceleration ``J_k qacc``, stabilized toward ``aref = -b J q' - k r``; Todorov 2014, *Convex and
    analytically-invertible dynamics with contacts and constraints*; :func:`contact_prediction`). With the
    law's accelerations ``a`` (the joints' ``v + g``, the root's ``s``) each stance edge's force is that of
    ``a``, substituted into the dynamics rows::

        R (F_p + G a') - (C + J D J_r^T) s - (M_j + J D J_j^T) g = b - J D (aref - J_j^T v)

    (``J`` the stance edges' columns, :func:`contact_columns`; ``D`` theirs ``efc_D``; ``C`` the root's mass
    columns, :func:`root_mass_columns`; ``M_j`` the joints', :func:`joint_mass_columns`): the root's
    acceleration and the joints' gives are those for which MuJoCo's contacts give the plan's forces, so the
    stance foot moves as MuJoCo will move it. Columns ``nu + nk + q`` (``s``) and ``nu + nk + 6 + n_res + c``
    (``g``) and ``bb`` are rewritten from ``C``, ``Mc`` and ``b`` (the pass may be repeated with another stance)."""
    nr = J.shape[0]
    nefc = _i4(da + lay.nefc)
    Dv = carray(_ptr_f8(_u8(da + lay.efc_D)), nefc)
    aref = carray(_ptr_f8(_u8(da + lay.efc_aref)), nefc)
    g0 = nu + nk + 6 + n_res
    for i in range(nr):
        bb[i] = b[i]
        for q in range(6):
            Ag[i, nu + nk + q] = -C[i, q]
        for c in range(n_c):
            Ag[i, g0 + c] = -Mc[i, c]
    for k in range(nk):
        if stance[k] == 0.0:
            continue
        e = rows[k]
        d = Dv[e]
        f0 = aref[e]  # the edge's force per D at the joints' v and no root acceleration
        for c in range(n_c):
            f0 -= J[c, k] * v[c]
        f0 *= d
        for i in range(nr):
            jik = J[i, k]
            if jik == 0.0:
                continue
            bb[i] -= jik * f0
            djk = d * jik
            for q in range(6):
                Ag[i, nu + nk + q] -= djk * J[n_c + q, k]
            for c in range(n_c):
                Ag[i, g0 + c] -= djk * J[c, k]


@njit(cache=True, inline="always")
def stance_forces(da, lay, rows, J, nk, stance, v, n_c, nu, n_res, bw, xb):
    """After a pass of :func:`constraint_columns`: each stance edge's planned force ``D_k (aref_k - J_k a)`` into
    ``xb[nu + k]`` [body weights] (``a`` the solution's: the joints' ``v + g``, the root's ``s``), 0 for another
    edge. An edge whose force is negative (the plan would pull on the floor) leaves the stance and gets 0.
    Returns their number (0: the stance is MuJoCo's complementarity at the plan)."""
    nr = J.shape[0]
    nefc = _i4(da + lay.nefc)
    Dv = carray(_ptr_f8(_u8(da + lay.efc_D)), nefc)
    aref = carray(_ptr_f8(_u8(da + lay.efc_aref)), nefc)
    s0, g0 = nu + nk, nu + nk + 6 + n_res
    out = 0
    for k in range(nk):
        xb[nu + k] = 0.0
        if stance[k] == 0.0:
            continue
        e = rows[k]
        ja = 0.0
        for i in range(nr):
            ja += J[i, k] * (xb[s0 + i - n_c] if i >= n_c else v[i] + xb[g0 + i])
        f = Dv[e] * (aref[e] - ja)
        if f < 0.0:
            stance[k] = 0.0
            out += 1
        else:
            xb[nu + k] = f / bw
    return out


@njit(cache=True, inline="always")
def record_period_start(GREC, k, qpos, rq, info, wrench):
    """Row ``k`` of a ground record at the period's start, after its allocation: the root's pose (``qpos`` from
    ``rq``, 7), the planned total contact force (``info[INFO_PLAN:]``, 3), the root wrench (6), the contact rows
    found, the largest joint give and whether the stance passes ran out; the applied force and the gap zeroed until
    the step gives them (:func:`contact_gap`)."""
    for i in range(7):
        GREC.root_q[k, i] = qpos[rq + i]
    for i in range(3):
        GREC.contact_force[k, i] = info[INFO_PLAN + i]
        GREC.contact_force_applied[k, i] = 0.0
    for i in range(6):
        GREC.root_wrench[k, i] = wrench[i]
    GREC.contact_rows[k] = int(info[INFO_FOUND])
    GREC.contact_gap[k] = 0.0
    GREC.give_max[k] = info[INFO_GIVE_MAX]
    GREC.passes_out[k] = info[INFO_PASSES_OUT]


@njit(cache=True, inline="always")
def contact_gap(da, lay, GW, n_c):
    """After ``mj_step2`` (the same constraint rows): MuJoCo's total contact force on the rows the law
    planned into ``info[INFO_APPLIED:INFO_APPLIED + 3]`` [N], and the gap ``|F_plan - F_applied|`` [N] returned."""
    info, rows, J, f_app = GW.info, GW.rows, GW.contact_cols, GW.f_applied
    force = efc_force_view(da, lay)
    nk = int(info[INFO_TAKEN])
    gap = 0.0
    for i in range(3):
        acc = 0.0
        for k in range(nk):
            acc += J[n_c + i, k] * force[rows[k]]
        info[INFO_APPLIED + i] = acc
        gap += (info[INFO_PLAN + i] - acc) ** 2
    for k in range(nk):
        f_app[k] = force[rows[k]]
    info[INFO_APPLIED_ROWS] = nk
    return math.sqrt(gap)


ROOT_ACC_MAX = 1e3
"""``OFF``: bound on each root acceleration unknown [m/s^2, rad/s^2] (100 g: no bound in practice)."""


def reserve_optimal(params: GroundParams, names: Sequence[str], joints: Sequence[str] | None = None) -> np.ndarray:
    """Each controlled DOF's reserve optimal torque [N m] ``(n_c,)``, in the order of ``names``, the DOFs' names
    (:attr:`limbctl.plants.mujoco_model.MuJoCoModel.dof_names`: a hinge's joint name, a ball joint's ``NAME:x``,
    ``NAME:y``, ``NAME:z``): :attr:`GroundParams.reserve_torque`, overridden per :attr:`GroundParams.reserve_torques`,
    each of whose names is a joint's (``joints``: each DOF's joint, :attr:`~limbctl.plants.mujoco_model.MuJoCoModel.
    controlled_names`, default ``names``; each of its DOFs) or a DOF's (that DOF, over its joint's). A name among
    neither raises :class:`LimbctlError`."""
    names = list(names)
    joints = names if joints is None else list(joints)
    if len(joints) != len(names):
        raise LimbctlError(f"reserve_optimal: joints must give each of the {len(names)} DOFs' joint, got {len(joints)}")
    out = np.full(len(names), float(params.reserve_torque))
    for name, _ in params.reserve_torques:
        if name not in names and name not in joints:
            raise LimbctlError(f"reserve_torques: {name!r} is not a controlled joint or DOF of the model "
                               f"(allowed: {', '.join(dict.fromkeys([*joints, *names]))})")
    for of in (joints, names):  # a joint's entries, then a DOF's, which win
        for name, value in params.reserve_torques:
            out[[i for i, n in enumerate(of) if n == name]] = float(value)
    return out


def residual_optimal(params: GroundParams, m: mujoco.MjModel) -> np.ndarray:
    """The residuals' optimal forces and moments ``(6,)`` [N, N m] on the free root's DOFs (translations
    in the world frame): :attr:`GroundParams.residual_force` on each axis but the one along gravity,
    which takes :attr:`GroundParams.residual_force_vertical` (when set), :attr:`GroundParams.residual_moment`
    on each rotation (CMC's residual actuators, ``gait2392_CMC_Actuators.xml``: FX/FZ 100, FY 200 N)."""
    fopt = np.array([params.residual_force] * 3 + [params.residual_moment] * 3, dtype=float)
    if params.residual_force_vertical is not None:
        fopt[int(np.argmax(np.abs(m.opt.gravity)))] = float(params.residual_force_vertical)
    return fopt


def residual_box(params: GroundParams, bw: float, fopt: np.ndarray) -> np.ndarray:
    """Each residual unknown's bound ``(6,)`` in optimal forces: :attr:`GroundParams.residual_max`, and on the
    three forces at most :attr:`GroundParams.residual_bound_bw` body weights (``bw`` [N]) when set (divided by
    ``sqrt(3)`` with :attr:`GroundParams.residual_bound_shape` ``VECTOR``: the vector's magnitude within it)."""
    box = np.full(6, float(params.residual_max))
    if params.residual_bound_bw is not None:
        share = 1.0 / math.sqrt(3.0) if params.residual_bound_shape is ResidualBound.VECTOR else 1.0
        box[:3] = np.minimum(box[:3], params.residual_bound_bw * share * bw / fopt[:3])
    return box


def ground_consts(params: GroundParams, m: mujoco.MjModel, controlled: Sequence[str] | None = None,
                  joints: Sequence[str] | None = None, *, period: float) -> GroundConsts:
    """The :class:`GroundConsts` of ``params`` on the model ``m``; ``controlled`` the controlled DOFs' names and
    ``joints`` each one's joint, in the law's order (needed for :attr:`GroundParams.reserve_torques`;
    :func:`reserve_optimal`); ``period`` the control period [s] (the balance task's ``J_com' q'`` by the
    Jacobian's change over it: required, since 0 would drop that term)."""
    check_positive("period", period, "s")
    bw = float(mujoco.mj_getTotalmass(m) * np.linalg.norm(m.opt.gravity))
    if not bw > 0:
        raise LimbctlError("a body on the ground needs gravity and mass (its body weight m g is 0)")
    fopt = residual_optimal(params, m)
    if controlled is None:
        if params.reserve_torques or params.reserve_torque > 0:
            raise LimbctlError("reserve torques need the controlled joints' names (ground_consts(controlled=...))")
        controlled = [""]
    t_opt = reserve_optimal(params, list(controlled), joints)
    if params.contacts is ContactModel.MUJOCO and m.opt.cone != int(mujoco.mjtCone.mjCONE_PYRAMIDAL):
        raise LimbctlError("a body on the ground needs the pyramidal friction cone (<option cone=\"pyramidal\"/>): "
                           "its contact rows are then the pyramid's edges, each force >= 0")
    off = params.residuals is ResidualMode.OFF
    root = find_root(m)
    madr = root_mass_index(m, root.dof) if root is not None else np.full((m.nv, 6), -1, dtype=np.int64)
    root_body = int(m.jnt_bodyid[root.joint]) if root is not None else 0
    g = float(np.linalg.norm(m.opt.gravity))
    if params.balance_task is BalanceTask.COM and not (m.opt.gravity[0] == 0 and m.opt.gravity[1] == 0 and m.opt.gravity[2] < 0):
        raise LimbctlError("balance_task=com needs gravity along -z (its centre-of-mass rows are the world's x and y)")
    return GroundConsts(off=off, sparse=bool(mujoco.mj_isSparse(m)), body_weight=bw,
                        contact_weight=float(params.contact_weight), contact_max=float(params.contact_max_bw),
                        root_weight=float(params.root_weight),
                        unknown_max=ROOT_ACC_MAX if off else float(params.residual_max), residual_opt=fopt,
                        track_weight=float(params.contact_track_weight), reserve_torque=float(t_opt.max()),
                        predict=params.contact_target is ContactTarget.PREDICTED, reserve_opt=t_opt, root_madr=madr,
                        mass_size=int(np.sum(m.M_rownnz)), residual_box=residual_box(params, bw, fopt),
                        constrain=params.contact_constraint is ContactConstraint.SOFT,
                        give_weight=float(params.joint_give_weight), mass_adr=mass_index(m),
                        balance=params.balance_task is BalanceTask.COM, com_weight=float(params.com_weight),
                        com_kp=float(params.com_frequency) ** 2, com_kd=2.0 * float(params.com_frequency),
                        zmp_margin=float(params.zmp_margin), am_weight=float(params.angmom_weight),
                        am_rate=float(params.angmom_rate), root_body=root_body, gravity=g,
                        mass=float(m.body_subtreemass[root_body]) if root is not None else 1.0,
                        period=float(period), zmp_soft=float(params.zmp_soft))


def no_layout() -> EfcLayout:
    """An :class:`EfcLayout` of zeros, for a body with no contacts (never read): :func:`efc_layout`'s type."""
    return EfcLayout(*([0] * len(EfcLayout._fields)))
