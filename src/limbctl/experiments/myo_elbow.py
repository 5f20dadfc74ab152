"""MyoSuite's elbow (1 DOF, 6 muscles) driven by limbctl's law: the paper's 97 -> 41 deg move.

``config()`` gives the task, ``run(cfg)`` simulates it with the compiled loop
(:class:`limbctl.loop.muscle_loop.MuscleLoop` on :class:`limbctl.plants.mujoco_model.MuJoCoModel`),
``summarize`` gives the step metrics, ``measure_overhead`` times the loop against MuJoCo's bare
``mj_step`` of the same model with the run's excitations replayed, and ``plot`` writes the six
muscles' activations (``myo_elbow.png``), ``summary.json`` and ``joints.npz`` as one output set.

In the model's own convention ``r_elbow_flex`` is flexion, 0..130 deg (0 = straight arm), so
97 -> 41 deg is an extension, as in the paper; the triceps (TRIlong, TRIlat, TRImed) extend,
BIClong, BICshort and BRA flex. The forearm hangs under gravity (``-z``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from limbctl.control.law import ST_EXACT
from limbctl.loop.muscle_loop import LawParams, MuscleLoop, Weights
from limbctl.loop.record import LoopResult
from limbctl.loop.muscle_loop import measure_overhead as law_overhead
from limbctl.errors import LimbctlError, check_enum, check_positive
from limbctl.io import OutputSet, json_text
from limbctl.plants.mujoco_model import MuJoCoModel, check_in_range, load_mjmodel
from limbctl.reference.targets import ReferenceMode, make_reference


@dataclass(frozen=True)
class MyoElbowConfig:
    """A point-to-point move of one controlled joint of a MuJoCo muscle model.

    Attributes
    ----------
    model : str
        ``myo:NAME`` or an MJCF path (:func:`limbctl.plants.mujoco_model.load_mjmodel`).
    start_deg, target_deg : float
        Joint angles [deg] in the model's own convention (``r_elbow_flex``: flexion +, 0..130).
    duration : float
        Simulated time [s].
    omega_n : float
        Closed-loop poles [rad/s] (all at ``-omega_n``).
    dt : float
        Control period [s], a multiple of the model's timestep (0.002 s for MyoSuite).
    reference : ReferenceMode
        ``SMOOTH``: the step shaped by ``omega_n^3/(s + omega_n)^3`` (limbctl's reproduction);
        ``MINJERK``: minimum jerk over ``move_duration``.
    move_duration : float
        Duration of a minimum-jerk move [s].
    weights : Weights
        Static-optimization weights.
    actearly : bool | None
        ``None``: the model's own muscles' flag (MyoSuite: off); see :class:`MuJoCoModel`.
    """

    model: str = "myo:elbow_1dof6muscles"
    start_deg: float = 97.0
    target_deg: float = 41.0
    duration: float = 1.0
    omega_n: float = 20.0
    dt: float = 0.002
    reference: ReferenceMode = ReferenceMode.SMOOTH
    move_duration: float = 0.5
    weights: Weights = Weights.UNIFORM
    actearly: bool | None = None

    def __post_init__(self) -> None:
        check_positive("duration", self.duration, "s")
        check_positive("move_duration", self.move_duration, "s")
        check_enum("reference", self.reference, ReferenceMode)


def config(**overrides) -> MyoElbowConfig:
    """Issue 11's task: MyoSuite's elbow, 97 -> 41 deg, omega_n = 20 rad/s."""
    return replace(MyoElbowConfig(), **overrides)


def build(cfg: MyoElbowConfig) -> tuple[MuJoCoModel, MuscleLoop, object]:
    """Model, loop and reference of ``cfg`` (nothing simulated); bad input raises :class:`LimbctlError`."""
    model = MuJoCoModel.from_mjmodel(load_mjmodel(cfg.model), actearly=cfg.actearly)
    if model.n_c != 1:
        raise LimbctlError(f"model must have one controlled DOF for this task, {cfg.model!r} has {model.n_c} "
                           f"({', '.join(model.controlled_names)})")
    start, target = math.radians(cfg.start_deg), math.radians(cfg.target_deg)
    check_in_range(model, "start_deg", [start])
    check_in_range(model, "target_deg", [target])
    loop = MuscleLoop(model, LawParams(omega_n=cfg.omega_n, dt=cfg.dt, weights=cfg.weights))
    ref = make_reference(cfg.reference, [start], [target], cfg.omega_n, cfg.move_duration)
    return model, loop, ref


def run(cfg: MyoElbowConfig) -> LoopResult:
    """Simulate ``cfg`` with the compiled loop."""
    _, loop, ref = build(cfg)
    return loop.run(ref, cfg.duration)


def summarize(result: LoopResult, cfg: MyoElbowConfig) -> dict:
    """Final error, overshoot beyond the target, tracking error, allocation status and muscle peaks."""
    q = np.degrees(result.position[:, 0])
    err = np.degrees(result.position[:, 0] - result.q_ref[:, 0])
    sign = np.sign(cfg.target_deg - cfg.start_deg) or 1.0
    beyond = sign * (q - cfg.target_deg)
    sim = float(result.time[-1])
    return {
        "model": cfg.model, "joint": result.joint_names[0], "muscles": list(result.muscle_names),
        "start_deg": cfg.start_deg, "target_deg": cfg.target_deg, "omega_n": cfg.omega_n, "dt": cfg.dt,
        "final_deg": float(q[-1]), "final_error_deg": float(q[-1] - cfg.target_deg),
        "overshoot_deg": float(max(0.0, beyond.max())), "rms_tracking_error_deg": float(np.sqrt(np.mean(err**2))),
        "max_tracking_error_deg": float(np.abs(err).max()),
        "infeasible_fraction": float(np.mean(result.status != ST_EXACT)),
        "max_residual_Nm": float(np.abs(result.residual).max()),
        "finite": bool(np.all(np.isfinite(result.position)) and np.all(np.isfinite(result.excitation))),
        "peak_excitation": dict(zip(result.muscle_names, result.excitation.max(axis=0).round(6).tolist())),
        "final_activation": dict(zip(result.muscle_names, result.activation[-1].round(6).tolist())),
        "simulated_s": sim, "wall_s": result.wall, "real_time_factor": sim / result.wall if result.wall > 0 else None,
    }


def measure_overhead(cfg: MyoElbowConfig, repeats: int = 15) -> dict:
    """:func:`limbctl.loop.muscle_loop.measure_overhead` of ``cfg``'s run (us per simulated second, law vs bare)."""
    _, loop, ref = build(cfg)
    return law_overhead(loop, ref, cfg.duration, repeats=repeats)


def plot(result: LoopResult, out_dir, summary: dict | None = None) -> None:
    """Write ``myo_elbow.png`` (angle and reference; the six activations and excitations),
    ``summary.json`` and ``joints.npz`` into ``out_dir``, all or nothing."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True, height_ratios=(1, 1.4))
    ax0.plot(result.time, np.degrees(result.q_ref[:, 0]), "k--", lw=1, label="reference")
    ax0.plot(result.time, np.degrees(result.position[:, 0]), "C0", lw=1.6, label=result.joint_names[0])
    ax0.set_ylabel("angle [deg]")
    ax0.legend(loc="upper right", frameon=False)
    for j, name in enumerate(result.muscle_names):
        ax1.plot(result.time, result.activation[:, j], color=f"C{j}", lw=1.6, label=name)
        ax1.plot(result.time, result.excitation[:, j], color=f"C{j}", lw=0.7, ls=":")
    ax1.set_ylabel("activation (solid), excitation (dotted)")
    ax1.set_xlabel("time [s]")
    ax1.legend(ncol=3, loc="upper right", frameon=False, fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130)
    plt.close(fig)
    with OutputSet(out_dir) as out:
        out.write_bytes("myo_elbow.png", buf.getvalue())
        if summary is not None:
            out.write_text("summary.json", json_text(summary))
        np.savez(out.path("joints.npz"), **result.arrays())
