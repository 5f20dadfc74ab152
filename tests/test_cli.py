"""The command line: outputs of `reproduce`, and one-line errors that leave nothing behind."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from limbctl.cli import main

CSV_COLUMNS = ["t_s", "q_deg", "qdot_deg_s", "target_deg", "excitation_flexor", "excitation_extensor",
               "activation_flexor", "activation_extensor", "force_flexor_N", "force_extensor_N", "saturated"]
SUMMARY_KEYS = {"final_deg", "rise_time_s", "settling_time_s", "overshoot_deg", "peak_excitation_flexor",
                "peak_excitation_extensor", "steady_excitation_flexor", "steady_excitation_extensor",
                "saturated_fraction", "gains", "plane"}


def test_reproduce_writes_the_output_set(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), "--quiet"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["elbow_extension.csv", "elbow_extension.npz", "fig1_position.png",
                     "fig2_excitations.png", "summary.json", ]
    with open(out / "elbow_extension.csv") as fh:
        header = next(csv.reader(fh))
    assert header == CSV_COLUMNS
    data = np.loadtxt(out / "elbow_extension.csv", delimiter=",", skiprows=1)
    assert data.shape == (1001, len(CSV_COLUMNS))  # 1 s at 1 ms, both ends
    summary = json.loads((out / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["final_deg"] == pytest.approx(41.0, abs=0.01)  # holds the target to 0.01 deg
    npz = np.load(out / "elbow_extension.npz")
    # CSV and NPZ hold the same run (CSV rounds to 9 significant digits)
    np.testing.assert_allclose(np.degrees(npz["q"][:, 0]), data[:, 1], rtol=1e-8)
    assert (out / "fig1_position.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capsys.readouterr().out == ""


def test_simulate_prints_summary_table(tmp_path, capsys):
    assert main(["simulate", "--start-deg", "30", "--target-deg", "60", "--gravity", "vertical",
                 "--kp", "300", "--kd", "30", "--ki", "1000", "--duration", "0.5", "--out", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "final angle" in text and "vertical" in text
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["gains"]["kp"] == 300.0


BAD = [
    (["simulate", "--start-deg", "200", "--target-deg", "41"], "start_deg must be within [0, 150] deg"),
    (["simulate", "--start-deg", "97", "--target-deg", "-5"], "target_deg must be within [0, 150] deg"),
    (["reproduce", "--dt", "0"], "argument --dt: must be > 0"),
    (["reproduce", "--dt", "-0.001"], "argument --dt: must be > 0"),
    (["reproduce", "--duration", "0"], "argument --duration: must be > 0"),
    (["reproduce", "--duration", "nan"], "argument --duration: must be finite"),
    (["simulate", "--start-deg", "inf", "--target-deg", "41"], "argument --start-deg: must be finite"),
    (["reproduce", "--gravity", "sideways"], "invalid choice 'sideways' (choose from horizontal, vertical)"),
    (["reproduce", "--allocation", "magic"], "invalid choice 'magic' (choose from select, pinv)"),
    (["reproduce", "--curves", "hill"], "invalid choice 'hill' (choose from thelen, degroote)"),
    (["reproduce", "--dt", "0.01", "--duration", "0.001"], "--dt must be <= --duration"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--kp", "10"], "--kp, --kd and --ki must be given together"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--kp", "1", "--kd", "1", "--ki", "5"], "kd*kp > ki"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--stiffness", "-5"], "--stiffness must be >= 0 N m/rad"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--cocontraction", "1.5"],
     "--cocontraction must be within [0, 1]"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--perturb", "pulse:2:0.1:1"],
     "T0 must be within [0, 1) s (the run)"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--perturb", "pulse:0.5:1"], "expected pulse:T0:DURATION:TORQUE"),
    (["simulate", "--start-deg", "97", "--target-deg", "41", "--duration-move", "0"], "argument --duration-move: must be > 0"),
]


def _exit_code(argv):
    """``main``'s exit code, whether argparse exits or ``main`` returns."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("argv,message", BAD, ids=[" ".join(a[1:3]) for a, _ in BAD])
