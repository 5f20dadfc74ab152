"""What ``limbctl track --model MODEL --mot FILE`` sets up before the run
(:mod:`limbctl.experiments.model_track`): the analysis configuration (:class:`AnalysisDefaults`,
:data:`ANALYSIS`, :data:`ANALYSIS_MODELS`; the ground fields ``track --mot`` takes with residuals on when their
flags are not given), the body's mass (``--mass``: :class:`BodyMass`, :func:`plates_mass_kg`, :func:`scale_mass`)
and the start (:func:`start_state`, :func:`settle_activations`).

It sits below :mod:`~limbctl.experiments.model_track`, which imports it (never the other way:
``tests/test_layout.py``): ``ModelTrackConfig``, ``analysis_config`` and ``Prepared`` (the prepared motion ``p`` of
:func:`start_state`) named here are :mod:`~limbctl.experiments.model_track`'s.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from scipy.integrate import trapezoid

from limbctl.control.contact_points import ContactModel
from limbctl.control.ground import ActuatorSet, ContactConstraint, ResidualBound, ResidualMode, StanceSource
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LoopState, MuscleLoop
from limbctl.mjlib import copy_data
from limbctl.reference.opensim.forces import Plates
from limbctl.reference.stance_ik import FootLock


class BodyMass(enum.Enum):
    """Where :attr:`ModelTrackConfig.body_mass_kg` comes from when it is not a number (``--mass model|plates``)."""

    MODEL = "model"
    """The model's own mass (``--mass model``, the default): the config's field takes it as None
    (:func:`limbctl.cli.track.ground_value`), so ``summary.json`` gives it as before (``body_mass_source``
    ``model``, ``analysis_defaults`` null)."""
    PLATES = "plates"
    """The subject's mass from the force plates (``--mass plates``, with ``--grf``): the time mean of the plates'
    summed vertical force over their whole record, over ``|g|`` (:func:`plates_mass_kg`)."""



@dataclass(frozen=True)
class AnalysisDefaults:
    """What ``limbctl track --model MODEL --mot FILE`` takes with ``--residuals on`` (the default; analysis, OpenSim
    CMC's role) for each of these flags not given (:func:`analysis_config`): the configuration that meets issue 19
    item 7 on OpenSim's example walk (README, "The analysis configuration"; measured 2026-12-25, whole walk 0.5-4.0 s:
    every leg coordinate <= 0.89 deg RMS, pelvis <= 0.003 cm, the residual force vector's peak 5.0 % of body weight
    (each axis 2.9 %), mean FX 1.9, FY 5.0, FZ -1.9 N, vertical GRF 6.5 / 7.0 % of body weight RMS, correlation
    0.978 / 0.978; started at 0.6 and 0.7 s within 0.92 deg, FY 4.7 / 4.7 N, GRF <= 6.9 %, correlation >= 0.971).
    ``--residuals off`` (animation) keeps MuJoCo's contacts and the flags' own defaults.

    Attributes
    ----------
    contacts : ContactModel
        ``POINTS``: the law's contact points (Fluit et al. 2014's GRF prediction, ``--contacts points``); MuJoCo's
        soft contacts on the walk leave the legs up to 42.9 deg RMS off (README, "What stands, MuJoCo's contacts").
    actuators : ActuatorSet
        ``CMC``: OpenSim CMC's gait2392 residual and reserve set (``gait2392_CMC_Actuators.xml``).
    lookahead_s : float
        CMC's time window on this walk, 0.01 s (``--lookahead``).
    residual_bound_bw : float
        The residual force bounded by 0.05 body weights, item 7's peak made a constraint (``--residual-bound``).
    residual_bound_shape : ResidualBound
        ``VECTOR``: the force vector's magnitude within it, each axis at 0.05 / sqrt(3) (``--residual-peak``; item 7's
        "peak residual forces" read as the vector, not only per axis as OpenSim reports them: ``AXIS`` let it reach
        8.66 %). Measured with smoothing 10 it cost the GRF bar (10.1 / 11.3 %); at 3 (below) it does not.
    contact_capacity_bw : float
        Each point edge's capacity, 0.5 body weights (``--contact-capacity``; 0.2-1.0 measured, 0.5 the best).
    contact_smoothing : float
        3 body weights^-2 (``--contact-smoothing``; 3, 10, 30, 100 measured with ``AXIS``, 10 then the best; with
        ``VECTOR`` 3 / 5 / 10 gave the vertical GRF 6.5 / 8.3 / 10.1 % (right), 7.0 / 9.3 / 11.3 % (left) RMS).
    residual_force_vertical_n : float
        The vertical residual's optimal force, 100 N for CMC's 200 (``--residual-vertical``): with contacts the law
        computes (not prescribed plates, as CMC's) the residual is free to take load off the stance leg's muscles,
        and at 200 N it did so by a mean 17.3 N over the walk (positive in every phase, 24 % of periods at its bound;
        the model's mass at the subject's, 72.6 kg, left it at 17.1 N, so not the weight); the quadratic trade goes
        as the optimal force squared (200, 150, 100, 50 N: mean FY 16.4, 10.9, 4.6, ~0 N at ``--wn 40``), and 100 N
        is the largest measured to meet item 7's 10 N with the GRF kept (6.2 / 7.7 % against 5.9 / 7.4 % at 200).
    omega_n : float
        The joints' poles, 40 rad/s (``--wn``): at 20 the ankles stay at 2.7-2.9 deg RMS, past item 7's 2 deg.
    start_settle_periods : int
        10 periods settling the start's activations (``--start-settle``; :attr:`ModelTrackConfig.
        start_settle_periods`): without, the walk started at 0.6 s missed the GRF bars (12.5 / 17.7 %).
    reserves_nm : float | None
        Reserves on the joints the actuator set leaves bare (``--reserves``; :attr:`ModelTrackConfig.reserves_nm`).
        None (the legs': CMC's set gives each of their joints one): none. Per model (:data:`ANALYSIS_MODELS`).
    body_mass_kg : float | BodyMass | None
        The model's mass (``--mass``; :attr:`ModelTrackConfig.body_mass_kg`). None (the legs': their 75.0 kg is
        within 3.3 % of the example subject's 72.6 kg): the model's own. Per model (:data:`ANALYSIS_MODELS`);
        :attr:`BodyMass.PLATES` falls back to the model's own without ``--grf``.
    """

    contacts: ContactModel = ContactModel.POINTS
    actuators: ActuatorSet = ActuatorSet.CMC
    lookahead_s: float = 0.01
    residual_bound_bw: float = 0.05
    residual_bound_shape: ResidualBound = ResidualBound.VECTOR
    contact_capacity_bw: float = 0.5
    contact_smoothing: float = 3.0
    residual_force_vertical_n: float = 100.0
    omega_n: float = 40.0
    start_settle_periods: int = 10
    reserves_nm: float | None = None
    body_mass_kg: float | BodyMass | None = None


ANALYSIS = AnalysisDefaults()
"""The analysis configuration ``track --mot`` takes with ``--residuals on`` (:class:`AnalysisDefaults`): the
legs' (``myo:legs``) and any model's not in :data:`ANALYSIS_MODELS`."""

ANALYSIS_MODELS = {
    "myo:fullbody": replace(ANALYSIS, contact_smoothing=0.0, reserves_nm=1.0, body_mass_kg=BodyMass.PLATES),
}
"""The analysis configuration per model where it is not :data:`ANALYSIS` (:func:`analysis_defaults`).
``myo:fullbody``: reserves of 1 N m (CMC's) on the trunk, arms and hands, which CMC's gait2392 set leaves bare
(at the neutral pose the arms are held at, the muscles cannot give every row: without reserves every period of the
walk's start is infeasible and the wrists drift 43 deg RMS; README, "What stands, the full body"), and the mass
from the force plates: the model's 84.3 kg is 16 % past the example subject's 72.6 kg (the plates say 72.9 kg),
and at its own mass the vertical GRF was 14.8 / 17.4 % of body weight RMS from the plates against 10.1 / 10.3 %
at the subject's (whole walk, then-analysis flags at ``--wn 20``); and no contact smoothing (0; measured when
the legs' was 10, now 3):
with the legs' configuration (and the two above) the whole walk's vertical GRF was 12.3 / 12.9 % of body weight RMS
from the plates (correlation 0.935 / 0.931), its misses in double support (the load passed between the feet too
slowly: 20-33 % over 0.1 s at 1.3 and 1.9 s); smoothing 5 / 3 / 1 / 0 gave 9.3 / 9.8, 6.8 / 7.5, 5.2 / 7.0,
4.4 / 5.7 % (0.988 / 0.985), and 0 the same at the starts 0.6 and 0.7 s (3 missed there: 10.6 %, 10.5 % left), the
capacity's C1 fade (``--contact-capacity``) keeping the points from chattering (README, "What stands, the full
body")."""


def analysis_defaults(model: str, grf: str | None = None) -> AnalysisDefaults:
    """The analysis configuration of ``model`` (``--model``): its :data:`ANALYSIS_MODELS` entry, else
    :data:`ANALYSIS`; a mass from the plates (:attr:`BodyMass.PLATES`) is the model's own without ``grf``."""
    a = ANALYSIS_MODELS.get(model, ANALYSIS)
    if a.body_mass_kg is BodyMass.PLATES and grf is None:
        a = replace(a, body_mass_kg=None)
    return a


def analysis_applies(mot: str | None, residuals: ResidualMode, contacts: ContactModel | None) -> bool:
    """Whether :data:`ANALYSIS` fills the ground fields not given: an OpenSim motion (``--mot``; a clip's feet may
    not reach the floor, so ``--bvh`` keeps the flags' own defaults) tracked with residuals on, unless MuJoCo's
    contacts are asked for (``contacts``: the one given, or None). The one rule of ``track``
    (:func:`limbctl.cli.track.analysis_flags`) and :func:`analysis_config`."""
    return mot is not None and residuals is ResidualMode.ON and contacts is not ContactModel.MUJOCO


FOOT_LOCK_DEFAULT = {ResidualMode.OFF: FootLock.ON, ResidualMode.ON: FootLock.OFF}
"""``--foot-lock``'s default with ``--mot`` per ``--residuals`` (:func:`foot_lock_default`; README, "The stance feet on
the floor"; measured on the example walk): with ``OFF`` (MuJoCo's contacts) ``ON``, the walk went 0.98 s from its
start before a fall (0.79 s without the lock's heading and swing rows, 0.48 s unlocked; the mean over starts
0.5-0.8 s); with ``ON`` (the analysis
configuration) ``OFF``: locked, the vertical GRF was 20.7 / 20.1 % of body weight RMS from the plates against
6.5 / 6.9 %."""


def foot_lock_default(mot: str | None, residuals: ResidualMode) -> FootLock:
    """What ``--foot-lock`` not given takes (:attr:`ModelTrackConfig.foot_lock`): with an OpenSim motion (``mot``)
    :data:`FOOT_LOCK_DEFAULT` per ``residuals``; ``--bvh`` ``OFF`` (a clip's feet need not reach the floor). Resolved
    with the analysis configuration's fields (:func:`limbctl.cli.track.analysis_flags`), so ``summary.json``
    ``analysis_defaults`` lists it taken or given."""
    return FOOT_LOCK_DEFAULT[residuals] if mot is not None else FootLock.OFF


WALK_GIVE_WEIGHT = 1e4
"""``track --mot --residuals off --contact-constraint soft``'s joint give weight [(s^2/rad)^2]
(:attr:`~limbctl.control.ground.GroundParams.joint_give_weight`, whose own 1e6 the avatar keeps): the root's weight
(1e4; why a joint giving as readily as the root walks further was not analysed). On the example walk
(``--stance reference``, starts 0.5-0.8 s) the mean walked before a fall was 1.21 s at 1e4 against 0.99 / 1.10 s at 1e3 / 3e3, 0.91 / 1.03 / 0.88 s at 3e4 / 1e5 / 1e6
and 0.48 s at 1e8 (README, "The residuals-off walk"): the best mean of those tried, though 1e3-1e5 lie within the
runs' scatter (about +-0.15 s on a four-start mean)."""
WALK_LAW_DEFAULT = {ResidualMode.OFF: {"contact_constraint": ContactConstraint.SOFT,
                                       "stance_from": StanceSource.REFERENCE, "joint_give_weight": WALK_GIVE_WEIGHT},
                    ResidualMode.ON: {"contact_constraint": ContactConstraint.NONE,
                                      "stance_from": StanceSource.CONTACTS, "joint_give_weight": None}}
"""``--contact-constraint``, ``--stance`` and the joints' give weight (no flag) with ``--model`` per ``--residuals``
(:func:`walk_law_default`; README, "The residuals-off walk"; measured on the example walk, the mean walked before a
fall over starts 0.5-0.8 s): with ``OFF`` the contact constraint on the reference's stance feet, 1.21 s, against 0.98 s
with no constraint and MuJoCo's stance (the default before) and 0.73 s with no constraint and the reference's; with
``ON`` the residual holds the root and none applies."""


def walk_law_default(mot: str | None, residuals: ResidualMode) -> dict:
    """What ``--contact-constraint`` and ``--stance`` not given take, and the joints' give weight
    (:attr:`ModelTrackConfig.contact_constraint`, :attr:`ModelTrackConfig.stance_from`,
    :attr:`ModelTrackConfig.joint_give_weight`): :data:`WALK_LAW_DEFAULT` per ``residuals``, resolved with the
    analysis configuration's fields (:func:`limbctl.cli.track.analysis_flags`) so ``summary.json``
    ``analysis_defaults`` lists them. With a BVH clip (``mot`` None) the ``ON`` entry whatever ``residuals``: the
    walk's law was measured on OpenSim's walk only, and a clip's feet are not planned (as :func:`foot_lock_default`)."""
    return dict(WALK_LAW_DEFAULT[residuals if mot is not None else ResidualMode.ON])


BODY_MASS_RANGE_KG = (20.0, 250.0)
"""The range of ``--mass`` with ``--model`` [kg]: adults from a light child to past the heaviest
subjects of gait studies."""


def plates_mass_kg(plates: Plates, g: float, source: str) -> float:
    """The subject's mass [kg] from force plates (``--mass plates``): the time mean (trapezoidal) of the plates'
    summed vertical force (OpenSim's ground Y, up) over their whole record, over ``g`` [m/s^2]. Newton: over whole
    gait cycles the mean vertical ground reaction is the body's weight; over a record not of whole cycles it is off
    by the change of the vertical momentum over the record's span (the example walk's 2.5 s: 72.9 kg from the plates,
    the subject weighed 72.6 kg, ``subject01_Setup_Scale.xml``). Refused (one line) outside
    :data:`BODY_MASS_RANGE_KG`."""
    fy = np.sum([p.force[:, 1] for p in plates.plates], axis=0)
    t = plates.time
    mean = float(trapezoid(fy, t) / (t[-1] - t[0])) if t.size > 1 else float(fy[0])
    kg = mean / g
    if not BODY_MASS_RANGE_KG[0] <= kg <= BODY_MASS_RANGE_KG[1]:
        raise LimbctlError(f"--mass plates: the plates of --grf {source} carry a mean vertical force of {mean:.4g} N, "
                           f"a mass of {kg:.4g} kg, outside [{BODY_MASS_RANGE_KG[0]:g}, {BODY_MASS_RANGE_KG[1]:g}] kg "
                           "(give --mass KG)")
    return kg


def scale_mass(m, mass_kg: float | None) -> float:
    """Scale ``m``'s bodies to a total mass of ``mass_kg`` [kg] in place: each body's mass and rotational
    inertia by one factor, as OpenSim's Scale tool with the mass distribution preserved (Delp et al. 2007,
    IEEE TBME 54:1940), and the constants MuJoCo derives from them recomputed (``mj_setConst``: subtree
    masses, the bodies' and DOFs' ``invweight0`` that set its contacts' softness). Returns the factor (1 when
    ``mass_kg`` is None)."""
    if mass_kg is None:
        return 1.0
    f = float(mass_kg) / float(np.sum(m.body_mass))
    m.body_mass[:] *= f
    m.body_inertia[:] *= f
    mujoco.mj_setConst(m, mujoco.MjData(m))  # what MuJoCo derives from the masses: subtree masses, invweight0
    return f


def start_state(p: "Prepared", loop: MuscleLoop) -> mujoco.MjData:
    """The reference's first frame, moving at its velocity, with the activations that hold the joints
    (:meth:`MuscleLoop.holding_activation`: its static optimization at rest, the root held)."""
    m = p.mj
    d = mujoco.MjData(m)
    d.qpos[:] = p.qpos_ref[0]
    tr = p.trajectory
    d.qvel[:] = [np.interp(p.t0, tr.time, tr.qvel[:, i]) for i in range(m.nv)]
    d.qvel[p.model.controlled] = p.table[0, 1]
    d.qvel[loop.root.dof:loop.root.dof + 6] = p.root_vel[0]
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    d.act[p.model.act_adr] = loop.holding_activation(d)[0]
    return d


def settle_activations(loop: MuscleLoop, start: mujoco.MjData, ref: np.ndarray, root_ref: np.ndarray,
                       periods: int) -> tuple[mujoco.MjData, np.ndarray | None]:
    """``start`` with its activations settled to the motion's first instant (:attr:`ModelTrackConfig.
    start_settle_periods`), and the law's points' last planned edge forces [N] (``GroundArrays.f_prev``, the
    smoothing's targets; None without points or settling): ``periods`` times, one control period of the law from
    ``start``'s pose and velocity (``ref`` ``(1, 3, n_c)``, ``root_ref`` ``(1, 19)``: the first rows), its
    activations and edge forces after it kept and the pose and velocity put back; 0 returns ``start`` itself. The
    activations then move toward what the motion needs there (the law's own allocation with its accelerations and
    contacts) as fast as their dynamics allow, from those holding the pose at rest (:func:`start_state`), and the
    points' load from none to the plan's, so the run does not start by making up the difference with contacts
    and residual. Nothing else of the state is kept (time, integrals)."""
    if periods <= 0:
        return start, None
    m = loop.model.mjmodel
    adr = loop.model.act_adr
    d = copy_data(m, start)
    history = None
    for _ in range(periods):
        s = start_law(loop, copy_data(m, d), history)
        loop.advance(s, ref, check=False, root_ref=root_ref)
        d.act[adr] = s.data.act[adr]
        if loop.points is not None:
            history = s.ground_work.f_prev.copy()
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    return d, history


def start_law(loop: MuscleLoop, d: mujoco.MjData, edge_forces: np.ndarray | None) -> LoopState:
    """``loop.start(d=d, hold_start=False)`` with the law's points' last planned edge forces ``edge_forces`` [N]
    put back (``GroundArrays.f_prev``, the contact smoothing's targets, as :func:`settle_activations` returns them;
    None: the start's own). The one restart of a settled start: each settling period, the run
    (:mod:`~limbctl.experiments.model_track`) and the live page's reset (:class:`limbctl.serve.live_track.
    LiveTrack`)."""
    s = loop.start(d=d, hold_start=False)
    if edge_forces is not None:
        s.ground_work.f_prev[:] = edge_forces
    return s
