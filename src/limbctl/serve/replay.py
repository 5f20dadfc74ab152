"""One self-contained HTML file that replays an avatar run in three.js, with no server.

three.js (r170, vendored in ``limbctl/serve/static``, MIT) and the page's scene
module are inlined as ``data:`` URLs of an import map, and the run as base64
float32/uint8 arrays in a JSON block, so the file opens from disk or a mail
attachment in any current browser and needs no network. The scene is the live
page's (:mod:`limbctl.serve.live`, ``scene.js``): the body, the reference pose as
a translucent ghost, each muscle's marker coloured by its activation.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from limbctl.errors import LimbctlError
from limbctl.io import atomic_write_text

_REPLAY_JS = r"""
import { buildScene } from "limbctl-scene";
const data = JSON.parse(document.getElementById("limbctl-data").textContent);
const b64 = (s) => Uint8Array.from(atob(s), (c) => c.charCodeAt(0)).buffer;
const poses = new Float32Array(b64(data.body_pose)), ghost = data.ghost_pose ? new Float32Array(b64(data.ghost_pose)) : null;
const act = new Uint8Array(b64(data.activation));
const F = data.n_frames, nb = (data.scene.moving || data.scene.bodies).length, nm = data.n_act;
// a MuJoCo muscle model's tendon paths: int16 points of every frame, frame after frame, and per-frame strand counts
const pts = data.points ? new Int16Array(b64(data.points)) : null, cnt = data.counts ? new Uint8Array(b64(data.counts)) : null;
const S = data.n_strands || 0, poff = new Uint32Array(F + 1);
if (cnt) for (let i = 0; i < F; i++) { let n = 0; for (let k = 0; k < S; k++) n += cnt[S * i + k]; poff[i + 1] = poff[i] + n; }
const view = buildScene(document.getElementById("canvas"), data.scene);
const slider = document.getElementById("time"), btn = document.getElementById("play"), label = document.getElementById("t");
slider.max = F - 1;
let k = 0, playing = true, t0 = performance.now(), k0 = 0;
function show(i) {
  view.setPose(poses, 7 * nb * i);
  if (ghost) view.setGhost(ghost, 7 * nb * i);
  const a = Array.from(act.subarray(nm * i, nm * (i + 1)), (v) => v / 255);
  view.setActivation(a);
  if (pts) view.setTendons(pts.subarray(3 * poff[i], 3 * poff[i + 1]), cnt.subarray(S * i, S * (i + 1)), a);
  slider.value = i; label.textContent = `${(i / data.fps).toFixed(2)} / ${((F - 1) / data.fps).toFixed(2)} s`;
}
// the page's state, for tests to wait on: pictures rendered, the frame index of the last, its resolution scale
const state = window.limbctlReplay = { frames: 0, shown: -1, scale: 1, playing };
btn.onclick = () => { playing = state.playing = !playing; btn.textContent = playing ? "Pause" : "Play";
  t0 = performance.now(); k0 = k; };
slider.oninput = () => { k = +slider.value; k0 = k; t0 = performance.now(); show(k); };
document.getElementById("ghost").onchange = (e) => view.showGhost(e.target.checked);
function tick() {
  if (playing) { k = (k0 + Math.floor((performance.now() - t0) / 1000 * data.fps)) % F; show(k); }
  if (view.render()) { state.frames++; state.shown = k; }
  state.scale = view.scale;
  requestAnimationFrame(tick);
}
show(0); tick();
"""

_PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<link rel="icon" href="data:,">
<style>
 body {{ margin: 0; font: 13px system-ui, sans-serif; height: 100vh; display: flex; flex-direction: column; }}
 #canvas {{ flex: 1; width: 100%; min-height: 0; display: block; }}
 #bar {{ padding: 4px 8px; background: #fff; border-top: 1px solid #ccd; }}
 #time {{ width: 50%; vertical-align: middle; }}
</style>
<script type="importmap">{importmap}</script>
</head><body>
<canvas id="canvas"></canvas>
<div id="bar"><button id="play">Pause</button> <input id="time" type="range" min="0" value="0">
 <span id="t"></span> <label><input id="ghost" type="checkbox" checked> ghost (reference pose)</label>
 <span style="color:#667">{caption}</span></div>
<script type="application/json" id="limbctl-data">{data}</script>
<script type="module">{replay}</script>
</body></html>
"""


