"""``limbctl animate --model``: a motion file on any MuJoCo model with muscle actuators.

``config()`` gives the task, ``build(cfg)`` the model, loop, motion and start state,
``run(cfg)`` simulates it with the compiled loop (:class:`limbctl.control.law.MuscleLoop` on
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
is the same physics and must end at the run's state to 1e-9 (checked).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from limbctl.control.law import ST_EXACT, LawParams, LoopResult, MuscleLoop, Weights
from limbctl.errors import LimbctlError, check_positive
from limbctl.io import OutputSet, json_text
from limbctl.reference.motion import ModelMotion, TabulatedReference, load_model_motion
from limbctl.plants.mujoco_model import DofRole, MuJoCoModel, load_mjmodel

OUTPUTS = frozenset({"motion.mp4", "motion.gif", "joints.npz", "tracking.png", "muscles.png", "summary.json"})
"""Every file an output set of ``animate --model`` can hold."""
REPLAY_ATOL = 1e-9
"""The bare replay must reach the run's final ``qpos`` to this [rad]."""
REACH_TOLERANCE_DEG = 2.0
"""A run ending farther than this from its last pose on a controlled joint is warned about [deg]."""
DRIFT_WARN_DEG = 5.0
"""An uncontrolled hinge moving farther than this from its start is warned about [deg]."""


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
        Closed-loop poles [rad/s] (all at ``-omega_n``; :class:`limbctl.control.law.LawParams`).
    fps : int
        Frames per second of the video [1/s].
    weights : Weights
        Static-optimization weights.
    """

    model: str
    motion: str
    duration: float | None = None
    dt: float | None = None
    omega_n: float = 20.0
    fps: int = 30
    weights: Weights = Weights.UNIFORM

    def __post_init__(self) -> None:
        if self.duration is not None:
            check_positive("duration", self.duration, "s")
        if self.dt is not None:
            check_positive("dt", self.dt, "s")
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
    """

    model: MuJoCoModel
    loop: MuscleLoop
    motion: ModelMotion
    reference: TabulatedReference
    start: mujoco.MjData
    duration: float
    load_s: float


def build(cfg: ModelMotionConfig) -> Built:
    """Load the model, validate the motion against it and make the start state."""
    t0 = time.perf_counter()
    mj = load_mjmodel(cfg.model)
    full = MuJoCoModel.from_mjmodel(mj)
    dt = cfg.dt if cfg.dt is not None else full.timestep
    mm = load_model_motion(cfg.motion, full, dt)
    model = full if mm.control == full.controlled_names else MuJoCoModel.from_mjmodel(mj, control=mm.control)
    loop = MuscleLoop(model, LawParams(omega_n=cfg.omega_n, dt=dt, weights=cfg.weights))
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
    return Built(model, loop, mm, ref, d, n * dt, time.perf_counter() - t0)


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
        Wall time of the first, one-period call (Numba compiles, or loads its cache) [s].
    """

    result: LoopResult
    built: Built
    qpos: np.ndarray
    compile_s: float


def _copy(m: mujoco.MjModel, src: mujoco.MjData) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, src)
    return d


def run(cfg: ModelMotionConfig, built: Built | None = None) -> ModelRun:
    """Simulate ``cfg`` with the compiled loop, then replay it for every joint's trajectory."""
    b = build(cfg) if built is None else built
    m = b.model.mjmodel
    t0 = time.perf_counter()
    b.loop.run(b.reference, b.loop.dt, d=_copy(m, b.start))  # compiles, or loads Numba's cache
    compile_s = time.perf_counter() - t0
    d = _copy(m, b.start)
    res = b.loop.run(b.reference, b.duration, d=d)
    res = replace(res, meta={**res.meta, "motion": b.motion.motion.name})
    # the bare replay: every coordinate per period (what the loop records is the controlled DOFs only)
    r = _copy(m, b.start)
    N = res.t.size - 1
    qpos = np.empty((N + 1, m.nq))
    qpos[0] = r.qpos
    for k in range(N):
        r.ctrl[:] = res.excitation[k]
        for _ in range(b.loop.n_sub):
            mujoco.mj_step(m, r)
        qpos[k + 1] = r.qpos
    if np.abs(qpos[-1] - d.qpos).max() > REPLAY_ATOL:
        raise RuntimeError("the bare replay did not reach the run's final state")
    return ModelRun(res, b, qpos, compile_s)


