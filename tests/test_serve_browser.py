"""`limbctl serve` and `animate --html` in a real browser: Debian's Chromium, headless, driven by Playwright.

Skipped with the reason shown when Playwright or ``chromium`` is missing, except under
``CI=true``, where a missing browser fails (``.ci/run`` installs it). Set
``LIMBCTL_SCREENSHOT_DIR`` to keep the page's screenshot (the README's figure).
"""

import io
import json
import math
import os
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from limbctl.serve import browser

WHY = browser.why_unavailable()
if WHY and os.environ.get("CI") == "true":
    raise RuntimeError(f"CI=true but the browser tests cannot run: {WHY}")
pytestmark = pytest.mark.skipif(WHY is not None, reason=f"browser tests skipped: {WHY}")

BACKGROUND = (0.93, 0.94, 0.96)  # scene.js's background colour
WAIT_MS = 60000
"""Longest wait for a page's or the server's state [ms]: a bound for a failure to show, not a timing (a
loaded 2-core machine runs the simulation and software WebGL several times slower than an idle one)."""


def pixels(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), float) / 255.0


def drawn_fraction(img: np.ndarray) -> float:
    """Share of pixels more than 0.1 away from the background (the body, the floor)."""
    return float(np.mean(np.max(np.abs(img - np.array(BACKGROUND)), axis=2) > 0.1))


