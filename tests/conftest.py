"""Shared fixtures: the paper's elbow in both planes."""

import math
import os

# MuJoCo picks its OpenGL backend when first imported: render offscreen (EGL) unless told otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from limbctl.control.controller import FeedbackLinearizingController, PIDGains, holding_activation
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane


def make_loop(plane: GravityPlane, q0_deg: float, wn: float = 20.0, dt: float = 1e-3, **ctl_kw):
    """A Table 1 elbow at rest (holding activations) at ``q0_deg`` and its controller."""
    plant = ElbowPlant(ElbowParams.table1(plane), math.radians(q0_deg))
    plant.set_activation(holding_activation(plant))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(wn, **ctl_kw), dt)
    return plant, ctl


def slow_first_call(fn, seconds):
    """``fn``, whose first call sleeps ``seconds`` first, as a first call that compiles would."""
    import time

    calls = []

    def wrapped(*a, **k):
        if not calls:
            time.sleep(seconds)
        calls.append(1)
        return fn(*a, **k)
    return wrapped


# --- the order of the files (`make test`: two workers, a file's tests on one) --------------------------------------
# The files that take longest on a fresh clone run first, the rest after in their usual order: the longest last would
# leave one worker idle at the end (the longest-first rule of list scheduling), and the first use of a kernel that
# `limbctl precompile` leaves out compiles in them before the other files that call it start (two workers compiling
# one kernel at once would each pay for it).
# Measured on main 1156626 after a cold precompile (2026-12-25, load 6-11 on the 2 cores, wall seconds per file,
# ~4.5x their CPU): test_model_track 343, test_bench 336 (its module fixture, `bench --quick`, 322, 94 of it the
# bench's own kernels' compile), test_ground 320, test_serve_track 249, test_cli_inputs 230, test_precompile 210,
# test_bvh_coordinates 188, test_serve_browser 171, test_impedance 134, test_allocation 118, test_interrupt_commit 83,
# test_track 73; the next 68 (test_loops: its De Groote lanes are precompiled now) and below. Two workers on this
# order, simulated with those durations (xdist's loadfile: a worker takes the next file when two of its tests are
# left), end 1588 and 1605 s against the 1596 of a perfect split (the order before: 1582 and 1610). test_track comes
# third, not last of these: the Python-stepped avatar twin (`pair_law_period`, not precompiled) compiles in it, and
# run last of them it overlapped test_avatar_control, which compiled it too (34 s and 22 s of wall, load ~10);
# third, it compiles it minutes before test_avatar_control and test_loops start (by the simulation; not measured).
LONGEST_FIRST = ("test_model_track.py", "test_bench.py", "test_track.py", "test_ground.py", "test_serve_track.py",
                 "test_cli_inputs.py", "test_precompile.py", "test_bvh_coordinates.py", "test_serve_browser.py",
                 "test_impedance.py", "test_allocation.py", "test_interrupt_commit.py")


def pytest_configure(config):
    # pytest-xdist orders the files by their number of tests unless told not to: keep the order below
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))  # stable: a file's own order kept


@pytest.fixture(params=list(GravityPlane), ids=lambda p: p.value)
def plane(request):
    return request.param


# --- LIMBCTL_COMPILE_REPORT=1 (or =PATH.json): which Numba dispatchers compile inside each test ------
# On a cold cache after `limbctl precompile`, every compile a test pays for is a kernel precompile
# does not cover (or a test calling it with other types); this lists them per test, slowest first,
# with each compile's own seconds (its callees' compiles, reported on their own, taken out).
_COMPILE_REPORT = os.environ.get("LIMBCTL_COMPILE_REPORT", "")
_compiles = {}  # test id -> [(dispatcher, argument types, own seconds)]


if _COMPILE_REPORT:
    import time as _time

    from numba.core import event as _numba_event

    class _CompileListener(_numba_event.Listener):
        """Times each ``numba:compile`` event (they nest: a caller's compile types its callees)."""

        def __init__(self):
            self.stack = []  # [start, seconds of nested compiles]
            self.test = "(collection)"

        def on_start(self, ev):
            self.stack.append([_time.perf_counter(), 0.0])

        def on_end(self, ev):
            t0, nested = self.stack.pop()
            total = _time.perf_counter() - t0
            if self.stack:
                self.stack[-1][1] += total
            d = ev.data["dispatcher"]
            name = f"{d.py_func.__module__}.{d.py_func.__qualname__}"
            args = "(" + ", ".join(str(a) for a in ev.data["args"]) + ")"
            _compiles.setdefault(self.test, []).append((name, args, total - nested))

    _listener = _CompileListener()
    _numba_event.register("numba:compile", _listener)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _listener.test = item.nodeid
        yield
        _listener.test = "(between tests)"

    # on pytest-xdist's workers (`make test`'s -n 2) each worker sends its compiles to the controller, which reports
    def pytest_sessionfinish(session):
        out = getattr(session.config, "workeroutput", None)
        if out is not None:
            out["limbctl_compiles"] = _compiles

    @pytest.hookimpl(optionalhook=True)
    def pytest_testnodedown(node, error):
        for test, cs in getattr(node, "workeroutput", {}).get("limbctl_compiles", {}).items():
            _compiles.setdefault(test, []).extend(tuple(c) for c in cs)

    def pytest_terminal_summary(terminalreporter):
        rows = sorted(((sum(c[2] for c in cs), test, cs) for test, cs in _compiles.items()), reverse=True)
        w = terminalreporter.write_line
        w(f"Numba compiles inside the tests: {sum(r[0] for r in rows):.1f} s in {len(rows)} tests")
        for total, test, cs in rows:
            w(f"{total:7.1f} s  {test}")
            for name, args, s in sorted(cs, key=lambda c: -c[2]):
                w(f"           {s:6.1f} s  {name}{args}")
        if _COMPILE_REPORT != "1":
            import json

            with open(_COMPILE_REPORT, "w") as fh:
                json.dump({test: cs for _, test, cs in rows}, fh, indent=1)