def summarize(mr: ModelRun, cfg: ModelMotionConfig) -> dict:
    """Per-joint RMS/max error, saturation, infeasible-torque fraction and max residual per DOF, the
    uncontrolled joints' drift, real-time factor, and the compile and load times apart."""
    res, b = mr.result, mr.built
    model = b.model
    m = model.mjmodel
    err = np.degrees(res.q - res.q_ref)
    names = list(res.joint_names)
    e = res.excitation[:-1]
    at_hi = e >= model.e_hi - 1e-9
    at_lo = e <= model.e_lo + 1e-9
    sim = float(res.t[-1])
    drift = {}
    for jn in model.joint_names:
        info = model.joint(jn)
        if info.role in (DofRole.CONTROLLED, DofRole.DEPENDENT):  # dependents follow their couplings
            continue
        jt = int(m.jnt_type[m.joint(jn).id])
        if jt not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            continue
        x = mr.qpos[:, info.qpos]
        scale = math.degrees(1.0) if jt == int(mujoco.mjtJoint.mjJNT_HINGE) else 1.0
        drift[jn] = {"role": info.role.value, "max_drift": float(np.abs(x - x[0]).max() * scale),
                     "unit": "deg" if scale != 1.0 else "m"}
    final_err = np.abs(err[-1])
    last_pose = b.motion.motion.phases[-1].target
    off_pose = np.degrees(np.abs(res.q[-1] - last_pose))
    warnings = []
    j = int(np.argmax(off_pose))
    if not b.motion.motion.loop and off_pose[j] > REACH_TOLERANCE_DEG:
        warnings.append(f"the run ends {off_pose[j]:.3g} deg from its last pose on {names[j]} (tolerance "
                        f"{REACH_TOLERANCE_DEG:g} deg): it did not reach the pose")
    moved = {jn: v for jn, v in drift.items() if v["unit"] == "deg" and v["max_drift"] > DRIFT_WARN_DEG}
    if moved:
        jn = max(moved, key=lambda k: moved[k]["max_drift"])
        hint = ("add it to the motion's control list to hold it" if moved[jn]["role"] == DofRole.EXCLUDED.value
                else "no muscle crosses it: only the model's own forces hold it")
        warnings.append(f"{len(moved)} uncontrolled joint(s) moved more than {DRIFT_WARN_DEG:g} deg, most "
                        f"{jn} ({moved[jn]['max_drift']:.3g} deg; {hint})")
    infeasible = float(np.mean(res.status[:-1] != ST_EXACT))
    if infeasible > 0:
        warnings.append(f"the muscles could not give the torque asked for in {100 * infeasible:.1f} % of control "
                        f"periods (summary.json: max_residual_Nm per joint)")
    return {
        "model": cfg.model, "motion": b.motion.motion.name, "motion_source": b.motion.motion.source,
        "controlled_joints": names, "n_controlled": len(names), "n_dof": int(m.nv), "n_muscles": model.nu,
        "dependent_joints": list(model.dependent), "uncontrolled_joints": drift,
        "dt": b.loop.dt, "n_sub": b.loop.n_sub, "omega_n": cfg.omega_n, "weights": cfg.weights.value,
        "rms_error_deg": dict(zip(names, np.sqrt(np.mean(err**2, axis=0)).round(6).tolist())),
        "max_error_deg": dict(zip(names, np.abs(err).max(axis=0).round(6).tolist())),
        "final_error_deg": dict(zip(names, final_err.round(6).tolist())),
        "saturated_fraction": float(np.mean(np.any(at_hi, axis=1))),
        "saturated_fraction_per_muscle": {n: float(f) for n, f in zip(res.muscle_names, at_hi.mean(axis=0)) if f > 0},
        "at_lower_bound_fraction": float(np.mean(at_lo)),
        "infeasible_fraction": infeasible,
        "max_residual_Nm": dict(zip(names, np.abs(res.residual).max(axis=0).tolist())),
        "finite": bool(np.all(np.isfinite(res.q)) and np.all(np.isfinite(res.excitation))),
        "simulated_s": sim, "wall_s": res.wall, "real_time_factor": sim / res.wall if res.wall > 0 else None,
        "load_s": b.load_s, "compile_load_s": mr.compile_s, "warnings": warnings,
    }


