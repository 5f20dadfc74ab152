"""What the page and the server say to each other, and the checks on every browser message.

Browser to server: one JSON object per WebSocket text message (at most
:data:`MAX_MESSAGE_BYTES`), ``{"type": ..., ...}``; :func:`parse_command` turns
it into a :class:`Command` or raises :class:`Refused` with one line naming the
field, the value and the allowed range. Nothing refused is applied.

Server to browser: JSON text messages (``scene`` once, ``state``, ``event``)
and binary frames (:func:`encode_frame`), little-endian:

====== ====================================================================
bytes  content
====== ====================================================================
4      magic ``b"LF01"``
4      uint32 frame number
4      uint32 sequence number of the last command applied (``ack``)
4      float32 simulated time [s]
4      float32 real-time factor over the last second [-]
4      float32 largest tracking error [deg]
1      uint8 flags: 1 ghost included, 2 a push acts, 4 playing
1      uint8 number of bodies ``nb``
1      uint8 number of joints ``nj``
1      uint8 reserved
28 nb  float32 body position [m] and quaternion (w, x, y, z), world frame
28 nb  float32 the ghost's (the reference pose's), only if flag 1
2 nj   uint8 activation of each muscle x 255
2 nj   uint8 excitation of each muscle x 255
ceil(nj/8)  saturation bits, joint ``i`` in bit ``i % 8`` of byte ``i // 8``
====== ====================================================================

For the 25-DOF avatar (15 bodies) that is 972 B with the ghost, 552 B without (28 B header).

A MuJoCo muscle model (``serve --model``, :class:`~limbctl.serve.live_model.LiveModel`) sends
:func:`encode_model_frame`'s frames instead, told apart by their magic ``b"LM01"``:

====== ====================================================================
bytes  content
====== ====================================================================
4      magic ``b"LM01"``
4+4    uint32 frame number, uint32 ``ack``
4*3    float32 simulated time [s], real-time factor [-], largest tracking error [deg]
1      uint8 flags: 1 ghost included, 2 a push acts, 4 playing, 8 the allocation was infeasible
1      uint8 reserved
2*5    uint16 moving bodies ``nb``, controlled DOFs ``nc``, muscles ``nu``, tendon strands ``ns``,
       path points ``np``
28 nb  float32 pose of each moving body (the scene's ``moving``), world frame
28 nb  float32 the ghost's, only if flag 1
4 nc   float32 tracking error of each controlled DOF [deg]
6 np   int16 path points, ``point_origin + point_step * p`` [m] (the scene's), strand after strand
ns     uint8 points of each strand
nu     uint8 activation of each muscle x 255
nu     uint8 excitation x 255
ceil(nu/8)  saturation bits (excitation at its upper bound), muscle ``i`` in bit ``i % 8`` of byte ``i // 8``
ceil(nc/8)  stiffness bits: the controlled DOF's target stiffness was out of reach in the last period,
       DOF ``c`` in bit ``c % 8`` of byte ``c // 8``
====== ====================================================================

Measured: ``myo:elbow_1dof6muscles`` (1 moving body, 6 muscles, 34 points) 328 B with the ghost;
``myo:arm`` (36 moving bodies, 63 muscles, about 420 points) 4.8 KB, 3.8 KB without the ghost.
"""

from __future__ import annotations

import enum
import json
import math
import struct
from dataclasses import dataclass

import numpy as np

from limbctl.control.controller import Linearization
from limbctl.errors import LimbctlError, parse_enum
from limbctl.perturbations import check_push_body
from limbctl.serve.live import COCONTRACTION_MAX, STIFFNESS_MAX, Frame, Group

MAX_MESSAGE_BYTES = 4096
"""Largest browser message accepted [B]; a command is under 200 B."""

MAX_SOCKET_MESSAGE_BYTES = 1 << 20
"""Largest WebSocket message the server reads [B]: one above :data:`MAX_MESSAGE_BYTES` is refused
with a line in the page and the socket stays open; only one above this closes it (1009, message
too big), so that no page can make the server hold more."""

FORCE_MAX = 5000.0
"""Bound on the magnitude of a push [N]: about 7 body weights of the 73 kg avatar, above the
ground reaction of running (2-3 body weights) and of a strong shove. Measured on the live avatar:
30 kN on a hand for 0.2 s is recovered from; 100 kN diverges (joint speed beyond
:data:`limbctl.plants.divergence.QD_MAX`), so no accepted push diverges it."""

PUSH_DURATION_MAX = 1.0
"""Longest push [s]; a push is an impulse, a longer force a load."""

