"""The loop that drives the law (:mod:`limbctl.control.law`) on a model: :class:`MuscleLoop`, the
single owner of ``dt`` and the substeps, with its parameters (:class:`LawParams`) and the state it
advances (:class:`LoopState`); its record is :mod:`limbctl.loop.record`.

State apart from model: :meth:`MuscleLoop.start` makes a :class:`LoopState` (``MjData``, PID
integrals, the allocation's warm start, the pairs' muscle state, the period index) and
:meth:`MuscleLoop.advance` steps it by a chunk of reference rows, with applied body wrenches
(``xfrc``) and generalized forces (``qfrc``) per period and observers called per chunk or per
period; :meth:`MuscleLoop.run` is one start and one advance. :meth:`MuscleLoop.control` is one period's
excitations for a caller who steps MuJoCo themselves (:func:`~limbctl.control.law.run_periods` on one
row, :data:`~limbctl.control.law.K_CONTROL`: ``mj_step1``, then :func:`~limbctl.control.law.law_period`). The compiled segments are
:func:`~limbctl.control.law.run_periods` (MuJoCo's muscles) and
:func:`~limbctl.control.pair_law.run_pair_periods` (limbctl's Hill pairs); the Python-stepped path
(``compiled=False``) calls the period function once per period and MuJoCo's Python bindings to
step -- the same arithmetic, tested equal.

:func:`measure_overhead` times the compiled loop against MuJoCo's bare ``mj_step`` replaying the
loop's excitations (the figure of issue 11: the law's cost over the model's own).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import weakref
from dataclasses import dataclass
from types import SimpleNamespace
from typing import NamedTuple

import mujoco
import numpy as np
from numba import njit

from limbctl.control.allocation import make_work, static_optimization
from limbctl.control.controller import Allocation, Linearization, PIDGains
from limbctl.control.ground import (
    INFO_APPLIED,
    INFO_APPLIED_ROWS,
    INFO_PLANNED,
    ROOT_REF,
    ContactConstraint,
    GroundArgs,
    GroundArrays,
    GroundParams,
    GroundRecord,
    GroundWork,
    ResidualMode,
    StanceSource,
    contact_gap,
    efc_layout,
    extended_dof_ctl,
    find_root,
    fell,
    ground_consts,
    with_foot_plan,
)
from limbctl.control.contact_points import ContactModel, contact_points, points_off, points_static, points_tuple
from limbctl.control.law import (
    CTL_DIVERGED,
    CTL_REF_NONFINITE,
    CTL_REF_RANGE,
    DIVERGED,
    K_CONTROL,
    ST_EXACT,
    LawWork,
    PeriodStatus,
    ground_off,
    _reference_ok,
    law_divergence,
    run_periods,
    stiffness_work,
)
from limbctl.control.pair_law import pair_ground_arrays, pair_law_period, run_pair_ground_periods, run_pair_periods
from limbctl.errors import LimbctlError, check_enum, check_positive
from limbctl.loop.record import _F8, _REC_FIELDS, LoopResult, _period_rows, _record, _rows
from limbctl.plants.hill_pairs import HillPairs, PairState, PairWork, pair_model_tuple, pair_step_python
from limbctl.plants.mujoco_model import MuJoCoModel
from limbctl.plants.mujoco_terms import data_arrays, evaluate, mj_step, model_arrays
from limbctl.plants.plant import timesteps_per_period
from limbctl.plants.divergence import (
    DIV_OK, NO_STATE, NO_WARNINGS, Q_BEYOND_RANGE, QD_MAX, divergence_error, state_divergence)
from limbctl.plants.mujoco_model import MJ_MAXVAL
from limbctl.plants.skeleton import mujoco_log_off
from limbctl.stability import check_control_period

AFTER_ROW_K_LAST = 10
"""The position of ``k_last`` (:data:`limbctl.control.law.K_CONTROL` there) in :attr:`ControlArgs.after_row`."""


class ControlArgs(NamedTuple):
    """What :meth:`MuscleLoop.control` keeps of the state it last saw (``MuscleLoop._control``): the arrays it
    checked once (a new state, or one whose arrays were replaced, is checked again) and the arguments of
    :func:`~limbctl.control.law.run_periods` (one period, :data:`~limbctl.control.law.K_CONTROL`) around the
    reference row."""

    state: LoopState
    data: mujoco.MjData
    integral: np.ndarray
    """``state.integral`` as checked."""
    warm_start: np.ndarray
    work: object
    """``state.work`` as checked."""
    stiffness: np.ndarray
    """The stiffness targets as checked (``state.stiffness``)."""
    stiffness_work: np.ndarray
    row_shape: tuple
    """``(3, n_c)``: the reference row's shape."""
    before_row: tuple
    """``run_periods``' arguments before the row: model and data addresses, ``ModelArrays``, ``DataArrays``,
    ``LawArrays``, ``StiffnessArrays``, warm start, weights."""
    after_row: tuple
    """Its arguments after the row (``row[None]``, one period): gains, integral, damping, timestep, substeps,
    ``dt``, ``k0, k1, k_last = 0, 1, K_CONTROL``, a one-row record, no applied forces, the ground's arguments and
    the joints' ranges [rad]."""
    excitation: np.ndarray
    """The kernel's excitation array, copied out per call."""
    kernel: object
    """``run_periods``' compiled entry for these arguments' types (``Dispatcher.compile``: compiled, or loaded
    from Numba's cache, once), called directly: the dispatcher would type every argument on every call (the
    named tuples' arrays one by one, in Python: ~10 us a call), and these are fixed once checked (the row is
    checked per call: a float64 C-contiguous ``(3, n_c)`` array)."""


class Weights(enum.Enum):
    """Weights ``w`` of the static-optimization cost ``sum w_j a_j^2``."""

    UNIFORM = "uniform"
    """``w = 1``: least sum of squared activations (Crowninshield & Brand 1981, with exponent 2)."""
    VOLUME = "volume"
    """``w`` proportional to muscle volume ``F_max l_opt`` (Happee 1994), normalized to mean 1."""


@dataclass(frozen=True)
class LawParams:
    """Parameters of the control law.

    Attributes
    ----------
    omega_n : float
        Closed-loop pole [rad/s]: every pole of the PID loop at ``-omega_n`` (default 20, the paper's
        reproduction in limbctl).
    dt : float
        Control period [s]; a whole multiple of the model's timestep (default 0.002 s, MyoSuite's timestep).
    weights : Weights
        Static-optimization weights.
    integral : bool
        Integral action (poles ``(s + omega_n)^3``) or none (``(s + omega_n)^2``).
    pid : PIDGains or None
        Explicit PID gains instead of the critically damped ones of ``omega_n``.
    pair_allocation : Allocation
        Hill pairs only (:class:`~limbctl.plants.hill_pairs.HillPairs`): the pulling muscle (exact) or
        the paper's pseudo-inverse (:func:`limbctl.control.pair_law.allocate_pair`).
    linearization : Linearization
        Hill pairs only: invert the muscles at the measured state (the paper) or along the reference.
    """

    omega_n: float = 20.0
    dt: float = 0.002
    weights: Weights = Weights.UNIFORM
    integral: bool = True
    pid: PIDGains | None = None
    pair_allocation: Allocation = Allocation.SELECT
    linearization: Linearization = Linearization.MEASURED

    def __post_init__(self) -> None:
        check_positive("omega_n", self.omega_n, "rad/s")
        check_positive("dt", self.dt, "s")
        check_enum("weights", self.weights, Weights)
        check_enum("pair_allocation", self.pair_allocation, Allocation)
        check_enum("linearization", self.linearization, Linearization)

    @property
    def gains(self) -> PIDGains:
        if self.pid is not None:
            return self.pid
        return PIDGains.critically_damped(self.omega_n, integral=self.integral)


def substeps(model: MuJoCoModel, dt: float) -> int:
    """Timesteps per control period; :class:`LimbctlError` unless ``dt`` is a whole multiple (>= 1) of it
    (:func:`limbctl.plants.plant.timesteps_per_period`)."""
    return timesteps_per_period(model.timestep, dt)


def activation_time_constants(model: MuJoCoModel | HillPairs) -> tuple[frozenset, bool]:
    """``(taus, early)``: the activation time constants [s] the stability check judges the loop over, and
    whether every muscle's force uses the activation after its step (MuJoCo's ``actearly``).

    Hill pairs: their ``tau_act`` and ``tau_deact`` (first-order activation, exact exponential). MuJoCo's
    muscles: the extremes of MuJoCo's activation-dependent constants (``mju_muscleDynamics``, Millard et
    al. 2013 eq. 4): ``tau_act (0.5 + 1.5 a)`` and ``tau_deact / (0.5 + 1.5 a)`` at ``a = 0`` and
    ``a = 1``, i.e. ``0.5 tau_act, 2 tau_act, 0.5 tau_deact, 2 tau_deact``. The map
    (:func:`limbctl.stability.loop_matrix`) integrates the activation on its exponential, MuJoCo steps it
    by Euler: the same to first order in ``timestep / tau``."""
    if isinstance(model, HillPairs):
        return frozenset(np.concatenate([model.tau_act.ravel(), model.tau_deact.ravel()]).tolist()), False
    taus = np.concatenate([0.5 * model.tau_act, 2.0 * model.tau_act, 0.5 * model.tau_deact, 2.0 * model.tau_deact])
    return frozenset(taus.tolist()), bool(np.all(model.actearly))


def _critical_wn(g: PIDGains) -> float | None:
    """``wn`` when ``g`` is :meth:`PIDGains.critically_damped` of it with integral action (to 1e-12
    relative), else None: the stability check's refusal then names ``--wn`` and its bound."""
    wn = g.kd / 3.0
    if g.ki > 0 and abs(g.kp - 3.0 * wn * wn) <= 1e-12 * g.kp and abs(g.ki - wn ** 3) <= 1e-12 * g.ki:
        return wn
    return None


