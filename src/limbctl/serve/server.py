"""``limbctl serve``: the live avatar over HTTP and one WebSocket, to any number of pages.

Two threads. The :class:`Runner` owns the :class:`~limbctl.serve.live.LiveAvatar`:
it applies the browsers' validated commands between control periods, steps the
simulation so that simulated time follows wall-clock time times the playback
speed (never waiting for a browser), and at display rate (:data:`DISPLAY_HZ`)
encodes a frame if anything changed. The asyncio loop of :class:`LiveServer`
serves the page, its scripts and ``/stats`` over HTTP and broadcasts every frame
to every open page without waiting for any (a page whose socket is backed up
skips frames). All pages see the same simulation; one closing leaves the others
as they were.
"""

from __future__ import annotations

import asyncio
import collections
import errno
import ipaddress
import json
import math
import queue
import socket
import threading
import time
import urllib.parse
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.serve import protocol as pr
from limbctl.serve.live import LiveAvatar, describe

DISPLAY_HZ = 60.0
"""Frames per second sent to the pages [1/s] (most displays refresh at 60 Hz)."""

MAX_LAG = 0.25
"""Simulated time the runner may fall behind wall-clock x speed before it drops the
backlog [s] (a machine too slow for the speed asked: the real-time factor shows it)."""

GHOST_KEYFRAME = 30
"""Every this many frames the ghost's pose is sent even if unchanged [frames]."""

RECOVERY_TOL_DEG = 1.0
"""A push is recovered from once the largest joint deviation from the reference is back
within this of its level before the push [deg]."""

RECOVERY_WINDOW = 5.0
"""How long after a push its recovery is watched for [s]."""

WATCH_PERIODS = 5
"""A push's deviation and recovery are watched every this many control periods [-] (5 ms at 1 ms)."""

SLOW_CLIENT_BYTES = 256 * 1024
"""A page whose socket holds more than this unsent [B] skips frames until it drains."""

STATIC = {"/": ("index.html", "text/html; charset=utf-8"),
          "/index.html": ("index.html", "text/html; charset=utf-8"),
          "/scene.js": ("scene.js", "text/javascript; charset=utf-8"),
          "/live.js": ("live.js", "text/javascript; charset=utf-8"),
          "/three.module.min.js": ("three.module.min.js", "text/javascript; charset=utf-8")}


