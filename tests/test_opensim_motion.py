"""OpenSim motion files in (limbctl.reference.opensim): reading, malformed files, force plates, the mapping
onto MyoSuite's legs, checked by forward kinematics against the force plates' own heel strikes."""

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.reference.opensim.forces import LOADED_N, foot_loads, read_external_loads, read_plates
from limbctl.reference.opensim.mapping import detect, load_mapping, parse_mapping
from limbctl.reference.opensim.storage import read_storage
from limbctl.reference.opensim.trajectory import RootScale, feet_clearance, motion_trajectory

from gait_trial import DATA, GRF, IK, LOADS, MISSING

pytestmark = pytest.mark.skipif(not IK.is_file(), reason=MISSING)

SUBJECT01_PELVIS_OVER_CALCN_M = 0.9936
"""subject01.osim (opensim-models Models/Gait2392_Simbody), every coordinate at 0: pelvis origin 1.015 m,
calcn_r origin 0.0214 m above ground (computed with opensim 4.6)."""


@pytest.fixture(scope="module")
def legs():
    from limbctl.plants.mujoco_model import load_mjmodel

    return load_mjmodel("myo:legs")


@pytest.fixture(scope="module")
def ik():
    return read_storage(IK, coordinates=True)


@pytest.fixture(scope="module")
def walk(legs, ik):
    return motion_trajectory(ik, legs, load_mapping("gait2392"))


def test_reads_the_example_trial(ik):
    assert ik.in_degrees is True and ik.name == "Coordinates"
    assert ik.data.shape == (211, 23) and ik.columns[:2] == ("pelvis_tilt", "pelvis_list")
    assert ik.time[0] == pytest.approx(0.5, abs=1e-12) and ik.time[-1] == pytest.approx(4.0, abs=1e-12)
    assert ik.frame_time == pytest.approx(1 / 60, rel=1e-9)
    plates = read_plates(read_storage(GRF, "--grf"))
    assert [p.name for p in plates.plates] == ["", "1_"]
    # the README's figures: peak vertical force 805 N (right plate) and 811 N (left)
    assert [round(float(p.force[:, 1].max())) for p in plates.plates] == [805, 811]


def _copy(tmp_path, src, edit, name="bad.mot"):
    lines = Path(src).read_text().splitlines()
    out = tmp_path / name
    out.write_text("\n".join(edit(lines)) + "\n")
    return out


def _row(lines, k):
    return lines.index("endheader") + 2 + k  # the k-th data row's index


@pytest.mark.parametrize("edit, message", [
    (lambda L: L[:_row(L, 3)] + [L[_row(L, 5)]] + L[_row(L, 4):],
     r"line 16: time 0\.56666667 s does not increase from the row before \(line 15"),
    (lambda L: L[:_row(L, 2)] + [L[_row(L, 2)].replace("19.18693645", "nan", 1).replace("18.33081981", "nan")]
     + L[_row(L, 3):], r"line 14, column 8 \(hip_flexion_r\): nan"),
    (lambda L: [s for s in L if not s.startswith("inDegrees")], r"no inDegrees=yes\|no"),
    (lambda L: L[:_row(L, 1)] + ["\t".join(L[_row(L, 1)].split()[:-1])] + L[_row(L, 2):],
     r"line 13: 23 values, the labels \(line 11\) name 24 columns"),
    (lambda L: [s.replace("nColumns=24", "nColumns=25") for s in L], r"line 4: nColumns=25 but line 11 labels 24"),
    (lambda L: [s.replace("nRows=211", "nRows=212") for s in L], r"line 3: nRows=212 but the file has 211 rows"),
    (lambda L: [s for s in L if s != "endheader"], r"no 'endheader' line"),
    (lambda L: [s.replace("inDegrees=yes", "inDegrees=maybe") for s in L], r"line 5: inDegrees='maybe'"),
    (lambda L: L[:_row(L, 0)] + [L[_row(L, 0)].replace("4.76281529", "4.7x", 1)] + L[_row(L, 1):],
     r"line 12, column 2 \(pelvis_tilt\): '4.7x' is not a number"),
])
def test_malformed_coordinates_one_line_naming_file_and_line(tmp_path, edit, message):
    bad = _copy(tmp_path, IK, edit)
    with pytest.raises(LimbctlError, match=message) as exc:
        read_storage(bad, coordinates=True)
    assert "\n" not in str(exc.value) and str(bad) in str(exc.value)


