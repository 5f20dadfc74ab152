"""``limbctl animate --model``: a motion file on any MuJoCo model with muscle actuators.

``config()`` gives the task, ``build(cfg)`` the model, loop, motion and start state,
``run(cfg)`` simulates it with the compiled loop (:class:`limbctl.loop.muscle_loop.MuscleLoop` on
:class:`limbctl.plants.mujoco_model.MuJoCoModel`), ``summarize`` gives the metrics, ``plot``
the figures and ``write_outputs`` the whole output set.

The motion (:func:`limbctl.reference.motion.load_model_motion`) names the model's joints; the joints it
names (or its ``control`` list) are controlled, the others that muscles cross move under
whatever acts on them, and joints no muscle crosses are held by what the model has (passive
forces, limits). Their drift from the start is reported. The reference is the motion's
minimum-jerk schedule, tabulated once (:class:`limbctl.reference.motion.TabulatedReference`), so the
whole run is one compiled call.

After the run, MuJoCo's bare ``mj_step`` replays the run's excitations from the same start to
record every joint's ``qpos`` (the video's frames, the uncontrolled joints' drift); the replay
is the same physics and must end at the run's state to 1e-9 (checked). The replay also records the
contacts seen (sampled once per control period) and every coordinate, from which the run is checked:
a joint more than half a turn (a slide: :data:`SLIDE_BEYOND_RANGE`) past its range has diverged, and a
free root that drops or turns past :attr:`ModelMotionConfig.root_drop_max` /
``root_turn_max_deg`` has fallen; either raises :class:`~limbctl.errors.SimulationDiverged` (one line,
with the time), as the law does not drive a free root (its inverse dynamics holds the root still).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from limbctl.control.law import ST_EXACT
from limbctl.loop.muscle_loop import ControlPeriod, LawParams, MuscleLoop, Weights
from limbctl.loop.record import LoopResult
from limbctl.errors import LimbctlError, SimulationDiverged, check_positive, diverged
from limbctl.io import OutputSet, factor_text, json_text
from limbctl.metrics import RANGE_TOLERANCE_DEG, left_range
from limbctl.mjlib import JNT_BALL, JNT_FREE, JNT_HINGE, JNT_SLIDE, copy_data
from limbctl.reference.motion import ModelMotion, TabulatedReference, load_model_motion
from limbctl.plants.mujoco_model import DofRole, MuJoCoModel, load_mjmodel
from limbctl.plants.divergence import Q_BEYOND_RANGE
from limbctl.plants.skeleton import mujoco_log_off

OUTPUTS = frozenset({"motion.mp4", "motion.gif", "joints.npz", "tracking.png", "muscles.png", "summary.json"})
"""Every file an output set of ``animate --model`` can hold."""
REPLAY_ATOL = 1e-9
"""The bare replay must reach the run's final ``qpos`` to this [rad]."""
REACH_TOLERANCE_DEG = 2.0
"""A run ending farther than this from its last pose on a controlled joint is warned about [deg]."""
DRIFT_WARN_DEG = 5.0
"""An uncontrolled hinge moving farther than this from its start is warned about [deg]."""
SLIDE_RANGE_TOLERANCE = 0.01
"""How far past its range [m] a slide may go before the run reports it as leaving it (the hinges':
:data:`limbctl.metrics.RANGE_TOLERANCE_DEG`): MuJoCo's soft limits give millimetres under load."""
SLIDE_BEYOND_RANGE = 1.0
"""How far past its range [m] a slide may be before the state counts as diverged (a hinge: half a
turn, :data:`limbctl.plants.divergence.Q_BEYOND_RANGE`): a metre through a stop is no mechanism's."""


