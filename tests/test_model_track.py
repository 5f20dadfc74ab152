"""limbctl track --mot (limbctl.experiments.model_track): OpenSim's example walk on MyoSuite's legs.

Bad input is one line, exit 2 and nothing written; a run writes every output of issue 19 item 6; the
reference's inverse-dynamics residual obeys Newton over a gait cycle."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.errors import LimbctlError

from gait_trial import DATA, GRF, IK, LOADS, MISSING
pytestmark = [pytest.mark.skipif(not IK.is_file(), reason=MISSING),
              pytest.mark.filterwarnings("ignore::DeprecationWarning")]


def _edited(tmp_path, src, old, new, name):
    text = Path(src).read_text()
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


def _bad_cases(tmp_path):
    lines = IK.read_text().splitlines()
    k = lines.index("endheader") + 2
    swapped = tmp_path / "swapped.mot"
    swapped.write_text("\n".join(lines[:k + 3] + [lines[k + 5], lines[k + 4], lines[k + 3]] + lines[k + 6:]) + "\n")
    nan = _edited(tmp_path, IK, "18.76601991", "NaN", "nan.mot")
    nodeg = _edited(tmp_path, IK, "inDegrees=yes\n", "", "nodeg.mot")
    foreign = _edited(tmp_path, GRF, "1_ground_force_vx", "Fx_plate2", "foreign_grf.mot")
    m = ["--model", "myo:legs"]
    return [
        ([*m, "--mot", str(swapped)], [str(swapped), "line 15", "does not increase"]),
        ([*m, "--mot", str(nan)], [str(nan), "line 13, column 8 (hip_flexion_r)"]),
        ([*m, "--mot", str(nodeg)], [str(nodeg), "no inDegrees=yes|no"]),
        ([*m, "--mot", str(IK), "--grf", str(foreign)], [str(foreign), "'Fx_plate2'", "not OpenSim"]),
        ([*m, "--mot", str(IK), "--grf-loads", str(LOADS)], ["--grf-loads needs --grf"]),
        ([*m, "--mot", str(IK), "--lowpass", "30"], ["--lowpass", "Nyquist"]),
        ([*m, "--mot", str(IK), "--duration", "9"], ["--duration", "within the motion"]),
        ([*m, "--mot", str(IK), "--map", str(tmp_path / "none.toml")], ["--map", "no such file"]),
        (["--model", "myo:elbow_1dof6muscles", "--mot", str(IK)], ["no free joint"]),
        (["--mot", str(IK)], ["--mot needs --model"]),
        ([*m, "--mot", str(IK), "--skeleton", "cmu"], ["--skeleton goes with --bvh"]),
        ([*m, "--mot", str(IK), "--contacts", "points", "--residuals", "off"], ["--contacts points", "--residuals on"]),
        ([*m, "--mot", str(IK), "--residual-bound", "-0.05"], ["--residual-bound", "off or a positive number"]),
        # --residual-peak vector shapes a bound: refused where there is none (MuJoCo's contacts' default, or off)
        ([*m, "--mot", str(IK), "--contacts", "mujoco", "--residual-peak", "vector"],
         ["--residual-peak vector", "needs --residual-bound"]),
        ([*m, "--mot", str(IK), "--residual-bound", "off", "--residual-peak", "vector"],
         ["--residual-peak vector", "needs --residual-bound"]),
        # with --mot and --residuals on the contacts default to the points (the analysis configuration): the
        # capacity is refused with MuJoCo's contacts asked for (was: with the default, then MuJoCo's)
        ([*m, "--mot", str(IK), "--contacts", "mujoco", "--contact-capacity", "0.5"],
         ["--contact-capacity goes with --contacts points"]),
        ([*m, "--mot", str(IK), "--residual-vertical", "0"], ["--residual-vertical", "(0, 1e4] N"]),
        ([*m, "--mot", str(IK), "--residuals", "off", "--residual-vertical", "50"],
         ["--residual-vertical goes with --residuals on"]),
        ([*m, "--mot", str(IK), "--contact-constraint", "soft"], ["--contact-constraint soft goes with --residuals off"]),
        ([*m, "--mot", str(IK), "--stance", "reference"], ["--stance reference goes with --residuals off"]),
        ([*m, "--mot", str(IK), "--root-follow", "0.5"], ["--root-follow goes with --residuals off"]),
        ([*m, "--mot", str(IK), "--residuals", "off", "--stance", "contacts", "--foot-placement", "1"],
         ["--foot-placement", "needs --stance reference"]),
        ([*m, "--mot", str(IK), "--contacts", "points", "--contact-capacity", "20"], ["--contact-capacity: ", "points.capacity_bw", "(0, 10]"]),
        ([*m, "--mot", str(IK), "--contact-smoothing", "x"], ["--contact-smoothing", "default or a weight"]),
        ([*m, "--mot", str(IK), "--mass", "300"], ["body_mass_kg (--mass)", "[20, 250] kg"]),
        ([*m, "--mot", str(IK), "--adjust-com", "torso"], ["--adjust-com needs --grf"]),
        ([*m, "--mot", str(IK), "--grf", str(GRF), "--adjust-com", "thorax"], ["--adjust-com", "no body 'thorax'"]),
    ]


def test_bad_input_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    pytest.importorskip("myo_sim")
    for extra, parts in _bad_cases(tmp_path):
        out = tmp_path / "out"
        assert main(["track", *extra, "--out", str(out), "--no-video", "--quiet"]) == 2, extra
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), (extra, err)
        assert not out.exists()


def test_walk_feedback_fields_that_would_do_nothing_are_refused():
    """The no-flag fields of the walk's feedback (reference/walk_anchor.py) refuse a value that changes nothing."""
    from limbctl.experiments import model_track as mt

    off = dict(residuals=mt.ResidualMode.OFF)
    for extra, part in ((dict(foot_placement_turn=0.5), "needs foot_placement"),
                        (dict(root_follow_heading=False), "needs root_follow"),
                        (dict(stance_land_s=0.05, stance_from=mt.StanceSource.CONTACTS), "needs --stance reference"),
                        (dict(stance_land_s=True), "stance_land_s must be in [0, 0.2] s"),
                        (dict(foot_placement_turn=True, foot_placement=1.0), "foot_placement_turn must be a gain")):
        with pytest.raises(LimbctlError, match=re.escape(part)):
            mt.ModelTrackConfig("myo:legs", str(IK), **off, **extra)


