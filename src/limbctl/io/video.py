"""Offscreen rendering of a motion: MP4 video (GIF fallback) and PNG stills.

Rendering uses :class:`mujoco.Renderer`, which needs an offscreen OpenGL
back-end chosen by the ``MUJOCO_GL`` environment variable (``egl`` on a
headless machine with a GPU driver, ``osmesa`` in software). This module
never sets it: the caller (CLI, Makefile, test) does, before ``mujoco`` is
first imported. :func:`offscreen_gl_available` tells whether rendering works
here, with a one-line reason when it does not.

Videos are H.264 in an MP4 container, ``yuv420p`` pixels (what browsers and
players decode), written by ffmpeg through ``imageio`` + ``imageio-ffmpeg``.
``yuv420p`` needs even width and height. Without an ffmpeg that has the
``libx264`` encoder the same frames go to an animated GIF (Pillow) with the
same stem. Every file is written to a temporary name and renamed when
complete (:class:`limbctl.io.OutputSet`).

Cameras: a camera name that the model has is used as is; ``None`` or a name
the model lacks selects a free camera (:class:`FreeCamera`) aimed at the
model's centre (``model.stat.center``) from ``2.0 * model.stat.extent``: the
whole avatar, arms raised overhead included, with room around it (MuJoCo's
own default, 1.5, crops a raised hand; 2.5 leaves the body a third of the frame).
"""

from __future__ import annotations

import copy
import os
import signal
import subprocess
import threading
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from limbctl.errors import LimbctlError, check_finite, check_positive


class VideoFormat(Enum):
    """Container of a saved video; the value is the file suffix."""

    MP4 = ".mp4"
    """H.264 (libx264), yuv420p, ``+faststart`` (playable while downloading)."""
    GIF = ".gif"
    """Animated GIF: the fallback when no MP4 encoder is available."""


@dataclass(frozen=True)
class FreeCamera:
    """Free camera used when the model has no camera of the requested name.

    Attributes
    ----------
    distance_factor : float
        Distance from ``model.stat.center`` in units of ``model.stat.extent`` [-].
    azimuth_deg : float
        MuJoCo azimuth [deg]; 180 looks along -x, i.e. at the front of a model facing +x.
    elevation_deg : float
        MuJoCo elevation [deg]; negative looks down.
    """

    distance_factor: float = 2.0
    azimuth_deg: float = 180.0
    elevation_deg: float = -10.0

    def __post_init__(self) -> None:
        check_positive("FreeCamera.distance_factor", self.distance_factor)
        check_finite("FreeCamera.azimuth_deg", self.azimuth_deg)
        check_finite("FreeCamera.elevation_deg", self.elevation_deg)


@dataclass(frozen=True, eq=False)
class Ghost:
    """A second, translucent copy of the model drawn into the same scene (the reference beside the avatar).

    Each frame the model's dynamic geoms are added again at the ghost's pose
    (``mjv_addGeoms`` on a second ``MjData``, category ``mjCAT_DYNAMIC``),
    shifted by ``offset_m`` and given opacity ``alpha``. The free camera is
    aimed between the two and pulled back to frame both.

    Attributes
    ----------
    qpos : ndarray, shape (T, nq)
        The ghost's joint positions, one row per frame [rad for hinges].
    offset_m : tuple of float
        Shift of the ghost from the model [m, world axes].
    alpha : float
        Opacity [-] in (0, 1].
    root_pos, root_quat : ndarray, shape (T, 3) and (T, 4), or None
        A kinematically moved root body (no joint; ``limbctl track --root follow``): its world
        position [m] and orientation (w, x, y, z) per frame, applied to both the model and the ghost.
    root_body : str
        The body they move.
    """

    qpos: np.ndarray
    offset_m: tuple = (0.0, 1.0, 0.0)
    alpha: float = 0.3
    root_pos: np.ndarray | None = None
    root_quat: np.ndarray | None = None
    root_body: str = "pelvis"

    def __post_init__(self) -> None:
        check_finite("Ghost.qpos", np.asarray(self.qpos, float))
        if not 0.0 < self.alpha <= 1.0:
            raise LimbctlError(f"Ghost.alpha must be within (0, 1], got {self.alpha!r}")

    def rows(self, idx) -> "Ghost":
        """The ghost of frames ``idx`` only."""
        pick = lambda a: None if a is None else np.asarray(a)[idx]  # noqa: E731
        return Ghost(np.asarray(self.qpos)[idx], self.offset_m, self.alpha, pick(self.root_pos), pick(self.root_quat),
                     self.root_body)


