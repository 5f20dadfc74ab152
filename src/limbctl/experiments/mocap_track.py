"""Motion capture in, muscle-driven motion out: ``limbctl track`` (issue 12).

A BVH clip is read (:mod:`limbctl.reference.bvh_read`), retargeted onto the
avatar's hinges (:mod:`limbctl.reference.retarget`: rest-pose alignment,
Euler / swing-twist decomposition, clipping to the ranges), sampled at the
control period as a C2 spline with velocity and acceleration fed forward
(:meth:`~limbctl.reference.retarget.Retargeted.sample`), and tracked by the
same muscle controller as ``limbctl animate``: one Hill antagonist pair per
hinge under the whole-body feedback-linearizing PID (Cruz Ruiz, Pontonnier &
Dumont 2014, eqs. 2-5). ``config()``, ``run(cfg)``, ``summarize``, ``plot`` and
``write_outputs`` as for every experiment; :mod:`limbctl.cli.track`
is the command line, :func:`measure` the figures ``limbctl bench`` reports.

Root. ``RootMode.FIXED`` (default) keeps the pelvis welded where the avatar
stands. ``RootMode.FOLLOW`` moves it kinematically along the clip's root: the
avatar's pelvis is a body fixed to the world (no joint), so its pose on the
plant's own model copy (``model.body_pos`` / ``model.body_quat`` of the
pelvis; :class:`~limbctl.plants.skeleton.SkeletonPlant` deep-copies the model) is set
every :data:`ROOT_CHUNK_PERIODS` control periods (10 ms), to the pelvis' rest position plus the
clip's root displacement scaled to the avatar's size (``RootTrajectory.scale``)
and to the clip's pelvis orientation. The base is moved, not accelerated: the
limbs feel the orientation of gravity it gives them, not the inertial forces of
a moving base.

Reaction. ``--perturb push:BODY:T0:DURATION:FX,FY,FZ`` (and joint pulses or
steps, :mod:`limbctl.perturbations`) knocks the avatar off the reference; the
summary gives, per perturbation, the largest deviation from the reference, the
joint, and the time after the push ends until every joint is back within the
recovery tolerance.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from limbctl.plants.activation import ActivationParams
from limbctl.control.controller import (
    Allocation,
    FeedbackLinearizingController,
    Linearization,
    PIDGains,
    pulling_activation,
)
from limbctl.errors import LimbctlError, check_enum, check_nonnegative, check_positive
from limbctl.io import OutputSet, factor_text, json_text
from limbctl.models import avatar
from limbctl.plants.muscle import CurveSet
from limbctl.reference.lowpass import LOWPASS_HZ
from limbctl.reference.retarget import JUMP_DEG, ReferenceSamples, Retargeted, RootMode
from limbctl.simulation import SimResult
from limbctl.plants.skeleton import SkeletonPlant

OUTPUTS = frozenset({"summary.json", "motion.bvh", "avatar.bvh", "joints.npz", "tracking.png", "motion.mp4",
                     "motion.gif"})
"""Every file of ``limbctl track``'s output set."""

RECOVERY_TOLERANCE_DEG = 1.0
"""Least recovery tolerance [deg]: back within max(this, 2x the deviation in the 0.5 s before the push)."""

JUMP_WINDOW_S = 0.5
"""Control periods within this time of a jump of the reference [s] are the jump's: their saturation is reported
apart (``saturated_fraction_at_jumps``), not as the muscles' limit."""

GHOST_ALPHA = 0.3
"""Opacity of the reference ghost in the video and figure [-]."""


@dataclass(frozen=True)
class TrackConfig:
    """One clip tracked by the avatar.

    Attributes
    ----------
    bvh : str
        The BVH file.
    skeleton : str or None
        A shipped map's name (``limbctl``, ``cmu``, ``mixamo``, ``rigify``), a map TOML file, or None to
        detect it from the clip's joint names.
    start : float
        Clip time the tracking starts at [s] (from the first frame).
    duration : float or None
        Tracked time [s], rounded to whole control periods; default to the clip's end (the last period
        reaching past it when the clip is not a whole number of periods, so that its last frame is tracked).
    lowpass_hz : float
        Cutoff [Hz] of the zero-phase low-pass of the retargeted angles (:mod:`limbctl.reference.lowpass`);
        0: off. Default 6 Hz, the gait convention.
    root : RootMode
        ``FIXED`` (default), ``FOLLOW`` (the pelvis moved along the clip's root) or ``PHYSICS`` (the pelvis
        on a free joint standing on its feet's contacts, holding its start pose through them, residuals off:
        :data:`limbctl.experiments.avatar_motion.GROUND`; a fall ends the run).
    dt : float
        Control period [s]; MuJoCo steps at the same period.
    wn : float
        Natural frequency of every joint's designed error dynamics [rad/s] (poles at ``-wn``).
    height, mass : float
        Body size [m], [kg] (:class:`limbctl.models.avatar.AvatarParams`).
    curves, allocation, linearization
        As for ``limbctl animate`` (:class:`limbctl.experiments.avatar_motion.AvatarTaskConfig`).
    perturbations : tuple of limbctl.perturbations.Perturbation
        Pushes on bodies, torque pulses or steps on joints (times from ``start``).
    compiled : bool
        Run the control loop compiled, when the compiled path is available (see :func:`track`).
    """

    bvh: str = ""
    skeleton: str | None = None
    start: float = 0.0
    duration: float | None = None
    lowpass_hz: float = LOWPASS_HZ
    root: RootMode = RootMode.FIXED
    dt: float = 1e-3
    wn: float = 20.0
    height: float = 1.75
    mass: float = 73.0
    curves: CurveSet = CurveSet.THELEN
    allocation: Allocation = Allocation.SELECT
    linearization: Linearization = Linearization.MEASURED
    perturbations: tuple = ()
    compiled: bool = True

    def __post_init__(self) -> None:
        check_positive("wn", self.wn, "rad/s")
        if self.duration is not None:
            check_positive("duration", self.duration, "s")
        check_nonnegative("lowpass_hz", self.lowpass_hz, "Hz")
        if not (math.isfinite(self.start) and self.start >= 0):
            raise LimbctlError(f"--start must be a number >= 0 s, got {self.start!r}")
        check_enum("--root", self.root, RootMode)
        if self.root is RootMode.PHYSICS and not self.compiled:
            raise LimbctlError("root physics runs compiled only (the pairs on the ground have no Python-stepped "
                               "loop); compiled must be True")
        # a period the loop cannot be stable at is refused before the clip is read, by the loop's own check
        # (the avatar is built with timestep = dt: one MuJoCo step per period, its pairs' time constants)
        from limbctl.loop.muscle_loop import ControlPeriod, LawParams

        act = ActivationParams()
        ControlPeriod.check(self.dt, LawParams(omega_n=self.wn, dt=self.dt), {act.tau_act, act.tau_deact})