MEAN_VERTICAL_TOL_N = 5.0
"""Over one gait cycle the body's vertical momentum returns near where it was (the pelvis's vertical speed at
two right heel strikes differs by a few cm/s: 0.05 m/s x 75 kg / 1.2 s = 3 N), so the mean vertical residual
is the model's weight minus the plates' mean vertical force to within that."""


@pytest.mark.parametrize("mass_kg", [None, 72.6])
def test_reference_residual_obeys_newton_over_a_gait_cycle(mass_kg):
    pytest.importorskip("myo_sim")
    from limbctl.experiments import model_track as mt

    cfg = mt.config("myo:legs", str(IK), grf=str(GRF), grf_loads=str(LOADS), body_mass_kg=mass_kg)
    p = mt.prepare(cfg)
    t = np.arange(0.618, 1.853, p.dt)  # right heel strike to right heel strike (the plates' 20 N crossings)
    f, pt, tq, inside = mt.plates_at(p.loads, t)
    assert inside.all()
    qv, qa = p.trajectory.rates_at(t)
    k = np.rint((t - p.t0) / p.dt).astype(int)
    F, M = mt.reference_residual(p, t, p.qpos_ref[k], qv, qa, f, pt, tq)
    weight = float(sum(p.mj.body_mass) * 9.81)
    if mass_kg is not None:  # --mass: the model scaled to the subject (rounding only)
        assert weight == pytest.approx(mass_kg * 9.81, rel=1e-12)
    plates = float(np.mean(f[..., 2].sum(axis=0)))
    assert float(np.mean(F[:, 2])) == pytest.approx(weight - plates, abs=MEAN_VERTICAL_TOL_N)
    # and it is small against the weight: the kinematics and the plates agree (the subject weighs 72.6 kg,
    # the model 75 kg; the rest is the filtered IK's dynamic inconsistency, which OpenSim's RRA removes)
    assert np.abs(np.mean(F, axis=0)).max() < 0.05 * weight
    if mass_kg is not None:  # the subject's weight: the plates carry it, the mean vertical residual is only the
        assert abs(float(np.mean(F[:, 2]))) < MEAN_VERTICAL_TOL_N  # momentum's change (above), not 2.4 kg x g