def moved_share(a: np.ndarray, b: np.ndarray, cell: int = 16) -> float:
    """Share of ``cell`` x ``cell`` pixel blocks whose mean colour changed by more than 0.1: what moved
    between two pictures, blind to the resolution scene.js drew them at (its adaptive resolution, down to
    0.5 while drawing is slow, re-samples edges: the same picture drawn at 0.5 and at 1 differs by at most
    0.032 in a block's mean, no block counted, where 0.6% of the single pixels differ by over 0.1)."""
    h, w = (min(a.shape[0], b.shape[0]) // cell) * cell, (min(a.shape[1], b.shape[1]) // cell) * cell
    blocks = lambda x: x[:h, :w].reshape(h // cell, cell, w // cell, cell, 3).mean(axis=(1, 3))  # noqa: E731
    return float(np.mean(np.max(np.abs(blocks(a) - blocks(b)), axis=2) > 0.1))


def wait_until(pred, timeout=WAIT_MS / 1000):
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        v = pred()
        if v:
            return v
        time.sleep(0.05)
    return pred()


class Page:
    """A page and its console: errors (console.error, uncaught exceptions) are collected."""

    def __init__(self, ctx, url):
        self.page = ctx.new_page()
        self.errors = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(url)

    def stats(self):
        return self.page.evaluate("({frames: window.limbctl.frames, events: window.limbctl.events})")

    def wait(self, condition: str, arg=None, timeout: float = WAIT_MS):
        """Until ``condition`` (JavaScript, of ``s = window.limbctl`` and ``arg``) holds in the page, once
        it has received a frame."""
        js = f"(arg) => {{ const s = window.limbctl; return !!(s && s.lastFrame) && ({condition}); }}"
        self.page.wait_for_function(js, arg=arg, timeout=timeout)

    def wait_still(self):
        """Until the page, paused, has drawn the last frame it received at full resolution."""
        self.wait("s.drawn > 0 && !s.playing && s.scale === 1 && s.drawnT === s.lastFrame.t")


@pytest.fixture(scope="module", autouse=True)
def kernels_loaded():
    """Every Numba kernel the pages drive, compiled or loaded from the cache on throwaway simulations before
    any test waits (a fresh clone compiles for minutes on a loaded machine: inside a wait, it timed out)."""
    from limbctl.control.controller import Linearization
    from limbctl.serve.live import Group, LiveAvatar

    lv = LiveAvatar("wave")
    lv.step(5)
    lv.push("hand_r", [0.0, 10.0, 0.0], 0.002)
    lv.set_stiffness(Group.ARM_R, 10.0)
    lv.step(5)
    lv.set_linearization(Linearization.PLANNED)
    lv.step(5)
    try:
        import myo_sim  # noqa: F401
    except ImportError:
        return
    from limbctl.serve.live_model import LiveModel

    lm = LiveModel("myo:elbow_1dof6muscles")
    lm.step(5)
    lm.push(lm.push_bodies[0], [0.0, 0.0, 1.0], 0.002)
    lm.set_stiffness("all", 10.0)
    lm.step(5)


@pytest.fixture(scope="module")
def server():
    from limbctl.serve.live import LiveAvatar
    from limbctl.serve.server import LiveServer

    srv = LiveServer(LiveAvatar("wave"), port=0).start_background()
    yield srv
    srv.stop_background()


@pytest.fixture(scope="module")
def context():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        ctx = browser.launch(p)
        yield ctx
        ctx.close()


@pytest.fixture(scope="module")
def page(server, context):
    pg = Page(context, server.url)
    pg.page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=WAIT_MS)
    return pg


def server_stats(server):
    return json.loads(urllib.request.urlopen(server.url + "stats").read())


def canvas_png(pg):
    return pg.page.locator("#canvas").screenshot()


def test_page_loads_without_console_errors_and_renders_the_body(page):
    page.wait_still()
    img = pixels(canvas_png(page))
    # the body and the floor cover much of the canvas (measured 54%); a blank or failed WebGL canvas, 0
    assert drawn_fraction(img) > 0.05
    # the avatar has several colours (skin, left/right, markers): not one flat fill
    assert len(np.unique((img * 15).round().reshape(-1, 3), axis=0)) > 8
    assert page.errors == []


def test_play_advances_the_server_and_the_picture(server, page):
    page.wait_still()  # paused at the wave's start (the server's default: no autoplay)
    # played at a fifth of real time (the page's speed slider, in steps of 0.1), so the pause below may reach the
    # server up to 7 s (wall) after the page asked: at 1x, a pause 2 s late on a loaded machine reached it with the arm
    # lowered again and the picture as at the start (0.27 % of the blocks moved, 1 run of 10)
    page.page.locator("#speed").fill("0.2")
    assert wait_until(lambda: server_stats(server)["speed"] == 0.2)
    try:
        before = server_stats(server)["frames"]
        t0 = page.page.evaluate("window.limbctl.drawnT")
        shot0 = pixels(canvas_png(page))
        page.page.click("#play")
        assert wait_until(lambda: server_stats(server)["playing"])
        # the page pauses itself on the first frame it draws 1 s later (the wave has raised the arm, in 0.9 s):
        # pausing from here instead left the run going while this process waited on a loaded machine, and the
        # screenshot, taken while playing, could show another phase of the wave
        page.page.evaluate("""(t) => new Promise((done) => {
            const f = () => { const s = window.limbctl;
                if (s.drawnT !== null && s.drawnT >= t) { document.getElementById("play").click(); done(s.drawnT); }
                else requestAnimationFrame(f); };
            f(); })""", t0 + 1.0)
        assert wait_until(lambda: not server_stats(server)["playing"])
        page.wait_still()
        stats = server_stats(server)
        assert stats["frames"] > before
        # the arm stays raised (waving the forearm) from 0.9 s until 2.4 s into the wave (motions/wave.toml)
        shot1 = pixels(canvas_png(page))
        # the arm moved: a visible share of the picture changed (measured 2.3% of the 16-px blocks)
        assert moved_share(shot0, shot1) > 0.005, stats["t_s"]
        assert page.errors == []
    finally:  # the tests after this one play at 1x
        page.page.locator("#speed").fill("1")
        assert wait_until(lambda: server_stats(server)["speed"] == 1.0)


def test_push_from_the_page_deviates_and_recovers(server, page):
    if not server_stats(server)["playing"]:
        page.page.click("#play")
    page.page.select_option("#push-body", "hand_r")
    page.page.fill("#fy", "150")
    page.page.fill("#push-dur", "0.1")
    page.page.click("#push")
    rec = wait_until(lambda: [p for p in server_stats(server)["pushes"] if p["done"]])
    assert rec, server_stats(server)
    p = rec[-1]
    # 150 N for 0.1 s on the hand: tens of degrees off the reference (measured 35 deg), back within
    # the server's 1 deg recovery band in well under its 5 s window (measured 0.46 s)
    assert p["body"] == "hand_r" and p["deviation_deg"] > 10.0 and p["recovered_s"] is not None
    assert wait_until(lambda: any("recovered" in e["text"] for e in page.stats()["events"]))
    lat = page.page.evaluate("window.limbctl.pushLatencyMs")
    assert len(lat) >= 1
    shots = os.environ.get("LIMBCTL_SCREENSHOT_DIR")
    if shots:  # the README's figure: paused 80 ms into a push, the hand off its ghost
        page.page.click("#play")  # pause
        assert wait_until(lambda: not server_stats(server)["playing"])
        t_push = server_stats(server)["t_s"]
        page.page.click("#push")
        for _ in range(8):
            page.page.click("#step")
        # the page drew the 8th step (10 periods of 1 ms each; float32 time) at full resolution
        page.wait("Math.abs(s.drawnT - arg) < 1e-4 && s.scale === 1", t_push + 0.08)
        Path(shots).mkdir(parents=True, exist_ok=True)
        page.page.screenshot(path=str(Path(shots) / "serve.png"))
        page.page.click("#play")


@pytest.mark.parametrize("raw, words", [
    ('{"type": "push", "body": "hand_r", "force": [0, 1e9, 0], "duration": 0.1}', "magnitude"),
    ('{"type": "push", "body": "hand_r", "force": [NaN, 0, 0], "duration": 0.1}', "NaN"),
    ('{"type": "stiffness", "group": "arm_r", "value": 1e6}', "within"),
    ('{"type": "push", "body": "tail", "force": [0, 10, 0], "duration": 0.1}', "unknown body 'tail'"),
    # issue 17: the pelvis is welded to the world, a push on it would do nothing
    ('{"type": "push", "body": "pelvis", "force": [0, 100, 0], "duration": 0.1}', "'pelvis' is welded to the world"),
    # issue 17: over 4 KB, refused in the page (it closed the socket: 1009 message too big)
    ('{"type": "play", "pad": "' + "x" * 5000 + '"}', "longer than 4096 B"),
])
def test_crafted_messages_are_refused_and_shown(server, page, raw, words):
    s0 = server_stats(server)
    n_events = len(page.stats()["events"])
    page.page.evaluate("(t) => window.limbctl.sendRaw(t)", raw)
    ev = wait_until(lambda: [e for e in page.stats()["events"][n_events:] if e["level"] == "refused"])
    assert ev and words in ev[0]["text"]
    assert page.page.locator("#log .refused").last.inner_text().startswith("refused")  # shown in the page
    s1 = server_stats(server)
    assert s1["refused"] == s0["refused"] + 1
    assert len(s1["pushes"]) == len(s0["pushes"])  # never applied
    assert s1["clients"] == 1 and not any("disconnected" in e["text"] for e in page.stats()["events"])


def test_sliders_and_pickers_reach_the_simulation(server, page):
    lv = server.runner.live
    page.page.select_option("#group", "arm_r")
    page.page.locator("#stiff").fill("60")
    page.page.locator("#cc").fill("0.2")
    page.page.select_option("#lin", "planned")
    arm_r = np.array([g.value == "arm_r" for g in lv.groups])
    assert wait_until(lambda: lv.linearization.value == "planned")
    assert np.all(lv.stiffness[arm_r] == 60.0) and np.all(lv.stiffness[~arm_r] == 0.0)
    assert np.all(lv.cocontraction[arm_r] == 0.2) and np.all(lv.cocontraction[~arm_r] == 0.0)
    page.page.select_option("#motion", "throw")
    assert wait_until(lambda: server_stats(server)["motion"] == "throw")
    # back to the defaults for the tests after this one
    for sel, v in (("#stiff", "0"), ("#cc", "0")):
        page.page.locator(sel).fill(v)
    page.page.select_option("#lin", "measured")
    page.page.select_option("#motion", "wave")
    assert wait_until(lambda: server_stats(server)["motion"] == "wave" and lv.linearization.value == "measured"
                      and not lv.stiffness.any())


def test_divergence_resets_with_a_message_in_the_page(server, page):
    n = server_stats(server)["resets_diverged"]
    # a force 200x the page's bound, injected past validation, diverges the simulation
    server.runner.call(lambda lv: lv.push("hand_r", [0.0, 1e6, 0.0], 0.2))
    assert wait_until(lambda: server_stats(server)["resets_diverged"] == n + 1)
    assert wait_until(lambda: any(e["level"] == "reset" and "diverged" in e["text"]
                                  for e in page.stats()["events"]))
    f0 = server_stats(server)["frames"]
    assert wait_until(lambda: server_stats(server)["frames"] > f0 + 5)  # still serving


def test_two_clients_both_receive_frames_and_one_closing_leaves_the_other(server, context, page):
    if not server_stats(server)["playing"]:
        page.page.click("#play")
    other = Page(context, server.url)
    other.page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=WAIT_MS)
    a0, b0 = page.stats()["frames"], other.stats()["frames"]
    page.wait("s.frames > arg", a0 + 10)
    other.wait("s.frames > arg", b0 + 10)
    assert server_stats(server)["clients"] == 2
    other.page.close()
    assert wait_until(lambda: server_stats(server)["clients"] == 1)
    page.wait("s.frames > arg", page.stats()["frames"] + 5)
    assert other.errors == [] and page.errors == []


