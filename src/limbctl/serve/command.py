"""The ``limbctl serve`` command: argparse setup (:func:`add_parser`) and body (:func:`run`)."""

from __future__ import annotations

import argparse
import asyncio
import sys

from limbctl.errors import LimbctlError

LOCALHOST = ("127.0.0.1", "localhost", "::1")


def add_parser(subparsers) -> argparse.ArgumentParser:
    sp = subparsers.add_parser(
        "serve", help="the muscle-driven avatar live in the browser: play, steer, push",
        description="Simulate the avatar live (simulated time locked to wall-clock time x the playback speed) "
                    "and serve a page showing it: the body with each muscle coloured by its activation, the "
                    "reference pose as a translucent ghost, play/pause/step/reset, speed, motion, "
                    "co-contraction and stiffness per joint group, the linearization, a push tool and live "
                    "plots. Open the printed URL; Ctrl-C stops the server.")
    sp.add_argument("--motion", default=None, metavar="NAME|FILE",
                    help="a shipped motion (wave, throw, star; with --model myo_elbow, myo_arm) or a motion TOML "
                         "file (default wave; with --model the first shipped motion that fits the model); the page "
                         "switches between the shipped ones and this one")
    sp.add_argument("--bvh", default=None, metavar="FILE",
                    help="track a BVH clip (not available yet: needs `limbctl track`)")
    sp.add_argument("--model", default=None, metavar="FILE.xml|myo:NAME",
                    help="any MuJoCo model with muscle actuators instead of the avatar (an MJCF file, or myo:NAME: "
                         "myo:elbow_1dof6muscles, myo:arm, ...): the general control law (static optimization over "
                         "its muscles) drives the joints the motion names; the page draws its bones and each "
                         "muscle's path coloured by activation; co-contraction, stiffness and linearization do not "
                         "apply and are refused")
    sp.add_argument("--host", default="127.0.0.1",
                    help="address to listen on (default 127.0.0.1: this machine only; any other lets anyone on "
                         "that network control the simulation)")
    sp.add_argument("--port", type=int, default=8080, help="TCP port (default 8080; 0 picks a free one)")
    return sp


def run(args) -> int:
    """Serve until Ctrl-C (then one line, exit 0). Bad input raises :class:`LimbctlError` (exit 2)."""
    if args.bvh is not None:
        raise LimbctlError("--bvh: not available yet (a BVH clip needs the mocap tracker, `limbctl track`)")
    if not 0 <= args.port <= 65535:
        raise LimbctlError(f"--port must be within [0, 65535], got {args.port}")
    from limbctl.serve.server import LiveServer

    if args.model is not None:
        from limbctl.serve.live_model import LiveModel

        live = LiveModel(args.model, args.motion)
    else:
        from limbctl.serve.live import LiveAvatar

        live = LiveAvatar("wave" if args.motion is None else args.motion)
    if args.host not in LOCALHOST:
        print(f"warning: listening on {args.host}: anyone who can reach this address on your network can "
              "open the page and control the simulation", file=sys.stderr)
    server = LiveServer(live, host=args.host, port=args.port)

    def ready():
        host = f"[{server.host}]" if ":" in server.host else server.host
        print(f"limbctl serve: open http://{host}:{server.port}/ (Ctrl-C stops)", flush=True)

    try:
        asyncio.run(server.serve_forever(ready=ready))
    except KeyboardInterrupt:
        print("limbctl serve: stopped", flush=True)
    return 0