def test_scale_mass_keeps_the_mass_distribution():
    pytest.importorskip("myo_sim")
    import mujoco

    from limbctl.experiments.track_setup import scale_mass
    from limbctl.plants.mujoco_model import load_mjmodel

    m = load_mjmodel("myo:legs")
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    com, mass, inertia = d.subtree_com.copy(), m.body_mass.copy(), m.body_inertia.copy()
    invweight = m.dof_invweight0.copy()
    f = scale_mass(m, 72.6)
    mujoco.mj_forward(m, d)
    # MuJoCo's constants derived from the masses follow (mj_setConst): the world's subtree mass, and each DOF's
    # inverse weight at qpos0, which sets its contacts' softness: up by 1/f where the bodies' mass dominates,
    # less where the joint's armature (0.01 kg m^2, not scaled) does (the toes: x1.00002), so between x1 and x1/f
    assert float(m.body_subtreemass[0]) == pytest.approx(72.6, rel=1e-12)
    ratio = m.dof_invweight0 / invweight
    assert f < 1 and np.all(ratio > 1 + 1e-6) and np.all(ratio < 1 / f + 1e-9)
    assert ratio.max() > 1 + 0.9 * (1 / f - 1)
    assert float(np.sum(m.body_mass)) == pytest.approx(72.6, rel=1e-12)  # rounding only
    np.testing.assert_allclose(m.body_mass, f * mass, rtol=1e-15)  # one factor on every body
    np.testing.assert_allclose(m.body_inertia, f * inertia, rtol=1e-15)
    np.testing.assert_allclose(d.subtree_com, com, rtol=0, atol=1e-12)  # every centre of mass where it was [m]
    assert scale_mass(m, None) == 1.0 and float(np.sum(m.body_mass)) == pytest.approx(72.6, rel=1e-12)