def test_serve_plays_the_motion_on_open_without_a_click(context):
    """Issue 17: ``limbctl serve --motion wave`` opened paused (``t 0.00 s | 0 frames/s``) though its help says
    the motion is played first. Two screenshots, no click between: the second, taken as the page's simulated
    time has gone on, differs (the wave raises the arm in its first 0.9 s)."""
    from test_serve import spawn_serve, stop

    p, line = spawn_serve("--motion", "wave")
    try:
        assert line.startswith("limbctl serve: open http://127.0.0.1:"), line
        pg = Page(context, line.split()[3])
        pg.wait("s.drawn > 0")
        shot0 = pixels(canvas_png(pg))
        # shots as the page's time advances by 0.1 s (the first pass of the wave lasts 3.6 s): until one differs
        moved = 0.0
        for _ in range(36):
            pg.wait("s.drawnT >= arg", pg.page.evaluate("window.limbctl.drawnT") + 0.1)
            moved = moved_share(shot0, pixels(canvas_png(pg)))
            if moved > 0.005:
                break
        assert moved > 0.005, moved  # the arm raised: 2.3% of the blocks at 1 s (measured)
        assert pg.page.evaluate("window.limbctl.playing") and pg.page.inner_text("#play") == "Pause"
        assert pg.errors == []
        pg.page.close()
    finally:
        stop(p)