def config(**overrides) -> TrackConfig:
    return replace(TrackConfig(), **overrides)


# ----------------------------------------------------------------------------- reference
def bytes_per_period(n_dof: int, n_muscles: int, recorded: bool = True, follow: bool = False) -> int:
    """Memory one control period of the clip holds at the peak of a track run [B]: the reference three times
    over (the samples, their columns in the plant's order, :func:`track`'s ``(N+1, 3, n)`` table: 9 floats per
    joint) and the time; ``recorded``, also the record (:func:`limbctl.simulation.record_bytes_per_step`),
    the loop's residual row and status byte and :func:`summarize`'s error rows (2 floats per joint);
    ``follow`` (``RootMode.FOLLOW``), the pelvis' samples (10 floats) and :class:`RootFollower`'s pose (7).
    ``recorded=False``: the clip played by ``limbctl serve``, its playback table in place of the loop's (an
    upper bound: the samples are freed before the table is made)."""
    from limbctl.simulation import record_bytes_per_step

    ref = 8 * (9 * n_dof + 1 + (17 if follow else 0))
    return ref + (record_bytes_per_step(n_dof, n_muscles) + 8 * 3 * n_dof + 1 if recorded else 0)


def check_memory(n_periods: int, cfg: TrackConfig, source: str, per_period: int, dt_flag: bool = True) -> None:
    """Refuse, before anything is sampled, ``n_periods`` control periods of ``per_period`` [B] each beyond
    :data:`limbctl.simulation.MAX_RECORD_BYTES` (one line naming the flags and the limit; ``dt_flag``: the
    control period is the ``--dt`` flag)."""
    from limbctl.simulation import MAX_RECORD_BYTES

    if (n_periods + 1) * per_period > MAX_RECORD_BYTES:
        cap = MAX_RECORD_BYTES // per_period - 1
        dt = f"--dt {cfg.dt:g} s" if dt_flag else f"a control period of {cfg.dt:g} s"
        raise LimbctlError(
            f"{dt} over {n_periods * cfg.dt:.6g} s of {source} (--start {cfg.start:g} s, --duration "
            f"{'to its end' if cfg.duration is None else f'{cfg.duration:g} s'}) is {n_periods:,} control periods "
            f"of {per_period:,} B each, {(n_periods + 1) * per_period / 2**30:.3g} GiB; the limit is "
            f"{MAX_RECORD_BYTES / 2**30:g} GiB, {cap:,} periods ({cap * cfg.dt:.6g} s): shorten --duration"
            + (" or raise --dt" if dt_flag else ""))


