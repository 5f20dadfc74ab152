"""`limbctl serve --model`: a MuJoCo muscle model live on the core loop, without a browser."""

import json
import math
import re
import time

import mujoco
import numpy as np
import pytest

pytest.importorskip("myo_sim", reason="serve --model tests need MyoSuite's models: pip install 'limbctl[myo]'")

from limbctl.cli import main  # noqa: E402
from limbctl.errors import LimbctlError  # noqa: E402
from limbctl.serve import protocol as pr  # noqa: E402
from limbctl.serve.live import Group  # noqa: E402
from limbctl.serve.live_model import LiveModel, strands, tendon_paths  # noqa: E402
from limbctl.serve.server import Runner  # noqa: E402

ELBOW = "myo:elbow_1dof6muscles"


@pytest.fixture(scope="module")
def elbow():
    return LiveModel(ELBOW)


def test_live_model_is_animate_models_run_chunk_for_chunk(elbow):
    """No push: the live elbow is `animate --model`'s compiled run (same law, reference and start), whatever
    the chunks the server steps it by; anything else (another start, reference or chunk seam) differs."""
    from limbctl.experiments import model_motion as mm

    r = mm.run(mm.config(ELBOW, "myo_elbow"))
    N = r.result.time.size - 1
    elbow.reset()
    k, sizes = 0, [5, 3, 8, 1, 13]
    while k < N:
        c = min(sizes[k % len(sizes)], N - k)
        elbow.step(c)
        k += c
    assert np.abs(elbow.state.data.qpos - r.qpos[-1]).max() < 1e-12
    # and the motion was followed: the last pose (90 deg) within the 2 deg animate warns at
    assert abs(math.degrees(elbow.q[0]) - 90.0) < 2.0
    # after the pass and the pause the motion starts again from where it ended
    elbow.step(int(round(1.0 / elbow.dt)) + 300)
    assert elbow.deviation_deg() < 1.0 and abs(math.degrees(elbow.q_ref[0]) - 90.0) > 5.0


def test_frame_round_trip_size_and_ghost(elbow):
    elbow.reset()
    elbow.step(300)  # mid-extension: the reference leads the elbow a little
    f = elbow.frame()
    data = pr.encode_frame(f, 7, 3, 1.0, True, ghost=True)
    d = pr.decode_model_frame(data, f.origin)
    nb, nu, npt = f.body_pose.shape[0], f.activation.size, f.points.shape[0]
    nc = f.error.size
    assert len(data) == 36 + 56 * nb + 4 * nc + 6 * npt + f.counts.size + 2 * nu + (nu + 7) // 8 + (nc + 7) // 8
    assert len(data) < 400  # one moving body, 6 muscles, ~36 path points
    assert d["number"] == 7 and d["ack"] == 3
    assert np.allclose(d["body_pose"], f.body_pose, atol=1e-6)
    assert np.abs(d["points"] - f.points).max() <= pr.POINT_STEP / 2 + 1e-9  # int16 at 0.5 mm
    assert np.allclose(d["activation"], f.activation, atol=0.5 / 255)
    assert np.allclose(d["errors_deg"], np.degrees(f.error), atol=1e-4)
    # the ghost is the reference pose: the forearm turned about the elbow hinge by q_ref - q
    qb, qg = f.body_pose[0, 3:], f.ghost_pose[0, 3:]
    angle = 2 * math.acos(min(1.0, abs(float(qb @ qg))))
    assert abs(angle) > 1e-4 and abs(angle - abs(f.error[0])) < 1e-6


def test_tendon_paths_are_the_muscles_paths(elbow):
    """A path through sites only is as long as MuJoCo's tendon; around a wrapping geom the chord through its
    tangent points is shorter than the arc MuJoCo measures, by at most a few percent."""
    m, d = elbow.model.mjmodel, elbow.state.data
    ten, most = strands(m)
    pts, counts = tendon_paths(m, d, ten)
    assert counts.sum() == pts.shape[0] <= most
    o = 0
    for i, c in zip(ten, counts):
        p = pts[o:o + c]
        o += c
        chord = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
        a, n = m.tendon_adr[i], m.tendon_num[i]
        sites_only = np.all(m.wrap_type[a:a + n] == mujoco.mjtWrap.mjWRAP_SITE)
        L = float(d.ten_length[i])
        if sites_only:
            assert abs(chord - L) < 1e-9
        else:
            assert 0.95 * L <= chord <= L + 1e-9


