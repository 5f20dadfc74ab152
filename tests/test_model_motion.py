"""`limbctl animate --model`: motions naming a MuJoCo muscle model's joints (limbctl.experiments.model_motion)."""

import json
import math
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
    assert s["rms_error_deg"]["shoulder"] < 0.5 and s["infeasible_fraction"] == 0.0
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
    assert s["rms_error_deg"]["r_elbow_flex"] < 0.2 and s["infeasible_fraction"] == 0.0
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
