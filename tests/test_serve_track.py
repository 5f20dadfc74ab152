"""``limbctl serve --model myo:legs --mot FILE`` (issue 19 item 3): OpenSim's example walk tracked live on the ground
(limbctl.serve.live_track), in the server and in a real browser (Debian's Chromium, headless, driven by Playwright).

The live run is ``track --mot``'s run period for period; a fall restarts it with the reason in the page's log; the
page draws the legs, plays, and a push from it deviates the body. The browser waits on the page's and the server's
own state, never on elapsed time."""

from __future__ import annotations

import json
import urllib.request

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.serve import browser

from gait_trial import IK, MISSING

pytestmark = [pytest.mark.skipif(not IK.is_file(), reason=MISSING),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]

REPLAY_ATOL = 1e-9
"""The live run against ``track --mot``'s [rad, m]: the same compiled law on the same rows, stepped in other chunk
sizes (measured 0.0)."""


def _cfg(**kw):
    from limbctl.experiments import model_track as mt

    return mt.config("myo:legs", str(IK), **kw)


def test_the_live_walk_is_track_mots_run_period_for_period_and_starts_again_at_its_end():
    pytest.importorskip("myo_sim")
    from limbctl.experiments import model_track as mt
    from limbctl.serve.live_track import LiveTrack

    cfg = _cfg(duration=0.3)
    lt = LiveTrack(cfg)
    tr = mt.run(cfg)
    for n in (7, 33, 60):  # chunks as the server's display frames make them, not track's 50 ms
        lt.step(n)
    k = lt.state.period_index
    assert k == 100 and lt.time == pytest.approx(100 * lt.dt, abs=1e-12)
    assert np.abs(lt.state.data.qpos - tr.qpos[k]).max() <= REPLAY_ATOL
    # the ghost is the reference's whole pose, its free root included
    f = lt.frame()
    g = lt._ghost
    np.testing.assert_allclose(g.qpos, lt.prepared.qpos_ref[k], atol=0)
    assert f.ghost_pose.shape == f.body_pose.shape
    assert lt.describe()["motions"] == ["subject01_walk1_ik.mot"]
    # past the motion's end (150 periods) it starts again from its first frame; the time keeps counting
    lt.step(200)
    assert lt.state.period_index == 150 and lt.time == pytest.approx(300 * lt.dt, abs=1e-12)
    np.testing.assert_allclose(lt.state.data.qpos, tr.qpos[-1], atol=REPLAY_ATOL)  # the second pass is the first


def test_the_live_walk_with_the_laws_contact_points_is_track_mots_run():
    # serve --contacts points: the same analysis mode as track --contacts points, period for period (a live
    # runner that dropped the flag would run MuJoCo's contacts and leave the track run by centimetres)
    pytest.importorskip("myo_sim")
    from limbctl.control.contact_points import ContactModel
    from limbctl.experiments import model_track as mt
    from limbctl.serve.live_track import LiveTrack

    cfg = _cfg(duration=0.2, contacts=ContactModel.POINTS)
    lt = LiveTrack(cfg)
    assert lt.mloop.points is not None and lt.mloop.meta["contacts"] == "points"
    tr = mt.run(cfg)
    for n in (13, 40):
        lt.step(n)
    k = lt.state.period_index
    assert k == 53
    assert np.abs(lt.state.data.qpos - tr.qpos[k]).max() <= REPLAY_ATOL