@pytest.mark.slow
def test_track_writes_every_output_and_reports_the_fall(tmp_path, capsys):
    pytest.importorskip("myo_sim")
    osim = pytest.importorskip("opensim")
    out = tmp_path / "walk"
    argv = ["track", "--model", "myo:legs", "--mot", str(IK), "--grf", str(GRF), "--grf-loads", str(LOADS),
            "--duration", "1.5", "--residuals", "off", "--contact-constraint", "none", "--stance", "contacts",
            "--out", str(out), "--no-video", "--quiet"]
    rc = main(argv)
    err = capsys.readouterr().err
    s = json.loads((out / "summary.json").read_text())
    # --residuals off: nothing but the contacts moves the root, and without the contact constraint the walk falls
    # (measured at 1.61 s; 2.25 s with the defaults, past this run's end): exit 2 with the time in one line,
    # everything up to it written
    assert rc == 2 and s["fell"] is not None and 0.6 < s["fell"] < 2.0
    assert err.count("\n") == 1 and f"fell at t={s['fell']:.4g} s" in err
    for name in ("joints.npz", "activations.sto", "muscle_forces.sto", "tracking.png", "residuals.png", "grf.png",
                 "activations.png"):
        assert (out / name).is_file(), name
    legs = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r", "subtalar_angle_r", "mtp_angle_r"]
    assert set(legs) <= set(s["rms_error_deg"]) and set(legs) <= set(s["max_error_deg"])
    assert set(s["rms_error_cm"]) == {"pelvis_tx", "pelvis_ty", "pelvis_tz"}
    assert set(s["root_error"]) >= {"position_cm", "orientation_deg"}
    for side in ("right", "left"):
        for comp in ("vertical", "fore_aft"):
            assert set(s["grf"][side][comp]) == {"rms_N", "rms_bw", "correlation"}
    r = s["residual_reference"]
    assert set(r["force_N"]) == {"peak", "rms", "mean"} and set(r["force_N"]["mean"]) == {"x", "y", "z"}
    assert r["peak_force_bw"] > 0 and "contact_mismatch_N" in s and s["real_time_factor"] > 0
    z = np.load(out / "joints.npz")
    assert {"time", "joint_names", "q", "q_ref", "activation", "contact_force", "residual"} <= set(z.files)
    # the record holds the periods up to the fall; the law finds it at the end of the last one
    assert z["time"][0] == pytest.approx(0.5, abs=1e-12)
    assert z["time"][-1] < s["fell"] <= z["time"][-1] + s["dt"] + 1e-12
    table = osim.TimeSeriesTable(str(out / "activations.sto"))
    assert table.getNumColumns() == 80 and table.getNumRows() == z["time"].size
    np.testing.assert_allclose(table.getDependentColumn(str(z["muscle_names"][0])).to_numpy(),
                               z["activation"][:, 0], rtol=1e-8, atol=1e-12)
    assert (out / "tracking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_residuals_on_applies_a_root_wrench_replayed_exactly(tmp_path):
    """With --residuals on the law applies a residual on the root (ground API); MuJoCo's bare replay of the
    excitations and that residual reaches the run's end state to 1e-9 (run() raises otherwise), so the feet's
    contact forces and every coordinate recorded are the run's own."""
    pytest.importorskip("myo_sim")
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to

    cfg = mt.config("myo:legs", str(IK), grf=str(GRF), grf_loads=str(LOADS), duration=0.2,
                    residuals=mt.ResidualMode.ON)
    tr = mt.run(cfg)
    s = to.summarize(tr, cfg)
    assert tr.fell is None and s["fell"] is None
    assert s["residual"]["applied"] is True and s["residual"]["force_N"]["rms"]["y"] > 0
    assert s["contact_mismatch_N"]["max"] >= s["contact_mismatch_N"]["mean"] >= 0
    np.testing.assert_allclose(tr.qpos[:, :7], tr.result.root_q, atol=1e-12)  # the replay is the run


def test_a_control_period_off_the_timestep_is_refused_before_anything(tmp_path, capsys):
    pytest.importorskip("myo_sim")
    out = tmp_path / "out"
    assert main(["track", "--model", "myo:legs", "--mot", str(IK), "--dt", "0.003", "--out", str(out), "--quiet",
                 "--no-video"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "dt" in err and not out.exists(), err


def test_ground_depth_flag_is_off_or_a_depth_in_range():
    from limbctl.cli.track import _ground_depth
    from limbctl.errors import LimbctlError as _E

    assert _ground_depth("off") is None and _ground_depth("0.003") == 0.003
    for bad in ("x", "-0.001", "0.06", "nan"):
        with pytest.raises(_E, match="--ground-depth"):
            _ground_depth(bad)


def test_the_whole_walk_completes_and_says_what_it_missed(tmp_path):
    """The whole 3.5 s walk, residuals on: the replay starts each chunk from the run's own state, so it cannot
    drift chaotically from the run (replayed from the first state alone it left the run by more than 1e-9
    within seconds and the command stopped on it); the summary lists every coordinate past
    TRACKING_MISS_DEG and a peak residual past RESIDUAL_MISS_BW, and says so in a warning."""
    pytest.importorskip("myo_sim")
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to

    cfg = mt.config("myo:legs", str(IK), grf=str(GRF), grf_loads=str(LOADS), residuals=mt.ResidualMode.ON)
    tr = mt.run(cfg)
    s = to.summarize(tr, cfg)
    assert tr.fell is None and s["t_end_s"] == pytest.approx(4.0, abs=1e-9)
    np.testing.assert_allclose(tr.qpos[:, :7], tr.result.root_q, atol=1e-12)  # the replay is the run's record
    worse = {n for n, v in s["rms_error_deg"].items() if v > to.TRACKING_MISS_DEG}
    assert {m.split()[0] for m in s["missed"] if " tracked to " in m} == worse
    peak = s["residual"]["peak_force_bw"]
    assert any("residual" in m for m in s["missed"]) == (peak > to.RESIDUAL_MISS_BW)
    assert bool(s["missed"]) == any("missed its targets" in w for w in s["warnings"])


def test_the_laws_contact_points_give_the_plates_ground_reaction_on_a_step():
    """--contacts points (analysis mode, the law's own contacts as Fluit et al. 2014's GRF prediction) on
    0.5-0.9 s of the walk: the left foot's stance end and the right heel strike (double support 0.62-0.78 s).
    The law's vertical ground reaction follows the plates (correlation >= 0.9 per foot, issue 19 item 7's
    target; measured 0.936 left, 0.981 right), within 20 % of body weight RMS (the target is 10 %; measured
    17.8 % left, from the first 50 ms as the start state settles, and 7.6 % right), with planned = applied
    exactly and the pelvis within 2 cm (measured 0.01 cm); the replay is the run. Runs in ~2 s once compiled.
    On the old code there are no such contacts (and with MuJoCo's the right foot carried no load in its stance)."""
    pytest.importorskip("myo_sim")
    from limbctl.control.contact_points import ContactModel
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to

    cfg = mt.config("myo:legs", str(IK), grf=str(GRF), grf_loads=str(LOADS), duration=0.4,
                    residuals=mt.ResidualMode.ON, contacts=ContactModel.POINTS)
    tr = mt.run(cfg)
    s = to.summarize(tr, cfg)
    assert tr.fell is None and s["contact_model"] == "points"
    np.testing.assert_allclose(tr.qpos[:, :7], tr.result.root_q, atol=1e-12)  # the replay is the run's record
    np.testing.assert_array_equal(tr.result.contact_force_applied[:-1], tr.result.contact_force[:-1])
    assert s["contact_mismatch_N"]["max"] == 0.0
    for foot in ("left", "right"):
        v = s["grf"][foot]["vertical"]
        assert v["correlation"] >= 0.9 and v["rms_bw"] <= 0.2, (foot, v)
    assert max(s["rms_error_cm"].values()) <= 2.0


def test_cmc_actuators_reserves_are_applied_replayed_and_reported():
    """--actuators cmc (gait2392_CMC_Actuators.xml on myo:legs: residual 100/200/100 N, 80 N m; reserves 1 N m,
    mtp 100 N m) with the law's contact points on 0.2 s of the walk: the reserves the law applies are in the
    bare replay (it reaches the run's state to 1e-9; without them it does not, run() raises), and summary.json
    gives each reserve's optimal torque, peak >= RMS >= 0 [N m]; ``none`` is the default (earlier runs stand)."""
    pytest.importorskip("myo_sim")
    from limbctl.control.contact_points import ContactModel
    from limbctl.control.ground import ActuatorSet
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to

    cfg = mt.config("myo:legs", str(IK), grf=str(GRF), grf_loads=str(LOADS), duration=0.2,
                    residuals=mt.ResidualMode.ON, contacts=ContactModel.POINTS, actuators=ActuatorSet.CMC)
    tr = mt.run(cfg)
    s = to.summarize(tr, cfg)
    np.testing.assert_allclose(tr.qpos[:, :7], tr.result.root_q, atol=1e-12)  # the replay is the run's record
    a = s["actuators"]
    assert a["set"] == "cmc" and a["residual_optimal"]["FZ_N"] == 200.0 and a["residual_optimal"]["MX_Nm"] == 80.0
    assert a["reserve_optimal_Nm"]["mtp_angle_r"] == 100.0 and a["reserve_optimal_Nm"]["ankle_angle_l"] == 1.0
    assert len(a["reserve_Nm"]) == 14 and np.abs(tr.result.reserve).max() > 0  # the law used them
    for v in a["reserve_Nm"].values():
        assert v["peak"] >= v["rms"] >= 0
    assert "reserves (cmc)" in to.summary_table(s)
    assert mt.make_loop(cfg, tr.prepared).ground == mt.ground_params(cfg, tr.prepared)  # what the summary reports
    assert mt.config("myo:legs", str(IK)).actuators is ActuatorSet.NONE  # the default: earlier results stand


def test_lookahead_takes_the_feedforward_acceleration_at_t_plus_T():
    """--lookahead T (CMC's time window): the law's table holds the reference's acceleration at t + T and its
    angle and velocity at t; with T = 5 periods (0.01 s at myo:legs' 2 ms) row k's acceleration is row k+5's
    at T = 0 (the same cubic spline at the same instant, so to rounding: 1e-9 rad/s^2 against ~100). A T out
    of [0, 0.1] s is refused."""
    pytest.importorskip("myo_sim")
    from limbctl.errors import LimbctlError as _E
    from limbctl.experiments import model_track as mt

    p0 = mt.prepare(mt.config("myo:legs", str(IK), start=0.5, duration=0.2))
    pT = mt.prepare(mt.config("myo:legs", str(IK), start=0.5, duration=0.2, lookahead_s=5 * p0.dt))
    np.testing.assert_array_equal(pT.table[:, :2], p0.table[:, :2])  # angle and velocity at t
    np.testing.assert_allclose(pT.table[:-5, 2], p0.table[5:, 2], rtol=0, atol=1e-9)
    assert np.abs(pT.table[:-5, 2] - p0.table[:-5, 2]).max() > 1.0  # rad/s^2: it is another instant
    for bad in (-0.01, 0.5, float("nan")):
        with pytest.raises(_E, match="lookahead_s"):
            mt.config("myo:legs", str(IK), lookahead_s=bad)


def test_residual_bound_and_contact_capacity_hold_the_residual_at_a_heel_strike():
    """--residual-bound 0.05 with --contact-capacity 0.5 and --contact-smoothing 10 (the analysis mode of
    issue 19 item 7, CMC's actuators and look-ahead) on 0.5-0.8 s of the walk, the right heel strike at 0.64 s:
    unbounded there the stance foot's points push past the body's weight while the residual pulls down
    (measured 0.54 body weights at 0.64 s, the whole walk's peak), bounded each residual force stays within 5 %
    of body weight (to the solver's rounding) while the pelvis is tracked within 2 cm (measured 0.03 cm) and no
    point passes its capacity. The same window without the bound (the old code's only way): the residual peaks
    at 0.54 body weights, past 0.1. Runs in ~4 s once compiled."""
    pytest.importorskip("myo_sim")
    from limbctl.control.contact_points import ContactModel
    from limbctl.control.ground import ActuatorSet
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to

    kw = dict(grf=str(GRF), grf_loads=str(LOADS), duration=0.3, residuals=mt.ResidualMode.ON,
              contacts=ContactModel.POINTS, actuators=ActuatorSet.CMC, lookahead_s=0.01)
    cfg = mt.config("myo:legs", str(IK), residual_bound_bw=0.05, contact_capacity_bw=0.5, contact_smoothing=10.0,
                    **kw)
    tr = mt.run(cfg)
    s = to.summarize(tr, cfg)
    bw = s["body_weight_N"]
    assert tr.fell is None and s["residual_bound_bw"] == 0.05
    w = tr.result.root_wrench[:, :3]  # the law's residual forces, MuJoCo's world axes (those it bounds) [N]
    assert np.abs(w).max() <= 0.05 * bw * (1 + 1e-9), np.abs(w).max()  # the bound, to the solver's rounding
    # summary.json's are along OpenSim's ground axes, turned from MuJoCo's by the walk's heading: within 0.5 %
    assert max(s["residual"]["force_N"]["peak"].values()) <= 0.05 * bw * 1.005
    assert max(s["rms_error_cm"].values()) <= 2.0
    f = tr.result.contact_point_force  # (N, P, 3) [N]: 4 edges of at most 0.5 body weights each
    assert f[..., 2].max() <= 4 * 0.5 * bw * (1 + 1e-9)
    free = mt.config("myo:legs", str(IK), **kw)
    s0 = to.summarize(mt.run(free), free)
    assert s0["residual"]["peak_force_bw"] > 0.1, s0["residual"]["peak_force_bw"]  # measured 0.54
    with pytest.raises(LimbctlError, match="contact-capacity goes with --contacts points"):
        mt.config("myo:legs", str(IK), contact_capacity_bw=0.25)
    with pytest.raises(LimbctlError, match="residual_bound_bw"):
        mt.config("myo:legs", str(IK), residual_bound_bw=-1.0)


def test_residuals_on_defaults_to_the_analysis_configuration_with_a_vertical_residual_near_zero_mean():
    """``track --mot`` with ``--residuals on`` (the default) takes the analysis configuration for every ground
    flag not given (limbctl.experiments.track_setup.ANALYSIS: the law's points, CMC's actuators with a vertical
    residual of 100 N optimal force, the look-ahead, bound, capacity, smoothing, --wn 40, the start settled);
    --residuals off keeps MuJoCo's contacts; a flag given wins. On 0.6-0.9 s of the walk (a start off the first
    frame, the right leg's stance) the vertical residual's mean stays within 8 N (measured 3.1 N; the whole walk
    5.1 N, issue 19 item 7 asks <= 10 N) where the configuration before (the same flags given, CMC's 200 N
    vertical, --wn 20, no settling) gave 18.5 N: at 200 N the residual takes load off the stance leg's muscles
    (whole walk 17.3 N). Old code: no analysis defaults (the run was on MuJoCo's contacts) and no
    --residual-vertical. ~8 s once compiled."""
    pytest.importorskip("myo_sim")
    from limbctl.cli import _build_parser
    from limbctl.cli.track import analysis_flags
    from limbctl.control.contact_points import ContactModel
    from limbctl.cli import track
    from limbctl.control.ground import ActuatorSet, ContactConstraint, ResidualBound, ResidualMode, StanceSource
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to
    from limbctl.experiments import track_setup as ts
    from limbctl.reference.stance_ik import FootLock

    def parsed(*extra):
        return analysis_flags(_build_parser().parse_args(["track", "--model", "myo:legs", "--mot", str(IK),
                                                          "--out", "unused", *extra]))

    given, defaults, analysis = parsed()
    assert analysis and given == {}
    # the foot lock's default resolves with them (summary.json analysis_defaults lists it): off with residuals on
    assert defaults == {**{k: getattr(ts.ANALYSIS, k) for k in ts.ANALYSIS.__dataclass_fields__},
                        "foot_lock": FootLock.OFF, **ts.WALK_LAW_DEFAULT[ResidualMode.ON]}
    assert defaults["contacts"] is ContactModel.POINTS and defaults["residual_force_vertical_n"] == 100.0
    assert defaults["residual_bound_shape"] is ResidualBound.VECTOR and defaults["contact_smoothing"] == 3.0
    given, defaults, analysis = parsed("--residuals", "off")
    assert not analysis and defaults["contacts"] is ContactModel.MUJOCO and defaults["omega_n"] == 20.0
    assert defaults["foot_lock"] is FootLock.ON  # MuJoCo's contacts: the stance feet locked (README)
    # and the contact constraint on the reference's stance feet, the joints giving at the root's weight (README)
    assert (defaults["contact_constraint"], defaults["stance_from"], defaults["joint_give_weight"]) == (
        ContactConstraint.SOFT, StanceSource.REFERENCE, 1e4)
    given, defaults, _ = parsed("--residuals", "off", "--contact-constraint", "none", "--stance", "contacts")
    assert given == {"contact_constraint": ContactConstraint.NONE, "stance_from": StanceSource.CONTACTS}
    # the joints' give weight is the soft constraint's only: not listed as taken with none
    assert "contact_constraint" not in defaults and defaults["joint_give_weight"] is None
    assert track.WALK_LAW_HELP == {k: ts.WALK_LAW_DEFAULT[ResidualMode.OFF][k].value for k in track.WALK_LAW_HELP}
    assert parsed("--residuals", "off", "--foot-lock", "height")[0] == {"foot_lock": FootLock.HEIGHT}
    given, defaults, analysis = parsed("--wn", "30", "--residual-vertical", "default", "--contact-capacity", "off")
    assert analysis and given == {"omega_n": 30.0, "residual_force_vertical_n": None, "contact_capacity_bw": None}
    assert parsed("--contacts", "mujoco")[2] is False  # MuJoCo's contacts asked for: none of the points' settings

    kw = dict(grf=str(GRF), grf_loads=str(LOADS), start=0.6, duration=0.3)
    new = mt.analysis_config("myo:legs", str(IK), **kw)
    s = to.summarize(mt.run(new), new)
    assert s["fell"] is None and s["contact_model"] == "points" and s["actuators"]["residual_optimal"]["FZ_N"] == 100.0
    fy = s["residual"]["force_N"]["mean"]["y"]  # OpenSim's ground axes: y up [N]
    old = mt.config("myo:legs", str(IK), contacts=ContactModel.POINTS, actuators=ActuatorSet.CMC, lookahead_s=0.01,
                    residual_bound_bw=0.05, contact_capacity_bw=0.5, contact_smoothing=10.0, **kw)
    s_old = to.summarize(mt.run(old), old)
    fy_old = s_old["residual"]["force_N"]["mean"]["y"]
    assert abs(fy) <= 8.0 < abs(fy_old), (fy, fy_old)  # measured 3.1 / 18.5 N
    # item 7's pelvis bar (2 cm RMS); the peak: the force vector's magnitude within 0.05 body weights (--residual-peak
    # vector: each axis within 0.05 / sqrt(3); 1e-9: the QP's bound met to its tolerance), where the per-axis bound of
    # before let the vector pass it (measured 0.0866, sqrt(3) x 0.05: every axis at its bound at once)
    assert max(s["rms_error_cm"].values()) <= 2.0 and s["residual"]["peak_force_bw"] <= 0.05 * (1 + 1e-9)
    assert s["residual_bound_shape"] == "vector" and s_old["residual"]["peak_force_bw"] > 0.06


def test_adjust_com_zeroes_the_references_mean_horizontal_moment():
    """--adjust-com torso (OpenSim RRA's mass-center adjustment): on 0.5-1.0 s of the walk with the plates, the
    reference's inverse-dynamics residual has a mean moment about the horizontal axes of tens of N m (measured
    21.6 / -10.6 N m on 0.5-2.5 s: Gait2392's lumbar coordinates, lumbar_extension -18 deg on average, are not
    myo:legs', whose torso is rigid on the pelvis); the torso's mass center moved by the solved shift leaves
    < 0.5 N m (the mean moment is linear in the shift but for its square times the angular velocity: measured
    0.02 N m). The vertical moment is not the shift's to change. Without --grf, one line. No kernel: ~5 s of CPU."""
    pytest.importorskip("myo_sim")
    from limbctl.experiments import model_track as mt

    cfg = mt.config("myo:legs", str(IK), grf=str(GRF), grf_loads=str(LOADS), duration=0.5, adjust_com_body="torso")
    p = mt.prepare(cfg)
    rep = p.com_adjustment
    before, after = np.array(rep["mean_moment_before_Nm"]), np.array(rep["mean_moment_after_Nm"])
    assert np.abs(before[:2]).max() > 5.0 and np.abs(after[:2]).max() < 0.5, (before, after)
    assert 0.02 < np.linalg.norm(rep["shift_m"]) < 0.3 and rep["shift_m"][1] == 0.0  # torso's y: up, not moved
    with pytest.raises(LimbctlError, match="--adjust-com needs --grf"):
        mt.config("myo:legs", str(IK), duration=0.1, adjust_com_body="torso")
    with pytest.raises(LimbctlError, match="no body 'thorax'"):
        mt.prepare(mt.config("myo:legs", str(IK), grf=str(GRF), duration=0.1, adjust_com_body="thorax"))


def test_the_pedestal_warnings_are_dropped_where_mujocos_floor_is_off():
    """--foot-lock on over ground: the walk (3.5 m) leaves myo:legs' pedestal (1.05 m in radius), which matters to
    MuJoCo's contacts only; with --contacts points MuJoCo's contacts are off (the law's points take a level floor),
    so the foot lock's warning is dropped (the time it reports stays in ``foot_lock``). prepare only: no kernel."""
    pytest.importorskip("myo_sim")
    from limbctl.control.contact_points import ContactModel
    from limbctl.experiments import model_track as mt
    from limbctl.reference.stance_ik import FootLock

    def floor_warnings(p):
        return [w for w in p.warnings if any(s in w for s in mt.MUJOCO_FLOOR_WARNINGS)]

    kw = dict(grf=str(GRF), grf_loads=str(LOADS), duration=0.1, foot_lock=FootLock.ON)
    mj = mt.prepare(mt.config("myo:legs", str(IK), **kw))
    assert [w for w in floor_warnings(mj) if "--foot-lock on" in w]  # the path leaves the pedestal at ~2.3 s
    pts = mt.prepare(mt.config("myo:legs", str(IK), contacts=ContactModel.POINTS, **kw))
    assert math.isfinite(pts.trajectory.report["foot_lock"]["leaves_floor_s"])  # the same path, the same time
    assert floor_warnings(pts) == [] and not [w for w in pts.trajectory.report["warnings"]
                                             if any(s in w for s in mt.MUJOCO_FLOOR_WARNINGS)]


def test_the_floor_under_the_path_warning_is_dropped_where_mujocos_floor_is_off(tmp_path):
    """The other MuJoCo-floor warning (trajectory.FLOOR_NOT_LEVEL): the trial is a treadmill walk (the pelvis
    within 4 cm), so here its pelvis advances at 1.2 m/s as over ground (3 m in the 2.5 s, centred: past the
    pedestal's 1.05 m radius, onto the floor plane 0.3 m below). Over MuJoCo's contacts the warning is given;
    with --contacts points it is dropped, the warnings not about MuJoCo's floor kept. prepare only: no kernel."""
    pytest.importorskip("myo_sim")
    from limbctl.control.contact_points import ContactModel
    from limbctl.experiments import model_track as mt
    from limbctl.reference.opensim.trajectory import FLOOR_NOT_LEVEL

    lines = IK.read_text().splitlines()
    h = lines.index("endheader") + 1
    tx = lines[h].split("\t").index("pelvis_tx")
    rows = [ln.split() for ln in lines[h + 1:]]
    t0 = float(rows[0][0])
    for r in rows:
        r[tx] = f"{float(r[tx]) + 1.2 * (float(r[0]) - t0):.8f}"
    mot = tmp_path / "overground_ik.mot"
    mot.write_text("\n".join(lines[:h + 1] + ["\t".join(r) for r in rows]) + "\n")
    mj = mt.prepare(mt.config("myo:legs", str(mot), duration=0.1))
    assert [w for w in mj.warnings if w.startswith(FLOOR_NOT_LEVEL)], mj.warnings
    pts = mt.prepare(mt.config("myo:legs", str(mot), duration=0.1, contacts=ContactModel.POINTS))
    assert not [w for w in pts.warnings if FLOOR_NOT_LEVEL in w], pts.warnings
    kept = [w for w in mj.warnings if FLOOR_NOT_LEVEL not in w]
    assert kept and set(kept) <= set(pts.warnings)  # e.g. the lumbar coordinates the model has not
