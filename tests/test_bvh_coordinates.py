"""limbctl.reference.bvh_coordinates and ``limbctl track --model MODEL --bvh CLIP`` (issue 19 item 3): a BVH clip
through the avatar's retargeting as OpenSim's Rajagopal coordinates, tracked by MyoSuite's legs on the ground as
``--mot`` is.

Oracles: a clip made from known avatar angles and a known root path gives them back as coordinates; each
coordinate's sign is checked on the two models themselves (the MyoSuite body turns about the axis the avatar's
hinge turns its own); bad input is one line, exit 2, nothing written."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limbctl.cli import main
from limbctl.reference.bvh_coordinates import AVATAR_TO_OPENSIM, LEG_COORDINATES, ROTATION_ORDER, bvh_storage
import real_clips
from test_mocap import J, MODEL, NAMES, _clip_text, _cmu_names

FPS = 120.0
"""The clips' frame rate [1/s]: a motion-capture studio's (Vicon, OptiTrack at 120 Hz)."""
ANGLE_TOL_DEG = 1e-3
"""Coordinate vs the known avatar angle [deg]: the clip rounds angles to 1e-6 deg and lengths to 1e-6 units, and
the retarget of a standing-rest clip is exact (tests/test_mocap.py); a wrong sign or column gives degrees."""
POSITION_TOL_M = 1e-6
"""Root position vs the known path [m]: the file's 1e-6 cm rounding, far below; a wrong axis gives centimetres."""


def _walk(n: int = 240, **kw) -> tuple[str, np.ndarray, np.ndarray, Rotation]:
    """A CMU-named, standing-rest BVH walk at FPS: the avatar's walk angles, a root path [m, avatar axes] and the
    pelvis turning and tilting; returns the text, the angles, the path and the pelvis orientation."""
    t = np.arange(n) / FPS
    q = real_clips.walk_angles(n, FPS)
    root = np.column_stack([1.2 * t, 0.02 * np.sin(2 * math.pi * 0.9 * t), 0.95 + 0.02 * np.sin(4 * math.pi * 0.9 * t)])
    pelvis = Rotation.from_euler("zyx", np.column_stack([8.0 * np.sin(2 * math.pi * 0.9 * t), 3.0 + 0 * t,
                                                         2.0 * np.sin(2 * math.pi * 0.9 * t)]), degrees=True)
    return _clip_text(q, _cmu_names(), frame_time=1 / FPS, root_pos=root, pelvis=pelvis, unit=0.01, **kw), q, root, \
        pelvis


def test_a_clip_of_known_angles_and_root_comes_back_as_its_coordinates(tmp_path):
    text, q, root, pelvis = _walk()
    p = tmp_path / "walk.bvh"
    p.write_text(text)
    bc = bvh_storage(str(p))
    st = bc.storage
    assert st.in_degrees and st.time[1] == pytest.approx(1 / FPS, abs=1e-8)  # the frame time printed to 1e-8 s
    for a, o, sign in LEG_COORDINATES:
        np.testing.assert_allclose(st.column(o), sign * np.degrees(q[:, J[a]]), atol=ANGLE_TOL_DEG, err_msg=o)
    P = AVATAR_TO_OPENSIM
    pos = np.column_stack([st.column(c) for c in ("pelvis_tx", "pelvis_ty", "pelvis_tz")])
    np.testing.assert_allclose(pos, root @ P.T, atol=POSITION_TOL_M)
    # the pelvis: body-fixed ZXY angles in OpenSim's ground give the avatar's pelvis orientation back
    eul = np.radians(np.column_stack([st.column(c) for c in ("pelvis_tilt", "pelvis_list", "pelvis_rotation")]))
    back = P.T @ Rotation.from_euler(ROTATION_ORDER, eul).as_matrix() @ P
    np.testing.assert_allclose(back, pelvis.as_matrix(), atol=math.radians(ANGLE_TOL_DEG))
    assert bc.report["skeleton_map"] == "cmu" and bc.report["unit"] == "centimetre"
    assert "elbow_flex_r" in bc.report["not_carried"] and set(bc.report["coordinates"]) == {o for _, o, _ in
                                                                                          LEG_COORDINATES}


def _axes_of(m: mujoco.MjModel, d: mujoco.MjData, right: str, left: str, up_body: str) -> np.ndarray:
    """A model's forward, left, up [world] at its neutral pose: up against gravity, left from the right foot to
    the left, forward = left x up."""
    up = -np.asarray(m.opt.gravity) / np.linalg.norm(m.opt.gravity)
    lft = d.xpos[m.body(left).id] - d.xpos[m.body(right).id]
    lft -= (lft @ up) * up
    lft /= np.linalg.norm(lft)
    return np.column_stack([np.cross(lft, up), lft, up])


