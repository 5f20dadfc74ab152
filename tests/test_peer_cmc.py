"""The OpenSim CMC peer (limbctl.peers.opensim_cmc): setup rewriting, OpenSim's result files, and CMC
itself on a two-muscle pendulum built here (OpenSim's Gait2392 pipeline is not shipped; the bench's
``--cmc`` runs it)."""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.peers import opensim_cmc as oc


def _sto(path: Path, labels, rows, name="PositionErrors", in_degrees=False):
    head = [name, "version=1", f"nRows={len(rows)}", f"nColumns={len(labels)}",
            f"inDegrees={'yes' if in_degrees else 'no'}", "endheader", "\t".join(labels)]
    path.write_text("\n".join(head + ["\t".join(f"{v:.10f}" for v in r) for r in rows]) + "\n")


def test_figures_rms_per_coordinate_in_degrees_and_cm(tmp_path):
    t = np.linspace(0.5, 1.0, 51)
    # an error of +-a alternating has RMS a exactly; a sine over whole periods has RMS amplitude/sqrt(2)
    alt = 0.01 * np.where(np.arange(t.size) % 2 == 0, 1.0, -1.0)
    sine = 0.02 * np.sin(2 * np.pi * 2.0 * (t - 0.5))
    _sto(tmp_path / "x_pErr.sto", ["time", "knee_angle_r", "pelvis_tx"], np.column_stack([t, alt, sine]))
    force = np.column_stack([t] + [np.full(t.size, v) for v in (1.0, -2.0, 3.0, 0.5, -0.5, 4.0)])
    force[10, 1] = 9.0  # one peak in FX
    _sto(tmp_path / "x_Actuation_force.sto", ["time", *oc.RESIDUALS], force, name="Actuation")
    f = oc.figures(tmp_path / "x_pErr.sto", tmp_path / "x_Actuation_force.sto", {"pelvis_tx"})
    # 51 rows: the alternating error is exactly 0.01 rad RMS; the sine's 51 samples over 1 period + 1
    # repeat the first (0), so its mean square is 50/51 of A^2/2: the 2 % is that sample, not a tolerance
    assert f.rms_error_deg["knee_angle_r"] == pytest.approx(math.degrees(0.01), rel=1e-9)
    assert f.rms_error_cm["pelvis_tx"] == pytest.approx(100 * 0.02 * math.sqrt(0.5 * 50 / 51), rel=1e-6)
    assert f.residual_peak["FX"] == pytest.approx(9.0, rel=1e-12)
    assert f.residual_mean["FX"] == pytest.approx((50 * 1.0 + 9.0) / 51, rel=1e-9)
    assert f.residual_mean["MZ"] == pytest.approx(4.0, rel=1e-12)
    assert f.window_s == (0.5, 1.0)
    res = f.residual()  # issue 19's summary.json shape
    assert res["force_N"]["mean"]["y"] == pytest.approx(-2.0, rel=1e-12)
    assert res["moment_Nm"]["peak"]["z"] == pytest.approx(4.0, rel=1e-12)
    w = oc.figures(tmp_path / "x_pErr.sto", None, {"pelvis_tx"}, window=(0.5, 0.75))
    assert w.window_s == pytest.approx((0.5, 0.75), abs=1e-12)
    with pytest.raises(LimbctlError, match="no rows"):
        oc.figures(tmp_path / "x_pErr.sto", None, set(), window=(3.0, 4.0))


def test_avg_residuals_file(tmp_path):
    p = tmp_path / "avg.txt"
    p.write_text("Average Residuals:\n\nFX average = -2.30108\nFY average = 0.809614\nMZ average = -2.36182\n")
    assert oc.read_avg_residuals(p) == {"FX": -2.30108, "FY": 0.809614, "MZ": -2.36182}