def test_cocontraction_and_linearization_are_refused_with_the_reason_and_bad_pushes_never_applied(elbow):
    for op, kw, why in ((pr.Op.COCONTRACTION, {"value": 0.2, "group": "all"}, "no co-contraction term"),
                        (pr.Op.LINEARIZATION, {}, "Hill pairs only")):
        events = []
        r = Runner(elbow, emit=lambda m, ev=events: ev.append(m) if isinstance(m, str) else None)
        r.submit(pr.Command(op, 1, **kw))
        r._drain()
        ev = [json.loads(e) for e in events]
        assert ev and ev[0]["level"] == "refused" and "not available for MuJoCo muscle models" in ev[0]["text"]
        assert why in ev[0]["text"]
    bodies, motions = elbow.push_bodies, elbow.motions
    push = {"type": "push", "body": bodies[0], "force": [0, elbow.force_max * 1.01, 0], "duration": 0.1}
    with pytest.raises(pr.Refused, match="magnitude"):
        pr.parse_command(json.dumps(push), bodies, motions, elbow.force_max)
    assert "torso" in elbow.welded_bodies  # a body welded to the world cannot be pushed: refused with the reason
    with pytest.raises(pr.Refused, match="body 'torso' is welded to the world"):
        pr.parse_command(json.dumps({**push, "body": "torso", "force": [0, 1, 0]}), bodies, motions, elbow.force_max,
                         welded=elbow.welded_bodies)
    assert pr.parse_command(json.dumps({**push, "force": [0, elbow.force_max, 0]}), bodies, motions,
                            elbow.force_max).force[1] == elbow.force_max


def test_push_within_the_bound_recovers_and_a_diverging_one_resets():
    lv = LiveModel(ELBOW)
    lv.step(200)
    lv.push(lv.push_bodies[0], [0.0, 0.0, lv.force_max], 0.2)
    dev = []
    for _ in range(300):
        lv.step(5)
        dev.append(lv.deviation_deg())
    assert max(dev) > 30.0 and dev[-1] < 1.0  # thrown far off (measured 96 deg) and back
    events = []
    r = Runner(lv, emit=lambda m: events.append(m) if isinstance(m, str) else None)
    r.start()
    try:
        r.submit(pr.Command(pr.Op.PLAY, 1))
        r.call(lambda v: v.push(v.push_bodies[0], [0.0, 0.0, 1e10], 0.2))  # past validation: diverges
        t0 = time.perf_counter()
        while r.snapshot()["resets_diverged"] < 1 and time.perf_counter() - t0 < 20:
            time.sleep(0.02)
        assert r.snapshot()["resets_diverged"] == 1
        assert any('"reset"' in e and "diverged" in e for e in events)
        t1 = lv.time
        t0 = time.perf_counter()
        while lv.time <= t1 + 0.1 and time.perf_counter() - t0 < 10:
            time.sleep(0.02)
        assert lv.time > t1 + 0.1  # still simulating
    finally:
        r.stop()


def test_scene_names_moving_bodies_meshes_and_each_muscles_path(elbow):
    s = elbow.describe()
    assert s["kind"] == "model" and s["push_bodies"] == ["r_ulna_radius_hand"]
    assert [s["bodies"][b] for b in s["moving"]] == s["push_bodies"]
    assert s["meshes"] and any(g["type"] == "mesh" for g in s["geoms"])
    assert sorted(x["muscle"] for x in s["strands"]) == list(range(6))  # each muscle drawn as its tendon
    assert s["crossing"] == [list(range(6))] and s["tuning"] == ["stiffness"]
    assert s["group_choices"] == ["all", "r_elbow_flex"]
    size = len(json.dumps(s))
    assert size < 600_000  # sent once at connect (measured 480 KB; the raw meshes would be 2 MB)


