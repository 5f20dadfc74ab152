"""The ``limbctl serve`` command: argparse setup (:func:`add_parser`) and body (:func:`run`)."""

from __future__ import annotations

import argparse
import asyncio
import sys

from limbctl import interrupts
from limbctl.errors import LimbctlError, warnings_held


def add_parser(subparsers) -> argparse.ArgumentParser:
    sp = subparsers.add_parser(
        "serve", help="the muscle-driven avatar live in the browser: play, steer, push",
        description="Simulate the avatar live (simulated time locked to wall-clock time x the playback speed) "
                    "and serve a page showing it: the body with each muscle coloured by its activation, the "
                    "reference pose as a translucent ghost, play/pause/step/reset, speed, motion (a shipped one, a "
                    "motion file or a BVH clip), co-contraction and stiffness per joint group, the linearization, a "
                    "push tool and live plots; with --model, any MuJoCo muscle model instead of the avatar; with "
                    "--model and --mot (or --bvh), a whole body on the ground tracking an OpenSim motion (or a clip) "
                    "as `limbctl track --model` does. Open the printed URL; Ctrl-C stops the server.")
    from limbctl.cli.track import add_clip_window, add_ground_flags

    sp.add_argument("--motion", default=None, metavar="NAME|FILE",
                    help="a shipped motion (wave, throw, star; with --model myo_elbow, myo_arm) or a motion TOML "
                         "file to play first (default wave, or the --bvh clip; with --model the first shipped motion "
                         "that fits the model); the page's motion picker switches between the shipped motions, this "
                         "one and the clip")
    sp.add_argument("--bvh", default=None, metavar="FILE",
                    help="a BVH motion-capture clip, retargeted onto the avatar as `limbctl track` does (any channel "
                         "order, length unit and frame time) and played live as the reference: tracked by the "
                         "muscles, pushable, looped (a 1 s blend from its end back to its start), its retargeted "
                         "pose the ghost; it appears in the motion picker beside the shipped motions")
    sp.add_argument("--mot", default=None, metavar="FILE.mot",
                    help="with --model (a model with a free root, muscles and a floor, e.g. myo:legs): an OpenSim "
                         "coordinates file (.mot/.sto, an IK result: inDegrees, a time column [s], angles [deg or "
                         "rad], translations [m]) prepared as `limbctl track --model MODEL --mot FILE` prepares it "
                         "(the rajagopal or gait2392 mapping chosen from its knees, Y up to Z up, the root scaled to "
                         "the floor, the 6 Hz low-pass) and tracked live on the ground as track tracks it (residuals "
                         "on, track's default, and the ground flags resolved as track resolves them: each not given "
                         "takes the analysis configuration's value, README), pushable; from its first frame again at "
                         "its end; a fall restarts it, said in the page's log. With --model, --bvh does the same "
                         "for a clip (retargeted as track --model "
                         "--bvh does). --start, --duration and --lowpass apply to it as to a clip")
    add_ground_flags(sp, prefix="with --model and --mot/--bvh, as for `limbctl track`: ")
    add_clip_window(sp, used="played", prefix="with --bvh, or --mot with --model: ")
    sp.add_argument("--model", default=None, metavar="FILE.xml|myo:NAME",
                    help="any MuJoCo model with muscle actuators instead of the avatar (an MJCF file, or myo:NAME: "
                         "myo:elbow_1dof6muscles, myo:arm, ...): the general control law (static optimization over "
                         "its muscles) drives the joints the motion names; the page draws its bones and each "
                         "muscle's path coloured by activation; the page's stiffness slider sets a target joint "
                         "stiffness [N m/rad] per controlled DOF; co-contraction and linearization do not apply "
                         "and are refused; with --mot or --bvh, a model with a free root tracks it on the ground")
    sp.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default 127.0.0.1: this machine only, as any loopback address; any "
                         "other lets anyone on that network control the simulation)")
    sp.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 picks a free one)")
    sp.add_argument("--paused", action="store_true",
                    help="open paused: the motion starts when Play is clicked (default: it plays as soon as the "
                         "first page connects)")
    return sp