@dataclass(frozen=True)
class ModelMotionConfig:
    """A motion on a MuJoCo muscle model.

    Attributes
    ----------
    model : str
        ``myo:NAME`` or an MJCF path (:func:`limbctl.plants.mujoco_model.load_mjmodel`).
    motion : str
        A shipped motion's name or a TOML file (:func:`limbctl.reference.motion.motion_path`).
    duration : float | None
        Simulated time [s] (None: one pass through the motion's poses).
    dt : float | None
        Control period [s], a whole multiple of the model's timestep (None: the timestep).
    omega_n : float
        Closed-loop poles [rad/s] (all at ``-omega_n``; :class:`limbctl.loop.muscle_loop.LawParams`).
    fps : int
        Frames per second of the video [1/s].
    weights : Weights
        Static-optimization weights.
    root_drop_max : float
        A free root (a free joint above the muscles' joints, MyoSuite's legs' pelvis) that drops more
        than this along gravity from its start has fallen, and the run fails [m]. 5 cm: a standing
        body's pelvis sways by a few centimetres (MyoSuite's legs at rest: see the README); the law
        does not drive the root, so a larger drop is the body falling, not the motion.
    root_turn_max_deg : float
        Likewise for its rotation from its start (the angle of the relative quaternion) [deg]. 15 deg.
    """

    model: str
    motion: str
    duration: float | None = None
    dt: float | None = None
    omega_n: float = 20.0
    fps: int = 30
    weights: Weights = Weights.UNIFORM
    root_drop_max: float = 0.05
    root_turn_max_deg: float = 15.0

    def __post_init__(self) -> None:
        if self.duration is not None:
            check_positive("duration", self.duration, "s")
        check_positive("root_drop_max", self.root_drop_max, "m")
        check_positive("root_turn_max_deg", self.root_turn_max_deg, "deg")
        if not isinstance(self.fps, int) or isinstance(self.fps, bool) or self.fps < 1:
            raise LimbctlError(f"fps must be a positive integer [1/s], got {self.fps!r}")


def config(model: str, motion: str, **overrides) -> ModelMotionConfig:
    """The task of ``animate --model MODEL --motion MOTION``."""
    return replace(ModelMotionConfig(model, motion), **overrides)


@dataclass(frozen=True)
class Built:
    """What :func:`build` makes: nothing simulated yet.

    Attributes
    ----------
    model : MuJoCoModel
        Controlling the motion's joints.
    loop : MuscleLoop
    motion : ModelMotion
    reference : TabulatedReference
    start : mujoco.MjData
        The start state (``mj_step1`` current; activations that hold it).
    duration : float
        Simulated time [s], whole periods.
    load_s : float
        Wall time of loading and describing the model [s].
    compile_s : float
        Wall time of compiling the law's kernels, or loading them from Numba's cache
        (:func:`limbctl.loop.precompile.warm_mujoco_law`), apart from ``load_s`` [s].
    """

    model: MuJoCoModel
    loop: MuscleLoop
    motion: ModelMotion
    reference: TabulatedReference
    start: mujoco.MjData
    duration: float
    load_s: float
    compile_s: float


def build(cfg: ModelMotionConfig) -> Built:
    """Load the model, validate the motion against it and make the start state."""
    from limbctl.loop.precompile import warm_mujoco_law

    t0 = time.perf_counter()
    mj = load_mjmodel(cfg.model)
    full = MuJoCoModel.from_mjmodel(mj, source=cfg.model)
    params = LawParams(omega_n=cfg.omega_n, dt=cfg.dt if cfg.dt is not None else full.timestep, weights=cfg.weights)
    # the loop's period, validated once (a whole multiple of the timestep, stable at these gains) before
    # the motion's times are rounded to it and before any compile; the loop below takes it as it is
    period = ControlPeriod.of(full, params)
    mm = load_model_motion(cfg.motion, full, period.dt)
    t1 = time.perf_counter()
    warm_mujoco_law()  # once the input is checked: the law's kernels compile, or load from Numba's cache
    t2 = time.perf_counter()
    model = full if mm.control == full.controlled_names else MuJoCoModel.from_mjmodel(mj, control=mm.control,
                                                                                        source=cfg.model)
    loop = MuscleLoop(model, params, period)
    dt = loop.dt
    duration = cfg.duration if cfg.duration is not None else mm.motion.one_pass_duration()
    n = int(round(duration / dt))
    if n < 1:
        raise LimbctlError(f"duration must be at least one control period ({dt:g} s), got {duration:g} s")
    ref = TabulatedReference(mm.motion, dt, n)
    m = model.mjmodel
    d = mujoco.MjData(m)
    model.set_pose(d, mm.motion.start)
    for jn, q in mm.initial.items():
        d.qpos[model.joint(jn).qpos] = q
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    d.act[model.act_adr] = loop.holding_activation(d)[0]
    return Built(model, loop, mm, ref, d, n * dt, t1 - t0 + time.perf_counter() - t2, t2 - t1)


