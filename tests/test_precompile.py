"""``limbctl precompile`` (:mod:`limbctl.cli.precompile`): after it, the shipped commands compile
nothing, and their compile time is reported as compile (issue 18, item 8)."""

import json
import os
import subprocess
import sys
from pathlib import Path

from conftest import slow_first_call

from limbctl.cli import main

ROOT = Path(__file__).parents[1]
FIXTURE = Path(__file__).parent / "fixtures" / "arm_one_muscled_hinge.xml"
LIFT = "[start]\nshoulder = -30\n\n[[pose]]\nmove = 0.4\nhold = 0.2\njoints = { shoulder = 20 }\n"

# In a fresh process (this one holds whatever earlier tests compiled): the command as `make demo` and `make test`
# run it (its parallel path: the law on MuJoCo's muscles in a second process, then every step again in a fresh one,
# `limbctl precompile --serial`), that second process's steps loaded here too, note every kernel's signatures, run
# each shipped command's loops briefly, and report the signatures added since, and every kernel that missed
# Numba's cache (compiled in this process) at all. The command's log goes to stdout, the report last.
PROBE = r"""
import contextlib, io, json, sys
from numba.core.dispatcher import Dispatcher

def dispatchers():
    for name, mod in list(sys.modules.items()):
        if name.startswith("limbctl") and mod is not None:
            for attr, obj in list(vars(mod).items()):
                if isinstance(obj, Dispatcher) and obj.py_func.__module__ == name:
                    yield f"{name}.{attr}", obj

def signatures():
    return {k: {str(s) for s in d.signatures} for k, d in dispatchers()}

import numpy as np
from limbctl.cli import main
from limbctl.loop.precompile import warm_ground_law, warm_mujoco_law

tmp, fixture, motion = sys.argv[1:4]
assert main(["precompile"]) == 0
sys.stdout.flush()
filled = sorted(k for k, d in dispatchers() if d.stats.cache_misses)  # compiled by precompile here: a cold cache
warm_mujoco_law()  # the second process's step, and the one only its check ran: loaded in this process too
warm_ground_law()
before = signatures()
from limbctl.experiments import mocap_track
with open(f"{tmp}/clip.bvh", "w") as fh:
    fh.write(mocap_track.synthetic_clip(0.2, 30.0))
commands = [
    ["animate", "--model", "myo:elbow_1dof6muscles", "--motion", "myo_elbow", "--duration", "0.02"],
    ["animate", "--model", fixture, "--motion", motion, "--duration", "0.02"],
    ["animate", "--motion", "wave", "--duration", "0.02"],
    ["animate", "--motion", "wave", "--root", "physics", "--duration", "0.02"],
    ["track", "--bvh", f"{tmp}/clip.bvh"],
    ["track", "--model", "myo:legs", "--bvh", f"{tmp}/clip.bvh"],
    ["reproduce", "--duration", "0.01"],
    ["simulate", "--start-deg", "90", "--target-deg", "60", "--duration", "0.01", "--linearization", "planned",
     "--allocation", "pinv"],
    ["simulate", "--start-deg", "90", "--target-deg", "60", "--duration", "0.01", "--duration-move", "0.3",
     "--stiffness", "5", "--short-range-stiffness", "23.4"],
    ["experiment", "velocity"],
]
for i, argv in enumerate(commands):
    video = ["--no-video"] if argv[0] in ("animate", "track") else []
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv + video + ["--out", f"{tmp}/o{i}", "--quiet"]) == 0, argv
# experiment osu2004's trials (they run in worker processes), one short move each way
from limbctl.control.controller import Linearization
from limbctl.experiments import osu2004
for lin in Linearization:
    osu2004.trial((lin, 0.1, np.random.SeedSequence(0), osu2004.config(move_duration=0.01)))
# serve --model and serve: the live runners, steered as the page does
from limbctl.serve.live import Group, LiveAvatar
from limbctl.serve.live_model import LiveModel
live = LiveModel("myo:elbow_1dof6muscles", "myo_elbow")
live.step(3); live.set_stiffness("all", 5.0); live.push(live.push_bodies[-1], [0.0, 1.0, 0.0], 0.01); live.step(3)
live.frame(); live.describe()
avatar = LiveAvatar("wave")
avatar.step(3); avatar.set_cocontraction(Group.ALL, 0.1); avatar.push(avatar.body_names[-1], [0.0, 30.0, 0.0], 0.01)
avatar.step(3); avatar.frame()
after = signatures()
new = {k: sorted(s - before.get(k, set())) for k, s in after.items() if s - before.get(k, set())}
missed = sorted(k for k, d in dispatchers() if d.stats.cache_misses)
print(json.dumps({"new": new, "missed": missed, "filled": filled}))
"""