def test_animate_html_replays_without_a_server(context, tmp_path):
    from limbctl.experiments import avatar_motion as am
    from limbctl.serve import replay

    res, plant, _ = am.run(am.config(motion="wave", duration=0.6), warm_up=False)
    path = replay.save(tmp_path / "motion.html", replay.avatar_replay_html(res, plant, fps=30))
    text = path.read_text()
    assert 'src="http' not in text and 'href="http' not in text and "/three.module" not in text  # all inline
    pg = Page(context, path.as_uri())
    pg.page.wait_for_function("window.limbctlReplay && window.limbctlReplay.frames > 2", timeout=WAIT_MS)
    img = pixels(pg.page.locator("#canvas").screenshot())
    assert drawn_fraction(img) > 0.05
    assert pg.errors == []
    pg.page.close()


# --- serve --model: a MuJoCo muscle model (MyoSuite's elbow) ------------------------------------
def test_model_page_draws_the_elbow_and_it_follows_its_motion(context):
    pytest.importorskip("myo_sim", reason="serve --model needs MyoSuite's models: pip install 'limbctl[myo]'")
    from limbctl.serve.live_model import LiveModel
    from limbctl.serve.server import LiveServer

    srv = LiveServer(LiveModel("myo:elbow_1dof6muscles"), port=0).start_background()
    try:
        pg = Page(context, srv.url)
        pg.page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=WAIT_MS)
        pg.wait_still()
        shot0 = pixels(canvas_png(pg))
        assert drawn_fraction(shot0) > 0.05  # the skeleton's bones (measured 20%); a failed WebGL canvas, 0
        lv = srv.runner.live
        q0 = math.degrees(lv.q[0])
        f0 = server_stats(srv)["frames"]
        pg.page.click("#play")
        assert wait_until(lambda: server_stats(srv)["playing"])
        # server-side, the elbow follows its motion: extends to 41 deg within its 0.5 s move, tracking it (sampled
        # on the simulation's thread between periods: read from the test's thread mid-step, q and the reference
        # were of different periods, 3.4 deg apart once in 3 runs)
        samples = []

        def sample(live):
            samples.append((math.degrees(live.q[0]), live.deviation_deg()))

        assert wait_until(lambda: srv.runner.call(sample) or (samples and samples[-1][0] < 50.0)), samples[-1:]
        assert max(d for _, d in samples) < 2.0  # measured 0.06 deg at most without a browser
        # frames keep coming, and the page shows the end of the extension (0.5 s)
        assert wait_until(lambda: server_stats(srv)["frames"] > f0 + 10)
        pg.wait("s.frames > 10 && s.drawnT >= 0.5")
        shot1 = pixels(canvas_png(pg))
        # the forearm and its muscles moved: a visible share of the picture changed (measured 2.7% at 0.5 s)
        assert moved_share(shot0, shot1) > 0.005
        assert abs(q0 - 97.0) < 0.5  # it started from the motion's start
        assert pg.errors == []
        pg.page.close()
    finally:
        srv.stop_background()