def _static(name: str) -> bytes:
    from importlib import resources

    return (resources.files("limbctl.serve") / "static" / name).read_bytes()


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def replay_html(scene: dict, fps: float, body_pose: np.ndarray, activation: np.ndarray,
                ghost_pose: np.ndarray | None = None, title: str = "limbctl replay", caption: str = "",
                points: np.ndarray | None = None, counts: np.ndarray | None = None) -> str:
    """The replay page as a string.

    Parameters
    ----------
    scene : dict
        :func:`limbctl.serve.live.describe_model` of the model.
    fps : float
        Frames per second of the arrays [1/s].
    body_pose, ghost_pose : (F, nb, 7)
        World position [m] and quaternion (w, x, y, z) per frame and body.
    activation : (F, n_muscles)
        [-], two per joint in the order of ``scene["markers"]`` (a model's scene: one per muscle).
    points, counts : a model's tendon paths (:func:`limbctl.serve.live_model.describe_muscle_model`): int16
        ``(P, 3)`` of every frame, frame after frame, relative to the scene's ``point_origin`` in steps of its
        ``point_step``; ``(F, n_strands)`` points per strand and frame.

    ``body_pose`` carries the scene's ``moving`` bodies if it names them, else every body.
    """
    body_pose = np.asarray(body_pose, float)
    F = body_pose.shape[0]
    model = "moving" in scene
    nb = len(scene["moving"]) if model else len(scene["bodies"])
    nm = np.shape(activation)[1] if model and np.ndim(activation) == 2 else len(scene["markers"])
    if body_pose.shape != (F, nb, 7) or F < 1:
        raise LimbctlError(f"body_pose must have shape (frames, {nb}, 7), got {body_pose.shape}")
    activation = np.asarray(activation, float)
    if activation.shape != (F, nm):
        raise LimbctlError(f"activation must have shape ({F}, {nm}), got {activation.shape}")
    if ghost_pose is not None and np.shape(ghost_pose) != body_pose.shape:
        raise LimbctlError(f"ghost_pose must have shape {body_pose.shape}, got {np.shape(ghost_pose)}")
    if not (np.isfinite(fps) and fps > 0):
        raise LimbctlError(f"fps must be > 0, got {fps!r}")
    if (points is None) != (counts is None) or (counts is not None and (
            np.shape(counts) != (F, len(scene.get("strands", []))) or np.sum(counts) != np.shape(points)[0])):
        raise LimbctlError("points and counts must be given together, counts (frames, strands) summing to the points")
    data = {"scene": scene, "fps": float(fps), "n_frames": F, "n_act": int(nm),
            "points": None if points is None else _b64(np.asarray(points).astype("<i2")),
            "counts": None if counts is None else _b64(np.asarray(counts).astype(np.uint8)),
            "n_strands": 0 if counts is None else int(np.shape(counts)[1]),
            "body_pose": _b64(body_pose.astype("<f4")),
            "ghost_pose": None if ghost_pose is None else _b64(np.asarray(ghost_pose).astype("<f4")),
            "activation": _b64(np.rint(np.clip(activation, 0, 1) * 255).astype(np.uint8))}
    url = lambda b: "data:text/javascript;base64," + base64.b64encode(b).decode("ascii")  # noqa: E731
    importmap = json.dumps({"imports": {"three": url(_static("three.module.min.js")),
                                        "limbctl-scene": url(_static("scene.js"))}})
    esc = lambda s: s.replace("</", "<\\/")  # noqa: E731 - nothing may close the script blocks early
    return _PAGE.format(title=_html_escape(title), caption=_html_escape(caption), importmap=importmap,
                        data=esc(json.dumps(data)), replay=_REPLAY_JS)