def _gait_like_folder(root: Path) -> Path:
    """A folder laid out as opensim-models' Pipelines/Gait2392_Simbody (stub files, real setup shape)."""
    (root / "OutputReference" / "ResultsCMC").mkdir(parents=True)
    (root / "OutputReference" / "subject01_simbody_adjusted.osim").write_text("<OpenSimDocument/>")
    for name in ("gait2392_CMC_Actuators.xml", "gait2392_CMC_Tasks.xml", "gait2392_CMC_ControlConstraints.xml",
                 "subject01_walk1_grf.mot"):
        (root / name).write_text("stub")
    # the first rows of opensim-models' RRA kinematics: degrees, under OpenSim 3's "inDegrees=no"
    _sto(root / "subject01_walk1_RRA_Kinematics_q.sto", ["time", "pelvis_tilt", "pelvis_tx", "hip_flexion_r", "knee_angle_r"],
         [[0.5, 4.52639516, 0.58892929, 18.96364647, -17.99348041],
          [0.501, 4.52348130, 0.58886253, 18.92708378, -17.61344052]], name="Coordinates")
    (root / "subject01_walk1_grf.xml").write_text(
        "<OpenSimDocument><ExternalLoads><datafile> subject01_walk1_grf.mot </datafile></ExternalLoads>"
        "</OpenSimDocument>")
    (root / "subject01_Setup_CMC.xml").write_text(
        "<OpenSimDocument><CMCTool name='subject01_walk1'>"
        "<model_file> subject01_simbody_adjusted.osim </model_file>"
        "<force_set_files> gait2392_CMC_Actuators.xml </force_set_files>"
        "<results_directory> ./ResultsCMC </results_directory>"
        "<initial_time> 0.5 </initial_time><final_time> 2.0 </final_time>"
        "<external_loads_file> subject01_walk1_grf.xml </external_loads_file>"
        "<desired_points_file>  </desired_points_file>"
        "<desired_kinematics_file> ResultsRRA/subject01_walk1_RRA_Kinematics_q.sto </desired_kinematics_file>"
        "<task_set_file> gait2392_CMC_Tasks.xml </task_set_file>"
        "<constraints_file> gait2392_CMC_ControlConstraints.xml </constraints_file>"
        "<cmc_time_window> 0.01 </cmc_time_window>"
        "</CMCTool></OpenSimDocument>")
    return root


def test_prepare_rewrites_only_paths_times_and_results(tmp_path):
    p = oc.gait2392(_gait_like_folder(tmp_path / "Gait2392_Simbody"))
    setup = oc.prepare(p, tmp_path / "work", t0=0.6, t1=0.7)
    tool = ET.parse(setup).getroot().find("CMCTool")
    got = {e.tag: (e.text or "").strip() for e in tool}
    assert got["model_file"] == "subject01_simbody_adjusted.osim"
    assert got["desired_kinematics_file"] == "subject01_walk1_RRA_Kinematics_q.sto"  # from where RRA leaves it
    assert got["results_directory"] == "results"
    assert (float(got["initial_time"]), float(got["final_time"])) == (0.6, 0.7)
    assert got["cmc_time_window"] == "0.01"  # OpenSim's settings pass through unchanged
    assert got["desired_points_file"] == ""
    for f in ("subject01_simbody_adjusted.osim", "gait2392_CMC_Actuators.xml", "gait2392_CMC_Tasks.xml",
              "gait2392_CMC_ControlConstraints.xml", "subject01_walk1_grf.xml", "subject01_walk1_grf.mot",
              "subject01_walk1_RRA_Kinematics_q.sto"):
        assert (tmp_path / "work" / f).is_file(), f
    assert p.kinematics_in_degrees
    _, data, in_deg = oc.read_storage(tmp_path / "work" / "subject01_walk1_RRA_Kinematics_q.sto")
    assert in_deg and data[0, 3] == pytest.approx(18.96364647, abs=1e-8)  # the header fixed, the data untouched
    _, _, orig = oc.read_storage(tmp_path / "Gait2392_Simbody" / "subject01_walk1_RRA_Kinematics_q.sto")
    assert not orig  # the pipeline's own file is left as it is
    loads = ET.parse(tmp_path / "work" / "subject01_walk1_grf.xml").getroot()
    assert loads.find(".//datafile").text == "subject01_walk1_grf.mot"
    assert p.reference == tmp_path / "Gait2392_Simbody" / "OutputReference" / "ResultsCMC"


def test_missing_pipeline_files_name_the_file(tmp_path):
    with pytest.raises(LimbctlError, match="not a folder"):
        oc.gait2392(tmp_path / "nowhere")
    root = _gait_like_folder(tmp_path / "g")
    (root / "OutputReference" / "subject01_simbody_adjusted.osim").unlink()
    with pytest.raises(LimbctlError, match="subject01_simbody_adjusted.osim"):
        oc.gait2392(root)
    root = _gait_like_folder(tmp_path / "h")
    (root / "gait2392_CMC_Tasks.xml").unlink()
    with pytest.raises(LimbctlError, match="gait2392_CMC_Tasks.xml"):
        oc.prepare(oc.gait2392(root), tmp_path / "w")


# --- CMC itself, on a pendulum ------------------------------------------------------------------------

