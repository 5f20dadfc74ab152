"""`limbctl bench --quick`: the JSON's schema and the peers' tracking. No timing is asserted."""

import json

import pytest

from limbctl.cli import main


@pytest.fixture(scope="module")
def bench_json(tmp_path_factory):
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    assert main(["bench", "--quick", "--json", str(path)]) == 0
    return json.loads(path.read_text())


def test_schema(bench_json):
    assert {"machine", "task", "cases", "scaling_batch", "scaling_dof", "startup"} <= set(bench_json)
    m = bench_json["machine"]
    assert m["cores"] >= 1 and m["cpu"] and m["versions"]["numba"] and m["versions"]["mujoco"]
    for c in bench_json["cases"]:
        if "skipped" in c:
            continue
        assert {"case", "wall_per_sim_s", "steps_per_s", "unit", "ratio_to_limbctl"} <= set(c)
        assert c["wall_per_sim_s"] > 0 and c["steps_per_s"] > 0
    for r in bench_json["scaling_batch"]:
        assert {"limbs", "ns_per_limb_step", "limb_steps_per_s"} <= set(r)
    for r in bench_json["scaling_dof"]:
        assert {"dof", "us_per_step", "bare_mj_step_us", "overhead_pct", "us_per_dof_step"} <= set(r)
    assert {"first_call_compile_s", "cached_start_s", "reproduce_cold_start_s"} <= set(bench_json["startup"])
    for r in bench_json["scaling_allocation"]:
        assert {"muscles", "dofs", "so_warm_us", "so_cold_us", "so_out_of_reach_us"} <= set(r)
        assert r["so_warm_us"] > 0


def test_every_elbow_case_does_the_task(bench_json):
    # a peer that does not track is not a comparison: final angle within 1 deg of 41 deg
    elbow = [c for c in bench_json["cases"] if c.get("unit") == "limb-steps"]
    names = " ".join(c["case"] for c in elbow)
    assert "MuJoCo native muscles" in names
    for c in elbow:
        if "batch" in c["case"]:
            assert c["max_final_error_deg"] < 1.0  # every limb of the batch ends within 1 deg of its target
        else:
            assert c["final_deg"] == pytest.approx(41.0, abs=1.0), c["case"]
        assert c["tracks"] is True


def test_opensim_peer_ran_and_tracked(bench_json):
    pytest.importorskip("opensim")
    cases = [c for c in bench_json["cases"] if "OpenSim" in c["case"]]
    assert cases and "skipped" not in cases[0], cases
    assert cases[0]["final_deg"] == pytest.approx(41.0, abs=1.0)


def test_dof_scaling_chains_track(bench_json):
    for r in bench_json["scaling_dof"]:
        assert r["max_tracking_error_deg"] < 1.0, r