@dataclass(frozen=True)
class ControlPeriod:
    """The loop's time, validated once (:meth:`of`): what :class:`MuscleLoop` alone owns.

    Attributes
    ----------
    dt : float
        Control period [s].
    n_sub : int
        Model timesteps per period (``dt / timestep``).
    timestep : float
        The model's timestep [s].
    radius : float
        Largest modulus of the linearized loop's poles at this period (< 1: stable;
        :func:`limbctl.stability.check_control_period`) [-].
    """

    dt: float
    n_sub: int
    timestep: float
    radius: float

    @classmethod
    def of(cls, model: MuJoCoModel | HillPairs, params: LawParams) -> ControlPeriod:
        """``params.dt`` on ``model``: :class:`LimbctlError` (one line) unless it is a whole multiple (>= 1)
        of the model's timestep and the discrete loop is stable at it with ``params``' gains (the
        refusal gives the largest pole modulus and the bound on ``wn dt``, or on ``dt`` for explicit
        gains). The map (:mod:`limbctl.stability`) has ``n_sub`` semi-implicit Euler substeps per period,
        each with the muscles' force at its start (at its end under ``actearly``), over
        :func:`activation_time_constants`."""
        taus, early = activation_time_constants(model)
        return cls.check(model.timestep, params, taus, early)

    @classmethod
    def check(cls, timestep: float, params: LawParams, taus, early: bool = False) -> ControlPeriod:
        """:meth:`of` from its ingredients: a model's ``timestep`` [s] and activation time constants
        ``taus`` [s] (``early``: MuJoCo's ``actearly`` on every muscle). For a caller that must refuse a
        period before the model exists (the avatar's is built with ``timestep = dt``)."""
        n_sub = timesteps_per_period(timestep, params.dt)
        g = params.gains
        radius = check_control_period(g.kp, g.kd, g.ki, params.dt, taus, n_sub=n_sub, wn=_critical_wn(g),
                                      early=early)
        return cls(dt=float(params.dt), n_sub=n_sub, timestep=float(timestep), radius=float(radius))


def weights_for(model: MuJoCoModel, mode: Weights) -> np.ndarray:
    """The cost weights ``w`` ``(nu,)`` of ``mode``."""
    if mode is Weights.UNIFORM or isinstance(model, HillPairs):
        return np.ones(model.nu)
    vol = model.f_max * model.l_opt
    return vol / vol.mean()



@dataclass
class LoopState:
    """What :meth:`MuscleLoop.advance` advances: everything that changes over a run, in arrays of its own
    (made by :meth:`MuscleLoop.start`; nothing here aliases a plant's or a controller's arrays, except the
    ``MjData`` a caller hands :meth:`MuscleLoop.start`, which is advanced in place by design). Time is the
    loop's (:class:`ControlPeriod`): the state keeps only the period index and which period it was made
    for. Set the targets through the loop (:meth:`MuscleLoop.set_stiffness`,
    :meth:`MuscleLoop.set_cocontraction`), which validates them once.

    Attributes
    ----------
    data : mujoco.MjData
        The model's state (``qpos, qvel, act, ctrl, time``; ``mj_step1`` current).
    integral : ndarray ``(n_c,)``
        The PID integrals of the tracking error [rad s].
    warm_start : ndarray ``(nu,)``
        The last allocation's activations, the next period's warm start [-].
    work : ndarray
        The allocation's multipliers (:func:`limbctl.control.allocation.make_work`), the next solve's warm start.
    period_index : int
        Index of the current period: the state is at ``t = period_index dt``. Written by the loop alone
        (:meth:`MuscleLoop.advance`, :meth:`MuscleLoop.control`).
    period : ControlPeriod
        The period of the loop that started the state (the loop's own object, not a copy of its ``dt``):
        a loop of another period refuses the state.
    diverged : bool
        The state left the finite numbers (:class:`SimulationDiverged` was raised); it cannot be advanced.
    muscles : PairState or None
        Hill pairs: the muscles' state (activations, short-range reference lengths); MuJoCo's muscles
        keep theirs in ``data.act``.
    cocontraction : ndarray ``(n_c,)``
        Hill pairs: per joint, the co-contraction level [-] the allocation reaches in the pair's null
        space (:func:`limbctl.control.pair_law.allocate_pair`); set it between chunks with
        :meth:`MuscleLoop.set_cocontraction`.
    stiffness : ndarray ``(n_c,)``
        Per controlled DOF, the target joint stiffness ``K = -d tau / d q`` of the muscles [N m/rad]
        (0: off), reached in the torque equality's null space within the activation box: Hill pairs in
        closed form (:func:`limbctl.control.pair_law.allocate_pair`), MuJoCo's muscles as an added
        equality row of the static optimization (:func:`law_period`). A target out of reach is flagged
        per period in :attr:`LoopResult.stiffness_unreachable`. Set it between chunks with
        :meth:`MuscleLoop.set_stiffness`.
    stiffness_work : ndarray or None
        MuJoCo's muscles: the stiffness-augmented allocation's warm start (:func:`stiffness_work`).
    root_z : ndarray ``(6,)`` or None
        A body on the ground: the free root's PID integrals [m s, rad s].
    root_hold : ndarray ``(19,)`` or None
        A body on the ground: the root reference row that holds its start pose (:data:`ROOT_REF`),
        what :meth:`MuscleLoop.advance` tracks when given no ``root_ref``.
    fell : float or None
        A body on the ground: the time it fell [s] (the root below or turned from its reference beyond
        :class:`~limbctl.control.ground.GroundParams`' limits); it cannot be advanced then.
    ground_work : GroundArrays or None
        A body on the ground: this state's :class:`~limbctl.control.ground.GroundArrays` (the contact
        allocation's warm start, the forces MuJoCo applied in the last period, the residual and reserves
        to apply), so two states on one loop do not share them.
    """

    data: mujoco.MjData
    integral: np.ndarray
    warm_start: np.ndarray
    work: np.ndarray
    period_index: int
    period: ControlPeriod
    diverged: bool = False
    muscles: PairState | None = None
    cocontraction: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    stiffness_work: np.ndarray | None = None
    root_z: np.ndarray | None = None
    root_hold: np.ndarray | None = None
    fell: float | None = None
    ground_work: GroundArrays | None = None

    @property
    def time(self) -> float:
        """Time of the state, ``period_index dt`` [s] (``dt`` the period's)."""
        return self.period_index * self.period.dt



def _notify(observers, chunk, state) -> None:
    for obs in observers:
        if getattr(obs, "per_period", False):
            for i in range(len(chunk)):
                obs(chunk.rows(i, i + 1), state)
        else:
            obs(chunk, state)


QUAT_NORM_TOL = 1e-6
"""A ball joint's reference quaternion must have unit norm within this [-] (:meth:`MuscleLoop.ball_reference_rows`):
a row farther off is a caller's mistake (not a quaternion normalized), refused rather than silently normalized."""


def _ground_root(ground, m: mujoco.MjModel):
    """The free root a ``ground`` law stands on (:func:`limbctl.control.ground.find_root`); one line if
    ``ground`` is not a :class:`GroundParams` or the model has no free root."""
    if not isinstance(ground, GroundParams):
        raise LimbctlError(f"ground must be a GroundParams or None, got {type(ground).__name__}")
    root = find_root(m)
    if root is None:
        raise LimbctlError("ground: the model has no free root (a free joint on a body of the world with "
                           "joints below it)")
    return root


