"""Ctrl-C, a commit that fails midway, and what an error line comes with (issue 17, items 12, 15, 19).

Each test here failed on the code before it: a Ctrl-C that landed in a ctypes callback (Numba's
cache load) was printed as "Exception ignored" and the run went on, wrote everything and exited 0;
a rename refused midway through a commit left part of the new set over the old one; a library's
RuntimeWarning came out above a one-line refusal; a divergence was 2,000 characters on one line;
``serve`` exited 0 on Ctrl-C once serving.
"""

import ctypes
import errno
import os
import re
import select
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.io import OutputSet

SRC = Path(__file__).resolve().parents[1] / "src"
ELBOW = ["simulate", "--start-deg", "97", "--target-deg", "41"]

_CALLBACK = ctypes.CFUNCTYPE(None)


def _ctrl_c_in_a_ctypes_callback() -> None:
    """Ctrl-C delivered while Python runs inside a ctypes callback, as when it lands in llvmlite's
    ``_raw_object_cache_notify`` (Numba loading its cache): ctypes prints the KeyboardInterrupt as
    "Exception ignored on calling ctypes callback function" and returns normally."""
    _CALLBACK(lambda: signal.raise_signal(signal.SIGINT))()


def _last_line(err: str) -> str:
    """The last line of stderr after the progress bar's carriage returns."""
    return err.rstrip().splitlines()[-1].split("\r")[-1].strip()


# --- item 12: a swallowed Ctrl-C -----------------------------------------------------------------

def test_a_swallowed_ctrl_c_is_raised_again_at_the_next_check():
    from limbctl import interrupts

    with interrupts.latched():
        _ctrl_c_in_a_ctypes_callback()  # returns: the interrupt did not propagate
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
    interrupts.check()  # outside the latch nothing is pending


