"""The paper's Section 3: elbow extension from 97 to 41 deg (Figs. 1 and 2).

``config()`` gives the reproduction's settings, ``run(cfg)`` simulates,
``summarize`` computes the step metrics, ``plot`` redraws Figs. 1-2 and
``write_outputs`` writes the whole output set atomically. The same functions
serve ``limbctl simulate`` for any single-joint task.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from limbctl import interrupts
from limbctl.control.controller import Allocation, FeedbackLinearizingController, Linearization, PIDGains, holding_activation
from limbctl.errors import LimbctlError, check_positive, check_range
from limbctl.io import OutputSet, factor_text, json_text
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane, InertiaModel
from limbctl.metrics import (
    RANGE_TOLERANCE_DEG,
    REACH_TOLERANCE_DEG,
    bursts,
    is_triphasic,
    left_range,
    overshoot,
    recovery_time,
    rise_time,
    settling_time,
)
from limbctl.perturbations import joint_torque_fn, onset
from limbctl.plants.muscle import CurveSet, MuscleParams, anchors_at, pair_stiffness_batch
from limbctl.simulation import SimResult, simulate
from limbctl.stability import check_control_period
from limbctl.reference.targets import CsvReference, ReferenceMode, make_reference

DEFAULT_WN = 20.0
"""Closed-loop natural frequency of the reproduction [rad/s]: all three PID poles
at -20 rad/s settle the 56 deg move in about 0.4 s (2 % band), a fast extension
as in the paper, and keep every excitation below saturation."""

MUSCLES = ("flexor", "extensor")


@dataclass(frozen=True)
class ElbowTaskConfig:
    """A single-joint point-to-point task on the Table 1 elbow.

    Attributes
    ----------
    start_deg, target_deg : float
        Initial and final elbow flexion [deg] (paper: 97 and 41).
    duration : float
        Simulated time [s].
    dt : float
        Control period [s] (default 1 ms).
    wn : float
        Natural frequency of the designed error dynamics [rad/s]; gains are
        ``PIDGains.critically_damped(wn)`` unless ``gains`` is given. Also the
        bandwidth of the smoothed step reference.
    gains : PIDGains or None
        Explicit gains [1/s^2, 1/s, 1/s^3].
    plane : GravityPlane
    allocation : Allocation
    linearization : Linearization
        Where the muscles are inverted: the measured state (the paper) or the reference.
    curves : CurveSet
    inertia : InertiaModel
    reference : ReferenceMode
    move_duration : float or None
        Movement duration for a minimum-jerk reference [s].
    substeps : int
        RK4 substeps per control period.
    hold_start : bool
        Start with the activations that hold the start pose (rest), rather than zero.
    cocontraction : float
        Co-contraction level [-] in [0, 1]: the activation of the less active muscle.
    stiffness : float
        Target joint stiffness [N m/rad]; 0 = off (overrides ``cocontraction``).
    perturbations : tuple of limbctl.perturbations.Perturbation
        External torque pulses and steps on the elbow.
    reference_csv : str or None
        A user's reference trajectory (:class:`limbctl.reference.targets.CsvReference`).
    short_range_stiffness : float
        ``gamma`` of both muscles [-] (:class:`limbctl.plants.muscle.MuscleParams`); 0 is the paper's eq. 1.
    """

    start_deg: float = 97.0
    target_deg: float = 41.0
    duration: float = 1.0
    dt: float = 1e-3
    wn: float = DEFAULT_WN
    gains: PIDGains | None = None
    plane: GravityPlane = GravityPlane.HORIZONTAL
    allocation: Allocation = Allocation.SELECT
    linearization: Linearization = Linearization.MEASURED
    curves: CurveSet = CurveSet.THELEN
    inertia: InertiaModel = InertiaModel.TABLE
    reference: ReferenceMode = ReferenceMode.SMOOTH
    move_duration: float | None = None
    substeps: int = 2
    hold_start: bool = True
    cocontraction: float = 0.0
    stiffness: float = 0.0
    perturbations: tuple = ()
    reference_csv: str | None = None
    short_range_stiffness: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = (math.degrees(x) for x in self.limb().joint_range)
        check_range("start_deg", self.start_deg, lo, hi, "deg")
        check_range("target_deg", self.target_deg, lo, hi, "deg")
        check_positive("duration", self.duration, "s")
        check_positive("dt", self.dt, "s")
        check_positive("wn", self.wn, "rad/s")
        if self.dt > self.duration:
            raise LimbctlError(f"dt must be <= duration ({self.duration:g} s), got {self.dt:g}")
        if self.duration / self.dt > 2e7:
            raise LimbctlError(f"duration/dt must be <= 2e7 control steps, got {self.duration / self.dt:.3g}")
        check_range("cocontraction", self.cocontraction, 0.0, 1.0, "")
        if not (np.isfinite(self.stiffness) and self.stiffness >= 0):
            raise LimbctlError(f"stiffness must be a finite number >= 0 N m/rad, got {self.stiffness!r}")
        if self.stiffness > 0 and self.cocontraction > 0:
            raise LimbctlError("give either stiffness or cocontraction, not both")
        if self.reference is ReferenceMode.MINJERK:
            if self.move_duration is None:
                raise LimbctlError("move_duration must be given (> 0 s) for a minimum-jerk reference")
            check_positive("move_duration", self.move_duration, "s")
        # a period the discrete loop cannot be stable at (limbctl.stability) is refused
        g, act = self.pid(), self.limb().activation
        check_control_period(g.kp, g.kd, g.ki, self.dt, {act.tau_act, act.tau_deact},
                             wn=self.wn if self.gains is None else None)

    def limb(self) -> ElbowParams:
        if self.short_range_stiffness:
            m = MuscleParams(short_range_stiffness=self.short_range_stiffness)
            return ElbowParams.table1(self.plane, self.inertia, self.curves, flexor=m, extensor=m)
        return ElbowParams.table1(self.plane, self.inertia, self.curves)

    def pid(self) -> PIDGains:
        return self.gains if self.gains is not None else PIDGains.critically_damped(self.wn)


def config(**overrides) -> ElbowTaskConfig:
    """The paper's task: 97 -> 41 deg, Table 1, horizontal plane, pulling-muscle selection."""
    return replace(ElbowTaskConfig(), **overrides)


