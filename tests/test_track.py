"""``limbctl track``: a BVH clip retargeted onto the avatar and tracked by its muscles (issue 12).

Through the command line (:func:`limbctl.cli.main`), on short clips: the
project's own ``animate`` BVH comes back; ``motion.bvh`` on the clip's own
skeleton retargets to the tracked angles; a clip beyond the muscles' strength
is reported saturated; a push knocks the avatar off and it comes back; the
root follows the clip; bad input is one line, exit 2, nothing written.
Synthetic clips come from the independent writer of ``tests/test_mocap.py``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from limbctl.cli import main
from limbctl.reference.bvh_read import parse_bvh, read_bvh
from limbctl.reference.inverse import clip_motion
from limbctl.reference.retarget import retarget
import real_clips
from test_mocap import GOOD, J, MODEL, NAMES, RANGES, _clip_text, _cmu_names, _extremity_error, _known_angles

DT = 1e-3


def _track(tmp_path: Path, bvh: Path, *extra: str, name: str = "out") -> tuple[Path, dict]:
    out = tmp_path / name
    rc = main(["track", "--bvh", str(bvh), "--out", str(out), "--no-video", "--quiet", *extra])
    assert rc == 0
    return out, json.loads((out / "summary.json").read_text())


def _at(npz, t: np.ndarray) -> np.ndarray:
    """A joints.npz's q at times t [s], columns in its joint order [rad]."""
    return np.stack([np.interp(t, npz["t"], npz["q"][:, i]) for i in range(npz["q"].shape[1])], axis=1)


# ----------------------------------------------------------------------------- round trip
def test_animate_bvh_tracked_gives_its_angles_back_and_motion_bvh_retargets_to_the_tracked(tmp_path):
    anim = tmp_path / "anim"
    assert main(["animate", "--motion", "wave", "--duration", "1.5", "--out", str(anim), "--no-video",
                 "--quiet"]) == 0
    a = np.load(anim / "joints.npz")
    tf = np.arange(0.0, 1.5 + 1e-9, 1 / 30)  # the BVH's frames

    def rms_error(b) -> np.ndarray:
        """The animate run's angles at the BVH's frames vs the tracked ones at the same instants [deg]."""
        assert list(a["joint_names"]) == list(b["joint_names"]) and b["t"][-1] >= tf[-1]  # every frame tracked
        err = np.degrees(_at(b, tf) - a["q"][np.rint(tf / DT).astype(int)])
        return np.sqrt(np.mean(err**2, axis=0))

    # with the default 6 Hz low-pass, within the bound: the filter rounds off the wave's minimum-jerk
    # starts and stops a little (measured 0.062 deg, elbow_flex_r)
    _, s0 = _track(tmp_path, anim / "motion.bvh", name="filtered")
    assert s0["lowpass"]["cutoff_hz"] == 6.0
    assert rms_error(np.load(tmp_path / "filtered" / "joints.npz")).max() < 0.5  # the bound, per joint
    # unfiltered: measured 0.020 deg (elbow_flex_r): the spline through 30 fps frames of a minimum-jerk move
    # plus the controller's tracking error (0.02 deg); a wrong joint order, sign or time shift gives degrees
    out, s = _track(tmp_path, anim / "motion.bvh", "--lowpass", "0")
    assert s["clip"]["skeleton_map"] == "limbctl" and s["clip"]["dropped"] == [] and s["clip"]["folded"] == {}
    assert s["lowpass"] == {"cutoff_hz": 0.0, "design": "off"}
    b = np.load(out / "joints.npz")
    rms = rms_error(b)
    assert rms.max() < 0.05, dict(zip(b["joint_names"], rms))
    assert s["within_strength"] and s["saturated_fraction"] == 0.0

    # motion.bvh re-read and retargeted gives the tracked angles back at its frames. Tolerance 0.01 deg: the
    # file rounds angles to 1e-6 deg; the wave passes shoulder abduction 90 deg, the Cardan lock, where the
    # decomposition amplifies that rounding by 1/|cos| (measured 5e-7 deg here)
    clip = read_bvh(out / "motion.bvh")
    assert clip.names == read_bvh(anim / "motion.bvh").names
    back = retarget(clip)
    cols = [back.joint_names.index(n) for n in b["joint_names"]]
    t_clip = np.arange(clip.n_frames) * clip.frame_time
    diff = np.degrees(np.abs(back.angles[:, cols] - _at(b, t_clip)))
    assert diff.max() < 1e-2, diff.max()

    # a window of the clip: --start 0.5 --duration 0.5 gives its frames 15..30 (16), starting on the clip's
    # frame 15 (the file's frame time is rounded to 1e-9 s: no frame may be lost to it)
    out2, s2 = _track(tmp_path, anim / "motion.bvh", "--start", "0.5", "--duration", "0.5", name="window")
    w = read_bvh(out2 / "motion.bvh")
    assert w.n_frames == 16 and read_bvh(out2 / "avatar.bvh").n_frames == 16
    c = np.load(out2 / "joints.npz")
    back2 = retarget(w)
    t_w = np.arange(w.n_frames) * w.frame_time
    assert np.degrees(np.abs(back2.angles[:, cols] - _at(c, t_w))).max() < 1e-2  # as above
    assert np.degrees(np.abs(_at(c, t_w) - _at(b, 0.5 + t_w))).max() < 0.1  # the same motion, 0.5 s later