def test_ctrl_c_swallowed_before_the_commit_writes_nothing(tmp_path, capsys, monkeypatch):
    from limbctl.experiments import elbow_extension as ex

    summarize = ex.summarize

    def swallowing(result):
        _ctrl_c_in_a_ctypes_callback()
        return summarize(result)

    monkeypatch.setattr(ex, "summarize", swallowing)
    out = tmp_path / "out"
    rc = main(ELBOW + ["--duration", "0.05", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 130, err
    assert "Exception ignored" not in err and "KeyboardInterrupt" not in err, err
    assert _last_line(err) == "limbctl simulate: interrupted; nothing written", err
    assert not out.exists()


def test_ctrl_c_swallowed_in_the_warm_up_stops_animate_before_its_first_chunk(tmp_path, capsys, monkeypatch):
    from limbctl.loop import skeleton as skeleton_loop

    pair_loop, advanced = skeleton_loop.pair_loop, []

    def swallowing(*args, **kw):
        loop, state = pair_loop(*args, **kw)
        if not advanced:
            _ctrl_c_in_a_ctypes_callback()  # as if in the warm-up's cache load
        advance = loop.advance
        loop.advance = lambda *a, **k: (advanced.append(1), advance(*a, **k))[1]
        return loop, state

    monkeypatch.setattr(skeleton_loop, "pair_loop", swallowing)
    out = tmp_path / "out"
    rc = main(["animate", "--motion", "star", "--duration", "20", "--no-video", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 130, err
    assert "Exception ignored" not in err, err
    assert _last_line(err) == "limbctl animate: interrupted; nothing written", err
    assert advanced == []  # stopped at the first safe point, not after 20 s of simulation
    assert not out.exists()


@pytest.mark.parametrize("error", [ImportError("initialization failed"), LimbctlError("--x must be finite")],
                         ids=["import-error", "refusal"])
def test_an_error_a_ctrl_c_was_turned_into_is_that_ctrl_c(tmp_path, capsys, monkeypatch, error):
    from limbctl.experiments import elbow_extension as ex

    def converting(result):
        try:
            signal.raise_signal(signal.SIGINT)
        except KeyboardInterrupt as exc:  # as pybind11 does when Ctrl-C lands in a module's init (MuJoCo's)
            raise error from exc

    monkeypatch.setattr(ex, "summarize", converting)
    out = tmp_path / "out"
    try:
        rc = main(ELBOW + ["--duration", "0.05", "--out", str(out)])
    except Exception as exc:  # noqa: BLE001 - the old main let it out
        pytest.fail(f"{type(exc).__name__} escaped main: {exc}")
    err = capsys.readouterr().err
    assert rc == 130, err
    assert _last_line(err) == "limbctl simulate: interrupted; nothing written", err
    assert "error" not in err, err
    assert not out.exists()


def test_ctrl_c_during_a_long_animate_is_exit_130_nothing_written(tmp_path):
    # synchronised on the run's own progress: SIGINT once the bar shows simulated periods
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(SRC), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen([sys.executable, "-m", "limbctl.cli", "animate", "--motion", "star", "--duration", "60",
                             "--no-video", "--out", str(out)], cwd=tmp_path, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = b""
    try:
        while not re.search(rb"simulate: .*\| *[1-9]\d*/60001", err):
            r, _, _ = select.select([proc.stderr], [], [], 300.0)
            assert r, f"no progress in 300 s: {err.decode(errors='replace')}"
            chunk = os.read(proc.stderr.fileno(), 65536)
            assert chunk, f"exited before it was interrupted: {err.decode(errors='replace')}"
            err += chunk
        proc.send_signal(signal.SIGINT)
        _, rest = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = (err + rest).decode(errors="replace")
    assert proc.returncode == 130, text
    assert "Traceback" not in text and "Exception ignored" not in text, text
    assert _last_line(text) == "limbctl animate: interrupted; nothing written", text
    assert not out.exists()


# --- item 15: a commit that fails midway -----------------------------------------------------------

OLD = {"a.txt": b"old a", "b.txt": b"old b", "c.txt": b"old c", "stale.txt": b"old member not rewritten"}
USER = {"notes.txt": b"the user's own file"}


@pytest.mark.parametrize("failure", [OSError(errno.EIO, "injected"), KeyboardInterrupt()],
                         ids=["oserror", "ctrl-c"])
def test_a_commit_that_fails_at_any_rename_leaves_the_old_set_whole(tmp_path, monkeypatch, failure):
    real_replace, failed_at = os.replace, []
    k = 0
    while True:  # fail the k-th rename of the commit, for every k the commit makes
        k += 1
        d = tmp_path / f"k{k}"
        d.mkdir()
        for name, data in {**OLD, **USER}.items():
            (d / name).write_bytes(data)
        calls = []

        def flaky(src, dst):
            calls.append(1)
            if len(calls) == k:
                raise failure
            return real_replace(src, dst)

        monkeypatch.setattr(os, "replace", flaky)
        try:
            with OutputSet(d, members=set(OLD)) as out:
                for name in ("a.txt", "b.txt", "c.txt"):
                    out.write_text(name, f"new {name[0]}")
        except (LimbctlError, KeyboardInterrupt) as exc:
            assert isinstance(exc, type(failure)) or "injected" in str(exc), exc
            failed_at.append(k)
            # the old set byte for byte, the user's file, and no staging left
            assert {p.name: p.read_bytes() for p in d.iterdir()} == {**OLD, **USER}, k
        else:
            monkeypatch.setattr(os, "replace", real_replace)
            assert len(calls) < k  # every rename of the commit has had its failure
            assert {p.name: p.read_bytes() for p in d.iterdir()} == {
                "a.txt": b"new a", "b.txt": b"new b", "c.txt": b"new c", **USER}
            assert out.removed == ["stale.txt"]
            break
        finally:
            monkeypatch.setattr(os, "replace", real_replace)
    assert failed_at == list(range(1, k))
    assert len(failed_at) >= 3  # at least one rename per new file was failed


def test_a_directory_in_the_way_fails_the_commit_and_the_old_set_stays(tmp_path):
    for name, data in OLD.items():
        (tmp_path / name).write_bytes(data)
    (tmp_path / "summary.json").mkdir()
    with pytest.raises(LimbctlError, match=r"--out: cannot write .*summary.json.* \(Is a directory\); the earlier "
                                           r"files are as they were"):
        with OutputSet(tmp_path, members=set(OLD) | {"summary.json"}) as out:
            out.write_text("a.txt", "new a")
            out.write_text("summary.json", "{}")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == OLD
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == ["summary.json"]


# --- item 19: serve's exit status, warnings around an error, divergence messages ------------------------

def _stderr_warnings(monkeypatch):
    """Show warnings on stderr, as outside pytest (which records them instead)."""
    monkeypatch.setattr(warnings, "showwarning", lambda message, category, filename, lineno, file=None, line=None:
                        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line)))


def test_a_refusal_is_one_line_without_the_warnings_before_it(tmp_path, capsys, monkeypatch):
    from limbctl.experiments import elbow_extension as ex

    def overflowing_then_refused(result):
        np.float64(1e300) * np.float64(1e300)  # numpy: RuntimeWarning: overflow encountered
        raise LimbctlError("--x must be within [0, 1], got 2")

    _stderr_warnings(monkeypatch)
    monkeypatch.setattr(ex, "summarize", overflowing_then_refused)
    out = tmp_path / "out"
    rc = main(ELBOW + ["--duration", "0.05", "--quiet", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == "limbctl simulate: error: --x must be within [0, 1], got 2\n", err
    assert not out.exists()


def test_warnings_of_a_run_that_succeeds_are_still_shown(tmp_path, capsys, monkeypatch):
    from limbctl.experiments import elbow_extension as ex

    summarize = ex.summarize

    def overflowing(result):
        np.float64(1e300) * np.float64(1e300)
        return summarize(result)

    _stderr_warnings(monkeypatch)
    monkeypatch.setattr(ex, "summarize", overflowing)
    assert main(ELBOW + ["--duration", "0.05", "--quiet", "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "RuntimeWarning: overflow encountered" in err, err


def test_an_avatar_divergence_is_one_short_line_and_the_exception_holds_the_state(tmp_path, capsys, monkeypatch):
    from limbctl.experiments import avatar_motion as am
    from limbctl.perturbations import parse

    cfg = am.config(motion="wave", duration=0.2, perturbations=parse("push:hand_r:0.05:0.05:0,1e6,0", 0.2))
    with pytest.raises(SimulationDiverged) as info:
        am.run(cfg)
    msg, state = str(info.value), info.value.state
    assert len(msg) < 300, msg  # it was ~2,000 characters
    assert re.match(r"state diverged at t=0\.0[5-9]\d* s \(.*\); state at t=[\d.]+ s, fastest: "
                    r"(\w+ -?[\d.e+-]+ deg -?[\d.e+-]+ deg/s, ){2}\w+ -?[\d.e+-]+ deg -?[\d.e+-]+ deg/s "
                    r"\(3 of 25; all in SimulationDiverged\.state\)$", msg), msg
    assert len(state["joints"]) == 25 and state["q_deg"].shape == state["qd_deg"].shape == (25,)
    fastest = state["joints"][int(np.argmax(np.abs(state["qd_deg"])))]
    assert msg.split("fastest: ")[1].startswith(fastest + " "), msg
    monkeypatch.chdir(tmp_path)
    rc = main(["animate", "--no-video", "--duration", "0.2", "--perturb", "push:hand_r:0.05:0.05:0,1e6,0",
               "--out", "o"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and len(_last_line(err)) < 330, err


def test_serve_exits_130_on_ctrl_c_once_serving():
    env = dict(os.environ, PYTHONPATH=str(SRC))
    p = subprocess.Popen([sys.executable, "-m", "limbctl.cli", "serve", "--port", "0"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        line = p.stdout.readline()  # synchronised on its own "open http://..." line
        assert line.startswith("limbctl serve: open http://127.0.0.1:"), line
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, (out, err)  # as Ctrl-C during its start-up, and every other command
    assert out.strip() == "limbctl serve: stopped" and err == "", (out, err)


def test_ctrl_c_out_of_an_exec_of_a_string_still_exits_130_under_python_m(tmp_path):
    # A Ctrl-C during the imports often lands in an exec() of a string (dataclasses, namedtuple,
    # Numba's signature parser): CPython then marked the run "interrupted, unhandled", and
    # `python -m` died by SIGINT (-2) after main had printed its line and returned 130.
    (tmp_path / "interrupted_in_exec.py").write_text(
        "import sys\n"
        "from limbctl import cli\n"
        "from limbctl.experiments import elbow_extension as ex\n"
        "summarize = ex.summarize\n"
        "def interrupted(result):\n"
        "    exec('import signal; signal.raise_signal(signal.SIGINT)')\n"
        "    return summarize(result)\n"
        "ex.summarize = interrupted\n"
        f"sys.exit(cli.main({ELBOW + ['--duration', '0.05', '--out', str(tmp_path / 'out')]!r}))\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), str(tmp_path)])}
    p = subprocess.run([sys.executable, "-m", "interrupted_in_exec"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 130, p.stderr
    assert _last_line(p.stderr) == "limbctl simulate: interrupted; nothing written", p.stderr
    assert not (tmp_path / "out").exists()


def test_ctrl_c_while_the_command_imports_is_one_line_exit_130():
    # The first tenths of a second load numpy, Numba and MuJoCo before cli.main has its own handling;
    # a Ctrl-C there was Python's traceback and status -2 (SIGINT at 30-100 ms: 3 of 3 runs on the
    # old entry point). Here the interrupt comes exactly there: importing limbctl.cli raises it, as
    # Python's default SIGINT handler would in the middle of that import.
    code = (
        "import sys\n"
        "class Interrupt:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'limbctl.cli':\n"
        "            raise KeyboardInterrupt\n"
        "sys.meta_path.insert(0, Interrupt())\n"
        "from limbctl.__main__ import entry\n"
        "assert 'numpy' not in sys.modules  # the guard is in place before anything heavy loads\n"
        "sys.exit(entry())\n")
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 130, p.stderr
    assert p.stderr == "limbctl: interrupted; nothing written\n"  # the one line, no traceback