def is_loopback(host: str) -> bool:
    """Whether listening on ``host`` reaches this machine only: every address it resolves to for
    listening (as asyncio's ``create_server`` resolves it; ``""``: all interfaces) is a loopback one
    (127.0.0.0/8, ::1, or one mapped into IPv6). Decided by the address, not the spelling: 127.1 and
    127.0.0.2 are loopback, 0.0.0.0 is not. Raises :class:`LimbctlError` naming ``--host`` if it
    does not resolve."""
    try:
        infos = socket.getaddrinfo(host or None, 0, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (OSError, UnicodeError) as exc:
        raise LimbctlError(f"--host: cannot resolve {host!r} ({getattr(exc, 'strerror', None) or exc})") from None
    addrs = [ipaddress.ip_address(info[4][0].split("%")[0]) for info in infos]
    addrs = [getattr(a, "ipv4_mapped", None) or a for a in addrs]  # ::ffff:127.0.0.1 is 127.0.0.1
    return bool(addrs) and all(a.is_loopback for a in addrs)


def static_file(name: str) -> bytes:
    """A file of the page (``limbctl/serve/static``)."""
    return (resources.files("limbctl.serve") / "static" / name).read_bytes()


@dataclass
class PushRecord:
    """A push the runner applied and how the avatar answered it (deg, s of simulated time)."""

    seq: int
    body: str
    force: tuple
    duration: float
    t0: float
    pre_deg: float
    peak_deg: float = 0.0
    t_peak: float = 0.0
    recovered_s: float | None = None
    done: bool = False

    def as_dict(self) -> dict:
        return {"seq": self.seq, "body": self.body, "force_N": list(self.force), "duration_s": self.duration,
                "t0_s": self.t0, "pre_deg": self.pre_deg, "peak_deg": self.peak_deg, "t_peak_s": self.t_peak,
                "deviation_deg": self.peak_deg - self.pre_deg, "recovered_s": self.recovered_s, "done": self.done}


@dataclass
class Stats:
    frames: int = 0
    frame_bytes: int = 0
    commands: int = 0
    refused: int = 0
    resets_diverged: int = 0
    lag_drops: int = 0
    clients: int = 0
    pushes: list = field(default_factory=list)


class Runner:
    """The simulation thread: commands in, frames out at display rate.

    ``emit(message, binary)`` is called from this thread for every frame (bytes) and
    every event (JSON text); :class:`LiveServer` hands them to its loop.
    """

    def __init__(self, live: LiveAvatar, emit=None, display_hz: float = DISPLAY_HZ):
        self.live = live
        self.emit = emit or (lambda msg: None)
        self.period = 1.0 / display_hz
        self.playing = False
        self.speed = 1.0
        self.ack = 0
        self.stats = Stats()
        self._lock = threading.Lock()
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="limbctl-serve-sim", daemon=True)
        self._dirty = True
        self._latest_full = b""
        self._last_ghost: np.ndarray | None = None
        self._recent = collections.deque(maxlen=64)  # (t, deviation) samples before a push
        self._rtf_samples = collections.deque(maxlen=2048)  # (wall, sim)
        self.rtf = 0.0
        self._anchor()

    # --- control from other threads --------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=5)

    def submit(self, cmd: pr.Command) -> None:
        self._q.put(cmd)
        self._wake.set()

    def call(self, fn) -> None:
        """Run ``fn(live)`` on the simulation thread between periods (tests inject faults this way)."""
        self._q.put(fn)
        self._wake.set()

    @property
    def latest_frame(self) -> bytes:
        """The last frame, ghost included (sent to a page when it connects)."""
        with self._lock:
            return self._latest_full

    def snapshot(self) -> dict:
        with self._lock:
            s = self.stats
            return {"frames": s.frames, "frame_bytes": s.frame_bytes, "commands": s.commands,
                    "refused": s.refused, "resets_diverged": s.resets_diverged, "lag_drops": s.lag_drops,
                    "clients": s.clients, "pushes": [p.as_dict() for p in s.pushes], "playing": self.playing,
                    "speed": self.speed, "t_s": self.live.time, "real_time_factor": self.rtf,
                    "motion": self.live.motion_id}

    def count_refused(self) -> None:
        with self._lock:
            self.stats.refused += 1

    def set_clients(self, n: int) -> None:
        with self._lock:
            self.stats.clients = n

    def state_message(self) -> str:
        lv = self.live
        return json.dumps({"type": "state", "playing": self.playing, "speed": self.speed,
                           "motion": lv.motion_id, "linearization": lv.linearization.value,
                           "cocontraction": lv.cocontraction.tolist(), "stiffness": lv.stiffness.tolist()})

    # --- the thread ------------------------------------------------------------------
    def _anchor(self) -> None:
        self._wall0, self._sim0 = time.perf_counter(), self.live.time

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._loop()
            except Exception as exc:  # noqa: BLE001 - the server must keep serving; say what happened
                self.emit(pr.event(f"internal error, simulation reset: {type(exc).__name__}: {exc}", "reset"))
                try:
                    self.live.reset()
                except Exception:  # noqa: BLE001
                    self.playing = False
                self._anchor()

    def _loop(self) -> None:
        next_frame = time.perf_counter()
        dt = self.live.dt
        while not self._stop.is_set():
            if self._drain():
                next_frame = time.perf_counter()  # show an applied command at once
            now = time.perf_counter()
            if self.playing:
                behind = self._sim0 + (now - self._wall0) * self.speed - self.live.time
                if behind > MAX_LAG:
                    with self._lock:
                        self.stats.lag_drops += 1
                    self._anchor()
                    behind = dt
                # at most two frames' worth per frame: a backlog is caught up within a few frames
                n = min(int(behind / dt + 1e-6), max(1, int(2 * self.period * self.speed / dt)))
                if n > 0:
                    self._advance(n)
            now = time.perf_counter()
            self._rtf_samples.append((now, self.live.time if self.playing else math.nan))
            if now >= next_frame:
                self._update_rtf(now)
                if self._dirty:
                    self._publish()
                next_frame += self.period
                if next_frame < now:
                    next_frame = now + self.period
            # asleep until the next frame (or a command): the core loop then steps the frame's periods
            # in one call, whose fixed cost (~0.1-0.3 ms) a wake every few periods would pay again and again
            wait = next_frame - time.perf_counter()
            self._wake.wait(max(0.0, wait))
            self._wake.clear()

    def _update_rtf(self, now: float) -> None:
        s = [(w, t) for w, t in self._rtf_samples if now - w <= 1.0 and not math.isnan(t)]
        rtf = 0.0
        if self.playing and len(s) >= 2 and s[-1][0] > s[0][0]:
            rtf = max(0.0, (s[-1][1] - s[0][1]) / (s[-1][0] - s[0][0]))
        self.rtf = rtf

    def _drain(self) -> bool:
        """Apply the queued commands; whether there were any."""
        any_ = False
        while True:
            try:
                item = self._q.get_nowait()
            except queue.Empty:
                return any_
            any_ = True
            if callable(item):
                item(self.live)
                self._dirty = True
                continue
            try:
                self._apply(item)
            except LimbctlError as exc:  # a valid message the state refuses (e.g. unknown motion file)
                self.emit(pr.event(str(exc), "refused"))
                continue
            with self._lock:
                self.stats.commands += 1
                self.ack = max(self.ack, item.seq)
            self._dirty = True

    def _apply(self, c: pr.Command) -> None:
        lv, Op = self.live, pr.Op
        if c.op is Op.PLAY:
            self.playing = True
            self._anchor()
        elif c.op is Op.PAUSE:
            self.playing = False
        elif c.op is Op.RESET:
            lv.reset()
            self._anchor()
            with self._lock:
                self.stats.pushes = [p for p in self.stats.pushes if p.done]
        elif c.op is Op.STEP:
            self._advance(c.n)
            self._anchor()
        elif c.op is Op.SPEED:
            self.speed = c.value
            self._anchor()
        elif c.op is Op.MOTION:
            lv.set_motion(c.name)
        elif c.op is Op.PUSH:
            pre = max([d for _, d in self._recent], default=lv.deviation_deg())
            lv.push(c.name, c.force, c.duration)
            rec = PushRecord(c.seq, c.name, c.force, c.duration, lv.time, pre, pre, lv.time)
            with self._lock:
                self.stats.pushes = (self.stats.pushes + [rec])[-20:]
        elif c.op is Op.COCONTRACTION:
            lv.set_cocontraction(c.group, c.value)
        elif c.op is Op.STIFFNESS:
            lv.set_stiffness(c.group, c.value)
        elif c.op is Op.LINEARIZATION:
            lv.set_linearization(c.linearization)
        self.emit(self.state_message())

    def _advance(self, n: int) -> None:
        lv = self.live
        try:
            lv.step(n)  # one call: the core loop advances a whole chunk at once
            t, dev = lv.trace()  # the deviation at the start of each period, watched every WATCH_PERIODS
            for i in range(WATCH_PERIODS, t.size, WATCH_PERIODS):
                self._watch(float(t[i]), float(dev[i]))
            self._watch(lv.time, lv.deviation_deg())
        except (SimulationDiverged, LimbctlError) as exc:
            lv.reset()
            self._anchor()
            with self._lock:
                self.stats.resets_diverged += 1
                for p in self.stats.pushes:
                    p.done = True
            self.emit(pr.event(f"the simulation diverged and was reset: {str(exc).split(';')[0]}", "reset"))
        self._dirty = True

    def _watch(self, t: float, dev: float) -> None:
        self._recent.append((t, dev))
        while self._recent and self._recent[0][0] < t - 0.2:
            self._recent.popleft()
        msgs = []
        with self._lock:
            for p in self.stats.pushes:
                if p.done:
                    continue
                if dev > p.peak_deg:
                    p.peak_deg, p.t_peak = dev, t
                if t >= p.t0 + p.duration and p.recovered_s is None and dev <= p.pre_deg + RECOVERY_TOL_DEG \
                        and p.peak_deg > p.pre_deg + RECOVERY_TOL_DEG:
                    p.recovered_s, p.done = t - p.t0, True
                    msgs.append(f"push on {p.body}: deviation {p.peak_deg - p.pre_deg:.3g} deg, recovered in "
                                f"{p.recovered_s:.3g} s")
                elif t - p.t0 > RECOVERY_WINDOW:
                    p.done = True
                    if p.peak_deg > p.pre_deg + RECOVERY_TOL_DEG:
                        msgs.append(f"push on {p.body}: deviation {p.peak_deg - p.pre_deg:.3g} deg, not recovered "
                                    f"within {RECOVERY_WINDOW:g} s")
                    else:
                        msgs.append(f"push on {p.body}: deviation under {RECOVERY_TOL_DEG:g} deg")
        for m in msgs:
            self.emit(pr.event(m))

    def _publish(self) -> None:
        f = self.live.frame()
        ghost_changed = self._last_ghost is None or not np.allclose(f.ghost_pose, self._last_ghost, atol=1e-6, rtol=0)
        with self._lock:
            number = self.stats.frames + 1
            full = pr.encode_frame(f, number, self.ack, self.rtf, self.playing, ghost=True)
            send_ghost = ghost_changed or number % GHOST_KEYFRAME == 0
            data = full if send_ghost else pr.encode_frame(f, number, self.ack, self.rtf, self.playing, ghost=False)
            self.stats.frames = number
            self.stats.frame_bytes = len(data)
            self._latest_full = full
        self._last_ghost = f.ghost_pose
        self._dirty = self.playing  # a running simulation changes every frame
        self.emit(data)