def test_serve_takes_tracks_resolved_configuration_and_runs_its_loop(tmp_path):
    # serve --model myo:legs --mot FILE with no ground flag takes what track --mot takes with none: the analysis
    # configuration (the law's points, CMC's actuators, the look-ahead, the residual's bound, the points' capacity
    # and smoothing, the vertical residual's 100 N, wn 40, the start settled for 10 periods), resolved by the one
    # function both commands call; the live run is track's default run, period for period (a serve on the flags'
    # own defaults would run MuJoCo's contacts at wn 20, and a live runner that did not settle the start would leave
    # the track run from its first periods)
    pytest.importorskip("myo_sim")
    from limbctl.cli import _build_parser
    from limbctl.cli.serve import _start, track_config
    from limbctl.cli.track import analysis_flags
    from limbctl.control.contact_points import ContactModel
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_setup as ts

    args = _build_parser().parse_args(["serve", "--model", "myo:legs", "--mot", str(IK), "--port", "0",
                                       "--duration", "0.1"])
    targs = _build_parser().parse_args(["track", "--model", "myo:legs", "--mot", str(IK), "--out", str(tmp_path),
                                        "--duration", "0.1"])
    given, defaults, analysis = analysis_flags(targs)
    # nothing given; the foot lock's default resolves with them (off with residuals on)
    assert analysis and set(defaults) == set(ts.AnalysisDefaults.__dataclass_fields__) | {
        "foot_lock", "contact_constraint", "stance_from", "joint_give_weight"}
    cfg = track_config(args)
    assert cfg == mt.config("myo:legs", str(IK), duration=0.1, **defaults, **given)  # what track --mot builds
    assert cfg == mt.analysis_config("myo:legs", str(IK), duration=0.1)
    assert (cfg.contacts, cfg.omega_n, cfg.start_settle_periods) == (ContactModel.POINTS, 40.0, 10)
    # track's three flags serve lacked, each reaching the config
    more = _build_parser().parse_args(["serve", "--model", "myo:legs", "--mot", str(IK), "--residual-vertical", "150",
                                       "--start-settle", "3", "--reserves", "2"])
    c = track_config(more)
    assert (c.residual_force_vertical_n, c.start_settle_periods, c.reserves_nm) == (150.0, 3, 2.0)
    assert c == mt.analysis_config("myo:legs", str(IK), residual_force_vertical_n=150.0, start_settle_periods=3,
                                   reserves_nm=2.0)
    lt = _start(args).live
    assert lt.cfg == cfg
    assert lt.mloop._GR.consts.reserve_torque > 0  # CMC's reserves in the loop
    tr = mt.run(cfg)
    for n in (17, 33):
        lt.step(n)
    k = lt.state.period_index
    assert k == 50
    assert np.abs(lt.state.data.qpos - tr.qpos[k]).max() <= REPLAY_ATOL
    lt.reset()  # a reset starts from the same settled start
    lt.step(50)
    assert np.abs(lt.state.data.qpos - tr.qpos[50]).max() <= REPLAY_ATOL


def test_serve_model_bvh_plays_a_clip_on_the_ground(tmp_path):
    """``serve --model myo:legs --bvh CLIP``: the clip prepared as ``track --model --bvh`` prepares it, stepped
    on the ground; the picker shows the clip alone."""
    pytest.importorskip("myo_sim")
    import real_clips
    from limbctl.experiments import model_track as mt
    from limbctl.serve.live_track import LiveTrack

    text, _ = real_clips.walk_clip(n=60, fps=120.0)
    p = tmp_path / "lafan.bvh"
    p.write_text(text)
    cfg = mt.config("myo:legs", None, bvh=str(p))
    lt = LiveTrack(cfg)
    lt.step(40)
    tr = mt.run(cfg)
    assert lt.describe()["motions"] == ["lafan.bvh"] and lt.prepared.retarget["skeleton_map"] == "cmu"
    assert np.abs(lt.state.data.qpos - tr.qpos[40]).max() <= REPLAY_ATOL


def test_a_fall_restarts_the_walk_with_the_reason_in_the_log():
    """--residuals off: nothing but the contacts holds the root, and the example walk falls (track --mot: at 1.04 s);
    the live run raises RootFell with the time, and the server resets it and says so."""
    pytest.importorskip("myo_sim")
    from limbctl.experiments import model_track as mt
    from limbctl.serve.live_track import LiveTrack, RootFell
    from limbctl.serve.server import Runner

    lt = LiveTrack(_cfg(residuals=mt.ResidualMode.OFF, duration=1.5))
    with pytest.raises(RootFell, match=r"fell at motion time t=1\.\d+ s"):
        for _ in range(100):
            lt.step(50)
    lt.reset()
    events = []
    r = Runner(lt, emit=events.append)
    r._advance(1000)  # as the server steps it: the fall inside resets it, with the reason
    assert lt.state.period_index == 0 and lt.time == 0.0 and r.stats.resets_diverged == 1
    assert any("fell at motion time" in e for e in events if isinstance(e, str)), events