def test_motion_bvh_is_the_clip_itself_where_the_avatar_can_make_it():
    # a CMU-named clip with clavicles, extra spine and neck links and hip joints (folded), toes and fingers
    # (dropped), a T-pose rest, Y-up: writing the retargeted angles back on it gives the clip's own channels
    # (to the file's 1e-6 rounding; the alignment is inverted exactly, the folded joints keep their rotations)
    q = _known_angles(np.random.default_rng(12), 12)
    clip = parse_bvh(_clip_text(q, _cmu_names(), arm_deg=90.0), "tpose.bvh")
    ret = retarget(clip)
    assert ret.folded and ret.dropped
    out = clip_motion(clip, ret, ret.angles, np.arange(clip.n_frames))
    assert np.abs(out - clip.motion).max() < 1e-3  # [deg]: rounding only; a wrong C, A or order gives degrees
    # a Mixamo-axes clip in centimetres with positions on every joint, interleaved with the rotations, and
    # mixed channel orders: written back through io.bvh.clip_text and read again, the same channels
    from limbctl.io.bvh import clip_text

    orders = {"spine0": "XYZ", "upper_arm_r": "YXZ", "thigh_l": "ZYX"}
    six = parse_bvh(_clip_text(q, _cmu_names(), unit=0.01, six=True, interleave=True, orders=orders), "six.bvh")
    ret6 = retarget(six)
    assert ret6.unit.name == "CENTIMETRE"
    again6 = parse_bvh(clip_text(six, clip_motion(six, ret6, ret6.angles, np.arange(six.n_frames)), six.frame_time))
    assert again6.names == six.names and again6.channels == six.channels
    np.testing.assert_allclose(again6.offsets, six.offsets, rtol=0, atol=1e-6)  # written with 6 decimals
    assert np.abs(again6.motion - six.motion).max() < 1e-3  # [deg, cm]: the 1e-6 rounding of both files
    # and an elbow abduction the avatar cannot make (the residual) is absent from what is written back
    bent = q.copy()
    swing = {"forearm_r": Rotation.from_euler("x", np.full((12, 1), 25.0), degrees=True)}
    clip2 = parse_bvh(_clip_text(bent, _cmu_names(), swing=swing), "bent.bvh")
    ret2 = retarget(clip2)
    assert ret2.residual_rms_deg()["elbow_r"] > 20.0
    out2 = clip_motion(clip2, ret2, ret2.angles, np.arange(clip2.n_frames))

    again = retarget(parse_bvh(clip_text(clip2, out2, clip2.frame_time), "again.bvh"))
    assert np.degrees(np.abs(again.angles - ret2.angles)).max() < 1e-3
    assert again.residual_rms_deg()["elbow_r"] < 1e-3  # the written-back clip is one the avatar can make


