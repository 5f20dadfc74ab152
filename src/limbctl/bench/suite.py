"""``limbctl bench``: speed against the peers a user would otherwise pick, in one process.

Every elbow case is the paper's task -- 97 -> 41 deg, 1 s simulated, 1 kHz
control, Table 1 with the parallel-axis inertia (0.054 kg m^2, the inertia
MuJoCo and OpenSim bodies have), horizontal plane, the same
feedback-linearizing PID (all poles at -20 rad/s) and pulling-muscle
allocation -- and must end within 1 deg of 41 deg, or the bench refuses to
report (:class:`PeerDoesNotTrack`). Timings are the median of repeated runs
of the stepped loop only (model building excluded).

Each engine has the rows its user could write (:class:`PeerKind`): a lean
Python loop over the engine's API, for MuJoCo the same law compiled calling
MuJoCo's C functions by symbol, and the engine's floor -- the engine replaying
the controls of the lean run, with no controller at all (it retraces the run).
The rows of limbctl's own Python controller over each engine's muscles are kept,
labelled as such. :func:`peer_summary` gives limbctl's ratio to the strongest
row of each engine: the fastest controller, and apart from it the floor.
"""

from __future__ import annotations

import enum
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import metadata

import numpy as np
from numba import njit

from limbctl.control.controller import Allocation, FeedbackLinearizingController, PIDGains, holding_activation
from limbctl.errors import LimbctlError
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane, InertiaModel, Integrator, pack
from limbctl.mjlib import mj_step1, mj_step2
from limbctl.simulation import simulate
from limbctl.reference.targets import REF_SMOOTH, SmoothStep

Q0, Q1, WN, DT, DURATION = math.radians(97.0), math.radians(41.0), 20.0, 1e-3, 1.0
N_STEPS = int(round(DURATION / DT))


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of a bench run.

    Attributes
    ----------
    repeats : int
        Timed repetitions of each fast case (the median is reported).
    batch : int
        Limbs in the batch case.
    batch_sizes : tuple of int
        Batch sizes of the scaling table.
    dof_counts : tuple of int
        Chain lengths of the DOF scaling table.
    peers : bool
        Run the MuJoCo and OpenSim peers.
    opensim_repeats : int
        Timed rounds of the OpenSim lean loop and floor (~0.3 s and ~0.1 s each).
    """

    repeats: int = 20
    batch: int = 10_000
    batch_sizes: tuple[int, ...] = (1, 10, 100, 1_000, 10_000, 100_000)
    dof_counts: tuple[int, ...] = (5, 10, 25, 50)
    peers: bool = True
    opensim_repeats: int = 3
    myo: bool = True
    """Run the MyoSuite rows (:func:`case_myo_elbow`, :func:`case_myo_arm`; need ``myo-sim``)."""
    fullbody: bool = False
    """Also run the myo:fullbody standing rows (:func:`case_myo_fullbody_standing`, with 1 N m reserves on
    every joint: without them every period's allocation is infeasible; off by default: ~1 ms a period, the
    row takes about a minute; README, *Speed*)."""
    ground_only: bool = False
    """Run only the rows of issue 19's speed targets (``limbctl bench --ground``): the law with contacts on
    myo:legs standing (and myo:fullbody with :attr:`fullbody`) against bare ``mj_step``, the two ``track --mot``
    rows on OpenSim's walk, and CMC with :attr:`cmc`; no elbow, batch, avatar, scaling or start-up rows."""
    myo_repeats: int = 15
    """Timed runs of limbctl's law and of the bare replay on MyoSuite's models (best of, interleaved)."""
    tutorial_repeats: int = 3
    """Timed runs of each MyoSuite tutorial loop (median; ~1 s each)."""
    tutorial_as_written: bool = True
    """Also time the tutorials with their ``copy.deepcopy(data)`` per step (~20 s a run: the copy dominates)."""
    track_clip_s: float = 300.0
    """Length of the synthetic 30 fps clip ``limbctl track`` follows in the mocap row [s]
    (:func:`limbctl.experiments.mocap_track.measure`)."""
    serve_s: float = 5.0
    """Seconds the live page is watched in headless Chromium (:func:`limbctl.serve.measure.measure`);
    0 skips it."""

    control_rounds: int = 200_000
    """Rounds of the ``loop.control`` row (:func:`limbctl.bench.control_api.control_overhead`) [-]."""

    cmc: str | None = None
    """Folder of OpenSim's Gait2392 pipeline (opensim-models' ``Pipelines/Gait2392_Simbody``): run
    OpenSim's CMC on its walk (:func:`case_cmc`, minutes); None skips it."""

    @classmethod
    def quick(cls) -> "BenchConfig":
        return cls(repeats=3, batch=200, batch_sizes=(1, 10, 100, 1_000), dof_counts=(5, 25), peers=True,
                   opensim_repeats=1, myo_repeats=3, tutorial_repeats=1, tutorial_as_written=False,
                   track_clip_s=10.0, serve_s=0.0, control_rounds=20_000)


class PeerKind(enum.Enum):
    """What an elbow row of the bench is."""

    LIMBCTL = "limbctl"
    """limbctl's compiled loop (its own Hill muscles and rigid body)."""
    LEAN_PYTHON = "lean Python loop"
    """The law written directly against the engine's Python API, as its user would."""
    COMPILED = "compiled controller on the engine"
    """The same law in Numba calling the engine's C functions by symbol."""
    FLOOR = "engine floor"
    """The engine alone replaying the lean run's controls: no controller, not a controller row."""
    LIMBCTL_CONTROLLER = "limbctl's Python controller over the engine"
    """limbctl's ``FeedbackLinearizingController`` stepping the engine's muscles through a Plant."""


class PeerDoesNotTrack(LimbctlError):
    """An elbow row did not end within :data:`TRACK_TOL_DEG` of the target: it is no comparison."""


TRACK_TOL_DEG = 1.0
"""A row does the task if it ends within this of 41 deg [deg]."""

HYFYDY_ANCHOR = {
    "case": "Hyfydy (SCONE's engine): reflex-controlled gait model, one core of an Intel i7",
    "real_time_factor": 150.0,
    "measured_here": False,
    "source": "https://hyfydy.com/features/ (\"reflex-based gait simulations in 150x real-time (Intel i7 CPU, "
              "single-core)\")",
}
"""A published figure for context (published, not measured here: other model, task and machine)."""


def _params() -> ElbowParams:
    return ElbowParams.table1(GravityPlane.HORIZONTAL, InertiaModel.PARALLEL_AXIS)


def _gains() -> np.ndarray:
    g = PIDGains.critically_damped(WN)
    return np.array([g.kp, g.kd, g.ki])


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def _hold(params: ElbowParams) -> np.ndarray:
    plant = ElbowPlant(params, Q0)
    return holding_activation(plant)


# --- the cases ---------------------------------------------------------------------------

def case_single(cfg: BenchConfig, integrator: Integrator) -> dict:
    """limbctl's compiled loop, one limb."""
    from limbctl.loop import elbow as elbow_loop

    p = pack(_params())
    a0 = _hold(_params())
    q, qd, e, a = np.empty(N_STEPS + 1), np.empty(N_STEPS + 1), np.empty((N_STEPS + 1, 2)), np.empty((N_STEPS + 1, 2))
    s = np.empty(N_STEPS + 1, dtype=np.bool_)

    def run():
        elbow_loop.run_single(p, Q0, a0, REF_SMOOTH, Q0, Q1, WN, _gains(), DT, N_STEPS, 2, int(Allocation.SELECT),
                           int(integrator), q, qd, e, a, s)

    run()
    wall = _median_time(run, max(cfg.repeats, 5))
    return _row(f"limbctl single limb ({integrator.name.lower()})", "limbctl", PeerKind.LIMBCTL, wall,
                math.degrees(q[-1]))


def batch_inputs(n: int, rng: np.random.Generator):
    """``n`` limbs with different targets, forearm masses and gains (all reachable, unsaturated)."""
    base = _params()
    masses = rng.uniform(1.4, 1.8, n)
    P = np.tile(pack(base), (n, 1))
    from limbctl.plants.limb import limb_view

    limb = limb_view(P)
    limb["mass"] = masses
    limb["inertia"] = 0.013 + masses * base.com_distance**2
    starts = np.full(n, Q0)
    targets = np.radians(rng.uniform(30.0, 60.0, n))
    wn = rng.uniform(15.0, 25.0, n)
    gains = np.column_stack([3 * wn**2, 3 * wn, wn**3])
    return P, starts, targets, gains


class BatchKernel(enum.Enum):
    """How the batch case advances its limbs (:mod:`limbctl.loop.elbow`)."""

    LANES = "SIMD lanes"
    """:func:`~limbctl.loop.elbow.run_batch`: Euler as lanes, the period vectorized across limbs (the batch's path)."""
    LIMBWISE = "limb by limb"
    """:func:`~limbctl.loop.elbow.run_batch_limbwise`: each limb on the scalar kernels of the single limb."""


