"""What ``limbctl track --model MODEL --mot FILE`` writes of a run (:class:`limbctl.experiments.model_track.
TrackRun`): :func:`summarize` gives ``summary.json`` (and :func:`summary_table` its short table), :func:`plot` the
figures and :func:`write_outputs` the whole output set (:data:`OUTPUTS`).

It sits above :mod:`~limbctl.experiments.model_track` (it imports it, never the other way:
``tests/test_layout.py``): ``TrackRun``, ``ModelTrackConfig`` and the reference's inverse dynamics
(``reference_residual``, ``plates_at``) named here are :mod:`~limbctl.experiments.model_track`'s.
"""

from __future__ import annotations

import math

import numpy as np

from limbctl.control.contact_points import ContactModel, PointContacts
from limbctl.control.ground import ResidualMode, reserve_optimal, residual_optimal
from limbctl.experiments.model_track import (ModelTrackConfig, TrackRun, floor_velocity, ground_params,
                                             plates_at, reference_residual)
from limbctl.experiments.track_setup import BodyMass
from limbctl.io import OutputSet, factor_text, json_text
from limbctl.metrics import grf_comparison, residual_summary
from limbctl.mjlib import free_joint
from limbctl.reference.opensim.forces import SIDES

OUTPUTS = frozenset({"summary.json", "joints.npz", "activations.sto", "muscle_forces.sto", "tracking.png",
                     "residuals.png", "grf.png", "activations.png", "motion.mp4", "motion.gif"})
"""Every file ``limbctl track --mot`` can write."""
TRACKING_MISS_DEG = 5.0
"""A coordinate tracked worse than this RMS [deg] is reported as missed (``summary["missed"]``, a warning):
the top of OpenSim's best-practice band for RRA/CMC tracking errors (2-5 deg, OpenSim documentation,
"Getting Started with CMC")."""
RESIDUAL_MISS_BW = 0.05
"""An applied residual force peaking above this fraction of body weight is reported as missed: OpenSim's
best-practice bound on peak residual forces (5 % of body weight, issue 19 item 7)."""
GHOST_OFFSET_M = (0.9, 0.0, 0.0)
"""Where the video draws the reference's ghost from the model [m, world]: beside it (myo:legs faces -y)."""

def walk_feedback(tr: TrackRun, cfg: ModelTrackConfig) -> dict | None:
    """``summary.json`` ``walk_feedback``: the root's re-anchoring (``--root-follow``) and the capture-point foot
    placement (``--foot-placement``) of a ``--residuals off`` walk (:mod:`limbctl.reference.walk_anchor`), or None
    with neither."""
    if cfg.root_follow <= 0 and cfg.foot_placement <= 0:
        return None
    out = {"root_follow": cfg.root_follow, "foot_placement": cfg.foot_placement}
    if tr.anchors:
        t, a = tr.anchors[-1]
        p0 = tr.prepared.root_pos[min(len(tr.result), tr.prepared.n), :2]
        out["anchor_last"] = {"t_s": t, "heading_deg": math.degrees(a.yaw),
                              "root_moved_cm": 100 * float(np.linalg.norm(a.point(p0) - p0)),
                              "what": "the reference path's planar motion at the run's last chunk: its heading's "
                                      "turn and how far it moved the reference root"}
    if tr.placements:
        feet = list(tr.prepared.trajectory.feet)
        off = np.array([np.linalg.norm(x[2]) for x in tr.placements])
        out["placements"] = {"count": len(tr.placements), "offset_cm_mean": float(100 * off.mean()),
                             "offset_cm_max": float(100 * off.max()),
                             "each": [{"t_s": tr.prepared.t0 + k * tr.prepared.dt, "foot": feet[s],
                                       "offset_cm": [100 * v for v in dw], "turn_deg": math.degrees(turn)}
                                      for k, s, dw, _, turn in tr.placements]}
    return out


