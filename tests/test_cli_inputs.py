"""Bad input on the command line: one line naming the flag and the value, exit 2, nothing written.

Issue 10 section 2. Every test here failed on the code before it (a traceback, a message that
named an internal parameter, a silently ignored flag, a file written where none should be).
"""

import json
import math
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.errors import LimbctlError
from limbctl.io import OutputSet, json_text
from limbctl.reference.motion import load_motion, motion_path

SRC = Path(__file__).resolve().parents[1] / "src"
ELBOW = ["simulate", "--start-deg", "97", "--target-deg", "41"]


def _exit_code(argv):
    """``main``'s exit code, whether argparse exits or ``main`` returns."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _one_line_error(capsys, argv, *fragments):
    """Run ``argv``: exit 2, exactly one line on stderr, holding every fragment; return it."""
    assert _exit_code(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for f in fragments:
        assert f in err, err
    return err


def _strict_json(path: Path):
    """``json.loads`` that refuses NaN and infinity, as strict JSON readers do."""

    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


# --- tracebacks: --seed, --dask-scheduler ---------------------------------------------------------

@pytest.mark.parametrize("argv", [
    ["experiment", "osu2004", "--trials", "3", "--seed=-1"],
    ["bench", "--quick", "--seed=-1"],
])
def test_negative_seed_is_refused_naming_the_flag(tmp_path, capsys, argv):
    out = tmp_path / "out"
    if argv[0] == "experiment":
        argv = argv + ["--out", str(out)]
    _one_line_error(capsys, argv, "--seed", "non-negative integer", "'-1'")
    assert not out.exists()


def test_malformed_dask_address_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    _one_line_error(capsys, ["experiment", "osu2004", "--trials", "3", "--dask-scheduler", "garbage",
                             "--out", str(out)], "--dask-scheduler", "HOST:PORT", "'garbage'")
    assert not out.exists()


@pytest.mark.parametrize("argv,fragments", [
    # issue 17: --noise 1e300 ran (every excitation clipped to 0 or 1) and exited 0
    (["--noise", "1e300"], ["--noise must be within (0, 1]", "1e+300"]),
    # issue 17: with 2 trials every resample with a spread is the pair itself: a CI of zero width
    (["--trials", "2"], ["argument --trials: must be an integer >= 3", "'2'"]),
])
def test_osu2004_noise_and_trials_out_of_range_are_refused(tmp_path, capsys, argv, fragments):
    out = tmp_path / "out"
    _one_line_error(capsys, ["experiment", "osu2004", *argv, "--out", str(out), "--quiet"], *fragments)
    assert not out.exists()


def test_osu2004_paired_ci_has_width_at_the_fewest_trials():
    # the library refuses 2 trials too, and at 3 the paired bootstrap CI of a ratio is an interval
    from limbctl.experiments import osu2004
    from limbctl.sweep import Backend

    with pytest.raises(LimbctlError, match=r"--trials must be an integer >= 3 .*zero width.*got 2"):
        osu2004.config(trials=2)
    r = osu2004.run(osu2004.config(levels=(0.0, 0.1), trials=osu2004.MIN_TRIALS,
                                   linearizations=(osu2004.Linearization.PLANNED,)), Backend.SERIAL, progress=False)
    lo, hi = r["planned"]["endpoint_sd_ratio_ci95"][1]
    assert hi - lo > 1e-3 * r["planned"]["endpoint_sd_ratio"][1]  # a real spread, not rounding of one value


@pytest.mark.parametrize("argv,flag", [
    (["animate", "--motion", "{d}.toml", "--no-video"], "--motion"),
    (["track", "--bvh", "{d}.bvh", "--no-video"], "--bvh"),
    (["track", "--bvh", "{clip}", "--skeleton", "{d}.toml", "--no-video"], "--skeleton"),
    (["animate", "--model", "{d}.xml", "--motion", "myo_elbow", "--no-video"], "model file"),
])
def test_a_directory_given_as_a_file_is_called_a_directory(tmp_path, capsys, argv, flag):
    # issue 17: each read "no such file" (or "does not exist") for a directory that is there
    from test_mocap import GOOD

    clip = tmp_path / "clip.bvh"
    clip.write_text(GOOD)
    argv = [a.format(d=tmp_path / "folder", clip=clip) for a in argv]
    given = next(a for a in argv if a.startswith(str(tmp_path / "folder")))
    Path(given).mkdir()
    out = tmp_path / "out"
    _one_line_error(capsys, argv + ["--out", str(out)], f"{flag}: {given!r} is a directory, not a file")
    assert not out.exists()


# --- Ctrl-C -----------------------------------------------------------------------------------------

def _working(ready: str) -> re.Pattern:
    """``ready``'s progress bar (tqdm's ``DESC:  P%|BAR| N/TOTAL``) once it counts a step done (N >= 1): the
    child is inside its work loop, its own state, not a time waited."""
    return re.compile(re.escape(ready.encode()) + rb"[^\r\n]*?\| [1-9][0-9]*/[0-9]")


def _interrupt(argv, cwd: Path, ready: str, timeout: float = 120.0, group: bool = False):
    """Run the CLI in a subprocess, send SIGINT once ``ready``'s progress bar on its stderr has counted a step
    (:func:`_working`: it is working, past its start-up, workers included).

    ``group``: send it to the whole process group, workers included, as a terminal's Ctrl-C does.
    Returns ``(exit status, stderr)``. Bounded: the process is killed after ``timeout`` [s].
    """
    env = {**os.environ, "PYTHONPATH": str(SRC), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "limbctl.cli", *argv], cwd=cwd, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=group)
    err = b""
    working = _working(ready)
    deadline = time.monotonic() + timeout
    try:
        while not working.search(err):
            assert time.monotonic() < deadline, f"never became ready: {err.decode(errors='replace')}"
            r, _, _ = select.select([proc.stderr], [], [], 1.0)
            if r:
                chunk = os.read(proc.stderr.fileno(), 65536)
                assert chunk, f"exited before it was interrupted: {err.decode(errors='replace')}"
                err += chunk
        if group:
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL) if group else proc.kill()
            proc.wait()
    return proc.returncode, (err + rest).decode(errors="replace")


def _last_line(err: str) -> str:
    """The last line of stderr after the progress bar's carriage returns."""
    return err.rstrip().splitlines()[-1].split("\r")[-1].strip()