TASKS = """<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="20302"><rdCMC_TaskSet name="pendulum"><objects>
<rdCMC_Joint name="swing"><on> true </on><weight> 1 1 1 </weight><active> true false false </active>
<kp> 100 1 1 </kp><kv> 20 1 1 </kv><ka> 1 1 1 </ka><coordinate> swing </coordinate><limit> 0 </limit>
</rdCMC_Joint></objects><groups/></rdCMC_TaskSet></OpenSimDocument>
"""

SETUP = """<?xml version="1.0" encoding="UTF-8"?>
<OpenSimDocument Version="40000"><CMCTool name="pendulum">
<model_file> pendulum.osim </model_file><replace_force_set> false </replace_force_set>
<force_set_files> reserve.xml </force_set_files><results_directory> ./ResultsCMC </results_directory>
<initial_time> 0 </initial_time><final_time> 0.1 </final_time>
<solve_for_equilibrium_for_auxiliary_states> true </solve_for_equilibrium_for_auxiliary_states>
<maximum_number_of_integrator_steps> 30000 </maximum_number_of_integrator_steps>
<maximum_integrator_step_size> 1 </maximum_integrator_step_size>
<minimum_integrator_step_size> 1e-8 </minimum_integrator_step_size>
<integrator_error_tolerance> 1e-6 </integrator_error_tolerance>
<AnalysisSet name="Analyses"><objects><Actuation name="Actuation"><on> true </on>
<step_interval> 1 </step_interval><in_degrees> true </in_degrees></Actuation></objects><groups/></AnalysisSet>
<external_loads_file>  </external_loads_file>
<desired_kinematics_file> swing.sto </desired_kinematics_file>
<task_set_file> tasks.xml </task_set_file><constraints_file>  </constraints_file>
<lowpass_cutoff_frequency> -1 </lowpass_cutoff_frequency><cmc_time_window> 0.01 </cmc_time_window>
<use_curvature_filter> false </use_curvature_filter>
<use_fast_optimization_target> true </use_fast_optimization_target>
<optimizer_algorithm> ipopt </optimizer_algorithm><optimizer_derivative_dx> 1e-4 </optimizer_derivative_dx>
<optimizer_convergence_criterion> 1e-5 </optimizer_convergence_criterion>
<optimizer_max_iterations> 2000 </optimizer_max_iterations><optimizer_print_level> 0 </optimizer_print_level>
<use_verbose_printing> false </use_verbose_printing>
</CMCTool></OpenSimDocument>
"""

AMP, FREQ = 0.3, 1.0
"""The pendulum's desired swing: AMP sin(2 pi FREQ t) [rad, Hz] (a gait-like joint excursion, 17 deg)."""


def _pendulum_pipeline(root: Path):
    """A 1 kg pendulum (pin joint ``swing``, no gravity) between two Thelen2003 muscles, a weak
    reserve, the swing to track, CMC's tasks and setup: the smallest CMC problem OpenSim solves."""
    import opensim as osim

    root.mkdir(parents=True, exist_ok=True)
    m = osim.Model()
    m.setName("pendulum")
    m.setGravity(osim.Vec3(0, 0, 0))
    body = osim.Body("bob", 1.0, osim.Vec3(0), osim.Inertia(0.01, 0.01, 0.01))
    joint = osim.PinJoint("pin", m.getGround(), osim.Vec3(0), osim.Vec3(0), body, osim.Vec3(0, 0.5, 0), osim.Vec3(0))
    joint.updCoordinate().setName("swing")
    m.addBody(body)
    m.addJoint(joint)
    for name, x in (("left", -0.2), ("right", 0.2)):
        mus = osim.Thelen2003Muscle(name, 300.0, 0.1, 0.12, 0.0)
        mus.addNewPathPoint(f"{name}_origin", m.getGround(), osim.Vec3(x, -0.1, 0))
        mus.addNewPathPoint(f"{name}_insertion", body, osim.Vec3(0, 0.3, 0))
        m.addForce(mus)
    m.finalizeConnections()
    m.printToXML(str(root / "pendulum.osim"))
    reserve = osim.CoordinateActuator("swing")
    reserve.setName("swing_reserve")
    reserve.setOptimalForce(1.0)
    reserve.setMinControl(-100.0)
    reserve.setMaxControl(100.0)
    fs = osim.ForceSet()
    fs.cloneAndAppend(reserve)
    fs.printToXML(str(root / "reserve.xml"))
    t = np.arange(0.0, 0.5 + 1e-9, 1e-3)
    _sto(root / "swing.sto", ["time", "swing"], np.column_stack([t, AMP * np.sin(2 * np.pi * FREQ * t)]),
         name="Coordinates")
    (root / "tasks.xml").write_text(TASKS)
    (root / "setup.xml").write_text(SETUP)
    return oc.CMCPipeline(setup=root / "setup.xml")