@dataclass(frozen=True)
class ModelRun:
    """A run of :func:`run`.

    Attributes
    ----------
    result : LoopResult
    built : Built
    qpos : ndarray ``(N+1, nq)``
        Every coordinate at ``t_k = k dt`` (from the bare replay).
    compile_s : float
        Wall time of Numba compiling the kernels, or loading its cache [s]: :attr:`Built.compile_s`
        and the first, one-period call.
    contacts : ndarray of int ``(N+1,)``
        Contacts active at ``t_k`` (from the replay; MuJoCo's ``ncon``).
    contact_bodies : tuple of str
        The bodies those contacts touched (``body_names``; the world counts as a body), sorted.
    contact_on_chain : bool
        Whether a contact touched a body the controlled joints move or hang from (:func:`moved_bodies`).
    """

    result: LoopResult
    built: Built
    qpos: np.ndarray
    compile_s: float
    contacts: np.ndarray
    contact_bodies: tuple[str, ...]
    contact_on_chain: bool


def free_roots(model: MuJoCoModel) -> tuple[str, ...]:
    """The free joints above a controlled joint (a floating base the muscles' joints hang from)."""
    m = model.mjmodel
    above = set()
    for dof in model.controlled:
        b = int(m.jnt_bodyid[m.dof_jntid[dof]])
        while b > 0:
            above.add(b)
            b = int(m.body_parentid[b])
    return tuple(model.joint_names[j] for j in range(m.njnt)
                 if m.jnt_type[j] == JNT_FREE and int(m.jnt_bodyid[j]) in above)


def moved_bodies(model: MuJoCoModel) -> frozenset:
    """Indices of the bodies the controlled joints move or hang from: their own bodies, every body below
    them and every body above them up to the world (a free root). A contact on one of these pushes on
    the controlled chain; the law's inverse dynamics has no contact forces."""
    m = model.mjmodel
    joints = {int(m.jnt_bodyid[m.dof_jntid[dof]]) for dof in model.controlled}
    out = set()
    for b in range(1, m.nbody):
        a = b
        while a > 0 and a not in joints:
            a = int(m.body_parentid[a])
        if a > 0:  # b is at or below a controlled joint
            out.add(b)
    for b in joints:
        while b > 0:
            out.add(b)
            b = int(m.body_parentid[b])
    return frozenset(out)


