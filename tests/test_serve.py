"""`limbctl serve` without a browser: message validation, frames, the simulation thread, two sockets."""

import asyncio
import json
import math
import time

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.control.controller import Linearization
from limbctl.errors import SimulationDiverged
from limbctl.serve import protocol as pr
from limbctl.serve.live import Group, LiveAvatar, describe
from limbctl.serve.server import MAX_LAG, LiveServer, Runner

BODIES = ("torso", "hand_r")
MOTIONS = ("wave", "throw")


def parse(msg):
    return pr.parse_command(msg if isinstance(msg, str) else json.dumps(msg), BODIES, MOTIONS)


@pytest.fixture(scope="module")
def live():
    return LiveAvatar("wave")


# --- validation --------------------------------------------------------------------------
@pytest.mark.parametrize("msg, words", [
    ({"type": "push", "body": "hand_r", "force": [0, pr.FORCE_MAX * 1.01, 0], "duration": 0.1}, "magnitude"),
    ('{"type": "push", "body": "hand_r", "force": [NaN, 0, 0], "duration": 0.1}', "NaN"),
    ('{"type": "push", "body": "hand_r", "force": [1e400, 0, 0], "duration": 0.1}', "finite"),
    ({"type": "push", "body": "hand_r", "force": [None, 0, 0], "duration": 0.1}, "finite"),
    ({"type": "push", "body": "hand_r", "force": [1, 2], "duration": 0.1}, "3 numbers"),
    ({"type": "push", "body": "wing", "force": [0, 10, 0], "duration": 0.1}, "unknown body 'wing'; allowed: torso"),
    ({"type": "push", "body": "hand_r", "force": [0, 10, 0], "duration": 0}, "duration"),
    ({"type": "push", "body": "hand_r", "force": [0, 10, 0], "duration": 5}, "duration"),
    ({"type": "speed", "value": 10}, "[0.1, 4]"),
    ({"type": "speed", "value": True}, "number"),
    ({"type": "stiffness", "group": "arm_r", "value": pr.STIFFNESS_MAX + 1}, "value must be within"),
    ({"type": "stiffness", "group": "tail", "value": 10}, "group must be one of"),
    ({"type": "cocontraction", "group": "all", "level": -0.1}, "level"),
    ({"type": "motion", "name": "/etc/passwd"}, "name must be one of"),
    ({"type": "linearization", "mode": "both"}, "mode"),
    ({"type": "step", "n": 10**6}, "n must be"),
    ({"type": "fly"}, "type must be one of"),
    ("not json", "not JSON"),
    ("[1, 2]", "object"),
    (json.dumps({"type": "play", "pad": "x" * pr.MAX_MESSAGE_BYTES}), "longer"),
])
def test_bad_messages_are_refused_with_the_field_named(msg, words):
    with pytest.raises(pr.Refused) as exc:
        parse(msg)
    assert words in str(exc.value), str(exc.value)
    assert "\n" not in str(exc.value)  # one line, shown as is in the page


def test_good_messages_parse_to_commands():
    c = parse({"type": "push", "body": "hand_r", "force": [0, 150, -20], "duration": 0.1, "seq": 7})
    assert (c.op, c.name, c.force, c.duration, c.seq) == (pr.Op.PUSH, "hand_r", (0.0, 150.0, -20.0), 0.1, 7)
    assert parse({"type": "stiffness", "group": "arm_r", "value": 50}).group is Group.ARM_R
    assert parse({"type": "linearization", "mode": "planned"}).linearization is Linearization.PLANNED
    assert parse({"type": "speed", "value": 4}).value == 4.0  # the bound itself is allowed


