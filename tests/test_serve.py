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
    ({"type": "push", "body": "wing", "force": [0, 10, 0], "duration": 0.1}, "body must be one of"),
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
    assert not lv.frame().pushing and np.all(lv.plant.data.xfrc_applied == 0.0)


def test_user_stiffness_and_group_masks():
    lv = LiveAvatar("wave")
    lv.set_stiffness(Group.ARM_R, 40.0)
    lv.set_cocontraction(Group.LEG_L, 0.2)
    lv.step(2)
    arm_r = np.array([g is Group.ARM_R for g in lv.groups])
    assert np.all(lv.controller.stiffness[arm_r] == 40.0) and np.all(lv.controller.stiffness[~arm_r] == 0.0)
    assert arm_r.sum() == 5 and np.sum(lv.controller.cocontraction == 0.2) == 5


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
        time.sleep(1.0)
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


def test_binary_messages_and_non_json_are_refused():
    with pytest.raises(pr.Refused, match="binary"):
        pr.parse_command(b"\x00\x01", BODIES, MOTIONS)


# --- the command ---------------------------------------------------------------------------
def test_cli_not_available_flags_and_port_in_use(capsys):
    assert main(["serve", "--bvh", "clip.bvh"]) == 2
    assert "not available yet" in capsys.readouterr().err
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
    from limbctl.io import html

    out = tmp_path / "run"
    assert main(["animate", "--motion", "wave", "--duration", "0.2", "--out", str(out), "--no-video", "--html",
                 "--quiet"]) == 0
    text = (out / "motion.html").read_text()
    assert '"three": "data:text/javascript;base64,' in text and 'src="http' not in text
    assert text.count("</script>") == 3  # importmap, data, module; nothing in the data closes a block early
    with pytest.raises(pr.LimbctlError, match="body_pose must have shape"):
        html.replay_html({"bodies": ["a"], "markers": []}, 30, np.zeros((2, 3, 7)), np.zeros((2, 0)))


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
    assert p.returncode == 0 and out.strip() == "limbctl serve: stopped"
    assert "anyone" in err and "control the simulation" in err and len(err.strip().splitlines()) == 1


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
