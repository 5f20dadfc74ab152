"""The foot-locking IK (:mod:`limbctl.reference.stance_ik`, ``track --mot --foot-lock``) on OpenSim's example
walk mapped onto ``myo:legs``: the stance feet the plates show come onto the floor and stop sliding.

Pure Python and MuJoCo's kinematics (no Numba kernel is compiled); the whole trial's 211 frames take ~0.2 s
of IK."""

import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.reference.opensim.forces import foot_loads, read_external_loads, read_plates
from limbctl.reference.opensim.mapping import load_mapping
from limbctl.reference.opensim.storage import read_storage
from limbctl.reference.opensim.trajectory import motion_trajectory
from limbctl.reference.stance_ik import FootLock, StanceParams, lock_reference

from gait_trial import GRF, IK, LOADS, MISSING

pytestmark = pytest.mark.skipif(not IK.is_file(), reason=MISSING)


@pytest.fixture(scope="module")
def walk():
    from limbctl.plants.mujoco_model import load_mjmodel

    m = load_mjmodel("myo:legs")
    tr = motion_trajectory(read_storage(IK, coordinates=True), m, load_mapping("gait2392"))
    side_of_body = {m.body(int(ids[0])).name: s for s, ids in tr.feet.items()}
    loads = foot_loads(read_plates(read_storage(GRF)), tr.ground, tr.time, None, read_external_loads(LOADS),
                       side_of_body)
    return m, tr, loads


def test_the_stance_feet_come_onto_the_floor_and_stop_sliding(walk):
    m, tr, loads = walk
    out, moved = lock_reference(m, tr, loads, FootLock.ON, 6.0, float(tr.time[0]))
    rep = out.report["foot_lock"]
    before, after = rep["stance_height_cm"]["before"], rep["stance_height_cm"]["after"]
    # the diagnosis this fixes: the floor scale leaves the right foot 1.2-2.2 cm up through its stance
    assert before["right"]["mean"] > 1.0
    for s in ("right", "left"):
        # the IK meets each stance frame to 0.1 mm; the 6 Hz zero-phase filter of the change rounds it off at the
        # stance's ends, where the change steps (measured 0.17 / 0.12 cm RMS, 0.04 / 0.01 cm mean): 3 mm RMS and
        # 1 mm mean are an order below the 1.3 / 0.8 cm before, and past MuJoCo's few-mm contact penetration
        assert after[s]["rms"] <= 0.3 and abs(after[s]["mean"]) <= 0.1, (s, after[s])
        # a treadmill walk (the belt 1.0 m/s) over a floor at rest: the stance feet's median speed from ~1.0 m/s
        # to what their roll from heel to toe leaves (measured 0.03 m/s); 0.1 m/s is a tenth of the belt
        assert rep["stance_sliding_m_s"]["before"][s] > 0.9
        assert rep["stance_sliding_m_s"]["after"][s] <= 0.1
    assert rep["belt_velocity_m_s"][1] == pytest.approx(1.0, abs=0.05)  # myo:legs faces -y: the belt runs +y
    # the plates' centres of pressure move with the feet: by the root's horizontal shift at the plates' times
    k = np.nonzero(np.isfinite(loads.point[0, :, 0]))[0][-1]
    shift = [np.interp(loads.time[k], tr.time, out.qpos[:, c] - tr.qpos[:, c]) for c in (0, 1)]
    np.testing.assert_allclose(moved.point[0, k, :2] - loads.point[0, k, :2], shift, atol=1e-9)  # linear: exact
    # RRA's users read the change per coordinate: the pelvis height's ~1 cm, the ankles' few degrees
    assert 0.5 <= rep["change"]["pelvis_height"]["rms"] <= 2.0
    assert rep["change"]["ankle_angle_r"]["max"] < 10.0


def test_a_stance_threshold_at_or_below_zero_is_one_line():
    with pytest.raises(LimbctlError, match=r"^stance force_n must be a finite number > 0 N, got 0$"):
        StanceParams(force_n=0)


def test_the_cli_choices_are_the_enums():
    from limbctl.cli.track import FOOT_LOCK_CHOICES

    assert FOOT_LOCK_CHOICES == tuple(f.value for f in FootLock)