def test_cmc_tracks_a_pendulum_and_is_timed(tmp_path):
    pytest.importorskip("opensim")
    p = _pendulum_pipeline(tmp_path / "pendulum")
    run = oc.run_cmc(p, keep=tmp_path / "run")
    assert run.ok
    assert run.t0 == pytest.approx(0.0, abs=1e-12)  # the setup's initial time
    # CMC stops at its last whole 10 ms window: 0.1 s, or one window short of it
    assert 0.09 - 1e-9 <= run.t1 <= 0.1 + 1e-9
    assert run.wall_s > 0 and run.cpu_s > 0 and math.isfinite(run.real_time_factor)
    err = run.figures.rms_error_deg["swing"]
    # CMC's PD (kp 100, kv 20) plus its optimizer meeting the desired acceleration within each 10 ms
    # window: measured 0.0008 deg RMS (OpenSim 4.6, IPOPT); 0.05 deg leaves 60x for other builds of
    # IPOPT, while a failed optimizer or the wrong coordinate drifts by degrees over the 17 deg swing
    assert math.isfinite(err) and err < 0.05
    assert run.figures.rms_error_cm == {}
    assert (tmp_path / "run" / "results" / "pendulum_pErr.sto").is_file()


def test_floor_integrates_the_same_span(tmp_path):
    pytest.importorskip("opensim")
    p = _pendulum_pipeline(tmp_path / "pendulum")
    f = oc.forward_floor(p, duration=0.05)
    assert f.simulated_s == pytest.approx(0.05, rel=1e-12)
    assert f.steps >= 1 and f.wall_s > 0


def test_bench_row_and_its_check(tmp_path):
    pytest.importorskip("opensim")
    from limbctl.bench import suite

    out = suite.case_cmc(_pendulum_pipeline(tmp_path / "pendulum"), log=lambda *_: None)
    cmc, floor = out["rows"]
    assert cmc["case"] == "OpenSim CMC, gait2392 walk" and floor["kind"] == suite.PeerKind.FLOOR.value
    assert cmc["real_time_factor"] == pytest.approx(cmc["simulated_s"] / cmc["wall_s"], rel=1e-12)
    assert floor["simulated_s"] == pytest.approx(suite.CMC_FLOOR_SPAN_S, rel=1e-12)
    assert out["comparison"] is None  # no reference results for the pendulum
    suite.check_tracking([cmc])
    assert cmc["tracks"]
    assert "OpenSim CMC, gait2392 walk" in "\n".join(suite.cmc_lines(out))
    bad = {**cmc, "checks": [{**cmc["checks"][0], "value": suite.CMC_LEG_RMS_LIMIT_DEG + 0.1}]}
    with pytest.raises(suite.PeerDoesNotTrack, match="worst leg coordinate"):
        suite.check_tracking([bad])


def test_bench_cmc_flag_refuses_a_folder_without_the_pipeline(tmp_path, capsys):
    from limbctl.cli import main

    (tmp_path / "empty").mkdir()
    json_out = tmp_path / "bench.json"
    assert main(["bench", "--cmc", str(tmp_path / "empty"), "--json", str(json_out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "subject01_Setup_CMC.xml" in err[0] and "Gait2392_Simbody" in err[0]
    assert not json_out.exists()


def test_radians_header_over_degrees_is_detected(tmp_path):
    rows = [[0.0, 0.08, 0.5, 0.33], [0.01, 0.09, 0.5, -0.31]]  # radians: a hip at 0.33 rad
    _sto(tmp_path / "rad.sto", ["time", "pelvis_tilt", "pelvis_tx", "hip_flexion_r"], rows, name="Coordinates")
    assert not oc._header_says_radians_but_holds_degrees(tmp_path / "rad.sto")
    _sto(tmp_path / "deg.sto", ["time", "pelvis_tilt", "pelvis_tx", "hip_flexion_r"],
         [[0.0, 4.5, 0.5, 18.9], [0.01, 4.5, 0.5, 18.8]], name="Coordinates")
    assert oc._header_says_radians_but_holds_degrees(tmp_path / "deg.sto")
    _sto(tmp_path / "yes.sto", ["time", "hip_flexion_r"], [[0.0, 18.9]], name="Coordinates", in_degrees=True)
    assert not oc._header_says_radians_but_holds_degrees(tmp_path / "yes.sto")
