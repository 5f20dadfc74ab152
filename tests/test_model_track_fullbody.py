"""myo:fullbody on OpenSim's example walk (issue 19, items 5 and 7): the trunk carried from Gait2392's back
joint onto MyoSuite's lumbar chain, the arms held at the model's neutral pose by muscles and reserves."""

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from gait_trial import GRF, IK, LOADS, MISSING

pytestmark = pytest.mark.skipif(not IK.is_file(), reason=MISSING)


@pytest.fixture(scope="module")
def fullbody():
    from limbctl.plants.mujoco_model import load_mjmodel

    return load_mjmodel("myo:fullbody")


def test_back_joint_turns_the_torso_by_the_files_angles(fullbody):
    """Gait2392's back joint turns its torso from the pelvis by body-fixed Z-X-Y rotations (lumbar_extension,
    lumbar_bending, lumbar_rotation about the pelvis's Z, X, Y: gait2392_simbody.osim's CustomJoint "back");
    mapped by ``gait2392`` onto myo:fullbody, whose lumbar coordinates each turn a chain of five vertebral
    joints, the model's torso must turn from its pelvis by that same rotation, frame by frame of the walk."""
    from limbctl.reference.opensim.mapping import load_mapping
    from limbctl.reference.opensim.storage import read_storage
    from limbctl.reference.opensim.trajectory import RootScale, motion_trajectory

    m = fullbody
    st = read_storage(str(IK), "--mot", coordinates=True)
    tr = motion_trajectory(st, m, load_mapping("gait2392"), 0.0, RootScale.FLOOR)  # unfiltered: the file's angles
    assert {"lumbar_extension", "lumbar_bending", "lumbar_rotation"} <= set(tr.report["mapped"])
    root = next(j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE)
    pelvis, torso = int(m.jnt_bodyid[root]), m.body("torso").id
    d = mujoco.MjData(m)
    d.qpos[:] = m.qpos0
    mujoco.mj_kinematics(m, d)
    P0, T0 = d.xmat[pelvis].reshape(3, 3).copy(), d.xmat[torso].reshape(3, 3).copy()
    R = tr.ground.rotation  # OpenSim's ground (= the neutral pelvis's) axes in the world
    deg = np.pi / 180
    frames = np.arange(0, st.time.size, 5)
    err = []
    for k in frames:
        d.qpos[:] = tr.qpos[k]
        mujoco.mj_kinematics(m, d)
        P = d.xmat[pelvis].reshape(3, 3) @ P0.T
        W = d.xmat[torso].reshape(3, 3) @ T0.T
        got = P.T @ W  # the torso's turn beyond the pelvis's, in the neutral world axes
        B = Rotation.from_euler("ZXY", [st.column(c)[k] * deg for c in
                                       ("lumbar_extension", "lumbar_bending", "lumbar_rotation")]).as_matrix()
        err.append(Rotation.from_matrix(got.T @ (R @ B @ R.T)).magnitude() / deg)
    # the walk's back angles reach -20 deg extension, 8.5 deg bending, 9 deg rotation; MyoSuite's chain
    # composes its five vertebrae's turns in its own order about axes that follow the lordosis, not one Z-X-Y
    # joint's: measured 1.26 deg worst (0.71 mean, mostly about X); without the gains (sign only) 17.7 deg,
    # the lumbar held at 0 (as before the mapping listed it) 20.8 deg
    assert max(err) < 2.0, f"the torso is {max(err):.3g} deg from the back joint's rotation"