def test_serve_mot_bad_flags_are_one_line_exit_2(tmp_path, capsys):
    bvh = tmp_path / "c.bvh"
    bvh.write_text("HIERARCHY\n")
    for argv, parts in ((["--mot", str(IK)], ["--mot needs --model"]),
                        (["--contacts", "points"], ["--contacts goes with --model"]),
                        (["--actuators", "cmc"], ["--actuators goes with --model"]),
                        (["--residual-bound", "0.05"], ["--residual-bound goes with --model"]),
                        (["--start-settle", "5"], ["--start-settle goes with --model"]),
                        (["--reserves", "1"], ["--reserves goes with --model"]),
                        (["--model", "myo:elbow_1dof6muscles", "--residual-vertical", "100"],
                         ["--residual-vertical goes with --model"]),
                        (["--model", "myo:elbow_1dof6muscles", "--contact-smoothing", "10"],
                         ["--contact-smoothing goes with --model"]),
                        (["--model", "myo:elbow_1dof6muscles", "--lookahead", "0.01"],
                         ["--lookahead goes with --model"]),
                        (["--model", "myo:legs", "--mot", str(IK), "--lookahead", "0.5"],
                         ["--lookahead", "must be in [0, 0.1] s"]),
                        (["--model", "myo:elbow_1dof6muscles", "--contacts", "points"], ["--contacts goes with --model"]),
                        (["--model", "myo:legs", "--mot", str(IK), "--bvh", str(bvh)], ["--mot and --bvh"]),
                        (["--model", "myo:legs", "--mot", str(IK), "--motion", "wave"], ["--mot and --motion"]),
                        (["--model", "myo:legs", "--mot", str(IK), "--skeleton", "cmu"], ["--skeleton goes with"]),
                        (["--model", "myo:legs", "--mot", str(IK), "--duration", "9"], ["--duration"]),
                        (["--model", "myo:legs", "--mot", str(tmp_path / "none.mot")], ["--mot", "no such file"])):
        if "myo:legs" in argv:
            pytest.importorskip("myo_sim")
        assert main(["serve", *argv, "--port", "0"]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), (argv, err)


# --- in the browser ---------------------------------------------------------------------------------------------
WHY = browser.why_unavailable()