def run_batch_case(n: int, rng: np.random.Generator, integrator: Integrator = Integrator.EULER,
                   kernels: tuple[BatchKernel, ...] = (BatchKernel.LANES,)):
    """``n`` limbs of :func:`batch_inputs` and, per kernel, a function that runs them through the task;
    returns ``(runs, q_final, targets)``: ``runs`` one per kernel, all on the same limbs, writing the
    final angles [rad] into ``q_final``."""
    from limbctl.loop import elbow as elbow_loop

    P, starts, targets, gains = batch_inputs(n, rng)
    a0 = np.tile(_hold(_params()), (n, 1))
    qo, qdo, ao, sc = np.empty(n), np.empty(n), np.empty((n, 2)), np.empty(n, dtype=np.int64)

    def runner(kernel):
        fn = elbow_loop.run_batch if kernel is BatchKernel.LANES else elbow_loop.run_batch_limbwise

        def run():
            fn(P, starts, a0, REF_SMOOTH, starts, targets, WN, gains, DT, N_STEPS, 2, int(Allocation.SELECT),
               int(integrator), qo, qdo, ao, sc)

        return run

    return [runner(k) for k in kernels], qo, targets


def case_batch(cfg: BenchConfig, rng: np.random.Generator) -> list[dict]:
    """limbctl's compiled batch loop, ``cfg.batch`` limbs on one core (one thread): the lanes, and the same
    limbs limb by limb (the loop before the lanes), timed in alternation. ``steps_per_s`` is limb-steps
    per second on that one core."""
    kernels = (BatchKernel.LANES, BatchKernel.LIMBWISE)
    runs, qo, targets = run_batch_case(cfg.batch, rng, kernels=kernels)
    walls: dict[BatchKernel, list[float]] = {k: [] for k in kernels}
    errs = {}
    for k, run in zip(kernels, runs):
        run()  # compile or load
        errs[k] = float(np.max(np.abs(np.degrees(qo - targets))))
    for _ in range(max(1, cfg.repeats // 5)):
        for k, run in zip(kernels, runs):
            walls[k].append(_median_time(run, 1))
    rows = []
    for k in kernels:
        wall = float(np.median(walls[k]))
        rows.append({"case": f"limbctl batch of {cfg.batch} limbs (euler, {k.value}), one core", "engine": "limbctl",
                     "kind": PeerKind.LIMBCTL.value, "wall_per_sim_s": wall, "steps_per_s": cfg.batch * N_STEPS / wall,
                     "real_time_factor": cfg.batch * DURATION / wall, "unit": "limb-steps",
                     "max_final_error_deg": errs[k], "limbs": cfg.batch, "cores": 1, "batch_kernel": k.name.lower()})
    return rows


def _row(case: str, engine: str, kind: PeerKind, wall: float, final_deg: float, **extra) -> dict:
    """One elbow row: ``wall`` [s] of the 1 s task."""
    return {"case": case, "engine": engine, "kind": kind.value, "wall_per_sim_s": wall / DURATION,
            "steps_per_s": N_STEPS / wall, "real_time_factor": DURATION / wall, "unit": "limb-steps",
            "final_deg": final_deg, **extra}


def _stepped_case(name: str, make_plant) -> dict:
    """A peer plant stepped from Python by limbctl's controller (as a user of that engine would).

    Run twice, timing the second: the first compiles (or loads) limbctl's kernels.
    """
    for _ in range(2):
        plant = make_plant()
        plant.set_activation(holding_activation(plant))
        ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(WN), DT, Allocation.SELECT)
        t = time.perf_counter()
        res = simulate(plant, ctl, SmoothStep(Q0, Q1, WN), DURATION, DT)
        wall = time.perf_counter() - t
    return {"case": name, "wall_per_sim_s": wall, "steps_per_s": N_STEPS / wall, "real_time_factor": DURATION / wall,
            "unit": "limb-steps", "final_deg": math.degrees(res.position[-1, 0]),
            "max_tracking_error_deg": float(np.degrees(np.max(np.abs(res.position - res.q_ref))))}


def _task():
    from limbctl.peers.mujoco_loops import Task

    return Task(Q0, Q1, WN, DT, N_STEPS)


def case_mujoco(cfg: BenchConfig) -> list[dict]:
    """MuJoCo's native-muscle elbow (:mod:`limbctl.peers.mujoco_elbow`): the lean Python loop, the
    compiled loop and the floor (:mod:`limbctl.peers.mujoco_loops`) timed in interleaved rounds, then
    limbctl's Python controller over the same muscles.

    The floor is the fastest of ``mj_step`` per period, ``mujoco.rollout`` and a compiled replay
    (all are reported)."""
    from limbctl.peers import mujoco_loops as ml
    from limbctl.peers.mujoco_elbow import elbow_mjmodel, elbow_plant

    # MuJoCo takes the inertia about the centre of mass: Table 1's 0.013 there is the 0.054 joint inertia
    params = ElbowParams.table1(GravityPlane.HORIZONTAL)
    a0, m, task = holding_activation(elbow_plant(params, Q0, DT)), elbow_mjmodel(params, DT), _task()
    ml.floor(m, task, a0, ml.compiled(m, task, a0).ctrl)  # compiles, or loads Numba's cache
    walls: dict[str, list[float]] = {}
    for _ in range(max(3, cfg.repeats // 2)):
        lean = ml.lean_python(m, task, a0)
        comp = ml.compiled(m, task, a0)
        floors = ml.floor(m, task, a0, lean.ctrl)
        for key, run in (("lean", lean), ("compiled", comp), *floors.items()):
            walls.setdefault(key, []).append(run.wall_s)
    wall = {k: float(np.median(v)) for k, v in walls.items()}
    method = min(floors, key=lambda k: wall[k])
    short = {ml.FloorMethod.ROLLOUT: "rollout", ml.FloorMethod.MJ_STEP: "mj_step",
             ml.FloorMethod.COMPILED: "compiled"}
    engine = "MuJoCo"
    rows = [
        _row("MuJoCo lean Python loop (mj_step1/mj_step2, mju_muscleGain)", engine, PeerKind.LEAN_PYTHON,
             wall["lean"], lean.final_deg),
        _row("MuJoCo compiled controller (Numba, mj_step1/mj_step2 by symbol)", engine, PeerKind.COMPILED,
             wall["compiled"], comp.final_deg, deviation_from_lean_deg=abs(comp.final_deg - lean.final_deg)),
        _row(f"MuJoCo floor: lean run's controls replayed ({short[method]})",
             engine, PeerKind.FLOOR, wall[method], floors[method].final_deg, floor_method=method,
             floor_wall_per_sim_s={k: wall[k] / DURATION for k in floors},
             retrace_error_deg=abs(floors[method].final_deg - lean.final_deg),
             retrace_max_error_deg=float(np.degrees(np.max(np.abs(floors[method].angle - lean.angle))))),
    ]
    ctl = _stepped_case("limbctl's Python controller over MuJoCo's muscles (mj_step1/mj_step2)",
                        lambda: elbow_plant(params, Q0, DT))
    rows.append({**ctl, "engine": engine, "kind": PeerKind.LIMBCTL_CONTROLLER.value})
    return rows


def case_opensim(cfg: BenchConfig) -> list[dict]:
    """The OpenSim elbow (:mod:`limbctl.peers.opensim_elbow`): the lean Python loop and the floor
    (:mod:`limbctl.peers.opensim_loops`) in interleaved rounds, then limbctl's Python controller over it."""
    engine = "OpenSim"
    params = ElbowParams.table1(GravityPlane.HORIZONTAL)
    try:
        from limbctl.peers import opensim_loops as ol
        from limbctl.peers.opensim_elbow import OpenSimElbowPlant
        OpenSimElbowPlant(params, Q0)
    except Exception as exc:  # the optional extra is missing, or OpenSim refused the model
        return [{"case": "OpenSim 4.6 Thelen2003Muscle", "engine": engine, "skipped": f"{type(exc).__name__}: {exc}"}]
    task = _task()
    walls: dict[str, list[float]] = {"lean": [], "floor": []}
    for _ in range(max(1, cfg.opensim_repeats)):
        lean, y0 = ol.lean_python(params, task)
        flo = ol.floor(params, task, y0, lean.ctrl)
        walls["lean"].append(lean.wall_s)
        walls["floor"].append(flo.wall_s)
    wall = {k: float(np.median(v)) for k, v in walls.items()}
    integ = ol.FASTEST.value
    rows = [
        _row(f"OpenSim lean Python loop (Manager per period, {integ})", engine, PeerKind.LEAN_PYTHON,
             wall["lean"], lean.final_deg, integrator=integ, accuracy=ol.ACCURACY),
        _row(f"OpenSim floor: lean run's controls replayed (piecewise linear, {integ})", engine,
             PeerKind.FLOOR, wall["floor"], flo.final_deg, integrator=integ, accuracy=ol.ACCURACY,
             retrace_error_deg=abs(flo.final_deg - lean.final_deg),
             retrace_max_error_deg=float(np.degrees(np.max(np.abs(flo.angle - lean.angle[::100]))))),
    ]
    ctl = _stepped_case("limbctl's Python controller over OpenSim's Thelen2003Muscle (RungeKuttaMerson)",
                        lambda: OpenSimElbowPlant(params, Q0))
    rows.append({**ctl, "engine": engine, "kind": PeerKind.LIMBCTL_CONTROLLER.value})
    return rows


CMC_LEG_RMS_LIMIT_DEG = 2.0
"""A CMC row counts when its worst leg coordinate (mtp apart) is within this RMS [deg]: issue 19's
bar for limbctl's track of the same walk (OpenSim's best practice asks 2-5 deg; CMC's reference
results reach 0.44)."""

CMC_MEAN_RESIDUAL_LIMIT_N = 10.0
"""... and its mean residual forces within this [N] (issue 19's bar, item 7)."""


CMC_FLOOR_SPAN_S = 0.05
"""Span of OpenSim's floor on the Gait2392 model [s]: its first 50 ms from the walk's pose. With no
controller the body collapses (no ground in the model, the muscles unexcited) and stiffens: 0.05 s
took 420 RKM steps, 0.2 s 10,891 (66 s), the full 1.48 s over 6 CPU-min unfinished (2026-12-24).
Past the first tens of ms it measures a fall, not the engine under a walk."""


def case_cmc(pipeline, log=print) -> dict:
    """OpenSim 4.6's CMC on its Gait2392 walk as its own setup file runs it
    (:mod:`limbctl.peers.opensim_cmc`), timed in this process, beside OpenSim's reference results, and
    the engine's floor (the same model integrated from the same pose with no controller, over
    :data:`CMC_FLOOR_SPAN_S`).

    ``pipeline``: the folder of opensim-models' ``Pipelines/Gait2392_Simbody``, or any
    :class:`~limbctl.peers.opensim_cmc.CMCPipeline`. Returns ``{"rows": [...], "comparison": ...}``
    (comparison None without reference results); the rows' unit is the walk's simulated second."""
    from limbctl.peers import opensim_cmc as oc

    p = pipeline if isinstance(pipeline, oc.CMCPipeline) else oc.gait2392(pipeline)
    log("bench: OpenSim CMC on the Gait2392 walk (minutes) ...")
    with tempfile.TemporaryDirectory(prefix="limbctl-cmc-") as work:
        run = oc.run_cmc(p, keep=work)
        comp = oc.compare_reference(run, p, run.results) if p.reference is not None else None
    log("bench: OpenSim's forward floor on the same model ...")
    floor = oc.forward_floor(p, CMC_FLOOR_SPAN_S, run.t0)
    fig = run.figures
    leg, leg_err = fig.worst_leg_error_deg()
    forces = [abs(fig.residual_mean[k]) for k in ("FX", "FY", "FZ") if k in fig.residual_mean]
    unit = "gait2392 walk"
    rows = [
        {"case": "OpenSim CMC, gait2392 walk", "engine": "OpenSim", "kind": PeerKind.LEAN_PYTHON.value,
         "wall_per_sim_s": run.wall_s / run.simulated_s, "real_time_factor": run.real_time_factor,
         "unit": unit, **run.as_dict(), "worst_leg_coordinate": leg,
         "checks": [{"what": f"worst leg coordinate RMS error ({leg}) [deg]", "value": leg_err,
                     "limit": CMC_LEG_RMS_LIMIT_DEG}]
         + ([{"what": "largest |mean residual force| [N]", "value": max(forces),
              "limit": CMC_MEAN_RESIDUAL_LIMIT_N}] if forces else [])},
        {"case": "OpenSim floor: the same model integrated, no controller", "engine": "OpenSim",
         "kind": PeerKind.FLOOR.value, "wall_per_sim_s": floor.wall_s / floor.simulated_s,
         "real_time_factor": floor.real_time_factor, "unit": unit, **floor.as_dict()},
    ]
    return {"rows": rows, "comparison": comp}


def cmc_lines(cmc: dict) -> list[str]:
    """The CMC section of :func:`table`."""
    from limbctl.peers.opensim_cmc import worst_leg

    lines = [f"{'OpenSim on the Gait2392 walk':<60} {'wall [s]':>10} {'sim [s]':>8} {'real-time':>10}"]
    for r in cmc["rows"]:
        lines.append(f"{r['case']:<60} {r['wall_s']:>10.2f} {r['simulated_s']:>8.2f} {r['real_time_factor']:>10.3g}")
    r = cmc["rows"][0]
    leg, err = worst_leg(r["rms_error_deg"])
    mean = ", ".join(f"{k} {v:+.2f}" for k, v in r["residual_mean"].items())
    lines.append(f"CMC: worst leg RMS error {err:.2f} deg ({leg}), mtp apart; mean residuals {mean} (N, N m); "
                 f"CPU {r['cpu_s']:.1f} s")
    c = cmc.get("comparison")
    if c:
        leg, err = worst_leg(c["reference"]["rms_error_deg"])
        lines.append("OpenSim's reference results: worst leg RMS error "
                     f"{err:.2f} deg ({leg}); mean residuals "
                     + ", ".join(f"{k} {v:+.2f}" for k, v in c["reference_avg_residuals"].items()))
    return lines


def check_tracking(cases: list[dict]) -> None:
    """Flag every elbow row's ``tracks``; raise :class:`PeerDoesNotTrack` on the first that does not.

    A row with ``checks`` (a list of ``{"what", "value", "limit"}``, MyoSuite's rows) tracks when every
    ``value <= limit``; otherwise the paper's elbow rows end within :data:`TRACK_TOL_DEG` of 41 deg."""
    for c in cases:
        if "checks" in c:
            bad = [k for k in c["checks"] if not k["value"] <= k["limit"]]
            c["tracks"] = not bad
            if bad:
                k = bad[0]
                raise PeerDoesNotTrack(f"bench case {c['case']!r}: {k['what']} is {k['value']:.3f} (allowed "
                                       f"<= {k['limit']:g}): it does not do the task, so it is no comparison")
            continue
        if "final_deg" in c:
            err = abs(c["final_deg"] - math.degrees(Q1))
        elif "max_final_error_deg" in c:
            err = c["max_final_error_deg"]
        else:
            continue
        c["tracks"] = bool(err < TRACK_TOL_DEG)
        if not c["tracks"]:
            raise PeerDoesNotTrack(f"bench case {c['case']!r} ends {err:.3f} deg from its target (allowed "
                                   f"< {TRACK_TOL_DEG:g} deg): it does not do the task, so it is no comparison")


def peer_summary(cases: list[dict]) -> dict:
    """Per engine: limbctl's single limb (euler) against the strongest controller row (the fastest that
    tracks), against the floor, and against the lean Python loop (each ratio = that row's cost per step
    over limbctl's)."""
    out = {}
    for engine in ("MuJoCo", "OpenSim"):
        rows = [c for c in cases if c.get("engine") == engine and "skipped" not in c and c.get("tracks")]
        ctl = [c for c in rows if c["kind"] != PeerKind.FLOOR.value]
        if not ctl:
            continue
        best = min(ctl, key=lambda c: c["wall_per_sim_s"])
        entry = {"strongest_controller": best["case"], "strongest_controller_kind": best["kind"],
                 "ratio_to_strongest_controller": best["ratio_to_limbctl"]}
        for kind, key in ((PeerKind.FLOOR, "floor"), (PeerKind.LEAN_PYTHON, "lean_python")):
            hit = [c for c in rows if c["kind"] == kind.value]
            if hit:
                entry[key] = hit[0]["case"]
                entry[f"ratio_to_{key}"] = hit[0]["ratio_to_limbctl"]
        out[engine] = entry
    return out


@njit(cache=True, fastmath=False)
def _replay(ma, da, qfrc_applied, table, dadr):
    """MuJoCo alone: step the model with the joint torques of a recorded run as controls (column
    ``j`` of ``table`` on DOF ``dadr[j]``, one physics step per row: the model steps at the control period)."""
    mj_step1(ma, da)
    for k in range(table.shape[0]):
        for j in range(table.shape[1]):
            qfrc_applied[dadr[j]] = table[k, j]
        mj_step2(ma, da)
        mj_step1(ma, da)


def case_avatar(repeats: int = 5, motion: str = "wave") -> list[dict]:
    """The avatar at 1 kHz control vs MuJoCo stepping the same model without limbctl.

    limbctl's loop is timed recording over the previous run's result (``out=``, as a host
    that keeps the avatar running does), so that it times the controller and glue, not the
    page faults of first writing fresh records. The baselines are compiled loops over
    ``mj_step1``/``mj_step2`` or ``mj_step``: the run's own joint torques replayed open loop,
    which retraces the controlled trajectory exactly (the like-for-like one: MuJoCo's cost
    depends on the state), and constant controls holding a pose still, at the start pose
    (all angles exactly 0, a fast case for MuJoCo) and at the motion's middle pose.

    The cases are timed in interleaved rounds, and each overhead is the median over rounds
    of one round's ratio, so a burst of load on a shared machine hits both sides of it.
    """
    import mujoco

    from limbctl.experiments import avatar_motion as am

    cfg = am.config(motion=motion)
    res, plant, _ = am.run(cfg)  # warm (compiles or loads the cache)
    sim = float(res.time[-1])
    m = plant.model
    d = mujoco.MjData(m)
    table = np.ascontiguousarray(res.torque[:-1])
    n = int(round(sim / m.opt.timestep))

    def timed(fn):
        t = time.perf_counter()
        fn()
        return time.perf_counter() - t

    def replay():
        mujoco.mj_resetData(m, d)
        _replay(m._address, d._address, d.qfrc_applied, table, plant.dadr)

    def holding(q):
        mujoco.mj_resetData(m, d)
        d.qpos[plant.qadr] = q
        mujoco.mj_forward(m, d)
        hold = d.qfrc_bias.copy()  # gravity compensation at this pose: nothing moves

        def run():
            mujoco.mj_resetData(m, d)
            d.qpos[plant.qadr] = q
            d.qfrc_applied[:] = hold
            mujoco.mj_step(m, d, nstep=n)

        return run

    replay()
    retraced = bool(np.allclose(d.qpos, res.position[-1], rtol=0.0, atol=1e-9))
    hold_start, hold_mid = holding(res.position[0]), holding(res.position[res.time.size // 2])
    state = {"res": res}

    def reused():  # the simulation's own wall time (building the model excluded)
        state["res"] = am.run(cfg, out=state["res"])[0]
        return state["res"].meta["wall_s"]

    cases = {"reused": reused, "replay": lambda: timed(replay), "hold": lambda: timed(hold_start),
             "hold_mid": lambda: timed(hold_mid)}
    t = {k: np.array([]) for k in cases}
    for _ in range(repeats):
        for k, fn in cases.items():
            t[k] = np.append(t[k], fn())
    wall = {k: float(np.median(v)) for k, v in t.items()}

    def over(a, b):
        return float(100 * np.median(t[a] / t[b] - 1.0))

    res = state["res"]
    name = f"limbctl avatar closed loop ({plant.n_dof} DOF, {plant.n_muscles} muscles)"

    def row(case, w, unit_steps, **extra):
        return {"case": case, "wall_per_sim_s": w / sim, "steps_per_s": unit_steps / w, "unit": "avatar-steps",
                "real_time_factor": sim / w, **extra}

    return [
        row(name, wall["reused"], n, motion=motion, overhead_vs_replay_pct=over("reused", "replay"),
            overhead_vs_bare_hold_pct=over("reused", "hold"), overhead_vs_bare_hold_mid_pct=over("reused", "hold_mid")),
        row("MuJoCo alone, same trajectory (the run's torques replayed)", wall["replay"], n,
            retraced_trajectory=retraced),
        row("MuJoCo bare mj_step, constant controls holding the start pose", wall["hold"], n),
        row("MuJoCo bare mj_step, constant controls holding the motion's middle pose", wall["hold_mid"], n),
    ]


def scaling_batch(cfg: BenchConfig, rng: np.random.Generator) -> list[dict]:
    """Cost per limb-step vs batch size on one core (the lanes of :func:`limbctl.loop.elbow.run_batch`),
    sizes timed in interleaved rounds (a burst of load on a shared machine then spreads over the sizes
    instead of one of them); small sizes repeat within a round so that each round times at least ~0.1 s
    of work."""
    runs = {}
    for n in cfg.batch_sizes:
        (run,), _, _ = run_batch_case(n, rng)
        run()
        runs[n] = run
    walls = {n: [] for n in runs}
    for _ in range(3):
        for n, run in runs.items():
            walls[n].append(_median_time(run, max(1, 2_000 // n)))
    rows = []
    for n in cfg.batch_sizes:
        wall = float(np.median(walls[n]))
        rows.append({"limbs": n, "ns_per_limb_step": wall / (n * N_STEPS) * 1e9,
                     "limb_steps_per_s": n * N_STEPS / wall})
    return rows


DOF_DURATION = 2.0
"""Simulated time of each DOF-scaling run [s]: the 1 s bend and 1 s of hold, long enough that the
~0.2 ms fixed cost of a ``simulate_skeleton`` call is < 0.1 us per step."""

LIMB_LINKS = 5
"""Links per limb of the DOF-scaling models: about an arm's or a leg's chain of hinges."""


def limbs_mjcf(n: int) -> str:
    """``n`` hinge DOFs as limbs of up to :data:`LIMB_LINKS` links (0.1 m, 0.5 kg each) on a fixed
    base, without gravity: the cost of an avatar-like tree as the DOF count grows. (One chain
    of 50 links, 5 m long, is no avatar; with the muscles here it cannot follow the move.)"""
    limbs = []
    for b0 in range(0, n, LIMB_LINKS):
        body = ""
        links = min(LIMB_LINKS, n - b0)
        for i in range(b0, b0 + links):
            axis = ("0 1 0", "1 0 0", "0 0 1")[i % 3]
            pos = f"{0.05 * (b0 // LIMB_LINKS)} 0 0" if i == b0 else "0 0 0.1"
            body += (f'<body name="b{i}" pos="{pos}"><joint name="j{i}" type="hinge" axis="{axis}" '
                     f'range="-1.5 1.5" limited="true" damping="0.1" armature="0.01"/>'
                     f'<geom type="capsule" fromto="0 0 0 0 0 0.1" size="0.02" mass="0.5" contype="0" '
                     f'conaffinity="0"/>')
        limbs.append(body + "</body>" * links)
    return (f'<mujoco><compiler angle="radian"/><option timestep="0.001" gravity="0 0 0"/>'
            f'<worldbody>{"".join(limbs)}</worldbody></mujoco>')


def scaling_dof(cfg: BenchConfig) -> list[dict]:
    import mujoco

    from limbctl.loop import skeleton as skeleton_loop
    from limbctl.reference.fsm import Phase
    from limbctl.reference.motion import Motion, MotionReference
    from limbctl.plants.muscle import MuscleParams
    from limbctl.plants.skeleton import JointMuscles, SkeletonPlant

    rows = []
    for n in cfg.dof_counts:
        pairs = [JointMuscles(f"j{i}", 0.03, 0.0, MuscleParams(3000.0, 0.1), MuscleParams(3000.0, 0.1))
                 for i in range(n)]
        target = np.full(n, 0.1)
        motion = Motion("chain", tuple(f"j{i}" for i in range(n)), np.zeros(n),
                        (Phase("bend", target, move=1.0, hold=1.0),), ({},), False, "bench")

        def run(out=None):
            plant = SkeletonPlant(mujoco.MjModel.from_xml_string(limbs_mjcf(n)), pairs, timestep=DT)
            plant.set_activation(holding_activation(plant))
            ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(WN), DT)
            t = time.perf_counter()
            res = skeleton_loop.simulate_skeleton(plant, ctl, MotionReference(motion), DOF_DURATION, DT, out=out)
            return time.perf_counter() - t, res

        _, res = run()
        # MuJoCo alone on the same trajectory: the run's joint torques replayed
        m = mujoco.MjModel.from_xml_string(limbs_mjcf(n))
        m.opt.timestep = DT
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)  # as SkeletonPlant sets it
        d = mujoco.MjData(m)
        table = np.ascontiguousarray(res.torque[:-1])
        dadr = np.array([m.joint(f"j{i}").dofadr[0] for i in range(n)])

        def replay():
            mujoco.mj_resetData(m, d)
            t = time.perf_counter()
            _replay(m._address, d._address, d.qfrc_applied, table, dadr)
            return time.perf_counter() - t

        replay()
        walls, bares = [], []
        for _ in range(max(3, cfg.repeats // 4)):  # interleaved rounds; limbctl records over its last result
            wall, res = run(res)
            walls.append(wall)
            bares.append(replay())
        walls, bares = np.array(walls), np.array(bares)
        wall, bare = float(np.median(walls)), float(np.median(bares))
        steps = table.shape[0]
        rows.append({"dof": n, "us_per_step": wall / steps * 1e6, "bare_mj_step_us": bare / steps * 1e6,
                     "overhead_pct": float(100 * np.median(walls / bares - 1.0)),
                     "us_per_dof_step": wall / steps / n * 1e6,
                     "retraced_trajectory": bool(np.allclose(d.qpos, res.position[-1], rtol=0.0, atol=1e-9)),
                     "max_tracking_error_deg": float(np.degrees(np.max(np.abs(res.position - res.q_ref))))})
    return rows

# --- MyoSuite's models: limbctl's law against MuJoCo's bare step and MyoSuite's own tutorials --------------

MYO = "MyoSuite"
"""The ``engine`` of the rows on MyoSuite's models (MuJoCo underneath)."""
MYO_ELBOW_OVERHEAD_TARGET_PCT = 25.0
"""Issue 11's bound on what limbctl's law adds to MuJoCo's bare ``mj_step`` of MyoSuite's elbow [%]
(reported against, not enforced: a speed figure)."""
MYO_ARM_OVERHEAD_TARGET_PCT = 50.0
"""The same bound for MyoSuite's arm reach [%]."""
MYO_ELBOW_FINAL_TOL_DEG = 0.5
"""limbctl's MyoSuite elbow row must end within this of 41 deg [deg]."""
MYO_ELBOW_OVERSHOOT_TOL_DEG = 1.0
"""... and not pass 41 deg by more than this [deg]."""
MYO_ARM_RMS_TOL_DEG = 2.0
"""limbctl's MyoSuite arm row must track every controlled DOF within this RMS [deg]."""


def _myo_row(case: str, kind: PeerKind, unit: str, wall_per_sim_s: float, steps_per_sim_s: float,
             **extra) -> dict:
    return {"case": case, "engine": MYO, "kind": kind.value, "wall_per_sim_s": wall_per_sim_s,
            "steps_per_s": steps_per_sim_s / wall_per_sim_s, "real_time_factor": 1.0 / wall_per_sim_s, "unit": unit,
            **extra}


def _step_metrics(q_deg: np.ndarray, start_deg: float, target_deg: float) -> dict:
    sign = np.sign(target_deg - start_deg) or 1.0
    return {"final_deg": float(q_deg[-1]), "overshoot_deg": float(max(0.0, (sign * (q_deg - target_deg)).max()))}


def case_myo_elbow(cfg: BenchConfig) -> list[dict]:
    """MyoSuite's elbow (1 DOF, 6 muscles), 97 -> 41 deg, 1 s at MyoSuite's 2 ms step: limbctl's compiled
    law (:mod:`limbctl.experiments.myo_elbow`), MuJoCo's bare ``mj_step`` replaying that run's excitations
    (:func:`limbctl.loop.muscle_loop.measure_overhead`, best of ``cfg.myo_repeats`` each, interleaved), and
    MyoSuite's two training-free tutorials on the same task and start (:mod:`limbctl.peers.myosuite_tutorials`:
    the inverse-dynamics QP with qpsolvers/OSQP and CMC with SciPy's SLSQP), each timed with the
    tutorial's ``deepcopy`` (``cfg.tutorial_as_written``) and with ``mj_copyData``."""
    import copy

    import mujoco

    from limbctl.loop.muscle_loop import measure_overhead as law_overhead

    try:
        from limbctl.experiments import myo_elbow as me

        task = me.config()
        model, loop, ref = me.build(task)
    except LimbctlError as exc:  # myo-sim is not installed
        return [{"case": "MyoSuite elbow (1 DOF, 6 muscles)", "engine": MYO, "skipped": str(exc)}]
    unit = "myo-elbow-steps"
    steps = task.duration / model.timestep
    res = loop.run(ref, task.duration)  # compiles, or loads Numba's cache
    sm = me.summarize(res, task)
    ov = law_overhead(loop, ref, task.duration, repeats=max(2, cfg.myo_repeats))
    finite = bool(np.all(np.isfinite(res.activation)) and np.all(np.isfinite(res.position)))
    rows = [
        _myo_row(f"limbctl law on MyoSuite elbow ({model.n_c} DOF, {model.nu} muscles), compiled", PeerKind.LIMBCTL,
                 unit, ov["law_us_per_sim_s"] * 1e-6, steps, final_deg=sm["final_deg"],
                 overshoot_deg=sm["overshoot_deg"], rms_tracking_error_deg=sm["rms_tracking_error_deg"],
                 infeasible_fraction=sm["infeasible_fraction"], us_per_step=ov["law_us_per_step"],
                 overhead_pct=100 * ov["overhead"], overhead_target_pct=MYO_ELBOW_OVERHEAD_TARGET_PCT,
                 activations_recorded=int(res.activation.shape[1]),
                 checks=[{"what": "final error [deg]", "value": abs(sm["final_error_deg"]),
                          "limit": MYO_ELBOW_FINAL_TOL_DEG},
                         {"what": "overshoot [deg]", "value": sm["overshoot_deg"], "limit": MYO_ELBOW_OVERSHOOT_TOL_DEG},
                         {"what": "non-finite states or activations", "value": float(not finite), "limit": 0.0},
                         {"what": "muscles without a recorded activation",
                          "value": float(model.nu - res.activation.shape[1]), "limit": 0.0}]),
        _myo_row("MuJoCo bare mj_step of MyoSuite elbow, limbctl's excitations replayed", PeerKind.FLOOR, unit,
                 ov["bare_us_per_sim_s"] * 1e-6, steps, final_deg=sm["final_deg"], us_per_step=ov["bare_us_per_step"]),
    ]
    start = model.make_data(np.asarray(ref(0.0)[0], float).reshape(-1))
    start.act[model.act_adr] = loop.holding_activation(start)[0]
    try:
        from limbctl.peers import myosuite_tutorials as mt

        mt._need("qpsolvers"), mt._need("osqp")
    except LimbctlError as exc:
        return rows + [{"case": "MyoSuite tutorials (inverse-dynamics QP, CMC)", "engine": MYO, "skipped": str(exc)}]
    n = int(round(task.duration / model.timestep))
    q0, q1 = task.start_deg, task.target_deg
    tutorials = [("MyoSuite tutorial 6 loop: inverse dynamics + qpsolvers/OSQP QP per step", mt.inverse_dynamics_qp),
                 ("MyoSuite tutorial 9 loop: CMC, SciPy SLSQP per step", mt.computed_muscle_control)]
    copies = [mt.Copy.MJ_COPYDATA] + ([mt.Copy.DEEPCOPY] if cfg.tutorial_as_written else [])
    for name, fn in tutorials:
        for how in copies:
            walls = []
            for _ in range(max(1, cfg.tutorial_repeats if how is mt.Copy.MJ_COPYDATA else 1)):
                m = copy.copy(model.mjmodel)  # tutorial 6 changes its model (tausmooth)
                d = mujoco.MjData(m)
                mujoco.mj_copyData(d, m, start)
                run = fn(m, d, ref, n, copy=how)
                walls.append(run.wall_s)
            q = np.degrees(run.angle[:, 0])
            label = "as written (copy.deepcopy per step)" if how is mt.Copy.DEEPCOPY else "mj_copyData for deepcopy"
            rows.append(_myo_row(f"{name}, {label}", PeerKind.LEAN_PYTHON, unit, float(np.median(walls)) / task.duration,
                                 steps, copy=how.value, **_step_metrics(q, q0, q1),
                                 max_tracking_error_deg=float(np.abs(q - np.degrees(
                                     np.asarray(ref(np.arange(n + 1) * model.timestep)[0]).reshape(-1))).max())))
    return rows


def case_myo_arm(cfg: BenchConfig) -> list[dict]:
    """MyoSuite's arm (38 DOFs, 63 muscles, 11 coupled joints), the reach of :mod:`limbctl.experiments.myo_arm`:
    limbctl's compiled law against MuJoCo's bare ``mj_step`` replaying its excitations."""
    import mujoco

    from limbctl.loop.muscle_loop import measure_overhead as law_overhead

    try:
        from limbctl.experiments import myo_arm as ma

        task = ma.config()
        model, loop, ref, start = ma.build(task)
    except LimbctlError as exc:
        return [{"case": "MyoSuite arm reach", "engine": MYO, "skipped": str(exc)}]
    d = mujoco.MjData(model.mjmodel)
    mujoco.mj_copyData(d, model.mjmodel, start)
    res = loop.run(ref, task.duration, d=d)
    sm = ma.summarize(res)
    ov = law_overhead(loop, ref, task.duration, start=start, repeats=max(2, cfg.myo_repeats))
    unit, steps = "myo-arm-steps", 1.0 / model.timestep
    worst = max(sm["rms_error_deg"].values())
    return [
        _myo_row(f"limbctl law on MyoSuite arm reach ({model.n_c} controlled of {model.mjmodel.nv} DOFs, "
                 f"{model.nu} muscles), compiled", PeerKind.LIMBCTL, unit, ov["law_us_per_sim_s"] * 1e-6, steps,
                 rms_error_deg=sm["rms_error_deg"], max_error_deg=sm["max_error_deg"],
                 infeasible_fraction=sm["infeasible_fraction"], us_per_step=ov["law_us_per_step"],
                 overhead_pct=100 * ov["overhead"], overhead_target_pct=MYO_ARM_OVERHEAD_TARGET_PCT,
                 checks=[{"what": "worst RMS error of a controlled DOF [deg]", "value": worst,
                          "limit": MYO_ARM_RMS_TOL_DEG},
                         {"what": "non-finite states", "value": float(not sm["finite"]), "limit": 0.0}]),
        _myo_row("MuJoCo bare mj_step of MyoSuite arm, limbctl's excitations replayed", PeerKind.FLOOR, unit,
                 ov["bare_us_per_sim_s"] * 1e-6, steps, us_per_step=ov["bare_us_per_step"]),
    ]


MYO_LEGS_OVERHEAD_TARGET_PCT = 50.0
"""Issue 19 (item 9): limbctl's law on the ground over MuJoCo's bare step, myo:legs standing [%]."""
MYO_FULLBODY_OVERHEAD_TARGET_PCT = 100.0
"""Issue 19 (item 9): the same on myo:fullbody standing [%]."""
LEGS_STAND_S = 1.0
"""Simulated time of the standing rows [s] (500 steps at myo:legs' and myo:fullbody's 2 ms)."""


def case_myo_legs_standing(cfg: BenchConfig) -> list[dict]:
    """MyoSuite's legs standing on the floor: :func:`standing_rows` of ``myo:legs``."""
    return standing_rows(cfg, "myo:legs", "myo-legs-steps", MYO_LEGS_OVERHEAD_TARGET_PCT)


FULLBODY_RESERVE_NM = 1.0
"""Optimal torque of the reserve actuator on each controlled joint of the full body's standing row [N m]
(:attr:`GroundParams.reserve_torque`; OpenSim CMC's reserves, 1 N m): without them no period's allocation
is feasible (the lumbar flexion and the shoulders' elevation are tens of N m short), with them each is exact."""


def case_myo_fullbody_standing(cfg: BenchConfig) -> list[dict]:
    """MyoSuite's full body standing on the floor (arms held at ``qpos0`` with the rest): :func:`standing_rows`
    of ``myo:fullbody``, with reserve torques of :data:`FULLBODY_RESERVE_NM` on every controlled joint."""
    return standing_rows(cfg, "myo:fullbody", "myo-fullbody-steps", MYO_FULLBODY_OVERHEAD_TARGET_PCT,
                         reserve_torque=FULLBODY_RESERVE_NM)


def standing_rows(cfg: BenchConfig, model: str, unit: str, target_pct: float,
                  reserve_torque: float = 0.0) -> list[dict]:
    """A MyoSuite body standing on the floor (:func:`limbctl.plants.floor.rest_on_floor`, the pose of
    ``qpos0`` held for :data:`LEGS_STAND_S`): limbctl's law with contacts (:class:`GroundParams`, residuals
    off; ``reserve_torque`` [N m] > 0: reserves on every controlled joint, said in the row's name) against
    MuJoCo's bare ``mj_step`` replaying its excitations from the same state
    (:func:`limbctl.loop.muscle_loop.measure_overhead`, best of ``cfg.myo_repeats`` each, interleaved)."""
    import mujoco

    from limbctl.control.ground import GroundParams, ResidualMode
    from limbctl.loop.muscle_loop import LawParams, MuscleLoop
    from limbctl.loop.muscle_loop import measure_overhead as law_overhead
    from limbctl.plants.floor import rest_on_floor
    from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

    try:
        m = load_mjmodel(model)
    except LimbctlError as exc:  # myo-sim is not installed
        return [{"case": f"limbctl law with contacts, {model} standing", "engine": MYO, "skipped": str(exc)}]
    start = rest_on_floor(m)
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(),
                      ground=GroundParams(residuals=ResidualMode.OFF, reserve_torque=reserve_torque))
    start.act[mdl.act_adr] = loop.holding_activation(start)[0]  # the state the law and the replay start from
    q0 = mdl.controlled_positions(start.qpos)

    def hold(t):
        z = np.zeros((np.size(t), q0.size))
        return q0 + z, z, z

    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, start)
    res = loop.run(hold, LEGS_STAND_S, d=d)  # compiles, or loads Numba's cache
    n = int(round(LEGS_STAND_S / loop.dt)) + 1
    err = float(np.degrees(np.abs(res.position - q0).max())) if len(res) else math.nan
    ov = law_overhead(loop, hold, LEGS_STAND_S, start=start, repeats=max(2, cfg.myo_repeats))
    steps = 1.0 / m.opt.timestep
    finite = bool(np.all(np.isfinite(res.position)) and np.all(np.isfinite(res.activation)))
    reserves = f", {reserve_torque:g} N m reserves on every joint" if reserve_torque > 0 else ""
    return [
        _myo_row(f"limbctl law with contacts, {model} standing ({mdl.n_c} controlled DOFs, {mdl.nu} muscles"
                 f"{reserves}), compiled", PeerKind.LIMBCTL, unit, ov["law_us_per_sim_s"] * 1e-6, steps,
                 us_per_step=ov["law_us_per_step"], overhead_pct=100 * ov["overhead"],
                 overhead_target_pct=target_pct, max_joint_error_deg=err, simulated_s=LEGS_STAND_S,
                 checks=[{"what": "periods lost to a fall", "value": float(n - len(res)), "limit": 0.0},
                         {"what": "non-finite states or activations", "value": float(not finite), "limit": 0.0}]),
        _myo_row(f"MuJoCo bare mj_step, {model} (floor), limbctl's excitations replayed", PeerKind.FLOOR, unit,
                 ov["bare_us_per_sim_s"] * 1e-6, steps, us_per_step=ov["bare_us_per_step"]),
    ]


GAIT_TRACK_START_S, GAIT_TRACK_DURATION_S = 0.5, 1.0
"""The window of OpenSim's Gait2392 walk the track row follows [s] (issue 19, item 9)."""


def gait2392_dir() -> tuple:
    """Where OpenSim's example walk is (as ``tests/gait_trial.py`` looks): ``$LIMBCTL_GAIT2392_DIR``, else
    ``../shared/data/opensim_gait2392_walk`` beside the checkout, else ``/work/shared/data/...``.
    Returns ``(folder or None, the candidates looked in)``."""
    from pathlib import Path

    cands = [Path(os.environ["LIMBCTL_GAIT2392_DIR"])] if os.environ.get("LIMBCTL_GAIT2392_DIR") else []
    cands += [Path(__file__).resolve().parents[4] / "shared" / "data" / "opensim_gait2392_walk",
              Path("/work/shared/data/opensim_gait2392_walk")]
    return next((p for p in cands if (p / "subject01_walk1_ik.mot").is_file()), None), cands


GAIT_ANALYSIS_LOOKAHEAD_S = 0.01
"""The analysis row's look-ahead [s] (CMC's ``cmc_time_window`` in opensim-models' ``subject01_Setup_CMC.xml``)."""


def gait_track_row(analysis: bool = False) -> dict:
    """``limbctl track --mot`` on myo:legs, OpenSim's Gait2392 walk from :data:`GAIT_TRACK_START_S` for
    :data:`GAIT_TRACK_DURATION_S`, residuals on (:func:`limbctl.experiments.model_track.run`): the law's
    wall time and real-time factor (the loop's own, as ``limbctl track`` reports it), with compile/load,
    reading the files and the bare replay timed apart. ``analysis``: the analysis mode (``--contacts points
    --actuators cmc --lookahead 0.01``: the law's own contacts, CMC's actuator set and time window) instead of
    MuJoCo's contacts. Skipped (with the reason) without the trial."""
    mode = ("contacts points, CMC's actuators, look-ahead 0.01 s" if analysis else "MuJoCo's contacts")
    case = (f"limbctl track --mot, myo:legs, OpenSim's gait2392 walk {GAIT_TRACK_START_S:g}-"
            f"{GAIT_TRACK_START_S + GAIT_TRACK_DURATION_S:g} s, residuals on, {mode}")
    data, cands = gait2392_dir()
    if data is None:
        return {"case": case, "skipped": "OpenSim's example trial is not on this machine (looked in "
                                         + ", ".join(map(str, cands)) + ")"}
    try:
        from limbctl.control.contact_points import ContactModel
        from limbctl.experiments import model_track as mt

        extra = (dict(contacts=ContactModel.POINTS, actuators=mt.ActuatorSet.CMC,
                      lookahead_s=GAIT_ANALYSIS_LOOKAHEAD_S) if analysis else {})
        cfg = mt.config("myo:legs", str(data / "subject01_walk1_ik.mot"), grf=str(data / "subject01_walk1_grf.mot"),
                        grf_loads=str(data / "subject01_walk1_grf.xml"), start=GAIT_TRACK_START_S,
                        duration=GAIT_TRACK_DURATION_S, residuals=mt.ResidualMode.ON, **extra)
        t0 = time.perf_counter()
        p = mt.prepare(cfg)
        t1 = time.perf_counter()
        tr = mt.run(cfg, prepared=p)
        total = time.perf_counter() - t1
    except LimbctlError as exc:  # myo-sim is not installed
        return {"case": case, "skipped": str(exc)}
    sim = float(tr.result.time[-1])
    return {"case": case, "simulated_s": sim, "wall_s": tr.result.wall, "real_time_factor": sim / tr.result.wall,
            "compile_load_s": tr.compile_s, "prepare_s": t1 - t0,
            "run_wall_s": total - tr.compile_s, "run_real_time_factor": sim / (total - tr.compile_s),
            "fell": tr.fell}


def myo_summary(cases: list[dict]) -> dict:
    """limbctl's law on MyoSuite's models: overhead over the bare step (and its target), and how many
    times faster it is than each MyoSuite tutorial loop (as written and with ``mj_copyData``)."""
    out = {}
    for unit, key in (("myo-elbow-steps", "elbow"), ("myo-arm-steps", "arm"), ("myo-legs-steps", "legs standing"),
                      ("myo-fullbody-steps", "fullbody standing")):
        rows = [c for c in cases if c.get("unit") == unit and "skipped" not in c]
        law = [c for c in rows if c["kind"] == PeerKind.LIMBCTL.value]
        if not law:
            continue
        e = {"overhead_pct": law[0]["overhead_pct"], "overhead_target_pct": law[0]["overhead_target_pct"],
             "meets_overhead_target": bool(law[0]["overhead_pct"] <= law[0]["overhead_target_pct"])}
        for c in rows:
            if c["kind"] == PeerKind.LEAN_PYTHON.value:
                e.setdefault("times_faster_than", {})[c["case"]] = c["ratio_to_limbctl"]
        if "times_faster_than" in e:
            e["times_faster_than_fastest_tutorial"] = min(e["times_faster_than"].values())
        out[key] = e
    return out


def myo_figure(result: dict):
    """Cost per simulated second of the MyoSuite elbow rows (log scale), each bar labelled with its ratio
    to limbctl's law: the README's bench figure. Plotting never runs the bench."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [c for c in result["cases"] if c.get("unit") == "myo-elbow-steps" and "skipped" not in c]
    rows.sort(key=lambda c: c["wall_per_sim_s"])
    fig, ax = plt.subplots(figsize=(8.5, 0.55 * len(rows) + 1.2))
    y = np.arange(len(rows))
    colors = {PeerKind.LIMBCTL.value: "C0", PeerKind.FLOOR.value: "0.6", PeerKind.LEAN_PYTHON.value: "C3"}
    ax.barh(y, [c["wall_per_sim_s"] * 1e3 for c in rows], color=[colors.get(c["kind"], "C1") for c in rows])
    ax.set_xscale("log")
    ax.set_yticks(y)
    ax.set_yticklabels([c["case"].replace(" loop:", ":\n").replace(", as written", ",\nas written")
                        .replace(", mj_copyData", ",\nmj_copyData") for c in rows], fontsize=7)
    ax.invert_yaxis()
    for yi, c in zip(y, rows):
        ax.text(c["wall_per_sim_s"] * 1e3 * 1.08, yi, f"{c['ratio_to_limbctl']:.3g}x, final {c['final_deg']:.2f} deg",
                va="center", fontsize=7)
    ax.set_xlabel("wall time per simulated second [ms] (log)")
    ax.set_title("MyoSuite elbow (1 DOF, 6 muscles): 97 -> 41 deg, 1 s at 2 ms", fontsize=10)
    ax.set_xlim(right=max(c["wall_per_sim_s"] for c in rows) * 1e3 * 200)
    fig.tight_layout()
    return fig


def startup_times() -> dict:
    """Numba's first-call compile time (empty cache), a cached start, and ``limbctl reproduce`` cold."""
    code = ("import time; t=time.perf_counter(); from limbctl.bench import suite; "
            "suite.case_single(suite.BenchConfig(repeats=1), suite.Integrator.EULER); "
            "print(time.perf_counter()-t)")
    out = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as out_dir:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for key in ("first_call_compile_s", "cached_start_s"):
            r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            out[key] = float(r.stdout.strip().splitlines()[-1])
        # a fresh process with Numba's cache warm (the first run fills it): what a user sees after install
        cmd = [sys.executable, "-m", "limbctl.cli", "reproduce", "--out", out_dir, "--quiet"]
        subprocess.run(cmd, check=True, capture_output=True)
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        out["reproduce_cold_start_s"] = time.perf_counter() - t
    return out


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    versions = {}
    for pkg in ("limbctl", "numpy", "numba", "mujoco", "opensim", "scipy"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "platform": platform.platform(), "versions": versions,
            "date": time.strftime("%Y-%m-%d")}


def mocap_row(clip_s: float) -> dict:
    """``limbctl track`` on a synthetic ``clip_s`` [s] clip at 30 fps
    (:func:`limbctl.experiments.mocap_track.measure`); raises :class:`PeerDoesNotTrack` unless the clip
    was followed: a speed is worth quoting only then (issue 12: the worst joint within 2 deg RMS, and no
    saturation, the synthetic clip being within the muscles' strength)."""
    from limbctl.experiments import mocap_track

    tr = mocap_track.measure(clip_s, 30.0, log=lambda *_: None)
    check_tracking([{"case": "limbctl track, synthetic clip", "checks": [
        {"what": "worst joint RMS tracking error [deg]", "value": tr["worst_rms_error_deg"], "limit": 2.0},
        {"what": "saturated fraction", "value": tr["saturated_fraction"], "limit": 0.0}]}])
    return tr


def run(cfg: BenchConfig, rng: np.random.Generator, log=print) -> dict:
    """All cases, scaling tables and start-up times; ratios are to limbctl's single limb."""
    cases = []
    if cfg.ground_only:
        return _run_ground(cfg, cases, log)
    steps = [("single (euler)", lambda: cases.append(case_single(cfg, Integrator.EULER))),
             ("single (rk4)", lambda: cases.append(case_single(cfg, Integrator.RK4))),
             ("batch", lambda: cases.extend(case_batch(cfg, rng)))]
    if cfg.peers:
        steps += [("MuJoCo peers", lambda: cases.extend(case_mujoco(cfg))),
                  ("OpenSim peers", lambda: cases.extend(case_opensim(cfg)))]
    steps += [("avatar", lambda: cases.extend(case_avatar(max(3, cfg.repeats // 2))))]
    if cfg.myo:
        steps += [("MyoSuite elbow", lambda: cases.extend(case_myo_elbow(cfg))),
                  ("MyoSuite arm", lambda: cases.extend(case_myo_arm(cfg))),
                  ("MyoSuite legs standing", lambda: cases.extend(case_myo_legs_standing(cfg)))]
        if cfg.fullbody:
            steps += [("MyoSuite full body standing", lambda: cases.extend(case_myo_fullbody_standing(cfg)))]
    for name, fn in steps:
        log(f"bench: {name} ...")
        fn()
    check_tracking(cases)  # a case that does not do the task is no comparison: refuse to report
    # ratio of the cost per step to limbctl's: each row to the first row of its unit (elbow cases to the
    # single limb, avatar ones to limbctl's avatar, MyoSuite's to limbctl's law on that model)
    ref: dict[str, float] = {}
    for c in cases:
        if "steps_per_s" in c:
            ref.setdefault(c["unit"], c["steps_per_s"])
            c["ratio_to_limbctl"] = ref[c["unit"]] / c["steps_per_s"]
    log("bench: scaling ...")
    result = {"machine": machine(), "task": "elbow 97 -> 41 deg, 1 s at 1 kHz, wn 20 rad/s, parallel-axis inertia",
              "cases": cases, "peer_summary": peer_summary(cases), "myo_summary": myo_summary(cases), "published": [HYFYDY_ANCHOR],
              "scaling_batch": scaling_batch(cfg, rng), "scaling_dof": scaling_dof(cfg)}
    log("bench: allocation ...")
    from limbctl.bench.allocation import scaling_allocation

    result["scaling_allocation"] = scaling_allocation(rng, K=100 if cfg.repeats < 10 else 500)
    log("bench: mocap tracking ...")
    result["mocap_track"] = mocap_row(cfg.track_clip_s)
    if cfg.serve_s > 0:
        log("bench: live page in headless Chromium ...")
        from limbctl.serve import browser
        from limbctl.serve.measure import measure as measure_serve

        why = browser.why_unavailable()
        result["serve"] = {"skipped": why} if why else measure_serve(cfg.serve_s)
    if cfg.myo:
        log("bench: track --mot on the gait2392 walk ...")
        result["gait_track"] = gait_track_row()
        log("bench: track --mot on the gait2392 walk, analysis mode ...")
        result["gait_track_analysis"] = gait_track_row(analysis=True)
        log("bench: loop.control over the law ...")
        from limbctl.bench.control_api import MODEL, control_overhead

        try:
            result["control_api"] = control_overhead(MODEL, cfg.control_rounds)
        except LimbctlError as exc:  # myo-sim is not installed
            result["control_api"] = {"case": f"loop.control over the law, {MODEL}", "skipped": str(exc)}
    _cmc_rows(cfg, result, log)
    log("bench: start-up ...")
    result["startup"] = startup_times()
    return result


def _cmc_rows(cfg: BenchConfig, result: dict, log) -> None:
    """With ``cfg.cmc``: CMC's rows into ``result`` and each track row's real-time factor over CMC's (this run)."""
    if cfg.cmc is None:
        return
    result["cmc"] = case_cmc(cfg.cmc, log)
    check_tracking(result["cmc"]["rows"][:1])
    for key in ("gait_track", "gait_track_analysis"):
        g = result.get(key, {})
        if "real_time_factor" in g:  # limbctl's track over CMC's, the same walk, this run
            g["real_time_factor_over_cmc"] = g["real_time_factor"] / result["cmc"]["rows"][0]["real_time_factor"]


def _run_ground(cfg: BenchConfig, cases: list, log) -> dict:
    """:func:`run` with ``cfg.ground_only``: the standing rows (ratios within each model's pair of rows), the
    two ``track --mot`` rows of the walk and, with ``cfg.cmc``, CMC's."""
    log("bench: MyoSuite legs standing ...")
    cases.extend(case_myo_legs_standing(cfg))
    if cfg.fullbody:
        log("bench: MyoSuite full body standing ...")
        cases.extend(case_myo_fullbody_standing(cfg))
    ref: dict[str, float] = {}
    for c in cases:
        if "steps_per_s" in c:
            ref.setdefault(c["unit"], c["steps_per_s"])
            c["ratio_to_limbctl"] = ref[c["unit"]] / c["steps_per_s"]
    result = {"machine": machine(), "task": "issue 19's speed targets only (limbctl bench --ground)", "cases": cases,
              "myo_summary": myo_summary(cases)}
    log("bench: track --mot on the gait2392 walk ...")
    result["gait_track"] = gait_track_row()
    log("bench: track --mot on the gait2392 walk, analysis mode ...")
    result["gait_track_analysis"] = gait_track_row(analysis=True)
    _cmc_rows(cfg, result, log)
    return result


def table(result: dict) -> str:
    """The bench as text tables."""
    m = result["machine"]
    w = max([60] + [len(c["case"]) for c in result["cases"] if "skipped" not in c])
    lines = [f"limbctl bench, {m['date']}, {m['cpu']} ({m['cores']} cores), Python {m['python']}, "
             + ", ".join(f"{k} {v}" for k, v in m["versions"].items() if v),
             f"task: {result['task']}", "",
             f"{'case':<{w}} {'us per':>12} {'real-time':>10} {'steps/s':>10} {'ratio':>8} {'final':>9}",
             f"{'':<{w}} {'sim s':>12} {'factor':>10} {'':>10} {'[1]':>8} {'[deg]':>9}"]
    for c in result["cases"]:
        if "skipped" in c:
            lines.append(f"{c['case']:<{w}} skipped: {c['skipped']}")
            continue
        if "final_deg" in c:
            fin = f"{c['final_deg']:.3f}"
        elif "max_final_error_deg" in c:
            fin = f"+-{c['max_final_error_deg']:.3f}"
        else:
            fin = ""
        lines.append(f"{c['case']:<{w}} {c['wall_per_sim_s'] * 1e6:>12.1f} {c['real_time_factor']:>10.3g} "
                     f"{c['steps_per_s']:>10.3g} {c['ratio_to_limbctl']:>8.1f} {fin:>9}")
    lines.append("ratio: the row's cost per step over limbctl's single limb (euler); "
                 "avatar rows: over limbctl's avatar; MyoSuite rows: over limbctl's law on that model")
    for engine, p in result.get("peer_summary", {}).items():
        text = (f"limbctl single limb vs {engine}: {p['ratio_to_strongest_controller']:.1f}x its strongest "
                f"controller ({p.get('strongest_controller_kind', p['strongest_controller'])})")
        if "ratio_to_floor" in p:
            text += f", {p['ratio_to_floor']:.1f}x its floor (no controller)"
        if "ratio_to_lean_python" in p and p.get("lean_python") != p["strongest_controller"]:
            text += f", {p['ratio_to_lean_python']:.1f}x its lean Python loop"
        lines.append(text)
    for a in result.get("published", []):
        lines.append(f"published, not measured here: {a['case']}, ~{a['real_time_factor']:.0f}x real time")
    av = [c for c in result["cases"] if "overhead_vs_replay_pct" in c]
    if av:
        a = av[0]
        lines.append(f"avatar controller + glue over MuJoCo alone: {a['overhead_vs_replay_pct']:+.0f} % (same "
                     f"trajectory), {a['overhead_vs_bare_hold_pct']:+.0f} % (start pose held), "
                     f"{a['overhead_vs_bare_hold_mid_pct']:+.0f} % (middle pose held)")
    for key, e in result.get("myo_summary", {}).items():
        text = (f"limbctl law on MyoSuite {key}: {e['overhead_pct']:+.0f} % over MuJoCo's bare mj_step (target "
                f"<= {e['overhead_target_pct']:g} %: {'met' if e['meets_overhead_target'] else 'not met'})")
        if "times_faster_than_fastest_tutorial" in e:
            text += f"; {e['times_faster_than_fastest_tutorial']:.1f}x faster than MyoSuite's fastest tutorial loop"
        lines.append(text)
    if "scaling_batch" in result:
        lines += ["", f"{'limbs':>8} {'ns/limb-step':>14} {'limb-steps/s':>14}   (batch, euler, SIMD lanes, one core)"]
        lines += [f"{r['limbs']:>8} {r['ns_per_limb_step']:>14.1f} {r['limb_steps_per_s']:>14.3g}"
                  for r in result["scaling_batch"]]
    if "scaling_dof" in result:
        lines += ["", f"{'DOF':>5} {'us/step':>9} {'MuJoCo alone us':>16} {'overhead':>9} {'us/DOF-step':>12}"]
        lines += [f"{r['dof']:>5} {r['us_per_step']:>9.2f} {r['bare_mj_step_us']:>16.2f} {r['overhead_pct']:>8.0f}% "
                  f"{r['us_per_dof_step']:>12.3f}" for r in result["scaling_dof"]]
    if "scaling_allocation" in result:
        from limbctl.bench.allocation import table_lines

        lines += [""] + table_lines(result["scaling_allocation"])
    if "mocap_track" in result:
        t = result["mocap_track"]
        lines += ["", f"limbctl track, {t['clip_s']:.0f} s synthetic clip at {t['fps']:g} fps ({t['frames']} frames): "
                  f"{t['real_time_factor']:.1f}x real time ({t['wall_s']:.2f} s of tracking); read + retarget + sample "
                  f"{t['read_retarget_sample_s']:.2f} s and compile/load {t['compile_load_s']:.2f} s apart; worst joint "
                  f"RMS {t['worst_rms_error_deg']:.3f} deg, saturated {100 * t['saturated_fraction']:.1f} %"]
    for g in (result[k] for k in ("gait_track", "gait_track_analysis") if k in result):
        if "skipped" in g:
            lines += ["", f"{g['case']}: skipped ({g['skipped']})"]
        else:
            text = (f"{g['case']}: {g['real_time_factor']:.2f}x real time ({g['wall_s']:.3f} s for {g['simulated_s']:.2f} s"
                    f"; with the bare replay {g['run_real_time_factor']:.2f}x); compile/load {g['compile_load_s']:.2f} s "
                    f"and reading the trial {g['prepare_s']:.2f} s apart; fell: {g['fell']}")
            if "real_time_factor_over_cmc" in g:
                text += f"; {g['real_time_factor_over_cmc']:.3g}x CMC's real-time factor"
            lines += ["", text]
    if "control_api" in result:
        from limbctl.bench.control_api import table_lines as control_lines

        lines += [""] + control_lines(result["control_api"])
    if "serve" in result:
        v = result["serve"]
        if "skipped" in v:
            lines += ["", f"limbctl serve: skipped ({v['skipped']})"]
        else:
            pl = v["push_latency_ms"]
            lines += ["", f"limbctl serve in headless Chromium: {v['fps_received']:.1f} frames/s received, "
                      f"{v['bytes_per_frame']:.0f} B per frame, push to first frame showing it {pl['median']:.0f} ms "
                      f"median ({pl['max']:.0f} ms max), server real-time factor {v['server_real_time_factor']:.2f}"]
    if "cmc" in result:
        lines += [""] + cmc_lines(result["cmc"])
    s = result.get("startup")
    if s is None:  # limbctl bench --ground
        return "\n".join(lines)
    lines += ["", f"Numba first-call compile {s['first_call_compile_s']:.2f} s; cached start "
              f"{s['cached_start_s']:.2f} s; `limbctl reproduce` cold start {s['reproduce_cold_start_s']:.2f} s"]
    return "\n".join(lines)