def test_ctrl_c_during_simulate_is_one_line_exit_130_nothing_written(tmp_path):
    out = tmp_path / "out"
    # 60 s of simulated time take several seconds: the signal lands inside the control loop
    rc, err = _interrupt(ELBOW + ["--duration", "60", "--out", str(out)], tmp_path, "simulate")
    assert rc == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert _last_line(err) == "limbctl simulate: interrupted; nothing written", err
    assert not out.exists() or not any(out.iterdir())


def test_ctrl_c_while_animate_renders_leaves_nothing(tmp_path):
    from limbctl.io import video

    ok, why = video.offscreen_gl_available()
    if not ok:
        pytest.skip(why)
    out = tmp_path / "out"
    # interrupted while rendering the video: motion.bvh and joints.npz exist only as temporary files then
    rc, err = _interrupt(["animate", "--motion", "wave", "--duration", "1.5", "--out", str(out)], tmp_path, "render")
    assert rc == 130, err
    assert "Traceback" not in err, err
    assert _last_line(err) == "limbctl animate: interrupted; nothing written", err
    assert not out.exists() or not any(out.iterdir()), sorted(p.name for p in out.iterdir())


def test_ctrl_c_during_osu2004_stops_the_workers_too(tmp_path):
    out = tmp_path / "out"
    # 300 trials x 12 runs take minutes: Ctrl-C reaches the parent and its worker processes
    t0 = time.monotonic()
    rc, err = _interrupt(["experiment", "osu2004", "--trials", "300", "--out", str(out)], tmp_path, "osu2004:",
                         group=True)
    assert rc == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err  # no worker's traceback either
    assert _last_line(err) == "limbctl experiment: interrupted; nothing written", err
    assert not out.exists() or not any(out.iterdir())
    assert time.monotonic() - t0 < 60.0  # queued trials are cancelled, not run