def test_arms_held_by_reserves_on_the_walk(fullbody):
    """The arms are held at the model's neutral pose (``qpos0``, their hold reference); standing on the law's
    contact points at the walk's start their muscles cannot give what the trunk's and shoulders' rows ask,
    so without reserves every period's allocation is infeasible; with ``reserves_nm`` 1 N m on the joints
    CMC's set leaves bare each period is exact and the hands and wrists stay on their hold."""
    from limbctl.control.contact_points import ContactModel
    from limbctl.control.ground import ActuatorSet
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_outputs as to

    cfg = mt.config("myo:fullbody", str(IK), grf=str(GRF), grf_loads=str(LOADS), contacts=ContactModel.POINTS,
                    actuators=ActuatorSet.CMC, lookahead_s=0.01, residual_bound_bw=0.05, contact_capacity_bw=0.5,
                    contact_smoothing=10.0, duration=0.04, reserves_nm=1.0)
    p = mt.prepare(cfg)
    names = list(p.model.controlled_names)
    held = [n for n in names if n.startswith(("elv_angle", "shoulder", "elbow", "pro_sup", "deviation", "flexion_",
                                              "cmc_", "mp_", "ip_", "mcp", "pm", "md"))]
    assert len(held) == 54  # both arms: 3 shoulder, elbow, forearm, 2 wrist, 20 thumb and finger DOFs each
    hold = p.mj.qpos0[[p.mj.jnt_qposadr[p.mj.joint(n).id] for n in held]]
    idx = [names.index(n) for n in held]
    assert np.array_equal(p.table[:, 0, idx], np.broadcast_to(hold, (p.n + 1, len(held))))  # the hold: qpos0
    tr = mt.run(cfg, p)
    s = to.summarize(tr, cfg)
    assert tr.fell is None
    # every period's allocation exact but the three after the start (rows 1-3, 2-6 ms in: the start state's
    # activations, a standing static optimization's, move only at the muscles' activation rate); without
    # reserves none is (measured: all infeasible)
    assert np.all(tr.result.status[4:] == 0) and tr.result.status[0] == 0, tr.result.status
    arms = max(s["rms_error_deg"][n] for n in held)
    assert arms < 0.2, arms  # measured 0.05 deg worst over 0.1 s; without reserves pm4_flexion is 1.3 deg off here
    rsv = s["actuators"]["reserve_Nm"]
    assert set(rsv) == set(names) and s["actuators"]["reserves_Nm"] == 1.0  # every joint has one, reported


def test_bad_reserves_exit_2_in_one_line_and_a_bad_gain_is_refused(tmp_path, capsys):
    from limbctl.cli import main
    from limbctl.errors import LimbctlError
    from limbctl.reference.opensim.mapping import load_mapping

    cases = [(["--model", "myo:legs", "--mot", str(IK), "--reserves", "-1"], ["--reserves", "off or a positive number [N m]"]),
             (["--bvh", str(IK), "--reserves", "1"], ["--reserves goes with --model"])]
    for extra, parts in cases:
        out = tmp_path / "out"
        assert main(["track", *extra, "--out", str(out), "--no-video", "--quiet"]) == 2, extra
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and all(p in err for p in parts), (extra, err)
        assert not out.exists()
    for gain in ("0", "-0.5", "true", '"x"'):
        bad = tmp_path / "gain.toml"
        bad.write_text(f'[coordinates]\nlumbar_extension = {{ joint = "flex_extension", gain = {gain} }}\n')
        with pytest.raises(LimbctlError, match="lumbar_extension: gain must be a positive number"):
            load_mapping(str(bad))


