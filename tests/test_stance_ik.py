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
from limbctl.reference.opensim.trajectory import feet_clearance, motion_trajectory
from limbctl.reference.stance_ik import (FootLock, StanceParams, foot_plan, lock_feet, lock_reference, reference_stance,
                                        stance_plan)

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


def test_each_stance_frame_is_put_on_the_floor_by_the_ik(walk):
    """Unfiltered (``lowpass_hz`` 0), the IK's own work per frame: each stance foot's lowest point on the floor."""
    m, tr, loads = walk
    pf = np.column_stack([np.interp(tr.time, loads.time, loads.force[i, :, 2]) for i in range(2)])
    cov = (tr.time >= loads.time[0]) & (tr.time <= loads.time[-1])
    lm = lock_feet(m, tr, FootLock.HEIGHT, 0.0, StanceParams(), pf, cov)
    fc = feet_clearance(m, lm.trajectory)
    for i, s in enumerate(tr.feet):
        h = fc[s][0][lm.stance[:, i]]
        assert h.size > 100  # 64 / 61 % of the walk's 211 frames
        # the IK stops within tolerance_m (0.1 mm) of the floor: 0.11 mm leaves the round-off; the frames past it
        # are those whose toes' hinge reaches its range (mtp +-30 deg) before the toes lie flat (measured 90 / 88 %
        # within, RMS 0.07 / 0.10 cm): 80 % and 0.2 cm RMS, against 1.3 / 0.8 cm mean before
        assert np.mean(np.abs(h) <= 1.1e-4) >= 0.8, s
        assert np.sqrt(np.mean(h ** 2)) <= 2e-3, s
    assert lm.report["stance_height_cm"]["before"]["right"]["mean"] > 1.0  # the diagnosis: the right foot 1.2-2.2 cm up


def test_the_stance_feet_come_onto_the_floor_and_stop_sliding(walk):
    m, tr, loads = walk
    out, moved = lock_reference(m, tr, loads, FootLock.ON, 6.0, float(tr.time[0]))
    rep = out.report["foot_lock"]
    before, after = rep["stance_height_cm"]["before"], rep["stance_height_cm"]["after"]
    # the diagnosis this fixes: the floor scale leaves the right foot 1.2-2.2 cm up through its stance
    assert before["right"]["mean"] > 1.0
    for s in ("right", "left"):
        # low-passed as the coordinates (6 Hz, zero phase), the change is rounded off at the stance's ends, where
        # it steps (measured 0.29 / 0.17 cm RMS, -0.05 / -0.04 cm mean): 4 mm RMS and 1 mm mean, against the
        # 1.3 / 0.8 cm RMS before
        assert after[s]["rms"] <= 0.4 and abs(after[s]["mean"]) <= 0.1, (s, after[s])
        # a treadmill walk (the belt 1.0 m/s) over a floor at rest: the stance feet's median speed from ~1.0 m/s
        # to what their roll from heel to toe leaves (measured 0.03 / 0.04 m/s); 0.1 m/s is a tenth of the belt
        assert rep["stance_sliding_m_s"]["before"][s] > 0.9
        assert rep["stance_sliding_m_s"]["after"][s] <= 0.1
    assert rep["belt_velocity_m_s"][1] == pytest.approx(1.0, abs=0.05)  # myo:legs faces -y: the belt runs +y
    # the plates' centres of pressure move with the feet: by the root's horizontal shift at the plates' times
    k = np.nonzero(np.isfinite(loads.point[0, :, 0]))[0][-1]
    shift = [np.interp(loads.time[k], tr.time, out.qpos[:, c] - tr.qpos[:, c]) for c in (0, 1)]
    np.testing.assert_allclose(moved.point[0, k, :2] - loads.point[0, k, :2], shift, atol=1e-9)  # linear: exact
    # RRA's users read the change per coordinate: the pelvis height's 1-2 cm, the ankles' few degrees, the toes
    # flat in push-off (Gait2392's IK holds mtp at 0)
    assert 0.5 <= rep["change"]["pelvis_height"]["rms"] <= 2.0
    assert rep["change"]["ankle_angle_r"]["rms"] < 5.0 and rep["change"]["mtp_angle_r"]["rms"] > 3.0
    # myo:legs' pedestal (1.05 m in radius) is shorter than the walk over ground (3.5 m): the path is placed back
    # along the walk so its feet stay on it longest (from 1.55 s unplaced to 2.3 s), and the time is said
    assert rep["placed_m"][1] > 0.3 and 2.0 < rep["leaves_floor_s"] < 2.6
    assert any("leaves the model's level floor" in w for w in out.report["warnings"])


def test_a_stance_threshold_at_or_below_zero_is_one_line():
    with pytest.raises(LimbctlError, match=r"^stance force_n must be a finite number > 0 N, got 0$"):
        StanceParams(force_n=0)


