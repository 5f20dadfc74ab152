"""The ``limbctl`` command line.

Every error from bad input is one line on stderr naming the flag and the value,
and exit status 2; Ctrl-C is one line and exit status 130. No output file is
left half-written, and an output folder never mixes files of two runs.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import replace
from typing import Sequence

from limbctl import interrupts
from limbctl.cli import flags
from limbctl.errors import LimbctlError, SimulationDiverged, warnings_held


MYO_MODEL_NAMES = ("elbow_1dof6muscles", "elbow_2dof6muscles", "finger", "arm", "legs", "torso", "fullbody")
"""The short names of :data:`limbctl.plants.mujoco_model.MYO_MODELS`, for ``--help`` without importing
MuJoCo (``tests/test_models_myo.py`` holds them equal)."""

OUTPUT_SETS = {
    "elbow": frozenset({"elbow_extension.csv", "elbow_extension.npz", "fig1_position.png", "fig2_excitations.png",
                        "summary.json"}),
    "animate": frozenset({"motion.bvh", "motion.mp4", "motion.gif", "joints.npz", "tracking.png", "excitations.png",
                          "summary.json", "motion.html"}),
    "velocity": frozenset({"velocity_bursts.png", "summary.json"}),
    "osu2004": frozenset({"osu2004.png", "osu2004.npz", "summary.json"}),
}
"""Every file each command's output set can hold. A member left in ``--out`` by an earlier
run and not written this time (``motion.mp4`` under ``--no-video``) is removed on commit."""


def _add_linearization_flag(p: argparse.ArgumentParser, raised_by: str) -> None:
    from limbctl.control.controller import Linearization

    lin_t, lin_c = flags.enum_type(Linearization)
    p.add_argument("--linearization", type=lin_t, default=Linearization.MEASURED, metavar="|".join(lin_c),
                   help="where the muscles are inverted: measured = the measured state, exact feedback "
                        "linearization (the paper; cancels the muscles' own stiffness and damping); planned = "
                        f"the reference state, so deviations meet the muscles' impedance, which {raised_by} "
                        "(default measured)")


def _add_task_flags(p: argparse.ArgumentParser) -> None:
    from limbctl.control.controller import Allocation
    from limbctl.experiments.elbow_extension import DEFAULT_WN
    from limbctl.plants.limb import GravityPlane, InertiaModel
    from limbctl.plants.muscle import CurveSet

    plane_t, plane_c = flags.enum_type(GravityPlane)
    alloc_t, alloc_c = flags.enum_type(Allocation, by_name=True)
    curve_t, curve_c = flags.enum_type(CurveSet, by_name=True)
    inert_t, inert_c = flags.enum_type(InertiaModel)
    p.add_argument("--out", required=True, type=flags.path("directory"), metavar="DIR",
                   help=f"output directory (created if missing); {_STALE_HELP}")
    p.add_argument("--duration", type=flags.positive, default=1.0, metavar="S",
                   help="simulated time [s], rounded to whole control periods (default 1.0)")
    p.add_argument("--dt", type=flags.positive, default=1e-3, metavar="S",
                   help="control period [s]; excitations are held over it (default 0.001)")
    p.add_argument("--wn", type=flags.within(*flags.WN_RANGE_RAD_S, "rad/s"), default=None, metavar="RAD_S",
                   help=f"closed-loop natural frequency [rad/s] in [{flags.WN_RANGE_RAD_S[0]:g}, "
                        f"{flags.WN_RANGE_RAD_S[1]:g}]: "
                        f"PID poles all at -wn, and the bandwidth of the smoothed step; with --kp/--kd/--ki (simulate) "
                        f"only the latter (default {DEFAULT_WN:g})")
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


_STALE_HELP = "files an earlier run of this command left there and this run does not write are removed"


def _build_parser() -> argparse.ArgumentParser:
    from limbctl import __version__
    from limbctl.models.avatar import HEIGHT_RANGE_M, MASS_RANGE_KG

    parser = flags.Parser(
        prog="limbctl",
        description="Muscle-driven limb control: Hill-type antagonist muscles under a feedback-"
                    "linearizing PID (Cruz Ruiz, Pontonnier & Dumont 2014). Angles are in degrees. "
                    "`limbctl COMMAND --help` gives every flag with units; `limbctl model` lists a model's "
                    "joints, ranges, muscles and bodies.",
        epilog="Bad input: one line on stderr, exit status 2, nothing written. Ctrl-C: one line, exit status 130, "
               "nothing written.",
    )
    parser.add_argument("--version", action="version", version=f"limbctl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=flags.Parser)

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
    sp.add_argument("--start-deg", type=flags.finite, default=None, metavar="A",
                    help="initial elbow flexion [deg], within the joint range 0..150 (required unless --reference-csv)")
    sp.add_argument("--target-deg", type=flags.finite, default=None, metavar="B",
                    help="target elbow flexion [deg], within the joint range 0..150 (required unless --reference-csv)")
    sp.add_argument("--kp", type=flags.positive, default=None, metavar="1/S2",
                    help="proportional gain [1/s^2] (with --kd, --ki; instead of --wn)")
    sp.add_argument("--kd", type=flags.positive, default=None, metavar="1/S", help="derivative gain [1/s]")
    sp.add_argument("--ki", type=flags.nonnegative, default=None, metavar="1/S3", help="integral gain [1/s^3]")
    sp.add_argument("--reference", default=None, choices=["smooth", "step"],
                    help="smooth = the step shaped by wn^3/(s+wn)^3 (no overshoot); step = the raw step "
                         "(default smooth; refused with --duration-move or --reference-csv, which set their own)")
    sp.add_argument("--duration-move", type=flags.positive, default=None, metavar="S",
                    help="track a minimum-jerk trajectory to the target with this movement time [s], velocity "
                         "and acceleration fed forward; summary.json and fig2 then mark the agonist/antagonist "
                         "bursts")
    sp.add_argument("--reference-csv", default=None, metavar="FILE",
                    help="track a reference trajectory from a CSV with columns t_s [s], q_deg [deg] "
                         "(optional qdot_deg_s [deg/s], qddot_deg_s2 [deg/s^2]); the limb starts at its first angle "
                         "and its last is the target, so --start-deg, --target-deg, --duration-move and --reference "
                         "are refused with it")
    imp = sp.add_mutually_exclusive_group()
    imp.add_argument("--stiffness", type=flags.finite, default=None, metavar="N_M_RAD",
                     help="target joint stiffness [N m/rad], reached by co-contraction along the allocation's "
                          "null space; where it cannot be reached, the run says so (and summary.json)")
    imp.add_argument("--cocontraction", type=flags.finite, default=None, metavar="C",
                     help="co-contraction level [-] in [0, 1]: activation of the less active muscle; the net "
                          "torque is unchanged. At most the level at which the muscle holding the start pose "
                          "reaches full activation (the error says how much that is)")
    sp.add_argument("--short-range-stiffness", type=flags.nonnegative, default=0.0, metavar="GAMMA",
                    help="short-range stiffness of both muscles [-] (Cui et al. 2008: 23.4; default 0, the paper's "
                         "eq. 1); without it co-contraction cannot stiffen the Table 1 joint")
    sp.add_argument("--perturb", default=None, metavar="SPEC",
                    help="external torques on the elbow, ';'-separated: pulse:T0:DURATION:TORQUE or "
                         "step:T0:TORQUE (T0, DURATION [s], TORQUE [N m]); the run prints, and summary.json gives, "
                         "the max deviation [deg] and the recovery time [s]")
    _add_task_flags(sp)
    ap = sub.add_parser(
        "animate", help="an avatar motion: BVH, video, joint data and figures",
        description="Drive the shipped humanoid (25 hinge DOFs, a Hill antagonist pair on each) through a "
                    "motion file's key poses and write motion.bvh, motion.mp4 (or .gif), joints.npz, "
                    "tracking.png, excitations.png and summary.json into --out.",
    )
    ap.add_argument("--model", default=None, metavar="FILE.xml|myo:NAME",
                    help="drive this MuJoCo model's muscles instead of the avatar: an MJCF file whose actuators are "
                         "muscles, or a MyoSuite model (" + ", ".join("myo:" + k for k in MYO_MODEL_NAMES)
                         + "; `pip install 'limbctl[myo]'`); the motion names its joints (`limbctl model MODEL`). "
                         "myo:legs and myo:fullbody stand on a free root (the run "
                         "fails when it falls). Writes joints.npz, tracking.png, muscles.png, motion.mp4 and "
                         "summary.json")
    ap.add_argument("--motion", default=None, metavar="NAME|FILE",
                    help="a shipped motion (wave, throw, star; with --model: myo_elbow, myo_arm) or a motion TOML file, "
                         "given as a path (it contains '/' or ends in .toml; a shipped name wins over a file of that "
                         "name). Its times are rounded to whole control periods (default wave; required with --model)")
    ap.add_argument("--out", required=True, type=flags.path("directory"), metavar="DIR",
                    help=f"output directory (created if missing); {_STALE_HELP} (e.g. motion.mp4 under --no-video)")
    ap.add_argument("--duration", type=flags.positive, default=None, metavar="S",
                    help="simulated time [s], rounded to whole control periods (default: one pass through the "
                         "motion's poses)")
    ap.add_argument("--fps", type=flags.int_within(1, 1000), default=30, metavar="N",
                    help="frames per second of the BVH and video [1/s] (default 30)")
    ap.add_argument("--dt", type=flags.positive, default=None, metavar="S",
                    help="control period [s] (default 0.001; with --model the model's timestep, of which it must be "
                         "a whole multiple)")
    ap.add_argument("--wn", type=flags.within(*flags.WN_RANGE_RAD_S, "rad/s"), default=20.0, metavar="RAD_S",
                    help=f"natural frequency of every joint's error dynamics [rad/s] in [{flags.WN_RANGE_RAD_S[0]:g}, "
                         f"{flags.WN_RANGE_RAD_S[1]:g}] (default 20)")
    ap.add_argument("--height", type=flags.within(*HEIGHT_RANGE_M, "m"), default=1.75, metavar="M",
                    help=f"body height [m] in [{HEIGHT_RANGE_M[0]:g}, {HEIGHT_RANGE_M[1]:g}] (default 1.75)")
    ap.add_argument("--mass", type=flags.within(*MASS_RANGE_KG, "kg"), default=73.0, metavar="KG",
                    help=f"body mass [kg] in [{MASS_RANGE_KG[0]:g}, {MASS_RANGE_KG[1]:g}] (default 73)")
    ap.add_argument("--perturb", default=None, metavar="SPEC",
                    help="';'-separated: push:BODY:T0:DURATION:FX,FY,FZ (a force [N] in the world frame on a body, "
                         "e.g. push:hand_r:1.2:0.1:0,30,0), pulse:T0:DURATION:JOINT=TORQUE or step:T0:JOINT=TORQUE "
                         "[s, N m]; `limbctl model` lists the bodies and joints; the run prints, and summary.json "
                         "gives, the max deviation [deg] and recovery time [s]")
    ap.add_argument("--short-range-stiffness", type=flags.nonnegative, default=0.0, metavar="GAMMA",
                    help="short-range stiffness of every muscle [-] (Cui et al. 2008: 23.4; default 0, the paper's "
                         "model); a motion's per-pose joint stiffness [N m/rad] needs it")
    _add_linearization_flag(ap, "a motion's per-pose stiffness and --short-range-stiffness raise")
    ap.add_argument("--root", choices=["fixed", "physics"], default=None,
                    help="the avatar's pelvis: fixed (default) welded to the world; physics on a free joint, standing "
                         "on the floor through its feet's contacts under the ground law, residuals off (the contact "
                         "forces and the muscles in one allocation per period; nothing but the contacts moves the "
                         "root). A fall (the pelvis 25 cm below or 45 deg from its start pose) ends the run: the "
                         "run up to it is written, the time printed, and the exit status is 2")
    ap.add_argument("--contact-constraint", choices=["none", "soft"], default=None,
                    help="with --root physics: the stance feet's contact acceleration as rows of the allocation "
                         "(soft: MuJoCo's soft contact, J qdd + f/D = aref per loaded pyramid edge; the root's "
                         "acceleration gives first, then the joints', the foot last); none: the joints' "
                         "accelerations prescribed, the root's alone gives way (default none)")
    ap.add_argument("--balance-task", choices=["none", "com"], default=None,
                    help="with --contact-constraint soft: com adds the centre of mass's horizontal acceleration "
                         "(a PD toward the reference posture's, at 3 rad/s, its ZMP held 2 cm inside the stance "
                         "contacts) and the centroidal angular momentum's rate toward the reference motion's momentum "
                         "(10/s) as rows of the allocation, above "
                         "the joints' posture; none: the posture alone (default none)")
    ap.add_argument("--no-video", action="store_true", help="skip the rendered video")
    ap.add_argument("--html", action="store_true", help="also write motion.html: a self-contained three.js replay")
    ap.add_argument("--quiet", action="store_true", help="print nothing but errors")
    from limbctl.cli import track

    track.add_parser(sub)  # limbctl track
    xp = sub.add_parser(
        "experiment", help="studies beyond the paper: velocity (triphasic bursts), osu2004 (noise vs co-contraction)",
        description="velocity: minimum-jerk extensions of 0.3-0.6 s and their agonist/antagonist bursts. "
                    "osu2004: a Monte Carlo over co-contraction levels x seeds with signal-dependent excitation "
                    "noise, after Osu et al. 2004: endpoint SD and metabolic cost vs co-contraction, for muscle "
                    "commands planned along the movement (the muscles' impedance acts) and for the paper's "
                    "feedback linearization (which cancels it).")
    xp.add_argument("name", choices=["velocity", "osu2004"], help="which study")
    xp.add_argument("--out", required=True, type=flags.path("directory"), metavar="DIR",
                    help="output directory (created if missing)")
    xp.add_argument("--trials", type=flags.int_within(3), default=50, metavar="N",
                    help="osu2004: trials per co-contraction level and controller, >= 3 (default 50)")
    xp.add_argument("--seed", type=flags.seed, default=2004, metavar="N",
                    help="osu2004: root seed, a non-negative integer; each trial gets its own (default 2004)")
    xp.add_argument("--noise", type=flags.positive, default=0.2, metavar="C",
                    help="osu2004: excitation noise SD per unit excitation [-], at most 1 (default 0.2)")
    xp.add_argument("--wn", type=flags.within(*flags.WN_RANGE_RAD_S, "rad/s"), default=0.5, metavar="RAD_S",
                    help="osu2004: feedback natural frequency [rad/s] (default 0.5: slow next to the 0.5 s move, "
                         "so the muscles' commands and impedance set the endpoint)")
    xp.add_argument("--dask-scheduler", default=None, metavar="ADDRESS",
                    help="osu2004: run the trials on an existing Dask cluster (e.g. tcp://10.0.0.5:8786) instead of "
                         "local processes; results are identical seed for seed")
    xp.add_argument("--quiet", action="store_true", help="print nothing but errors")

    pp = sub.add_parser(
        "precompile", help="compile the Numba kernels ahead (a fresh install's first run; later runs load them)",
        description="Compile and cache every Numba kernel the commands use (bench warms up its own), with a "
                    "progress line per step. Otherwise each compiles on its first call (up to minutes on a fresh "
                    "install).")
    pp.add_argument("--serial", action="store_true",
                    help="every step in this one process, one after another (default: the law on MuJoCo's muscles "
                         "in a second process beside the others, then every step again from the cache in a fresh "
                         "process: about half the wall-clock time on two cores)")
    bp = sub.add_parser(
        "bench", help="speed vs MuJoCo and OpenSim on the same task, in one process",
        description="Time limbctl (one limb, a batch, the avatar) against MuJoCo's native muscles and "
                    "OpenSim's Thelen2003Muscle on the paper's task (97 -> 41 deg, 1 s at 1 kHz), plus scaling "
                    "with batch size and DOF count and Numba's compile and start-up times; and limbctl's law on MyoSuite's "
                    "elbow and arm against MuJoCo's bare step and MyoSuite's own tutorial loops (inverse-dynamics QP, "
                    "CMC). Peers need `pip install -e '.[bench]'`.")
    bp.add_argument("--quick", action="store_true", help="small sizes and few repeats (a smoke run, ~20 s)")
    bp.add_argument("--fullbody", action="store_true",
                    help="also the law with contacts on myo:fullbody standing against bare mj_step (minutes)")
    bp.add_argument("--ground", action="store_true",
                    help="only the rows of issue 19's speed targets: the law with contacts on myo:legs standing "
                         "(and myo:fullbody with --fullbody) against bare mj_step, track --mot on OpenSim's walk "
                         "(real-time factor), and CMC with --cmc (about a minute with Numba's cache warm, without "
                         "--fullbody and --cmc)")
    bp.add_argument("--json", metavar="FILE", type=flags.path("file"), default=None,
                    help="also write the results as JSON to FILE (checked before the bench runs)")
    bp.add_argument("--seed", type=flags.seed, default=0, metavar="N",
                    help="seed of the batch's random targets and masses, a non-negative integer (default 0)")
    bp.add_argument("--cmc", metavar="DIR", type=flags.path("directory"), default=None,
                    help="also run OpenSim's CMC on its Gait2392 walk (0.5-2.0 s, as its own setup file says; "
                         "about 10 minutes on one core) and its forward floor: DIR is opensim-models' "
                         "Pipelines/Gait2392_Simbody (git clone https://github.com/opensim-org/opensim-models). "
                         "Rows: wall time, real-time factor, RMS position errors [deg, cm] and residuals [N, N m] "
                         "beside OpenSim's reference results")

    mp = sub.add_parser(
        "model", help="list a model's joints (ranges), muscles and bodies, for motion files and --perturb",
        description="Print a model's joints with their ranges (deg for hinges, m for slides; the names and limits a "
                    "motion file's poses use), its muscles, and its bodies (the BODY of --perturb push:BODY:...). "
                    "Nothing is simulated or written.")
    mp.add_argument("name", nargs="?", default="avatar", metavar="avatar|elbow|FILE.xml|myo:NAME",
                    help="avatar (limbctl animate; default), elbow (reproduce, simulate), or a MuJoCo muscle model "
                         "(animate --model: an MJCF file or " + ", ".join("myo:" + k for k in MYO_MODEL_NAMES)
                         + "): its joints with their roles, muscles and bodies, and one line when a free root has "
                         "no floor or no contacts")
    mp.add_argument("--height", type=flags.within(*HEIGHT_RANGE_M, "m"), default=1.75, metavar="M",
                    help="avatar: body height [m] (default 1.75); the ranges do not depend on it")
    mp.add_argument("--mass", type=flags.within(*MASS_RANGE_KG, "kg"), default=73.0, metavar="KG",
                    help="avatar: body mass [kg] (default 73)")
    __import__("limbctl.cli.serve").cli.serve.add_parser(sub)
    return parser


def _model(args) -> int:
    """``limbctl model``: joints, ranges, muscles and bodies of a model."""
    if args.name not in ("avatar", "elbow"):
        return _model_mujoco(args.name)
    if args.name == "elbow":
        from limbctl.plants.limb import ElbowParams

        lo, hi = (math.degrees(x) for x in ElbowParams.table1().joint_range)
        print("elbow (Table 1; limbctl reproduce, simulate): 1 hinge joint, 2 muscles")
        print(f"{'joint':<8} {'range [deg]':>16}  muscles")
        print(f"{'elbow':<8} {f'{lo:g} .. {hi:g}':>16}  flexor, extensor")
        print("bodies: none (--perturb takes pulse:T0:DURATION:TORQUE and step:T0:TORQUE, no joint name)")
        return 0
    from limbctl.models import avatar
    from limbctl.perturbations import push_bodies
    from limbctl.reference.motion import shipped_motions

    model = avatar.build_model(avatar.AvatarParams(height=args.height, mass=args.mass))
    names = avatar.joint_names(model)
    ranges = avatar.joint_ranges(model)
    bodies = [model.body(i).name for i in range(1, model.nbody)]
    print(f"avatar (limbctl animate; height {args.height:g} m, mass {args.mass:g} kg): {len(names)} hinge joints, "
          f"{2 * len(names)} muscles, {len(bodies)} bodies")
    w = max(len(n) for n in names)
    print(f"{'joint':<{w}} {'range [deg]':>16}  muscles")
    for n, (lo, hi) in zip(names, ranges):
        rng = f"{math.degrees(lo):g} .. {math.degrees(hi):g}"
        print(f"{n:<{w}} {rng:>16}  {n}_flexor, {n}_extensor")
    pushable, welded = push_bodies(model)
    print(f"bodies (push:BODY:...): {', '.join(pushable)} ({', '.join(welded)}: welded to the world, not pushable)")
    print(f"motions (--motion): {', '.join(shipped_motions())}")
    return 0


def _model_mujoco(spec: str) -> int:
    """``limbctl model FILE.xml|myo:NAME``: a MuJoCo muscle model's joints (roles, ranges), muscles and bodies."""
    import mujoco
    import numpy as np

    from limbctl.reference.motion import shipped_motions
    from limbctl.plants.floor import ground_note
    from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

    if not (spec.startswith("myo:") or spec.endswith(".xml") or os.sep in spec):
        raise LimbctlError(f"model must be avatar, elbow, an MJCF file (FILE.xml) or myo:NAME, got {spec!r}")
    model = MuJoCoModel.from_mjmodel(load_mjmodel(spec), source=spec)
    m = model.mjmodel
    bodies = model.body_names[1:]
    print(f"{spec} (limbctl animate --model): {m.njnt} joints ({model.n_c} the muscles can drive), {model.nu} "
          f"muscles, {len(bodies)} bodies")
    note = ground_note(m)
    if note:
        print(note)
    w = max(len(n) for n in model.joint_names)
    print(f"{'joint':<{w}} {'role':<11} {'range':>16} {'unit':<4}  muscles crossing it")
    mom = np.zeros((m.nu, m.nv))
    d = model.make_data()
    mujoco.mju_sparse2dense(mom, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
    for n in model.joint_names:
        j = model.joint(n)
        if j.kind in (mujoco.mjtJoint.mjJNT_FREE, mujoco.mjtJoint.mjJNT_BALL):
            rng, unit = j.kind.name[6:].lower(), ""  # "free" / "ball": positions [m] and a quaternion
        else:
            rng = "unlimited" if not math.isfinite(j.range[0]) else \
                f"{j.range[0] * j.scale + 0.0:g} .. {j.range[1] * j.scale + 0.0:g}"  # + 0.0: no "-0"
            unit = j.unit
        nd = 3 if j.kind == mujoco.mjtJoint.mjJNT_BALL else 1  # a ball: any of its three DOFs
        crossing = [model.muscle_names[i] for i in np.nonzero(np.any(mom[:, j.dof:j.dof + nd] != 0, axis=1))[0]]
        shown = ", ".join(crossing[:6]) + (f", ... ({len(crossing)})" if len(crossing) > 6 else "")
        print(f"{n:<{w}} {j.role.value:<11} {rng:>16} {unit:<4}  {shown}")
    print("units: a motion gives hinges in deg, slides in m, ball joints a rotation vector [x, y, z] in deg (the turn "
          "|r| about the axis r, MuJoCo's axis-angle); free joints cannot be named in a motion")
    print("roles: controlled = a motion may name it; dependent = follows another joint through an equality; "
          "uncrossed = no muscle crosses it (a motion naming it is refused); excluded = not controlled")
    print(f"muscles: {', '.join(model.muscle_names)}")
    print(f"bodies: {', '.join(bodies)}")
    print(f"motions (--motion): {', '.join(shipped_motions(model_motions=True))} or a TOML file")
    return 0


def _log(args):
    """``print`` unless ``--quiet``."""
    return (lambda msg: None) if getattr(args, "quiet", False) else print


def _round_duration(args, log) -> None:
    """Round ``args.duration`` to whole control periods of ``args.dt``, saying what is run."""
    if args.duration is None:
        return
    n = round(args.duration / args.dt)
    if n < 1:
        raise LimbctlError(f"--duration ({args.duration:g} s) must be at least one control period "
                           f"(--dt {args.dt:g} s): --dt must be <= --duration")
    whole = n * args.dt
    if abs(whole - args.duration) > 1e-9 * args.duration:
        log(f"--duration {args.duration:g} s is not a whole number of --dt {args.dt:g} s periods; "
            f"running {whole:.12g} s ({n} periods)")
        args.duration = whole


def _report_removed(out, log, args) -> None:
    """Record that ``out`` was committed (for an interrupt's message) and say which stale members went."""
    args.written = str(out.directory)
    if out.removed:
        log(f"removed {', '.join(out.removed)} from {out.directory}/: left by an earlier run, not written by this one")


def _report_extras(summary: dict, log, spec: str | None) -> None:
    """An unreachable stiffness target and the perturbation's metrics, apart from the step metrics."""
    frac = summary.get("stiffness_unreachable_fraction") or 0.0
    if frac > 0:
        target = summary.get("stiffness_target_N_m_rad")
        what = f"stiffness target {target:g} N m/rad" if target else "a pose's stiffness target"
        log(f"{what} not reached in {100 * frac:.1f} % of control periods (the co-contraction it needs exceeds "
            "full excitation; summary.json: stiffness_unreachable_fraction)")
    p = summary.get("perturbation")
    if p:
        rt, tol = p.get("recovery_time_s"), p.get("recovery_tolerance_deg")
        worst = f" ({p['worst_joint']})" if p.get("worst_joint") else ""
        rec = (f"back within {tol:g} deg of the reference {rt:.3f} s after onset"
               if rt is not None and math.isfinite(rt) else f"not back within {tol:g} deg of the reference by the end")
        log(f"perturbation {spec}: onset {p['onset_s']:g} s, max deviation {p['max_deviation_deg']:.3f} deg{worst}, "
            f"{rec}")
        if "step_metrics_until_s" in summary:
            log(f"(the step metrics above end at the perturbation's onset, {summary['step_metrics_until_s']:g} s)")


def _experiment(args) -> int:
    from limbctl.io import OutputSet, check_out_dir, json_text

    check_out_dir(args.out)
    log = _log(args)
    if args.name == "velocity":
        from limbctl.experiments import desired_velocity as dv

        results = dv.run(dv.config())
        summary = dv.summary(results)
        with OutputSet(args.out, OUTPUT_SETS["velocity"]) as out:
            dv.plot(results, out)
            out.write_text("summary.json", json_text(summary))
        _report_removed(out, log, args)
        if not args.quiet:
            for T, s in summary.items():
                b = s["bursts"]
                print(f"move {T} s: triphasic={b['triphasic']}, agonist bursts "
                      f"{[(round(x['onset_s'], 3), round(x['offset_s'], 3)) for x in b['agonist_bursts']]}, "
                      f"antagonist {[(round(x['onset_s'], 3), round(x['offset_s'], 3)) for x in b['antagonist_bursts']]}")
        return 0
    from limbctl.experiments import osu2004
    from limbctl.sweep import Backend, check_dask_address

    cfg = osu2004.config(trials=args.trials, seed=args.seed, noise=args.noise, wn=args.wn)
    if args.dask_scheduler is not None:
        check_dask_address(args.dask_scheduler)
    backend = Backend.DASK if args.dask_scheduler else Backend.PROCESSES
    result = osu2004.run(cfg, backend, args.dask_scheduler, progress=not args.quiet)
    with OutputSet(args.out, OUTPUT_SETS["osu2004"]) as out:
        osu2004.plot(result, out)
        out.write_text("summary.json", json_text(osu2004.summary(result)))
        import numpy as np

        with open(out.path("osu2004.npz"), "wb") as fh:
            np.savez_compressed(fh, **osu2004.flat(result))
    _report_removed(out, log, args)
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
        if os.path.isdir(args.json):
            raise LimbctlError(f"--json: {args.json!r} is a directory; give a file name, e.g. "
                               f"{os.path.join(args.json, 'bench.json')!r}")
        check_out_dir(os.path.dirname(os.path.abspath(args.json)), flag="--json")
        if os.path.exists(args.json) and not os.access(args.json, os.W_OK):
            raise LimbctlError(f"--json: cannot write {args.json!r} (permission denied)")
    cfg = bench.BenchConfig.quick() if args.quick else bench.BenchConfig()
    if args.fullbody:
        cfg = replace(cfg, fullbody=True)
    if args.ground:
        cfg = replace(cfg, ground_only=True)
    if args.cmc is not None:
        from limbctl.peers.opensim_cmc import gait2392

        gait2392(args.cmc)  # the pipeline's files are there, before the bench runs
        cfg = replace(cfg, cmc=args.cmc)
    result = bench.run(cfg, np.random.default_rng(args.seed), log=lambda m: print(m, file=sys.stderr))
    print(bench.table(result))
    if args.json:
        atomic_write_text(args.json, json_text(result))
        args.written = args.json
    return 0


def _animate(args) -> int:
    if args.model is not None:
        return _animate_model(args)
    from limbctl.experiments import avatar_motion as am
    from limbctl.io import OutputSet, check_out_dir

    args.motion = "wave" if args.motion is None else args.motion
    args.dt = 1e-3 if args.dt is None else args.dt
    check_out_dir(args.out)  # fail early, before simulating; create nothing yet
    log = _log(args)
    if args.dt > 1.0 / args.fps:
        raise LimbctlError(f"--dt ({args.dt:g} s) must be <= 1/--fps ({1.0 / args.fps:.6g} s): one frame per "
                           "control period at least")
    _round_duration(args, log)
    from limbctl.control.ground import BalanceTask, ContactConstraint
    from limbctl.reference.retarget import RootMode

    if args.contact_constraint is not None and args.root != "physics":
        raise LimbctlError("--contact-constraint applies to --root physics (the avatar on the ground)")
    if args.balance_task is not None and args.root != "physics":
        raise LimbctlError("--balance-task applies to --root physics (the avatar on the ground)")
    if args.balance_task not in (None, "none") and args.contact_constraint != "soft":
        raise LimbctlError("--balance-task com needs --contact-constraint soft (and --root physics)")
    cfg = am.config(motion=args.motion, duration=args.duration, fps=args.fps, dt=args.dt, wn=args.wn,
                    height=args.height, mass=args.mass, short_range_stiffness=args.short_range_stiffness,
                    linearization=args.linearization, root=RootMode(args.root or "fixed"),
                    **({} if args.contact_constraint is None else
                       {"contact_constraint": ContactConstraint(args.contact_constraint)}),
                    **({} if args.balance_task is None else {"balance_task": BalanceTask(args.balance_task)}))
    if args.perturb:
        from limbctl.perturbations import check_targets, parse, push_bodies

        plant, _, motion, _ = am.build(cfg)
        _, _, horizon = am.run_motion(cfg, plant, motion)  # the run's length: a balance plan may delay the motion
        perts = parse(args.perturb, horizon)
        bodies, welded = push_bodies(plant.model)
        check_targets(perts, plant.joint_names, bodies, joint_required=True, welded=welded)
        cfg = replace(cfg, perturbations=perts)
    result, plant, motion = am.run(cfg, progress=not args.quiet)
    summary = am.summarize(result, cfg)
    with OutputSet(args.out, OUTPUT_SETS["animate"]) as out:
        am.write_outputs(result, plant, summary, cfg, out, video=not args.no_video, log=log,
                         progress=not args.quiet)
        if args.html:
            from limbctl.serve import replay

            out.write_text("motion.html", replay.avatar_replay_html(result, plant, cfg.fps))
    _report_removed(out, log, args)
    if not args.quiet:
        print(am.summary_table(summary))
        _report_extras(summary, log, args.perturb)
        _print_warnings(summary)
        print(f"wrote {args.out}/")
    if summary.get("fell_s") is not None:
        print(f"limbctl animate: fell at t={summary['fell_s']:.4g} s (the pelvis 25 cm below or 45 deg from its "
              f"start pose); wrote the run up to it to {args.out}/", file=sys.stderr)
        return 2
    return 0


def _animate_model(args) -> int:
    """``animate --model``: a motion on a MuJoCo muscle model (:mod:`limbctl.experiments.model_motion`)."""
    from limbctl.experiments import model_motion as mm
    from limbctl.io import OutputSet, check_out_dir

    for flag, given in (("--height", args.height != 1.75), ("--mass", args.mass != 73.0), ("--perturb", args.perturb),
                        ("--short-range-stiffness", args.short_range_stiffness), ("--root", args.root),
                        ("--contact-constraint", args.contact_constraint), ("--balance-task", args.balance_task)):
        if given:
            raise LimbctlError(f"{flag} applies to the avatar; with --model the model is as its file describes it")
    if args.motion is None:
        raise LimbctlError("--motion is required with --model (a motion naming the model's joints; "
                           "`limbctl model MODEL` lists them)")
    check_out_dir(args.out)
    log = _log(args)
    cfg = mm.config(args.model, args.motion, duration=args.duration, dt=args.dt, omega_n=args.wn, fps=args.fps)
    built = mm.build(cfg)
    from limbctl.plants.floor import ground_note

    note = ground_note(built.model.mjmodel)  # a free root with nothing to stand on: say so, once
    if note:
        log(f"--model {args.model}: {note}")
    if args.duration is not None and abs(built.duration - args.duration) > 1e-9 * args.duration:
        log(f"--duration {args.duration:g} s is not a whole number of {built.loop.dt:g} s periods; running "
            f"{built.duration:.12g} s")
    if built.loop.dt > 1.0 / args.fps:
        raise LimbctlError(f"--dt ({built.loop.dt:g} s) must be <= 1/--fps ({1.0 / args.fps:.6g} s)")
    run = mm.run(cfg, built)
    summary = mm.summarize(run, cfg)
    with OutputSet(args.out, OUTPUT_SETS["animate"] | mm.OUTPUTS) as out:
        mm.write_outputs(run, summary, cfg, out, video=not args.no_video, log=log, progress=not args.quiet)
        if args.html:
            from limbctl.serve import replay

            out.write_text("motion.html", replay.model_replay_html(run, cfg.fps))
    _report_removed(out, log, args)
    if not args.quiet:
        print(mm.summary_table(summary))
        _print_warnings(summary)
        print(f"wrote {args.out}/")
    return 0


def _task_config(args, start_deg: float, target_deg: float):
    from limbctl.control.controller import PIDGains
    from limbctl.experiments import elbow_extension as ex
    from limbctl.reference.targets import ReferenceMode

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
    if getattr(args, "reference_csv", None) is not None:
        given = [f"{f} {v:g}" if isinstance(v, float) else f"{f} {v}"
                 for f, v in (("--start-deg", args.start_deg), ("--target-deg", args.target_deg),
                              ("--duration-move", args.duration_move), ("--reference", args.reference))
                 if v is not None]
        if given:
            raise LimbctlError(f"--reference-csv {args.reference_csv!r} sets the start, target and trajectory; "
                               f"drop {given[0]} (it conflicts)")
        kw["reference_csv"] = args.reference_csv
    if getattr(args, "reference", None) is not None:
        if args.duration_move is not None:
            raise LimbctlError(f"--reference {args.reference} conflicts with --duration-move (a minimum-jerk move "
                               "is its own reference); give one")
        kw["reference"] = ReferenceMode(args.reference)
    if getattr(args, "duration_move", None) is not None:
        kw["reference"] = ReferenceMode.MINJERK
        kw["move_duration"] = args.duration_move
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
    cfg = ex.config(start_deg=start_deg, target_deg=target_deg, duration=args.duration, dt=args.dt,
                    plane=args.gravity, allocation=args.allocation, linearization=args.linearization, **kw)
    if cfg.cocontraction > 0:
        _check_cocontraction(cfg)
    return cfg


def _check_cocontraction(cfg) -> None:
    """Refuse a co-contraction the start pose cannot be held with, naming the largest that can."""
    from limbctl.control.controller import holding_activation
    from limbctl.experiments import elbow_extension as ex

    plant = ex.build(replace(cfg, cocontraction=0.0, hold_start=False))[0]

    def holds(c: float) -> bool:
        try:
            holding_activation(plant, c)
        except LimbctlError:
            return False
        return True

    if holds(cfg.cocontraction):
        return
    lo, hi = 0.0, cfg.cocontraction
    for _ in range(40):  # bisection to ~1e-12 of the largest level that holds
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if holds(mid) else (lo, mid)
    start = math.degrees(float(plant.q[0]))
    raise LimbctlError(f"--cocontraction must be within [0, {math.floor(lo * 1000) / 1000:g}] at the start pose "
                       f"({start:.4g} deg): above it the muscle holding the pose would need activation > 1; "
                       f"got {cfg.cocontraction:g}")


def _print_warnings(summary: dict) -> None:
    """A run's warnings (target not reached, joint out of range), one line each, also in summary.json."""
    for w in summary.get("warnings", []):
        print(f"warning: {w}")


def _run_task(args, start_deg: float, target_deg: float) -> int:
    from limbctl.experiments import elbow_extension as ex
    from limbctl.io import OutputSet, check_out_dir

    check_out_dir(args.out)  # fail early, before simulating; create nothing yet
    log = _log(args)
    if args.command == "simulate" and args.reference_csv is None:
        missing = [f for f, v in (("--start-deg", start_deg), ("--target-deg", target_deg)) if v is None]
        if missing:
            raise LimbctlError(f"{' and '.join(missing)} {'is' if len(missing) == 1 else 'are'} required "
                               "(or --reference-csv FILE)")
    _round_duration(args, log)
    cfg = _task_config(args, 97.0 if start_deg is None else start_deg, 41.0 if target_deg is None else target_deg)
    result = ex.run(cfg, progress=not args.quiet)
    summary = ex.summarize(result)
    with OutputSet(args.out, OUTPUT_SETS["elbow"]) as out:
        ex.write_outputs(result, summary, out)
    _report_removed(out, log, args)
    if not args.quiet:
        print(ex.summary_table(summary))
        _report_extras(summary, log, getattr(args, "perturb", None))
        _print_warnings(summary)
        print(f"wrote {args.out}/: elbow_extension.csv, elbow_extension.npz, fig1_position.png, "
              "fig2_excitations.png, summary.json")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    # MuJoCo picks its OpenGL backend at import: this command renders offscreen only
    os.environ.setdefault("MUJOCO_GL", "egl")
    command, args = None, None
    try:
        with interrupts.latched():
            parser = _build_parser()
            args = parser.parse_args(argv)
            command = args.command
            if command is None:  # bare `limbctl`: what it can do
                parser.print_help()
                return 0
            code = _dispatch(parser, args)
            interrupts.check()  # a Ctrl-C a library swallowed (interrupts.latched) still ends the command
            return code
    except BrokenPipeError:  # `limbctl model | head`: the reader left; say nothing more
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        # every output set is staged and swapped in only once complete, and removed on an
        # exception or an interrupt (even a swallowed one: OutputSet checks): an interrupted run leaves nothing
        interrupts.handled()
        _close_progress_bars()
        written = getattr(args, "written", None)  # committed in full before the interrupt came
        what = f"{written} was written in full" if written else "nothing written"
        print(f"limbctl{' ' + command if command else ''}: interrupted; {what}", file=sys.stderr)
        return 130


def _close_progress_bars() -> None:
    """Clear the progress bars an interrupt left open, so that its one line stands alone."""
    try:
        from tqdm import tqdm
    except ImportError:
        return
    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


def _dispatch(parser: argparse.ArgumentParser, args) -> int:
    try:
        if args.command == "serve":  # holds the warnings of its start-up alone (it serves until Ctrl-C)
            return __import__("limbctl.cli.serve").cli.serve.run(args)
        with warnings_held():  # a refusal is its one line, not a line after a library's warnings
            if args.command == "model":
                return _model(args)
            if args.command == "reproduce":
                return _run_task(args, 97.0, 41.0)
            if args.command == "simulate":
                return _run_task(args, args.start_deg, args.target_deg)
            if args.command == "animate":
                return _animate(args)
            if args.command == "track":
                from limbctl.cli import track

                return track.main(args)
            if args.command == "bench":
                return _bench(args)
            if args.command == "precompile":
                from limbctl.cli.precompile import precompile

                precompile(log=lambda m: print(m, flush=True), parallel=not args.serial)
                return 0
            if args.command == "experiment":
                return _experiment(args)
    except (LimbctlError, SimulationDiverged) as exc:
        interrupts.check()  # after a Ctrl-C the error is its echo: the interrupt's line, not this one
        print(f"limbctl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    sys.exit(main())