def test_the_full_bodys_analysis_defaults_add_reserves_the_plates_mass_and_no_smoothing(tmp_path):
    """``track --model myo:fullbody --mot ... --grf ...`` takes the legs' analysis configuration but for 1 N m
    reserves on the joints CMC's set leaves bare, the subject's mass from the plates and no contact smoothing
    (ANALYSIS_MODELS); the legs take none of these; a flag given wins; without --grf the mass is the model's own;
    the help names them. The plates' mass is Newton's (mean vertical ground reaction = weight): the example subject
    weighed 72.6 kg (subject01_Setup_Scale.xml). Old code: no per-model defaults (the full body ran without
    reserves, the wrists 43 deg off, at its own 84.3 kg) and no ``--mass plates``. No simulation: prepare only, on
    myo:legs."""
    pytest.importorskip("myo_sim")
    from limbctl.cli import _build_parser, main
    from limbctl.cli.track import analysis_flags, analysis_text
    from limbctl.control.ground import ResidualMode
    from limbctl.experiments import model_track as mt
    from limbctl.experiments import track_setup as ts

    def parsed(model, *extra):
        return analysis_flags(_build_parser().parse_args(["track", "--model", model, "--mot", str(IK),
                                                          "--out", "unused", *extra]))

    given, defaults, analysis = parsed("myo:fullbody", "--grf", str(GRF))
    assert analysis and given == {}
    assert defaults["reserves_nm"] == 1.0 and defaults["body_mass_kg"] is ts.BodyMass.PLATES
    assert defaults["contact_smoothing"] == 0.0
    assert defaults.pop("foot_lock").value == "off"  # --foot-lock's default resolves with them: off, residuals on
    for k, v in ts.WALK_LAW_DEFAULT[ResidualMode.ON].items():  # and the walk's law (--contact-constraint, --stance)
        assert defaults.pop(k) == v
    fields, own = ts.AnalysisDefaults.__dataclass_fields__, ("reserves_nm", "body_mass_kg", "contact_smoothing")
    assert defaults == {k: getattr(ts.ANALYSIS_MODELS["myo:fullbody"], k) for k in fields}
    assert {k: v for k, v in defaults.items() if k not in own} == {k: getattr(ts.ANALYSIS, k) for k in fields
                                                                   if k not in own}  # the legs' otherwise
    assert parsed("myo:fullbody")[1]["body_mass_kg"] is None  # no plates: the model's own
    _, legs, _ = parsed("myo:legs", "--grf", str(GRF))
    assert legs["reserves_nm"] is None and legs["body_mass_kg"] is None and legs["contact_smoothing"] == ts.ANALYSIS.contact_smoothing
    given, defaults, _ = parsed("myo:fullbody", "--grf", str(GRF), "--reserves", "off", "--mass", "model")
    assert given == {"reserves_nm": None, "body_mass_kg": None} and "reserves_nm" not in defaults
    args = _build_parser().parse_args(["track", "--model", "myo:legs", "--mot", str(IK), "--mass", "model", "--out", "x"])
    assert args.mass is ts.BodyMass.MODEL  # the Enum, no string sentinel
    assert parsed("myo:fullbody", "--grf", str(GRF), "--mass", "72.6")[0]["body_mass_kg"] == 72.6
    assert parsed("myo:fullbody", "--residuals", "off", "--grf", str(GRF))[1]["reserves_nm"] is None  # animation
    assert "; on myo:fullbody --contact-smoothing 0 --reserves 1 --mass plates" in analysis_text()
    cfg = mt.analysis_config("myo:fullbody", str(IK), grf=str(GRF))
    assert cfg.reserves_nm == 1.0 and cfg.body_mass_kg is ts.BodyMass.PLATES

    p = mt.prepare(mt.config("myo:legs", str(IK), grf=str(GRF), body_mass_kg=ts.BodyMass.PLATES, duration=0.01))
    kg = float(np.sum(p.mj.body_mass))
    # the plates' 2.5 s are not whole gait cycles: the vertical momentum's change over them is left in the mean
    # (measured 72.95 kg); 1 % of 72.6 kg bounds it (a 12 N mean: 2 x 73 kg x 0.2 m/s over 2.5 s)
    assert kg == pytest.approx(72.6, rel=0.01), kg
    # --mass plates without plates: one line, exit 2, nothing written
    out = tmp_path / "out"
    assert main(["track", "--model", "myo:legs", "--mot", str(IK), "--mass", "plates", "--out", str(out),
                 "--no-video", "--quiet"]) == 2 and not out.exists()