def test_model_page_shows_the_stiffness_slider_and_it_sets_the_servers_target(context):
    """Issue 13: the model's page shows the stiffness slider (co-contraction and linearization hidden), its
    groups are "all" and the controlled joints, moving it sets the law's target, and a target out of reach
    is shown in the readout and logged."""
    pytest.importorskip("myo_sim", reason="serve --model needs MyoSuite's models: pip install 'limbctl[myo]'")
    from limbctl.serve.live_model import LiveModel
    from limbctl.serve.server import LiveServer

    srv = LiveServer(LiveModel("myo:elbow_1dof6muscles"), port=0).start_background()
    try:
        pg = Page(context, srv.url)
        pg.page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=WAIT_MS)
        lv = srv.runner.live
        assert pg.page.is_visible("#stiff") and pg.page.is_visible("#group")
        assert not pg.page.is_visible("#cc") and not pg.page.is_visible("#lin")
        options = pg.page.eval_on_selector_all("#group option", "os => os.map(o => o.value)")
        assert options == ["all", "r_elbow_flex"]
        pg.page.select_option("#group", "r_elbow_flex")
        pg.page.locator("#stiff").fill("30")
        assert wait_until(lambda: lv.stiffness.tolist() == [30.0]), lv.stiffness
        assert wait_until(lambda: pg.page.evaluate("window.limbctl.stiffness") == [30.0])  # the state message
        # 200 N m/rad is beyond what the elbow's muscles give anywhere on its motion (at most 73 at 100 deg)
        pg.page.locator("#stiff").fill("200")
        pg.page.click("#play")
        assert wait_until(lambda: "stiffness target out of reach: r_elbow_flex" in pg.page.inner_text("#sat"))
        assert wait_until(lambda: any("out of reach at r_elbow_flex" in e["text"] for e in pg.stats()["events"]))
        pg.page.select_option("#group", "all")
        pg.page.locator("#stiff").fill("0")
        assert wait_until(lambda: lv.stiffness.tolist() == [0.0])
        assert wait_until(lambda: pg.page.evaluate("window.limbctl.unreachable") == [])
        assert pg.errors == []
        pg.page.close()
    finally:
        srv.stop_background()


def test_track_html_replays_without_a_server(context, tmp_path):
    from limbctl.cli import main
    from test_mocap import J, NAMES, _clip_text, _cmu_names

    n = 31
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_r"]] = np.radians(np.linspace(30.0, 90.0, n))
    (tmp_path / "clip.bvh").write_text(_clip_text(q, _cmu_names()))
    out = tmp_path / "out"
    assert main(["track", "--bvh", str(tmp_path / "clip.bvh"), "--out", str(out), "--no-video", "--quiet",
                 "--html"]) == 0
    pg = Page(context, (out / "motion.html").as_uri())
    pg.page.wait_for_function("window.limbctlReplay && window.limbctlReplay.frames > 2", timeout=WAIT_MS)
    img = pixels(pg.page.locator("#canvas").screenshot())
    assert drawn_fraction(img) > 0.05
    assert pg.errors == []
    pg.page.close()