MP4_QUALITY = 7.0
"""Default imageio quality on its 1-10 scale; for libx264 it becomes ``-crf int((1 - q/10) * 51)`` = 15."""


# ----------------------------------------------------------------------------- availability
def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def offscreen_gl_available() -> tuple[bool, str]:
    """Whether :class:`mujoco.Renderer` works in this process.

    Creates a tiny renderer for an empty model and renders one frame.

    Returns
    -------
    ok : bool
    reason : str
        One line: the back-end in use, or why rendering is unavailable.
        Never raises.
    """
    backend = os.environ.get("MUJOCO_GL", "<unset: glfw>")
    renderer = None
    try:
        model = mujoco.MjModel.from_xml_string("<mujoco/>")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # glfw warns before it fails without a display
            renderer = mujoco.Renderer(model, height=8, width=8)
            data = mujoco.MjData(model)
            mujoco.mj_forward(model, data)
            renderer.update_scene(data)
            renderer.render()
    except Exception as exc:  # noqa: BLE001 - any GL failure means "cannot render here"
        return False, f"offscreen OpenGL unavailable with MUJOCO_GL={backend} ({_one_line(exc)})"
    finally:
        if renderer is not None:
            renderer.close()
    return True, f"offscreen OpenGL available (MUJOCO_GL={backend})"


def renders_or_says(log) -> bool:
    """:func:`offscreen_gl_available`; where it is not, one line through ``log`` says the video is skipped (the
    rest of the output set is written): each command's ``--no-video``-less run asks this first."""
    ok, why = offscreen_gl_available()
    if not ok:
        log(f"no offscreen OpenGL ({why}); skipping the video, writing everything else")
    return ok


def mp4_encoder_available() -> tuple[bool, str]:
    """Whether imageio-ffmpeg provides an ffmpeg with the ``libx264`` encoder.

    Returns
    -------
    ok : bool
    reason : str
        One line: the ffmpeg executable, or why MP4 cannot be written. Never raises.
    """
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
        listing = subprocess.run([exe, "-hide_banner", "-encoders"], capture_output=True, text=True, timeout=30)
    except Exception as exc:  # noqa: BLE001 - missing package, no binary, cannot run it
        return False, f"no ffmpeg for MP4 ({_one_line(exc)})"
    if "libx264" not in listing.stdout:
        return False, f"ffmpeg {exe} has no libx264 encoder"
    return True, f"ffmpeg {exe} with libx264"