SPEED_MIN, SPEED_MAX = 0.1, 4.0
"""Playback speed range [-]: simulated seconds per wall-clock second."""

STEP_MAX = 1000
"""Most control periods one ``step`` command may advance (1 s at 1 ms)."""

MAGIC = b"LF01"
_HEADER = struct.Struct("<4sIIfffBBBB")
FLAG_GHOST, FLAG_PUSH, FLAG_PLAYING = 1, 2, 4


class Refused(LimbctlError):
    """A browser message that is not applied; the text is shown in the page."""


class Op(enum.Enum):
    PLAY = "play"
    PAUSE = "pause"
    RESET = "reset"
    STEP = "step"
    SPEED = "speed"
    MOTION = "motion"
    PUSH = "push"
    COCONTRACTION = "cocontraction"
    STIFFNESS = "stiffness"
    LINEARIZATION = "linearization"


@dataclass(frozen=True)
class Command:
    """A validated browser command. ``seq``: the client's number for it (echoed as ``ack``)."""

    op: Op
    seq: int = 0
    n: int = 0
    value: float = 0.0
    name: str = ""
    group: Group | str | None = None
    """The avatar's :class:`Group`; a model's group by name (one of ``parse_command``'s ``groups``)."""
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration: float = 0.0
    linearization: Linearization | None = None


def _number(msg: dict, key: str, lo: float, hi: float, unit: str = "") -> float:
    v = msg.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise Refused(f"{key} must be a number within [{lo:g}, {hi:g}] {unit}, got {v!r}".rstrip())
    v = float(v)
    if not math.isfinite(v) or not lo <= v <= hi:
        raise Refused(f"{key} must be within [{lo:g}, {hi:g}] {unit}, got {v!r}".replace("  ", " "))
    return v


def _choice(msg: dict, key: str, allowed) -> str:
    v = msg.get(key)
    if not isinstance(v, str) or v not in allowed:
        shown = ", ".join(allowed) if len(allowed) <= 16 else ", ".join(list(allowed)[:16]) + ", ..."
        raise Refused(f"{key} must be one of {shown}; got {v!r}")
    return v


def _nan_literal(token: str):
    raise Refused(f"message: {token} is not a number JSON allows")


def parse_command(text: str | bytes, bodies, motions, force_max: float = FORCE_MAX, groups=None,
                  welded=()) -> Command:
    """Validate one browser message against the scene's ``bodies`` and ``motions``
    (``force_max`` [N]: the push bound, :data:`FORCE_MAX` for the avatar; ``groups``: the joint
    groups' names the co-contraction and stiffness commands may name, kept as strings, default the
    avatar's :class:`Group`; ``bodies``, ``welded``: the bodies a push may act on and those welded to
    the world, :func:`limbctl.perturbations.push_bodies`).

    Raises :class:`Refused` for anything malformed or out of range: not JSON, an
    unknown type, NaN or infinite numbers, a force above :data:`FORCE_MAX`, an
    unknown or welded body (:func:`limbctl.perturbations.check_push_body`), an unknown group
    or motion, a speed, co-contraction or stiffness outside its range.
    """
    if isinstance(text, bytes):
        raise Refused("message: binary messages are not accepted; send JSON text")
    if len(text.encode("utf-8", "replace")) > MAX_MESSAGE_BYTES:
        raise Refused(f"message: longer than {MAX_MESSAGE_BYTES} B")
    try:
        msg = json.loads(text, parse_constant=_nan_literal)
    except json.JSONDecodeError as exc:
        raise Refused(f"message: not JSON ({exc.msg})") from None
    if not isinstance(msg, dict):
        raise Refused("message: must be a JSON object")
    op = parse_enum("type", msg.get("type"), Op, Refused)
    seq = msg.get("seq", 0)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq < 2**32:
        raise Refused(f"seq must be an integer within [0, 2^32), got {seq!r}")
    if op in (Op.PLAY, Op.PAUSE, Op.RESET):
        return Command(op, seq)
    if op is Op.STEP:
        n = msg.get("n", 1)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= STEP_MAX:
            raise Refused(f"n must be an integer within [1, {STEP_MAX}] control periods, got {n!r}")
        return Command(op, seq, n=n)
    if op is Op.SPEED:
        return Command(op, seq, value=_number(msg, "value", SPEED_MIN, SPEED_MAX, "x"))
    if op is Op.MOTION:
        return Command(op, seq, name=_choice(msg, "name", list(motions)))
    if op is Op.PUSH:
        body = msg.get("body")
        try:
            check_push_body(body, tuple(bodies), tuple(welded))
        except LimbctlError as exc:
            raise Refused(str(exc)) from None
        f = msg.get("force")
        if not (isinstance(f, list) and len(f) == 3):
            raise Refused(f"force must be a list of 3 numbers [N], got {f!r}")
        for v in f:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise Refused(f"force must be 3 finite numbers [N], got {f!r}")
        mag = float(np.linalg.norm(np.asarray(f, float)))
        if not math.isfinite(mag) or mag > force_max:
            raise Refused(f"force magnitude must be within [0, {force_max:g}] N, got {mag:.4g} N")
        dur = _number(msg, "duration", 0.0, PUSH_DURATION_MAX, "s")
        if dur <= 0:
            raise Refused(f"duration must be within (0, {PUSH_DURATION_MAX:g}] s, got {dur:g}")
        return Command(op, seq, name=body, force=tuple(float(v) for v in f), duration=dur)
    if op in (Op.COCONTRACTION, Op.STIFFNESS):
        if groups is None:
            g = parse_enum("group", msg.get("group"), Group, Refused)
        else:
            g = _choice(msg, "group", list(groups))
        if op is Op.COCONTRACTION:
            return Command(op, seq, group=g, value=_number(msg, "level", 0.0, COCONTRACTION_MAX))
        return Command(op, seq, group=g, value=_number(msg, "value", 0.0, STIFFNESS_MAX, "N m/rad"))
    # Op.LINEARIZATION
    return Command(op, seq, linearization=parse_enum("mode", msg.get("mode"), Linearization, Refused))