def prepare(cfg: TrackConfig, playback: bool = False):
    """Read, retarget, low-pass and sample the clip: ``(clip, retargeted, samples, retarget_s)``.

    ``retargeted`` is the clip's own (its residuals and jumps are reported as the clip's); ``samples`` are
    of its angles low-passed at ``cfg.lowpass_hz`` (:func:`limbctl.reference.lowpass.lowpass`).

    ``retarget_s`` [s] is the wall time of reading, retargeting and sampling, reported apart from the
    simulation's. Every bad input raises here, before anything is simulated or written, and before
    anything of the clip's length is allocated: the periods to sample, :func:`bytes_per_period` each, are
    checked against the memory limit (:func:`check_memory`). ``playback``: for ``limbctl serve``, which
    plays the clip without a record, at a control period that is no flag.
    """
    from limbctl.reference.bvh_read import read_bvh
    from limbctl.reference.lowpass import check_cutoff, lowpass
    from limbctl.reference.retarget import retarget

    t0 = time.perf_counter()
    clip = read_bvh(cfg.bvh)
    check_cutoff(cfg.lowpass_hz, clip.frame_time, clip.source)
    span = clip.duration - cfg.start
    if cfg.duration is not None and cfg.duration > span + 0.5 * cfg.dt:
        raise LimbctlError(f"--duration must be within (0, {span:g}] s after --start {cfg.start:g} s "
                           f"({clip.source} lasts {clip.duration:g} s), got {cfg.duration:g}")
    # BVH files round the frame time (0.03333333 s): a clip's end within 1e-3 periods of a whole period counts as it
    if math.floor(span / cfg.dt + 1e-3) < 1:
        raise LimbctlError(f"--start {cfg.start:g} s leaves less than one control period of {clip.source} "
                           f"(it lasts {clip.duration:g} s)")
    n_cover = math.ceil(span / cfg.dt - 1e-3)  # to the clip's end: its last frame inside the tracked time
    n = n_cover if cfg.duration is None else min(int(round(cfg.duration / cfg.dt)), n_cover)
    model = avatar.build_model(avatar.AvatarParams(height=cfg.height, mass=cfg.mass))
    if n < 1:
        raise LimbctlError(f"--duration ({cfg.duration:g} s) must be at least one control period ({cfg.dt:g} s)")
    per = bytes_per_period(model.nq, 2 * model.nq, not playback, cfg.root is RootMode.FOLLOW)  # a pair per hinge
    check_memory(n, cfg, clip.source, per, dt_flag=not playback)
    ret = retarget(clip, cfg.skeleton, model, cfg.root)
    samples = _sample(lowpass(ret, cfg.lowpass_hz), cfg.dt, cfg.start, n * cfg.dt)
    return clip, ret, samples, time.perf_counter() - t0


def _sample(ret: Retargeted, dt: float, start: float, duration: float) -> ReferenceSamples:
    """:meth:`Retargeted.sample` over ``round(duration / dt)`` periods; the instants past the clip's end (in
    the last period, when the clip is not a whole number of them) hold the end's state."""
    n = int(round(duration / dt))
    end = ret.times[-1]
    s = ret.sample(dt, start, min(duration, end - start))
    if s.t.size >= n + 1:
        return s
    from limbctl.reference.retarget import _frozen

    e = ret.sample(dt, end)  # the state at the clip's end
    k = np.zeros(n + 1 - s.t.size, dtype=int)
    cat = lambda a, b: None if a is None else _frozen(np.concatenate([a, b[k]]))  # noqa: E731
    return ReferenceSamples(t=_frozen(start + np.arange(n + 1) * dt), q=cat(s.q, e.q), qd=cat(s.qd, e.qd),
                            qdd=cat(s.qdd, e.qdd), root_position_m=cat(s.root_position_m, e.root_position_m),
                            root_velocity_m_s=cat(s.root_velocity_m_s, e.root_velocity_m_s),
                            root_orientation=cat(s.root_orientation, e.root_orientation))


def start_activation(plant: SkeletonPlant, qdd0: np.ndarray) -> np.ndarray:
    """Activations that give the reference's first acceleration ``qdd0`` [rad/s^2] at the plant's state, one
    pulling muscle per joint (clipped to [0, 1]).

    :func:`limbctl.control.controller.holding_activation` with eq. 3's ``v = qdd*(0)`` instead of 0: a clip entered
    mid-motion starts with the muscles already giving the torque its motion needs, as they would have been
    had the avatar been following it; from the activations that hold it still, the activation dynamics
    (at most ``1 - exp(-dt / tau_act)`` = 2.5 % of the way to full per 1 ms period) would saturate the first
    periods of a moving joint.
    """
    return pulling_activation(plant, qdd0, clip=True)


def build(cfg: TrackConfig, ret: Retargeted, samples: ReferenceSamples):
    """Plant and controller at the reference's first pose, holding it: ``(plant, controller, cols)``;
    ``cols`` maps the plant's joints to the retarget's columns (qpos order)."""
    physics = cfg.root is RootMode.PHYSICS
    plant = avatar.muscled_plant(avatar.AvatarParams(height=cfg.height, mass=cfg.mass), curves=cfg.curves,
                                 activation=ActivationParams(), timestep=cfg.dt,
                                 pelvis=avatar.PelvisJoint.FREE if physics else avatar.PelvisJoint.WELDED)
    cols = np.array([ret.joint_names.index(n) for n in plant.joint_names])
    plant.reset(samples.q[0, cols], samples.qd[0, cols])  # a free pelvis: stood on the floor
    if physics:  # the weight through the legs (MuJoCo's contact forces at rest)
        from limbctl.control.controller import hold_pairs

        plant.set_activation(hold_pairs(plant.pairs_model(), plant.data, plant.muscle_state, standing=True))
    else:
        plant.set_activation(start_activation(plant, samples.qdd[0, cols]))
    controller = FeedbackLinearizingController(plant, PIDGains.critically_damped(cfg.wn), cfg.dt, cfg.allocation,
                                               cfg.linearization)
    return plant, controller, cols


class RootFollower:
    """Sets the pelvis pose of ``model`` (a body with no joint) at each control period (``RootMode.FOLLOW``)."""

    def __init__(self, model, samples: ReferenceSamples, scale: float):
        import mujoco

        self.model = model
        self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
        if self.body < 0 or model.body_jntnum[self.body] != 0:
            raise LimbctlError("--root follow needs the model's pelvis to be a body without joints")
        rest = np.array(model.body_pos[self.body])
        self.pos = rest + scale * (samples.root_position_m - samples.root_position_m[0])
        self.quat = np.asarray(samples.root_orientation)

    def set(self, k: int) -> None:
        self.model.body_pos[self.body] = self.pos[k]
        self.model.body_quat[self.body] = self.quat[k]