# ----------------------------------------------------------------------------- rendering
def free_camera(model: mujoco.MjModel, params: FreeCamera = FreeCamera()) -> mujoco.MjvCamera:
    """A free :class:`mujoco.MjvCamera` framing ``model`` (see :class:`FreeCamera`)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.fixedcamid = -1
    cam.lookat[:] = model.stat.center
    cam.distance = params.distance_factor * float(model.stat.extent)
    cam.azimuth = params.azimuth_deg
    cam.elevation = params.elevation_deg
    return cam


def _camera(model: mujoco.MjModel, camera: str | None, params: FreeCamera) -> int | mujoco.MjvCamera:
    if camera is not None:
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid >= 0:
            return cid
    return free_camera(model, params)


def _check_size(width: int, height: int) -> None:
    for name, v in (("width", width), ("height", height)):
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise LimbctlError(f"{name} must be a positive integer number of pixels, got {v!r}")


def _check_qpos(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    q = np.asarray(qpos, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.nq or q.shape[0] < 1:
        raise LimbctlError(f"qpos must have shape (T >= 1, nq = {model.nq}), got {q.shape}")
    check_finite("qpos", q)
    return q


def _render_model(model: mujoco.MjModel, width: int, height: int) -> mujoco.MjModel:
    """``model``, or a copy with a larger offscreen buffer if ``width x height`` does not fit."""
    g = model.vis.global_
    if width <= g.offwidth and height <= g.offheight:
        return model
    big = copy.deepcopy(model)
    big.vis.global_.offwidth = max(width, g.offwidth)
    big.vis.global_.offheight = max(height, g.offheight)
    return big


def render_frames(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    width: int = 640,
    height: int = 480,
    camera: str | None = "front",
    *,
    free: FreeCamera = FreeCamera(),
    ghost: Ghost | None = None,
) -> Iterator[np.ndarray]:
    """Render one image per row of ``qpos``.

    Parameters
    ----------
    model : mujoco.MjModel
    qpos : ndarray, shape (T, nq)
        Joint positions, one row per frame [rad for hinges].
    width, height : int
        Image size [px]. A model whose offscreen buffer is smaller is rendered
        from a copy with a larger buffer (``model`` is not modified).
    camera : str or None
        Model camera name; ``None`` or a name the model lacks: a free camera.
    free : FreeCamera
        Placement of that free camera.
    ghost : Ghost or None
        A translucent second copy drawn beside the model (``ghost.qpos`` has as many rows as ``qpos``).

    Yields
    ------
    ndarray, shape (height, width, 3), uint8
        RGB image of frame t (a fresh array each time).

    Raises
    ------
    LimbctlError
        Bad ``qpos`` or size (before anything is rendered).
    Exception
        Whatever :class:`mujoco.Renderer` raises when no OpenGL back-end works
        (check with :func:`offscreen_gl_available` first).

    Notes
    -----
    The renderer is closed when the iterator is exhausted, closed or garbage-collected.
    """
    q = _check_qpos(model, qpos)
    _check_size(width, height)
    if ghost is not None:
        gq = _check_qpos(model, ghost.qpos)
        if gq.shape[0] != q.shape[0]:
            raise LimbctlError(f"ghost.qpos must have as many frames as qpos ({q.shape[0]}), got {gq.shape[0]}")
        rm = _render_model(model, width, height)
        if ghost.root_pos is not None and rm is model:
            rm = copy.deepcopy(model)  # the root is moved on the copy, never on the caller's model
        return _frames(rm, q, int(width), int(height), camera, free, ghost)
    return _frames(_render_model(model, width, height), q, int(width), int(height), camera, free)


def _frames(model, q, width, height, camera, free, ghost: Ghost | None = None) -> Iterator[np.ndarray]:
    renderer = mujoco.Renderer(model, height=height, width=width)
    try:
        data = mujoco.MjData(model)
        cam = _camera(model, camera, free)
        gdata = opt = pert = root = None
        if ghost is not None:
            gdata, opt, pert = mujoco.MjData(model), mujoco.MjvOption(), mujoco.MjvPerturb()
            offset = np.asarray(ghost.offset_m, dtype=float)
            if isinstance(cam, mujoco.MjvCamera):  # frame both: aim between them, step back by the offset
                cam.lookat[:] = cam.lookat + 0.5 * offset
                cam.distance += 0.5 * float(np.linalg.norm(offset))
            if ghost.root_pos is not None:
                root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ghost.root_body)
                if root < 0:
                    raise LimbctlError(f"Ghost.root_body {ghost.root_body!r} is not a body of the model")
        for k, row in enumerate(q):
            if root is not None:
                model.body_pos[root] = ghost.root_pos[k]
                model.body_quat[root] = ghost.root_quat[k]
                if isinstance(cam, mujoco.MjvCamera):
                    cam.lookat[:2] = np.asarray(ghost.root_pos[k][:2]) + 0.5 * offset[:2]
            data.qpos[:] = row
            mujoco.mj_fwdPosition(model, data)  # kinematics, cameras/lights, tendons: all the scene needs
            renderer.update_scene(data, camera=cam)
            if ghost is not None:
                scn = renderer.scene
                n0 = scn.ngeom
                gdata.qpos[:] = ghost.qpos[k]
                mujoco.mj_fwdPosition(model, gdata)
                mujoco.mjv_addGeoms(model, gdata, opt, pert, int(mujoco.mjtCatBit.mjCAT_DYNAMIC), scn)
                for i in range(n0, scn.ngeom):
                    g = scn.geoms[i]
                    g.pos[:] = g.pos + offset
                    g.rgba[3] = ghost.alpha
            yield renderer.render()
    finally:
        renderer.close()


# ----------------------------------------------------------------------------- files
def _write_mp4(tmp: Path, frames: Iterator[np.ndarray], fps: float, quality: float) -> None:
    import imageio

    writer = imageio.get_writer(
        tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=quality,
        pixelformat="yuv420p", macro_block_size=2,  # even sizes only; no silent resize
        output_params=["-movflags", "+faststart"], ffmpeg_log_level="error",
    )  # fmt: skip
    try:
        for frame in frames:
            _append_then_interrupt(writer, frame)
    finally:
        writer.close()


def _append_then_interrupt(writer, frame: np.ndarray) -> None:
    """``writer.append_data(frame)`` with a Ctrl-C that comes during it taken just after it.

    A :class:`KeyboardInterrupt` raised inside imageio-ffmpeg's frame writer makes it close ffmpeg's
    input and kill it without waiting: ffmpeg, already finishing the file (``+faststart`` reopens it to
    move the index), then outlives the command, finds its folder removed ("Error writing trailer")
    and prints that after the command's last line. Raised here instead, between frames, the writer's
    ``close`` waits for ffmpeg to end before the output set is removed. The handler is Python's, so
    it runs in the main thread only; elsewhere the frame is written as it is."""
    if threading.current_thread() is not threading.main_thread():
        writer.append_data(frame)
        return
    came = []
    before = signal.signal(signal.SIGINT, lambda signum, _frame: came.append(signum))
    if before is None:  # a handler set from C: Python's own stands in for it
        before = signal.default_int_handler
    try:
        writer.append_data(frame)
    finally:
        signal.signal(signal.SIGINT, before)
    if came:
        signal.raise_signal(signal.SIGINT)  # to the command's own handler (limbctl.interrupts), as it came


def _write_gif(tmp: Path, frames: Iterator[np.ndarray], fps: float) -> None:
    import imageio.v3 as iio

    images = list(frames)  # Pillow writes a GIF in one go
    iio.imwrite(tmp, np.stack(images), extension=".gif", duration=1000.0 / fps, loop=0)


def write_video(
    out,
    stem: str,
    model: mujoco.MjModel,
    qpos: np.ndarray,
    fps: float,
    width: int = 640,
    height: int = 480,
    camera: str | None = "front",
    *,
    fmt: VideoFormat | None = None,
    quality: float = MP4_QUALITY,
    free: FreeCamera = FreeCamera(),
    progress: bool = False,
    ghost: Ghost | None = None,
) -> str:
    """Render ``qpos`` into ``stem.mp4`` (or ``stem.gif``) of an :class:`~limbctl.io.OutputSet`.

    Parameters
    ----------
    out : limbctl.io.OutputSet
        The file lands with the rest of the set.
    stem : str
        File name without suffix.
    model, qpos, width, height, camera, free
        As for :func:`render_frames`; ``qpos`` has shape (T, nq), sizes in px.
    fps : float
        Frame rate [1/s].
    fmt : VideoFormat or None
        ``None``: MP4 if :func:`mp4_encoder_available`, else GIF. ``MP4``
        raises if no encoder is available.
    quality : float
        imageio MP4 quality, 1 (worst) to 10 (best) [-].
    progress : bool
        Show a progress bar over the frames.
    ghost : Ghost or None
        A translucent second copy beside the model (:func:`render_frames`).

    Returns
    -------
    str
        File name written in ``out.directory`` (e.g. ``"motion.mp4"``).
    """
    check_positive("fps", fps, "1/s")
    q = _check_qpos(model, qpos)
    _check_size(width, height)
    if fmt is None or fmt is VideoFormat.MP4:
        ok, why = mp4_encoder_available()
        if not ok and fmt is VideoFormat.MP4:
            raise LimbctlError(f"cannot write MP4: {why}")
        fmt = VideoFormat.MP4 if ok else VideoFormat.GIF
    if fmt is VideoFormat.MP4:
        if width % 2 or height % 2:
            raise LimbctlError(f"MP4 (yuv420p) needs an even width and height, got {width}x{height} px")
        if not 1.0 <= quality <= 10.0:
            raise LimbctlError(f"quality must be within [1, 10], got {quality!r}")
    name = stem + fmt.value
    frames = render_frames(model, q, width, height, camera, free=free, ghost=ghost)
    shown = tqdm(frames, total=q.shape[0], disable=not progress, unit="frame", desc="render", leave=False)
    try:
        if fmt is VideoFormat.MP4:
            _write_mp4(out.path(name), shown, fps, quality)
        else:
            _write_gif(out.path(name), shown, fps)
    finally:
        shown.close()
        frames.close()
    return name


def save_video(
    path: str | os.PathLike,
    model: mujoco.MjModel,
    qpos: np.ndarray,
    fps: float,
    width: int = 640,
    height: int = 480,
    camera: str | None = None,
    *,
    fmt: VideoFormat | None = None,
    quality: float = MP4_QUALITY,
    free: FreeCamera = FreeCamera(),
) -> Path:
    """Render ``qpos`` to an MP4 file (GIF if no MP4 encoder), atomically.

    Parameters
    ----------
    path : path-like
        Target; its suffix is replaced by ``.mp4`` or ``.gif``.
    model, qpos, fps, width, height, camera, fmt, quality, free
        As for :func:`write_video`: ``qpos`` shape (T, nq), ``fps`` [1/s], sizes [px].

    Returns
    -------
    Path
        The file written (``.mp4``, or ``.gif`` when falling back).
    """
    from limbctl.io import OutputSet

    p = Path(path)
    with OutputSet(p.parent) as out:
        name = write_video(out, p.stem, model, qpos, fps, width, height, camera,
                           fmt=fmt, quality=quality, free=free)  # fmt: skip
    return p.parent / name


def save_still(
    path: str | os.PathLike,
    model: mujoco.MjModel,
    qpos_single: np.ndarray,
    width: int = 640,
    height: int = 480,
    camera: str | None = None,
    *,
    free: FreeCamera = FreeCamera(),
) -> Path:
    """Render one pose to a PNG, atomically.

    Parameters
    ----------
    path : path-like
        Target PNG; its suffix is replaced by ``.png``.
    model : mujoco.MjModel
    qpos_single : ndarray, shape (nq,)
        The pose [rad for hinges].
    width, height : int
        Image size [px].
    camera, free
        As for :func:`render_frames`.

    Returns
    -------
    Path
        The PNG written.
    """
    import imageio.v3 as iio

    from limbctl.io import OutputSet

    q = np.asarray(qpos_single, dtype=float)
    if q.shape != (model.nq,):
        raise LimbctlError(f"qpos_single must have shape (nq = {model.nq},), got {q.shape}")
    p = Path(path).with_suffix(".png")
    frames = render_frames(model, q[None, :], width, height, camera, free=free)
    try:
        image = next(frames)
    finally:
        frames.close()
    with OutputSet(p.parent) as out:
        iio.imwrite(out.path(p.name), image, extension=".png")
    return p