class MuscleLoop:
    """The law driving one :class:`MuJoCoModel`: the single owner of ``dt`` and the substeps.

    Three ways to drive it: :meth:`run` (a whole reference from rest), :meth:`start` once then
    :meth:`advance` a chunk of periods at a time (references computed on the fly, pushes, observers
    such as a recorder or a live viewer called after each chunk), or :meth:`start` then
    :meth:`control` once per period in the caller's own ``mj_step`` loop.

    The loop validates ``params.dt`` once (:meth:`ControlPeriod.of`: a whole multiple of the model's
    timestep, and a period the discrete loop is stable at) and keeps it and the substeps for its life;
    references and runners take ``loop.dt``.

    Parameters
    ----------
    model : MuJoCoModel
    params : LawParams
    period : ControlPeriod, optional
        ``ControlPeriod.of(model, params)`` made already (a caller that needed the period before it
        could build the loop, e.g. to round a motion's times): taken as it is, not derived again.
    ground : GroundParams, optional
        A body on a free root with contacts (:mod:`limbctl.control.ground`): the root tracked on SO(3),
        MuJoCo's contact forces and a residual (or none) in the allocation. ``None`` (default): the
        root, if any, is left uncontrolled, and the law is the hanging body's, bit for bit.

    A body on the ground, as a caller builds it::

        m = load_mjmodel("myo:legs"); mdl = MuJoCoModel.from_mjmodel(m)
        loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.ON))
        state = loop.start(d=d)                      # d: standing on the floor, mj_step1 current
        root = loop.root_reference_rows(pos, quat, vel, acc)   # (n, 19); or None: hold the start pose
        res = loop.advance(state, ref, root_ref=root)          # ref (n, 3, n_c) as ever
        res.contact_force, res.contact_force_applied, res.contact_gap, res.root_wrench, res.root_q
        state.fell                                   # None, or the time of the fall
    """

    def __init__(self, model: MuJoCoModel, params: LawParams = LawParams(), period: ControlPeriod | None = None,
                 ground: GroundParams | None = None):
        self.model = model
        self.params = params
        if period is None:
            period = ControlPeriod.of(model, params)
        elif not (isinstance(period, ControlPeriod) and period.dt == params.dt and period.timestep == model.timestep):
            raise LimbctlError(f"period must be ControlPeriod.of(model, params) for dt = {params.dt:g} s and the "
                               f"model timestep {model.timestep:g} s, got {period!r}")
        self.period = period
        """The loop's :class:`ControlPeriod`."""
        self.n_sub = period.n_sub
        self.dt = period.dt
        g = params.gains
        self.gains = (float(g.kp), float(g.kd), float(g.ki))
        self.weights = weights_for(model, params.weights)
        """The allocation's cost weights ``w`` ``(nu,)`` [-] (:func:`weights_for`)."""
        self._range = np.ascontiguousarray(model.controlled_range, dtype=float)
        self.pairs = isinstance(model, HillPairs)
        """Whether the model is limbctl's Hill pairs (else MuJoCo's muscles)."""
        self._out_checked = None
        """``(weakref to out, rows, arrays)``: the last record :meth:`advance` checked (:meth:`_record`)."""
        self._views = None
        """``(d, views)``: the last ``MjData``'s buffers the Hill-pair kernel takes (:meth:`_advance_pairs`)."""
        self._fall = (math.inf, -1.0)
        """The kernel's fall limits ``(drop [m], cos of half the turn)`` (never met without a ground)."""
        self._control = None
        """The last state :meth:`control` checked, and the kernel's arguments for it (:meth:`_control_setup`)."""
        self.ground = ground
        """The body-on-the-ground parameters, or None."""
        self.root = None
        """The free root (:class:`~limbctl.control.ground.Root`) the law tracks, or None."""
        self.points = None
        """The law's contact points (:class:`~limbctl.control.contact_points.ContactPoints`, ``contacts=POINTS``)
        or None."""
        self._points_static = None
        """Their kernel arrays less a state's (:func:`~limbctl.control.contact_points.points_static`), or None."""
        if self.pairs:
            self._PM = pair_model_tuple(model, self.dt)
            self._pwork = PairWork(model)
            if ground is not None:
                self._pairs_ground(model, ground)
        elif ground is None:
            self._work = LawWork(model)
            self._MD = model_arrays(model, self._work.dep_master_dof)
            self._GR = ground_off(model.mjmodel.nv)
        else:
            m = model.mjmodel
            root = _ground_root(ground, m)
            self.root = root
            nr = model.n_c + 6
            self._work = LawWork(model, n_rows=nr)
            self._MD = model_arrays(model, self._work.dep_master_dof,
                                    extended_dof_ctl(model.dof_ctl, root.dof, model.n_c))
            if ground.contacts is ContactModel.POINTS:  # with residuals on (GroundParams refuses off)
                self.points = contact_points(m, ground.points, int(m.jnt_bodyid[root.joint]))
                m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)  # the points are the only contacts
                self._points_static = points_static(self.points, ground.points, m.nv)
            elif m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT):
                raise LimbctlError("ground: contacts=mujoco, but the model's contacts are disabled "
                                   "(opt.disableflags has mjDSBL_CONTACT, as contacts=points leaves it)")
            n_pts = 1 if self.points is None else len(self.points.names)
            self._ground_sizes = (nr, model.nu, m.nv, ground.max_contact_rows, n_pts, ground.points.edges,
                                  ground.contact_constraint is not ContactConstraint.NONE)
            """``GroundWork``'s sizes: each state gets its own (:meth:`start`), warm start and last period's forces."""
            z = np.zeros
            self._GR = GroundArgs(on=True, layout=efc_layout(), work=None,
                                  consts=ground_consts(ground, m, model.dof_names, model.controlled_names,
                                                      period=float(self.dt)),
                                  root_dof=root.dof, root_qpos=root.qpos, root_integral=None, root_v=z(6),
                                  root_error=z(6), root_tmp=z(6), points=points_off(m.nv))
            """The ground argument, less the state's ``work`` and ``root_integral`` (:meth:`_ground_args`)."""
            self._fall = (float(ground.fall_drop), math.cos(math.radians(ground.fall_turn_deg) / 2.0))

    def _pairs_ground(self, model: HillPairs, ground: GroundParams) -> None:
        """The ground law on Hill pairs (the avatar's ``--root physics``): the free root, MuJoCo's contacts
        and the pairs' columns in one allocation (:func:`limbctl.control.pair_law.pair_ground_period`)."""
        from limbctl.plants.floor import ground_note

        m = model.mjmodel
        root = _ground_root(ground, m)
        note = ground_note(m)
        if note is not None:
            raise LimbctlError(f"ground: {note}")
        if ground.contacts is not ContactModel.MUJOCO or ground.reserve_torque > 0 or ground.reserve_torques:
            raise LimbctlError("ground: Hill pairs stand on MuJoCo's contacts (contacts=mujoco), without reserve "
                               "torques (each joint has its pair)")
        if m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT):
            raise LimbctlError("ground: contacts=mujoco, but the model's contacts are disabled "
                               "(opt.disableflags has mjDSBL_CONTACT)")
        self.root = root
        n_c = model.n_c
        dof_ctl = np.full(m.nv, -1, np.int64)
        dof_ctl[model.dadr] = np.arange(n_c)
        self._GX = pair_ground_arrays(extended_dof_ctl(dof_ctl, root.dof, n_c), n_c)
        """The pair ground period's scratch (:class:`~limbctl.control.pair_law.PairGroundArrays`)."""
        self._ground_sizes = (n_c + 6, model.nu, m.nv, ground.max_contact_rows, 1, ground.points.edges,
                              ground.contact_constraint is not ContactConstraint.NONE)
        z = np.zeros
        self._GR = GroundArgs(on=True, layout=efc_layout(), work=None,
                              consts=ground_consts(ground, m, model.controlled_names, period=float(self.dt)),
                              root_dof=root.dof,
                              root_qpos=root.qpos, root_integral=None, root_v=z(6), root_error=z(6), root_tmp=z(6),
                              points=points_off(m.nv))
        self._fall = (float(ground.fall_drop), math.cos(math.radians(ground.fall_turn_deg) / 2.0))

    @property
    def meta(self) -> dict:
        out = {"dt": self.dt, "n_sub": self.n_sub, "omega_n": self.params.omega_n,
               "weights": self.params.weights.value}
        if self.ground is not None:
            out["residuals"] = self.ground.residuals.value
            out["root"] = self.root.name
            out["contacts"] = self.ground.contacts.value
        return out

    def root_reference_rows(self, pos, quat, vel=None, acc=None) -> np.ndarray:
        """``(n, 19)`` root reference rows (:data:`~limbctl.control.ground.ROOT_REF`) from the root's
        position ``(n, 3)`` [m, world], orientation ``(n, 4)`` (unit quaternions ``w x y z``; normalized
        here), velocity ``(n, 6)`` and acceleration ``(n, 6)`` (linear in the world frame [m/s, m/s^2],
        angular in the root's own frame [rad/s, rad/s^2], as MuJoCo's free-joint ``qvel``; default 0)."""
        pos = np.asarray(pos, float).reshape(-1, 3)
        n = pos.shape[0]
        quat = np.asarray(quat, float).reshape(n, 4)
        vel = np.zeros((n, 6)) if vel is None else np.asarray(vel, float).reshape(n, 6)
        acc = np.zeros((n, 6)) if acc is None else np.asarray(acc, float).reshape(n, 6)
        nq = np.linalg.norm(quat, axis=1, keepdims=True)
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat)) and np.all(np.isfinite(vel))
                and np.all(np.isfinite(acc))):
            raise LimbctlError("root reference must be finite, got non-finite entries")
        if np.any(nq < 1e-9):
            raise LimbctlError("root reference quaternions must be nonzero")
        return np.ascontiguousarray(np.concatenate([pos, quat / nq, vel, acc], axis=1))

    def _root_rows(self, state, root_ref, n: int) -> np.ndarray:
        """``(n, 19)`` root rows for a chunk of ``n`` periods: ``root_ref`` checked, or the state's hold row."""
        if root_ref is None:
            # a copy: for n = 1 the broadcast view is already "contiguous", and read-only (another run_periods signature)
            return np.tile(state.root_hold, (n, 1))
        rr = np.ascontiguousarray(np.asarray(root_ref, dtype=float))
        if rr.shape != (n, ROOT_REF):
            raise LimbctlError(f"root_ref must have shape ({n}, {ROOT_REF}) (position, quaternion, velocity, "
                               f"acceleration of the root per period; MuscleLoop.root_reference_rows), got {rr.shape}")
        if not np.all(np.isfinite(rr)):
            raise LimbctlError("root_ref must be finite, got non-finite entries")
        return rr

    def ball_reference_rows(self, ref, joint: str, quat, omega=None, alpha=None) -> np.ndarray:
        """``ref`` ``(n, 3, n_c)`` (a copy) with the ball joint ``joint``'s three columns set from its reference
        orientation ``quat`` ``(n, 4)`` (unit quaternions ``w x y z``, MuJoCo's ball ``qpos``: parent to child
        frame), angular velocity ``omega`` and acceleration ``alpha`` ``(n, 3)`` [rad/s, rad/s^2] in the
        reference's own (child) frame, as MuJoCo's ball ``qvel`` (default 0).

        The columns hold ``(r*, omega*, alpha*)`` with ``r* = log(q*)`` the rotation vector [rad]
        (``mju_quat2Vel``), which the law turns back into ``q* = exp(r*)``: the orientation is tracked on
        SO(3) (:func:`limbctl.control.so3.ball_acceleration`), the error ``log(q^-1 q*)``, whatever the
        angle. Refused in one line: a joint that is not a controlled ball joint (one no muscle crosses is
        not controlled), quaternions farther than :data:`QUAT_NORM_TOL` from unit norm, non-finite rows."""
        mdl = self.model
        if joint not in mdl.ball_names:
            why = "it is not in the model" if joint not in mdl.joint_names else (
                f"it is a {mdl.joint(joint).kind.name[6:].lower()} joint" if mdl.joint(joint).kind != mujoco.mjtJoint.mjJNT_BALL
                else f"it is {mdl.joint(joint).role.value} (no muscle crosses it, or control= leaves it out)")
            raise LimbctlError(f"ball_reference_rows: joint {joint!r} must be a controlled ball joint "
                               f"({', '.join(mdl.ball_names) or 'the model has none'}); {why}")
        ref = np.array(np.asarray(ref, dtype=float), order="C")
        if ref.ndim != 3 or ref.shape[1:] != (3, mdl.n_c):
            raise LimbctlError(f"ref must have shape (n, 3, {mdl.n_c}), got {ref.shape}")
        n = ref.shape[0]
        quat = np.asarray(quat, float)
        omega = np.zeros((n, 3)) if omega is None else np.asarray(omega, float)
        alpha = np.zeros((n, 3)) if alpha is None else np.asarray(alpha, float)
        for name, a, k in (("quat", quat, 4), ("omega", omega, 3), ("alpha", alpha, 3)):
            if a.shape != (n, k):
                raise LimbctlError(f"{name} for ball joint {joint!r} must have shape ({n}, {k}), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise LimbctlError(f"{name} for ball joint {joint!r} must be finite, got non-finite entries")
        nq = np.linalg.norm(quat, axis=1)
        bad = np.nonzero(np.abs(nq - 1.0) > QUAT_NORM_TOL)[0]
        if bad.size:
            raise LimbctlError(f"quat for ball joint {joint!r} must be unit quaternions (|q| within {QUAT_NORM_TOL:g} "
                               f"of 1), row {int(bad[0])} has |q| = {nq[bad[0]]:.9g}")
        c = int(mdl.ball_row[mdl.ball_names.index(joint)])
        r = np.zeros(3)
        for k in range(n):
            mujoco.mju_quat2Vel(r, quat[k] / nq[k], 1.0)
            ref[k, 0, c:c + 3] = r
        ref[:, 1, c:c + 3] = omega
        ref[:, 2, c:c + 3] = alpha
        return ref

    def reference_rows(self, q, qd, qdd) -> np.ndarray:
        """``(n, 3, n_c)`` reference rows from arrays ``(n, n_c)`` [rad, rad/s, rad/s^2], checked
        against the joint ranges. A ball joint's three columns: its rotation vector, angular velocity and
        acceleration (:meth:`ball_reference_rows` writes them from quaternions)."""
        q, qd, qdd = (np.asarray(a, float) for a in (q, qd, qdd))
        n = q.shape[0] if q.ndim else 1
        q, qd, qdd = (a.reshape(n, -1) for a in (q, qd, qdd))
        if q.shape[1] != self.model.n_c or qd.shape != q.shape or qdd.shape != q.shape:
            raise LimbctlError(f"reference must give the {self.model.n_c} controlled DOFs "
                               f"({', '.join(self.model.dof_names)}), got {q.shape[1]}")
        ref = np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))
        self._check_reference(ref)
        return ref

    def _check_reference(self, ref: np.ndarray) -> None:
        n_c = self.model.n_c
        if ref.ndim != 3 or ref.shape[1:] != (3, n_c):
            raise LimbctlError(f"ref must have shape (n, 3, {n_c}) (q*, qd*, qdd* rows of the controlled DOFs "
                               f"{', '.join(self.model.dof_names)}), got {ref.shape}")
        ref = np.ascontiguousarray(ref, dtype=float)
        rng = self._range
        fin, c = _reference_ok(ref, rng)
        if not fin:
            raise LimbctlError("ref must be finite, got non-finite entries")
        if c >= 0:
            q = ref[:, 0]
            lo, hi = rng.T
            raise LimbctlError(f"reference for joint {self.model.controlled_names[c]} must stay within "
                               f"[{math.degrees(lo[c]):g}, {math.degrees(hi[c]):g}] deg, reaches "
                               f"{math.degrees(q[:, c].min()):g}..{math.degrees(q[:, c].max()):g}")

    def reference_table(self, reference, n_periods: int, k0: int = 0) -> np.ndarray:
        """``(N+1, 3, n_c)``: ``reference(t)`` (a callable returning ``(q, qd, qdd)`` for an array of
        times, as :mod:`limbctl.reference.targets`' references do) at ``t_k = k dt``, ``k = k0 .. k0+N``; checked
        against the joint ranges."""
        t = (k0 + np.arange(n_periods + 1)) * self.dt
        q, qd, qdd = (np.asarray(a, float).reshape(t.size, -1) for a in reference(t))
        if q.shape[1] != self.model.n_c:
            raise LimbctlError(f"reference must give the {self.model.n_c} controlled DOFs "
                               f"({', '.join(self.model.dof_names)}), got {q.shape[1]}")
        ref = np.ascontiguousarray(np.stack([q, qd, qdd], axis=1))
        self._check_reference(ref)
        return ref

    def holding_activation(self, d: mujoco.MjData) -> tuple[np.ndarray, PeriodStatus]:
        """Activations ``(nu,)`` that hold the state ``d`` still (``v = 0``: static optimization at rest,
        within ``[e_lo, e_hi]``, the activations a held excitation can keep), and the allocation status
        (:class:`~limbctl.control.law.PeriodStatus`: ``EXACT``, ``INFEASIBLE`` or ``ITERATIONS``).
        Hill pairs: :func:`limbctl.control.controller.holding_activation` (the pulling muscle of each pair), flat ``(nu,)``."""
        mdl = self.model
        if self.pairs:
            from limbctl.control.controller import hold_pairs

            return hold_pairs(mdl, d, mdl.rest_state(d), standing=self.ground is not None), PeriodStatus.EXACT
        T = evaluate(mdl, d, np.zeros(mdl.n_c))
        A = np.ascontiguousarray(T.moment_arm * T.gain)
        b = T.tau - T.moment_arm @ T.passive
        x = np.ascontiguousarray(np.clip(d.act[mdl.act_adr], mdl.e_lo, mdl.e_hi))
        r = np.zeros(mdl.n_c)
        work = make_work(mdl.n_c, mdl.nu)
        status = static_optimization(A, b, np.array(mdl.e_lo), np.array(mdl.e_hi), self.weights, x, r, work)
        return x, PeriodStatus(int(status))

    def _target_dofs(self, dofs) -> np.ndarray:
        """``dofs`` (None: all; controlled DOF indices or names) as indices into the controlled DOFs."""
        names = self.model.controlled_names
        if dofs is None:
            return np.arange(len(names))
        idx = []
        for j in ([dofs] if isinstance(dofs, (str, int, np.integer)) else dofs):
            if isinstance(j, str):
                if j not in names:
                    raise LimbctlError(f"dofs: unknown controlled DOF {j!r} (one of {', '.join(names)})")
                idx.append(names.index(j))
            elif isinstance(j, (int, np.integer)) and not isinstance(j, bool) and 0 <= j < len(names):
                idx.append(int(j))
            else:
                raise LimbctlError(f"dofs must be names or indices in [0, {len(names) - 1}] of the controlled DOFs, "
                                   f"got {j!r}")
        return np.asarray(idx, dtype=np.int64)

    def _set_target(self, state: LoopState, field: str, label: str, values, dofs, hi: float, unit: str) -> None:
        """Write the targets ``values`` (a float, or one per DOF of ``dofs``) into ``state.<field>`` in place,
        each checked once to be finite and within ``[0, hi]``."""
        if not isinstance(state, LoopState):
            raise LimbctlError(f"state must be a LoopState (MuscleLoop.start), got {type(state).__name__}")
        idx = self._target_dofs(dofs)
        v = np.asarray(values, dtype=float)
        if v.ndim == 0:
            v = np.full(idx.size, float(v))
        if v.shape != idx.shape:
            raise LimbctlError(f"{label} must be a float or one value per DOF ({idx.size}), got shape {v.shape}")
        bad = np.nonzero(~(np.isfinite(v) & (v >= 0.0) & (v <= hi)))[0]
        if bad.size:
            j = bad[0]
            span = f"[0, {hi:g}]" if math.isfinite(hi) else "[0, inf)"
            raise LimbctlError(f"{label} for joint {self.model.controlled_names[idx[j]]} must be finite and within "
                               f"{span}{unit}, got {float(v[j])!r}")
        target = getattr(state, field)
        if target is None:
            target = np.zeros(self.model.n_c)
            setattr(state, field, target)
        target[idx] = v

    def set_stiffness(self, state: LoopState, stiffness, dofs=None) -> None:
        """Set the target joint stiffness [N m/rad] (0: off) of the controlled DOFs ``dofs`` (names or
        indices into ``model.controlled_names``; default all): a float for all of them, or one value per
        DOF. Checked here, once: finite and within [0, inf) N m/rad (:class:`LimbctlError` naming the
        joint otherwise; nothing written). Written into ``state.stiffness`` in place; the next period
        reaches for it (:attr:`LoopState.stiffness`)."""
        self._refuse_on_ground("stiffness", stiffness)
        if not self.pairs and self.model.ball_names:
            ball = set(int(self.model.ball_row[i]) + j for i in range(len(self.model.ball_names)) for j in range(3))
            idx, v = self._target_dofs(dofs), np.asarray(stiffness, dtype=float)
            v = np.full(idx.size, float(v)) if v.ndim == 0 else v.reshape(-1)
            hit = [int(c) for c, k in zip(idx, v) if int(c) in ball and k != 0] if v.size == idx.size else []
            if hit:
                raise LimbctlError(f"stiffness: ball joint {self.model.controlled_names[hit[0]]!r} takes no stiffness "
                                   f"target in this version (hinges and slides only); give it 0")
        self._set_target(state, "stiffness", "stiffness", stiffness, dofs, math.inf, " N m/rad")
        if not self.pairs and state.stiffness_work is None:
            state.stiffness_work = stiffness_work(self.model.n_c, self.model.nu)

    def set_cocontraction(self, state: LoopState, level, dofs=None) -> None:
        """Set the co-contraction level [-] (the activation of each pair's less active muscle; 0: off) of
        the controlled DOFs ``dofs`` (as :meth:`set_stiffness`): Hill pairs only. Checked here, once:
        finite and within [0, 1] (:class:`LimbctlError` otherwise; nothing written). Written into
        ``state.cocontraction`` in place. MuJoCo's muscles reach co-activation through a target stiffness
        instead (:meth:`set_stiffness`)."""
        if not self.pairs:
            raise LimbctlError("set_cocontraction: MuJoCo's muscles take a target stiffness instead "
                               "(MuscleLoop.set_stiffness); co-contraction is for Hill pairs")
        self._refuse_on_ground("co-contraction", level)
        self._set_target(state, "cocontraction", "co-contraction", level, dofs, 1.0, "")

    def set_foot_plan(self, state: LoopState, plan, dt: float, geom_foot, t0: float | None = None) -> None:
        """Give the law the reference's stance per foot (``GroundParams.stance_from`` ``REFERENCE``): ``plan``
        ``(P, S)`` [-] each foot's flag per period (1 planted, 0 lifted or about to lift;
        :func:`limbctl.reference.stance_ik.foot_plan`), its first row at ``t0`` [s] (default the state's time) and
        one row every ``dt`` [s]; ``geom_foot`` ``(ngeom,)`` int the foot (column of ``plan``) of each geom (-1:
        none). Checked here, once (:class:`LimbctlError`, nothing written). Before it is given (the settling
        periods), the law takes MuJoCo's stance; an empty ``plan`` restores it. A loop whose ``stance_from`` is
        ``CONTACTS`` (or a body not on the ground) refuses it: the kernel would not read it."""
        if self.ground is None or self.ground.stance_from is not StanceSource.REFERENCE:
            raise LimbctlError("set_foot_plan: the loop's GroundParams.stance_from must be 'reference' (residuals off, "
                               "MuJoCo's contacts); it would not be read")
        if state.ground_work is None:
            raise LimbctlError("set_foot_plan: the state has no ground work (MuscleLoop.start it first)")
        geom_foot = np.asarray(geom_foot)
        if geom_foot.shape != (self.model.mjmodel.ngeom,):
            raise LimbctlError(f"set_foot_plan: geom_foot must have shape ({self.model.mjmodel.ngeom},) (one per geom), "
                               f"got {geom_foot.shape}")
        state.ground_work = with_foot_plan(state.ground_work, plan, state.data.time if t0 is None else float(t0),
                                           float(dt), geom_foot)

    def _refuse_on_ground(self, what: str, value) -> None:
        """Hill pairs on the ground (``ground`` given) take no stiffness or co-contraction target in this
        version (their allocation, :func:`limbctl.control.pair_law.pair_ground_period`, has no such rows): a
        nonzero one is refused in one line instead of being dropped; 0 and a bad value go on (to be checked)."""
        if not (self.pairs and self.ground is not None):
            return
        v = np.asarray(value, dtype=float)
        if np.all(np.isfinite(v)) and np.any(v != 0):
            raise LimbctlError(f"{what}: Hill pairs on the ground (--root physics) take no {what} target in this "
                               f"version; give 0 (got {np.max(np.abs(v)):g})")

    def start(self, q0=None, d: mujoco.MjData | None = None, hold_start: bool = True, x0=None) -> LoopState:
        """A fresh :class:`LoopState` at period 0: at rest at ``q0`` [rad] (controlled DOFs; default the
        model's reference pose), or the given state ``d`` (``mj_step1`` current, or any state for
        :meth:`control`, which runs ``mj_step1`` itself), which then advances in place, not copied.
        ``hold_start``: a state made here starts with the activations that hold it
        (:meth:`holding_activation`), not relaxed. ``x0``: the allocation's first warm start (default
        the current activations). The PID integrals start at 0, the allocation cold."""
        mdl = self.model
        if self.pairs:
            if d is None:
                d = mdl.make_data(q0)
            muscles = mdl.rest_state(d)
            if hold_start:
                muscles.activation[:] = self.holding_activation(d)[0].reshape(-1, 2)
            z = np.zeros(mdl.n_c)
            state = LoopState(data=d, integral=z, warm_start=np.zeros(0), work=np.zeros(0), period_index=0,
                              period=self.period, muscles=muscles,
                              cocontraction=np.zeros(mdl.n_c), stiffness=np.zeros(mdl.n_c))
            if self.ground is not None:
                self.start_ground(state)
            return state
        if d is None:
            d = mdl.make_data(q0)
            if hold_start:
                d.act[mdl.act_adr] = self.holding_activation(d)[0]
        x = np.array(d.act[mdl.act_adr], dtype=float) if x0 is None else np.array(x0, dtype=float)
        if x.shape != (mdl.nu,):
            raise LimbctlError(f"x0 must have shape ({mdl.nu},) (one activation per muscle), got {x.shape}")
        state = LoopState(data=d, integral=np.zeros(mdl.n_c), warm_start=x, work=make_work(mdl.n_c, mdl.nu),
                          period_index=0, period=self.period,
                          stiffness=np.zeros(mdl.n_c), stiffness_work=stiffness_work(mdl.n_c, mdl.nu))
        if self.ground is not None:
            self.start_ground(state)
        return state

    def start_ground(self, state: LoopState) -> None:
        """A body on the ground: ``state``'s root integrals, the root row holding its start pose and its own
        :class:`~limbctl.control.ground.GroundArrays`. :meth:`start` calls it; a caller that builds its
        :class:`LoopState` itself (:func:`limbctl.loop.skeleton.pair_loop`, from the stateful twins) calls it
        on that state once, before the first period."""
        d = state.data
        rq = self.root.qpos
        state.root_z = np.zeros(6)
        state.root_hold = self.root_reference_rows(d.qpos[rq:rq + 3], d.qpos[rq + 3:rq + 7])[0]
        gw = GroundWork(*self._ground_sizes).arrays
        gw.work[-1] = -1.0
        gw.info[INFO_APPLIED_ROWS] = -1.0  # no applied forces of a last period yet
        gw.info[INFO_PLANNED] = 0.0  # nor a plan
        if self.pairs:  # from rest: the first period's contact targets are the forces the start activations hold with
            from limbctl.control.pair_law import standing_contacts

            rows, f, _ = standing_contacts(self.model.mjmodel, d, self.root.dof)
            k = min(rows.size, gw.f_applied.shape[0])
            gw.f_applied[:k] = f[:k]
            gw.info[INFO_APPLIED_ROWS] = float(k)
        state.ground_work = gw

    def advance(self, state: LoopState, ref, xfrc=None, qfrc=None, observers=(), compiled: bool = True,
                final: bool = False, out: LoopResult | None = None, check: bool = True, out_row: int = 0,
                root_ref=None) -> LoopResult:
        """Step ``state`` by ``n`` control periods, compiled (or Python-stepped: the same arithmetic).

        Parameters
        ----------
        state : LoopState
            From :meth:`start`; advanced in place to period ``k + n``.
        ref : array ``(n, 3, n_c)``
            Reference rows ``(q*, qd*, qdd*)`` [rad, rad/s, rad/s^2] for periods ``k .. k+n-1``
            (:meth:`reference_rows` builds them from arrays, :meth:`reference_table` from a reference).
        xfrc : array ``(n, nbody, 6)`` or callable ``k -> (nbody, 6)``, optional
            Applied body wrenches (MuJoCo's ``xfrc_applied``: force [N] then torque [N m], world frame,
            at the body's centre of mass) held over period ``k``; zeroed after the chunk. ``None``:
            ``xfrc_applied`` is left as it is.
        qfrc : array ``(n, nv)`` or callable ``k -> (nv,)``, optional
            Applied generalized forces [N m or N] (MuJoCo's ``qfrc_applied``: joint torque pulses),
            likewise. The law does not see either: they are disturbances.
        observers : iterable of callables
            Each called as ``observer(chunk, state)`` after the chunk; one whose attribute
            ``per_period`` is true is called once per period with that period's one-row chunk.
            On divergence they are called with the rows before it, then :class:`SimulationDiverged` is raised.
        final : bool
            The last row is the run's end instant: recorded (the law is evaluated there) but not
            stepped; the state then stays at period ``k + n - 1``.
        out : LoopResult, optional
            A record (views allowed) whose rows ``out_row .. out_row+n-1`` this chunk writes over and
            the returned chunk shares: a host recording a long run into memory it already has, one
            chunk after the other into the same record. Hill pairs: its ``residual`` may be None (not
            recorded).
        out_row : int
            The first row of ``out`` this chunk writes (default 0); ``out`` must have at least
            ``out_row + n`` rows.
        check : bool
            Check ``ref`` (finite, within the joint ranges). ``False``: the caller vouches for rows it
            built from checked poses (the pose FSM's minimum-jerk segments), saving a pass over them.
        root_ref : array ``(n, 19)``, optional
            A body on the ground (``ground=`` given): the free root's reference rows
            (:meth:`root_reference_rows`); default: hold the pose the state started at. A fall ends the
            chunk at the period after which it happened (the rows up to it returned, ``state.fell`` its
            time); a fallen state cannot be advanced.

        Returns
        -------
        LoopResult
            ``n`` rows: the state at ``t_k .. t_{k+n-1}`` and what the law chose there.

        Raises :class:`SimulationDiverged` (time and state) if the state stops being finite or MuJoCo
        warns of a bad acceleration; the state is then marked ``diverged`` and cannot be advanced.
        """
        ref = np.ascontiguousarray(np.asarray(ref, dtype=float))
        if check:
            self._check_reference(ref)
        elif ref.ndim != 3 or ref.shape[1:] != (3, self.model.n_c):
            raise LimbctlError(f"ref must have shape (n, 3, {self.model.n_c}), got {ref.shape}")
        return self._advance(state, ref, xfrc, qfrc, observers, compiled, final=final, out=out, out_row=out_row,
                             root_ref=root_ref)

    def control(self, state: LoopState, reference_row) -> np.ndarray:
        """One period's excitations for a caller who steps MuJoCo themselves.

        The caller's loop, on their own ``MjModel`` ``m`` (the one this loop's model was described
        from, :meth:`MuJoCoModel.from_mjmodel`) and ``MjData`` ``d`` (:meth:`start` with ``d=d``)::

            for row in ref:                          # (n, 3, n_c) rows, :meth:`reference_rows`
                d.ctrl[:] = loop.control(state, row)
                mujoco.mj_step(m, d, nstep=loop.n_sub)

        gives the trajectory :meth:`run` gives (the same arithmetic, bit for bit). Per call: MuJoCo's
        ``mj_step1`` at the current state (``d``'s position and velocity stages made current), then the
        law (:func:`law_period`: PID, inverse dynamics, activation box, static optimization, inverse
        activation dynamics), compiled, on ``d`` in place.

        Parameters
        ----------
        state : LoopState
            From :meth:`start` (MuJoCo's muscles). This call advances what the law owns: the PID
            integrals ``integral`` (conditional integration, as :meth:`advance`), the allocation's warm
            start ``warm_start`` and ``work``, and the period index ``period_index`` by one.
            ``state.data`` is read, and its ``ctrl`` written; stepping it is the caller's.
        reference_row : array ``(3, n_c)``
            ``(q*, qd*, qdd*)`` [rad, rad/s, rad/s^2] of the controlled DOFs for this period; ``q*``
            within the joint ranges.

        Returns
        -------
        ndarray ``(nu,)``
            The excitations [-] for the next ``n_sub`` timesteps, in ``ctrlrange`` (also written to
            ``state.data.ctrl``); a fresh array.

        Raises :class:`LimbctlError` for a bad row or state (nothing written), :class:`SimulationDiverged`
        when the state is not finite (the state is then marked ``diverged``). Hill pairs cannot be
        stepped by MuJoCo alone (their forces and activations are limbctl's): drive them with :meth:`advance`.
        """
        c = self._control
        if c is None:
            c = self._control_setup(state)
        s, d, z, x, work, kt, kw, shape, before_row, after_row, excitation, kernel = c  # ControlArgs, by field order
        if (s is not state or d is not state.data or z is not state.integral or x is not state.warm_start
                or work is not state.work or kt is not state.stiffness or kw is not state.stiffness_work
                or state.diverged):
            _, _, _, _, _, _, _, shape, before_row, after_row, excitation, kernel = self._control_setup(state)
        row = reference_row
        if type(row) is not np.ndarray or row.shape != shape or row.dtype != _F8 or not row.flags.c_contiguous:
            row = self._control_row(row)
        st = kernel(*before_row, row[None], *after_row)  # run_periods, K_CONTROL: the row checked, mj_step1, the law
        if st != -1:
            self._control_refused(state, row, st)
        if self.points is not None:  # the law's contact points: qfrc_applied is the law's alone
            state.data.qfrc_applied[:] = 0.0
        if self.ground is not None and not self._GR.consts.off:  # ON: the residual, on the root's qfrc_applied
            r = self.root.dof
            state.data.qfrc_applied[r:r + 6] = 0.0 + state.ground_work.wrench
        if self.ground is not None and self._GR.consts.reserve_torque > 0:
            state.data.qfrc_applied[self.model.controlled] = 0.0 + state.ground_work.reserve
        if self.points is not None:  # the law's contact points: their planned force, J^T f, on top
            state.data.qfrc_applied += state.ground_work.qfrc_points
        state.period_index += 1
        return excitation.copy()

    def _control_setup(self, state) -> ControlArgs:
        """:meth:`control`'s checks of a state it has not seen (or whose arrays were replaced), and the
        kernel's arguments (:class:`ControlArgs`)."""
        self._control = None
        if self.pairs:
            raise LimbctlError("control: Hill pairs are stepped by limbctl (their forces and activations are its "
                               "own), not by mj_step alone; drive them with MuscleLoop.advance")
        if not isinstance(state, LoopState):
            raise LimbctlError(f"state must be a LoopState (MuscleLoop.start), got {type(state).__name__}")
        self._check_live(state)
        mdl = self.model
        m, d = mdl.mjmodel, state.data
        if not isinstance(d, mujoco.MjData) or d.qpos.shape != (m.nq,) or d.act.shape != (m.na,):
            raise LimbctlError("state.data must be an MjData of this loop's MjModel (MuscleLoop.start(d=...))")
        for name, n in (("integral", mdl.n_c), ("warm_start", mdl.nu)):
            a = getattr(state, name)
            if (not isinstance(a, np.ndarray) or a.shape != (n,) or a.dtype != _F8 or not a.flags.c_contiguous
                    or not a.flags.writeable):
                raise LimbctlError(f"state.{name} must be a writable float64 array of shape ({n},), got "
                                   f"{np.asarray(a).shape}")
        kt = self._stiffness_targets(state)
        W = self._work.with_state(state.work)
        S = self._work.stiffness(kt, state.stiffness_work)
        kp, kd, ki = self.gains
        rec = self._record(None, 1, 0)  # the period's record: the kernel writes it, control returns the excitations
        before = (m._address, d._address, self._MD, data_arrays(d), W, S, state.warm_start, self.weights)
        after = ((kp, kd, ki, state.integral, mdl.damp_h, mdl.timestep, self.n_sub, self.dt, 0, 1, K_CONTROL,
                  rec["q"], rec["qd"], rec["e"], rec["a"], rec["f"], rec["status"], rec["resid"], rec["unreach"],
                  d.xfrc_applied, np.zeros((0, m.nbody, 6)), d.qfrc_applied, np.zeros((0, m.nv)))
                 + self._control_ground(state) + (self._range,))
        # the types of run's own call (the row as a chunk of one): the signature `limbctl precompile` compiled
        sig = tuple(run_periods.typeof_pyval(a) for a in before + (np.zeros((1, 3, mdl.n_c)),) + after)
        c = ControlArgs(state, d, state.integral, state.warm_start, state.work, kt, state.stiffness_work,
                        (3, mdl.n_c), before, after, W.excitation, run_periods.compile(sig))
        self._control = c
        return c

    def _control_ground(self, state) -> tuple:
        """``(GR, GREC)`` of :func:`~limbctl.control.law.run_periods` for :meth:`control`'s one period: a body on
        the ground holds the root at its start pose (``state.root_hold``); the residual (``ON``) is the caller's
        to apply."""
        return self._ground_args(state, None, 1)

    def _control_row(self, row) -> np.ndarray:
        """:meth:`control`'s ``reference_row`` as a ``(3, n_c)`` float64 array, or :class:`LimbctlError`."""
        n_c = self.model.n_c
        out = np.ascontiguousarray(np.asarray(row, dtype=float))
        if out.shape != (3, n_c):
            raise LimbctlError(f"reference_row must have shape (3, {n_c}) (q*, qd*, qdd* of the controlled DOFs "
                               f"{', '.join(self.model.dof_names)}), got {out.shape}")
        return out

    def _control_refused(self, state, row, st: int) -> None:
        """Raise what :func:`run_periods`' refusal ``st`` of :meth:`control`'s row means."""
        mdl = self.model
        if st == CTL_DIVERGED:
            state.diverged = True
            self._control = None
            raise self._law_diverged(state.data, state.time, NO_WARNINGS)
        if st == CTL_REF_NONFINITE:
            raise LimbctlError("reference_row must be finite, got non-finite entries")
        c = CTL_REF_RANGE - st
        if c < mdl.n_c:
            lo, hi = np.degrees(self._range[c])
            raise LimbctlError(f"reference for joint {mdl.controlled_names[c]} must stay within [{lo:g}, {hi:g}] "
                               f"deg, got {math.degrees(row[0, c]):g}")
        c -= mdl.n_c
        raise LimbctlError(f"stiffness for joint {mdl.controlled_names[c]} must be >= 0 N m/rad (0: off), got "
                           f"{state.stiffness[c]!r}")

    def _check_live(self, state) -> None:
        """A state this loop can go on with: not diverged, not fallen, and made for this loop's ``dt``."""
        if state.diverged:
            raise LimbctlError("state has diverged (SimulationDiverged was raised); start a new one")
        if state.fell is not None:
            raise LimbctlError(f"state has fallen (at t = {state.fell:.6g} s); start a new one")
        p = state.period
        if p is not self.period and (p.dt != self.dt or p.n_sub != self.n_sub or p.timestep != self.period.timestep):
            raise LimbctlError(f"state was started for a control period dt = {p.dt:g} s ({p.n_sub} timesteps), this "
                               f"loop's is dt = {self.dt:g} s ({self.n_sub}); start the state with this loop")

    def _advance(self, state, ref, xfrc, qfrc, observers, compiled, final, out=None, out_row=0,
                 root_ref=None) -> LoopResult:
        """``advance``; ``final``: the last row is recorded but not stepped (:meth:`run`'s end instant)."""
        import time

        self._check_live(state)
        mdl = self.model
        m, d = mdl.mjmodel, state.data
        n = ref.shape[0]
        n_step = n - 1 if final else n
        xf = _period_rows(xfrc, n_step, (m.nbody, 6), "xfrc", state.period_index)
        qf = _period_rows(qfrc, n_step, (m.nv,), "qfrc", state.period_index)
        rec = self._record(out, n, out_row)
        if self.pairs:
            return self._advance_pairs(state, ref, xf, qf, observers, compiled, final, rec, out_row, root_ref)
        if out is not None:
            rec = _rows(rec, out_row, n)
        W = self._work.with_state(state.work)
        S = self._work.stiffness(self._stiffness_targets(state), state.stiffness_work)
        D = data_arrays(d)
        kp, kd, ki = self.gains
        h = mdl.timestep
        k_last = n - 1 if final else -1
        warn0 = d.warning.number.copy()
        GR, GREC = self._ground_args(state, root_ref, n)
        t0 = time.perf_counter()
        if compiled:
            bad = run_periods(m._address, d._address, self._MD, D, W, S, state.warm_start, self.weights, ref, kp, kd,
                              ki, state.integral, mdl.damp_h, h, self.n_sub, self.dt, 0, n, k_last, rec["q"],
                              rec["qd"], rec["e"], rec["a"], rec["f"], rec["status"], rec["resid"], rec["unreach"],
                              d.xfrc_applied, xf,
                              d.qfrc_applied, qf, GR, GREC, self._range)
        else:
            bad = self._run_python(m, d, D, W, S, state.warm_start, ref, state.integral, n, k_last, rec, xf, qf, GR,
                                   GREC)
        wall = time.perf_counter() - t0
        if xf.shape[0]:
            d.xfrc_applied[:] = 0.0
        if qf.shape[0]:
            d.qfrc_applied[:] = 0.0
        fell_k = -1
        if GR.on:
            if not GR.consts.off:  # the residual is the period's: off the root at the chunk's end
                d.qfrc_applied[self.root.dof:self.root.dof + 6] = 0.0
            if self._GR.consts.reserve_torque > 0:  # the reserves likewise
                d.qfrc_applied[mdl.controlled] = 0.0
            if self.points is not None:  # and the law's contact forces
                d.qfrc_applied[:] = 0.0
            rec = {**rec, "rq": GREC.root_q, "rqr": np.ascontiguousarray(GREC.root_ref[:, :7]),
                   "cf": GREC.contact_force, "cfa": GREC.contact_force_applied, "gap": GREC.contact_gap,
                   "rw": GREC.root_wrench, "nk": GREC.contact_rows, "res": GREC.reserve,
                   "pf": GREC.point_force, "qc": GREC.point_qfrc, "gm": GREC.give_max, "po": GREC.passes_out}
            if bad <= -2:
                fell_k, bad = -bad - 2, -1
        cause, _ = law_divergence(d.qpos, d.qvel, d.act, d.warning.number, d.warning.lastinfo, warn0)
        n_rows = n if bad < 0 else bad
        if fell_k >= 0:
            n_rows = fell_k + 1
        k0 = state.period_index
        chunk = self._chunk(rec, ref, k0, n_rows, wall)
        state.period_index = k0 + (bad if bad >= 0 else (fell_k + 1 if fell_k >= 0 else n_step))
        if fell_k >= 0:
            state.fell = state.period_index * self.dt
            chunk = dataclasses.replace(chunk, fell=state.fell)
        if bad >= 0 or cause != DIV_OK:
            state.diverged = True
        _notify(observers, chunk, state)
        if state.diverged:
            raise self._law_diverged(d, (k0 + (bad if bad >= 0 else n_step)) * self.dt, warn0)
        return chunk

    def _law_diverged(self, d, t: float, warn0):
        """The :class:`SimulationDiverged` of the law on MuJoCo's muscles at ``t`` [s] (the state ``d`` as the
        check left it; ``warn0``: MuJoCo's warning counters at the chunk's start, or none)."""
        mdl = self.model
        values = (d.qpos, d.qvel, d.act)
        cause, index = law_divergence(*values, d.warning.number, d.warning.lastinfo, warn0)
        # Never DIV_OK: each caller raises on this same check of this same state, a pure function of qpos, qvel,
        # act and the warning counters. The kernels (and the Python twin) return at the first period whose
        # check fails, leaving d as it failed (the entries' check here is theirs; the counters, checked first,
        # can only name another cause); the chunk's end ran this call's very check with the same warn0;
        # run_periods (K_CONTROL) refused the row on the entries' check before touching d. So no fallback is guessed.
        assert cause != DIV_OK, f"_law_diverged at t={t:g} s: the state passes the check that found it diverged"
        return divergence_error(cause, index, t, t, mdl.dof_names,
                                np.degrees(mdl.controlled_positions(d.qpos)), np.degrees(d.qvel[mdl.controlled]),
                                joints=SimpleNamespace(joint_names=mdl.controlled_names, qadr=mdl.controlled_qpos,
                                                       dadr=mdl.controlled),
                                values=values, labels=("qpos", "qvel", "act"), bound=MJ_MAXVAL,
                                activation=d.act.copy())

    def _ground_args(self, state, root_ref, n: int) -> tuple:
        """``(GR, GREC)`` of :func:`~limbctl.control.law.run_periods` for a chunk of ``n`` rows."""
        z = np.zeros
        if self.ground is None:
            return self._GR, GroundRecord(z((1, ROOT_REF)), z((0, 7)), z((0, 3)), z((0, 3)), z(0), z((0, 6)),
                                          z(0, np.int64), *self._fall, z((0, self.model.n_c)), z((0, 1, 3)),
                                          z((0, self.model.mjmodel.nv)), z(0), z(0))
        if state.root_z is None or state.root_hold is None or state.ground_work is None:
            raise LimbctlError("state was not started by a loop with ground= (MuscleLoop.start)")
        rr = self._root_rows(state, root_ref, n)
        nv = self.model.mjmodel.nv
        GR = self._GR._replace(work=state.ground_work, root_integral=state.root_z)
        if self.points is not None:
            GR = GR._replace(points=points_tuple(self._points_static, state.data))
        n_pts = 0 if self.points is None else n
        GREC = GroundRecord(rr, z((n, 7)), z((n, 3)), z((n, 3)), z(n), z((n, 6)), z(n, np.int64), *self._fall,
                            z((n, self.model.n_c) if self._GR.consts.reserve_torque > 0 else (0, self.model.n_c)),
                            z((n_pts, self._ground_sizes[4], 3)), z((n_pts, nv)), z(n), z(n))
        return GR, GREC

    def _record(self, out, n: int, row: int) -> dict:
        """:func:`_record` for this loop's model. A record once checked is not checked again while it is
        the same object and the rows fit (a host recording chunk after chunk into one record)."""
        seen = self._out_checked
        if (out is not None and seen is not None and seen[0]() is out and isinstance(row, int) and row >= 0
                and row + n <= seen[1]):
            rec = seen[2]
            rec["status"][row:row + n] = 0
            return rec
        rec = _record(out, n, self.model.n_c, self.model.nu, self.pairs, row)
        if out is not None:
            self._out_checked = (weakref.ref(out), min(a.shape[0] for a in rec.values() if a.shape[0]), rec)
        return rec

    def _chunk(self, rec, ref, k0, n_rows, wall, recorded=False, row=0) -> LoopResult:
        """The chunk's :class:`LoopResult` over rows ``row .. row+n_rows-1`` of ``rec`` (unless the kernel
        did (``recorded``), the times and the reference rows written in)."""
        if not recorded:
            rec["t"][:] = (k0 + np.arange(rec["t"].shape[0])) * self.dt
            rec["qr"][:n_rows], rec["qdr"][:n_rows], rec["qddr"][:n_rows] = (ref[:n_rows, 0], ref[:n_rows, 1],
                                                                              ref[:n_rows, 2])
        mdl = self.model
        end = row + n_rows
        return LoopResult(**{f: (rec[k][row:end] if k in rec and rec[k].shape[0] else None)
                             for k, f in _REC_FIELDS},
                          joint_names=mdl.controlled_names, muscle_names=mdl.muscle_names, wall=wall,
                          meta=self.meta)

    def _stiffness_targets(self, state) -> np.ndarray:
        """``state.stiffness`` checked: ``(n_c,)`` finite targets >= 0 [N m/rad] (0: off); the augmented
        allocation's warm start made if missing."""
        n_c = self.model.n_c
        if state.stiffness is None:
            state.stiffness = np.zeros(n_c)
        kt = state.stiffness
        if (not isinstance(kt, np.ndarray) or kt.shape != (n_c,) or kt.dtype != np.float64
                or not kt.flags.c_contiguous):
            raise LimbctlError(f"state.stiffness must be a float64 array of shape ({n_c},) (one target per "
                               f"controlled DOF, N m/rad), got {np.asarray(kt).shape}")
        if not np.all(np.isfinite(kt)) or np.any(kt < 0):
            bad = int(np.nonzero(~(np.isfinite(kt) & (kt >= 0)))[0][0])
            raise LimbctlError(f"stiffness for joint {self.model.controlled_names[bad]} must be >= 0 N m/rad "
                               f"(0: off), got {kt[bad]!r}")
        if state.stiffness_work is None:
            state.stiffness_work = stiffness_work(n_c, self.model.nu)
        return kt

    def _advance_pairs(self, state, ref, xf, qf, observers, compiled, final, rec, row, root_ref=None) -> LoopResult:
        """:meth:`advance` on Hill pairs: :func:`run_pair_periods` (or its Python-stepped twin); on the ground
        :func:`run_pair_ground_periods` (compiled only)."""
        import time

        mdl = self.model
        m, d = mdl.mjmodel, state.data
        mus = state.muscles
        if mus is None:
            raise LimbctlError("state.muscles must hold the pairs' PairState (start the state with this loop)")
        n = ref.shape[0]
        n_step = n - 1 if final else n
        planned = self.params.linearization is Linearization.PLANNED
        if planned and mus.la_planned is None:
            mus.la_planned = mus.la.copy()
        LAP = mus.la_planned if planned else mus.la
        kp, kd, ki = self.gains
        mode = int(self.params.pair_allocation)
        if self._views is None or self._views[0] is not d:  # views of d's buffers, stable over its life
            w = d.warning
            self._views = (d, (m._address, d._address, d.qpos, d.qvel, d.qfrc_bias, d.qfrc_passive, d.qfrc_applied,
                               d.xfrc_applied, w.number, w.lastinfo))
        ma, da, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, xfrc_applied, warn, lastinfo = self._views[1]
        warn0 = warn.copy()
        div = np.zeros(2, np.int64)
        PW = self._pwork.arrays
        k_last = n - 1 if final else -1
        k0 = state.period_index
        if not compiled:
            rec, row = _rows(rec, row, n), 0
        ground = self.ground is not None
        if ground:
            if not compiled:
                raise LimbctlError("ground: Hill pairs on the ground run compiled only (compiled=True)")
            GR, GREC = self._ground_args(state, root_ref, n)
        t0 = time.perf_counter()
        with mujoco_log_off():
            if ground:
                bad = run_pair_ground_periods(
                    ma, da, self._PM, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, PW, mus.activation, mus.la,
                    LAP, state.integral, ref, kp, kd, ki, self.dt, self.n_sub, planned, k_last, k0, row, rec["t"],
                    rec["q"], rec["qd"], rec["e"], rec["a"], rec["f"], rec["tau"], rec["sat"], rec["unreach"],
                    rec["status"], rec["resid"], (rec["qr"], rec["qdr"], rec["qddr"]), xfrc_applied, xf, qf, warn,
                    lastinfo, warn0, div, GR, self._GX, GREC)
            elif compiled:
                bad = run_pair_periods(
                    ma, da, self._PM, qpos, qvel, qfrc_bias, qfrc_passive, qfrc_applied, PW, mus.activation, mus.la,
                    LAP,
                    state.integral, state.cocontraction, state.stiffness, ref, kp, kd, ki, self.dt, self.n_sub, mode,
                    planned, k_last, k0, row, rec["t"], rec["q"], rec["qd"], rec["e"], rec["a"], rec["f"], rec["tau"],
                    rec["sat"], rec["unreach"], rec["status"], rec["resid"], (rec["qr"], rec["qdr"], rec["qddr"]),
                    xfrc_applied, xf, qf, warn, lastinfo, warn0, div)
            else:
                bad = self._run_pairs_python(m, d, mus, LAP, state, ref, xf, qf, planned, mode, k_last, rec, warn,
                                             lastinfo, warn0, div)
        wall = time.perf_counter() - t0
        if xf.shape[0]:
            xfrc_applied[:] = 0.0
        fell_k = -1
        if ground:
            if qf.shape[0] or not GR.consts.off:  # the period's forces (pulses, residual) off at the chunk's end
                d.qfrc_applied[:] = 0.0
            if bad <= -2:
                fell_k, bad = -bad - 2, -1
        n_rows = n if bad < 0 else bad
        if fell_k >= 0:
            n_rows = fell_k + 1
        chunk = self._chunk(rec, ref, k0, n_rows, wall, recorded=compiled, row=row)
        if ground:
            chunk = dataclasses.replace(
                chunk, root_q=GREC.root_q[:n_rows], root_q_ref=np.ascontiguousarray(GREC.root_ref[:n_rows, :7]),
                contact_force=GREC.contact_force[:n_rows], contact_force_applied=GREC.contact_force_applied[:n_rows],
                contact_gap=GREC.contact_gap[:n_rows], root_wrench=GREC.root_wrench[:n_rows],
                contact_rows=GREC.contact_rows[:n_rows], joint_give_max=GREC.give_max[:n_rows],
                stance_passes_out=GREC.passes_out[:n_rows])
        state.period_index = k0 + (bad if bad >= 0 else (fell_k + 1 if fell_k >= 0 else n_step))
        if fell_k >= 0:
            state.fell = state.period_index * self.dt
            chunk = dataclasses.replace(chunk, fell=state.fell)
        if bad >= 0:
            state.diverged = True
        _notify(observers, chunk, state)
        if bad >= 0:
            i = bad - 1
            root = {}
            if ground:  # the entries the ground kernel checked: the free root's pose and velocity
                rq, rd = int(GR.root_qpos), int(GR.root_dof)
                root = dict(values=(d.qpos[rq:rq + 7], d.qvel[rd:rd + 6]), labels=("root qpos", "root qvel"))
            raise divergence_error(int(div[0]), int(div[1]), (k0 + bad) * self.dt, (k0 + i) * self.dt, mdl.joint_names,
                                   np.degrees(rec["q"][row + i]), np.degrees(rec["qd"][row + i]), joints=mdl,
                                   qpos=d.qpos, qvel=d.qvel, **root)
        return chunk

    def _run_pairs_python(self, m, d, mus, LAP, state, ref, xf, qf, planned, mode, k_last, rec, warn, lastinfo,
                          warn0, div) -> int:
        """The Python-stepped path on Hill pairs: :func:`pair_law_period` per period, MuJoCo's bindings to step."""
        mdl = self.model
        kp, kd, ki = self.gains
        PW = self._pwork.arrays
        q, qd, E, force, tau_m, sat, unreach, resid = (PW.position, PW.qd, PW.excitation, PW.force, PW.tau_m, PW.sat,
                                                       PW.unreach, PW.resid)
        none = np.zeros(0)
        has_resid = rec["resid"].shape[0] > 0
        for k in range(ref.shape[0]):
            st = pair_law_period(m._address, d._address, self._PM, d.qpos, d.qvel, d.qfrc_bias, d.qfrc_passive,
                                 none, PW, mus.activation, mus.la, LAP, state.integral, state.cocontraction, state.stiffness,
                                 ref, k,
                                 kp, kd, ki, self.dt, mode, planned, has_resid)
            rec["status"][k] = st
            rec["q"][k], rec["qd"][k] = q, qd
            rec["e"][k], rec["a"][k], rec["f"][k] = E.reshape(-1), mus.activation.reshape(-1), force.reshape(-1)
            rec["tau"][k], rec["sat"][k], rec["unreach"][k] = tau_m, sat, unreach
            if has_resid:
                rec["resid"][k] = resid
            if k == k_last:
                break
            if xf.shape[0]:
                d.xfrc_applied[:] = xf[k]
            pair_step_python(m, d, self._PM, PW, mus.activation, mus.la, LAP, ref[k, 0], qf[k] if qf.shape[0] else none,
                             self.n_sub, self.dt, planned)
            cause, index = state_divergence((NO_STATE,), math.inf, d.qpos, d.qvel, mdl.qadr, mdl.dadr, QD_MAX,
                                            mdl.joint_range, Q_BEYOND_RANGE, warn, lastinfo, warn0)
            if cause != DIV_OK:
                div[0], div[1] = cause, index
                rec["status"][k] = DIVERGED
                return k + 1
        return -1

    def run(self, reference, duration: float, q0=None, d: mujoco.MjData | None = None, compiled: bool = True,
            x0=None, hold_start: bool = True, xfrc=None, qfrc=None, observers=(), root_ref=None) -> LoopResult:
        """Drive the model along ``reference`` for ``duration`` [s] from rest at ``q0`` [rad] (default: the
        reference's start), or from the state ``d`` (``mj_step1`` current) if given, which then advances:
        :meth:`start`, then one :meth:`advance` of ``N`` periods and the end instant ``t_N`` recorded
        (``N + 1`` rows). ``hold_start``: a fresh state starts with the activations that hold it
        (:meth:`holding_activation`), not relaxed. ``xfrc``/``qfrc``/``observers``: as in :meth:`advance`.

        Raises :class:`SimulationDiverged` with the time and state if the state stops being finite.
        """
        check_positive("duration", duration, "s")
        N = int(round(duration / self.dt))
        if N < 1 or abs(N * self.dt - duration) > 1e-9 * duration:
            raise LimbctlError(f"duration must be a whole number (>= 1) of control periods dt = {self.dt:g} s, "
                               f"got {duration!r}")
        ref = self.reference_table(reference, N)
        state = self.start(q0=ref[0, 0] if (q0 is None and d is None) else q0, d=d, hold_start=hold_start, x0=x0)
        return self._advance(state, ref, xfrc, qfrc, observers, compiled, final=True, root_ref=root_ref)

    def _run_python(self, m, d, D, W, S, x, ref, z, n, k_last, rec, xf, qf, GR, GREC) -> int:
        """The Python-stepped path: :func:`run_periods` one period at a time, not stepped (``k_last = k``: the
        period recorded, the compiled kernel :meth:`advance` and :meth:`control` run, not a second compile of
        the law), MuJoCo's bindings to step."""
        mdl = self.model
        kp, kd, ki = self.gains
        n_c = mdl.n_c
        ground = GR.on
        root_ref, rec_res = GREC.root_ref, GREC.reserve
        GW = GR.work
        pts = ground and GR.points.on
        if ground:
            rdof, rq, off = self.root.dof, self.root.qpos, GR.consts.off
        rows = (rec["q"], rec["qd"], rec["e"], rec["a"], rec["f"], rec["status"], rec["resid"], rec["unreach"],
                d.xfrc_applied, xf, d.qfrc_applied, qf, GR, GREC, self._range)
        for k in range(n):
            run_periods(m._address, d._address, self._MD, D, W, S, x, self.weights, ref, kp, kd, ki, z, mdl.damp_h,
                        mdl.timestep, self.n_sub, self.dt, k, k + 1, k, *rows)  # period k, recorded, not stepped
            if k == k_last:
                break
            if xf.shape[0]:
                d.xfrc_applied[:] = xf[k]
            if qf.shape[0]:
                d.qfrc_applied[:] = qf[k]
            if pts and not qf.shape[0]:
                d.qfrc_applied[:] = 0.0
            if ground and not off:
                d.qfrc_applied[rdof:rdof + 6] = (qf[k, rdof:rdof + 6] if qf.shape[0] else 0.0) + GW.wrench
            if ground and rec_res.shape[0]:
                ctl = mdl.controlled
                d.qfrc_applied[ctl] = (qf[k, ctl] if qf.shape[0] else 0.0) + GW.reserve
            if pts:
                d.qfrc_applied += GW.qfrc_points
            for i_sub in range(self.n_sub):
                mujoco.mj_step2(m, d)
                if pts and i_sub == 0:
                    GREC.contact_gap[k] = 0.0
                    GREC.contact_force_applied[k] = GW.info[INFO_APPLIED:INFO_APPLIED + 3]
                elif ground and i_sub == 0:
                    GREC.contact_gap[k] = contact_gap(d._address, GR.layout, GW, n_c)
                    GREC.contact_force_applied[k] = GW.info[INFO_APPLIED:INFO_APPLIED + 3]
                mujoco.mj_step1(m, d)
            if law_divergence(d.qpos, d.qvel, d.act, NO_WARNINGS, NO_WARNINGS, NO_WARNINGS)[0] != DIV_OK:
                rec["status"][k] = DIVERGED
                return k + 1
            if ground and fell(d.qpos, rq, root_ref[min(k + 1, n - 1)], GREC.fall_drop, GREC.fall_cos_half_turn):
                return -2 - k
        return -1


