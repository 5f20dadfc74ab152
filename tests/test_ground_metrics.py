"""GRF comparison and residual summaries (limbctl.metrics), against figures computed by hand."""

import numpy as np
import pytest

from limbctl.metrics import grf_comparison, residual_summary

UP, FWD = np.array([0.0, 0.0, 1.0]), np.array([0.0, -1.0, 0.0])


def test_grf_comparison_over_the_frames_both_carry_load():
    t = np.linspace(0.0, 1.0, 101)
    stance = np.clip(np.sin(2 * np.pi * t), 0, None)  # right loaded in the first half, left in the second
    plate = np.zeros((2, t.size, 3))
    plate[0, :, 2] = 800 * stance
    plate[1, :, 2] = 800 * np.clip(-np.sin(2 * np.pi * t), 0, None)
    plate[0, :, 1] = -100 * stance  # braking / propulsion along -y, the model's forward
    model = plate.copy()
    model[0, :, 2] += 10.0 * (stance > 0)  # 10 N too much wherever loaded
    model[1] = 0.0  # the left foot never touches: nothing to compare
    g = grf_comparison(model, plate, 735.0, FWD, UP)
    both = (plate[0, :, 2] > 20) & (model[0, :, 2] > 20)
    assert g["right"]["n_frames"] == int(both.sum())
    assert g["right"]["vertical"]["rms_N"] == pytest.approx(10.0, abs=1e-9)
    assert g["right"]["vertical"]["rms_bw"] == pytest.approx(10.0 / 735.0, abs=1e-12)
    assert g["right"]["vertical"]["correlation"] == pytest.approx(1.0, abs=1e-12)  # an offset keeps r = 1
    assert g["right"]["fore_aft"]["rms_N"] == pytest.approx(0.0, abs=1e-9)
    assert g["left"]["n_frames"] == 0 and g["left"]["vertical"]["rms_N"] is None


def test_residual_summary_per_axis_and_body_weight():
    t = np.linspace(0.0, 1.0, 1001)
    f = np.column_stack([3.0 + np.sin(2 * np.pi * t), np.zeros_like(t), -4.0 * np.ones_like(t)])
    m = np.column_stack([np.zeros_like(t), 2.0 * np.ones_like(t), np.zeros_like(t)])
    r = residual_summary(f, m, 700.0)
    assert r["force_N"]["mean"]["x"] == pytest.approx(3.0, abs=1e-3)  # a whole period of the sine: mean 3
    assert r["force_N"]["peak"]["x"] == pytest.approx(4.0, abs=1e-5)
    assert r["force_N"]["rms"]["x"] == pytest.approx(np.sqrt(9.0 + 0.5), abs=1e-3)  # mean^2 + amplitude^2 / 2
    assert r["force_N"]["peak"]["z"] == 4.0 and r["moment_Nm"]["mean"]["y"] == 2.0
    assert r["peak_force_bw"] == pytest.approx(np.hypot(4.0, 4.0) / 700.0, rel=1e-6)
    # per axis: x peaks at 4 N (t = 0.25), z is 4 N throughout, y 0 (the sine's peak sampled to 1e-5 N)
    assert r["peak_force_axis_bw"] == pytest.approx({"x": 4.0 / 700.0, "y": 0.0, "z": 4.0 / 700.0}, abs=1e-8)