def _turn(quat: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] of each unit quaternion row ``(N, 4)`` from the first: ``2 acos |q0 . q|``."""
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return 2.0 * np.arccos(np.clip(np.abs(quat @ quat[0]), 0.0, 1.0))


def free_motion(model: MuJoCoModel, qpos: np.ndarray, name: str) -> dict:
    """How the free joint ``name`` moved over ``qpos`` ``(N+1, nq)``, per row: ``shift`` [m] (distance
    from its start), ``drop`` [m] (along gravity; along -z without gravity) and ``turn`` [rad]."""
    m = model.mjmodel
    a = model.joint(name).qpos
    p = qpos[:, a:a + 3]
    g = np.asarray(m.opt.gravity, float)
    down = g / np.linalg.norm(g) if np.linalg.norm(g) > 0 else np.array([0.0, 0.0, -1.0])
    return {"shift": np.linalg.norm(p - p[0], axis=1), "drop": (p - p[0]) @ down,
            "turn": _turn(qpos[:, a + 3:a + 7])}


def check_run(mr: "ModelRun", cfg: ModelMotionConfig) -> None:
    """Raise :class:`SimulationDiverged` (one line, with the time) if a joint went far past its range
    (diverged: a hinge by more than half a turn, a slide by :data:`SLIDE_BEYOND_RANGE`) or a free root fell
    (dropped more than ``cfg.root_drop_max`` or turned more than ``cfg.root_turn_max_deg``)."""
    res, model = mr.result, mr.built.model
    t = res.time
    for jn in model.joint_names:
        info = model.joint(jn)
        if info.kind not in (JNT_HINGE, JNT_SLIDE) or not math.isfinite(info.range[0]):
            continue
        x = mr.qpos[:, info.qpos]
        beyond = np.maximum(info.range[0] - x, x - info.range[1])
        limit = Q_BEYOND_RANGE if info.kind == JNT_HINGE else SLIDE_BEYOND_RANGE
        bad = np.nonzero(beyond > limit)[0]
        if bad.size:
            k = int(bad[0])
            cause = (f"{jn} at {x[k] * info.scale:.4g} {info.unit}, more than {limit * info.scale:g} {info.unit} "
                     f"beyond its range [{info.range[0] * info.scale:g}, {info.range[1] * info.scale:g}] {info.unit}")
            i = max(k - 1, 0)  # the last sound state
            raise diverged(t[k], cause, t[i], res.joint_names, np.degrees(res.position[i]), np.degrees(res.qd[i]))
    for jn in free_roots(model):
        fm = free_motion(model, mr.qpos, jn)
        fell = (fm["drop"] > cfg.root_drop_max) | (np.degrees(fm["turn"]) > cfg.root_turn_max_deg)
        if fell.any():
            k = int(np.argmax(fell))
            raise RootFell(
                f"the free root {jn!r} fell at t={t[k]:.6g} s: it had dropped {100 * fm['drop'][k]:.3g} cm and "
                f"turned {math.degrees(fm['turn'][k]):.3g} deg from its start (limits {100 * cfg.root_drop_max:g} cm, "
                f"{cfg.root_turn_max_deg:g} deg); the law does not drive a free root, so this run's tracking "
                f"means nothing")


class RootFell(SimulationDiverged):
    """A free root fell during a run (:func:`check_run`): the run fails, with the time."""


def run(cfg: ModelMotionConfig, built: Built | None = None) -> ModelRun:
    """Simulate ``cfg`` with the compiled loop, then replay it for every joint's trajectory and check it
    (:func:`check_run`). MuJoCo's log is off meanwhile: a diverging state is raised, not printed."""
    b = build(cfg) if built is None else built
    with mujoco_log_off():
        return _run(cfg, b)


def _run(cfg: ModelMotionConfig, b: Built) -> ModelRun:
    m = b.model.mjmodel
    t0 = time.perf_counter()
    b.loop.run(b.reference, b.loop.dt, d=copy_data(m, b.start))  # compiles, or loads Numba's cache
    compile_s = b.compile_s + time.perf_counter() - t0
    d = copy_data(m, b.start)
    res = b.loop.run(b.reference, b.duration, d=d)
    res = replace(res, meta={**res.meta, "motion": b.motion.motion.name})
    # the bare replay: every coordinate per period (what the loop records is the controlled DOFs only),
    # and the contacts at each period's start
    r = copy_data(m, b.start)
    N = res.time.size - 1
    qpos = np.empty((N + 1, m.nq))
    ncon = np.empty(N + 1, dtype=np.int64)
    touched = set()
    for k in range(N + 1):
        qpos[k], ncon[k] = r.qpos, r.ncon
        if r.ncon:
            touched.update(m.geom_bodyid[r.contact.geom[:r.ncon]].ravel().tolist())
        if k == N:
            break
        r.ctrl[:] = res.excitation[k]
        for _ in range(b.loop.n_sub):
            mujoco.mj_step(m, r)
    if np.abs(qpos[-1] - d.qpos).max() > REPLAY_ATOL:
        raise RuntimeError("the bare replay did not reach the run's final state")
    mr = ModelRun(res, b, qpos, compile_s, ncon, tuple(sorted(b.model.body_names[i] for i in touched)),
                  bool(touched & moved_bodies(b.model)))
    check_run(mr, cfg)
    return mr