# --- frames ------------------------------------------------------------------------------
def test_frame_round_trip_and_size(live):
    f = live.frame()
    data = pr.encode_frame(f, 12, 34, 0.98, True, ghost=True)
    lean = pr.encode_frame(f, 13, 34, 0.98, True, ghost=False)
    # the layout of limbctl.serve.protocol: 28 + 2 * 15 * 28 + 2 * 50 + 4 B; the issue asks "well under 2 KB"
    assert (len(data), len(lean)) == (972, 552)
    d = pr.decode_frame(data)
    assert (d["number"], d["ack"]) == (12, 34)
    # float32 of positions [m] and unit quaternions: 1e-6 covers the rounding
    np.testing.assert_allclose(d["body_pose"], f.body_pose, atol=1e-6, rtol=0)
    np.testing.assert_allclose(d["ghost_pose"], f.ghost_pose, atol=1e-6, rtol=0)
    np.testing.assert_allclose(d["activation"], f.activation, atol=0.5 / 255 + 1e-12, rtol=0)  # uint8 steps
    assert "ghost_pose" not in pr.decode_frame(lean)


def test_scene_describes_every_body_and_two_markers_per_joint(live):
    d = describe(live)
    assert len(d["markers"]) == 2 * len(live.joint_names) == 50
    assert {g["body"] for g in d["geoms"] if g["body"] >= 0} == set(range(len(live.body_names)))


# --- the live simulation -------------------------------------------------------------------
def test_push_deviates_and_the_avatar_recovers():
    lv = LiveAvatar("wave")
    lv.step(200)
    pre = lv.deviation_deg()
    lv.push("hand_r", [0.0, 150.0, 0.0], 0.1)
    dev = []
    for _ in range(150):
        lv.step(10)
        dev.append(lv.deviation_deg())
    dev = np.array(dev)
    # 150 N for 0.1 s on the hand moves it tens of degrees off the reference (measured 35 deg) ...
    assert dev.max() > pre + 10.0
    # ... and the feedback brings it back within 1 deg of its pre-push level (measured ~0.5 s)
    assert dev[-20:].max() < pre + 1.0
    assert not lv.frame().pushing and np.all(lv.state.data.xfrc_applied == 0.0)


def test_user_stiffness_and_group_masks():
    lv = LiveAvatar("wave")
    lv.set_stiffness(Group.ARM_R, 40.0)
    lv.set_cocontraction(Group.LEG_L, 0.2)
    lv.step(2)
    arm_r = np.array([g is Group.ARM_R for g in lv.groups])
    assert np.all(lv.state.stiffness[arm_r] == 40.0) and np.all(lv.state.stiffness[~arm_r] == 0.0)
    assert arm_r.sum() == 5 and np.sum(lv.state.cocontraction == 0.2) == 5


def test_the_page_sets_targets_through_the_loop(monkeypatch):
    """The live avatar does not write the state's targets from outside: it calls the loop's setters,
    which validate them (issue 18, item 3)."""
    from limbctl.loop.muscle_loop import MuscleLoop

    calls = []
    for name in ("set_stiffness", "set_cocontraction"):
        orig = getattr(MuscleLoop, name)
        monkeypatch.setattr(MuscleLoop, name, lambda self, state, v, dofs=None, _o=orig, _n=name:
                            (calls.append(_n), _o(self, state, v, dofs))[1])
    lv = LiveAvatar("wave")
    calls.clear()
    lv.set_stiffness(Group.ARM_R, 40.0)
    lv.set_cocontraction(Group.LEG_L, 0.2)
    assert calls == ["set_stiffness", "set_cocontraction"]


