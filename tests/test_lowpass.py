"""The zero-phase low-pass of a retargeted clip (:mod:`limbctl.reference.lowpass`; ``--lowpass`` of
``limbctl track`` and ``limbctl serve --bvh``, issue 17 item 5).

A sine keeps its phase and has the Butterworth's gain (-3 dB at the cutoff); a 120 fps walk-like clip
with marker-like noise, which saturates every period unfiltered, tracks within strength at the default
6 Hz; a cutoff at or above the clip's Nyquist frequency is one line, exit 2. Clips come from the
independent writer of ``tests/test_mocap.py``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.signal import butter, sosfilt

from limbctl.cli import main
from limbctl.reference.lowpass import LOWPASS_HZ, lowpass_angles, single_pass_cutoff
from test_mocap import J, NAMES, RANGES, _clip_text, _cmu_names

FS = 120.0
"""Frame rate of the clips here [1/s] (optical systems' common rate for gait)."""


def _fit(t: np.ndarray, y: np.ndarray, f: float) -> tuple[float, float]:
    """Amplitude [-] and phase [deg] of the ``f`` [Hz] sine fitted to ``y(t)`` by least squares."""
    A = np.stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)], axis=1)
    c = np.linalg.lstsq(A, y, rcond=None)[0]
    return float(np.hypot(*c)), math.degrees(math.atan2(c[1], c[0]))


@pytest.mark.parametrize("f", [1.0, 2.0, 4.0, LOWPASS_HZ])
def test_a_sine_keeps_its_phase_and_has_the_butterworth_gain(f):
    t = np.arange(int(10 * FS) + 1) / FS
    x = np.sin(2 * np.pi * f * t + 0.3)
    y = lowpass_angles(np.stack([x, -x], axis=1), 1 / FS, LOWPASS_HZ)
    mid = (t > 2.0) & (t < 8.0)  # away from the ends' transients (the filter's response lasts ~0.1 s)
    a0, p0 = _fit(t[mid], x[mid], f)
    a, p = _fit(t[mid], y[mid, 0], f)
    # zero phase: the forward and backward passes' lags cancel exactly; 1e-6 deg is rounding (measured 1e-14).
    # One causal pass of the same filter lags 11-73 deg at these frequencies
    assert abs(p - p0) < 1e-6
    causal = _fit(t[mid], sosfilt(butter(2, single_pass_cutoff(LOWPASS_HZ, FS), output="sos", fs=FS), x)[mid], f)[1]
    assert p0 - causal > 10.0
    # gain of the two passes: a 4th-order Butterworth's squared magnitude in the prewarped frequency
    # w = tan(pi f / fs) / tan(pi fc / fs), scaled so that the gain at w = 1 is -3 dB (Robertson & Dowling's
    # correction): 1 / (1 + (sqrt(2) - 1) w^4); 1e-9 is rounding (measured 1e-15)
    w = math.tan(math.pi * f / FS) / math.tan(math.pi * LOWPASS_HZ / FS)
    assert a / a0 == pytest.approx(1 / (1 + (math.sqrt(2) - 1) * w**4), abs=1e-9)
    if f == LOWPASS_HZ:
        assert a / a0 == pytest.approx(1 / math.sqrt(2), abs=1e-9)
    np.testing.assert_allclose(y[:, 1], -y[:, 0], rtol=0, atol=1e-15)  # columns apart (a linear filter: exact)


def _walk(tmp_path, noise_deg: float = 0.3):
    """A 2 s, 120 fps walk-like clip (legs and arms swinging at 0.9 Hz) with white noise of ``noise_deg``
    [deg] on every angle: markers jitter by ~0.5-1 mm (optical systems' residuals), which on marker
    clusters 10-20 cm across is 0.2-0.6 deg of a segment's angle."""
    t = np.arange(int(2 * FS) + 1) / FS
    q = np.zeros((t.size, len(NAMES)))
    swing = {"hip_flex_r": (10, 25, 0.0), "hip_flex_l": (10, 25, math.pi), "knee_flex_r": (30, 28, 1.0),
             "knee_flex_l": (30, 28, 1.0 + math.pi), "shoulder_flex_r": (0, 15, math.pi),
             "shoulder_flex_l": (0, 15, 0.0), "elbow_flex_r": (20, 10, 0.0), "elbow_flex_l": (20, 10, math.pi)}
    for name, (c, a, ph) in swing.items():  # centre, amplitude [deg], phase [rad]
        q[:, J[name]] = np.radians(c + a * np.sin(2 * np.pi * 0.9 * t + ph))
    q += np.radians(noise_deg) * np.random.default_rng(5).standard_normal(q.shape)
    path = tmp_path / "walk120.bvh"
    path.write_text(_clip_text(np.clip(q, RANGES[:, 0], RANGES[:, 1]), _cmu_names(), frame_time=1 / FS))
    return path