ROOT_CHUNK_PERIODS = 10
"""With ``--root follow`` the pelvis is moved every this many control periods [-] (10 ms at the default
``dt``): the loop returns to Python to move it."""


def track(plant: SkeletonPlant, controller, q, qd, qdd, dt: float, perturbations=(), root: RootFollower | None = None,
          progress: bool = False, meta: dict | None = None, compiled: bool = True, ground=None) -> SimResult:
    """The closed loop following the sampled reference ``q, qd, qdd`` ``(N+1, n)`` (plant's joint order).

    The project's core loop (:class:`limbctl.loop.muscle_loop.MuscleLoop` on the plant's
    :class:`~limbctl.plants.hill_pairs.HillPairs`, as :func:`limbctl.loop.skeleton.simulate_skeleton` drives a
    motion), compiled or Python-stepped (the same arithmetic): one :meth:`~MuscleLoop.advance` over the
    whole reference, or with ``root`` one per :data:`ROOT_CHUNK_PERIODS` with the pelvis moved before each.
    Pushes are MuJoCo ``xfrc_applied`` wrenches, joint pulses ``qfrc_applied``, held over whole periods.
    The plant's and controller's state arrays are the loop state's, advanced in place. ``ground``: a
    :class:`~limbctl.control.ground.GroundParams` for a plant on a free pelvis (``--root physics``), as in
    :func:`limbctl.loop.skeleton.simulate_skeleton` (the result's ``ground``; a fall cuts the record there).
    """
    import mujoco
    from tqdm import tqdm

    from limbctl.loop import skeleton as skeleton_loop
    from limbctl.simulation import check_record_size

    m, d = plant.model, plant.data
    n, nm = plant.n_dof, plant.n_muscles
    N = q.shape[0] - 1
    check_record_size(N, dt, n, nm)
    tables = skeleton_loop.perturbation_tables(perturbations, plant, dt)  # validates joint and body names
    perturbed = tables[0].shape[0] + tables[4].shape[0] > 0
    rec = skeleton_loop.record_buffers(None, N, n, nm)
    del rec["target"]  # the reference itself (recorded by the loop as q_ref)
    ref = np.empty((N + 1, 3, n))
    ref[:, 0], ref[:, 1], ref[:, 2] = q, qd, qdd
    loop, state = skeleton_loop.pair_loop(plant, controller, dt, ground)
    grec = skeleton_loop.ground_record(ground, N)
    n_rec = N + 1
    status = np.zeros(N + 1, np.int8)
    resid = np.empty((N + 1, n))
    names = plant.joint_names
    whole = skeleton_loop.loop_record(rec, status, resid, names)
    step = N + 1 if root is None else ROOT_CHUNK_PERIODS
    bar = tqdm(total=N + 1, disable=not progress, unit="step", desc="simulate", leave=False)
    try:
        for k in range(0, N + 1, step):
            k_end = min(k + step, N + 1)
            if root is not None:
                root.set(k)
                mujoco.mj_step1(m, d)  # kinematics and bias at the moved base
            chunk = skeleton_loop.advance_chunk(loop, state, plant, ref[k:k_end], rec, whole,
                                                tables if perturbed else None, k, k_end, compiled)
            bar.update(k_end - k)
            if grec is not None and skeleton_loop.record_ground(grec, chunk, k, state):  # the run ends at the fall
                n_rec = k + len(chunk)
                break
    finally:
        bar.close()
        skeleton_loop.pair_loop_end(state, plant, controller)
    meta = {**(meta or {}), "loop": "core, compiled" if compiled else "core, Python-stepped"}
    if grec is not None:
        meta["body_weight_N"] = float(mujoco.mj_getTotalmass(m) * np.linalg.norm(m.opt.gravity))
    return skeleton_loop.run_result(rec, grec, n_rec, state.fell, meta, "qr", names,
                                    [f"{j}_{side}" for j in names for side in ("flexor", "extensor")])


def run(cfg: TrackConfig, progress: bool = False, prepared=None, warm_up: bool = True):
    """Retarget and track: ``(result, plant, clip, retargeted, samples)``.

    ``result.meta``: ``retarget_s`` (reading + retargeting + sampling), ``wall_s`` (the
    simulation alone) and ``compile_load_s`` (compiling or loading the loop's kernels, timed
    on two control periods before the run), all [s].
    """
    from limbctl.experiments.avatar_motion import GROUND

    clip, ret, samples, retarget_s = prepared if prepared is not None else prepare(cfg)
    ground = GROUND if cfg.root is RootMode.PHYSICS else None
    compile_load = None
    if warm_up:
        t0 = time.perf_counter()
        plant, controller, cols = build(cfg, ret, samples)
        track(plant, controller, *(np.ascontiguousarray(a[:3, cols]) for a in (samples.q, samples.qd, samples.qdd)),
              cfg.dt, compiled=cfg.compiled, ground=ground)
        compile_load = time.perf_counter() - t0
    plant, controller, cols = build(cfg, ret, samples)
    root = RootFollower(plant.model, samples, ret.root.scale) if cfg.root is RootMode.FOLLOW else None
    meta = {"motion": Path(clip.source).name, "source": clip.source}
    q, qd, qdd = (np.ascontiguousarray(a[:, cols]) for a in (samples.q, samples.qd, samples.qdd))
    t0 = time.perf_counter()
    res = track(plant, controller, q, qd, qdd, cfg.dt, cfg.perturbations, root, progress, meta, cfg.compiled, ground)
    wall = time.perf_counter() - t0
    res.meta.update(wall_s=wall, compile_load_s=compile_load, retarget_s=retarget_s,
                    joint_range_deg=np.degrees(plant.joint_range).tolist())
    return res, plant, clip, ret, samples