def test_a_root_cutoff_at_the_motions_nyquist_is_one_line_before_the_ik(walk):
    m, tr, loads = walk
    nyq = 0.5 / tr.frame_time  # the trial's 60 Hz: 30 Hz
    with pytest.raises(LimbctlError, match=r"^stance root_lowpass_hz must be 0 \(off\) or within \(0, 30\) Hz"):
        lock_feet(m, tr, FootLock.HEIGHT, 0.0, StanceParams(root_lowpass_hz=nyq))


def test_the_cli_choices_are_the_enums():
    from limbctl.cli.track import FOOT_LOCK_CHOICES

    assert FOOT_LOCK_CHOICES == tuple(f.value for f in FootLock)


def test_each_stance_foot_keeps_its_heading(walk):
    """The mapped walk's stance feet twist on the floor (toes turning in as the knee flexes: MyoSuite's knee couples
    a tibial rotation Gait2392's planar knee has not); MuJoCo's friction holds a planted foot, so the hip rotation
    missed by as much (``hip_rotation_r`` -31 deg at 0.82 s with residuals off). Unfiltered, the IK holds each
    stance's heading at its mean through the hip rotation."""
    m, tr, loads = walk
    pf = np.column_stack([np.interp(tr.time, loads.time, loads.force[i, :, 2]) for i in range(2)])
    cov = (tr.time >= loads.time[0]) & (tr.time <= loads.time[-1])
    rep = lock_feet(m, tr, FootLock.HEIGHT, 0.0, StanceParams(), pf, cov).report
    tw = rep["stance_twist_deg"]
    for s in ("right", "left"):
        # before: each stance's heading spans 7.2 / 12.3 deg on average (right / left), up to 11.5 / 15.3 deg
        assert tw["before"][s]["mean"] > 6.0, (s, tw["before"][s])
        # after: the row stops at tolerance_m over heading_lever_m (1e-3 rad) but where the toes' hinge reaches its
        # range first and the frame's IK stops unmet (15 frames; measured 0.26 / 0.39 deg mean, 0.53 / 1.45 max):
        # 0.5 deg mean and 2 deg at most, a tenth of the twist before
        assert tw["after"][s]["mean"] <= 0.5 and tw["after"][s]["max"] <= 2.0, (s, tw["after"][s])
        assert rep["change"][f"hip_rotation_{s[0]}"]["rms"] > 1.0  # the hip rotation is what turned the foot back
    off = lock_feet(m, tr, FootLock.HEIGHT, 0.0, StanceParams(heading_hold=False), pf, cov).report
    assert "hip_rotation_r" not in off["change"]  # without the hold the IK leaves the hips alone, as before
    assert off["stance_twist_deg"]["after"]["left"]["mean"] > 6.0


def test_the_swing_foot_keeps_its_clearance_and_the_root_its_vertical_acceleration(walk):
    """The root's drop that puts a stance foot on the floor lowers the swing foot as much: without the swing rows
    the locked reference's swing toes went below the floor (the left's just after its toe-off at 0.77 s, where the
    walk on MuJoCo's contacts caught them); with them each swing foot's lowest point stays near its height before,
    by its knee. And the root's change, stepping where the stance changes, was at 6 Hz a vertical acceleration of
    the whole body the plates did not measure (the analysis's vertical GRF 20.7 % of body weight RMS off, against
    6.5 % unlocked); smoothed at 1 Hz (root_lowpass_hz, off by default) with the hinges solving the rest, it is not."""
    m, tr, loads = walk
    pf = np.column_stack([np.interp(tr.time, loads.time, loads.force[i, :, 2]) for i in range(2)])
    cov = (tr.time >= loads.time[0]) & (tr.time <= loads.time[-1])
    before = feet_clearance(m, tr)
    k = (tr.time >= 0.5) & (tr.time <= 2.5)  # the plates' span
    old = StanceParams(heading_hold=False, swing_clearance=False, root_lowpass_hz=0.0)
    for params in (StanceParams(), StanceParams(root_lowpass_hz=1.0), old):
        lm = lock_feet(m, tr, FootLock.HEIGHT, 6.0, params, pf, cov)
        fc = feet_clearance(m, lm.trajectory)
        acc = (lm.trajectory.qacc[k, 2] - tr.qacc[k, 2]) / 9.81  # the root's vertical acceleration's change [g]
        for i, s in enumerate(tr.feet):
            sw = ~lm.stance[:, i]
            low = fc[s][0][sw].min()
            assert before[s][0][sw].min() > 0.01  # before the lock: 1.1 / 1.2 cm at the least (right / left)
            if params.swing_clearance:
                # low-passed (6 Hz), the knee's change steps at the stance's ends and is rounded off there: the
                # swing foot 1 mm above the floor at the least (measured 0.20 / 0.19 cm, 0.76 / 0.72 cm with the
                # root smoothed; 1.2 / 1.1 cm before the lock)
                assert low > 0.001, (s, low)
            elif s == "left":
                assert low < -0.001, (s, low)  # measured -0.33 cm (and the right -3.3 cm where the plates end)
        rms = float(np.sqrt(np.mean(acc ** 2)))
        if params.root_lowpass_hz > 0:
            # measured 1.4 % g RMS (2.6 % at most): 3 %, below the GRF's 10 % bar by far
            assert rms <= 0.03, rms
            assert "knee_angle_r" in lm.report["change"]
        elif params is old:
            assert rms > 0.1, rms  # measured 18.3 % g RMS, 70 % at most