def test_cli_model_and_motion_must_fit(capsys):
    assert main(["serve", "--model", ELBOW, "--motion", "wave"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "wave" in err
    with pytest.raises(LimbctlError, match="not a known MyoSuite model"):
        LiveModel("myo:nothing")


# --- stiffness targets (issue 13): LoopState.stiffness from the page's slider ---------------------------
HOLD_100 = """name = "hold100"
[start]
r_elbow_flex = 100
[[pose]]
name = "hold"
move = 0.1
hold = 5.0
joints = { r_elbow_flex = 100 }
"""


@pytest.fixture
def held(tmp_path):
    """The elbow held at 100 deg (test_law's pose: there co-activation stiffens it)."""
    path = tmp_path / "hold100.toml"
    path.write_text(HOLD_100)
    lv = LiveModel(ELBOW, motion=str(path), loop=False)
    lv.step(300)
    return lv


def test_the_page_sets_stiffness_through_the_loop(held, monkeypatch):
    """The live model calls the loop's setter (validated there), not ``state.stiffness[:] =`` (issue 18)."""
    from limbctl.loop.muscle_loop import MuscleLoop

    calls = []
    orig = MuscleLoop.set_stiffness
    monkeypatch.setattr(MuscleLoop, "set_stiffness", lambda self, state, v, dofs=None:
                        (calls.append(list(v)), orig(self, state, v, dofs))[1])
    held.set_stiffness("all", 20.0)
    assert calls == [[20.0]] and held.stiffness.tolist() == [20.0]


def test_stiffness_target_from_the_server_is_the_joints_measured_stiffness(held):
    """MuJoCo's own torque response at the reached activations (test_law's finite difference of
    qfrc_actuator, activations frozen) is the 30 N m/rad asked for through the server's command, not the
    least-effort hold's 14.8."""
    from test_law import measured_stiffness

    k_off = measured_stiffness(held.model, held.state.data)
    # the least-effort hold is well below the target, so meeting 30 is the command's doing (measured 14.82)
    assert 5.0 < k_off < 25.0
    events = []
    r = Runner(held, emit=lambda m: events.append(m) if isinstance(m, str) else None)
    r.submit(pr.parse_command('{"type": "stiffness", "group": "all", "value": 30, "seq": 5}', held.push_bodies,
                              held.motions, held.force_max, held.group_choices))
    r._drain()
    assert held.stiffness.tolist() == [30.0] and json.loads(events[-1])["stiffness"] == [30.0]
    held.step(50)
    # met within a period; 1e-5 relative: the law meets it to ~1e-5 N m/rad at the period's start pose
    # (measured 29.9999977), the held pose moving by < 1e-9 rad
    assert measured_stiffness(held.model, held.state.data) == pytest.approx(30.0, rel=1e-5)
    assert held.deviation_deg() < 1e-6 and not held.frame().unreachable.any()
    # per joint by name, kept across a reset; 0 is off again: back to the least-effort hold
    held.set_stiffness("r_elbow_flex", 0.0)
    held.reset()
    held.step(300)
    assert measured_stiffness(held.model, held.state.data) == pytest.approx(k_off, rel=1e-9)


def test_out_of_reach_target_is_flagged_in_the_frame(held):
    """150 N m/rad at 100 deg is beyond the most the activation box gives with the holding torque (73.03,
    test_law's linear program): flagged in the model frame's stiffness bits, the torque met."""
    from test_law import measured_stiffness

    held.set_stiffness(Group.ALL, 150.0)
    held.step(300)
    f = held.frame()
    assert f.unreachable.tolist() == [True] and not f.infeasible
    assert pr.decode_model_frame(pr.encode_frame(f, 1, 0, 1.0, True, ghost=False))["unreachable"].tolist() == [True]
    assert measured_stiffness(held.model, held.state.data) == pytest.approx(73.03, abs=0.01)
    held.set_stiffness(Group.ALL, 40.0)
    held.step(50)
    assert not pr.decode_model_frame(pr.encode_frame(held.frame(), 2, 0, 1.0, True, ghost=False))["unreachable"].any()


@pytest.mark.parametrize("raw, words", [
    ('{"type": "stiffness", "group": "all", "value": NaN}', "NaN"),
    ('{"type": "stiffness", "group": "all", "value": 200.5}', "within [0, 200] N m/rad"),
    ('{"type": "stiffness", "group": "all", "value": -1}', "within [0, 200] N m/rad"),
    ('{"type": "stiffness", "group": "arm_r", "value": 10}', "group must be one of all, r_elbow_flex"),
])
def test_bad_stiffness_messages_are_refused(elbow, raw, words):
    with pytest.raises(pr.Refused, match=re.escape(words)):
        pr.parse_command(raw, elbow.push_bodies, elbow.motions, elbow.force_max, elbow.group_choices)
    with pytest.raises(LimbctlError, match="stiffness must be within"):  # past the page's checks too
        elbow.set_stiffness("all", math.nan)
    with pytest.raises(LimbctlError, match="group must be one of all, r_elbow_flex"):
        elbow.set_stiffness("leg_l", 10.0)
    assert not elbow.stiffness.any()


def test_serve_model_refuses_a_model_whose_timestep_the_loop_cannot_be_stable_at(tmp_path):
    """``serve --model`` steps at the model's timestep with ``wn = 20 rad/s``: a model with a 15 ms
    timestep gives ``wn dt = 0.3``, past the one-step-per-period bound 0.2536 (limbctl.stability). The old
    live model ran it (the stability check ran only in three experiment configs); the loop refuses it."""
    from pathlib import Path

    src = (Path(__file__).parent / "fixtures" / "arm_one_muscled_hinge.xml").read_text()
    assert 'timestep="0.001"' in src
    xml = tmp_path / "coarse.xml"
    xml.write_text(src.replace('timestep="0.001"', 'timestep="0.015"'))
    motion = tmp_path / "lift.toml"
    motion.write_text("[start]\nshoulder = -30\n\n[[pose]]\nmove = 0.45\nhold = 0.15\njoints = { shoulder = 20 }\n")
    with pytest.raises(LimbctlError, match=r"wn\*dt = 0\.3, but the discrete loop is stable only for wn\*dt < "
                                           r"0\.2536 here \(largest pole modulus [\d.]+ >= 1\)") as info:
        LiveModel(str(xml), motion=str(motion))
    assert "\n" not in str(info.value)
    lv = LiveModel(str(xml), motion=str(motion), omega_n=15.0)  # wn dt = 0.225: inside, it runs
    assert lv.dt == lv.mloop.dt == lv.period.dt == 0.015 and lv.mloop.period is lv.period