def summarize(tr: TrackRun, cfg: ModelTrackConfig) -> dict:
    """``summary.json`` (issue 19, item 6)."""
    p, res, m = tr.prepared, tr.result, tr.prepared.mj
    K = res.time.size
    t = p.t0 + res.time
    names = list(p.model.dof_names)  # per DOF: a ball joint's three NAME:x/y/z
    err = np.degrees(p.model.controlled_errors(res.position, res.q_ref))  # a ball's: log(q_ref^-1 q)
    free = free_joint(m)
    a = m.jnt_qposadr[free]
    ref = p.qpos_ref[:K]
    Rg = p.trajectory.ground.rotation
    dp = (tr.qpos[:, a:a + 3] - ref[:, a:a + 3]) @ Rg  # in OpenSim's ground axes (x forward, y up, z right)
    dq = np.einsum("ij,ij->i", tr.qpos[:, a + 3:a + 7], ref[:, a + 3:a + 7])
    turn = np.degrees(2 * np.arccos(np.clip(np.abs(dq), 0.0, 1.0)))
    tcols = p.trajectory.report["mapping"]["root_translation"]
    bw = float(sum(m.body_mass) * np.linalg.norm(m.opt.gravity))
    warnings = list(p.warnings)
    out = {
        "model": cfg.model, "mot": cfg.mot, "bvh": cfg.bvh, "retarget": p.retarget,
        "grf": cfg.grf, "grf_loads": cfg.grf_loads,
        "residuals": cfg.residuals.value, "residuals_applied": cfg.residuals is ResidualMode.ON,
        "contact_model": cfg.contacts.value,
        "contact_points": (None if cfg.contacts is not ContactModel.POINTS else
                           {"what": "analysis mode: contacts computed by the law, as Fluit et al. 2014 (points on "
                                    "the feet, active within a height band and below a speed relative to the floor, "
                                    "friction pyramids; planned = applied)",
                            **{k: getattr(PointContacts(), k) for k in ("height", "speed", "friction", "edges",
                                                                          "ramp")},
                            "capacity_bw": cfg.contact_capacity_bw,
                            "units": "height m, speed m/s, floor velocity m/s (world), capacity body weights per "
                                     "pyramid edge",
                            "floor_velocity": list(floor_velocity(p))}),
        "mapping": p.mapping_choice, "motion": p.trajectory.report, "reference_clipped": p.clipped,
        "t_start_s": p.t0, "t_end_s": float(t[-1]), "dt": p.dt, "omega_n": cfg.omega_n,
        "controlled_joints": names, "n_muscles": p.model.nu, "body_weight_N": bw,
        "body_mass_kg": float(sum(m.body_mass)), "body_mass_scaled": cfg.body_mass_kg is not None,
        "body_mass_source": ("model" if cfg.body_mass_kg is None else
                             "plates" if cfg.body_mass_kg is BodyMass.PLATES else "given"),
        "com_adjustment": p.com_adjustment, "foot_lock": p.trajectory.report.get("foot_lock"),
        "rms_error_deg": {n: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, n in enumerate(names)},
        "max_error_deg": {n: float(np.abs(err[:, i]).max()) for i, n in enumerate(names)},
        "rms_error_cm": {c: float(100 * np.sqrt(np.mean(dp[:, i] ** 2))) for i, c in enumerate(tcols)},
        "max_error_cm": {c: float(100 * np.abs(dp[:, i]).max()) for i, c in enumerate(tcols)},
        "root_error": {"position_cm": {"rms": float(100 * np.sqrt(np.mean(np.sum(dp ** 2, axis=1)))),
                                       "max": float(100 * np.linalg.norm(dp, axis=1).max())},
                       "orientation_deg": {"rms": float(np.sqrt(np.mean(turn ** 2))), "max": float(turn.max())},
                       "axes": "OpenSim ground: x forward, y up, z right"},
        "residual": root_residual(tr, bw),
        "residual_bound_bw": cfg.residual_bound_bw, "residual_bound_shape": cfg.residual_bound_shape.value,
        "contact_smoothing": cfg.contact_smoothing,
        "lookahead_s": cfg.lookahead_s, "start_settle_periods": cfg.start_settle_periods,
        "actuators": actuators_summary(tr, cfg),
        "contact_mismatch_N": (None if res.contact_gap is None else
                               {"mean": float(np.mean(res.contact_gap)), "max": float(np.max(res.contact_gap)),
                                "rms": float(np.sqrt(np.mean(res.contact_gap ** 2))),
                                "what": "|planned - applied| total contact force per period (the law's plan against "
                                        "MuJoCo's efc_force on the same rows)"}),
        "fell": tr.fell, "fall_cause": tr.fall_cause, "walk_feedback": walk_feedback(tr, cfg),
        "simulated_s": float(res.time[-1]), "wall_s": res.wall,
        "real_time_factor": float(res.time[-1]) / res.wall if res.wall > 0 else None,
        "load_s": p.load_s, "compile_load_s": tr.compile_s,
    }
    out["contacts"] = {s: {"max_vertical_N": float(tr.contact_force[:, i, 2].max()),
                           "fraction_loaded": float(np.mean(tr.contact_force[:, i, 2] > 20.0))}
                       for i, s in enumerate(SIDES)}
    if p.loads is not None:
        f, pt, tq, inside = plates_at(p.loads, t)
        fwd, up = Rg[:, 0], Rg[:, 1]
        g = grf_comparison(tr.contact_force.transpose(1, 0, 2)[:, inside], f[:, inside], bw, fwd, up)
        out["grf"] = {**g, "assignment": p.loads.report, "frames_compared_over": [float(t[inside][0]),
                                                                                  float(t[inside][-1])]
                      if inside.any() else None}
        tt = p.t0 + p.dt * np.arange(p.n + 1)
        tt = tt[(tt >= p.loads.time[0]) & (tt <= p.loads.time[-1])]
        if tt.size:
            fr, ptr, tqr, _ = plates_at(p.loads, tt)
            qv, qa = p.trajectory.rates_at(tt)
            k = np.rint((tt - p.t0) / p.dt).astype(int)
            F, M = reference_residual(p, tt, p.qpos_ref[k], qv, qa, fr, ptr, tqr)
            rs = residual_summary(F @ Rg, M @ Rg, bw)
            rs.update({"frame": "OpenSim ground: x forward, y up, z right; moment about the root's origin",
                       "t_s": [float(tt[0]), float(tt[-1])],
                       "what": "inverse dynamics of the reference (after the filter) with the force plates on the "
                               "feet: the wrench the root would need (OpenSim's inverse-dynamics residual)",
                       "plate_body_weight_N": float(np.mean(fr[..., 2].sum(axis=0)))})
            out["residual_reference"] = rs
            out["_residual_reference_series"] = (tt, F, M)
    missed = [f"{n} tracked to {v:.3g} deg RMS (> {TRACKING_MISS_DEG:g})"
              for n, v in out["rms_error_deg"].items() if v > TRACKING_MISS_DEG]
    peak_bw = (out["residual"] or {}).get("peak_force_bw") if cfg.residuals is ResidualMode.ON else None
    if peak_bw is not None and peak_bw > RESIDUAL_MISS_BW:
        missed.append(f"the applied residual force peaks at {100 * peak_bw:.3g} % of body weight "
                      f"(> {100 * RESIDUAL_MISS_BW:g} %)")
    out["missed"] = missed
    if missed:
        warnings.append(f"the run missed its targets: {'; '.join(missed[:3])}"
                        + (f"; and {len(missed) - 3} more (summary.json 'missed')" if len(missed) > 3 else ""))
    if tr.fell is not None:
        warnings.append(f"fell at t={tr.fell:.4g} s: {tr.fall_cause}")
    out["warnings"] = warnings
    return out