def test_ctrl_c_after_the_outputs_landed_says_so(tmp_path, capsys, monkeypatch):
    from limbctl.experiments import elbow_extension as ex

    def interrupted(summary):
        raise KeyboardInterrupt  # Ctrl-C while the summary is printed, after the output set landed

    monkeypatch.setattr(ex, "summary_table", interrupted)
    out = tmp_path / "out"
    try:
        rc = main(ELBOW + ["--duration", "0.05", "--out", str(out)])
    except KeyboardInterrupt:  # caught here, or pytest would stop the whole session
        pytest.fail("KeyboardInterrupt escaped main")
    assert rc == 130
    err = capsys.readouterr().err
    assert _last_line(err) == f"limbctl simulate: interrupted; {out} was written in full", err
    assert (out / "summary.json").exists()


# --- messages that named the wrong thing ------------------------------------------------------------

@pytest.mark.parametrize("argv,fragments", [
    (ELBOW + ["--wn", "1e-300"], ["argument --wn: must be within [0.001, 10000] rad/s", "'1e-300'"]),
    (["animate", "--wn", "1e-300"], ["argument --wn", "'1e-300'"]),
    (["animate", "--height", "0.01"], ["argument --height: must be within [1.2, 2.3] m", "'0.01'"]),
    (["animate", "--mass", "2000"], ["argument --mass: must be within [30, 200] kg", "'2000'"]),
    (["animate", "--fps", "0"], ["argument --fps: must be an integer within [1, 1000]", "'0'"]),
    (["animate", "--dt", "0.05"], ["--dt (0.05 s) must be <= 1/--fps (0.0333333 s)"]),
    (["animate", "--duration", "0.0004"], ["--duration (0.0004 s) must be at least one control period (--dt 0.001 s)"]),
    (["animate", "--no-video", "--perturb", "push:nobody:0.5:0.1:0,20,0"],
     ["--perturb 'push:nobody:0.5:0.1:0,20,0': unknown body 'nobody'; allowed: torso, head", "hand_r"]),
    # issue 17: the pelvis is welded to the world; a push on it was accepted and did nothing
    (["animate", "--no-video", "--perturb", "push:pelvis:0.5:0.1:0,20,0"],
     ["--perturb 'push:pelvis:0.5:0.1:0,20,0': body 'pelvis' is welded to the world", "a push on it moves nothing",
      "allowed: torso, head"]),
    (["animate", "--no-video", "--perturb", "pulse:0.5:0.1:knee=3"],
     ["unknown joint 'knee'; allowed: spine_flex"]),
    (["animate", "--no-video", "--perturb", "pulse:0.5:0.1:3"], ["name the joint (JOINT=TORQUE)"]),
])
def test_messages_name_the_flag_and_the_value(tmp_path, capsys, argv, fragments):
    out = tmp_path / "out"
    _one_line_error(capsys, argv + ["--out", str(out)], *fragments)
    assert not out.exists()


def test_cocontraction_beyond_what_the_start_pose_allows_names_the_flag_and_the_limit(tmp_path, capsys):
    out = tmp_path / "out"
    err = _one_line_error(capsys, ELBOW + ["--cocontraction", "1", "--out", str(out)],
                          "--cocontraction must be within [0, ", "at the start pose (97 deg)", "got 1")
    assert not out.exists()
    # the stated limit is a level that runs
    limit = float(err.split("within [0, ")[1].split("]")[0])
    assert 0.5 < limit < 1.0
    assert main(ELBOW + ["--cocontraction", f"{limit:g}", "--duration", "0.05", "--out", str(out), "--quiet"]) == 0


