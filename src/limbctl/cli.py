"""The ``limbctl`` command line.

Every error from bad input is one line on stderr and a non-zero exit (2);
no output file is left half-written.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from typing import Sequence

from limbctl.errors import LimbctlError, SimulationDiverged


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line, without the usage block."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def _finite(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return x


def _positive(text: str) -> float:
    x = _finite(text)
    if not x > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return x


def _nonnegative(text: str) -> float:
    x = _finite(text)
    if not x >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return x


def _enum_type(enum_cls, by_name: bool = False):
    choices = [m.name.lower() if by_name else m.value for m in enum_cls]

    def parse(text: str):
        key = text.strip().lower()
        for m in enum_cls:
            if (m.name.lower() if by_name else m.value) == key:
                return m
        raise argparse.ArgumentTypeError(f"invalid choice {text!r} (choose from {', '.join(choices)})")

    parse.__name__ = enum_cls.__name__
    return parse, choices


def _add_linearization_flag(p: argparse.ArgumentParser, raised_by: str) -> None:
    from limbctl.controller import Linearization

    lin_t, lin_c = _enum_type(Linearization)
    p.add_argument("--linearization", type=lin_t, default=Linearization.MEASURED, metavar="|".join(lin_c),
                   help="where the muscles are inverted: measured = the measured state, exact feedback "
                        "linearization (the paper; cancels the muscles' own stiffness and damping); planned = "
                        f"the reference state, so deviations meet the muscles' impedance, which {raised_by} "
                        "(default measured)")


def _add_task_flags(p: argparse.ArgumentParser) -> None:
    from limbctl.controller import Allocation
    from limbctl.experiments.elbow_extension import DEFAULT_WN
    from limbctl.limb import GravityPlane, InertiaModel
    from limbctl.muscle import CurveSet

    plane_t, plane_c = _enum_type(GravityPlane)
    alloc_t, alloc_c = _enum_type(Allocation, by_name=True)
    curve_t, curve_c = _enum_type(CurveSet, by_name=True)
    inert_t, inert_c = _enum_type(InertiaModel)
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--duration", type=_positive, default=1.0, metavar="S",
                   help="simulated time [s] (default 1.0)")
    p.add_argument("--dt", type=_positive, default=1e-3, metavar="S",
                   help="control period [s]; excitations are held over it (default 0.001)")
    p.add_argument("--wn", type=_positive, default=None, metavar="RAD_S",
                   help=f"closed-loop natural frequency [rad/s]: PID poles all at -wn, "
                        f"and the bandwidth of the smoothed step (default {DEFAULT_WN:g})")
    p.add_argument("--gravity", type=plane_t, default=GravityPlane.HORIZONTAL, metavar="|".join(plane_c),
                   help="movement plane: horizontal (no gravity torque) or vertical with the upper arm "
                        "hanging (default horizontal)")
    p.add_argument("--allocation", type=alloc_t, default=Allocation.SELECT, metavar="|".join(alloc_c),
                   help="torque to muscles: select = pulling muscle only, solved exactly (Bonnet 2009); "
                        "pinv = the paper's eq. 5 pseudo-inverse, clipped (default select)")
    _add_linearization_flag(p, "--cocontraction and --stiffness raise")
    p.add_argument("--curves", type=curve_t, default=None, metavar="|".join(curve_c),
                   help="Hill curves: thelen (Thelen 2003) or degroote (De Groote 2016) (default thelen)")
    p.add_argument("--inertia", type=inert_t, default=None, metavar="|".join(inert_c),
                   help="table = Table 1's 0.013 kg m^2 as the joint inertia (as eq. 2 uses it); "
                        "parallel-axis = 0.013 + m l_c^2 = 0.054 kg m^2 (default table)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="limbctl",
        description="Muscle-driven limb control: Hill-type antagonist muscles under a feedback-"
                    "linearizing PID (Cruz Ruiz, Pontonnier & Dumont 2014). Angles are in degrees.",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    rp = sub.add_parser(
        "reproduce", help="the paper's elbow extension, 97 -> 41 deg (Figs. 1-2)",
        description="Run the paper's task (97 -> 41 deg, Table 1) and write elbow_extension.csv/.npz, "
                    "fig1_position.png, fig2_excitations.png and summary.json into --out.",
    )
    _add_task_flags(rp)

    sp = sub.add_parser(
        "simulate", help="any single-joint point-to-point task",
        description="Simulate the Table 1 elbow from --start-deg to --target-deg and write the same "
                    "outputs as `reproduce`.",
    )
    sp.add_argument("--start-deg", type=_finite, required=True, metavar="A",
                    help="initial elbow flexion [deg], within the joint range 0..150")
    sp.add_argument("--target-deg", type=_finite, required=True, metavar="B",
                    help="target elbow flexion [deg], within the joint range 0..150")
    sp.add_argument("--kp", type=_positive, default=None, metavar="1/S2",
                    help="proportional gain [1/s^2] (with --kd, --ki; instead of --wn)")
    sp.add_argument("--kd", type=_positive, default=None, metavar="1/S", help="derivative gain [1/s]")
    sp.add_argument("--ki", type=_nonnegative, default=None, metavar="1/S3", help="integral gain [1/s^3]")
    sp.add_argument("--reference", default="smooth", choices=["smooth", "step"],
                    help="smooth = the step shaped by wn^3/(s+wn)^3 (no overshoot); step = the raw step "
                         "(default smooth; --duration-move and --reference-csv override it)")
    sp.add_argument("--duration-move", type=_positive, default=None, metavar="S",
                    help="track a minimum-jerk trajectory to the target with this movement time [s], velocity "
                         "and acceleration fed forward; summary.json and fig2 then mark the agonist/antagonist "
                         "bursts")
    sp.add_argument("--reference-csv", default=None, metavar="FILE",
                    help="track a reference trajectory from a CSV with columns t_s [s], q_deg [deg] "
                         "(optional qdot_deg_s [deg/s], qddot_deg_s2 [deg/s^2])")
    imp = sp.add_mutually_exclusive_group()
    imp.add_argument("--stiffness", type=_finite, default=None, metavar="N_M_RAD",
                     help="target joint stiffness [N m/rad], reached by co-contraction along the allocation's "
                          "null space; where it cannot be reached, summary.json reports it")
    imp.add_argument("--cocontraction", type=_finite, default=None, metavar="C",
                     help="co-contraction level [-] in [0, 1]: activation of the less active muscle; the net "
                          "torque is unchanged")
    sp.add_argument("--short-range-stiffness", type=_nonnegative, default=0.0, metavar="GAMMA",
                    help="short-range stiffness of both muscles [-] (Cui et al. 2008: 23.4; default 0, the paper's "
                         "eq. 1); without it co-contraction cannot stiffen the Table 1 joint")
    sp.add_argument("--perturb", default=None, metavar="SPEC",
                    help="external torques on the elbow, ';'-separated: pulse:T0:DURATION:TORQUE or "
                         "step:T0:TORQUE (T0, DURATION [s], TORQUE [N m]); summary.json gives the max deviation "
                         "[deg] and the recovery time [s]")
    _add_task_flags(sp)
    ap = sub.add_parser(
        "animate", help="an avatar motion: BVH, video, joint data and figures",
        description="Drive the shipped humanoid (25 hinge DOFs, a Hill antagonist pair on each) through a "
                    "motion file's key poses and write motion.bvh, motion.mp4 (or .gif), joints.npz, "
                    "tracking.png, excitations.png and summary.json into --out.",
    )
    ap.add_argument("--motion", default="wave", metavar="NAME|FILE",
                    help="a shipped motion (wave, throw, star) or a motion TOML file (default wave)")
    ap.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    ap.add_argument("--duration", type=_positive, default=None, metavar="S",
                    help="simulated time [s] (default: one pass through the motion's poses)")
    ap.add_argument("--fps", type=int, default=30, metavar="N", help="frames per second of the BVH and video [1/s] "
                    "(default 30)")
    ap.add_argument("--dt", type=_positive, default=1e-3, metavar="S", help="control period [s] (default 0.001)")
    ap.add_argument("--wn", type=_positive, default=20.0, metavar="RAD_S",
                    help="natural frequency of every joint's error dynamics [rad/s] (default 20)")
    ap.add_argument("--height", type=_positive, default=1.75, metavar="M", help="body height [m] (default 1.75)")
    ap.add_argument("--mass", type=_positive, default=73.0, metavar="KG", help="body mass [kg] (default 73)")
    ap.add_argument("--perturb", default=None, metavar="SPEC",
                    help="';'-separated: push:BODY:T0:DURATION:FX,FY,FZ (a force [N] in the world frame on a body, "
                         "e.g. push:hand_r:1.2:0.1:0,30,0), pulse:T0:DURATION:JOINT=TORQUE or step:T0:JOINT=TORQUE "
                         "[s, N m]; summary.json gives the max deviation [deg] and recovery time [s]")
    ap.add_argument("--short-range-stiffness", type=_nonnegative, default=0.0, metavar="GAMMA",
                    help="short-range stiffness of every muscle [-] (Cui et al. 2008: 23.4; default 0, the paper's "
                         "model); a motion's per-pose joint stiffness [N m/rad] needs it")
    _add_linearization_flag(ap, "a motion's per-pose stiffness and --short-range-stiffness raise")
    ap.add_argument("--no-video", action="store_true", help="skip the rendered video")
    ap.add_argument("--html", action="store_true", help="also write motion.html: a self-contained three.js replay")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    xp = sub.add_parser(
        "experiment", help="studies beyond the paper: velocity (triphasic bursts), osu2004 (noise vs co-contraction)",
        description="velocity: minimum-jerk extensions of 0.3-0.6 s and their agonist/antagonist bursts. "
                    "osu2004: a Monte Carlo over co-contraction levels x seeds with signal-dependent excitation "
                    "noise, after Osu et al. 2004: endpoint SD and metabolic cost vs co-contraction, for muscle "
                    "commands planned along the movement (the muscles' impedance acts) and for the paper's "
                    "feedback linearization (which cancels it).")
    xp.add_argument("name", choices=["velocity", "osu2004"], help="which study")
    xp.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    xp.add_argument("--trials", type=int, default=50, metavar="N", help="osu2004: trials per co-contraction level and "
                    "controller (default 50)")
    xp.add_argument("--seed", type=int, default=2004, help="osu2004: root seed; each trial gets its own (default 2004)")
    xp.add_argument("--noise", type=_positive, default=0.2, metavar="C",
                    help="osu2004: excitation noise SD per unit excitation [-] (default 0.2)")
    xp.add_argument("--wn", type=_positive, default=0.5, metavar="RAD_S",
                    help="osu2004: feedback natural frequency [rad/s] (default 0.5: slow next to the 0.5 s move, "
                         "so the muscles' commands and impedance set the endpoint)")
    xp.add_argument("--dask-scheduler", default=None, metavar="ADDRESS",
                    help="osu2004: run the trials on an existing Dask cluster (e.g. tcp://10.0.0.5:8786) instead of "
                         "local processes; results are identical seed for seed")
    xp.add_argument("--quiet", action="store_true", help="print nothing but errors")

    sub.add_parser(
        "precompile", help="compile the Numba kernels ahead (a fresh install's first run; later runs load them)",
        description="Compile and cache every Numba kernel the demo's commands use, with a progress line per "
                    "step. Otherwise each compiles on its first call (seconds on a fresh install).")
    bp = sub.add_parser(
        "bench", help="speed vs MuJoCo and OpenSim on the same task, in one process",
        description="Time limbctl (one limb, a batch, the avatar) against MuJoCo's native muscles and "
                    "OpenSim's Thelen2003Muscle on the paper's task (97 -> 41 deg, 1 s at 1 kHz), plus scaling "
                    "with batch size and DOF count and Numba's compile and start-up times. Peers need "
                    "`pip install -e '.[bench]'`.")
    bp.add_argument("--quick", action="store_true", help="small sizes and few repeats (a smoke run, ~20 s)")
    bp.add_argument("--json", metavar="FILE", default=None, help="also write the results as JSON to FILE")
    bp.add_argument("--seed", type=int, default=0, help="seed of the batch's random targets and masses (default 0)")
    __import__("limbctl.serve.command").serve.command.add_parser(sub)
    return parser


def _experiment(args) -> int:
    from limbctl.io import OutputSet, check_out_dir, json_text

    check_out_dir(args.out)
    if args.name == "velocity":
        from limbctl.experiments import desired_velocity as dv

        results = dv.run(dv.config())
        summary = dv.summary(results)
        with OutputSet(args.out) as out:
            dv.plot(results, out)
            out.write_text("summary.json", json_text(summary))
        if not args.quiet:
            for T, s in summary.items():
                b = s["bursts"]
                print(f"move {T} s: triphasic={b['triphasic']}, agonist bursts "
                      f"{[(round(x['onset_s'], 3), round(x['offset_s'], 3)) for x in b['agonist_bursts']]}, "
                      f"antagonist {[(round(x['onset_s'], 3), round(x['offset_s'], 3)) for x in b['antagonist_bursts']]}")
        return 0
    from limbctl.experiments import osu2004
    from limbctl.sweep import Backend

    cfg = osu2004.config(trials=args.trials, seed=args.seed, noise=args.noise, wn=args.wn)
    backend = Backend.DASK if args.dask_scheduler else Backend.PROCESSES
    result = osu2004.run(cfg, backend, args.dask_scheduler, progress=not args.quiet)
    with OutputSet(args.out) as out:
        osu2004.plot(result, out)
        out.write_text("summary.json", json_text(osu2004.summary(result)))
        import numpy as np

        with open(out.path("osu2004.npz"), "wb") as fh:
            np.savez_compressed(fh, **osu2004.flat(result))
    if not args.quiet:
        for lin in result["linearizations"]:
            r = result[lin]
            print(f"linearization {lin}:")
            print(f"{'co-contraction':>15} {'endpoint SD deg':>16} {'95 % CI':>22} {'SD ratio (paired CI)':>24} "
                  f"{'cost':>8} {'K N m/rad':>10}")
            for i, c in enumerate(result["levels"]):
                lo, hi = r["endpoint_sd_ci95_deg"][i]
                rlo, rhi = r["endpoint_sd_ratio_ci95"][i]
                ratio = f"{r['endpoint_sd_ratio'][i]:.2f} [{rlo:.2f}, {rhi:.2f}]"
                print(f"{c:>15.3f} {r['endpoint_sd_deg'][i]:>16.5f} {f'[{lo:.5f}, {hi:.5f}]':>22} {ratio:>24} "
                      f"{r['cost_sum_sq_activation'][i]:>8.4f} {r['stiffness_N_m_rad'][i]:>10.1f}")
    return 0


def _bench(args) -> int:
    import numpy as np

    from limbctl import bench
    from limbctl.io import atomic_write_text, check_out_dir, json_text

    if args.json:
        check_out_dir(os.path.dirname(os.path.abspath(args.json)))
    cfg = bench.BenchConfig.quick() if args.quick else bench.BenchConfig()
    result = bench.run(cfg, np.random.default_rng(args.seed), log=lambda m: print(m, file=sys.stderr))
    print(bench.table(result))
    if args.json:
        atomic_write_text(args.json, json_text(result))
    return 0


def _animate(args) -> int:
    from limbctl.experiments import avatar_motion as am
    from limbctl.io import OutputSet, check_out_dir
    from limbctl.models.avatar import AvatarParams

    AvatarParams(height=args.height, mass=args.mass)  # validate before simulating
    perts = ()
    if args.perturb:
        from limbctl.perturbations import parse

        horizon = args.duration if args.duration is not None else am.build(am.config(motion=args.motion))[2] \
            .one_pass_duration()
        perts = parse(args.perturb, horizon)
    cfg = am.config(motion=args.motion, duration=args.duration, fps=args.fps, dt=args.dt, wn=args.wn,
                    height=args.height, mass=args.mass, perturbations=perts,
                    short_range_stiffness=args.short_range_stiffness, linearization=args.linearization)
    check_out_dir(args.out)
    result, plant, motion = am.run(cfg, progress=not args.quiet)
    summary = am.summarize(result, cfg)
    log = (lambda msg: None) if args.quiet else (lambda msg: print(msg))
    with OutputSet(args.out) as out:
        am.write_outputs(result, plant, summary, cfg, out, video=not args.no_video, log=log,
                         progress=not args.quiet)
        if args.html:
            from limbctl.io import html

            out.write_text("motion.html", html.avatar_replay_html(result, plant, cfg.fps))
    if not args.quiet:
        print(am.summary_table(summary))
        _print_warnings(summary)
        print(f"wrote {args.out}/")
    return 0


def _task_config(args, start_deg: float, target_deg: float):
    from limbctl.controller import PIDGains
    from limbctl.experiments import elbow_extension as ex
    from limbctl.targets import ReferenceMode

    kw = {}
    for name in ("curves", "inertia"):
        if getattr(args, name) is not None:
            kw[name] = getattr(args, name)
    gains_given = [getattr(args, k, None) is not None for k in ("kp", "kd", "ki")]
    if any(gains_given):
        if not all(gains_given):
            raise LimbctlError("--kp, --kd and --ki must be given together")
        kw["gains"] = PIDGains(args.kp, args.kd, args.ki)  # --wn then sets only the smoothed step's bandwidth
    if args.wn is not None:
        kw["wn"] = args.wn
    if getattr(args, "reference", None) is not None:
        kw["reference"] = ReferenceMode(args.reference)
    if getattr(args, "duration_move", None) is not None:
        kw["reference"] = ReferenceMode.MINJERK
        kw["move_duration"] = args.duration_move
    if getattr(args, "reference_csv", None):
        kw["reference_csv"] = args.reference_csv
    if getattr(args, "stiffness", None) is not None:
        if args.stiffness < 0:
            raise LimbctlError(f"--stiffness must be >= 0 N m/rad, got {args.stiffness:g}")
        kw["stiffness"] = args.stiffness
    if getattr(args, "cocontraction", None) is not None:
        if not 0 <= args.cocontraction <= 1:
            raise LimbctlError(f"--cocontraction must be within [0, 1], got {args.cocontraction:g}")
        kw["cocontraction"] = args.cocontraction
    if getattr(args, "short_range_stiffness", 0.0):
        kw["short_range_stiffness"] = args.short_range_stiffness
    if getattr(args, "perturb", None):
        from limbctl.perturbations import Kind, parse

        perts = parse(args.perturb, args.duration)
        if any(p.kind is Kind.PUSH for p in perts):
            raise LimbctlError("--perturb: push applies to avatar bodies (limbctl animate); the elbow takes pulse or step")
        kw["perturbations"] = perts
    return ex.config(start_deg=start_deg, target_deg=target_deg, duration=args.duration, dt=args.dt,
                     plane=args.gravity, allocation=args.allocation, linearization=args.linearization, **kw)


def _print_warnings(summary: dict) -> None:
    """A run's warnings (target not reached, joint out of range), one line each, also in summary.json."""
    for w in summary.get("warnings", []):
        print(f"warning: {w}")