def actuators_summary(tr: TrackRun, cfg: ModelTrackConfig) -> dict:
    """``summary["actuators"]``: the residual and reserve actuator set (``--actuators``), their optimal forces,
    and each reserve torque's peak ``max |tau|`` and RMS [N m] per controlled joint (what CMC's users read:
    a reserve past a few N m is a torque the muscles could not give)."""
    res = tr.result
    g = ground_params(cfg, tr.prepared)  # make_loop's
    fopt = residual_optimal(g, tr.prepared.mj)
    names = tr.prepared.model.dof_names  # the keys, per DOF
    t_opt = reserve_optimal(g, names, res.joint_names)
    out = {"set": cfg.actuators.value, "reserves_Nm": cfg.reserves_nm,
           "residual_optimal": {"FX_N": float(fopt[0]), "FY_N": float(fopt[1]), "FZ_N": float(fopt[2]),
                                "MX_Nm": float(fopt[3]), "MY_Nm": float(fopt[4]), "MZ_Nm": float(fopt[5]),
                                "axes": "MuJoCo world (the free root's translational DOFs); z along gravity"},
           "reserve_optimal_Nm": {n: float(t_opt[i]) for i, n in enumerate(names) if t_opt[i] > 0},
           "reserve_Nm": None}
    if res.reserve is not None:
        R = res.reserve
        out["reserve_Nm"] = {n: {"peak": float(np.abs(R[:, i]).max()), "rms": float(np.sqrt(np.mean(R[:, i] ** 2)))}
                             for i, n in enumerate(names) if t_opt[i] > 0}
    return out


