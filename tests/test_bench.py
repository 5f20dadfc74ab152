"""`limbctl bench --quick`: the JSON's schema and the peers' tracking. No timing is asserted."""

import json
import math

import pytest

from limbctl.bench import suite as bench
from limbctl.cli import main


@pytest.fixture(scope="module")
def bench_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    assert main(["bench", "--quick", "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_schema(bench_json):
    assert {"machine", "task", "cases", "peer_summary", "published", "scaling_batch", "scaling_dof",
            "startup"} <= set(bench_json)
    ctl = bench_json["control_api"]  # issue 18 item 5: loop.control over the law, a row of the bench
    assert "skipped" in ctl or {"control_us", "law_period_us", "mj_step1_us", "overhead_us", "meets_target"} <= set(ctl)
    m = bench_json["machine"]
    assert m["cores"] >= 1 and m["cpu"] and m["versions"]["numba"] and m["versions"]["mujoco"]
    for c in bench_json["cases"]:
        if "skipped" in c:
            continue
        assert {"case", "wall_per_sim_s", "steps_per_s", "real_time_factor", "unit", "ratio_to_limbctl"} <= set(c)
        assert c["wall_per_sim_s"] > 0 and c["steps_per_s"] > 0
    for r in bench_json["scaling_batch"]:
        assert {"limbs", "ns_per_limb_step", "limb_steps_per_s"} <= set(r)
    for r in bench_json["scaling_dof"]:
        assert {"dof", "us_per_step", "bare_mj_step_us", "overhead_pct", "us_per_dof_step"} <= set(r)
    assert {"first_call_compile_s", "cached_start_s", "reproduce_cold_start_s"} <= set(bench_json["startup"])
    tr = bench_json["mocap_track"]  # limbctl track's row: the clip tracked, retargeting timed apart
    assert tr["clip_s"] >= 9.9 and tr["real_time_factor"] > 0 and tr["read_retarget_sample_s"] > 0
    assert tr["worst_rms_error_deg"] < 2.0  # the issue's bound where the clip is within the muscles' strength
    for r in bench_json["scaling_allocation"]:
        assert {"muscles", "dofs", "so_warm_us", "so_cold_us", "so_out_of_reach_us"} <= set(r)
        assert r["so_warm_us"] > 0


def test_the_figures_mean_something(bench_json):
    """Every measured row is a comparison: a finite, positive speed and ratio, consistent with its wall time,
    and the task done within the bench's own bounds (its ``checks``, or TRACK_TOL_DEG of 41 deg)."""
    rows = [c for c in bench_json["cases"] if "skipped" not in c]
    assert len(rows) >= 8  # the limbctl, MuJoCo and avatar rows at least (OpenSim and MyoSuite when installed)
    for c in rows:
        for key in ("wall_per_sim_s", "steps_per_s", "real_time_factor", "ratio_to_limbctl"):
            assert math.isfinite(c[key]) and c[key] > 0, (c["case"], key)
        assert c.get("tracks", True) is True, c["case"]
        if "final_deg" in c and c.get("unit") == "limb-steps":
            assert abs(c["final_deg"] - 41.0) < bench.TRACK_TOL_DEG, c["case"]
        for chk in c.get("checks", []):
            assert chk["value"] <= chk["limit"], (c["case"], chk)
    # each kind of task has its reference row (ratio exactly 1), and every other single-run row's ratio is
    # its wall time over that row's (the same floats divided: 1e-12 for the rounding of one division)
    for unit in {c["unit"] for c in rows}:
        same = [c for c in rows if c["unit"] == unit and "batch" not in c["case"]]
        ref = [c for c in same if c["ratio_to_limbctl"] == 1.0]
        assert ref, unit
        for c in same:
            assert c["ratio_to_limbctl"] == pytest.approx(c["wall_per_sim_s"] / ref[0]["wall_per_sim_s"], rel=1e-12)
    for p in bench_json["peer_summary"].values():
        for key in ("ratio_to_strongest_controller", "ratio_to_floor"):
            assert math.isfinite(p[key]) and p[key] > 0
    for r in bench_json["scaling_batch"]:  # ns per limb-step and limb-steps per second are one figure
        assert r["ns_per_limb_step"] > 0 and r["ns_per_limb_step"] * r["limb_steps_per_s"] == pytest.approx(1e9,
                                                                                                             rel=1e-9)
    for r in bench_json["scaling_allocation"]:
        assert all(math.isfinite(v) and v > 0 for k, v in r.items() if k.endswith("_us")), r
    st = bench_json["startup"]
    assert 0 < st["cached_start_s"] and 0 < st["first_call_compile_s"] and 0 < st["reproduce_cold_start_s"]


def test_every_elbow_case_does_the_task(bench_json):
    # a peer that does not track is not a comparison: final angle within 1 deg of 41 deg
    elbow = [c for c in bench_json["cases"] if c.get("unit") == "limb-steps"]
    for c in elbow:
        if "batch" in c["case"]:
            assert c["max_final_error_deg"] < 1.0  # every limb of the batch ends within 1 deg of its target
        else:
            assert c["final_deg"] == pytest.approx(41.0, abs=1.0), c["case"]
        assert c["tracks"] is True


def _rows(bench_json, engine):
    rows = [c for c in bench_json["cases"] if c.get("engine") == engine]
    assert rows and not any("skipped" in c for c in rows), rows
    return {bench.PeerKind(c["kind"]): c for c in rows}


def test_mujoco_has_the_three_peer_rows_and_limbctls_controller_labelled(bench_json):
    rows = _rows(bench_json, "MuJoCo")
    K = bench.PeerKind
    assert set(rows) == {K.LEAN_PYTHON, K.COMPILED, K.FLOOR, K.LIMBCTL_CONTROLLER}
    assert "limbctl's Python controller" in rows[K.LIMBCTL_CONTROLLER]["case"]
    # the floor replays the lean run's controls: MuJoCo's mj_step is mj_step1 + mj_step2, so the whole
    # trajectory is the lean run's to the last bit (measured 0 rad); the compiled loop is the lean law
    assert rows[K.FLOOR]["retrace_max_error_deg"] < 1e-9
    assert rows[K.COMPILED]["deviation_from_lean_deg"] < 1e-6
    assert set(rows[K.FLOOR]["floor_wall_per_sim_s"]) == {"mj_step per period, d.ctrl set",
                                                          "mujoco.rollout over the whole control table",
                                                          "compiled replay: Numba, d.ctrl set, "
                                                          "mj_step2/mj_step1 by symbol"}


def test_opensim_has_its_peer_rows(bench_json):
    pytest.importorskip("opensim")
    rows = _rows(bench_json, "OpenSim")
    K = bench.PeerKind
    assert set(rows) == {K.LEAN_PYTHON, K.FLOOR, K.LIMBCTL_CONTROLLER}
    # open loop at 1e-5, the replay ends within its integrator's error of the lean run: 0.004-0.052 deg
    # over runs whose inputs differ in their last bits (test_peer_opensim), so < 0.1
    assert rows[K.FLOOR]["retrace_error_deg"] < 0.1


def test_summary_is_against_the_strongest_controller(bench_json):
    for engine, p in bench_json["peer_summary"].items():
        rows = [c for c in bench_json["cases"] if c.get("engine") == engine]
        ctl = [c for c in rows if c["kind"] != bench.PeerKind.FLOOR.value]
        best = min(ctl, key=lambda c: c["wall_per_sim_s"])
        assert p["strongest_controller"] == best["case"] and p["strongest_controller_kind"] == best["kind"]
        # the ratio is that row's own (same float, copied)
        assert p["ratio_to_strongest_controller"] == best["ratio_to_limbctl"]
        assert "ratio_to_floor" in p
    assert "MuJoCo" in bench_json["peer_summary"]
    anchor = bench_json["published"][0]
    assert "Hyfydy" in anchor["case"] and anchor["measured_here"] is False


def test_a_row_that_does_not_track_is_refused():
    rows = [{"case": "good", "final_deg": 41.2}, {"case": "drifts", "final_deg": 42.5}]
    with pytest.raises(bench.PeerDoesNotTrack, match="'drifts' ends 1.500 deg"):
        bench.check_tracking(rows)
    assert rows[0]["tracks"] is True
    with pytest.raises(bench.PeerDoesNotTrack, match="batch"):
        bench.check_tracking([{"case": "batch", "max_final_error_deg": 3.0}])


def test_dof_scaling_chains_track(bench_json):
    for r in bench_json["scaling_dof"]:
        assert r["max_tracking_error_deg"] < 1.0, r


def test_the_cli_refuses_a_bench_with_a_row_that_does_not_track(monkeypatch, tmp_path, capsys):
    drifting = {"case": "a peer that drifts", "engine": "MuJoCo", "kind": bench.PeerKind.LEAN_PYTHON.value,
                "wall_per_sim_s": 1e-3, "steps_per_s": 1e6, "real_time_factor": 1e3, "unit": "limb-steps",
                "final_deg": 45.0}
    monkeypatch.setattr(bench, "case_mujoco", lambda cfg: [drifting])
    # the other peers and MyoSuite's rows stubbed: the refusal is check_tracking's, after the cases, on the
    # elbow rows (the legs standing, left running, cost this test the law on the ground for rows it never reported)
    for name in ("case_opensim", "case_avatar", "case_myo_elbow", "case_myo_arm", "case_myo_legs_standing"):
        monkeypatch.setattr(bench, name, lambda *a: [])
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--json", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("limbctl bench: error: bench case 'a peer that drifts' ends 4.000 deg")
    assert not out.exists()  # nothing written


def _myo_rows(bench_json, unit):
    pytest.importorskip("myo_sim")
    rows = [c for c in bench_json["cases"] if c.get("unit") == unit]
    assert rows and not any("skipped" in c for c in rows), rows
    return rows


def test_myosuite_elbow_rows_track_and_are_measured_against_the_bare_step_and_the_tutorials(bench_json):
    rows = _myo_rows(bench_json, "myo-elbow-steps")
    K = bench.PeerKind
    law = next(c for c in rows if c["kind"] == K.LIMBCTL.value)
    # issue 11: final within 0.5 deg of 41, overshoot <= 1 deg, all six activations recorded
    assert abs(law["final_deg"] - 41.0) <= 0.5 and law["overshoot_deg"] <= 1.0
    assert law["activations_recorded"] == 6 and law["tracks"] is True
    assert law["ratio_to_limbctl"] == 1.0  # the row every MyoSuite elbow ratio is taken to (exactly itself)
    floor = next(c for c in rows if c["kind"] == K.FLOOR.value)
    assert floor["final_deg"] == law["final_deg"]  # the replay retraces the run (measure_overhead checks 1e-9)
    tutorials = [c for c in rows if c["kind"] == K.LEAN_PYTHON.value]
    assert {c["case"].split(":")[0] for c in tutorials} == {"MyoSuite tutorial 6 loop", "MyoSuite tutorial 9 loop"}
    for c in tutorials:  # each tutorial loop must do the task, or the bench would have refused to report
        assert c["tracks"] is True and abs(c["final_deg"] - 41.0) < bench.TRACK_TOL_DEG, c["case"]
    s = bench_json["myo_summary"]["elbow"]
    assert s["overhead_pct"] == law["overhead_pct"] and s["overhead_target_pct"] == 25.0
    assert s["times_faster_than_fastest_tutorial"] == min(s["times_faster_than"].values())


def test_myosuite_arm_rows_track_within_2_deg_rms(bench_json):
    rows = _myo_rows(bench_json, "myo-arm-steps")
    law = next(c for c in rows if c["kind"] == bench.PeerKind.LIMBCTL.value)
    assert max(law["rms_error_deg"].values()) <= 2.0 and law["tracks"] is True
    assert {"elbow_flexion_r", "shoulder_elv_r", "flexion_r"} <= set(law["rms_error_deg"])  # shoulder, elbow, wrist
    assert bench_json["myo_summary"]["arm"]["overhead_target_pct"] == 50.0


def test_a_row_failing_one_of_its_checks_is_refused():
    rows = [{"case": "myo", "checks": [{"what": "final error [deg]", "value": 0.2, "limit": 0.5},
                                       {"what": "overshoot [deg]", "value": 1.5, "limit": 1.0}]}]
    with pytest.raises(bench.PeerDoesNotTrack, match=r"'myo': overshoot \[deg\] is 1.500 \(allowed <= 1\)"):
        bench.check_tracking(rows)
    ok = [{"case": "myo", "checks": [{"what": "final error [deg]", "value": 0.5, "limit": 0.5}]}]
    bench.check_tracking(ok)
    assert ok[0]["tracks"] is True  # at the limit is within it


def test_a_mocap_row_that_does_not_track_is_refused(monkeypatch):
    """limbctl track's row is a speed only for a clip that was followed: a worst joint beyond 2 deg RMS
    (issue 12's bound) makes the bench refuse, as for every other row."""
    from limbctl.experiments import mocap_track

    fake = {"clip_s": 10.0, "fps": 30.0, "frames": 301, "read_retarget_sample_s": 0.1, "compile_load_s": 0.1,
            "wall_s": 0.1, "real_time_factor": 100.0, "worst_rms_error_deg": 3.0, "worst_max_error_deg": 9.0,
            "saturated_fraction": 0.0, "loop": "core, compiled"}
    monkeypatch.setattr(mocap_track, "measure", lambda *a, **k: fake)
    with pytest.raises(bench.PeerDoesNotTrack, match=r"worst joint RMS tracking error \[deg\] is 3.000"):
        bench.mocap_row(10.0)
    fake["worst_rms_error_deg"] = 0.01  # followed: the row is returned as measured
    assert bench.mocap_row(10.0) is fake


def test_myo_legs_standing_rows_and_the_gait_track_row_are_measured(bench_json):
    """Issue 19 item 9: the law with contacts on myo:legs standing against MuJoCo's bare step on the same
    model and state, and ``track --mot`` on OpenSim's walk, in the same run (figures positive, finite)."""
    rows = _myo_rows(bench_json, "myo-legs-steps")
    K = bench.PeerKind
    law = next(c for c in rows if c["kind"] == K.LIMBCTL.value)
    floor = next(c for c in rows if c["kind"] == K.FLOOR.value)
    assert law["tracks"] is True and law["ratio_to_limbctl"] == 1.0
    for c in (law, floor):
        for key in ("us_per_step", "real_time_factor", "wall_per_sim_s", "ratio_to_limbctl"):
            assert math.isfinite(c[key]) and c[key] > 0, (c["case"], key)
    s = bench_json["myo_summary"]["legs standing"]
    assert s["overhead_target_pct"] == 50.0 and math.isfinite(s["overhead_pct"])
    assert s["overhead_pct"] == pytest.approx(100 * (law["us_per_step"] / floor["us_per_step"] - 1), rel=1e-9)
    for name in ("gait_track", "gait_track_analysis"):  # MuJoCo's contacts, and the analysis mode
        g = bench_json[name]
        if "skipped" in g:
            pytest.skip(g["skipped"])
        assert g["simulated_s"] == pytest.approx(bench.GAIT_TRACK_DURATION_S, abs=0.02)  # one control period
        for key in ("wall_s", "real_time_factor", "run_wall_s", "run_real_time_factor", "compile_load_s"):
            assert math.isfinite(g[key]) and g[key] > 0, key
        assert g["fell"] is None
    assert "points" in bench_json["gait_track_analysis"]["case"] and "MuJoCo" in bench_json["gait_track"]["case"]


def test_gait_track_row_says_why_it_is_skipped_without_the_trial(monkeypatch, tmp_path):
    monkeypatch.setattr(bench, "gait2392_dir", lambda: (None, [tmp_path]))
    row = bench.gait_track_row()
    assert "real_time_factor" not in row and str(tmp_path) in row["skipped"]



def test_myo_fullbody_standing_row_is_behind_its_flag():
    """Issue 19 item 9's myo:fullbody row (target 100 %) runs only with ``--fullbody`` (minutes today);
    it shares the legs' measurement (:func:`standing_rows`) and is summarized like them."""
    assert bench.BenchConfig().fullbody is False and bench.BenchConfig.quick().fullbody is False
    assert bench.MYO_FULLBODY_OVERHEAD_TARGET_PCT == 100.0
    row = {"case": "x", "unit": "myo-fullbody-steps", "kind": bench.PeerKind.LIMBCTL.value, "overhead_pct": 250.0,
           "overhead_target_pct": 100.0}
    assert bench.myo_summary([row])["fullbody standing"]["meets_overhead_target"] is False


def test_bench_ground_runs_only_the_ground_rows(monkeypatch, tmp_path, capsys):
    """``limbctl bench --ground``: the standing rows (ratio within the pair) and the walk's track rows only;
    the other cases are not called (each fails here), the table prints without their sections."""
    def law(cfg):
        return [{"case": "law", "engine": "MuJoCo", "kind": bench.PeerKind.LIMBCTL.value, "unit": "myo-legs-steps",
                 "wall_per_sim_s": 0.03, "steps_per_s": 2e4, "real_time_factor": 33.0, "overhead_pct": 50.0,
                 "overhead_target_pct": 50.0},
                {"case": "bare", "engine": "MuJoCo", "kind": bench.PeerKind.FLOOR.value, "unit": "myo-legs-steps",
                 "wall_per_sim_s": 0.02, "steps_per_s": 3e4, "real_time_factor": 50.0}]

    def refused(*a, **k):
        raise AssertionError("not a ground row")

    for name in ("case_single", "case_batch", "case_mujoco", "case_opensim", "case_avatar", "case_myo_elbow",
                 "case_myo_arm", "scaling_batch", "scaling_dof", "mocap_row", "startup_times"):
        monkeypatch.setattr(bench, name, refused)
    monkeypatch.setattr(bench, "case_myo_legs_standing", law)
    monkeypatch.setattr(bench, "gait_track_row", lambda analysis=False: {"case": f"walk {analysis}", "skipped": "no trial"})
    out = tmp_path / "ground.json"
    assert main(["bench", "--ground", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "+50 % over MuJoCo's bare mj_step (target <= 50 %: met)" in text and "walk True: skipped" in text
    data = json.loads(out.read_text())
    assert [c["ratio_to_limbctl"] for c in data["cases"]] == [1.0, 2e4 / 3e4]
    assert "scaling_batch" not in data and "startup" not in data
