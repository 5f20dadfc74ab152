"""A sampled clip as an endless reference (:mod:`limbctl.reference.playback`): the quintic blend and the schedule."""

import numpy as np
import pytest

from limbctl.reference.playback import ClipPlayback, quintic_rows
from limbctl.reference.targets import REF_MINJERK, reference_point

DT = 1e-3


def test_quintic_meets_both_ends_and_its_rows_are_derivatives_of_each_other():
    rng = np.random.default_rng(3)
    p0, v0, a0, p1, v1, a1 = rng.normal(size=(6, 4))
    T = 0.8
    tau = np.linspace(0.0, T, 8001)
    r = quintic_rows(p0, v0, a0, p1, v1, a1, T, tau)
    # the six end conditions hold to rounding (values of order 1, T^5 ~ 0.3)
    np.testing.assert_allclose(r[0], [p0, v0, a0], atol=1e-12, rtol=0)
    np.testing.assert_allclose(r[-1], [p1, v1, a1], atol=1e-10, rtol=0)
    # qd and qdd are the derivatives of q: central differences at h = 0.1 ms err by h^2 / 6 times the
    # next-but-one derivative, here below 1e4 rad/s^4: under 2e-5
    h = tau[1] - tau[0]
    np.testing.assert_allclose((r[2:, 0] - r[:-2, 0]) / (2 * h), r[1:-1, 1], atol=2e-5, rtol=0)
    np.testing.assert_allclose((r[2:, 1] - r[:-2, 1]) / (2 * h), r[1:-1, 2], atol=2e-5, rtol=0)


def test_quintic_from_rest_to_rest_is_the_minimum_jerk_move():
    tau = np.linspace(0.0, 0.6, 37)
    r = quintic_rows([0.2], [0.0], [0.0], [1.1], [0.0], [0.0], 0.6, tau)
    mj = np.array([reference_point(REF_MINJERK, 0.2, 1.1, 0.6, t) for t in tau])  # Flash & Hogan 1985
    np.testing.assert_allclose(r[:, :, 0], mj, atol=1e-12, rtol=0)


def _clip(n_frames=1500, n=3):
    t = np.arange(n_frames + 1) * DT
    w = 2 * np.pi * np.array([0.7, 1.1, 1.9])[:n]
    q = 0.3 * np.sin(w * t[:, None] + 0.4)
    qd = 0.3 * w * np.cos(w * t[:, None] + 0.4)
    qdd = -0.3 * w ** 2 * np.sin(w * t[:, None] + 0.4)
    return q, qd, qdd


def test_playback_blends_in_plays_the_samples_and_loops_smoothly():
    q, qd, qdd = _clip()
    N = q.shape[0] - 1
    rng = np.array([[-1.0, 1.0]] * 3)
    pb = ClipPlayback(q, qd, qdd, DT, rng, loop=True, blend_s=0.5)
    nb = pb.nb
    assert nb == 500
    pose = np.array([0.5, -0.2, 0.1])
    pb.restart(1000, pose)
    out = np.empty((3 * (nb + N) + 10, 3, 3))
    rows = pb.rows(1000, out.shape[0], out)
    np.testing.assert_array_equal(rows[0], [pose, np.zeros(3), np.zeros(3)])  # from the pose at rest
    np.testing.assert_array_equal(rows[nb:nb + N], np.stack([q, qd, qdd], axis=1)[:N])  # the clip itself
    np.testing.assert_array_equal(rows[2 * nb + N:2 * nb + 2 * N], rows[nb:nb + N])  # again after the loop
    assert pb.phase(1000) == "to the clip" and pb.phase(1000 + nb) == "clip"
    assert pb.phase(1000 + nb + N) == "back to the clip's start" and pb.clip_row(1000 + 2 * nb + N + 7) == 7
    # C2 through every junction (into the clip; clip end -> blend; blend -> clip start): the step of q, qd
    # and qdd across a junction is no outlier beside the steps before and after it (a smooth curve's
    # steps change by O(dt) per period; a jump in any of the three, e.g. the blend ending on another
    # acceleration than the clip's 42 rad/s^2, would be tens of times its neighbours)
    steps = np.abs(np.diff(rows, axis=0))  # steps[j]: row j -> j + 1
    for J in (nb, nb + N, 2 * nb + N, 2 * nb + 2 * N):
        across, before, after = steps[J - 1], steps[J - 2], steps[J]
        assert np.all(across <= 1.5 * np.maximum(before, after) + 1e-12), (J, across, before, after)


def test_playback_without_loop_holds_the_last_pose_and_clips_to_the_ranges():
    q, qd, qdd = _clip(200)
    rng = np.array([[-1.0, 1.0], [-0.05, 1.0], [-1.0, 1.0]])  # the second joint's range cuts the clip's start
    pb = ClipPlayback(np.clip(q, rng[:, 0], rng[:, 1]), qd, qdd, DT, rng, loop=False, blend_s=0.1)
    out = np.empty((600, 3, 3))
    rows = pb.rows(0, 600, out)
    assert rows[:, 0].min(axis=0)[1] >= -0.05  # the blend in stays within the range
    np.testing.assert_array_equal(rows[-1], [np.clip(q[-1], rng[:, 0], rng[:, 1]), np.zeros(3), np.zeros(3)])
    assert pb.phase(599) == "clip's end, held"


def test_playback_refuses_a_clip_of_one_sample():
    from limbctl.errors import LimbctlError

    with pytest.raises(LimbctlError, match="N >= 1"):
        ClipPlayback(np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), DT, np.array([[-1, 1]] * 3))