# ----------------------------------------------------------------------------- summary
def _perturbation_summary(result: SimResult, perts) -> list[dict]:
    """Per perturbation: largest deviation from the reference [deg] (any joint) from its onset to the next
    onset (or the end), the joint, and the recovery time [s] after it ends (``null``: not back by then)."""
    from limbctl.metrics import recovery_time
    from limbctl.perturbations import _spec

    t = result.time
    dev = np.degrees(np.max(np.abs(result.position - result.q_ref), axis=1))
    onsets = sorted(p.t0 for p in perts)
    out = []
    for p in sorted(perts, key=lambda p: p.t0):
        later = [o for o in onsets if o > p.t0]
        t_end = later[0] if later else float("inf")
        win = (t >= p.t0) & (t < t_end)
        before = (t >= p.t0 - 0.5) & (t < p.t0)
        base = float(dev[before].max()) if before.any() else 0.0
        tol = max(RECOVERY_TOLERANCE_DEG, 2.0 * base)
        if not win.any():
            out.append({"perturbation": _spec(p), "onset_s": p.t0, "max_deviation_deg": None})
            continue
        i = int(np.flatnonzero(win)[np.argmax(dev[win])])
        release = p.t0 + (p.duration if math.isfinite(p.duration) else 0.0)
        rt = recovery_time(t[win], dev[win], np.zeros(int(win.sum())), release, tol)
        worst = int(np.argmax(np.abs(result.position[i] - result.q_ref[i])))
        out.append({"perturbation": _spec(p), "onset_s": p.t0, "end_s": release if math.isfinite(p.duration) else None,
                    "deviation_before_deg": base, "max_deviation_deg": float(dev[i]), "max_deviation_t_s": float(t[i]),
                    "worst_joint": result.joint_names[worst],
                    "recovery_time_s": rt if math.isfinite(rt) else None, "recovery_tolerance_deg": tol})
    return out