@pytest.mark.parametrize("avatar_joint,coordinate,sign", LEG_COORDINATES, ids=[c for _, c, _ in LEG_COORDINATES])
def test_each_coordinate_turns_myosuites_body_the_way_the_avatar_hinge_turns_its_own(avatar_joint, coordinate, sign):
    """The sign oracle on the models themselves: the avatar's hinge at +0.3 rad turns its body by a rotation vector;
    MyoSuite's coordinate at sign * 0.3 rad must turn its body the same way, along the bodies' own forward, left and
    up (cosine > 0.9: measured 1.000 at the hips, 0.997 at the knees and 0.979 at the ankles, whose OpenSim axis is
    oblique to the anatomical one by 12 deg; a wrong sign gives about -1)."""
    pytest.importorskip("myo_sim")
    from limbctl.plants.mujoco_model import load_mjmodel

    child = {"hip": "thigh", "knee": "shank", "ankle": "foot"}
    myo_child = {"hip": "femur", "knee": "tibia", "ankle": "talus"}
    part, s = avatar_joint.split("_")[0], avatar_joint[-1]

    def turn(m, jname, value, body, right, left):
        d = mujoco.MjData(m)
        mujoco.mj_kinematics(m, d)
        axes = _axes_of(m, d, right, left, body)
        R0 = d.xmat[m.body(body).id].reshape(3, 3).copy()
        d.qpos[m.joint(jname).qposadr[0]] = value
        mujoco.mj_kinematics(m, d)
        R1 = d.xmat[m.body(body).id].reshape(3, 3)
        return axes.T @ Rotation.from_matrix(R1 @ R0.T).as_rotvec()

    a = turn(MODEL, avatar_joint, 0.3, f"{child[part]}_{s}", "foot_r", "foot_l")
    myo = load_mjmodel("myo:legs")
    b = turn(myo, coordinate, sign * 0.3, f"{myo_child[part]}_{s}", "calcn_r", "calcn_l")
    cos = float(a @ b / np.linalg.norm(a) / np.linalg.norm(b))
    assert cos > 0.9, (avatar_joint, coordinate, a, b)


def _no_root(text: str) -> str:
    """The clip with its root's position channels removed (a clip without a root path)."""
    lines = text.splitlines()
    k = next(i for i, ln in enumerate(lines) if "CHANNELS 6" in ln)
    lines[k] = lines[k].replace("CHANNELS 6 Xposition Yposition Zposition", "CHANNELS 3")
    m = lines.index("MOTION")
    for i in range(m + 3, len(lines)):
        lines[i] = " ".join(lines[i].split()[3:])
    return "\n".join(lines) + "\n"


def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    pytest.importorskip("myo_sim")
    from gait_trial import IK

    text = _walk(60)[0]
    good = tmp_path / "walk.bvh"
    good.write_text(text)
    unknown = tmp_path / "unknown.bvh"
    unknown.write_text(text.replace("Hips", "Becken").replace("LeftUpLeg", "Oberschenkel_L"))
    rootless = tmp_path / "rootless.bvh"
    rootless.write_text(_no_root(text))
    m = ["--model", "myo:legs"]
    cases = [
        ([*m, "--bvh", str(unknown)], ["unknown.bvh"]),
        ([*m, "--bvh", str(rootless)], ["rootless.bvh", "'Hips' has no position channels"]),
        ([*m, "--bvh", str(good), "--mot", str(IK)], ["--mot", "not allowed with", "--bvh"]),
        ([*m, "--bvh", str(good), "--grf", str(IK)], ["--grf goes with --mot"]),
        ([*m, "--bvh", str(good), "--root", "follow"], ["--root is for the avatar"]),
        ([*m, "--bvh", str(good), "--perturb", "push:pelvis:0.1:0.1:0,10,0"], ["--perturb is not available"]),
        ([*m, "--bvh", str(good), "--skeleton", "mixamo"], ["mixamo"]),
        ([*m, "--bvh", str(good), "--duration", "9"], ["--duration"]),
        ([*m, "--bvh", str(good), "--scale", "height"], ["--scale height", "floor or none"]),
        (["--model", "myo:elbow_1dof6muscles", "--bvh", str(good)], ["no free joint"]),
    ]
    for extra, parts in cases:
        out = tmp_path / "out"
        try:
            rc = main(["track", *extra, "--out", str(out), "--no-video", "--quiet"])
        except SystemExit as exc:  # argparse's own refusals (one line: flags.Parser)
            rc = exc.code
        assert rc == 2, extra
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), (extra, err)
        assert not out.exists()


def test_track_model_bvh_runs_the_ground_pipeline_on_myosuites_legs(tmp_path, capsys):
    """A 120 fps MotionBuilder-shaped walk (bones along X, legs up at rest) on myo:legs: the --mot pipeline's
    outputs, the retarget in summary.json, the clip's root the free root's reference."""
    pytest.importorskip("myo_sim")
    text, q = real_clips.walk_clip(n=120, fps=FPS)
    p = tmp_path / "lafan.bvh"
    p.write_text(text)
    out = tmp_path / "walk"
    rc = main(["track", "--model", "myo:legs", "--bvh", str(p), "--duration", "0.3", "--out", str(out),
               "--no-video", "--quiet", "--html"])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    assert s["bvh"] == str(p) and s["mot"] is None and s["mapping"].startswith("rajagopal")
    assert s["retarget"]["skeleton_map"] == "cmu" and s["retarget"]["frame_time_s"] == pytest.approx(1 / FPS, 1e-6)
    assert s["fell"] is None and s["t_end_s"] == pytest.approx(0.3, abs=1e-9)
    for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_l"):
        assert c in s["rms_error_deg"] and c in s["motion"]["mapped"]
    assert set(s["rms_error_cm"]) == {"pelvis_tx", "pelvis_ty", "pelvis_tz"}
    for name in ("joints.npz", "activations.sto", "muscle_forces.sto", "tracking.png", "activations.png",
                 "residuals.png", "motion.html"):
        assert (out / name).is_file(), name
    z = np.load(out / "joints.npz")
    # the reference's knee is the clip's (the avatar's walk angle, after the 6 Hz low-pass): the reference row
    # at t follows the known knee within the filter's effect on a 0.9 Hz gait (measured below 1 deg)
    k = list(z["joint_names"]).index("knee_angle_r")
    t = z["time"] - z["time"][0]
    known = np.degrees(np.interp(t, np.arange(q.shape[0]) / FPS, q[:, NAMES.index("knee_flex_r")]))
    assert np.abs(np.degrees(z["q_ref"][:, k]) - known).max() < 1.0