def test_older_header_styles_read_alike(tmp_path, ik):
    lines = IK.read_text().splitlines()
    body = lines[lines.index("endheader"):]
    simm = tmp_path / "simm.mot"  # SIMM's motion header: "key value", datacolumns / datarows
    simm.write_text("\n".join(["name subject01_walk1_ik", "datacolumns 24", "datarows 211", "range 0.5 4.0",
                               "inDegrees yes"] + body) + "\n")
    v0 = tmp_path / "v0.sto"  # no version line, no nRows / nColumns
    v0.write_text("\n".join(["Coordinates", "inDegrees=yes"] + body) + "\n")
    for p in (simm, v0):
        st = read_storage(p, coordinates=True)
        np.testing.assert_array_equal(st.data, ik.data)
        assert st.columns == ik.columns


def test_grf_columns_in_every_style_and_foreign_ones_refused(tmp_path):
    lines = GRF.read_text().splitlines()
    k = next(i for i, s in enumerate(lines) if s.startswith("time"))
    rl = lines[:k] + [lines[k].replace("\tground_", "\tR_ground_").replace("1_ground", "L_ground")] + lines[k + 1:]
    p = tmp_path / "rl.mot"
    p.write_text("\n".join(rl) + "\n")
    plates = read_plates(read_storage(p, "--grf"))
    assert sorted(pl.name for pl in plates.plates) == ["L_", "R_"]
    assert sorted(pl.identifiers[0] for pl in plates.plates) == ["L_ground_force_v", "R_ground_force_v"]
    bad = tmp_path / "bad_grf.mot"
    bad.write_text("\n".join(lines[:k] + [lines[k].replace("1_ground_force_vx", "Fx1")] + lines[k + 1:]) + "\n")
    with pytest.raises(LimbctlError, match=r"not OpenSim ground-reaction columns, first 'Fx1'") as exc:
        read_plates(read_storage(bad, "--grf"))
    assert "\n" not in str(exc.value)
    gone = tmp_path / "no_cop.mot"
    gone.write_text("\n".join(lines[:k] + [lines[k].replace("1_ground_force_pz", "1_ground_force_vq")]
                              + lines[k + 1:]) + "\n")
    with pytest.raises(LimbctlError, match="not OpenSim ground-reaction"):
        read_plates(read_storage(gone, "--grf"))


def test_map_detected_and_knee_sign_checked_against_the_data(legs, ik, walk):
    name, why = detect(ik.columns, ik.column, ik.in_degrees)
    assert name == "gait2392", why
    knee = legs.joint("knee_angle_r").qposadr[0]
    q = np.degrees(walk.qpos[:, knee])
    # Gait2392's knee (-72..1 deg in this walk) becomes MyoSuite's 0..120 deg; the file's 1 deg of
    # hyperextension, after the 6 Hz filter, is what is left below 0 (reported as out of range)
    assert q.min() > -1.0 and 60.0 < q.max() < 72.0
    raw = motion_trajectory(ik, legs, load_mapping("gait2392"), lowpass_hz=0.0)
    np.testing.assert_allclose(raw.qpos[:, knee], -np.radians(ik.column("knee_angle_r")), atol=1e-12)
    assert set(walk.report["out_of_range"]) <= {"knee_angle_r", "knee_angle_l"}
    assert walk.report["unknown"] == ["lumbar_extension", "lumbar_bending", "lumbar_rotation"]
    assert walk.report["held"] == [] and len(walk.report["coupled"]) == 14
    assert any("lumbar_extension" in w for w in walk.report["warnings"])