def summarize(result: SimResult, cfg: TrackConfig, ret: Retargeted) -> dict:
    """Retarget report, per-joint tracking error against the retargeted reference [deg], saturation,
    perturbation reactions and speed.

    ``saturated_fraction`` (any joint) and ``saturated_fraction_per_joint``: fractions of control periods
    with an excitation clipped to [0, 1] while following the reference, i.e. outside the periods a
    perturbation knocked the avatar off it (onset until back within tolerance), which are
    ``saturated_fraction_perturbed``, and outside the :data:`JUMP_WINDOW_S` around a jump of the reference
    (:meth:`Retargeted.jumps`), which are ``saturated_fraction_at_jumps``; ``within_strength``: no
    saturation on the reference.
    """
    from limbctl.experiments.avatar_motion import outcome
    from limbctl.reference.lowpass import describe as describe_lowpass

    err = np.degrees(result.position - result.q_ref)
    perts = _perturbation_summary(result, cfg.perturbations) if cfg.perturbations else []
    # periods knocked off the reference (from a perturbation's onset until it is back within tolerance) are
    # the perturbation's: their saturation is not the reference's
    t = result.time[:-1]
    knocked = np.zeros(t.size, dtype=bool)
    for p in perts:
        rt = p.get("recovery_time_s")
        until = (p["end_s"] if p.get("end_s") is not None else p["onset_s"]) + rt if rt is not None else np.inf
        knocked |= (t >= p["onset_s"]) & (t <= until)
    sat_all = result.saturated[:-1]
    # periods within JUMP_WINDOW_S of a jump of the reference (a discontinuity of the clip, retarget.JUMP_DEG;
    # the spline through it rings on both sides) are the jump's: what saturates there is not the muscles' limit
    jumped = np.degrees(np.abs(np.diff(ret.angles, axis=0))).max(axis=1, initial=0.0) > JUMP_DEG
    jt = ret.times[1:][jumped] - cfg.start - 0.5 * ret.frame_time  # between the two frames
    k = np.searchsorted(jt, t)
    near = np.full(t.size, np.inf)
    if jt.size:  # the distance to the nearest jump [s]
        near = np.minimum(np.abs(t - jt[np.maximum(k - 1, 0)]), np.abs(t - jt[np.minimum(k, jt.size - 1)]))
    at_jump = near <= JUMP_WINDOW_S
    sat = sat_all & ~knocked[:, None] & ~at_jump[:, None]
    sim_s = float(result.time[-1])
    wall = float(result.meta.get("wall_s", float("nan")))
    names = result.joint_names
    rms = {j: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, j in enumerate(names)}
    per_sat = {j: float(sat[:, i].mean()) for i, j in enumerate(names)}
    never = [i for i in range(len(names)) if not sat[:, i].any()]
    s = {
        "clip": ret.summary(),
        "start_s": cfg.start,
        "lowpass": describe_lowpass(cfg.lowpass_hz, ret.frame_time),
        "root": cfg.root.value,
        "n_dof": len(names),
        "n_muscles": len(result.muscle_names),
        "rms_error_deg": rms,
        "max_error_deg": {j: float(np.max(np.abs(err[:, i]))) for i, j in enumerate(names)},
        "worst_rms_error_deg": max(rms.values()),
        "worst_rms_error_unsaturated_deg": max((rms[names[i]] for i in never), default=None),
        "saturated_fraction": float(np.any(sat, axis=1).mean()),
        "saturated_fraction_per_joint": per_sat,
        "saturated_joints": [j for j, f in per_sat.items() if f > 0],
        "saturated_fraction_perturbed": float(np.any(sat_all & knocked[:, None], axis=1).mean()),
        "saturated_fraction_at_jumps": float(np.any(sat_all & (at_jump & ~knocked)[:, None], axis=1).mean()),
        "within_strength": bool(not sat.any()),
        "simulated_s": sim_s,
        "wall_s": wall,
        "real_time_factor": sim_s / wall if wall > 0 else float("nan"),
        "retarget_s": result.meta.get("retarget_s"),
        "compile_load_s": result.meta.get("compile_load_s"),
        "loop": result.meta.get("loop"),
        "dt_s": cfg.dt,
        "wn_rad_s": cfg.wn,
        "perturbations": perts,
    }
    from limbctl.experiments.avatar_motion import ground_summary

    s.update(ground_summary(result))  # --root physics: the root's drift, the contacts, a fall
    o = outcome(result)
    s.update(left_range=o["left_range"], warnings=[w for w in o["warnings"] if "left its range" in w])
    if s["saturated_joints"]:
        worst = max(per_sat, key=per_sat.get)
        s["warnings"].append(
            f"the reference exceeds the muscles' strength: {len(s['saturated_joints'])} joints saturate "
            f"({100 * s['saturated_fraction']:.1f} % of control periods; most {worst}, {100 * per_sat[worst]:.1f} %); "
            "the tracking error there is the muscles' limit, not the controller's")
    if ret.missing:
        s["warnings"].append(f"the clip has no joint for {', '.join(ret.missing)} (map {ret.map_name}): "
                             f"{'its joints are' if len(ret.missing) == 1 else 'their joints are'} held at neutral")
    jumps = ret.jumps()
    if jumps:
        worst = max(jumps, key=lambda j: jumps[j]["max_deg"])
        count = sum(j["count"] for j in jumps.values())
        plural = lambda n, w: f"{n} {w}{'s' if n > 1 else ''}"  # noqa: E731
        w = (f"the reference jumps by more than {JUMP_DEG:g} deg between two frames ({plural(count, 'jump')} in "
             f"{plural(len(jumps), 'hinge')}; most {worst}: {jumps[worst]['max_deg']:.0f} deg at "
             f"{jumps[worst]['times_s'][0]:.2f} s): a discontinuity of the clip")
        if s["saturated_fraction_at_jumps"] > 0:
            w += (f"; {100 * s['saturated_fraction_at_jumps']:.1f} % of control periods saturate within "
                  f"{JUMP_WINDOW_S:g} s of a jump: the tracking error there is the reference's jump, not the "
                  "muscles' limit")
        s["warnings"].append(w)
    return s


# ----------------------------------------------------------------------------- outputs
def clip_frames(clip, cfg: TrackConfig, result: SimResult) -> np.ndarray:
    """Indices of the clip's frames inside the tracked window."""
    # within 0.01 frames: BVH files round the frame time (0.03333333 s), which over 9000 frames moves a
    # frame's nominal time by 1e-3 frames
    f0 = int(math.ceil(cfg.start / clip.frame_time - 1e-2))
    f1 = int(math.floor((cfg.start + result.time[-1]) / clip.frame_time + 1e-2))
    return np.arange(f0, min(f1, clip.n_frames - 1) + 1)


def tracked_at(result: SimResult, plant: SkeletonPlant, t: np.ndarray, what: str = "position") -> np.ndarray:
    """The run's ``position`` (or ``q_ref``) at times ``t`` [s] from its start, in MuJoCo qpos order ``(len(t), nq)``,
    linear between control instants."""
    src = getattr(result, what)
    out = np.tile(plant.model.qpos0, (t.size, 1))
    for i, a in enumerate(plant.qadr):
        out[:, a] = np.interp(t, result.time, src[:, i])
    if plant.root is not None:  # a free pelvis: the welded model's layout (its pose goes as the root's, _root_at)
        out = np.delete(out, np.s_[plant.root[0]:plant.root[0] + 7], axis=1)
    return out


def _root_at(samples: ReferenceSamples, rest_model, ret: Retargeted, t: np.ndarray, dt: float, result=None):
    """Pelvis positions [m] and orientations (w, x, y, z) at times ``t`` [s] from the start (``RootMode.FOLLOW``),
    else None."""
    if result is not None and result.ground is not None:  # --root physics: where the free pelvis went
        k = np.minimum(np.rint(t / dt).astype(int), result.time.size - 1)
        rq = result.ground["root_q"][k]
        return np.ascontiguousarray(rq[:, :3]), np.ascontiguousarray(rq[:, 3:7])
    if samples.root_position_m is None:
        return None
    rf = RootFollower(rest_model, samples, ret.root.scale)
    k = np.minimum(np.rint(t / dt).astype(int), samples.t.size - 1)
    return rf.pos[k], rf.quat[k]