def test_the_stance_plan_lifts_a_foot_its_lead_before_the_reference_does():
    """stance_plan: a period is planted (1) when every frame from its own (the one at or before it) through the frame
    at t + lead is in stance, so a toe-off is planned ``lead`` early and a heel strike at its frame."""
    time = np.arange(8) * 0.01  # frames at 100 Hz
    st = np.array([[1, 1, 1, 0, 0, 1, 1, 1], [1, 1, 1, 1, 1, 1, 1, 1]], bool).T
    ts = np.arange(16) * 0.005  # periods at 200 Hz
    plan = stance_plan(time, st, ts, 0.01)
    assert plan.shape == (16, 2) and plan.dtype == np.float64
    # foot 0 is lifted at 0.03-0.049 s: lead 10 ms lifts it from 0.02 s (the frame at 0.02 + 0.01 is lifted)
    np.testing.assert_array_equal(plan[:, 0], [1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(plan[:, 1], np.ones(16))
    np.testing.assert_array_equal(stance_plan(time, st, ts, 0.0)[:, 0], [1, 1, 1, 1, 1, 1, 0, 0, 0, 0] + [1] * 6)
    # a landing window of 10 ms plants foot 0 from 0.04 s, 10 ms before its heel strike at the frame 0.05 s; the
    # lead and the other foot as they were (foot 1 has no heel strike)
    land = stance_plan(time, st, ts, 0.01, land_s=0.01)
    np.testing.assert_array_equal(land[:, 0], [1, 1, 1, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(land[:, 1], np.ones(16))


def test_the_reference_stance_is_the_locks(walk):
    """reference_stance is the stance lock_feet locks (the plates' where they cover): the same frames."""
    m, tr, loads = walk
    pf = np.column_stack([np.interp(tr.time, loads.time, loads.force[list(loads.sides).index(s), :, 2])
                          for s in tr.feet])
    cov = (tr.time >= loads.time[0]) & (tr.time <= loads.time[-1])
    lm = lock_feet(m, tr, FootLock.HEIGHT, 6.0, StanceParams(), pf, cov)
    st = reference_stance(m, tr, loads)
    np.testing.assert_array_equal(st, lm.stance)
    assert st[:, 0].any() and (~st[:, 0]).any()  # both stance and swing on the walk


def test_the_foot_plan_gives_each_foot_the_column_of_its_own_plate(walk):
    """stance_ik.foot_plan (track's --stance reference): each foot's collision geoms map to one column of the plan,
    and that column's flags follow the foot's own force plate (the stance over the plates' span is theirs: > 50 N). A
    swapped column would follow the other foot's plate: the two agree only in double support (~25 % of the walk)."""
    m, tr, loads = walk
    st = reference_stance(m, tr, loads)
    plan, geom_foot = foot_plan(m, tr, st, tr.time, 0.0)  # one period per frame, no lead: the stance itself
    assert plan.shape == (tr.time.size, len(tr.feet)) and geom_foot.shape == (m.ngeom,)
    cov = (tr.time >= loads.time[0]) & (tr.time <= loads.time[-1])
    for s, ids in tr.feet.items():
        cols = set(geom_foot[np.isin(m.geom_bodyid, ids)].tolist()) - {-1}
        assert len(cols) == 1, s  # every collision geom of the foot on one column
        i = cols.pop()
        fz = np.interp(tr.time, loads.time, loads.force[list(loads.sides).index(s), :, 2])
        # 0.95: the plates' stance is the lock's there but for the frames stance_frames fills or trims at a
        # contact's ends (a frame or two a step)
        assert np.mean((plan[cov, i] == 1.0) == (fz[cov] > 50.0)) >= 0.95, s
    assert np.all(geom_foot[~np.isin(m.geom_bodyid, np.concatenate(list(tr.feet.values())))] == -1)


def test_a_foot_plan_is_refused_by_a_loop_that_would_not_read_it():
    """MuscleLoop.set_foot_plan: only a loop on the ground whose stance_from is reference reads a plan; any other
    refuses it in one line, nothing written (the kernel would ignore it)."""
    from limbctl.loop.muscle_loop import LawParams, MuscleLoop
    from limbctl.loop.precompile import MUSCLE_PAIR_XML
    from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

    model = MuJoCoModel.from_mjmodel(load_mjmodel(str(MUSCLE_PAIR_XML)))
    loop = MuscleLoop(model, LawParams(dt=model.timestep))  # hanging: no ground
    with pytest.raises(LimbctlError, match="stance_from must be 'reference'"):
        loop.set_foot_plan(None, np.ones((2, 2)), 0.01, np.full(model.mjmodel.ngeom, -1))
