"""limbctl.bench.control_api: the ``loop.control`` row of ``limbctl bench`` (issue 18 item 5). Its schema and
its verdict; no timing is asserted (speed is the bench's, never a test's)."""

import pytest

from limbctl.bench import suite
from limbctl.bench.control_api import CONTROL_OVERHEAD_TARGET_US, MODEL, control_overhead, table_lines


def test_the_row_has_every_figure_and_its_verdict_follows_them():
    pytest.importorskip("myo_sim")
    r = control_overhead(MODEL, rounds=2000)
    assert r["model"] == MODEL and r["rounds"] == 2000 and "1 controlled DOFs, 6 muscles" in r["case"]
    for k in ("law_period_us", "mj_step1_us", "control_period_us", "control_us", "over_law_us", "overhead_us",
              "method_us"):
        assert isinstance(r[k], float), k
    assert r["overhead_target_us"] == CONTROL_OVERHEAD_TARGET_US == 2.0
    assert r["meets_target"] == (r["overhead_us"] <= 2.0)
    (line,) = table_lines(r)
    assert f"{r['overhead_us']:.2f} us over the two" in line and ("met" if r["meets_target"] else "not met") in line


def test_the_bench_runs_it_with_the_myosuite_rows_and_quick_takes_fewer_rounds():
    assert suite.BenchConfig().control_rounds == 200_000 and suite.BenchConfig.quick().control_rounds == 20_000
    assert table_lines({"case": "x", "skipped": "no myo-sim"}) == ["x: skipped (no myo-sim)"]