def plot(result: SimResult, out: OutputSet, stills=None, perts=(), name: str = "tracking.png") -> None:
    """Reference vs tracked angle for the four joints that move most, and (when rendered) a few frames of the
    reference ghost beside the muscle-driven avatar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from limbctl import plotting

    exc = np.ptp(result.q_ref, axis=0)
    joints = list(np.argsort(-exc)[:4])
    rows = 2 if stills else 1
    fig = plt.figure(figsize=(13, 3.0 + (3.2 if stills else 0)))
    gs = fig.add_gridspec(rows, 4, height_ratios=[1, 1.25] if stills else [1])
    for c, i in enumerate(joints):
        ax = fig.add_subplot(gs[0, c])
        ax.plot(result.time, np.degrees(result.q_ref[:, i]), color="0.55", lw=1.0, ls="--",
                label="retargeted reference")
        ax.plot(result.time, np.degrees(result.position[:, i]), color="k", lw=1.2, label="muscle-driven avatar")
        for p in perts:
            ax.axvspan(p.t0, p.t0 + (p.duration if math.isfinite(p.duration) else 0.05), color="tab:red", alpha=0.2)
        lo, hi = ax.get_ylim()
        if hi - lo < 10.0:  # at least 10 deg: a joint held still does not show its rounding noise as motion
            ax.set_ylim(0.5 * (lo + hi) - 5.0, 0.5 * (lo + hi) + 5.0)
        ax.set_title(result.joint_names[i], fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        if c == 0:
            ax.set_ylabel("[deg]")
            ax.legend(frameon=False, fontsize=7)
    if stills:
        for c, (t, img) in enumerate(stills[:4]):
            ax = fig.add_subplot(gs[1, c])
            ax.imshow(img)
            ax.set_title(f"t = {t:.2f} s: avatar | reference ghost", fontsize=8)
            ax.axis("off")
    fig.suptitle(f"limbctl track: {result.meta.get('motion', '')}", fontsize=10)
    fig.tight_layout()
    plotting.save_figure(fig, out, name)


def write_outputs(result: SimResult, plant: SkeletonPlant, clip, ret: Retargeted, samples: ReferenceSamples,
                  summary: dict, cfg: TrackConfig, out: OutputSet, video: bool = True, log=print,
                  progress: bool = False) -> None:
    """``motion.bvh`` (the clip's skeleton), ``avatar.bvh``, ``joints.npz``, ``tracking.png``, ``motion.mp4``
    (or ``.gif``, reference ghost beside the avatar) and ``summary.json``."""
    from limbctl.io import bvh
    from limbctl.reference.inverse import clip_motion

    fr = clip_frames(clip, cfg, result)
    q_clip = tracked_at(result, plant, fr * clip.frame_time - cfg.start)
    out.write_text("motion.bvh", bvh.clip_text(clip, clip_motion(clip, ret, q_clip, fr), clip.frame_time))
    fps = 1.0 / clip.frame_time
    tf = np.arange(0.0, result.time[-1] + 1e-9, 1.0 / fps)
    qpos = tracked_at(result, plant, tf)
    qref = tracked_at(result, plant, tf, "q_ref")
    rest_model = avatar.build_model(avatar.AvatarParams(height=cfg.height, mass=cfg.mass))
    root = _root_at(samples, rest_model, ret, tf, cfg.dt, result)
    out.write_text("avatar.bvh", bvh.bvh_text(rest_model, qpos, fps) if root is None
                   else bvh.bvh_text_root(rest_model, qpos, fps, *root))
    result.write_to(out, "joints.npz")
    stills = None
    ok = False
    if video:
        from limbctl.io import video as vid

        ok = vid.renders_or_says(log)
    if ok:
        ghost = vid.Ghost(qpos=qref, offset_m=(0.0, ghost_offset(cfg.height), 0.0), alpha=GHOST_ALPHA,
                          root_pos=None if root is None else root[0], root_quat=None if root is None else root[1])
        pick = np.linspace(0, tf.size - 1, 4).round().astype(int)
        for p in summary.get("perturbations", [])[:1]:  # show the first push at its largest deviation
            if p.get("max_deviation_t_s") is not None:
                k = int(np.argmin(np.abs(tf - p["max_deviation_t_s"])))
                pick[int(np.argmin(np.abs(pick - k)))] = k
                pick = np.unique(pick)
        cam = vid.FreeCamera(distance_factor=1.5, elevation_deg=-5.0)
        stills = [(float(tf[k]), img) for k, img in zip(pick, vid.render_frames(
            rest_model, qpos[pick], 480, 360, None, ghost=ghost.rows(pick), free=cam))]
        summary["video"] = vid.write_video(out, "motion", rest_model, qpos, fps, camera=None, ghost=ghost,
                                           free=cam, progress=progress)
    else:
        summary["video"] = None
    plot(result, out, stills, cfg.perturbations)
    out.write_text("summary.json", json_text(summary))


def ghost_offset(height: float) -> float:
    """Sideways distance of the ghost from the avatar [m]: 0.6 body heights (arms at the sides never touch)."""
    return 0.6 * height


def summary_table(summary: dict) -> str:
    rms, mx = summary["rms_error_deg"], summary["max_error_deg"]
    worst = max(mx, key=mx.get)
    c = summary["clip"]
    res = c["residual_rms_deg"]
    rows = [
        ("clip", f"{c['source']} ({c['frames']} frames, {1 / c['frame_time_s']:.4g} fps, map {c['skeleton_map']}, "
                 f"unit {c['unit']})"),
        ("largest retarget residual", f"{max(res.values()):.2f} deg RMS ({max(res, key=res.get)})"),
        ("folded / dropped BVH joints", f"{len(c['folded'])} / {len(c['dropped'])}"),
        ("low-pass", f"{summary['lowpass']['cutoff_hz']:g} Hz ({summary['lowpass']['design']})"),
        ("worst RMS tracking error", f"{max(rms.values()):.3f} deg ({max(rms, key=rms.get)})"),
        ("worst max tracking error", f"{mx[worst]:.3f} deg ({worst})"),
        ("saturated fraction", f"{summary['saturated_fraction']:.3f}"),
        ("simulated / wall", f"{summary['simulated_s']:.2f} s / {summary['wall_s']:.3f} s"),
        ("real-time factor", f"{factor_text(summary['real_time_factor'])} (the simulation alone)"),
        ("retargeting", f"{summary['retarget_s']:.3f} s (read, retarget, sample; apart)"),
    ]
    if summary.get("compile_load_s") is not None:
        rows.append(("compile / cache load", f"{summary['compile_load_s']:.2f} s (apart)"))
    for p in summary.get("perturbations", []):
        rt = p.get("recovery_time_s")
        rows.append((f"perturbation {p['perturbation']}",
                     f"max deviation {p['max_deviation_deg']:.2f} deg ({p.get('worst_joint')}), "
                     + (f"back within {p['recovery_tolerance_deg']:.2g} deg {rt:.3f} s after it ends"
                        if rt is not None else "not back by the end")))
    rows.append(("video", summary.get("video") or "not written"))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


# ----------------------------------------------------------------------------- measurement (limbctl bench)
def synthetic_clip(duration_s: float = 300.0, fps: float = 30.0, seed: int = 12, amplitude: float = 0.25,
                   f_max_hz: float = 0.6) -> str:
    """A BVH clip (the avatar's own skeleton, :mod:`limbctl.io.bvh`) of mixed sines within the joint ranges.

    Every hinge moves about its range's centre by three sines of random phase and frequency up to
    ``f_max_hz`` [Hz], their amplitudes summing to ``amplitude`` [-] of its range: a reference within the
    muscles' strength (the largest acceleration, ``amplitude * range * (2 pi f_max)^2``, is ~15 rad/s^2
    for a 150 deg joint; the pairs hold 3x the static gravity torque, ``avatar_joints.toml``).
    Frequencies and phases are drawn from ``numpy.random.default_rng(seed)``.
    """
    from limbctl.io import bvh

    rng = np.random.default_rng(seed)
    model = avatar.build_model()
    lo, hi = np.asarray(model.jnt_range).T
    n = int(round(duration_s * fps)) + 1
    t = np.arange(n) / fps
    f = rng.uniform(0.1, f_max_hz, size=(3, model.nq))
    ph = rng.uniform(0, 2 * np.pi, size=(3, model.nq))
    w = rng.dirichlet(np.ones(3), size=model.nq).T
    q = 0.5 * (lo + hi) + amplitude * (hi - lo) * np.einsum("kj,nkj->nj", w, np.sin(
        2 * np.pi * f[None] * t[:, None, None] + ph[None]))
    return bvh.bvh_text(model, q, fps)


def measure(duration_s: float = 300.0, fps: float = 30.0, log=print) -> dict:
    """Track :func:`synthetic_clip` of ``duration_s`` [s] at ``fps`` [1/s] and report the speed and accuracy.

    Returns ``{"clip_s", "fps", "frames", "read_retarget_sample_s", "compile_load_s", "wall_s",
    "real_time_factor", "worst_rms_error_deg", "worst_max_error_deg", "saturated_fraction", "loop"}``:
    the real-time factor is the simulated time over the loop's wall time alone; reading,
    retargeting and sampling the clip, and compiling (or loading) the kernels, are timed apart.
    """
    import tempfile

    with tempfile.TemporaryDirectory(prefix="limbctl-track-") as tmp:
        path = Path(tmp) / "sines.bvh"
        path.write_text(synthetic_clip(duration_s, fps))
        cfg = config(bvh=str(path))
        prepared = prepare(cfg)
        res, plant, clip, ret, samples = run(cfg, prepared=prepared)
    s = summarize(res, cfg, ret)
    out = {"clip_s": clip.duration, "fps": 1.0 / clip.frame_time, "frames": clip.n_frames,
           "read_retarget_sample_s": prepared[3], "compile_load_s": s["compile_load_s"], "wall_s": s["wall_s"],
           "real_time_factor": s["real_time_factor"], "worst_rms_error_deg": s["worst_rms_error_deg"],
           "worst_max_error_deg": max(s["max_error_deg"].values()), "saturated_fraction": s["saturated_fraction"],
           "loop": res.meta.get("loop", "python-stepped")}
    log(f"limbctl track: {out['clip_s']:.0f} s clip at {out['fps']:g} fps ({out['frames']} frames): read + retarget + "
        f"sample {out['read_retarget_sample_s']:.2f} s; tracking {out['wall_s']:.2f} s wall, "
        f"{out['real_time_factor']:.1f}x real time ({out['loop']}); worst joint RMS {out['worst_rms_error_deg']:.3f} "
        f"deg, max {out['worst_max_error_deg']:.3f} deg; saturated {100 * out['saturated_fraction']:.1f} %")
    return out