def run(args) -> int:
    """Serve until Ctrl-C, then one line and exit status 130, as Ctrl-C in its start-up and in every other
    command (the shell's 128 + SIGINT: a script can tell a stop from a run that ended). Bad input raises
    :class:`LimbctlError` (exit 2), without the warnings its start-up met."""
    with warnings_held():
        server = _start(args)
    interrupts.check()  # a Ctrl-C a library swallowed in the start-up

    def ready():
        host = f"[{server.host}]" if ":" in server.host else server.host
        print(f"limbctl serve: open http://{host}:{server.port}/ (Ctrl-C stops)", flush=True)

    try:
        asyncio.run(server.serve_forever(ready=ready))
    except KeyboardInterrupt:
        interrupts.handled()
        print("limbctl serve: stopped", flush=True)
    return 130


def track_config(args):
    """``serve --model MODEL --mot FILE`` (or ``--bvh CLIP``)'s :class:`~limbctl.experiments.model_track.
    ModelTrackConfig`: the ground flags resolved as ``track --model`` resolves them
    (:func:`limbctl.cli.track.analysis_flags`: the analysis configuration for each not given, with ``--mot``), so
    the live run is ``track``'s with the same flags."""
    from limbctl.cli.track import analysis_flags, lowpass_hz
    from limbctl.experiments import model_track as mt

    given, defaults, _ = analysis_flags(args)
    return mt.config(args.model, args.mot, bvh=args.bvh, skeleton=args.skeleton, start=args.start,
                     duration=args.duration, lowpass_hz=lowpass_hz(args),
                     **{**defaults, **given})


def _start(args):
    """The checked flags' :class:`~limbctl.serve.server.LiveServer`, not yet listening."""
    mot = getattr(args, "mot", None)
    if mot is not None:
        if args.bvh is not None:
            raise LimbctlError("--mot and --bvh: give one motion")
        if args.model is None:
            raise LimbctlError("--mot needs --model (a MuJoCo model with a free root, e.g. myo:legs)")
        if args.motion is not None:
            raise LimbctlError("--mot and --motion: give one motion")
        if args.skeleton is not None:
            raise LimbctlError("--skeleton goes with --bvh; an OpenSim motion's mapping is chosen from its knees")
    elif args.bvh is None:
        for flag, given in (("--skeleton", args.skeleton is not None), ("--start", args.start != 0.0),
                            ("--duration", args.duration is not None), ("--lowpass", args.lowpass is not None)):
            if given and flag == "--skeleton":
                raise LimbctlError("--skeleton applies to a clip; give it with --bvh FILE")
            if given:
                raise LimbctlError(f"{flag} applies to a clip or a motion file; give it with --bvh FILE or --mot FILE")
    elif args.model is not None and args.motion is not None:
        raise LimbctlError("--bvh and --motion: give one motion")
    on_ground = args.model is not None and (mot is not None or args.bvh is not None)
    from limbctl.cli.track import GROUND_FLAGS

    for flag, (attr, default) in GROUND_FLAGS.items():
        if getattr(args, attr) not in (None, default) and not on_ground:
            raise LimbctlError(f"{flag} goes with --model and --mot or --bvh (a body tracked on the ground)")
    if not 0 <= args.port <= 65535:
        raise LimbctlError(f"--port must be within [0, 65535], got {args.port}")
    from limbctl.serve.server import LiveServer, is_loopback

    loopback = is_loopback(args.host)  # by the address: 127.1 and 127.0.0.2 are loopback too
    if on_ground:
        from limbctl.serve.live_track import LiveTrack

        live = LiveTrack(track_config(args))
    elif args.model is not None:
        from limbctl.serve.live_model import LiveModel

        live = LiveModel(args.model, args.motion)
    else:
        from limbctl.serve.live import LiveAvatar, load_clip

        clip = None
        if args.bvh is not None:  # every bad clip raises here, in one line, before anything is served
            from limbctl.cli.track import lowpass_hz

            clip = load_clip(args.bvh, skeleton=args.skeleton, start=args.start, duration=args.duration,
                             lowpass_hz=lowpass_hz(args))
        live = LiveAvatar(args.motion, clip=clip)
    if not loopback:
        print(f"warning: listening on {args.host}: anyone who can reach this address on your network can "
              "open the page and control the simulation", file=sys.stderr)
    return LiveServer(live, host=args.host, port=args.port, autoplay=not args.paused)