def root_wrench_world(tr: TrackRun) -> tuple[np.ndarray, np.ndarray]:
    """The law's root wrench per period (``LoopResult.root_wrench``: ``ON`` applied, ``OFF`` what the contacts
    could not give) as force [N] and moment [N m] ``(K, 3)`` in the world frame (the moment from the root's
    frame, where a free joint's rotational entries are)."""
    res = tr.result
    if res.root_wrench is None:
        K = len(res)
        return np.zeros((K, 3)), np.zeros((K, 3))
    from scipy.spatial.transform import Rotation

    q = res.root_q[:, 3:7]
    R = Rotation.from_quat(np.column_stack([q[:, 1:], q[:, :1]])).as_matrix()
    return res.root_wrench[:, :3].copy(), np.einsum("kij,kj->ki", R, res.root_wrench[:, 3:])


def root_residual(tr: TrackRun, bw: float) -> dict:
    """``summary.json``'s ``residual``: :func:`limbctl.metrics.residual_summary` of the law's root wrench,
    along OpenSim's ground axes (x forward, y up, z right)."""
    F, M = root_wrench_world(tr)
    Rg = tr.prepared.trajectory.ground.rotation
    out = residual_summary(F @ Rg, M @ Rg, bw)
    out["frame"] = "OpenSim ground: x forward, y up, z right; moment about the root's origin"
    out["applied"] = tr.result.root_wrench is not None and tr.result.meta.get("residuals") == "on"
    out["what"] = ("the residual wrench the law applied on the root" if out["applied"] else
                   "the root wrench the contacts could not give (--residuals off: not applied)")
    return out


def _coordinate_rows(tr: TrackRun) -> tuple:
    p, res, m = tr.prepared, tr.result, tr.prepared.mj
    K = res.time.size
    names = list(p.model.dof_names)
    q, qr = np.degrees(res.position), np.degrees(res.q_ref)
    free = free_joint(m)
    a = m.jnt_qposadr[free]
    Rg = p.trajectory.ground.rotation
    pos, pos_r = tr.qpos[:, a:a + 3] @ Rg * 100, p.qpos_ref[:K, a:a + 3] @ Rg * 100
    tcols = p.trajectory.report["mapping"]["root_translation"]
    return (names + list(tcols), np.column_stack([q, pos]), np.column_stack([qr, pos_r]),
            ["deg"] * len(names) + ["cm"] * 3)


def plot(tr: TrackRun, summary: dict, out: OutputSet) -> None:
    """``tracking.png``, ``activations.png``, and with ``--grf`` ``grf.png`` and ``residuals.png``."""
    from limbctl import plotting
    from limbctl.plotting import ground as fig

    p, res = tr.prepared, tr.result
    t = p.t0 + res.time
    names, q, qr, units = _coordinate_rows(tr)
    plotting.save_figure(fig.coordinates_figure(t, names, q, qr, units, tr.fell), out, "tracking.png")
    plotting.save_figure(fig.activation_heatmap(t, list(res.muscle_names), res.activation), out, "activations.png")
    Rg = p.trajectory.ground.rotation
    F, M = root_wrench_world(tr)
    title = "applied by the law" if summary["residual"]["applied"] else "the contacts could not give (not applied)"
    plotting.save_figure(fig.residuals_figure(t, F @ Rg, M @ Rg, summary["body_weight_N"], title=title,
                                              reference=summary.get("_residual_reference_series"), frame=Rg),
                         out, "residuals.png")
    if p.loads is not None:
        plotting.save_figure(fig.grf_figure(t, tr.contact_force.transpose(1, 0, 2), p.loads.time, p.loads.force,
                                            Rg[:, 0], Rg[:, 1]), out, "grf.png")


def frames(tr: TrackRun, fps: int) -> np.ndarray:
    """Row indices of the record sampled at ``fps``."""
    t = tr.result.time
    tf = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    return np.minimum(np.rint(tf / tr.prepared.dt).astype(int), t.size - 1)