class LiveServer:
    """The HTTP + WebSocket front of a :class:`Runner` (``/``, ``/ws``, ``/stats``).

    Parameters
    ----------
    live : LiveAvatar
    host, port : str, int
        Where to listen; port 0 picks a free one (see :attr:`port` once started).
    autoplay : bool
        Play as soon as the first page connects (``limbctl serve`` unless ``--paused``); else paused
        until a page's Play.
    """

    def __init__(self, live: LiveAvatar, host: str = "127.0.0.1", port: int = 8080, autoplay: bool = False):
        self.live = live
        self.host, self.port = host, port
        self.loopback = is_loopback(host)
        """Whether ``host`` is a loopback address: only this machine can reach it (:meth:`_origin_ok`)."""
        self._autoplay = autoplay
        # a LiveModel (serve --model) describes its own scene; the avatar's is live.describe's
        self.scene_json = json.dumps(live.describe() if hasattr(live, "describe") else describe(live))
        self.runner = Runner(live, emit=self._emit)
        self._clients: set = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._thread: threading.Thread | None = None
        self._stopped: asyncio.Event | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    # --- from the runner thread --------------------------------------------------------
    def _emit(self, message) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._broadcast, message)
            except RuntimeError:  # the loop closed meanwhile
                pass

    def _broadcast(self, message) -> None:
        from websockets.asyncio.server import broadcast

        ok = [c for c in self._clients
              if isinstance(message, str) or c.transport is None
              or c.transport.get_write_buffer_size() < SLOW_CLIENT_BYTES]
        broadcast(ok, message)

    # --- HTTP and WebSocket --------------------------------------------------------------
    def _origin_ok(self, origin: str) -> bool:
        """Whether a page from ``origin`` may open the WebSocket.

        Listening on a loopback address (:func:`is_loopback`: 127.0.0.1, 127.1, 127.0.0.2, ::1,
        localhost, ...), only this server's own pages may: ``http://`` at this port on a loopback
        address literal, ``localhost`` or the ``--host`` given (a page of any other site open in the
        user's browser could otherwise drive the simulation: cross-site WebSocket hijacking; a name
        is not resolved, so that one rebound to 127.0.0.1 stays refused); clients that send no Origin
        (not browsers) are let in. On any other address everyone on the network may already, as the
        command's warning says.
        """
        if not self.loopback:
            return True
        u = urllib.parse.urlsplit(origin)
        try:
            port = u.port if u.port is not None else 80
        except ValueError:  # a port that is not a number
            return False
        if u.scheme != "http" or port != self.port or not u.hostname:
            return False
        if u.hostname in ("localhost", self.host.lower()):
            return True
        try:
            return ipaddress.ip_address(u.hostname).is_loopback
        except ValueError:  # a name: not resolved
            return False

    def _process_request(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?")[0]
        if path == "/ws":
            origin = request.headers.get("Origin")
            if origin is not None and not self._origin_ok(origin):
                return connection.respond(403, f"origin {origin} may not control this simulation\n")
            return None
        if path == "/stats":
            body, ctype = json.dumps(self.runner.snapshot()).encode(), "application/json"
        elif path in STATIC:
            name, ctype = STATIC[path]
            body = static_file(name)
        else:
            return connection.respond(404, "not found\n")
        headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-store"), ("Connection", "close")])
        return Response(200, "OK", headers, body)

    async def _handler(self, ws) -> None:
        self._clients.add(ws)
        self.runner.set_clients(len(self._clients))
        if self._autoplay:  # the first page to connect starts the motion from its beginning
            self._autoplay = False
            self.runner.submit(pr.Command(pr.Op.PLAY))
        try:
            await ws.send(self.scene_json)
            await ws.send(self.runner.state_message())
            frame = self.runner.latest_frame
            if frame:
                await ws.send(frame)
            async for msg in ws:
                try:
                    cmd = pr.parse_command(msg, self.live.push_bodies, self.live.motions,
                                           getattr(self.live, "force_max", pr.FORCE_MAX),
                                           getattr(self.live, "group_choices", None), self.live.welded_bodies)
                except pr.Refused as exc:
                    self.runner.count_refused()
                    await ws.send(pr.event(f"refused: {exc}", "refused"))
                    continue
                self.runner.submit(cmd)
        except Exception as exc:  # a client's socket failing must not disturb the others
            from websockets.exceptions import ConnectionClosed

            if not isinstance(exc, ConnectionClosed):
                raise
        finally:
            self._clients.discard(ws)
            self.runner.set_clients(len(self._clients))

    async def serve_forever(self, ready=None) -> None:
        """Listen until :meth:`close` (or the task is cancelled); ``ready()`` once bound."""
        from websockets.asyncio.server import serve

        self._loop = asyncio.get_running_loop()
        self._stopped = asyncio.Event()
        try:
            server = await serve(self._handler, self.host, self.port, process_request=self._process_request,
                                 max_size=pr.MAX_SOCKET_MESSAGE_BYTES, ping_interval=5, ping_timeout=10)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise LimbctlError(f"--port: port {self.port} on {self.host} is in use; choose another "
                                   "with --port") from None
            raise LimbctlError(f"--host/--port: cannot listen on {self.host}:{self.port} "
                               f"({exc.strerror or exc})") from None
        self._server = server
        self.port = server.sockets[0].getsockname()[1]
        self.runner.start()
        if ready is not None:
            ready()
        try:
            await self._stopped.wait()
        finally:
            self.runner.stop()
            server.close()
            await server.wait_closed()

    def close(self) -> None:
        """Stop serving (from any thread)."""
        loop, ev = self._loop, self._stopped
        if loop is not None and ev is not None and not loop.is_closed():
            loop.call_soon_threadsafe(ev.set)

    # --- in a background thread (tests, measurements) ------------------------------------
    def start_background(self, timeout: float = 20.0) -> "LiveServer":
        """Serve from a daemon thread; returns once listening (raises what binding raised)."""
        bound = threading.Event()
        err: list = []

        def main():
            try:
                asyncio.run(self.serve_forever(ready=bound.set))
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                err.append(exc)
                bound.set()

        self._thread = threading.Thread(target=main, name="limbctl-serve-http", daemon=True)
        self._thread.start()
        if not bound.wait(timeout):
            raise LimbctlError(f"serve: not listening after {timeout:g} s")
        if err:
            raise err[0]
        return self

    def stop_background(self) -> None:
        self.close()
        if self._thread is not None:
            self._thread.join(timeout=10)