def encode_frame(frame: Frame, number: int, ack: int, rtf: float, playing: bool, ghost: bool) -> bytes:
    """One binary frame (the table in the module docstring); a model's frame by :func:`encode_model_frame`."""
    if not isinstance(frame, Frame):
        return encode_model_frame(frame, number, ack, rtf, playing, ghost)
    nb, nj = frame.body_pose.shape[0], frame.error.shape[0]
    flags = (FLAG_GHOST if ghost else 0) | (FLAG_PUSH if frame.pushing else 0) | (FLAG_PLAYING if playing else 0)
    err = math.degrees(float(np.max(np.abs(frame.error)))) if nj else 0.0
    parts = [_HEADER.pack(MAGIC, number & 0xFFFFFFFF, ack & 0xFFFFFFFF, frame.t, rtf, err, flags, nb, nj, 0),
             frame.body_pose.astype("<f4").tobytes()]
    if ghost:
        parts.append(frame.ghost_pose.astype("<f4").tobytes())
    parts.append(np.rint(np.clip(frame.activation, 0, 1) * 255).astype(np.uint8).tobytes())
    parts.append(np.rint(np.clip(frame.excitation, 0, 1) * 255).astype(np.uint8).tobytes())
    parts.append(np.packbits(frame.saturated.astype(np.uint8), bitorder="little").tobytes())
    return b"".join(parts)


def _decode_poses(data: bytes, o: int, nb: int, flags: int, out: dict) -> int:
    """``body_pose`` (and with :data:`FLAG_GHOST` ``ghost_pose``) ``(nb, 7)`` of a frame from byte ``o`` into
    ``out``; returns the offset after them (both frame kinds lay them out alike)."""
    out["body_pose"] = np.frombuffer(data, "<f4", nb * 7, o).reshape(nb, 7)
    o += 28 * nb
    if flags & FLAG_GHOST:
        out["ghost_pose"] = np.frombuffer(data, "<f4", nb * 7, o).reshape(nb, 7)
        o += 28 * nb
    return o