def test_root_frames_and_scale(legs, walk):
    # myo:legs faces -y (heel to toe), z up: OpenSim's +X (forward) -> -y, +Y -> +z, +Z (right) -> -x
    np.testing.assert_allclose(walk.ground.rotation, [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], atol=1e-3)
    # the right hip lies to the model's right (-x) of the pelvis at every frame
    d = mujoco.MjData(legs)
    for k in range(0, walk.time.size, 30):
        d.qpos[:] = walk.qpos[k]
        mujoco.mj_kinematics(legs, d)
        right = d.xmat[legs.body("pelvis").id].reshape(3, 3)[:, 2]  # the pelvis's Z axis: OpenSim's right
        assert right[0] < -0.95
    # the scale that puts the deepest stance on the floor implies the subject's pelvis height: within
    # 2 cm of subject01.osim's own (the feet of MyoSuite's and Gait2392's models differ by about that)
    assert walk.report["scale"]["source_pelvis_height_m"] == pytest.approx(SUBJECT01_PELVIS_OVER_CALCN_M, abs=0.02)
    assert walk.report["scale"]["value"] == pytest.approx(0.925 / SUBJECT01_PELVIS_OVER_CALCN_M, rel=0.02)


def _heel_strikes(walk, loads):
    out = []
    for k, side in enumerate(loads.sides):
        on = loads.vertical()[k] > LOADED_N
        for i in np.nonzero(on[1:] & ~on[:-1])[0] + 1:
            if walk.time[0] <= loads.time[i] <= walk.time[-1]:
                out.append((side, float(loads.time[i])))
    return out


HEEL_STRIKE_TOL_M = 0.03
"""At the plate's heel strike (its vertical force through 20 N) the foot's lowest point is within 3 cm of the
floor: MyoSuite's foot is not the subject's (its heel capsules are 2 cm in radius, the scale fits the legs'
length, not the foot's), and at 20 N the heel has just touched. A wrong knee sign (every knee hyperextended
by its flexion) lifts the lower foot more than 6 cm off the floor (the test after this one)."""
STANCE_TOL_M = 0.02
"""At every frame of a walk one foot at least is on the floor: the lower foot is within 2 cm of it."""


def test_mapped_pose_puts_the_feet_on_the_floor_at_heel_strike(legs, walk):
    fc = feet_clearance(legs, walk)
    loads = foot_loads(read_plates(read_storage(GRF, "--grf")), walk.ground, walk.time, None,
                       read_external_loads(LOADS), {"calcn_r": "right", "calcn_l": "left"})
    strikes = _heel_strikes(walk, loads)
    assert len(strikes) == 4  # right at 0.62, 1.85 s; left at 1.25, 2.46 s (the plates end at 2.5 s)
    for side, t in strikes:
        h = float(np.interp(t, walk.time, fc[side][0]))
        assert 0.0 <= h < HEEL_STRIKE_TOL_M, (side, t, h)
    lower = np.minimum(fc["right"][0], fc["left"][0])
    assert lower.min() == pytest.approx(0.0, abs=1e-9)  # scale "floor": the deepest stance touches it
    assert lower.max() < STANCE_TOL_M


def test_the_heel_strike_check_fails_with_the_wrong_knee_sign(legs, ik):
    wrong = parse_mapping({"name": "wrong", "root": {"rotation": ["pelvis_tilt", "pelvis_list", "pelvis_rotation"],
                                                     "translation": ["pelvis_tx", "pelvis_ty", "pelvis_tz"]}},
                          "wrong-knee-sign")
    tr = motion_trajectory(ik, legs, wrong)
    fc = feet_clearance(legs, tr)
    assert np.minimum(fc["right"][0], fc["left"][0]).max() > 3 * STANCE_TOL_M