def _html_escape(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def avatar_replay_html(result, plant, fps: int = 30, title: str | None = None) -> str:
    """The replay page of an avatar run (:func:`limbctl.experiments.avatar_motion.run`):
    the body from ``result.position``, the ghost from the reference ``result.q_ref``, the markers
    from ``result.activation``, sampled at ``fps`` [1/s]."""
    from limbctl.serve.live import body_poses, describe_model

    tf = np.arange(0.0, result.time[-1] + 1e-9, 1.0 / fps)
    idx = np.minimum(np.rint(tf / result.dt).astype(int), result.time.size - 1)
    m = plant.model
    qpos = np.tile(m.qpos0, (tf.size, 1))
    qref = qpos.copy()
    qpos[:, plant.qadr] = result.position[idx]
    qref[:, plant.qadr] = result.q_ref[idx]
    if getattr(result, "ground", None) is not None and plant.root is not None:  # --root physics: the free pelvis
        r = plant.root[0]
        qpos[:, r:r + 7], qref[:, r:r + 7] = result.ground["root_q"][idx], result.ground["root_q_ref"][idx]
    name = result.meta.get("motion", "avatar")
    return replay_html(describe_model(m, plant.joint_ids), fps, body_poses(m, qpos), result.activation[idx],
                       body_poses(m, qref), title=title or f"limbctl: {name}",
                       caption=f"{name}: {len(plant.joint_names)} joints, {2 * len(plant.joint_names)} muscles; "
                               "markers coloured by activation")


def track_replay_html(result, plant, cfg, samples, ret, fps: float = 30.0, title: str | None = None) -> str:
    """The replay page of a ``limbctl track`` run (:func:`limbctl.experiments.mocap_track.run`): the avatar
    from ``result.position``, the ghost from the retargeted clip (``result.q_ref``, the reference it tracked), the
    markers from ``result.activation``, at ``fps`` [1/s]; with ``--root follow`` the pelvis moves along the
    clip's root as in the run (the same body pose the video uses, :func:`mocap_track._root_at`)."""
    import mujoco

    from limbctl.experiments import mocap_track as mt
    from limbctl.models import avatar
    from limbctl.serve.live import describe_model

    tf = np.arange(0.0, result.time[-1] + 1e-9, 1.0 / fps)
    qpos = mt.tracked_at(result, plant, tf)
    qref = mt.tracked_at(result, plant, tf, "q_ref")
    m = avatar.build_model(avatar.AvatarParams(height=cfg.height, mass=cfg.mass))
    root = mt._root_at(samples, m, ret, tf, cfg.dt, result)  # --root follow or physics: where the pelvis went
    pelvis = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    d = mujoco.MjData(m)
    poses = []
    for qs in (qpos, qref):
        out = np.empty((tf.size, m.nbody - 1, 7))
        for i, q in enumerate(qs):
            if root is not None:
                m.body_pos[pelvis], m.body_quat[pelvis] = root[0][i], root[1][i]
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            out[i, :, :3], out[i, :, 3:] = d.xpos[1:], d.xquat[1:]
        poses.append(out)
    idx = np.minimum(np.rint(tf / cfg.dt).astype(int), result.time.size - 1)
    name = Path(str(cfg.bvh)).name
    joint_ids = [m.joint(j).id for j in plant.joint_names]  # the welded model's (a free pelvis shifts the plant's)
    return replay_html(describe_model(m, joint_ids), fps, poses[0], result.activation[idx], poses[1],
                       title=title or f"limbctl track: {name}",
                       caption=f"{name} tracked by {len(plant.joint_names)} muscle pairs; ghost: the retargeted clip")


def model_replay_html(mr, fps: int = 30, title: str | None = None) -> str:
    """The replay page of an ``animate --model`` run (:func:`limbctl.experiments.model_motion.run`): the model
    drawn as ``serve --model`` draws it (:func:`limbctl.serve.live_model.describe_muscle_model`), every
    coordinate from the run's replay, the ghost at the reference, each muscle's tendon path coloured by
    its activation, at ``fps`` [1/s]."""
    import mujoco

    from limbctl.experiments import model_motion as mmo
    from limbctl.mjlib import copy_data
    from limbctl.serve.live_model import describe_muscle_model, moving_bodies, strands, tendon_paths
    from limbctl.serve.protocol import POINT_STEP

    b = mr.built
    model, m = b.model, b.model.mjmodel
    d0 = copy_data(m, b.start)
    mujoco.mj_forward(m, d0)
    scene = describe_muscle_model(m, d0)
    t = mr.result.time
    tf = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    idx = np.minimum(np.rint(tf / b.loop.dt).astype(int), t.size - 1)
    qpos = mmo.frames(mr, fps)
    mov = 1 + moving_bodies(m)
    ten = strands(m)[0]
    origin = np.asarray(scene["point_origin"], float)
    d, g = mujoco.MjData(m), mujoco.MjData(m)
    body, ghost, pts, counts = [], [], [], []
    lo, hi = model.controlled_range.T
    for k, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_fwdPosition(m, d)
        body.append(np.hstack([d.xpos[mov], d.xquat[mov]]))
        p, c = tendon_paths(m, d, ten)
        pts.append(np.clip(np.rint((p - origin) / POINT_STEP), -32767, 32767))
        counts.append(c)
        g.qpos[:] = q
        model.set_pose(g, np.clip(mr.result.q_ref[idx[k]], lo, hi))
        mujoco.mj_kinematics(m, g)
        ghost.append(np.hstack([g.xpos[mov], g.xquat[mov]]))
    name = mr.result.meta.get("motion", "motion")
    return replay_html(scene, fps, np.array(body), mr.result.activation[idx], np.array(ghost),
                       title=title or f"limbctl: {name}", points=np.concatenate(pts), counts=np.array(counts),
                       caption=f"{name}: {model.n_c} controlled joints, {model.nu} muscles; each muscle's path "
                               "coloured by activation")


def track_model_replay_html(tr, fps: int = 30, title: str | None = None) -> str:
    """The replay page of a ``track --model MODEL --mot FILE`` (or ``--bvh``) run
    (:func:`limbctl.experiments.model_track.run`): the model drawn as ``serve --model --mot`` draws it
    (:mod:`limbctl.serve.live_track`: the camera over the root's whole path), every coordinate from the run's
    replay, the ghost at the reference's whole pose (its free root included), each muscle's tendon path
    coloured by its activation, at ``fps`` [1/s], up to a fall if there was one."""
    import mujoco

    from limbctl.experiments.track_outputs import frames
    from limbctl.serve.live_model import describe_muscle_model, moving_bodies, strands, tendon_paths
    from limbctl.serve.live_track import walk_camera
    from limbctl.serve.protocol import POINT_STEP

    p = tr.prepared
    m = p.mj
    d0 = mujoco.MjData(m)
    d0.qpos[:] = tr.qpos[0]
    mujoco.mj_forward(m, d0)
    scene = describe_muscle_model(m, d0)
    scene["camera"] = walk_camera(m, d0, p.root_pos)
    idx = frames(tr, fps)
    mov = 1 + moving_bodies(m)
    ten = strands(m)[0]
    origin = np.asarray(scene["point_origin"], float)
    d, g = mujoco.MjData(m), mujoco.MjData(m)
    body, ghost, pts, counts = [], [], [], []
    for k in idx:
        d.qpos[:] = tr.qpos[k]
        mujoco.mj_fwdPosition(m, d)
        body.append(np.hstack([d.xpos[mov], d.xquat[mov]]))
        pp, c = tendon_paths(m, d, ten)
        pts.append(np.clip(np.rint((pp - origin) / POINT_STEP), -32767, 32767))
        counts.append(c)
        g.qpos[:] = p.qpos_ref[k]
        mujoco.mj_kinematics(m, g)
        ghost.append(np.hstack([g.xpos[mov], g.xquat[mov]]))
    name = Path(tr.result.meta.get("source") or p.trajectory.report["source"]).name
    fell = "" if tr.fell is None else f"; fell at {tr.fell:.4g} s"
    return replay_html(scene, fps, np.array(body), tr.result.activation[idx], np.array(ghost),
                       title=title or f"limbctl: {name}", points=np.concatenate(pts), counts=np.array(counts),
                       caption=f"{name} on the ground: {p.model.n_c} controlled joints, {p.model.nu} muscles, "
                               f"motion time {p.t0:.4g}-{p.t0 + tr.result.time[-1]:.4g} s{fell}; the reference as a "
                               "ghost; each muscle's path coloured by activation")


def save(path: str | Path, text: str) -> Path:
    """Write the page atomically (:func:`limbctl.io.atomic_write_text`)."""
    atomic_write_text(path, text)
    return Path(path)