def write_outputs(tr: TrackRun, summary: dict, cfg: ModelTrackConfig, out: OutputSet, video: bool = True,
                  log=print, progress: bool = False) -> None:
    """``joints.npz``, ``activations.sto``, ``muscle_forces.sto``, the figures, ``motion.mp4`` (the
    reference as a ghost beside the model) and ``summary.json``."""
    from limbctl.io.storage import write_storage

    p, res = tr.prepared, tr.result
    t = p.t0 + res.time
    K = t.size
    series = summary.pop("_residual_reference_series", None)
    arrays = {"time": t, "joint_names": np.array(res.joint_names), "q": res.position, "q_ref": res.q_ref,
              "qd": res.qd, "excitation": res.excitation, "activation": res.activation, "muscle_force": res.force,
              "muscle_names": np.array(res.muscle_names), "contact_force": tr.contact_force,
              "contact_sides": np.array(SIDES), "qpos_all": tr.qpos, "qpos_ref_all": p.qpos_ref[:K],
              "qpos_names": np.array([p.mj.joint(j).name for j in range(p.mj.njnt)]),
              "qpos_adr": np.asarray(p.mj.jnt_qposadr),
              "residual": np.column_stack(root_wrench_world(tr)),
              "residual_applied": np.array(bool(summary["residual"]["applied"]))}
    for name in ("contact_force", "contact_force_applied", "contact_gap", "root_q", "root_q_ref", "contact_rows", "reserve"):
        v = getattr(res, name)
        if v is not None:
            arrays[f"law_{name}"] = v
    if series is not None:
        arrays.update({"residual_reference_time": series[0], "residual_reference_force": series[1],
                       "residual_reference_moment": series[2]})
    with open(out.path("joints.npz"), "wb") as fh:
        np.savez_compressed(fh, **arrays)
    names = list(res.muscle_names)
    keep = np.concatenate([[True], np.diff(t) > 0])
    write_storage(out, "activations.sto", "activations", t[keep], names, res.activation[keep],
                  comments=["Muscle activations [-] of limbctl track"])
    write_storage(out, "muscle_forces.sto", "muscle_forces", t[keep], names, res.force[keep],
                  comments=["Muscle forces [N] of limbctl track"])
    summary["_residual_reference_series"] = series
    plot(tr, summary, out)
    summary.pop("_residual_reference_series", None)
    summary["video"] = None
    if video:
        from limbctl.io import video as vid

        if vid.renders_or_says(log):
            pick = frames(tr, cfg.fps)
            ghost = vid.Ghost(qpos=p.qpos_ref[:K][pick], offset_m=GHOST_OFFSET_M, alpha=0.3)
            summary["video"] = vid.write_video(out, "motion", p.mj, tr.qpos[pick], cfg.fps, camera=None,
                                               ghost=ghost, progress=progress)
    out.write_text("summary.json", json_text(summary))


def summary_table(summary: dict) -> str:
    """A short human-readable table of a run."""
    rms = summary["rms_error_deg"]
    worst = max(rms, key=rms.get)
    cm = summary["rms_error_cm"]
    rows = [("model / motion", f"{summary['model']} / {summary['mot'] or summary['bvh']}"),
            ("mapping", summary["mapping"]),
            ("tracked", f"{summary['t_start_s']:.4g}-{summary['t_end_s']:.4g} s"
                        + ("" if summary["fell"] is None else f" (fell at {summary['fell']:.4g} s)")),
            ("worst RMS joint error", f"{rms[worst]:.3g} deg ({worst})"),
            ("pelvis translation RMS", ", ".join(f"{k} {v:.3g} cm" for k, v in cm.items())),
            ("root orientation RMS", f"{summary['root_error']['orientation_deg']['rms']:.3g} deg")]
    g = summary.get("grf")
    if g:
        rows.append(("vertical GRF RMS", ", ".join(
            f"{s} {g[s]['vertical']['rms_N']:.3g} N" if g[s]["vertical"]["rms_N"] is not None else f"{s} -"
            for s in SIDES)))
    r = summary.get("residual_reference")
    if r:
        mean = r["force_N"]["mean"]
        rows.append(("reference ID residual", "mean F " + ", ".join(f"{k} {v:.3g}" for k, v in mean.items())
                     + f" N; peak |F| {100 * r['peak_force_bw']:.3g} % BW"))
    res = summary.get("residual")
    if res:
        rows.append((f"residual ({'applied' if res['applied'] else 'not applied'})",
                     "mean F " + ", ".join(f"{k} {v:.3g}" for k, v in res["force_N"]["mean"].items())
                     + f" N; peak |F| {100 * res['peak_force_bw']:.3g} % BW"))
    act = (summary.get("actuators") or {}).get("reserve_Nm")
    if act:
        top = max(act, key=lambda n: act[n]["peak"])
        rows.append((f"reserves ({summary['actuators']['set']})",
                     f"largest {top} peak {act[top]['peak']:.3g} N m, RMS {act[top]['rms']:.3g} N m"))
    cm_ = summary.get("contact_mismatch_N")
    if cm_:
        rows.append(("contact mismatch", f"mean {cm_['mean']:.3g} N, max {cm_['max']:.3g} N"))
    rows += [("real-time factor", factor_text(summary["real_time_factor"])),
             ("video", summary.get("video") or "not written")]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)