def test_marker_noise_at_120_fps_saturates_unfiltered_and_tracks_filtered(tmp_path):
    from limbctl.experiments import mocap_track as mt

    bvh = _walk(tmp_path)
    knee = {}
    for hz in (0.0, LOWPASS_HZ):
        samples = mt.prepare(mt.config(bvh=str(bvh), lowpass_hz=hz))[2]
        knee[hz] = math.degrees(np.abs(samples.qdd[:, J["knee_flex_r"]]).max())
    # the spline's second derivative through 0.3 deg of noise at 120 fps: measured 72,000 deg/s^2 (the issue's
    # real walk: 90,600); filtered 1,240 (the walk itself: 28 deg at 0.9 Hz is 900 deg/s^2, plus the noise
    # left below 6 Hz)
    assert knee[0.0] > 3e4 and knee[LOWPASS_HZ] < 3e3, knee
    runs = {}
    for hz in ("0", None):
        out = tmp_path / f"lp{hz}"
        argv = ["track", "--bvh", str(bvh), "--out", str(out), "--no-video", "--quiet"]
        assert main(argv + (["--lowpass", hz] if hz else [])) == 0
        runs[hz] = json.loads((out / "summary.json").read_text())
    raw, filtered = runs["0"], runs[None]
    assert raw["lowpass"] == {"cutoff_hz": 0.0, "design": "off"}
    assert filtered["lowpass"]["cutoff_hz"] == LOWPASS_HZ and "zero phase" in filtered["lowpass"]["design"]
    # each pass' cutoff, 7.45 Hz at 120 fps; 1e-6: the file rounds the frame time to 1e-8 s (0.00833333)
    assert filtered["lowpass"]["single_pass_cutoff_hz"] == pytest.approx(single_pass_cutoff(LOWPASS_HZ, FS), rel=1e-6)
    # unfiltered the noise asks for more than the muscles give: measured 100 % of periods saturated, worst
    # joint 19 deg RMS; at 6 Hz none, 0.03 deg RMS
    assert raw["saturated_fraction"] > 0.5 and not raw["within_strength"]
    assert filtered["saturated_fraction"] == 0.0 and filtered["within_strength"]
    assert filtered["worst_rms_error_deg"] < 0.5  # the tracking bound


def test_a_cutoff_at_or_above_nyquist_is_one_line_exit_2_nothing_written(tmp_path, capsys):
    bvh = tmp_path / "c30.bvh"
    bvh.write_text(_clip_text(np.zeros((31, len(NAMES))), _cmu_names()))  # 30 fps: Nyquist 15 Hz
    out = tmp_path / "out"
    track = ["track", "--bvh", str(bvh), "--out", str(out), "--no-video", "--quiet"]
    for argv, parts in (([*track, "--lowpass", "15"],
                         ["--lowpass", "(0, 15) Hz", "Nyquist", str(bvh), "got 15"]),
                        ([*track, "--lowpass", "40"], ["--lowpass", "got 40"]),
                        ([*track, "--lowpass", "-1"], ["--lowpass", ">= 0"]),
                        (["serve", "--bvh", str(bvh), "--lowpass", "15", "--port", "0"], ["--lowpass", "Nyquist"]),
                        (["serve", "--lowpass", "6", "--port", "0"], ["--lowpass", "--bvh"])):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse's own refusal (a negative number)
            rc = exc.code
        assert rc == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), err
        assert not out.exists()