# --- cost against MuJoCo's bare step -----------------------------------------------------------------

@njit(cache=True, fastmath=False)
def replay_bare(ma, da, ctrl, E, n_sub):
    """MuJoCo's bare ``mj_step`` with the excitations ``E`` ``(N, nu)`` replayed, ``n_sub`` steps per row."""
    for k in range(E.shape[0]):
        for j in range(E.shape[1]):
            ctrl[j] = E[k, j]
        for _ in range(n_sub):
            mj_step(ma, da)


@njit(cache=True, fastmath=False)
def replay_bare_reserves(ma, da, ctrl, E, n_sub, qfrc_applied, dofs, Q):
    """:func:`replay_bare` with the loop's reserve torques ``Q`` ``(N, n_c)`` [N m] on the DOFs ``dofs``
    through ``qfrc_applied`` each row, as the loop applies them."""
    for k in range(E.shape[0]):
        for j in range(E.shape[1]):
            ctrl[j] = E[k, j]
        for c in range(dofs.shape[0]):
            qfrc_applied[dofs[c]] = Q[k, c]
        for _ in range(n_sub):
            mj_step(ma, da)


def measure_overhead(loop: MuscleLoop, reference, duration: float, start: mujoco.MjData | None = None,
                     repeats: int = 15) -> dict:
    """Wall time per simulated second [us/s] of the compiled loop, and of MuJoCo's bare ``mj_step``
    replaying the loop's excitations from the same start, best of ``repeats`` each (interleaved,
    after a warm-up); ``overhead = law / bare - 1``. With reserve torques (``GroundParams.reserve_torque``)
    the replay applies the loop's through ``qfrc_applied`` on the controlled DOFs too (:func:`replay_bare_reserves`).

    ``start``: the initial state (copied for each run; default: rest at the reference's start,
    holding activations). The replay must reach the loop's final state to 1e-9 (checked): the two
    do the same physics and the loop adds only the law.
    """
    import time

    m = loop.model.mjmodel
    if start is None:
        start = loop.model.make_data(np.asarray(reference(0.0)[0], float).reshape(-1))
        start.act[loop.model.act_adr] = loop.holding_activation(start)[0]
    d = mujoco.MjData(m)
    best_law = best_bare = math.inf
    E = None
    for i in range(repeats + 1):
        mujoco.mj_copyData(d, m, start)
        res = loop.run(reference, duration, d=d)
        q_end = d.qpos.copy()
        if E is None:
            E = np.ascontiguousarray(res.excitation[:-1])
        reserve = res.reserve
        mujoco.mj_copyData(d, m, start)
        t0 = time.perf_counter()
        if reserve is not None and reserve.size:
            replay_bare_reserves(m._address, d._address, d.ctrl, E, loop.n_sub, d.qfrc_applied, loop.model.controlled,
                                 np.ascontiguousarray(reserve[:-1]))
        else:
            replay_bare(m._address, d._address, d.ctrl, E, loop.n_sub)
        bare = time.perf_counter() - t0
        d.qfrc_applied[:] = 0.0
        if np.abs(d.qpos - q_end).max() > 1e-9:
            raise RuntimeError("the replay of bare mj_step did not reach the loop's final state")
        if i > 0:  # the first pair warms up (compilation, caches)
            best_law, best_bare = min(best_law, res.wall), min(best_bare, bare)
    sim = float(res.time[-1])
    steps = sim / loop.model.timestep
    return {"law_us_per_sim_s": best_law / sim * 1e6, "bare_us_per_sim_s": best_bare / sim * 1e6,
            "law_us_per_step": best_law / steps * 1e6, "bare_us_per_step": best_bare / steps * 1e6,
            "overhead": best_law / best_bare - 1.0}