def build(cfg: ElbowTaskConfig):
    """Plant, controller and reference for ``cfg`` (nothing simulated yet).

    With ``reference_csv`` the limb starts at the CSV's first angle (``start_deg`` is not used).
    """
    csv_ref = CsvReference(cfg.reference_csv, cfg.limb().joint_range) if cfg.reference_csv else None
    q_start = float(csv_ref.start[0]) if csv_ref is not None else math.radians(cfg.start_deg)
    plant = ElbowPlant(cfg.limb(), q_start, substeps=cfg.substeps)
    if cfg.hold_start:
        plant.set_activation(holding_activation(plant, cfg.cocontraction))
    controller = FeedbackLinearizingController(plant, cfg.pid(), cfg.dt, cfg.allocation, cfg.linearization)
    controller.cocontraction[:] = cfg.cocontraction
    controller.stiffness[:] = cfg.stiffness
    if csv_ref is not None:
        reference = csv_ref
    else:
        reference = make_reference(
            cfg.reference, math.radians(cfg.start_deg), math.radians(cfg.target_deg), cfg.wn, cfg.move_duration
        )
    return plant, controller, reference


def run(cfg: ElbowTaskConfig, progress: bool = False, warm_up: bool = True) -> SimResult:
    """Simulate the task of ``cfg``; ``meta`` holds the simulation's wall time ``wall_s`` [s].

    ``warm_up``: first run the same task for two control periods, which compiles every
    Numba kernel it uses (or loads them from the cache), and record that time as
    ``meta["compile_load_s"]`` [s]; the timed run then measures the simulation alone.
    """
    compile_load = None
    if warm_up:
        t0 = time.perf_counter()
        run(replace(cfg, duration=2 * cfg.dt), warm_up=False)
        compile_load = time.perf_counter() - t0
        interrupts.check()  # a safe point: a Ctrl-C swallowed in the cache load stops the run here
    plant, controller, reference = build(cfg)
    g = cfg.pid()
    csv = cfg.reference_csv is not None
    start_deg = math.degrees(reference.start[0]) if csv else cfg.start_deg
    target_deg = math.degrees(reference.target[0]) if csv else cfg.target_deg
    meta = {
        "task": "elbow point-to-point",
        "plane": cfg.plane.value,
        "allocation": cfg.allocation.name.lower(),
        "linearization": cfg.linearization.value,
        "curves": cfg.curves.name.lower(),
        "inertia_model": cfg.inertia.value,
        "inertia_kg_m2": cfg.limb().inertia,
        "reference": "csv" if csv else cfg.reference.value,
        "reference_wn_rad_s": cfg.wn if cfg.reference is ReferenceMode.SMOOTH and not csv else None,
        "gains": {"kp": g.kp, "kd": g.kd, "ki": g.ki, "wn": cfg.wn if cfg.gains is None else None},
        "dt_s": cfg.dt,
        "duration_s": cfg.duration,
        "start_deg": start_deg,
        "target_deg": target_deg,
        "move_duration_s": cfg.move_duration if cfg.reference is ReferenceMode.MINJERK else None,
        "joint_range_deg": [math.degrees(x) for x in cfg.limb().joint_range],
    }
    meta["cocontraction"] = cfg.cocontraction
    meta["stiffness_target_N_m_rad"] = cfg.stiffness
    t0 = time.perf_counter()
    res = simulate(
        plant, controller, reference, cfg.duration, cfg.dt,
        target=math.radians(target_deg), joint_names=("elbow",), muscle_names=MUSCLES,
        external_torque=joint_torque_fn(cfg.perturbations, ("elbow",), cfg.dt) if cfg.perturbations else None,
        progress=progress, meta=meta,
    )
    res.meta.update(wall_s=time.perf_counter() - t0, compile_load_s=compile_load)
    # joint stiffness along the run, from the muscles (limbctl.plants.muscle.pair_stiffness_terms)
    n = res.time.size
    dk, k0 = np.empty((n, 2)), np.empty(n)
    # (with the short-range reference lengths where the fibers are: the slow, static stiffness)
    P = np.repeat(plant.pair_rows, n, axis=0)
    LA = np.empty((n, 2))
    anchors_at(res.position[:, 0].copy(), P, LA)
    pair_stiffness_batch(res.position[:, 0].copy(), res.qd[:, 0].copy(), P, LA, dk, k0)
    res.meta["stiffness_N_m_rad"] = (dk * res.activation).sum(axis=1) + k0
    if cfg.perturbations:
        res.meta["perturbation_onset_s"] = onset(cfg.perturbations)
    return res