def _run_task(args, start_deg: float, target_deg: float) -> int:
    from limbctl.experiments import elbow_extension as ex
    from limbctl.io import OutputSet, check_out_dir

    cfg = _task_config(args, start_deg, target_deg)
    check_out_dir(args.out)  # fail early, before simulating; create nothing yet
    result = ex.run(cfg, progress=not args.quiet)
    summary = ex.summarize(result)
    with OutputSet(args.out) as out:
        ex.write_outputs(result, summary, out)
    if not args.quiet:
        print(ex.summary_table(summary))
        _print_warnings(summary)
        print(f"wrote {args.out}/: elbow_extension.csv, elbow_extension.npz, fig1_position.png, "
              "fig2_excitations.png, summary.json")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    # MuJoCo picks its OpenGL backend at import: this command renders offscreen only
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "reproduce":
            return _run_task(args, 97.0, 41.0)
        if args.command == "simulate":
            return _run_task(args, args.start_deg, args.target_deg)
        if args.command == "animate":
            return _animate(args)
        if args.command == "bench":
            return _bench(args)
        if args.command == "precompile":
            from limbctl.kernels import precompile

            precompile(log=lambda m: print(m, flush=True))
            return 0
        if args.command == "experiment":
            return _experiment(args)
        if args.command == "serve":
            return __import__("limbctl.serve.command").serve.command.run(args)
    except (LimbctlError, SimulationDiverged) as exc:
        print(f"limbctl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
