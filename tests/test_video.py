"""Offscreen video and still rendering of the BVH fixture (skipped without offscreen OpenGL).

MUJOCO_GL must be chosen before ``mujoco`` is first imported. It is set here
(only if unset) for a run of this module alone; when another test module has
imported mujoco first, whatever back-end it picked is used, and if that cannot
render the tests skip with the reason.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import imageio.v3 as iio  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from limbctl.errors import LimbctlError  # noqa: E402
from limbctl.io import video  # noqa: E402

FIXTURES = Path(__file__).parent / "fixtures"
ARM_CHAIN = FIXTURES / "arm_chain.xml"
W, H, T = 64, 48, 10

CODEC_TOL = 3.0
"""Mean absolute difference [8-bit levels] allowed between a decoded frame and the rendered one:
H.264 at crf 15 plus RGB -> yuv420p (chroma at half resolution) costs about 1 level on average
on this 64x48 image (measured 0.8-1.2); a GIF of these few colours is exact. Consecutive frames
of the motion differ by 1.5-3 levels, so the test also checks that each decoded frame is closest
to its own rendered frame (order and count preserved)."""


@pytest.fixture(scope="module")
def gl():
    ok, why = video.offscreen_gl_available()
    if not ok:
        pytest.skip(why)
    return why


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ARM_CHAIN))


@pytest.fixture(scope="module")
def qpos(model) -> np.ndarray:
    """A 10-frame motion: right shoulder abducts, right elbow and left shoulder swing."""
    q = np.zeros((T, model.nq))
    s = np.linspace(0.0, 1.0, T)
    q[:, model.joint("shoulder_abd_r").qposadr[0]] = 2.0 * s
    q[:, model.joint("elbow_flex_r").qposadr[0]] = 1.5 * s
    q[:, model.joint("shoulder_abd_l").qposadr[0]] = 1.5 * s
    q[:, model.joint("hip_flex_r").qposadr[0]] = 1.2 * s
    return q


def _differs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.abs(a.astype(float) - b.astype(float))))


def test_offscreen_gl_available_answers_in_one_line(gl):
    ok, why = video.offscreen_gl_available()
    assert ok is True and isinstance(why, str) and "\n" not in why


def test_video_has_every_frame_at_the_right_size(gl, model, qpos, tmp_path):
    path = video.save_video(tmp_path / "motion.mp4", model, qpos, fps=10.0, width=W, height=H, camera="front")
    assert path.suffix in (".mp4", ".gif") and path.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # atomic: no temporary left
    frames = iio.imread(path, index=None)
    assert frames.shape == (T, H, W, 3) and frames.dtype == np.uint8
    assert _differs(frames[0], frames[-1]) > 2.0  # the limbs moved (4 levels measured) beyond codec noise
    rendered = list(video.render_frames(model, qpos, W, H, camera="front"))
    for t in range(T):  # decoded frame t is rendered frame t
        diffs = [_differs(frames[t], r) for r in rendered]
        assert diffs[t] < CODEC_TOL and int(np.argmin(diffs)) == t, (t, diffs)


def test_mp4_is_h264_yuv420p_when_an_encoder_exists(gl, model, qpos, tmp_path):
    ok, why = video.mp4_encoder_available()
    if not ok:
        pytest.skip(why)
    path = video.save_video(tmp_path / "motion", model, qpos, fps=25.0, width=W, height=H)
    assert path.name == "motion.mp4"
    import imageio

    with imageio.get_reader(path, format="FFMPEG") as reader:
        meta = reader.get_meta_data()
        assert meta["codec"] == "h264" and meta["size"] == (W, H)
        assert meta["fps"] == pytest.approx(25.0, abs=1e-6)  # exact rational 25/1 in the container
        assert reader.count_frames() == T
    with pytest.raises(LimbctlError, match="even"):
        video.save_video(tmp_path / "odd.mp4", model, qpos, fps=25.0, width=W + 1, height=H)


def test_gif_fallback_without_mp4_encoder(gl, model, qpos, tmp_path, monkeypatch):
    monkeypatch.setattr(video, "mp4_encoder_available", lambda: (False, "no ffmpeg (test)"))
    path = video.save_video(tmp_path / "motion.mp4", model, qpos, fps=10.0, width=W, height=H)
    assert path == tmp_path / "motion.gif" and path.exists()
    frames = iio.imread(path, index=None)
    assert frames.shape[0] == T and frames.shape[1:3] == (H, W)
    with pytest.raises(LimbctlError, match="MP4"):
        video.save_video(tmp_path / "m.mp4", model, qpos, fps=10.0, width=W, height=H, fmt=video.VideoFormat.MP4)


def test_frames_follow_qpos(gl, model, qpos):
    frames = list(video.render_frames(model, qpos[[0, 0, -1]], W, H))
    assert all(f.shape == (H, W, 3) and f.dtype == np.uint8 for f in frames)
    assert np.array_equal(frames[0], frames[1])  # same pose, same image (deterministic)
    assert _differs(frames[0], frames[2]) > 2.0  # another pose: 4 levels measured, exact renders otherwise


def test_missing_camera_falls_back_to_the_free_camera(gl, model, qpos):
    (missing,) = video.render_frames(model, qpos[:1], W, H, camera="no_such_camera")
    (free,) = video.render_frames(model, qpos[:1], W, H, camera=None)
    (front,) = video.render_frames(model, qpos[:1], W, H, camera="front")
    assert np.array_equal(missing, free)
    assert not np.array_equal(free, front)
    assert free.std() > 5.0  # not blank: the floor and the body are in view


def test_larger_than_the_offscreen_buffer_renders_from_a_copy(gl, model, qpos):
    assert model.vis.global_.offwidth == 640
    (img,) = video.render_frames(model, qpos[:1], 800, 600)
    assert img.shape == (600, 800, 3)
    assert model.vis.global_.offwidth == 640  # the caller's model is untouched


def test_still_png(gl, model, qpos, tmp_path):
    path = video.save_still(tmp_path / "still.png", model, qpos[-1], width=W, height=H, camera="front")
    assert path == tmp_path / "still.png" and sorted(p.name for p in tmp_path.iterdir()) == ["still.png"]
    img = iio.imread(path)
    assert img.shape == (H, W, 3) and img.std() > 5.0  # a picture, not a flat colour
    (rendered,) = video.render_frames(model, qpos[-1:], W, H, camera="front")
    assert np.array_equal(img[..., :3], rendered)  # PNG is lossless


def test_bad_input_is_rejected_before_rendering(model, qpos, tmp_path):
    with pytest.raises(LimbctlError, match="qpos"):
        video.render_frames(model, qpos[:, :-1])
    with pytest.raises(LimbctlError, match="width"):
        video.render_frames(model, qpos, width=0)
    with pytest.raises(LimbctlError, match="fps"):
        video.save_video(tmp_path / "x.mp4", model, qpos, fps=-1.0)
    with pytest.raises(LimbctlError, match="qpos_single"):
        video.save_still(tmp_path / "x.png", model, qpos)
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_during_a_frames_write_is_taken_after_it():
    """A Ctrl-C inside imageio-ffmpeg's frame write made it kill ffmpeg without waiting, and ffmpeg,
    finishing the file, printed "Error writing trailer" after the command's last line (a flaky
    ``test_cli_inputs`` case). The frame is written whole; the interrupt comes after, through the
    handler that was in place: Python's own (raised), or SIGINT ignored (nothing raised).

    The handler is set here, not inherited: pytest started as a background job of a script (``cmd &``,
    ``nohup ... &``) inherits SIGINT ignored, and Python then keeps it ignored (``getsignal`` is ``SIG_IGN``),
    so on the inherited handler this test failed with DID NOT RAISE whenever the suite ran in the background
    (and passed when run alone, from a terminal)."""
    import signal

    events = []

    class Writer:
        def append_data(self, frame):
            # Ctrl-C in the middle of the write, raised in this thread: its handler has run when raise_signal
            # returns. os.kill(getpid()) let the kernel deliver it to another of the process's threads (pytest-xdist
            # runs some) after this write had returned, so under load the test saw no interrupt (a flake)
            signal.raise_signal(signal.SIGINT)
            events.append("written")  # not reached if the interrupt were raised here

    inherited = signal.getsignal(signal.SIGINT)
    try:
        signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal
        with pytest.raises(KeyboardInterrupt):
            video._append_then_interrupt(Writer(), np.zeros((2, 2, 3), np.uint8))
        assert events == ["written"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the one in place, put back
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # as in a background job: the Ctrl-C is dropped after the write
        video._append_then_interrupt(Writer(), np.zeros((2, 2, 3), np.uint8))
        assert events == ["written", "written"]
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, inherited)