def summarize(result: SimResult, hold_window: float = 0.1) -> dict:
    """Step metrics of a single-joint run (degrees, seconds) and the settings used.

    ``steady_excitation_*`` is the mean over the last ``hold_window`` [s].
    """
    t = result.time
    q = np.degrees(result.position[:, 0])
    q0, q1 = float(q[0]), float(np.degrees(result.target[-1, 0]))
    tail = t >= t[-1] - hold_window
    # the step's metrics end where a perturbation begins (its own metrics are in "perturbation")
    t_p = result.meta.get("perturbation_onset_s")
    windowed = t_p is not None and np.count_nonzero(t < t_p) >= 2
    w = t < t_p if windowed else np.ones(t.size, bool)
    s = {
        "final_deg": float(q[-1]),
        "rise_time_s": rise_time(t[w], q[w], q0, q1),
        "settling_time_s": settling_time(t[w], q[w], q0, q1),
        "overshoot_deg": overshoot(q[w], q0, q1),
        "step_metrics_until_s": float(t_p) if windowed else float(t[-1]),
    }
    for j, m in enumerate(MUSCLES):
        s[f"peak_excitation_{m}"] = float(result.excitation[:-1, j][w[:-1]].max())
    for j, m in enumerate(MUSCLES):
        s[f"steady_excitation_{m}"] = float(result.excitation[tail, j].mean())
    s["saturated_fraction"] = float(np.any(result.saturated[:-1], axis=1).mean())
    move = result.meta.get("move_duration_s")
    if move:
        # the triphasic pattern of fast single-joint moves: agonist, antagonist, agonist again
        ago = 1 if q1 < q0 else 0  # an extension is driven by the extensor
        t_end = min(float(t[-1]), move + 0.1)
        b_ag = bursts(t[:-1], result.excitation[:-1, ago], t_end)
        b_an = bursts(t[:-1], result.excitation[:-1, 1 - ago], t_end)
        s["bursts"] = {"agonist": MUSCLES[ago], "agonist_bursts": b_ag, "antagonist_bursts": b_an,
                       "triphasic": is_triphasic(b_ag, b_an)}
        err = np.degrees(result.position[:, 0] - result.q_ref[:, 0])
        s["rms_tracking_error_deg"] = float(np.sqrt(np.mean(err**2)))
    K = result.meta.get("stiffness_N_m_rad")
    if K is not None:
        s["stiffness_at_hold_N_m_rad"] = float(np.mean(K[tail]))
    if result.stiffness_unreachable is not None:
        s["stiffness_unreachable_fraction"] = float(np.any(result.stiffness_unreachable[:-1], axis=1).mean())
    if "perturbation_onset_s" in result.meta:
        t0 = result.meta["perturbation_onset_s"]
        after = t >= t0
        dev = np.degrees(np.abs(result.position[:, 0] - result.q_ref[:, 0]))
        s["perturbation"] = {"onset_s": t0, "max_deviation_deg": float(dev[after].max()),
                             "recovery_time_s": recovery_time(t, np.degrees(result.position[:, 0]),
                                                              np.degrees(result.q_ref[:, 0]), t0, 0.1),
                             "recovery_tolerance_deg": 0.1}
    s.update(outcome(result))
    s.update(timing(result))
    s.update({k: result.meta[k] for k in ("gains", "plane", "allocation", "linearization", "curves",
                                           "inertia_kg_m2", "reference", "dt_s", "duration_s", "cocontraction",
                                           "stiffness_target_N_m_rad") if k in result.meta})
    return s