def summarize(mr: ModelRun, cfg: ModelMotionConfig) -> dict:
    """Per-joint RMS/max/final error (``_deg`` for hinges, ``_m`` for slides), the periods whose torque the
    muscles could not give (``torque_missed_fraction``, max residual per DOF) apart from those with an
    excitation at its bound (``excitation_at_max_fraction``: the activation changing as fast as it can,
    the torque met), the uncontrolled joints' drift (free joints: position [cm] and rotation [deg]), the
    free root's drop and turn, the contacts seen, the joints that left their range, real-time factor, and
    the compile and load times apart."""
    res, b = mr.result, mr.built
    model = b.model
    m = model.mjmodel
    names = list(res.joint_names)
    infos = [model.joint(n) for n in names]
    scale = np.array([i.scale for i in infos])
    e = model.controlled_errors(res.position, res.q_ref)
    err = e * scale  # deg for a hinge, m for a slide
    for c in model.ball_row:  # a ball joint: the angle of log(q^-1 q*) [deg], on each of its three columns
        err[:, c:c + 3] = np.degrees(np.linalg.norm(e[:, c:c + 3], axis=1))[:, None]
    e = res.excitation[:-1]
    at_hi = e >= model.e_hi - 1e-9
    at_lo = e <= model.e_lo + 1e-9
    sim = float(res.time[-1])
    roots = free_roots(model)
    drift = {}
    for jn in model.joint_names:
        info = model.joint(jn)
        if info.role in (DofRole.CONTROLLED, DofRole.DEPENDENT):  # dependents follow their couplings
            continue
        if info.kind == JNT_FREE:
            fm = free_motion(model, mr.qpos, jn)
            drift[jn] = {"role": info.role.value, "kind": "free", "root": jn in roots,
                         "max_drift": float(100 * fm["shift"].max()), "unit": "cm",
                         "max_drop_cm": float(100 * fm["drop"].max()),
                         "max_turn_deg": float(np.degrees(fm["turn"].max()))}
            continue
        if info.kind == JNT_BALL:
            turn = _turn(mr.qpos[:, info.qpos:info.qpos + 4])
            drift[jn] = {"role": info.role.value, "kind": "ball", "max_drift": float(np.degrees(turn.max())),
                         "unit": "deg"}
            continue
        x = mr.qpos[:, info.qpos]
        drift[jn] = {"role": info.role.value, "kind": "slide" if info.unit == "m" else "hinge",
                     "max_drift": float(np.abs(x - x[0]).max() * info.scale), "unit": info.unit}
    final_err = np.abs(err[-1])
    last_pose = b.motion.motion.phases[-1].target
    off_pose = np.abs(res.position[-1] - last_pose) * scale
    warnings = []
    reach = np.where(scale == 1.0, SLIDE_RANGE_TOLERANCE, REACH_TOLERANCE_DEG)
    j = int(np.argmax(off_pose / reach))
    if not b.motion.motion.loop and off_pose[j] > reach[j]:
        u = infos[j].unit
        warnings.append(f"the run ends {off_pose[j]:.3g} {u} from its last pose on {names[j]} (tolerance "
                        f"{reach[j]:g} {u}): it did not reach the pose")
    lr = None
    for i, info in enumerate(infos):
        if not math.isfinite(info.range[0]) or info.kind == JNT_BALL:  # a ball's cone: MuJoCo's limit
            continue
        tol = RANGE_TOLERANCE_DEG if info.unit == "deg" else SLIDE_RANGE_TOLERANCE
        out = left_range(res.time, res.position[:, i] * info.scale, info.range[0] * info.scale,
                         info.range[1] * info.scale, tol)
        if out is not None and (lr is None or out["t_s"] < lr["t_s"]):
            lo, hi = (x * info.scale for x in info.range)
            lr = {"joint": info.name, "t_s": out["t_s"], "extreme": out["extreme"], "extreme_t_s": out["extreme_t_s"],
                  "range": [lo, hi], "unit": info.unit, "tolerance": tol}
    if lr is not None:
        warnings.append(f"{lr['joint']} left its range [{lr['range'][0]:g}, {lr['range'][1]:g}] {lr['unit']} at "
                        f"t={lr['t_s']:.4g} s and reached {lr['extreme']:.4g} {lr['unit']} at "
                        f"t={lr['extreme_t_s']:.4g} s")
    moved = {jn: v for jn, v in drift.items() if v["unit"] == "deg" and v["max_drift"] > DRIFT_WARN_DEG}
    if moved:
        jn = max(moved, key=lambda k: moved[k]["max_drift"])
        hint = ("add it to the motion's control list to hold it" if moved[jn]["role"] == DofRole.EXCLUDED.value
                else "no muscle crosses it: only the model's own forces hold it")
        warnings.append(f"{len(moved)} uncontrolled joint(s) moved more than {DRIFT_WARN_DEG:g} deg, most "
                        f"{jn} ({moved[jn]['max_drift']:.3g} deg; {hint})")
    root = None
    if roots:
        v = drift[roots[0]]
        root = {"joint": roots[0], "max_drop_cm": v["max_drop_cm"], "max_turn_deg": v["max_turn_deg"],
                "max_shift_cm": v["max_drift"], "drop_limit_cm": 100 * cfg.root_drop_max,
                "turn_limit_deg": cfg.root_turn_max_deg}
        warnings.append(f"the law does not drive the free root {roots[0]!r}: it dropped {root['max_drop_cm']:.3g} cm "
                        f"and turned {root['max_turn_deg']:.3g} deg (the run fails beyond {root['drop_limit_cm']:g} cm "
                        f"or {cfg.root_turn_max_deg:g} deg); the tracking figures assume it held still")
    contacts = {"max_simultaneous": int(mr.contacts.max()), "fraction_of_periods": float(np.mean(mr.contacts > 0)),
                "bodies": list(mr.contact_bodies), "on_controlled_chain": mr.contact_on_chain}
    if mr.contact_on_chain:
        warnings.append(f"up to {contacts['max_simultaneous']} contacts (bodies: {', '.join(mr.contact_bodies)}) in "
                        f"{100 * contacts['fraction_of_periods']:.0f} % of periods: contact forces are not in the "
                        "law's inverse dynamics")
    missed = float(np.mean(res.status[:-1] != ST_EXACT))
    if missed > 0:
        warnings.append(f"the muscles could not give the torque asked for in {100 * missed:.1f} % of control "
                        f"periods (summary.json: max_residual_Nm per joint)")
    hinge = [i for i, info in enumerate(infos) if info.unit == "deg"]
    slide = [i for i, info in enumerate(infos) if info.unit == "m"]

    def per(values, idx, nd=6):
        return {names[i]: round(float(values[i]), nd) for i in idx}

    rms, mx, resid = np.sqrt(np.mean(err**2, axis=0)), np.abs(err).max(axis=0), np.abs(res.residual).max(axis=0)
    errors = {f"{k}_deg": per(v, hinge) for k, v in (("rms_error", rms), ("max_error", mx), ("final_error", final_err))}
    if slide:
        errors.update({f"{k}_m": per(v, slide, 9) for k, v in (("rms_error", rms), ("max_error", mx),
                                                                ("final_error", final_err))})
    return {
        "model": cfg.model, "motion": b.motion.motion.name, "motion_source": b.motion.motion.source,
        "controlled_joints": names, "n_controlled": len(names), "n_dof": int(m.nv), "n_muscles": model.nu,
        "dependent_joints": list(model.dependent), "uncontrolled_joints": drift, "free_root": root,
        "contacts": contacts,
        "dt": b.loop.dt, "n_sub": b.loop.n_sub, "omega_n": cfg.omega_n, "weights": cfg.weights.value,
        **errors,
        "left_range": lr,
        "torque_missed_fraction": missed,
        "excitation_at_max_fraction": float(np.mean(np.any(at_hi, axis=1))),
        "excitation_at_max_fraction_per_muscle": {n: float(f) for n, f in zip(res.muscle_names, at_hi.mean(axis=0))
                                                  if f > 0},
        "excitation_at_min_fraction": float(np.mean(at_lo)),
        "max_residual_Nm": {names[i]: float(resid[i]) for i in hinge},
        **({"max_residual_N": {names[i]: float(resid[i]) for i in slide}} if slide else {}),
        "finite": bool(np.all(np.isfinite(res.position)) and np.all(np.isfinite(res.excitation))),
        "simulated_s": sim, "wall_s": res.wall, "real_time_factor": sim / res.wall if res.wall > 0 else None,
        "load_s": b.load_s, "compile_load_s": mr.compile_s, "warnings": warnings,
    }