def test_bench_json_directory_is_refused_before_the_bench_runs(tmp_path, capsys):
    t0 = time.perf_counter()
    _one_line_error(capsys, ["bench", "--quick", "--json", str(tmp_path)], "--json:", "is a directory", str(tmp_path))
    # refused at once: the quick bench alone takes ~20 s
    assert time.perf_counter() - t0 < 5.0
    assert capsys.readouterr().out == ""


# --- times in whole control periods -----------------------------------------------------------------

MOTION = """
name = "odd"
[[pose]]
name = "up"
move = 0.2006
hold = 0.0503
joints = { elbow_flex_r = 30 }
"""


def test_motion_times_are_rounded_to_the_control_period(tmp_path, capsys):
    f = tmp_path / "odd.toml"
    f.write_text(MOTION)
    out = tmp_path / "out"
    assert main(["animate", "--motion", str(f), "--no-video", "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    # 0.2006 + 0.0503 s -> 201 + 50 periods of 1 ms (nearest whole period)
    assert s["simulated_s"] == pytest.approx(0.251, abs=1e-9)  # 1e-9: float sum of periods
    m = load_motion(str(f), ("elbow_flex_r",), np.radians([[-5.0, 145.0]]), dt=2e-3)
    assert m.phases[0].move == pytest.approx(0.2, abs=1e-12)  # 100.3 periods of 2 ms -> 100
    assert m.phases[0].hold == pytest.approx(0.05, abs=1e-12)  # 25.15 -> 25
    assert m.one_pass_duration() == pytest.approx(0.25, abs=1e-12)


def test_command_line_duration_is_rounded_and_the_run_says_so(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(ELBOW + ["--duration", "1.017", "--dt", "0.002", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "--duration 1.017 s is not a whole number of --dt 0.002 s periods; running 1.016 s (508 periods)" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["duration_s"] == pytest.approx(1.016, abs=1e-12)  # exactly 508 periods, up to float rounding


# --- --motion NAME vs a path --------------------------------------------------------------------------

def test_shipped_motion_name_wins_over_a_folder_of_that_name(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    argv = ["animate", "--motion", "wave", "--duration", "0.3", "--no-video", "--out", "wave", "--quiet"]
    assert main(argv) == 0
    assert main(argv) == 0  # `wave` is now a folder in the working directory: still the shipped wave
    assert json.loads((tmp_path / "wave" / "summary.json").read_text())["motion"] == "wave"
    (tmp_path / "wave.toml").write_text("[[pose]]\nmove = 0.1\n")
    assert motion_path("wave").parent.name == "motions"  # the package's
    assert motion_path("wave.toml") == Path("wave.toml")  # a path: ends in .toml
    with pytest.raises(LimbctlError, match=r"--motion: '\./wave' is a directory, not a file"):
        motion_path("./wave")  # a path: contains '/', and the folder is no file


def test_summary_tables_say_no_video_and_a_slow_real_time_factor(tmp_path, capsys):
    # issue 17: "video None" under --no-video, and "real-time factor 0x" on a run slower than real time
    from limbctl.experiments import avatar_motion as am
    from limbctl.io import factor_text

    out = tmp_path / "wave"
    assert main(["animate", "--motion", "wave", "--duration", "0.2", "--no-video", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "None" not in printed and any(line.split() == ["video", "not", "written"] for line in printed.splitlines())
    summary = json.loads((out / "summary.json").read_text())
    summary["real_time_factor"] = 0.0034  # a run 300 times slower than real time
    assert "real-time factor" in am.summary_table(summary).split("0.0034x (the simulation alone)")[0].splitlines()[-1]
    assert [factor_text(x) for x in (0.34, 4.537, 12.4, 1234.0, None)] == ["0.34x", "4.5x", "12x", "1200x", "unknown"]


# --- --out "" -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("argv", [ELBOW, ["reproduce"], ["animate", "--no-video"], ["experiment", "velocity"]])
def test_empty_out_is_refused(tmp_path, monkeypatch, capsys, argv):
    monkeypatch.chdir(tmp_path)
    _one_line_error(capsys, argv + ["--out", "", "--quiet"], "argument --out: must name a directory, got ''")
    assert list(tmp_path.iterdir()) == []


def test_empty_out_is_refused_by_the_library_too(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(LimbctlError, match="--out must name a directory"):
        OutputSet("")
    assert list(tmp_path.iterdir()) == []


# --- strict JSON ----------------------------------------------------------------------------------------

def test_summary_of_a_hold_is_strict_json_with_nulls(tmp_path):
    out = tmp_path / "hold"
    # a hold (start = target): the rise time is undefined (it was a bare NaN)
    assert main(["simulate", "--start-deg", "41", "--target-deg", "41", "--duration", "0.2", "--out", str(out),
                 "--quiet"]) == 0
    s = _strict_json(out / "summary.json")
    assert s["rise_time_s"] is None


def test_json_text_turns_every_non_finite_number_into_null():
    obj = {"a": float("nan"), "b": [np.float64("inf"), 1.5, {"c": np.array([np.nan, 2.0])}],
           "d": (np.float32(-np.inf), np.int64(3)), np.int64(4): np.bool_(True)}
    assert json.loads(json_text(obj)) == {"a": None, "b": [None, 1.5, {"c": [None, 2.0]}], "d": [None, 3],
                                          "4": True}


# --- stale members of an output set -------------------------------------------------------------------------

def test_a_reused_folder_loses_the_video_of_an_earlier_run(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "motion.mp4").write_bytes(b"an earlier run's video")
    (out / "notes.txt").write_text("the user's own file")
    assert main(["animate", "--duration", "0.3", "--no-video", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["excitations.png", "joints.npz", "motion.bvh", "notes.txt",
                                                     "summary.json", "tracking.png"]
    assert f"removed motion.mp4 from {out}/" in capsys.readouterr().out


def test_output_set_removes_only_its_own_unwritten_members(tmp_path):
    for name in ("a.txt", "b.txt", "other.txt"):
        (tmp_path / name).write_text("old")
    with OutputSet(tmp_path, members={"a.txt", "b.txt", "c.txt"}) as out:
        out.write_text("a.txt", "new")
    assert out.removed == ["b.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "other.txt"]
    assert (tmp_path / "a.txt").read_text() == "new"
    with pytest.raises(RuntimeError):  # a failed set removes nothing of the earlier run
        with OutputSet(tmp_path, members={"a.txt", "other.txt"}) as out:
            out.write_text("a.txt", "newer")
            raise RuntimeError("failed late")
    assert (tmp_path / "other.txt").exists() and (tmp_path / "a.txt").read_text() == "new"


# --- conflicting flags ----------------------------------------------------------------------------------------

def test_reference_csv_conflicts_are_refused(tmp_path, capsys):
    csv = tmp_path / "ref.csv"
    t = np.linspace(0.0, 0.5, 51)
    np.savetxt(csv, np.column_stack([t, 97.0 - 56.0 * t / 0.5]), delimiter=",", header="t_s,q_deg", comments="")
    out = tmp_path / "out"
    base = ["simulate", "--reference-csv", str(csv), "--out", str(out)]
    for extra, flag in ((["--start-deg", "97"], "--start-deg 97"), (["--target-deg", "30"], "--target-deg 30"),
                        (["--duration-move", "0.4"], "--duration-move 0.4"), (["--reference", "step"], "--reference step")):
        _one_line_error(capsys, base + extra, "--reference-csv", f"drop {flag} (it conflicts)")
    _one_line_error(capsys, ELBOW + ["--reference", "step", "--duration-move", "0.4", "--out", str(out)],
                    "--reference step conflicts with --duration-move")
    _one_line_error(capsys, ["simulate", "--target-deg", "41", "--out", str(out)], "--start-deg is required")
    assert not out.exists()
    assert main(base + ["--duration", "0.6", "--quiet"]) == 0  # the CSV alone is the task
    assert json.loads((out / "summary.json").read_text())["reference"] == "csv"


# --- --version, python -m limbctl, bare limbctl, limbctl model ------------------------------------------------

def _run(*args):
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=120)


def test_version_module_and_bare_usage():
    from limbctl import __version__

    r = _run("-m", "limbctl", "--version")
    assert r.returncode == 0 and r.stdout.strip() == f"limbctl {__version__}", r.stderr
    r = _run("-m", "limbctl")
    assert r.returncode == 0 and r.stdout.startswith("usage: limbctl"), r.stderr
    for command in ("reproduce", "simulate", "animate", "experiment", "bench", "model"):
        assert command in r.stdout


def test_model_lists_joints_ranges_bodies_and_muscles(capsys):
    assert main(["model"]) == 0
    text = capsys.readouterr().out
    assert "25 hinge joints, 50 muscles, 15 bodies" in text
    line = next(x for x in text.splitlines() if x.startswith("elbow_flex_r "))
    assert line.split()[1:4] == ["-5", "..", "145"]  # the range a motion file is checked against [deg]
    assert "elbow_flex_r_flexor, elbow_flex_r_extensor" in line
    assert "push:BODY" in text and "hand_r" in text and "motions (--motion): star, throw, wave" in text
    assert "(pelvis: welded to the world, not pushable)" in text
    assert main(["model", "elbow"]) == 0
    assert "elbow            0 .. 150  flexor, extensor" in capsys.readouterr().out


# --- unreachable stiffness and perturbations on stdout ----------------------------------------------------------

def test_unreachable_stiffness_and_the_perturbation_are_printed(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(ELBOW + ["--duration", "0.6", "--short-range-stiffness", "23.4", "--stiffness", "5000",
                         "--perturb", "pulse:0.4:0.02:0.5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    frac = s["stiffness_unreachable_fraction"]
    assert frac > 0
    assert f"stiffness target 5000 N m/rad not reached in {100 * frac:.1f} % of control periods" in text
    p = s["perturbation"]
    line = next(x for x in text.splitlines() if x.startswith("perturbation pulse:0.4:0.02:0.5: "))
    assert f"onset 0.4 s, max deviation {p['max_deviation_deg']:.3f} deg" in line
    # its own line, after the step-metric table
    assert text.index("final angle") < text.index("perturbation pulse")
    assert math.isfinite(p["max_deviation_deg"])


def test_step_metrics_are_apart_from_the_perturbation(tmp_path):
    # a 5 N m pulse after the move has settled: the step's rise, settling and overshoot are those of
    # the unperturbed run, and the 11 deg deviation is reported only as the perturbation's
    s = {}
    for name, extra in (("plain", []), ("pushed", ["--perturb", "pulse:0.8:0.05:5"])):
        out = tmp_path / name
        assert main(ELBOW + ["--duration", "1.5", "--out", str(out), "--quiet"] + extra) == 0
        s[name] = json.loads((out / "summary.json").read_text())
    for key in ("rise_time_s", "settling_time_s", "peak_excitation_extensor"):
        # the same samples up to the onset (the runs are identical until then): equal to rounding
        assert s["pushed"][key] == pytest.approx(s["plain"][key], abs=1e-12), key
    # the unperturbed run creeps 3e-6 deg past the target during the hold; the pushed one went 4.3 deg past
    assert s["pushed"]["overshoot_deg"] < 1e-5
    assert s["pushed"]["step_metrics_until_s"] == 0.8
    assert s["pushed"]["perturbation"]["max_deviation_deg"] > 5.0  # the pulse did push it