def test_a_motionbuilder_shaped_walk_tracked_puts_hands_feet_and_head_where_the_clip_does(tmp_path):
    # the measure: forward kinematics of the written motion.bvh against the input clip, relative to the
    # root, on a clip shaped like a MotionBuilder export (tests/real_clips.py). Before: feet 16-17 %, hands
    # 13-18 %, head 0.6 % of the height; the goal is 3 %
    text, _ = real_clips.walk_clip(120, mirrored=False)
    bvh = tmp_path / "walk.bvh"
    bvh.write_text(text)
    out, s = _track(tmp_path, bvh)
    err = _extremity_error(text, (out / "motion.bvh").read_text())
    assert max(err.values()) < 3.0, err
    # measured 0.009 %: the tracking error (0.05 deg at most) on the retarget's exact walk
    assert max(err.values()) < 0.1, err
    assert s["within_strength"] and s["clip"]["jumps"] == {}


def test_a_partial_clip_tracked_lists_its_missing_hands_and_warns(tmp_path, capsys):
    from test_mocap import _rigify_names

    names = _rigify_names() | {"head": "face", "hand_l": None, "hand_r": None, "finger_l": None, "finger_r": None}
    bvh = tmp_path / "rigify.bvh"
    bvh.write_text(_clip_text(np.zeros((31, len(NAMES))), names, axes="blender_z_up"))
    out = tmp_path / "partial"
    assert main(["track", "--bvh", str(bvh), "--out", str(out), "--no-video"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["clip"]["missing"] == ["hand_r", "hand_l"] and s["rms_error_deg"]["wrist_flex_l"] < 0.1
    assert "no joint for hand_r, hand_l (map rigify): their joints are held at neutral" in capsys.readouterr().out


# ----------------------------------------------------------------------------- strength and reaction
def test_a_clip_beyond_the_muscles_strength_reports_saturation(tmp_path, capsys):
    # the knees and hips swung through half their range at 4 Hz: q'' = A w^2 ~ 0.6 rad * 630 /s^2 = 380 rad/s^2
    # on the thigh and shank needs several times the pairs' F0 r (avatar_joints.toml: 3x static gravity)
    n, ft = 61, 1 / 120
    t = np.arange(n) * ft
    q = np.zeros((n, len(NAMES)))
    for name in ("hip_flex_r", "hip_flex_l", "knee_flex_r", "knee_flex_l"):
        lo, hi = RANGES[J[name]]
        q[:, J[name]] = 0.5 * (lo + hi) + 0.45 * (hi - lo) * np.sin(2 * math.pi * 4.0 * t) * np.minimum(t / 0.1, 1)
    q[:, J["knee_flex_r"]] = np.clip(q[:, J["knee_flex_r"]], *RANGES[J["knee_flex_r"]])
    bvh = tmp_path / "fast.bvh"
    bvh.write_text(_clip_text(q, _cmu_names(), frame_time=ft))
    out = tmp_path / "fast"
    assert main(["track", "--bvh", str(bvh), "--out", str(out), "--no-video"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert not s["within_strength"] and s["saturated_fraction"] > 0.05  # measured 1.0: every period
    assert set(s["saturated_joints"]) & {"hip_flex_r", "knee_flex_r"}
    assert "strength" in capsys.readouterr().out


def test_saturation_at_a_jump_of_the_clip_is_blamed_on_the_jump_not_the_muscles(tmp_path, capsys):
    # a frame missing from a clip: the elbow 20 -> 110 deg between two frames at 30 fps; the spline through the
    # step asks for some 10^4 rad/s^2 and the elbow's pair saturates -- because of the clip, not its strength
    n = 46
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_l"]] = np.radians(np.where(np.arange(n) < 16, 20.0, 110.0))
    bvh = tmp_path / "jump.bvh"
    bvh.write_text(_clip_text(q, _cmu_names()))
    out = tmp_path / "jump"
    assert main(["track", "--bvh", str(bvh), "--out", str(out), "--no-video"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["clip"]["jumps"]["elbow_flex_l"]["count"] == 1
    assert s["saturated_fraction_at_jumps"] > 0.0 and s["saturated_fraction"] == 0.0 and s["within_strength"]
    text = capsys.readouterr().out
    assert "reference jumps" in text and "the reference's jump, not the muscles' limit" in text
    assert "the muscles' limit, not the controller's" not in text


def test_a_push_knocks_the_avatar_off_and_it_comes_back(tmp_path):
    bvh = tmp_path / "still.bvh"
    q = np.zeros((37, len(NAMES)))
    q[:, J["elbow_flex_r"]] = math.radians(60.0)
    bvh.write_text(_clip_text(q, _cmu_names()))
    _, s = _track(tmp_path, bvh, "--perturb", "push:hand_r:0.3:0.1:0,0,60")
    (p,) = s["perturbations"]
    assert p["onset_s"] == pytest.approx(0.3, abs=1e-12) and p["end_s"] == pytest.approx(0.4, abs=1e-12)
    assert p["deviation_before_deg"] < 0.1  # tracking a still pose: the controller's error alone
    # 60 N up on the hand for 0.1 s: an impulse of 6 N s; the feedback (wn = 20 rad/s) holds the deviation to
    # degrees, not tens; measured 9.1 deg on the elbow, back within 1 deg 0.31 s after the push ends
    assert 1.0 < p["max_deviation_deg"] < 20.0
    assert p["worst_joint"] in ("elbow_flex_r", "shoulder_flex_r", "shoulder_abd_r", "shoulder_rot_r", "wrist_flex_r")
    assert p["recovery_time_s"] is not None and p["recovery_time_s"] < 0.6
    assert s["within_strength"]  # whatever the push saturates is the push's, not the reference's


def test_root_follow_moves_the_pelvis_along_the_clip(tmp_path):
    n, ft = 31, 1 / 30
    t = np.arange(n) * ft
    root = np.stack([0.4 * t, 0.1 * np.sin(2 * math.pi * t), np.full(n, 0.95)], axis=1)  # avatar axes [m]
    yaw = Rotation.from_euler("z", 30.0 * t[:, None], degrees=True)
    bvh = tmp_path / "walk.bvh"
    bvh.write_text(_clip_text(np.zeros((n, len(NAMES))), _cmu_names(), root_pos=root, pelvis=yaw))
    out, s = _track(tmp_path, bvh, "--root", "follow")
    assert s["root"] == "follow" and s["worst_rms_error_deg"] < 0.1
    av = read_bvh(out / "avatar.bvh")
    pos = av.local_translations(0)  # BVH axes: X forward, Y up, Z = -left
    scale = s["clip"]["clip_height_m"]  # the clip's size; the avatar's pelvis moves in proportion to its own
    d = pos - pos[0]
    ratio = d[-1, 0] / (root[-1, 0] - root[0, 0])
    assert ratio == pytest.approx(1.0, rel=0.2) and scale > 0  # the rig is about the avatar's size
    assert d[:, 1] == pytest.approx(np.zeros(n), abs=1e-9)  # no vertical motion in the clip
    assert np.sign(-d[7, 2]) == np.sign(root[7, 1] - root[0, 1])  # lateral: BVH -Z is the avatar's left
    heading = av.local_rotations(0).apply([1.0, 0.0, 0.0])  # the pelvis' forward in BVH axes
    ang = np.degrees(np.arctan2(-heading[:, 2], heading[:, 0]))
    assert ang[-1] == pytest.approx(30.0, abs=0.1)  # the clip turns 30 deg about up: so does the avatar's pelvis


def _replay_data(html_path: Path) -> dict:
    """The run embedded in a replay page (limbctl.serve.replay.replay_html): body and ghost poses (F, nb, 7)."""
    import base64

    text = html_path.read_text()
    block = text.split('<script type="application/json" id="limbctl-data">', 1)[1].split("</script>", 1)[0]
    data = json.loads(block.replace("<\\/", "</"))
    nb = len(data["scene"]["bodies"])
    pose = lambda k: np.frombuffer(base64.b64decode(data[k]), "<f4").reshape(-1, nb, 7)  # noqa: E731
    return {"scene": data["scene"], "fps": data["fps"], "body": pose("body_pose"), "ghost": pose("ghost_pose")}


def test_track_html_replays_the_avatar_with_the_clip_as_ghost_and_the_root_moving(tmp_path):
    n, ft = 31, 1 / 30
    t = np.arange(n) * ft
    root = np.stack([0.4 * t, np.zeros(n), np.full(n, 0.95)], axis=1)  # 0.4 m/s forward [m]
    bvh = tmp_path / "walk.bvh"
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_r"]] = np.radians(30.0 + 30.0 * (1 - np.cos(math.pi * t)))  # 30 -> 90 deg, smooth
    bvh.write_text(_clip_text(q, _cmu_names(), root_pos=root))
    out, s = _track(tmp_path, bvh, "--root", "follow", "--html")
    text = (out / "motion.html").read_text()
    assert 'src="http' not in text and "/three.module" not in text  # self-contained
    r = _replay_data(out / "motion.html")
    pelvis = r["scene"]["bodies"].index("pelvis")
    moved = r["body"][-1, pelvis, :3] - r["body"][0, pelvis, :3]
    # the pelvis follows the clip's root as in the run (0.4 m in 1 s, scaled to the avatar: ratio ~1, as
    # test_root_follow_moves_the_pelvis_along_the_clip measures it in avatar.bvh)
    assert np.linalg.norm(moved) == pytest.approx(0.4, rel=0.2)
    assert np.allclose(r["ghost"][:, pelvis], r["body"][:, pelvis], atol=1e-6)  # the same root for the ghost
    # the ghost is the retargeted clip: the hands apart from the body by what the tracking error allows
    hand = r["scene"]["bodies"].index("hand_r")
    gap = np.linalg.norm(r["ghost"][:, hand, :3] - r["body"][:, hand, :3], axis=1)
    assert gap.max() < 0.05 and gap.max() > 0  # worst joint error (deg) over a 0.7 m arm: cm at most
    assert s["worst_rms_error_deg"] < 2.0
    # without --html a later run removes the page it left
    _track(tmp_path, bvh, "--root", "follow")
    assert not (out / "motion.html").exists()


# ----------------------------------------------------------------------------- the clip's end
def test_motion_bvh_has_every_frame_of_a_clip_not_a_whole_number_of_periods(tmp_path):
    # 62 frames at 120 fps: 61 / 120 = 0.508333 s, not a whole number of 1 ms periods. The tracked time
    # covers the clip (509 periods, the last one past its end holding the end's state), so motion.bvh and
    # avatar.bvh have the clip's 62 frames; tracking only the whole periods within it (508) lost the last
    # frame (61 written, 0.33 ms = 0.04 frames short of it)
    n, ft = 62, 1 / 120
    t = np.arange(n) * ft
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_r"]] = np.radians(40.0 + 20.0 * np.sin(2 * math.pi * t))
    bvh = tmp_path / "odd.bvh"
    bvh.write_text(_clip_text(q, _cmu_names(), frame_time=ft))
    out, s = _track(tmp_path, bvh)
    clip, back = read_bvh(bvh), read_bvh(out / "motion.bvh")
    assert back.n_frames == clip.n_frames == n and read_bvh(out / "avatar.bvh").n_frames == n
    assert s["simulated_s"] == pytest.approx(0.509, abs=1e-9)  # 509 periods [s]; the clip lasts 0.508333
    # the last frame written is the tracked end: retargeted back, the tracked angles at the clip's last
    # instant (to the file's 1e-6 deg rounding amplified near the Cardan lock, as in the round trip: 1e-2 deg)
    npz = np.load(out / "joints.npz")
    cols = [retarget(back).joint_names.index(n) for n in npz["joint_names"]]
    last = retarget(back).angles[-1, cols]
    assert np.degrees(np.abs(last - _at(npz, np.array([clip.duration]))[0])).max() < 1e-2


# ----------------------------------------------------------------------------- memory
def _peak_mib(fn) -> float:
    """Peak of Python's and numpy's traced allocations while ``fn()`` runs [MiB]."""
    import tracemalloc

    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def test_a_run_beyond_memory_is_refused_before_anything_big_is_allocated(tmp_path, capsys):
    # a 200,000-frame clip in a 2.6 MB file (a CMU skeleton whose root alone has channels): 6,667 s at 30 fps,
    # 6.7 million periods of 5,267 B (record and reference) = 33 GiB; and --dt 1e-6 on a 2 s clip, 2 million
    # periods (10 GiB). Both were sampled whole (10 and 5 GB resident) before the record's cap refused them.
    # Refused before: what is allocated is the parsed clip (measured 110 MiB traced for the long one, in a
    # fresh process: the frame lines' Python strings); 256 MiB is 2.5 % of what sampling the long one took
    head = GOOD.split("MOTION")[0].replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 0")
    long = tmp_path / "long.bvh"
    long.write_text(head + "MOTION\nFrames: 200000\nFrame Time: 0.0333333\n" + "0 0.9 0 0 0 0\n" * 200000)
    assert long.stat().st_size < 3e6 and read_bvh(long).n_frames == 200000
    short = tmp_path / "short.bvh"
    short.write_text(_clip_text(np.zeros((61, len(NAMES))), _cmu_names()))  # 2 s at 30 fps
    for argv in (["track", "--bvh", str(long), "--out", str(tmp_path / "out")],
                 ["track", "--bvh", str(short), "--dt", "1e-6", "--out", str(tmp_path / "out")],
                 ["track", "--bvh", str(short), "--dt", "1e-9", "--out", str(tmp_path / "out")],
                 ["serve", "--bvh", str(long), "--port", "0"]):
        rc = []
        assert _peak_mib(lambda: rc.append(main([*argv, "--no-video", "--quiet"] if argv[0] == "track"
                                                else argv))) < 256, argv
        err = capsys.readouterr().err
        assert rc == [2] and err.count("\n") == 1, err
        assert all(p in err for p in ("--duration", "control periods", "limit is 4 GiB")), err
        assert ("--dt" in err) == (argv[0] == "track"), err  # serve plays the clip at a period that is no flag
        assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- bad input
def _offset(text: str, xyz: str) -> str:
    """``text`` with its first JOINT's OFFSET set to ``xyz``."""
    i = text.index("OFFSET", text.index("JOINT"))
    return text[:i] + "OFFSET " + xyz + text[text.index("\n", i):]


@pytest.mark.parametrize(
    "edit, part",
    [
        (lambda s: s.replace("HIERARCHY\n", "", 1), "no HIERARCHY"),
        (lambda s: s.split("MOTION")[0], "no MOTION"),
        (lambda s: s.replace("Frames: 3", "Frames: 4"), "3 frame lines"),
        (lambda s: s.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 3 Zrotation Xrot Yrotation", 1),
         "unknown channel 'Xrot'"),
        (lambda s: s[: s.rindex("\n", 0, -1)] + "\n" + " ".join(["nan"] + s.rstrip().rsplit("\n", 1)[1].split()[1:])
         + "\n", "finite"),
        (lambda s: s.replace("Hips", "Becken").replace("Spine", "Wirbel").replace("Left", "Links"), "match no skeleton map"),
        (lambda s: s.replace("Frame Time: 0.03333333", "Frame Time: 1e300"), "Frame Time must be within [0.0001, 1] s"),
        (lambda s: s.replace("Frame Time: 0.03333333", "Frame Time: 1e6"), "Frame Time must be within [0.0001, 1] s"),
        (lambda s: _offset(s, "0 1e308 0"), "rest skeleton spans 1e+308 file units"),
    ],
    ids=["no-hierarchy", "no-motion", "frame-count", "channel-name", "nan", "no-map", "frame-time-1e300",
         "frame-time-1e6", "offset-1e308"],
)  # fmt: skip
def test_bad_clip_is_one_line_exit_2_nothing_written(tmp_path, capsys, edit, part):
    bvh = tmp_path / "bad.bvh"
    bvh.write_text(edit(GOOD))
    out = tmp_path / "out"
    assert main(["track", "--bvh", str(bvh), "--out", str(out), "--no-video", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bvh) in err and part in err, err
    assert not out.exists()


def test_bad_map_and_model_are_one_line_exit_2_nothing_written(tmp_path, capsys):
    bvh = tmp_path / "ok.bvh"
    bvh.write_text(GOOD)
    cases = []
    mp = tmp_path / "mine.toml"
    mp.write_text('name = "mine"\n[bodies]\npelvis = "Hips"\ntorso = "Chest"\n')  # the clip has no Chest
    cases.append((["--skeleton", str(mp)], [str(bvh), "bodies.torso", "'Chest'"]))
    mp2 = tmp_path / "typo.toml"
    mp2.write_text('name = "typo"\n[bodies]\npelvis = "Hips"\nthorax = "Spine"\n')  # no avatar body thorax
    cases.append((["--skeleton", str(mp2)], [str(mp2), "bodies.thorax", "unknown avatar body"]))
    cases.append((["--model", "myo_arm"], ["model file 'myo_arm' does not exist"]))  # --bvh on a model: issue 19
    cases.append((["--duration", "10"], ["--duration"]))
    cases.append((["--dt", "1e300"], ["--dt 1e+300 s", "use --dt < 0.01268 s"]))  # was a LinAlgError (issue 17)
    # issue 17: the pelvis is welded to the world; a push on it was accepted and moved nothing
    cases.append((["--perturb", "push:pelvis:0.01:0.01:0,20,0"], ["--perturb", "'pelvis' is welded to the world"]))
    for extra, parts in cases:
        out = tmp_path / "out"
        assert main(["track", "--bvh", str(bvh), "--out", str(out), "--no-video", "--quiet", *extra]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), err
        assert not out.exists()


# ----------------------------------------------------------------------------- the two loops
@pytest.mark.parametrize("root", ["fixed", "follow"])
def test_compiled_loop_equals_the_python_stepped_one(tmp_path, root):
    from limbctl.experiments import mocap_track as mt
    from limbctl.perturbations import parse

    n, ft = 16, 1 / 30
    t = np.arange(n) * ft
    q = np.zeros((n, len(NAMES)))
    q[:, J["elbow_flex_r"]] = np.radians(30 + 40 * np.sin(2 * np.pi * t))
    q[:, J["hip_flex_l"]] = np.radians(20 * np.sin(3 * np.pi * t))
    root_pos = np.stack([0.3 * t, 0 * t, np.full(n, 0.95)], axis=1)
    bvh = tmp_path / "c.bvh"
    bvh.write_text(_clip_text(q, _cmu_names(), root_pos=root_pos))
    cfg = mt.config(bvh=str(bvh), root=mt.RootMode(root), perturbations=parse("push:hand_r:0.1:0.05:0,40,0", 0.5))
    prepared = mt.prepare(cfg)
    a = mt.run(cfg, prepared=prepared, warm_up=False)[0]
    b = mt.run(mt.config(**{**cfg.__dict__, "compiled": False}), prepared=prepared, warm_up=False)[0]
    assert a.meta["loop"] == "core, compiled" and b.meta["loop"] == "core, Python-stepped"
    # the same arithmetic in another order (fastmath): rounding only, over 500 periods and a push
    for k in ("position", "qd", "excitation", "activation", "torque"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=0, atol=1e-7, err_msg=k)
    assert np.array_equal(a.saturated, b.saturated)


def test_measure_tracks_the_synthetic_clip_within_the_bound():
    # the bench's clip, shortened: within the muscles' strength, so the issue's 2 deg worst-joint RMS applies
    from limbctl.experiments import mocap_track as mt

    r = mt.measure(3.0, 30.0, log=lambda m: None)
    assert r["frames"] == 91 and r["clip_s"] == pytest.approx(3.0, abs=1e-6)
    assert r["saturated_fraction"] == 0.0
    assert r["worst_rms_error_deg"] < 2.0  # the bound; measured 0.01 deg (300 s: 0.010)
    assert r["read_retarget_sample_s"] > 0 and r["wall_s"] > 0 and r["loop"] == "core, compiled"
