"""`limbctl animate --model`: motions naming a MuJoCo muscle model's joints (limbctl.experiments.model_motion)."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.errors import LimbctlError
from limbctl.experiments import model_motion as mm
from limbctl.reference.motion import TabulatedReference, load_model_motion
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

FIXTURE = Path(__file__).parent / "fixtures" / "arm_one_muscled_hinge.xml"


def _motion(tmp_path, text, name="m.toml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


LIFT = """
name = "lift"
[start]
shoulder = -30
[[pose]]
move = 0.4
hold = 0.2
joints = { shoulder = 20 }
"""


@pytest.fixture(scope="module")
def fixture_model():
    return MuJoCoModel.from_mjmodel(load_mjmodel(str(FIXTURE)))


@pytest.mark.parametrize("text, message", [
    ("[[pose]]\nmove = 0.3\njoints = { wrist = 10 }\n",
     "m.toml: pose[0].joints.wrist: no muscle crosses joint 'wrist', so the law cannot move it"),
    ("[start]\nwrist = 5\n[[pose]]\nmove = 0.3\njoints = { shoulder = 10 }\n",
     "m.toml: start.wrist: no muscle crosses joint 'wrist'"),
    ("[[pose]]\nmove = 0.3\njoints = { elbow = 10 }\n", "m.toml: pose[0].joints.elbow: unknown joint; allowed: shoulder"),
    ("[[pose]]\nmove = 0.3\njoints = { shoulder = 100 }\n",
     "m.toml: pose[0].joints.shoulder must be a number within [-90, 90] deg, got 100"),
    ("control = [\"wrist\"]\n[[pose]]\nmove = 0.3\njoints = { shoulder = 10 }\n", "m.toml: control.wrist: no muscle"),
    ("speed = 2\n[[pose]]\nmove = 0.3\n", "m.toml: unknown field 'speed'"),
])
def test_bad_motions_are_refused_in_one_line_naming_file_and_field(tmp_path, fixture_model, text, message):
    with pytest.raises(LimbctlError) as exc:
        load_model_motion(_motion(tmp_path, text), fixture_model, 0.001)
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)


def test_the_cli_refuses_a_joint_no_muscle_crosses_with_one_line_and_writes_nothing(tmp_path, capsys):
    path = _motion(tmp_path, "[[pose]]\nmove = 0.3\njoints = { shoulder = 10, wrist = 10 }\n")
    out = tmp_path / "out"
    assert main(["animate", "--model", str(FIXTURE), "--motion", path, "--out", str(out), "--no-video"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pose[0].joints.wrist: no muscle crosses joint 'wrist'" in err[0]
    assert not out.exists()


def test_the_tabulated_reference_is_the_motions_minimum_jerk_schedule(tmp_path, fixture_model):
    mot = load_model_motion(_motion(tmp_path, LIFT), fixture_model, 0.001).motion
    ref = TabulatedReference(mot, 0.001, 600)
    q, qd, qdd = ref(np.arange(601) * 0.001)
    # minimum jerk from -30 to 20 deg over 0.4 s: at half time exactly the midpoint, peak speed 1.875 x mean
    assert math.degrees(q[0, 0]) == pytest.approx(-30.0, abs=1e-12)  # rounding only
    assert math.degrees(q[200, 0]) == pytest.approx(-5.0, abs=1e-9)
    assert math.degrees(qd[200, 0]) == pytest.approx(1.875 * 50 / 0.4, rel=1e-9)
    assert math.degrees(q[600, 0]) == pytest.approx(20.0, abs=1e-9) and qd[600, 0] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(LimbctlError, match="whole periods"):
        ref(0.0005)


def test_a_joint_no_muscle_crosses_is_held_by_the_model_and_its_drift_reported(tmp_path):
    cfg = mm.config(str(FIXTURE), _motion(tmp_path, LIFT))
    run = mm.run(cfg)
    s = mm.summarize(run, cfg)
    assert s["controlled_joints"] == ["shoulder"]
    # the law tracks the controlled hinge (feedback linearization: the error is the integration's, < 0.5 deg)
    assert s["rms_error_deg"]["shoulder"] < 0.5 and s["torque_missed_fraction"] == 0.0
    w = s["uncontrolled_joints"]["wrist"]
    assert w["role"] == "uncrossed" and w["unit"] == "deg"
    # the wrist swings under gravity and the shoulder's motion, held by its spring: it moves, and stays in range
    wrist = np.degrees(run.qpos[:, 1])
    assert w["max_drift"] == pytest.approx(np.abs(wrist - wrist[0]).max(), rel=1e-12)
    assert 0.5 < w["max_drift"] < 60.0
    # measured 9.1 deg: past the 5 deg at which the run warns, naming the joint and why it is free
    assert any("most wrist" in x and "no muscle crosses it" in x for x in s["warnings"])


def test_animate_model_writes_the_output_set_and_removes_stale_members(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "motion.bvh").write_text("left by an avatar run")
    code = main(["animate", "--model", "myo:elbow_1dof6muscles", "--motion", "myo_elbow", "--out", str(out),
                 "--no-video", "--quiet"])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["joints.npz", "muscles.png", "summary.json", "tracking.png"]
    s = json.loads((out / "summary.json").read_text())
    # the motion's 97 -> 41 -> 90 deg: tracked within 0.2 deg RMS (measured 0.025), every torque met
    assert s["rms_error_deg"]["r_elbow_flex"] < 0.2 and s["torque_missed_fraction"] == 0.0
    assert s["n_muscles"] == 6 and s["real_time_factor"] > 0 and s["load_s"] > 0 and s["video"] is None
    z = np.load(out / "joints.npz")
    n = int(round(1.6 / 0.002)) + 1  # one pass of the motion at MyoSuite's 2 ms step
    for key in ("excitation", "activation", "force"):
        assert z[key].shape == (n, 6) and np.all(np.isfinite(z[key]))
    assert z["q"].shape == z["q_ref"].shape == (n, 1)
    assert list(z["muscle_names"]) == ["TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA"]


def test_animate_model_renders_an_mp4(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    from limbctl.io.video import offscreen_gl_available

    ok, why = offscreen_gl_available()
    if not ok:
        pytest.skip(why)
    out = tmp_path / "out"
    path = _motion(tmp_path, LIFT)
    assert main(["animate", "--model", str(FIXTURE), "--motion", path, "--out", str(out), "--fps", "10",
                 "--quiet"]) == 0
    import imageio.v3 as iio

    frames = iio.imread(out / "motion.mp4")
    assert frames.shape[0] == 7  # 0.6 s at 10 frames/s, both ends
    assert json.loads((out / "summary.json").read_text())["video"] == "motion.mp4"


def test_avatar_only_flags_are_refused_with_model(tmp_path, capsys):
    assert main(["animate", "--model", str(FIXTURE), "--motion", "x.toml", "--out", str(tmp_path / "o"),
                 "--mass", "80"]) == 2
    assert "--mass applies to the avatar" in capsys.readouterr().err


def test_model_lists_roles_muscles_and_bodies(capsys):
    assert main(["model", str(FIXTURE)]) == 0
    text = capsys.readouterr().out
    assert "shoulder controlled" in " ".join(text.split()) and "wrist uncrossed" in " ".join(text.split())
    assert "muscles: lift, lower" in text and "bodies: upper, hand" in text


@pytest.mark.slow
def test_the_shipped_arm_reach_tracks_within_2_deg_rms():
    pytest.importorskip("myo_sim")
    cfg = mm.config("myo:arm", "myo_arm")
    s = mm.summarize(mm.run(cfg), cfg)
    assert {"shoulder_elv_r", "elbow_flexion_r", "flexion_r"} <= set(s["controlled_joints"])
    assert max(s["rms_error_deg"].values()) < 2.0  # issue 11 (measured 0.03 deg)
    assert s["uncontrolled_joints"]["mcp2_flexion_r"]["role"] == "excluded"


def test_shipped_model_motions_are_apart_from_the_avatars():
    from limbctl.reference.motion import shipped_motions

    assert set(shipped_motions(model_motions=True)) == {"myo_elbow", "myo_arm"}
    assert not set(shipped_motions()) & {"myo_elbow", "myo_arm"}  # the avatar's list (its tests run them all)


FIXTURES = Path(__file__).parent / "fixtures"
FREE_ROOT = FIXTURES / "free_root_one_muscled_hinge.xml"
SLIDE = FIXTURES / "slide_and_hinge.xml"
LOOSE_BALL = FIXTURES / "unnamed_loose_ball.xml"


def test_a_free_root_resting_on_the_floor_reports_its_drift_and_contacts(tmp_path):
    """Issue 17 item 9: the free root is reported (cm, deg from the quaternion), and so are the contacts."""
    cfg = mm.config(str(FREE_ROOT), _motion(tmp_path, LIFT))
    run = mm.run(cfg)
    s = mm.summarize(run, cfg)
    r = s["free_root"]
    assert r["joint"] == "root" and r["drop_limit_cm"] == 5.0 and r["turn_limit_deg"] == 15.0
    # the 20 kg box rests on the floor while the 1 kg arm swings: it settles by less than a millimetre
    # and a degree (measured 0.012 cm, 0.0012 deg), but it is reported, in cm and deg
    assert 0.0 < r["max_drop_cm"] < 0.1 and 0.0 < r["max_turn_deg"] < 1.0
    root = s["uncontrolled_joints"]["root"]
    assert root["kind"] == "free" and root["unit"] == "cm" and root["root"] is True
    a = run.built.model.joint("root").qpos
    shift = np.linalg.norm(run.qpos[:, a:a + 3] - run.qpos[0, a:a + 3], axis=1).max()
    assert root["max_drift"] == pytest.approx(100 * shift, rel=1e-12)  # the same arithmetic, in cm
    # the box's four corners touch the floor every period, and they push on the controlled chain
    assert s["contacts"] == {"max_simultaneous": 4, "fraction_of_periods": 1.0, "bodies": ["base", "world"],
                             "on_controlled_chain": True}
    assert any("does not drive the free root 'root'" in w for w in s["warnings"])
    assert any("contact forces are not in the law's inverse dynamics" in w for w in s["warnings"])
    table = mm.summary_table({**s, "video": None})
    assert "free root (not driven)" in table and "contacts" in table and "up to 4 (base, world)" in table
    import re

    assert re.search(r"uncontrolled joints +1 \(largest drift [0-9.e+-]+ cm, root\)", table)  # with its unit


def test_a_run_whose_free_root_falls_fails_with_the_time(tmp_path, capsys):
    cfg = mm.config(str(FREE_ROOT), _motion(tmp_path, LIFT), root_drop_max=1e-5)
    with pytest.raises(mm.RootFell, match=r"the free root 'root' fell at t=0\.\d+ s: it had dropped .* cm"):
        mm.run(cfg)
    # the same box 40 cm above the floor falls: the CLI fails in one line with the time, nothing written
    high = tmp_path / "high.xml"
    high.write_text(FREE_ROOT.read_text().replace('<body name="base" pos="0 0 0.1">',
                                                  '<body name="base" pos="0 0 0.5">'))
    out = tmp_path / "out"
    assert main(["animate", "--model", str(high), "--motion", _motion(tmp_path, LIFT), "--out", str(out),
                 "--no-video", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the free root 'root' fell at t=" in err[0] and "limits 5 cm, 15 deg" in err[0], err
    assert not out.exists()


def test_the_fall_limits_are_parameters_checked_in_one_line():
    with pytest.raises(LimbctlError, match=r"root_drop_max must be a finite number > 0 m, got -1"):
        mm.config(str(FREE_ROOT), "x.toml", root_drop_max=-1.0)


def test_an_unnamed_joint_gets_a_display_name_and_runs(tmp_path, capsys):
    """Issue 17 item 10: a bare <freejoint/> in an unnamed body (MyoSuite's baoding balls)."""
    assert main(["model", str(LOOSE_BALL)]) == 0
    text = capsys.readouterr().out
    assert "joint1 (unnamed, on body body2)" in text and "body2 (unnamed)" in text
    out = tmp_path / "out"
    assert main(["animate", "--model", str(LOOSE_BALL), "--motion", _motion(tmp_path, LIFT), "--out", str(out),
                 "--no-video", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    ball = s["uncontrolled_joints"]["joint1 (unnamed, on body body2)"]
    # a loose object is no root: it rests on the floor (contact reported, not warned about)
    assert ball["kind"] == "free" and ball["root"] is False and s["free_root"] is None
    assert s["contacts"]["bodies"] == ["body2 (unnamed)", "world"] and s["contacts"]["on_controlled_chain"] is False
    assert not any("contact" in w for w in s["warnings"])
    z = np.load(out / "joints.npz")
    assert list(z["qpos_names"]) == ["shoulder", "joint1 (unnamed, on body body2)"]


SLIDE_MOTION = """
name = "slide"
[[pose]]
move = 0.4
hold = 0.2
joints = { rail = 0.05, tilt = 20 }
"""


def test_a_slide_is_read_and_reported_in_metres(tmp_path, capsys):
    """Issue 17 item 14: a slide's 0.05 in a motion is 5 cm (not 0.05 deg), and its errors are in m."""
    assert main(["model", str(SLIDE)]) == 0
    rows = {ln.split()[0]: ln.split() for ln in capsys.readouterr().out.splitlines() if ln.startswith(("rail", "tilt"))}
    assert rows["rail"][2:6] == ["-0.1", "..", "0.1", "m"] and rows["tilt"][2:6] == ["-90", "..", "90", "deg"]
    cfg = mm.config(str(SLIDE), _motion(tmp_path, SLIDE_MOTION))
    run = mm.run(cfg)
    s = mm.summarize(run, cfg)
    # the rail ends at its 0.05 m pose (feedback linearization: within 1 mm, measured 5e-5 m RMS over the move)
    assert run.result.position[-1, 0] == pytest.approx(0.05, abs=1e-3)
    assert set(s["rms_error_m"]) == {"rail"} and set(s["rms_error_deg"]) == {"tilt"}
    assert s["final_error_m"]["rail"] < 1e-3 and s["max_residual_N"]["rail"] < 1e-9
    assert "rail" not in s["final_error_deg"] and set(s["max_residual_Nm"]) == {"tilt"}
    fig = __import__("limbctl.plotting").plotting.tracking_figure(run.result, slides=["rail"])
    rail = next(ax for ax in fig.axes if ax.get_title() == "rail [m]")
    assert rail.lines[1].get_ydata()[-1] == pytest.approx(run.result.position[-1, 0], rel=1e-12)  # drawn in metres
    with pytest.raises(LimbctlError, match=r"m.toml: pose\[0\].joints.rail must be a number within \[-0.1, 0.1\] m, "
                                           r"got 5"):
        load_model_motion(_motion(tmp_path, SLIDE_MOTION.replace("rail = 0.05", "rail = 5")),
                          MuJoCoModel.from_mjmodel(load_mjmodel(str(SLIDE))), 0.001)


def _gravity(tmp_path, g: str) -> str:
    path = tmp_path / f"g{g}.xml"
    path.write_text(FIXTURE.read_text().replace('gravity="0 0 -9.81"', f'gravity="0 0 -{g}"'))
    return str(path)


def test_a_joint_driven_far_past_its_range_fails_as_diverged(tmp_path, capsys, monkeypatch):
    """Issue 17 item 19: gravity -6e4 throws the shoulder a turn through its stop (finite, so the loop's own
    check passes it); the run fails with time and state, in one line, nothing written."""
    out = tmp_path / "out"
    assert main(["animate", "--model", _gravity(tmp_path, "6e4"), "--motion", _motion(tmp_path, LIFT),
                 "--out", str(out), "--no-video", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "state diverged at t=" in err[0], err
    assert "more than 180 deg beyond its range [-90, 90] deg); state at t=" in err[0]
    assert not out.exists()
    # the issue's -1e6 makes MuJoCo itself warn (bad qacc) and reset: one line still, MuJoCo's log kept off
    monkeypatch.chdir(tmp_path)
    assert main(["animate", "--model", _gravity(tmp_path, "1e6"), "--motion", _motion(tmp_path, LIFT),
                 "--out", str(out), "--no-video", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "state diverged" in err[0], err
    assert not out.exists() and not (tmp_path / "MUJOCO_LOG.TXT").exists()


def test_a_joint_past_its_range_is_reported_with_the_time(tmp_path):
    """Gravity -1e3: the muscles cannot hold the arm, which goes through its stop but not half a turn past."""
    cfg = mm.config(_gravity(tmp_path, "1e3"), _motion(tmp_path, LIFT))
    s = mm.summarize(mm.run(cfg), cfg)
    lr = s["left_range"]
    # measured: left at 0.038 s, reached 127.6 deg; the stop is at 90 deg, the report's tolerance 1 deg
    assert lr["joint"] == "shoulder" and lr["range"] == [-90.0, 90.0] and lr["unit"] == "deg"
    assert 0.0 < lr["t_s"] < 0.6 and 91.0 < lr["extreme"] < 270.0
    assert any("shoulder left its range [-90, 90] deg at t=" in w for w in s["warnings"])
    assert s["torque_missed_fraction"] > 0.9


def test_mujoco_load_errors_and_model_refusals_name_the_file_in_one_line(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco>\n<worldbody>\n<body><joint name='j' type='hinge'/><geom size='x'/></body>\n"
                   "</worldbody>\n</mujoco>\n")
    with pytest.raises(LimbctlError) as exc:
        load_mjmodel(str(bad))
    msg = str(exc.value)
    # MuJoCo's whole message (its element and line), not cut at its first line
    assert "\n" not in msg and msg.startswith(f"model file {str(bad)!r} does not load: ") and "line" in msg.lower()
    bad.write_text("<mujoco>\n<worldbody>\n<body>\n</worldbody>\n</mujoco>\n")  # a tag left open
    with pytest.raises(LimbctlError, match=r"XML parse error 14: .*Line number=3"):
        load_mjmodel(str(bad))
    exo = tmp_path / "exo.xml"  # an exoskeleton's motor beside the muscles, as MyoSuite's elbow_exo has
    exo.write_text(FIXTURE.read_text().replace("</actuator>", "  <motor name='exo' joint='shoulder'/>\n  </actuator>"))
    with pytest.raises(LimbctlError, match=rf"^model {exo}: every actuator must be a muscle .*not muscles: exo"):
        mm.build(mm.config(str(exo), _motion(tmp_path, LIFT)))
    weld = tmp_path / "weld.xml"
    weld.write_text(FIXTURE.read_text().replace("</actuator>", "</actuator>\n  <equality><weld body1='hand'/>"
                                                               "</equality>"))
    with pytest.raises(LimbctlError, match=rf"^model {weld}: equality 0 is of type mjEQ_WELD"):
        mm.build(mm.config(str(weld), _motion(tmp_path, LIFT)))


def test_loading_a_myosuite_model_leaves_no_log_and_prints_nothing(tmp_path, monkeypatch, capfd):
    """Issue 17 item 11: myo:arm's attach warning reaches neither the console nor MUJOCO_LOG.TXT."""
    pytest.importorskip("myo_sim")
    monkeypatch.chdir(tmp_path)
    load_mjmodel("myo:arm")
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    out, err = capfd.readouterr()
    assert "empty prefix" not in out + err


LEGS_SQUAT = """
name = "squat"
[[pose]]
move = 1.0
hold = 0.3
[pose.joints]
hip_flexion_r = 60
knee_angle_r = 90
ankle_angle_r = 20
hip_flexion_l = 60
knee_angle_l = 90
ankle_angle_l = 20
"""


@pytest.mark.slow
def test_myosuite_legs_squat_fails_as_its_pelvis_falls(tmp_path):
    """Issue 17 item 9 on MyoSuite's legs (free pelvis, 80 muscles, feet on the floor): the law does not drive
    the pelvis, which falls (measured: 5 cm down by t = 0.27 s); the run fails instead of reporting tracking."""
    pytest.importorskip("myo_sim")
    cfg = mm.config("myo:legs", _motion(tmp_path, LEGS_SQUAT))
    with pytest.raises(mm.RootFell, match=r"the free root 'root' fell at t=0\.\d+ s"):
        mm.run(cfg)


TORSO_BEND = """
name = "bend"
[[pose]]
move = 0.5
hold = 0.2
joints = { flex_extension = -30, lat_bending = 10 }
[[pose]]
move = 0.5
hold = 0.2
joints = { flex_extension = 0, lat_bending = 0 }
"""


def test_an_excitation_at_its_bound_is_not_a_missed_torque(tmp_path):
    """Issue 17 item 11 on MyoSuite's torso (210 muscles): many excitations sit at their bound while the
    torque is met every period; the summary reports the two apart and the table does not say "saturated"."""
    pytest.importorskip("myo_sim")
    cfg = mm.config("myo:torso", _motion(tmp_path, TORSO_BEND))
    s = mm.summarize(mm.run(cfg), cfg)
    # measured: 42 % of periods with some excitation at 1, every torque met (residual 2e-8 N m, the
    # allocation's tolerance); before, the headline read "saturated fraction 0.424"
    assert s["excitation_at_max_fraction"] > 0.2 and s["torque_missed_fraction"] == 0.0
    assert max(s["max_residual_Nm"].values()) < 1e-6
    assert "saturated_fraction" not in s and "infeasible_fraction" not in s
    table = mm.summary_table({**s, "video": None})
    assert "saturated" not in table and "torque missed (periods)      0.000" in table


def test_the_range_endpoints_limbctl_model_prints_are_accepted(tmp_path, capsys):
    # issue 17 item 17, for a model whose ranges are radians (as MyoSuite's are): 2 rad is 114.59156 deg,
    # printed 114.6 (4 digits) before, which the check then refused; now printed and checked alike
    xml = tmp_path / "arm_rad.xml"
    xml.write_text(FIXTURE.read_text().replace('angle="degree"', 'angle="radian"')
                   .replace('range="-90 90"', 'range="-2 1.3"').replace('range="-60 60"', 'range="-1 1"'))
    assert main(["model", str(xml)]) == 0
    row = next(line.split() for line in capsys.readouterr().out.splitlines() if line.startswith("shoulder "))
    lo, hi = float(row[2]), float(row[4])
    text = f"[start]\nshoulder = {row[2]}\n[[pose]]\nmove = 0.3\njoints = {{ shoulder = {row[4]} }}\n"
    mot = load_model_motion(_motion(tmp_path, text), MuJoCoModel.from_mjmodel(load_mjmodel(str(xml))), 0.001).motion
    # as written, clipped into the model's range (-114.592 is past -2 rad: the range's own float, no arithmetic)
    assert mot.start[0] == -2.0 and mot.phases[0].target[0] == math.radians(hi)
    assert math.degrees(mot.start[0]) == pytest.approx(lo, rel=5e-6)  # half a unit in the 6th digit
    assert math.degrees(mot.phases[0].target[0]) == pytest.approx(hi, rel=5e-6)


def test_animate_model_refuses_an_unstable_or_ragged_period_before_compiling(tmp_path, capsys, monkeypatch):
    """The loop checks its period for every path (issue 18 item 2): ``animate --model`` at ``--wn 300``
    on the fixture (1 ms timestep, one step per period: stable only for ``wn dt < 0.2536``) ran on the
    old code with exit 0, the muscles saturated in 99 % of the periods; now it is refused in one line
    with the pole modulus and the bound. Both that and a ``--dt`` that is no whole number of timesteps
    are refused before the law's kernels compile (the old code found the ragged ``--dt`` after it)."""
    from limbctl.loop import precompile

    def no_compile():
        raise AssertionError("the law's kernels were compiled before the period was checked")

    monkeypatch.setattr(precompile, "warm_mujoco_law", no_compile)
    path = _motion(tmp_path, LIFT)
    for flags, message in ((["--wn", "300"], r"wn\*dt = 0\.3, but the discrete loop is stable only for "
                                             r"wn\*dt < 0\.2536 here \(largest pole modulus [\d.]+ >= 1\); "
                                             r"use --dt < 0\.000845\d* s or --wn < 253\.\d* rad/s"),
                           (["--dt", "0.0015"], r"dt must be a whole multiple \(>= 1\) of the model timestep "
                                                r"0\.001 s, got 0\.0015")):
        out = tmp_path / "o"
        assert main(["animate", "--model", str(FIXTURE), "--motion", path, "--out", str(out), "--no-video"]
                    + flags) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and re.search(message, err), err
        assert not out.exists()