@pytest.mark.skipif(WHY is not None, reason=f"browser tests skipped: {WHY}")
def test_the_walk_plays_live_in_the_page_and_a_push_from_it_deviates_the_body():
    pytest.importorskip("myo_sim")
    from playwright.sync_api import sync_playwright

    from limbctl.serve.live_track import LiveTrack
    from limbctl.serve.server import LiveServer
    from test_serve_browser import WAIT_MS, Page, canvas_png, drawn_fraction, moved_share, pixels, wait_until

    lt = LiveTrack(_cfg())  # its kernels compiled, or loaded from the cache, before it serves
    srv = LiveServer(lt, port=0).start_background()

    def stats():
        return json.loads(urllib.request.urlopen(srv.url + "stats").read())

    try:
        with sync_playwright() as p:
            ctx = browser.launch(p)
            pg = Page(ctx, srv.url)
            pg.page.wait_for_function("window.limbctl && window.limbctl.frames > 0", timeout=WAIT_MS)
            pg.wait_still()
            shot0 = pixels(canvas_png(pg))
            assert drawn_fraction(shot0) > 0.05  # the legs and the floor; a failed WebGL canvas, 0
            options = pg.page.eval_on_selector_all("#motion option", "os => os.map(o => o.value)")
            assert options == ["subject01_walk1_ik.mot"]
            # a push from the page, paused at the walk's start, then 5 x Step (10 periods each): exactly 0.1 s
            assert "pelvis" in lt.push_bodies
            pg.page.select_option("#push-body", "pelvis")
            for k, v in (("#fx", "0"), ("#fy", "400"), ("#fz", "0"), ("#push-dur", "0.1")):
                pg.page.fill(k, v)
            pg.page.click("#push")
            assert wait_until(lambda: stats()["pushes"]), stats()
            for _ in range(5):
                pg.page.click("#step")
            n = 50
            assert wait_until(lambda: stats()["t_s"] >= n * lt.dt - 1e-9)
            got = []
            srv.runner.call(lambda live: got.append((live.state.period_index, live.state.data.qpos[:3].copy())))
            assert wait_until(lambda: got)
            k, root = got[0]
            assert k == n and stats()["pushes"][-1]["body"] == "pelvis"
            twin = LiveTrack(_cfg())
            twin.step(n)
            dy = float(root[1] - twin.state.data.qpos[1])
            # 400 N along +y for 0.1 s on the 75 kg body: unresisted it would move 2.7 cm; the residual's root
            # tracking holds it to 8.4 mm (measured without a browser); 2 mm: the push reached the body, the
            # right way (a push that never arrived gives 0, one the wrong way a negative shift)
            assert dy > 0.002, dy
            # and the walk plays on in the page
            pg.page.click("#play")
            assert wait_until(lambda: stats()["playing"])
            pg.wait("s.drawnT >= 0.6")
            pg.page.click("#play")  # pause
            assert wait_until(lambda: not stats()["playing"])
            pg.wait_still()
            assert moved_share(shot0, pixels(canvas_png(pg))) > 0.005  # the legs moved in the picture
            assert pg.errors == []
            ctx.close()
    finally:
        srv.stop_background()


@pytest.mark.skipif(WHY is not None, reason=f"browser tests skipped: {WHY}")
def test_track_mot_html_replays_the_walk_without_a_server(tmp_path):
    """``track --model myo:legs --mot FILE --html`` (refused before serve --mot): the replay page of the run, the
    legs and their muscles, the reference as a ghost; its frames are the run's."""
    pytest.importorskip("myo_sim")
    from playwright.sync_api import sync_playwright

    from test_serve_browser import WAIT_MS, Page, drawn_fraction, pixels

    out = tmp_path / "out"
    assert main(["track", "--model", "myo:legs", "--mot", str(IK), "--duration", "0.5", "--out", str(out),
                 "--no-video", "--quiet", "--html"]) == 0
    with sync_playwright() as p:
        ctx = browser.launch(p)
        pg = Page(ctx, (out / "motion.html").as_uri())
        pg.page.wait_for_function("window.limbctlReplay && window.limbctlReplay.frames > 2", timeout=WAIT_MS)
        pg.page.click("#play")  # pause
        shown = "(i) => { const r = window.limbctlReplay; return r.shown === i && r.scale === 1 && !r.playing; }"
        pg.page.locator("#time").fill("0")
        pg.page.wait_for_function(shown, arg=0, timeout=WAIT_MS)
        shot0 = pixels(pg.page.locator("#canvas").screenshot())
        assert drawn_fraction(shot0) > 0.05  # the legs, their muscles and the pedestal
        # 0.5 s at 30 frames/s: 16 frames (0 .. 15), the run's record sampled
        assert int(pg.page.evaluate("document.querySelector('#time').max")) == 15
        pg.page.locator("#time").fill("15")
        pg.page.wait_for_function(shown, arg=15, timeout=WAIT_MS)
        shot1 = pixels(pg.page.locator("#canvas").screenshot())
        # half a stride later the legs have moved: a visible share of pixels changed
        assert np.mean(np.max(np.abs(shot1 - shot0), axis=2) > 0.1) > 0.002
        assert pg.errors == []
        ctx.close()