def muscles_figure(result: LoopResult, slides=()):
    """Activation (solid) and excitation (dotted) of each muscle over time; a heat map beyond 12 muscles.
    The joints named in ``slides`` are drawn in cm, the others in degrees."""
    import matplotlib.pyplot as plt

    if len(result.muscle_names) > 12:
        from limbctl.plotting import excitation_heatmap

        return excitation_heatmap(result)
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, height_ratios=(1, 1.4))
    for i, name in enumerate(result.joint_names):
        s = 100.0 if name in slides else np.degrees(1.0)
        ax0.plot(result.time, s * result.q_ref[:, i], color=f"C{i}", ls="--", lw=1)
        ax0.plot(result.time, s * result.position[:, i], color=f"C{i}", lw=1.6,
                 label=f"{name} [cm]" if name in slides else name)
    ax0.set_ylabel("angle [deg] (slides: cm; dashed: reference)" if slides else "angle [deg] (dashed: reference)")
    ax0.legend(loc="best", frameon=False, fontsize=8)
    for j, name in enumerate(result.muscle_names):
        ax1.plot(result.time, result.activation[:, j], color=f"C{j}", lw=1.6, label=name)
        ax1.plot(result.time, result.excitation[:, j], color=f"C{j}", lw=0.7, ls=":")
    ax1.set_ylabel("activation (solid), excitation (dotted)")
    ax1.set_xlabel("time [s]")
    ax1.legend(ncol=3, loc="upper right", frameon=False, fontsize=8)
    fig.suptitle(f"Muscles: {result.meta.get('motion', '')}")
    fig.tight_layout()
    return fig