def decode_frame(data: bytes) -> dict:
    """The fields of :func:`encode_frame`'s bytes (for tests and measurements)."""
    magic, number, ack, t, rtf, err, flags, nb, nj, _ = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise LimbctlError(f"frame: magic must be {MAGIC!r}, got {magic!r}")
    o = _HEADER.size
    out = {"number": number, "ack": ack, "t": t, "rtf": rtf, "error_deg": err, "flags": flags}
    o = _decode_poses(data, o, nb, flags, out)
    out["activation"] = np.frombuffer(data, np.uint8, 2 * nj, o) / 255.0
    o += 2 * nj
    out["excitation"] = np.frombuffer(data, np.uint8, 2 * nj, o) / 255.0
    o += 2 * nj
    out["saturated"] = np.unpackbits(np.frombuffer(data, np.uint8, (nj + 7) // 8, o), bitorder="little")[:nj] > 0
    if o + (nj + 7) // 8 != len(data):
        raise LimbctlError(f"frame: {len(data)} B, expected {o + (nj + 7) // 8}")
    return out


_MHEADER = struct.Struct("<4sIIfffBBHHHHH")
MODEL_MAGIC = b"LM01"
FLAG_INFEASIBLE = 8
POINT_STEP = 5e-4
"""Resolution of a model frame's path points [m] (int16: +-16.4 m about the scene's ``point_origin``)."""


def encode_model_frame(frame, number: int, ack: int, rtf: float, playing: bool, ghost: bool) -> bytes:
    """One binary frame of a :class:`~limbctl.serve.live_model.ModelFrame` (the second table above); points
    beyond the int16 range about the frame's ``origin`` [m] are clipped to it."""
    nb, nc, nu = frame.body_pose.shape[0], frame.error.shape[0], frame.activation.shape[0]
    pts = np.asarray(frame.points, float).reshape(-1, 3)
    ns = frame.counts.shape[0]
    flags = ((FLAG_GHOST if ghost else 0) | (FLAG_PUSH if frame.pushing else 0) | (FLAG_PLAYING if playing else 0)
             | (FLAG_INFEASIBLE if frame.infeasible else 0))
    err = np.degrees(np.asarray(frame.error, float))
    mx = float(np.max(np.abs(err))) if nc else 0.0
    parts = [_MHEADER.pack(MODEL_MAGIC, number & 0xFFFFFFFF, ack & 0xFFFFFFFF, frame.t, rtf, mx, flags, 0, nb, nc,
                           nu, ns, pts.shape[0]), frame.body_pose.astype("<f4").tobytes()]
    if ghost:
        parts.append(frame.ghost_pose.astype("<f4").tobytes())
    parts.append(err.astype("<f4").tobytes())
    q = np.clip(np.rint((pts - np.asarray(frame.origin, float)) / POINT_STEP), -32767, 32767).astype("<i2")
    parts.append(q.tobytes())
    parts.append(np.clip(frame.counts, 0, 255).astype(np.uint8).tobytes())
    parts.append(np.rint(np.clip(frame.activation, 0, 1) * 255).astype(np.uint8).tobytes())
    parts.append(np.rint(np.clip(frame.excitation, 0, 1) * 255).astype(np.uint8).tobytes())
    parts.append(np.packbits(np.asarray(frame.saturated, np.uint8), bitorder="little").tobytes())
    unreach = np.zeros(nc, bool) if frame.unreachable is None else np.asarray(frame.unreachable, bool)
    parts.append(np.packbits(unreach.astype(np.uint8), bitorder="little").tobytes())
    return b"".join(parts)


def decode_model_frame(data: bytes, origin=(0.0, 0.0, 0.0)) -> dict:
    """The fields of :func:`encode_model_frame`'s bytes (for tests and measurements)."""
    magic, number, ack, t, rtf, err, flags, _, nb, nc, nu, ns, npt = _MHEADER.unpack_from(data)
    if magic != MODEL_MAGIC:
        raise LimbctlError(f"frame: magic must be {MODEL_MAGIC!r}, got {magic!r}")
    o = _MHEADER.size
    out = {"number": number, "ack": ack, "t": t, "rtf": rtf, "error_deg": err, "flags": flags}
    o = _decode_poses(data, o, nb, flags, out)
    out["errors_deg"] = np.frombuffer(data, "<f4", nc, o)
    o += 4 * nc
    out["points"] = np.frombuffer(data, "<i2", 3 * npt, o).reshape(npt, 3) * POINT_STEP + np.asarray(origin, float)
    o += 6 * npt
    out["counts"] = np.frombuffer(data, np.uint8, ns, o).astype(int)
    o += ns
    out["activation"] = np.frombuffer(data, np.uint8, nu, o) / 255.0
    o += nu
    out["excitation"] = np.frombuffer(data, np.uint8, nu, o) / 255.0
    o += nu
    out["saturated"] = np.unpackbits(np.frombuffer(data, np.uint8, (nu + 7) // 8, o), bitorder="little")[:nu] > 0
    o += (nu + 7) // 8
    out["unreachable"] = np.unpackbits(np.frombuffer(data, np.uint8, (nc + 7) // 8, o), bitorder="little")[:nc] > 0
    if o + (nc + 7) // 8 != len(data):
        raise LimbctlError(f"frame: {len(data)} B, expected {o + (nc + 7) // 8}")
    return out


def event(text: str, level: str = "info") -> str:
    """A message for the page's log line (``level``: info, refused, reset)."""
    return json.dumps({"type": "event", "level": level, "text": text})