def test_nearest_foot_agrees_with_the_external_loads(legs, walk):
    fc = feet_clearance(legs, walk)
    plates = read_plates(read_storage(GRF, "--grf"))
    by_xml = foot_loads(plates, walk.ground, walk.time, None, read_external_loads(LOADS),
                        {"calcn_r": "right", "calcn_l": "left"})
    nearest = foot_loads(plates, walk.ground, walk.time, {s: fc[s][1] for s in fc})
    assert nearest.report["plates"]["ground_force_v"]["right"] == 1.0
    assert nearest.report["plates"]["1_ground_force_v"]["left"] == 1.0
    within = (plates.time >= walk.time[0]) & (plates.time <= walk.time[-1])
    np.testing.assert_allclose(nearest.force[:, within], by_xml.force[:, within], atol=1e-9)
    # forces rotate into the world, newtons unchanged: the vertical is OpenSim's vy
    np.testing.assert_allclose(by_xml.force[0, :, 2], plates.plates[0].force[:, 1], atol=1e-9)


def test_root_rates_in_mujocos_free_joint_convention(legs, walk):
    # MuJoCo's own mj_differentiatePos between neighbours is the oracle of the central difference, to O(h^2):
    # the root turns at most ~1 rad/s with ~10 rad/s^2, so h^2 |w''| / 6 at h = 1/60 s is below 0.01 rad/s
    h = walk.frame_time
    for k in range(5, walk.time.size - 5, 17):
        v = np.zeros(legs.nv)
        mujoco.mj_differentiatePos(legs, v, 2 * h, walk.qpos[k - 1], walk.qpos[k + 1])
        np.testing.assert_allclose(walk.qvel[k, :6], v[:6], atol=0.01)
        np.testing.assert_allclose(walk.qvel[k, 6:], v[6:], atol=1e-9)  # hinges and slides: the same difference


def test_lowpass_refused_at_nyquist_and_unwritten_map_keys(legs, ik):
    with pytest.raises(LimbctlError, match=r"below the Nyquist frequency"):
        motion_trajectory(ik, legs, load_mapping("gait2392"), lowpass_hz=30.0)
    with pytest.raises(LimbctlError, match=r"unknown key 'sgin'"):
        parse_mapping({"coordinates": {"knee_angle_r": {"sgin": -1}}}, "typo.toml")
    off = motion_trajectory(ik, legs, load_mapping("gait2392"), lowpass_hz=0.0)
    assert off.report["filter"]["design"] == "off"
    hip = legs.joint("hip_flexion_r").qposadr[0]
    np.testing.assert_allclose(off.qpos[:, hip], np.radians(ik.column("hip_flexion_r")), atol=1e-12)


def test_scale_height_uses_the_maps_source_height(legs, ik):
    tr = motion_trajectory(ik, legs, load_mapping("gait2392"), scale=RootScale.HEIGHT)
    assert tr.report["scale"]["value"] == pytest.approx(
        tr.report["scale"]["model_pelvis_height_m"] / 0.9339, rel=1e-12)
    assert math.isfinite(tr.floor_z)


def test_ground_depth_puts_the_lowest_foot_point_that_far_below_the_floor(legs, ik):
    depth = 0.003
    tr = motion_trajectory(ik, legs, load_mapping("gait2392"), lowpass_hz=0.0, ground_depth=depth)
    plain = motion_trajectory(ik, legs, load_mapping("gait2392"), lowpass_hz=0.0)
    fc, fp = feet_clearance(legs, tr), feet_clearance(legs, plain)
    low = np.minimum(fc["right"][0], fc["left"][0])
    assert np.min(np.minimum(fp["right"][0], fp["left"][0])) > -1e-9  # the scale alone: never below the floor
    np.testing.assert_allclose(low, -depth, rtol=0, atol=1e-9)  # a vertical shift of the whole body: exact
    shift = tr.report["grounding"]["shift_m"]
    assert shift["max"] <= -depth + 1e-12 and shift["min"] > -0.03  # only down, by the float (1.6 cm) at most