def plot(mr: ModelRun, out: OutputSet) -> None:
    """``tracking.png`` and ``muscles.png``."""
    from limbctl import plotting

    model = mr.built.model
    slides = [n for n in mr.result.joint_names if model.joint(n).unit == "m"]
    plotting.save_figure(plotting.tracking_figure(mr.result, slides=slides), out, "tracking.png")
    plotting.save_figure(muscles_figure(mr.result, slides), out, "muscles.png")


def frames(mr: ModelRun, fps: int) -> np.ndarray:
    """``qpos`` ``(F, nq)`` sampled at ``fps`` from the replay."""
    t = mr.result.time
    tf = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    idx = np.minimum(np.rint(tf / mr.built.loop.dt).astype(int), t.size - 1)
    return mr.qpos[idx]


def write_outputs(mr: ModelRun, summary: dict, cfg: ModelMotionConfig, out: OutputSet, video: bool = True,
                  log=print, progress: bool = False) -> None:
    """``joints.npz`` (every muscle's excitation, activation and force; ``q``, ``q_ref``, every coordinate),
    ``tracking.png``, ``muscles.png``, ``motion.mp4`` (or ``.gif``) and ``summary.json``."""
    m = mr.built.model.mjmodel
    arrays = mr.result.arrays()
    arrays["qpos_all"] = mr.qpos
    arrays["qpos_names"] = np.array(mr.built.model.joint_names)
    arrays["qpos_adr"] = np.asarray(m.jnt_qposadr)
    with open(out.path("joints.npz"), "wb") as fh:
        np.savez_compressed(fh, **arrays)
    plot(mr, out)
    summary["video"] = None
    if video:
        from limbctl.io import video as vid

        if vid.renders_or_says(log):
            summary["video"] = vid.write_video(out, "motion", m, frames(mr, cfg.fps), cfg.fps, progress=progress)
    out.write_text("summary.json", json_text(summary))