def test_bad_input_one_line_no_output(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert _exit_code(argv + ["--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_simulate_velocity_impedance_perturbation(tmp_path):
    assert main(["simulate", "--start-deg", "97", "--target-deg", "41", "--duration", "1.5", "--duration-move", "0.4",
                 "--cocontraction", "0.1", "--perturb", "pulse:0.8:0.05:1", "--out", str(tmp_path), "--quiet"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert {"bursts", "rms_tracking_error_deg", "stiffness_at_hold_N_m_rad", "perturbation"} <= set(s)
    assert s["perturbation"]["max_deviation_deg"] > 0 and s["perturbation"]["recovery_time_s"] > 0
    assert s["cocontraction"] == 0.1
    assert s["linearization"] == "measured"


def test_simulate_planned_linearization_lets_cocontraction_resist_a_pulse(tmp_path):
    # the same held pose and pulse under both inversions: with the muscles inverted along the plan,
    # their short-range stiffness at co-contraction 0.3 resists the pulse (measured 0.12 -> 0.07 deg)
    dev = {}
    for lin in ("measured", "planned"):
        out = tmp_path / lin
        assert main(["simulate", "--start-deg", "41", "--target-deg", "41", "--duration", "0.6", "--inertia",
                     "parallel-axis", "--short-range-stiffness", "23.4", "--cocontraction", "0.3", "--perturb",
                     "pulse:0.2:0.02:0.5", "--linearization", lin, "--out", str(out), "--quiet"]) == 0
        s = json.loads((out / "summary.json").read_text())
        assert s["linearization"] == lin
        dev[lin] = s["perturbation"]["max_deviation_deg"]
    assert dev["planned"] < 0.7 * dev["measured"], dev


def test_unwritable_output_dir(tmp_path, capsys):
    blocker = tmp_path / "file.txt"
    blocker.write_text("not a directory")
    assert _exit_code(["reproduce", "--out", str(blocker / "sub"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out: cannot write to directory" in err


def test_console_entry_point_help_lists_units():
    # the installed module runs as a program; --help names units for the flags
    r = subprocess.run([sys.executable, "-m", "limbctl.cli", "simulate", "--help"],
                       capture_output=True, text=True, check=True)
    for unit in ("[deg]", "[s]", "[rad/s]", "[1/s^2]", "[1/s]", "[1/s^3]"):
        assert unit in r.stdout


def test_animate_with_a_push_and_no_video(tmp_path):
    assert main(["animate", "--motion", "wave", "--duration", "1.5", "--perturb", "push:hand_r:1.0:0.05:0,20,0",
                 "--no-video", "--out", str(tmp_path), "--quiet"]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["excitations.png", "joints.npz", "motion.bvh", "summary.json", "tracking.png"]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["n_dof"] == 25 and "perturbation" in s


@pytest.mark.parametrize("text,message", [
    ('[[pose]]\nmove = 1\njoints = { knee = 10 }\n', "bad.toml: pose[0].joints.knee: unknown joint; allowed:"),
    ('[[pose]]\nmove = 1\njoints = { elbow_flex_r = 400 }\n', "bad.toml: pose[0].joints.elbow_flex_r must be a number within [-5, 145] deg"),
    ('[[pose]]\nmove = -1\n', "bad.toml: pose[0].move must be a number > 0 s"),
    ('[[pose]\n', "bad.toml: malformed TOML"),
])
def test_animate_bad_motion_file(tmp_path, capsys, text, message):
    motion = tmp_path / "bad.toml"
    motion.write_text(text)
    out = tmp_path / "out"
    assert _exit_code(["animate", "--motion", str(motion), "--no-video", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()  # nothing written, not even the directory