def muscles_figure(result: LoopResult):
    """Activation (solid) and excitation (dotted) of each muscle over time; a heat map beyond 12 muscles."""
    import matplotlib.pyplot as plt

    if len(result.muscle_names) > 12:
        from limbctl.plotting import excitation_heatmap

        return excitation_heatmap(result)
    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, height_ratios=(1, 1.4))
    for i, name in enumerate(result.joint_names):
        ax0.plot(result.t, np.degrees(result.q_ref[:, i]), color=f"C{i}", ls="--", lw=1)
        ax0.plot(result.t, np.degrees(result.q[:, i]), color=f"C{i}", lw=1.6, label=name)
    ax0.set_ylabel("angle [deg] (dashed: reference)")
    ax0.legend(loc="best", frameon=False, fontsize=8)
    for j, name in enumerate(result.muscle_names):
        ax1.plot(result.t, result.activation[:, j], color=f"C{j}", lw=1.6, label=name)
        ax1.plot(result.t, result.excitation[:, j], color=f"C{j}", lw=0.7, ls=":")
    ax1.set_ylabel("activation (solid), excitation (dotted)")
    ax1.set_xlabel("time [s]")
    ax1.legend(ncol=3, loc="upper right", frameon=False, fontsize=8)
    fig.suptitle(f"Muscles: {result.meta.get('motion', '')}")
    fig.tight_layout()
    return fig


def plot(mr: ModelRun, out: OutputSet) -> None:
    """``tracking.png`` and ``muscles.png``."""
    from limbctl import plotting

    plotting.save_figure(plotting.tracking_figure(mr.result), out, "tracking.png")
    plotting.save_figure(muscles_figure(mr.result), out, "muscles.png")


def frames(mr: ModelRun, fps: int) -> np.ndarray:
    """``qpos`` ``(F, nq)`` sampled at ``fps`` from the replay."""
    t = mr.result.t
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
    arrays["qpos_names"] = np.array([m.joint(int(j)).name for j in range(m.njnt)])
    arrays["qpos_adr"] = np.asarray(m.jnt_qposadr)
    with open(out.path("joints.npz"), "wb") as fh:
        np.savez_compressed(fh, **arrays)
    plot(mr, out)
    summary["video"] = None
    if video:
        from limbctl.io import video as vid

        ok, why = vid.offscreen_gl_available()
        if ok:
            summary["video"] = vid.write_video(out, "motion", m, frames(mr, cfg.fps), cfg.fps, progress=progress)
        else:
            log(f"no offscreen OpenGL ({why}); skipping the video, writing everything else")
    out.write_text("summary.json", json_text(summary))


def summary_table(summary: dict) -> str:
    """A short human-readable table of a run."""
    rms, mx = summary["rms_error_deg"], summary["max_error_deg"]
    worst = max(mx, key=mx.get)
    res = summary["max_residual_Nm"]
    rows = [
        ("model / motion", f"{summary['model']} / {summary['motion']}"),
        ("controlled / DOFs / muscles", f"{summary['n_controlled']} / {summary['n_dof']} / {summary['n_muscles']}"),
        ("worst RMS tracking error", f"{max(rms.values()):.3f} deg ({max(rms, key=rms.get)})"),
        ("worst max tracking error", f"{mx[worst]:.3f} deg ({worst})"),
        ("saturated fraction", f"{summary['saturated_fraction']:.3f}"),
        ("infeasible-torque fraction", f"{summary['infeasible_fraction']:.3f} (max residual "
                                       f"{max(res.values()):.3g} N m)"),
        ("uncontrolled joints", f"{len(summary['uncontrolled_joints'])}" + (
            f" (largest drift {max(v['max_drift'] for v in summary['uncontrolled_joints'].values()):.3g})"
            if summary["uncontrolled_joints"] else "")),
        ("simulated / wall", f"{summary['simulated_s']:.2f} s / {summary['wall_s']:.3f} s"),
        ("real-time factor", f"{summary['real_time_factor']:.0f}x (the simulation alone)"),
        ("model load / Numba compile", f"{summary['load_s']:.2f} s / {summary['compile_load_s']:.2f} s, not in "
                                       "the wall time"),
        ("video", str(summary.get("video"))),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