def test_animate_model_html_replays_the_elbow_and_its_muscles_without_a_server(context, tmp_path):
    pytest.importorskip("myo_sim", reason="animate --model needs MyoSuite's models: pip install 'limbctl[myo]'")
    from limbctl.cli import main

    out = tmp_path / "out"
    assert main(["animate", "--model", "myo:elbow_1dof6muscles", "--motion", "myo_elbow", "--out", str(out),
                 "--no-video", "--quiet", "--html"]) == 0
    pg = Page(context, (out / "motion.html").as_uri())
    pg.page.wait_for_function("window.limbctlReplay && window.limbctlReplay.frames > 2", timeout=WAIT_MS)
    # paused wherever the replay had got to (issue 17: it was taken for the first frame, and the shot taken
    # 200 ms later: when the replay had reached the 15th frame, the two shots were the same picture)
    pg.page.click("#play")
    shown = "(i) => { const r = window.limbctlReplay; return r.shown === i && r.scale === 1 && !r.playing; }"
    pg.page.locator("#time").fill("0")  # the first frame: the elbow at 97 deg
    pg.page.wait_for_function(shown, arg=0, timeout=WAIT_MS)
    shot0 = pixels(pg.page.locator("#canvas").screenshot())
    assert drawn_fraction(shot0) > 0.05
    n = pg.page.evaluate("document.querySelector('#time').max")
    assert int(n) > 30
    pg.page.locator("#time").fill("15")  # 0.5 s: the extension to 41 deg
    pg.page.wait_for_function(shown, arg=15, timeout=WAIT_MS)
    shot1 = pixels(pg.page.locator("#canvas").screenshot())
    # the forearm moved 56 deg: a visible share of pixels changed (both drawn at full resolution)
    assert np.mean(np.max(np.abs(shot1 - shot0), axis=2) > 0.1) > 0.002
    assert pg.errors == []
    pg.page.close()


# --- serve --bvh: a clip in the motion picker ------------------------------------------------------
@pytest.fixture(scope="module")
def clip_server(tmp_path_factory):
    from test_serve import write_clip

    from limbctl.serve.live import LiveAvatar, load_clip
    from limbctl.serve.server import LiveServer

    clip = load_clip(str(write_clip(tmp_path_factory.mktemp("clip") / "sines.bvh")))
    srv = LiveServer(LiveAvatar("wave", clip=clip), port=0).start_background()
    yield srv
    srv.stop_background()


def test_a_bvh_clip_is_in_the_picker_and_the_avatar_follows_it(clip_server, context):
    lv = clip_server.runner.live
    name = lv.clip.name
    pg = Page(context, clip_server.url)
    pg.page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=WAIT_MS)
    options = pg.page.eval_on_selector_all("#motion option", "os => os.map(o => [o.value, o.textContent])")
    assert options == [["star", "star"], ["throw", "throw"], ["wave", "wave"], [name, "clip: sines.bvh"]]
    pg.page.click("#play")
    pg.wait("s.lastFrame.t >= 0.5")  # mid-raise of the wave: the clip starts from a moving arm
    pg.page.select_option("#motion", name)
    assert wait_until(lambda: server_stats(clip_server)["motion"] == name)
    samples = []

    def sample(live):  # on the simulation thread: where the clip is, and the deviation from it
        samples.append((live.playback.clip_row(live.state.period_index), live.deviation_deg()))

    # through the 1 s blend in and 2 s of the clip (timeout: a loaded machine runs slower than real time)
    assert wait_until(lambda: clip_server.runner.call(sample) or (samples and samples[-1][0] >= 2000))
    on_clip = [d for j, d in samples if j >= 500]  # settled: 0.5 s into the clip
    assert len(on_clip) >= 5
    # the muscles follow the clip's retargeted reference (measured 0.05 deg without a browser, test_serve)
    assert max(on_clip) < 0.5, on_clip
    assert pg.page.evaluate("window.limbctl.lastFrame.err") < 0.5  # what the page's readout shows
    pg.page.select_option("#motion", "throw")  # and back to a shipped motion
    assert wait_until(lambda: server_stats(clip_server)["motion"] == "throw")
    assert pg.errors == []
    pg.page.close()