def _wait(pred, timeout=10.0):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_runner_follows_wall_clock_and_resets_on_divergence():
    events = []
    r = Runner(LiveAvatar("wave"), emit=lambda m: events.append(m) if isinstance(m, str) else None)
    r.start()
    try:
        r.submit(pr.Command(pr.Op.PLAY, 1))
        assert _wait(lambda: r.live.time > 0.3)
        w0, s0 = time.perf_counter(), r.live.time
        # a window of 0.5 s of simulated time, waited on by the simulation's own clock (not a sleep)
        assert _wait(lambda: r.live.time > s0 + 0.5)
        ds, dw = r.live.time - s0, time.perf_counter() - w0
        # locked to wall clock: at 1x simulated time never runs ahead of it (it may catch up at most the
        # MAX_LAG backlog it had at the start, plus one 10 ms chunk); it falls behind only on a loaded
        # machine, by dropped backlog, counted in lag_drops
        assert ds <= dw + MAX_LAG + 0.01, (ds, dw)
        assert ds > 0.5 * dw or r.snapshot()["lag_drops"] > 0, (ds, dw)
        # a force far beyond the page's bound (bypassing validation) diverges the simulation:
        # the runner resets it, says so, and keeps running
        r.call(lambda lv: lv.push("hand_r", [0.0, 1e6, 0.0], 0.2))
        assert _wait(lambda: r.snapshot()["resets_diverged"] == 1)
        assert any('"reset"' in e and "diverged" in e for e in events)
        t_reset = r.live.time
        assert _wait(lambda: r.live.time > t_reset + 0.1)  # still simulating
        # any other failure in the simulation thread: reset, said, and the thread lives on
        r.call(lambda lv: 1 / 0)
        assert _wait(lambda: any("internal error" in e and "ZeroDivisionError" in e for e in events))
        t1 = r.live.time
        assert _wait(lambda: r.live.time > t1 + 0.05)
    finally:
        r.stop()


def test_two_sockets_share_one_simulation_and_one_closing_leaves_the_other():
    from websockets.asyncio.client import connect

    srv = LiveServer(LiveAvatar("wave"), port=0).start_background()

    async def frames(ws, n):
        got = []
        while len(got) < n:
            m = await asyncio.wait_for(ws.recv(), 5)
            if isinstance(m, bytes):
                got.append(pr.decode_frame(m))
        return got

    async def run():
        url = f"ws://127.0.0.1:{srv.port}/ws"
        async with connect(url) as a:
            async with connect(url) as b:
                await a.send(json.dumps({"type": "play", "seq": 1}))
                fa, fb = await asyncio.gather(frames(a, 10), frames(b, 10))
                # both see the same frames of one simulation
                assert {f["number"] for f in fa} & {f["number"] for f in fb}
                # Python's json writes NaN as the bare token NaN, which JSON does not allow
                await b.send(json.dumps({"type": "push", "body": "hand_r", "force": [0, 0, float("nan")],
                                         "duration": 0.1}))
                while True:
                    raw = await asyncio.wait_for(b.recv(), 5)
                    m = json.loads(raw) if isinstance(raw, str) else {}
                    if m.get("type") == "event" and m.get("level") != "info":
                        break
                assert m["level"] == "refused" and "NaN" in m["text"]
            last = (await frames(a, 1))[0]["number"]
            later = await frames(a, 5)  # b closed; a keeps receiving
            assert later[-1]["number"] > last
        return True

    try:
        assert asyncio.run(run())
        s = srv.runner.snapshot()
        assert s["refused"] == 1 and s["pushes"] == []  # the refused push was never applied
    finally:
        srv.stop_background()


