"""Motion files: validation with one-line errors, and the minimum-jerk target generator."""

import math

import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.reference.motion import MotionReference, load_motion, parse_motion, shipped_motions

JOINTS = ("elbow", "wrist")
RANGES = np.radians([[0.0, 150.0], [-70.0, 80.0]])


def _write(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_text(text)
    return str(p)


GOOD = """
name = "t"
[[pose]]
name = "up"
move = 0.5
hold = 0.1
joints = { elbow = 90 }
[[pose]]
name = "down"
move = 0.5
joints = { wrist = 10 }
"""


def test_shipped_motions_present():
    assert {"wave", "throw", "star"} <= set(shipped_motions())


def test_unnamed_joints_hold_previous_pose(tmp_path):
    m = load_motion(_write(tmp_path, GOOD), JOINTS, RANGES)
    np.testing.assert_allclose(np.degrees(m.phases[1].target), [90.0, 10.0], rtol=1e-12)
    assert m.one_pass_duration() == pytest.approx(1.1, rel=1e-12)


@pytest.mark.parametrize("text,message", [
    (GOOD.replace("elbow = 90", "knee = 90"), "m.toml: pose[0].joints.knee: unknown joint; allowed: elbow, wrist"),
    (GOOD.replace("elbow = 90", "elbow = 170"), "m.toml: pose[0].joints.elbow must be a number within [0, 150] deg, got 170"),
    (GOOD.replace("move = 0.5\nhold", "move = 0\nhold"), "m.toml: pose[0].move must be a number > 0 s, got 0"),
    (GOOD.replace("move = 0.5\nhold", "move = -1\nhold"), "m.toml: pose[0].move must be a number > 0 s, got -1"),
    (GOOD.replace("hold = 0.1", "hold = -0.1"), "pose[0].hold must be a number >= 0 s"),
    (GOOD + "\n[[pose]\n", "m.toml: malformed TOML"),
    (GOOD.replace('name = "t"', 'name = "t"\nspeed = 2'), "m.toml: unknown field 'speed'"),
    (GOOD.replace("hold = 0.1", 'advance = "sometimes"'), "pose[0].advance must be one of time, reached"),
    (GOOD.replace('name = "down"', 'name = "down"\nnext = "nowhere"'), "pose[1].next must name a pose (up, down)"),
    ('name = "x"\n', "m.toml: pose must be a non-empty array"),
    (GOOD.replace('name = "t"', "name = {a=1}"), "m.toml: name must be a string, got {'a': 1}"),
    (GOOD.replace('name = "up"', "name = 3"), "m.toml: pose[0].name must be a string, got 3"),
])
def test_bad_motion_files(tmp_path, text, message):
    with pytest.raises(LimbctlError) as exc:
        load_motion(_write(tmp_path, text), JOINTS, RANGES)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_unknown_motion_name():
    with pytest.raises(LimbctlError, match="--motion must be a file or one of .*wave"):
        load_motion("moonwalk", JOINTS, RANGES)


def test_reference_is_minimum_jerk_between_poses():
    doc = {"pose": [{"name": "a", "move": 1.0, "joints": {"elbow": 60}}]}
    m = parse_motion(doc, "doc", JOINTS, RANGES)
    ref = MotionReference(m)
    q, qd, qdd = ref(0.5)
    # midpoint of a minimum-jerk move: half way, peak speed 1.875 D/T, zero acceleration (exact)
    assert q[0] == pytest.approx(math.radians(30), rel=1e-12)
    assert qd[0] == pytest.approx(1.875 * math.radians(60), rel=1e-12)
    assert qdd[0] == pytest.approx(0.0, abs=1e-12)


def test_every_range_endpoint_limbctl_model_prints_is_accepted(tmp_path, capsys):
    # issue 17 item 17: "must be a number within [-60, 180] deg, got 180" for 32 of the 50 endpoints
    # `limbctl model` prints (avatar.xml holds the ranges as radians rounded to 1e-8 rad)
    from limbctl.cli import main
    from limbctl.models import avatar

    assert main(["model"]) == 0
    printed = {}
    for line in capsys.readouterr().out.splitlines():
        cells = line.split()
        if len(cells) > 3 and cells[2] == "..":
            printed[cells[0]] = (float(cells[1]), float(cells[3]))
    model = avatar.build_model()
    names, ranges = avatar.joint_names(model), avatar.joint_ranges(model)
    assert set(printed) == set(names)
    low = ", ".join(f"{n} = {printed[n][0]:g}" for n in names)
    high = ", ".join(f"{n} = {printed[n][1]:g}" for n in names)
    path = _write(tmp_path, f"[[pose]]\nmove = 0.5\njoints = {{ {low} }}\n[[pose]]\nmove = 0.5\njoints = {{ {high} }}\n")
    m = load_motion(path, names, ranges)
    # the printed endpoint as written, clipped into the range the model holds (to the bit: no arithmetic)
    for k in (0, 1):
        want = np.clip(np.radians([printed[n][k] for n in names]), ranges[:, 0], ranges[:, 1])
        np.testing.assert_array_equal(m.phases[k].target, want)
    # which is the printed number to the model's rounding of its radians (1e-8 rad = 6e-7 deg)
    np.testing.assert_allclose(np.degrees(m.phases[1].target), [printed[n][1] for n in names], rtol=0, atol=1e-6)
    # and just past the printed endpoint is still refused, naming the range as printed
    with pytest.raises(LimbctlError, match=r"shoulder_flex_r must be a number within \[-60, 180\] deg, got 180.001"):
        load_motion(_write(tmp_path, "[[pose]]\nmove = 0.5\njoints = { shoulder_flex_r = 180.001 }\n"), names, ranges)