def timing(result: SimResult) -> dict:
    """Simulated and wall seconds of the simulation alone, its real-time factor, and apart from
    it the time Numba took to compile or load the kernels (``compile_load_s``; ``None`` if
    the run was not warmed up, and then the wall time includes it)."""
    sim = float(result.time[-1] - result.time[0])
    wall = result.meta.get("wall_s")
    return {"simulated_s": sim, "wall_s": wall, "real_time_factor": sim / wall if wall else None,
            "compile_load_s": result.meta.get("compile_load_s")}


def outcome(result: SimResult) -> dict:
    """Whether the run means what it seems to: did it reach its target, did the joint stay in range.

    ``final_error_deg`` [deg] against ``reach_tolerance_deg``
    (:data:`limbctl.metrics.REACH_TOLERANCE_DEG`) gives ``reached_target``; ``left_range``
    is ``None`` or when the elbow first went more than
    :data:`~limbctl.metrics.RANGE_TOLERANCE_DEG` past its range and how far it went.
    ``warnings``: one line for each, for the command line to print.
    """
    t = result.time
    q = np.degrees(result.position[:, 0])
    q1 = float(np.degrees(result.target[-1, 0]))
    err = abs(float(q[-1]) - q1)
    o = {"final_error_deg": err, "reached_target": bool(err <= REACH_TOLERANCE_DEG),
         "reach_tolerance_deg": REACH_TOLERANCE_DEG, "left_range": None, "warnings": []}
    if not o["reached_target"]:
        o["warnings"].append(f"the run ends at {q[-1]:.3f} deg, {err:.3g} deg from its target {q1:g} deg (tolerance "
                             f"{REACH_TOLERANCE_DEG:g} deg): it did not reach the target")
    rng = result.meta.get("joint_range_deg")
    lr = left_range(t, q, rng[0], rng[1], RANGE_TOLERANCE_DEG) if rng else None
    if lr is not None:
        o["left_range"] = {"t_s": lr["t_s"], "angle_deg": lr["extreme"], "angle_t_s": lr["extreme_t_s"],
                           "range_deg": list(rng), "tolerance_deg": RANGE_TOLERANCE_DEG}
        o["warnings"].append(f"the elbow left its range [{rng[0]:g}, {rng[1]:g}] deg at t={lr['t_s']:.4g} s and "
                             f"reached {lr['extreme']:.1f} deg at t={lr['extreme_t_s']:.4g} s")
    return o


def plot(result: SimResult, out: OutputSet, summary: dict | None = None) -> None:
    """Write ``fig1_position.png`` and ``fig2_excitations.png`` into ``out`` (bursts marked if summarized)."""
    from limbctl import plotting

    plotting.save_figure(plotting.position_figure(result), out, "fig1_position.png")
    plotting.save_figure(plotting.excitation_figure(result, bursts=(summary or {}).get("bursts")), out,
                         "fig2_excitations.png")


def write_outputs(result: SimResult, summary: dict, out: OutputSet, stem: str = "elbow_extension") -> None:
    """The whole output set: CSV, NPZ, both figures and ``summary.json``."""
    result.write_to(out, f"{stem}.csv")
    result.write_to(out, f"{stem}.npz")
    plot(result, out, summary)
    out.write_text("summary.json", json_text(summary))


def summary_table(summary: dict) -> str:
    """A short human-readable table of the step metrics."""
    rows = [
        ("final angle", f"{summary['final_deg']:.3f} deg"),
        ("rise time 10-90 %", f"{summary['rise_time_s']:.3f} s"),
        ("settling time 2 %", f"{summary['settling_time_s']:.3f} s"),
        ("overshoot", f"{summary['overshoot_deg']:.3f} deg"),
        ("peak excitation flexor / extensor",
         f"{summary['peak_excitation_flexor']:.3f} / {summary['peak_excitation_extensor']:.3f}"),
        ("holding excitation flexor / extensor",
         f"{summary['steady_excitation_flexor']:.3f} / {summary['steady_excitation_extensor']:.3f}"),
        ("saturated fraction", f"{summary['saturated_fraction']:.3f}"),
        ("plane / allocation / curves", f"{summary['plane']} / {summary['allocation']} / {summary['curves']}"),
    ]
    if summary.get("wall_s"):
        rows.append(("simulated / wall", f"{summary['simulated_s']:.3g} s / {summary['wall_s']:.3g} s "
                                         f"(real-time factor {factor_text(summary['real_time_factor'])})"))
    if summary.get("compile_load_s") is not None:
        rows.append(("Numba compile / cache load", f"{summary['compile_load_s']:.2f} s, before the simulation "
                                                   "and not in its wall time"))
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


__all__ = ["ElbowTaskConfig", "config", "build", "run", "summarize", "plot", "write_outputs", "summary_table"]