def test_long_messages_are_refused_in_the_page_and_the_socket_stays_open():
    """Issue 17: a message over 4 KB closed the socket (1009 message too big) instead of being refused
    with a line; only one over MAX_SOCKET_MESSAGE_BYTES still closes it."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    srv = LiveServer(LiveAvatar("wave"), port=0).start_background()

    async def run():
        url = f"ws://127.0.0.1:{srv.port}/ws"
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "play", "pad": "x" * 5000}))
            while True:
                m = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(m, str) and json.loads(m)["type"] == "event":
                    break
            assert json.loads(m)["level"] == "refused" and f"longer than {pr.MAX_MESSAGE_BYTES} B" in m
            await ws.send(json.dumps({"type": "step", "n": 1, "seq": 9}))  # still open: the next is applied
            while not (isinstance(m, bytes) and pr.decode_frame(m)["ack"] == 9):
                m = await asyncio.wait_for(ws.recv(), 10)
        async with connect(url) as ws:
            await ws.send("x" * (pr.MAX_SOCKET_MESSAGE_BYTES + 1))
            with pytest.raises(ConnectionClosed) as exc:
                while True:
                    await asyncio.wait_for(ws.recv(), 10)
            assert exc.value.rcvd.code == 1009

    try:
        asyncio.run(run())
        assert srv.runner.snapshot()["refused"] == 1
    finally:
        srv.stop_background()


def test_autoplay_starts_the_motion_when_the_first_page_connects():
    """Issue 17: ``serve`` opened paused (``t 0.00 s``); the command plays on open unless --paused."""
    from websockets.asyncio.client import connect

    for autoplay in (True, False):
        srv = LiveServer(LiveAvatar("wave"), port=0, autoplay=autoplay).start_background()
        try:
            assert not srv.runner.snapshot()["playing"]  # nothing runs before a page is there
            assert asyncio.run(_opens(f"ws://127.0.0.1:{srv.port}/ws", None)) is autoplay
        finally:
            srv.stop_background()


def test_a_push_on_the_welded_pelvis_is_refused_with_the_reason(live):
    """Issue 17: the avatar's pelvis is welded to the world; a push on it was accepted and moved nothing.
    One check (limbctl.perturbations.check_push_body) refuses it in the page, live and in a run."""
    from limbctl.errors import LimbctlError
    from limbctl.experiments import avatar_motion as am
    from limbctl.perturbations import parse as parse_perturb

    assert live.welded_bodies == ("pelvis",) and "pelvis" not in live.push_bodies
    assert describe(live)["push_bodies"] == list(live.push_bodies)  # the page's picker
    msg = json.dumps({"type": "push", "body": "pelvis", "force": [0, 100, 0], "duration": 0.1})
    with pytest.raises(pr.Refused, match="body 'pelvis' is welded to the world .*: a push on it moves nothing"):
        pr.parse_command(msg, live.push_bodies, live.motions, welded=live.welded_bodies)
    with pytest.raises(LimbctlError, match="'pelvis' is welded"):
        live.push("pelvis", [0.0, 100.0, 0.0], 0.1)
    with pytest.raises(LimbctlError, match="perturbation: body 'pelvis' is welded"):
        pelvis = parse_perturb("push:pelvis:0.01:0.01:0,20,0", 0.05)
        am.run(am.config(motion="wave", duration=0.05, perturbations=pelvis), warm_up=False)


def test_binary_messages_and_non_json_are_refused():
    with pytest.raises(pr.Refused, match="binary"):
        pr.parse_command(b"\x00\x01", BODIES, MOTIONS)


# --- the command ---------------------------------------------------------------------------
def test_cli_unknown_model_and_port_in_use(capsys):
    assert main(["serve", "--model", "myo:elbow"]) == 2
    assert "not a known MyoSuite model" in capsys.readouterr().err
    srv = LiveServer(LiveAvatar("wave"), port=0).start_background()
    try:
        assert main(["serve", "--port", str(srv.port)]) == 2
        err = capsys.readouterr().err.strip()
        assert f"port {srv.port}" in err and "in use" in err and len(err.splitlines()) == 1
    finally:
        srv.stop_background()


def test_force_bound_is_recoverable_by_construction():
    """The stated bound is below what diverges: at FORCE_MAX for 0.2 s the avatar stays sound."""
    lv = LiveAvatar("wave")
    lv.step(100)
    lv.push("hand_r", [0.0, pr.FORCE_MAX, 0.0], 0.2)
    try:
        lv.step(600)
    except SimulationDiverged as exc:  # pragma: no cover - the failure this test exists for
        pytest.fail(f"a push within the page's bound diverged: {exc}")
    assert math.isfinite(lv.deviation_deg())


def test_motion_file_is_offered_and_selectable(tmp_path):
    f = tmp_path / "reach.toml"
    f.write_text('name = "reach"\n[[pose]]\nname = "up"\nmove = 0.3\njoints = { shoulder_flex_r = 40 }\n')
    lv = LiveAvatar(str(f))
    assert lv.motions[-1] == str(f) and describe(lv)["motion"] == str(f)
    lv.set_motion("wave")
    assert lv.motion_id == "wave" and lv.motion.name == "wave"
    with pytest.raises(pr.LimbctlError, match="motion must be one of"):
        lv.set_motion(str(tmp_path / "other.toml"))  # only the server's list, never a new path


def test_animate_html_writes_one_self_contained_file(tmp_path):
    from limbctl.serve import replay

    out = tmp_path / "run"
    assert main(["animate", "--motion", "wave", "--duration", "0.2", "--out", str(out), "--no-video", "--html",
                 "--quiet"]) == 0
    text = (out / "motion.html").read_text()
    assert '"three": "data:text/javascript;base64,' in text and 'src="http' not in text
    assert text.count("</script>") == 3  # importmap, data, module; nothing in the data closes a block early
    with pytest.raises(pr.LimbctlError, match="body_pose must have shape"):
        replay.replay_html({"bodies": ["a"], "markers": []}, 30, np.zeros((2, 3, 7)), np.zeros((2, 0)))


def test_other_host_warns_and_ctrl_c_stops_in_one_line():
    import os
    import signal
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "limbctl.cli", "serve", "--host", "0.0.0.0", "--port", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = p.stdout.readline()
        assert line.startswith("limbctl serve: open http://0.0.0.0:")
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130 and out.strip() == "limbctl serve: stopped"  # 128 + SIGINT, as every command
    assert "anyone" in err and "control the simulation" in err and len(err.strip().splitlines()) == 1


def spawn_serve(*args):
    """``limbctl serve ARGS --port 0`` in a child process: ``(process, its first line on stdout)``."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = str(Path(__file__).resolve().parents[1] / "src")
    env = dict(os.environ, PYTHONPATH=src + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-m", "limbctl.cli", "serve", *args, "--port", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    return p, p.stdout.readline()


def stop(p) -> str:
    """End a :func:`spawn_serve` child (SIGTERM: no Ctrl-C handling involved); its stderr."""
    p.terminate()
    try:
        return p.communicate(timeout=30)[1]
    finally:
        if p.poll() is None:
            p.kill()


async def _opens(url, origin):
    """The playing flag of the server at ``url`` after one step, from a page of ``origin``; None if the
    socket is refused (HTTP 403)."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import InvalidStatus

    try:
        async with connect(url, origin=origin) as ws:
            assert json.loads(await ws.recv())["type"] == "scene"
            await ws.send(json.dumps({"type": "step", "n": 1, "seq": 1}))
            state = None
            while True:  # the state sent as the step was applied: the last before the frame that acks it
                m = await asyncio.wait_for(ws.recv(), 10)
                if isinstance(m, str):
                    state = json.loads(m) if json.loads(m)["type"] == "state" else state
                elif pr.decode_frame(m)["ack"] >= 1:
                    return state["playing"]
    except InvalidStatus as exc:
        assert exc.response.status_code == 403
        return None


@pytest.mark.parametrize("host, loopback", [
    ("127.0.0.1", True), ("127.1", True), ("127.0.0.2", True), ("localhost", True), ("::1", True),
    ("::ffff:127.0.0.1", True), ("0.0.0.0", False), ("", False), ("::", False),
])
def test_loopback_is_decided_by_the_address_not_the_spelling(host, loopback):
    from limbctl.serve.server import is_loopback

    assert is_loopback(host) is loopback


def test_a_host_that_does_not_resolve_is_one_line_exit_2(capsys):
    assert main(["serve", "--host", "nosuch.invalid", "--port", "0"]) == 2  # .invalid never resolves
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--host: cannot resolve 'nosuch.invalid'" in err, err


@pytest.mark.parametrize("host, warned", [("127.0.0.2", False), ("0.0.0.0", True)])
def test_a_loopback_bind_of_any_spelling_refuses_other_sites_and_does_not_warn(host, warned):
    """Issue 17: ``--host 127.0.0.2`` (or 127.1) bound loopback but accepted a socket from
    ``Origin: http://evil.example`` (which could push at 5 kN), and printed the network warning."""
    p, line = spawn_serve("--host", host, "--paused")
    try:
        assert line.startswith(f"limbctl serve: open http://{host}:"), line
        port = int(line.split(f"http://{host}:")[1].split("/")[0])
        url = f"ws://{'127.0.0.1' if host == '0.0.0.0' else host}:{port}/ws"
        # a loopback bind: only the server's own pages; another address: anyone already, as the warning says
        assert asyncio.run(_opens(url, "http://evil.example")) is (False if warned else None)
        assert asyncio.run(_opens(url, f"http://{host}:{port}")) is False  # its own page; --paused: not playing
    finally:
        err = stop(p)
    assert ("anyone who can reach this address" in err) is warned, err


def test_origins_allowed_on_a_loopback_bind(live):
    srv = LiveServer(live, host="127.1", port=8090)  # not started: the check needs no socket
    assert srv.loopback
    for origin, ok in (("http://127.0.0.1:8090", True), ("http://127.0.0.2:8090", True), ("http://localhost:8090", True),
                       ("http://[::1]:8090", True), ("http://127.1:8090", True), ("http://evil.example", False),
                       ("http://evil.example:8090", False), ("http://127.0.0.1:8091", False),
                       ("https://127.0.0.1:8090", False), ("http://10.0.0.1:8090", False), ("null", False),
                       ("http://127.0.0.1:x", False)):
        assert srv._origin_ok(origin) is ok, origin


def test_pages_of_other_sites_may_not_open_the_socket():
    from websockets.asyncio.client import connect
    from websockets.exceptions import InvalidStatus

    srv = LiveServer(LiveAvatar("wave"), port=0).start_background()

    async def run():
        url = f"ws://127.0.0.1:{srv.port}/ws"
        with pytest.raises(InvalidStatus) as exc:  # cross-site WebSocket hijacking
            async with connect(url, origin="http://evil.example"):
                pass
        assert exc.value.response.status_code == 403
        async with connect(url, origin=f"http://127.0.0.1:{srv.port}") as ws:  # the server's own page
            assert json.loads(await ws.recv())["type"] == "scene"

    try:
        asyncio.run(run())
    finally:
        srv.stop_background()


# --- on the core loop: the same avatar as animate ------------------------------------------------
@pytest.mark.parametrize("motion", ["wave", "throw"])
def test_live_avatar_steps_the_core_loop_of_animate(motion):
    """LiveAvatar advances the core loop (MuscleLoop on the avatar's Hill pairs) along the FSM's rows as
    simulate_skeleton does: stepped in the server's chunk sizes, it gives animate's trajectory."""
    import itertools

    from limbctl.experiments import avatar_motion as am
    from limbctl.serve.live import SHORT_RANGE_STIFFNESS

    N = 3000  # 3 s: the wave's raise, waves and lower; the throw's wind-up and throw
    res, _, _ = am.run(am.config(motion=motion, duration=N * 1e-3, short_range_stiffness=SHORT_RANGE_STIFFNESS),
                       warm_up=False)
    lv = LiveAvatar(motion, loop=False)
    sizes = itertools.cycle((17, 1, 5, 250, 33))  # display frames at 1x and 2x, single steps, a long step
    k, worst, worst_e = 0, 0.0, 0.0
    while k < N:
        n = min(next(sizes), N - k)
        lv.step(n)
        k += n
        worst = max(worst, float(np.abs(lv.q - res.position[k]).max()))
        worst_e = max(worst_e, float(np.abs(lv.frame().excitation - res.excitation[k - 1]).max()))
    # the same kernels on the same rows, the FSM asked at the same instants: equal to rounding (measured
    # 0, bitwise). The Python-stepped LiveAvatar it replaces differed by 0.01 rad (motion times not
    # rounded to whole periods, its own Python period)
    assert worst <= 1e-12 and worst_e <= 1e-12, (worst, worst_e)
    assert math.degrees(float(np.abs(res.position - res.q_ref).max())) < 0.5  # and the run itself tracks


# --- a BVH clip ----------------------------------------------------------------------------------
CLIP_S, CLIP_FPS = 3.0, 30
CLIP_SINES = {"shoulder_flex_r": (40.0, 30.0, 0.5, 0.0), "elbow_flex_r": (70.0, 40.0, 0.5, 1.0),
              "shoulder_abd_l": (45.0, 25.0, 0.4, 2.0), "knee_flex_l": (30.0, 20.0, 0.6, 0.5),
              "spine_twist": (0.0, 15.0, 0.3, 0.0)}
"""The synthetic clip's moving joints: centre, amplitude [deg], frequency [Hz], phase [rad]."""


def clip_angles(t):
    """The synthetic clip's avatar angles at times ``t`` [s], ``(len(t), 25)`` [rad]."""
    from test_mocap import J, NAMES

    q = np.zeros((t.size, len(NAMES)))
    for name, (c, a, f, ph) in CLIP_SINES.items():
        q[:, J[name]] = np.radians(c + a * np.sin(2 * np.pi * f * t + ph))
    return q


def write_clip(path):
    """A CMU-named BVH clip of :data:`CLIP_SINES` by the independent writer of ``tests/test_mocap.py``."""
    from test_mocap import _clip_text, _cmu_names

    t = np.arange(int(CLIP_S * CLIP_FPS) + 1) / CLIP_FPS
    path.write_text(_clip_text(clip_angles(t), _cmu_names(), frame_time=1 / CLIP_FPS))
    return path


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from limbctl.serve.live import load_clip

    # unfiltered: the ghost is then the clip's own angles to the file's rounding (at the default 6 Hz low-pass,
    # tests/test_lowpass.py's, the first frames differ by up to 0.05 deg: the filter's start transient)
    return load_clip(str(write_clip(tmp_path_factory.mktemp("clip") / "sines.bvh")), lowpass_hz=0.0)


def test_clip_is_the_retargeted_reference_the_ghost_shows_and_the_avatar_follows(clip):
    lv = LiveAvatar(clip=clip)
    assert lv.motion_id == clip.name and lv.motions[-1] == clip.name and lv.motions[:3] == ("star", "throw", "wave")
    assert describe(lv)["motion_labels"][-1] == "clip: sines.bvh"
    nb = lv.playback.nb  # the blend in from the clip's first pose at rest
    frame_every = round(1 / (CLIP_FPS * lv.dt))
    dev, err_known = [], []
    for _ in range((nb + clip.q.shape[0] - 1) // frame_every):
        lv.step(frame_every)
        k = lv.state.period_index
        j = lv.playback.clip_row(k)
        if j >= 0:
            f = lv.frame()
            # the ghost is the clip: the retargeted sample, and at the clip's frames its known angles
            # (retargeting is exact to the file's rounding, 1e-3 deg: tests/test_mocap.py)
            np.testing.assert_array_equal(f.qpos_ref[lv.model.qadr], clip.q[j])
            err_known.append(np.abs(clip.q[j] - clip_angles(np.array([j * lv.dt]))[0]).max())
            if j * lv.dt >= 0.5:  # settled from the blend in
                dev.append(lv.deviation_deg())
    assert math.degrees(max(err_known)) < 1e-3
    # the muscles follow the clip: the clip is 5 sines of up to 40 deg at <= 0.6 Hz, within the
    # muscles' strength; the loop's error is that of eq. 4's poles at -20 rad/s (measured 0.05 deg)
    assert len(dev) > 50 and max(dev) < 0.5, max(dev)
    assert lv.phase() in ("clip", "back to the clip's start")


def test_clip_loops_is_pushable_and_switches_with_motions_from_the_current_pose(clip):
    lv = LiveAvatar("wave", clip=clip)
    assert lv.motion_id == "wave" and clip.name in lv.motions
    lv.step(1500)  # mid-wave, the arm up
    q_now = lv.q.copy()
    lv.set_motion(clip.name)
    # from the current pose: the clip's blend starts where the avatar is, so nothing jumps
    np.testing.assert_allclose(lv.q_ref(), q_now, atol=1e-12, rtol=0)
    dev = []
    for _ in range(150):
        lv.step(20)
        dev.append(lv.deviation_deg())
    # the blend is a 1 s quintic from the current pose and joint rates: tracked as the FSM's moves are
    # (measured 0.02 deg; starting it at rest instead, with the arm moving, gave 4.3 deg)
    assert max(dev) < 0.5, max(dev)
    # a push on the clip: knocked off by tens of degrees (measured 77), back within 1 deg (0.01)
    pre = lv.deviation_deg()
    lv.push("hand_r", [0.0, 150.0, 0.0], 0.1)
    dev = []
    for _ in range(150):
        lv.step(10)
        dev.append(lv.deviation_deg())
    assert max(dev) > pre + 10.0 and max(dev[-20:]) < pre + 1.0
    # it loops: past the clip's end and the blend back, the clip plays again from its first sample
    n_cycle = clip.q.shape[0] - 1 + lv.playback.nb
    lv.step(n_cycle - (lv.state.period_index - lv.playback.k0 - lv.playback.nb) % n_cycle)
    assert lv.playback.clip_row(lv.state.period_index) == 0 and lv.deviation_deg() < 0.5
    # and back to a shipped motion from the current pose
    q_now = lv.q.copy()
    lv.set_motion("throw")
    np.testing.assert_allclose(lv.q_ref(), q_now, atol=1e-12, rtol=0)
    lv.step(1000)
    assert lv.motion_id == "throw" and lv.deviation_deg() < 1.0
    lv.reset()  # the throw's start pose; the clip's reset is its first frame
    lv.set_motion(clip.name)
    lv.reset()
    np.testing.assert_array_equal(lv.q, clip.q[0])


def test_serve_bvh_bad_clip_and_clip_flags_without_a_clip_are_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.bvh"
    bad.write_text(write_clip(tmp_path / "ok.bvh").read_text().split("MOTION")[0])
    text = (tmp_path / "ok.bvh").read_text()
    huge_frame_time = tmp_path / "weeks.bvh"  # a BVH Frame Time of 1e6 s (a traceback: 805 GiB asked for)
    huge_frame_time.write_text(text.replace("Frame Time: 0.03333333", "Frame Time: 1e6"))
    huge_offset = tmp_path / "far.bvh"  # OFFSET 0 1e308 0 (a traceback: no determinant in the rest alignment)
    i = text.index("OFFSET", text.index("JOINT"))
    huge_offset.write_text(text[:i] + "OFFSET 0 1e308 0" + text[text.index("\n", i):])
    for argv, parts in ((["--bvh", str(bad)], [str(bad), "MOTION"]),
                        (["--bvh", str(tmp_path / "none.bvh")], ["--bvh", "no such file"]),
                        (["--bvh", str(tmp_path / "ok.bvh"), "--duration", "10"], ["--duration"]),
                        (["--bvh", str(tmp_path / "ok.bvh"), "--skeleton", "rigify"], ["map 'rigify'"]),
                        (["--bvh", str(huge_frame_time)], [str(huge_frame_time), "Frame Time must be within"]),
                        (["--bvh", str(huge_offset)], [str(huge_offset), "rest skeleton spans 1e+308"]),
                        (["--skeleton", "cmu"], ["--skeleton", "--bvh"])):
        assert main(["serve", *argv, "--port", "0"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), err