def summary_table(summary: dict) -> str:
    """A short human-readable table of a run."""
    rows = [
        ("model / motion", f"{summary['model']} / {summary['motion']}"),
        ("controlled / DOFs / muscles", f"{summary['n_controlled']} / {summary['n_dof']} / {summary['n_muscles']}"),
    ]
    for unit in ("deg", "m"):
        rms, mx = summary.get(f"rms_error_{unit}"), summary.get(f"max_error_{unit}")
        if rms:
            worst = max(mx, key=mx.get)
            rows += [(f"worst RMS tracking error{' (slides)' if unit == 'm' else ''}",
                      f"{max(rms.values()):.4g} {unit} ({max(rms, key=rms.get)})"),
                     (f"worst max tracking error{' (slides)' if unit == 'm' else ''}",
                      f"{mx[worst]:.4g} {unit} ({worst})")]
    res = list(summary["max_residual_Nm"].values()) + list(summary.get("max_residual_N", {}).values())
    drift = summary["uncontrolled_joints"]
    big = max(drift, key=lambda k: drift[k]["max_drift"] / (1.0 if drift[k]["unit"] == "deg" else 0.01)) \
        if drift else None
    rows += [
        ("torque missed (periods)", f"{summary['torque_missed_fraction']:.3f} (max residual {max(res):.3g} "
                                    f"{'N m or N' if 'max_residual_N' in summary else 'N m'})"),
        ("excitation at its maximum", f"{summary['excitation_at_max_fraction']:.3f} of periods (the torque met or not: "
                                      "see the line above)"),
        ("uncontrolled joints", f"{len(drift)}" + (
            f" (largest drift {drift[big]['max_drift']:.3g} {drift[big]['unit']}, {big})" if big else "")),
    ]
    r = summary.get("free_root")
    if r:
        rows.append(("free root (not driven)", f"{r['joint']}: dropped {r['max_drop_cm']:.3g} cm, turned "
                                               f"{r['max_turn_deg']:.3g} deg (fails beyond {r['drop_limit_cm']:g} cm "
                                               f"or {r['turn_limit_deg']:g} deg)"))
    c = summary["contacts"]
    rows.append(("contacts", f"up to {c['max_simultaneous']}" + (f" ({', '.join(c['bodies'])})" if c["bodies"]
                                                                 else "")))
    rows += [
        ("simulated / wall", f"{summary['simulated_s']:.2f} s / {summary['wall_s']:.3f} s"),
        ("real-time factor", f"{factor_text(summary['real_time_factor'])} (the simulation alone)"),
        ("model load / Numba compile", f"{summary['load_s']:.2f} s / {summary['compile_load_s']:.2f} s, not in "
                                       "the wall time"),
        ("video", summary.get("video") or "not written"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