def test_after_precompile_the_shipped_commands_compile_nothing_and_it_reports_each_step(tmp_path):
    """One process (PROBE): `limbctl precompile` as `make test` runs it (on the cache `make test`'s own run
    filled, or filling it), then nothing compiles, neither in its steps (all cached) nor in the commands (no
    signature precompile did not make: on main `animate --model` added run_periods, the allocation's, the
    muscle terms' and the reference check's); and its log names each step, the serial path's included (its
    check in a fresh process, `limbctl precompile --serial`, prints every step)."""
    env = dict(os.environ, MUJOCO_GL="egl")
    motion = tmp_path / "lift.toml"
    motion.write_text(LIFT)
    for _ in range(2):
        r = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path), str(FIXTURE), str(motion)], env=env,
                           capture_output=True, text=True, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        lines = r.stdout.strip().splitlines()
        found = json.loads(lines[-1])
        if not found["filled"]:  # the cache was full (`make test` ran precompile); else this run filled it: again
            break
    assert found["new"] == {}
    assert found["missed"] == []
    log = [ln for ln in lines[:-1] if ln.startswith("precompile")]
    # before the check in a fresh process, every step done once, in one process or the other (they share
    # SHARED_ORDER's units: which takes one varies with the load)
    par = log[:log.index("precompile: every step again in a fresh process, from the cache ...")]
    assert sorted(int(ln.split()[1].split("/")[0]) for ln in par if ": done" in ln) == list(range(1, 8))
    assert any("later runs load them from the cache" in ln for ln in log)
    assert any("MuJoCo's muscles (animate --model, serve --model)" in ln for ln in log)
    assert any("the bench's elbow loops" in ln for ln in log)  # run_single, the lanes and limb by limb
    assert any(ln.startswith("precompile 5/7: done in the second process") for ln in log)
    assert any(ln.startswith("precompile 6/7: done in the second process") for ln in log)
    # the serial check ran every step (the parallel path runs steps 5 and 6 only in its second process)
    assert any(ln.startswith("precompile 5/7: done in ") and "second process" not in ln for ln in log)


def test_make_demo_and_make_test_run_the_command_first():
    make = (ROOT / "Makefile").read_text().splitlines()
    for target, then in (("demo:", "$(BIN)/limbctl reproduce"), ("test:", "$(BIN)/python -m pytest")):
        i = make.index(next(ln for ln in make if ln.startswith(target)))
        assert make[i + 1].strip() == "$(BIN)/limbctl precompile" and make[i + 2].strip().startswith(then)


def test_animate_model_reports_the_law_compile_as_compile_not_model_load(tmp_path, monkeypatch, capsys):
    from limbctl.plants import mujoco_terms

    # the first call of the law's inverse dynamics stands for Numba compiling it (a fresh process:
    # the law's kernels are held by this process once loaded). On main it came in the holding
    # activation, inside the model's load time: "model load 97 s" on a fresh install.
    delay = 1.0
    monkeypatch.setattr(mujoco_terms, "controlled_terms", slow_first_call(mujoco_terms.controlled_terms, delay))
    motion = tmp_path / "lift.toml"
    motion.write_text(LIFT)
    out = tmp_path / "o"
    assert main(["animate", "--model", str(FIXTURE), "--motion", str(motion), "--out", str(out), "--no-video"]) == 0
    row = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("model load / Numba compile"))
    s = json.loads((out / "summary.json").read_text())
    assert s["compile_load_s"] >= delay  # the sleep itself: no tolerance needed
    assert s["load_s"] < delay  # loading the 2-hinge fixture takes milliseconds
    assert f"{s['load_s']:.2f} s / {s['compile_load_s']:.2f} s" in row


def test_compile_breakdown_reports_numbas_timers_and_the_longest_passes():
    """`compile_breakdown` (LIMBCTL_COMPILE_REPORT=1 limbctl precompile's report of the law's compile) on a
    dispatcher shaped as Numba's (``signatures``, ``overloads[sig].metadata`` with ``timers`` and the nopython
    pipeline's ``pass_timings``): one line per signature, the passes longest first, the rest summed, and a
    signature loaded from the cache (no timers) said so. No kernel compiles for it."""
    from types import SimpleNamespace

    from numba.core.compiler_machinery import pass_timings

    from limbctl.cli.precompile import compile_breakdown

    def timing(run):
        return pass_timings(init=0.0, run=run, finalize=0.0)

    runs = {"0_translate_bytecode": 0.5, "1_inline_inlinables": 9.0, "2_nopython_type_inference": 4.0,
            "3_native_lowering": 12.0, "4_ir_legalization": 0.25, "5_nopython_rewrites": 1.0,
            "6_dead_branch_prune": 0.125}
    compiled = {"timers": {"compiler_lock": 30.0, "llvm_lock": 10.0},
                "pipeline_times": {"nopython": {k: timing(v) for k, v in runs.items()}}}

    def law():
        pass

    law.__module__, law.__qualname__ = "limbctl.control.law", "run_periods"
    d = SimpleNamespace(py_func=law, signatures=["(float64,)", "(int64,)"],
                        overloads={"(float64,)": SimpleNamespace(metadata=compiled),
                                   "(int64,)": SimpleNamespace(metadata={})})
    lines = compile_breakdown(d).splitlines()
    # the sums are of binary fractions: exact, so the printed figures are too
    assert lines == [
        "compile of limbctl.control.law.run_periods: 30.0 s (LLVM 10.0 s); passes, s: native_lowering 12.0, "
        "inline_inlinables 9.0, nopython_type_inference 4.0, nopython_rewrites 1.0, translate_bytecode 0.5; "
        "the other 2 0.4; outside them 3.1",
        "compile of limbctl.control.law.run_periods: loaded from the cache (no compile timers)",
    ]


def test_the_law_steps_and_the_shared_units_cover_every_step_once():
    """``limbctl precompile``'s two processes: the second's two law steps and :data:`SHARED_ORDER`'s units (each claimed
    by one process) are every step of ``_steps()`` exactly once, so no step is left unrun or run twice at once."""
    from limbctl.cli import precompile as pc

    got = sorted([i for unit in pc.SHARED_ORDER for i in unit] + [pc.LAW_STEP, pc.LAW_STEP + 1])
    assert got == list(range(1, len(pc._steps()) + 1))
