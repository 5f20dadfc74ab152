"""``limbctl precompile``: compile every Numba kernel the shipped commands use, ahead."""

from __future__ import annotations


def _elbow(**overrides):
    from limbctl.experiments import elbow_extension as ex

    return ex.run(ex.config(duration=0.002, **overrides), warm_up=False)


LAW_STEP = 5
"""The step of the law on MuJoCo's muscles, which :func:`precompile` runs first in a second process (and the next,
the law on the ground, after it there: the same ``run_periods``, loaded, and the ground's own kernels)."""

SHARED_ORDER = ((4,), (7,), (3, 1, 2))
"""The other steps, in the order the two processes take them (:func:`precompile`), in units: each process, when free,
takes the next unit no process has claimed, so the second one, done with the law, takes the last one if the first
has not reached it (the two processes' CPU seconds vary with the machine's load, 225 and 223 s on a quiet
machine, 254 and 283 s loaded: a fixed split leaves one core idle when the law's process is the shorter). A unit's steps share kernels (the elbow's and the avatar's loop, e.g.
``pair_law.pair_period_plant``): split between the processes they compiled those twice (the minimum-jerk step ~13 s
of CPU instead of 0). The avatar on the ground (step 4) first: it compiles ``ground.ground_allocation``, which the
law's ``run_periods`` calls with the same types (one signature: ``pair_law.pair_ground_arrays``' ``dof_ctl`` is
writable, as ``run_periods``' own), and the law's process, which reaches that call ~100 s of CPU into its own
compile, about when this step has written it, loads it from the cache (~24 s of CPU saved; if it comes first, it
compiles it again, as each process compiled its own signature before). Then the longest, the bench's elbow loops."""


LAW_PROCESS = """from limbctl.cli.precompile import second_process
second_process({claims!r})
"""
"""The second process's program (:func:`second_process`)."""


def _steps():
    """The steps of :func:`precompile`: ``(what, run)`` each, numbered from 1 in this order."""
    from limbctl.control.controller import Allocation, Linearization
    from limbctl.experiments import avatar_motion as am
    from limbctl.loop.precompile import warm_elbow_batch, warm_ground_law, warm_mujoco_law
    from limbctl.reference.targets import ReferenceMode

    return [
        ("the elbow (reproduce, simulate)", lambda: (
            _elbow(), _elbow(linearization=Linearization.PLANNED), _elbow(allocation=Allocation.PINV))),
        ("the minimum-jerk reference (experiment velocity)",
         lambda: _elbow(reference=ReferenceMode.MINJERK, move_duration=0.5)),
        ("the avatar's compiled loop (animate, track, serve)",
         lambda: am.run(am.config(motion="throw", duration=0.002), warm_up=False)),
        ("the avatar on the ground (animate, track --root physics)",
         lambda: am.run(am.config(motion="wave", duration=0.002, root=am.RootMode.PHYSICS), warm_up=False)),
        ("the law on MuJoCo's muscles (animate --model, serve --model)", warm_mujoco_law),
        ("the law on the ground, MyoSuite's legs standing (track --model --mot/--bvh, serve --model --mot)",
         warm_ground_law),
        ("the bench's elbow loops: single limb, batch as lanes and limb by limb (bench)", warm_elbow_batch),
    ]


def _run_step(steps, i, log, where=""):
    """Step ``i`` (from 1) of ``steps``, a progress line before and after (its wall and this process's CPU
    seconds: on a shared machine the wall clock counts the others' load)."""
    import time

    from limbctl import interrupts

    what, fn = steps[i - 1]
    t0, cpu0 = time.perf_counter(), time.process_time()
    log(f"precompile {i}/{len(steps)}: {what}{', in the second process' if where else ''} ...")
    fn()
    interrupts.check()  # a Ctrl-C swallowed while Numba wrote its cache stops here, not after every step
    log(f"precompile {i}/{len(steps)}: done{where} in {time.perf_counter() - t0:.1f} s "
        f"({time.process_time() - cpu0:.1f} s of CPU)")


def _claim(claims: str, i: int) -> bool:
    """Claim step ``i`` in the folder ``claims`` (a file created exclusively: one process gets it)."""
    import os

    try:
        os.close(os.open(os.path.join(claims, str(i)), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def _run_shared(steps, claims: str, log, where=""):
    """The :data:`SHARED_ORDER` units no other process has claimed, in that order."""
    for unit in SHARED_ORDER:
        if _claim(claims, unit[0]):
            for i in unit:
                _run_step(steps, i, log, where)


def second_process(claims: str) -> None:
    """The second process of :func:`precompile`: steps :data:`LAW_STEP` and the next, then what is left of
    :data:`SHARED_ORDER` (claimed in the folder ``claims``), each one's wall and CPU seconds printed as the first
    process prints its own (the two processes' CPU seconds are what to balance: the longer bounds ``precompile``'s
    wall on two cores, and the check in a fresh process after both only loads, when nothing was lost). With
    ``LIMBCTL_COMPILE_REPORT`` set (as for the tests' compile report, ``tests/conftest.py``), where the law's
    compile went (:func:`compile_breakdown` of ``run_periods``)."""
    import os

    from limbctl.control.law import run_periods

    def log(m):
        print(m, flush=True)

    steps = _steps()
    for i in (LAW_STEP, LAW_STEP + 1):
        _run_step(steps, i, log, " in the second process")
        if os.environ.get("LIMBCTL_COMPILE_REPORT") and i == LAW_STEP:
            print(compile_breakdown(run_periods), flush=True)
    _run_shared(steps, claims, log, " in the second process")


def compile_breakdown(dispatcher) -> str:
    """Where the compiles of the njit ``dispatcher`` in this process went, one line per signature: Numba's own
    timers (``compiler_lock``: the whole compile, its callees' included; ``llvm_lock``: LLVM's optimization and
    code generation) and its compiler passes' seconds, longest first (``nopython_type_inference`` is the typing,
    ``native_lowering`` the lowering to LLVM IR and LLVM's work, ``inline_inlinables`` the ``inline="always"``
    callees' IR inlined). A signature loaded from the cache has none of these (said so)."""
    lines = []
    for sig in dispatcher.signatures:
        md = dispatcher.overloads[sig].metadata or {}
        timers, passes = md.get("timers"), md.get("pipeline_times", {}).get("nopython")
        name = f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}"
        if not timers or not passes:
            lines.append(f"compile of {name}: loaded from the cache (no compile timers)")
            continue
        runs = sorted(((v.run, k.split("_", 1)[1]) for k, v in passes.items()), reverse=True)
        top = ", ".join(f"{k} {s:.1f}" for s, k in runs[:5])
        out = timers["compiler_lock"] - sum(s for s, _ in runs)
        lines.append(f"compile of {name}: {timers['compiler_lock']:.1f} s (LLVM {timers['llvm_lock']:.1f} s); "
                     f"passes, s: {top}; the other {max(len(runs) - 5, 0)} {sum(s for s, _ in runs[5:]):.1f}; "
                     f"outside them {out:.1f}")
    return "\n".join(lines)


def precompile(log=print, parallel: bool = True) -> float:
    """Compile every Numba kernel the shipped commands use, ahead, and return the seconds it took.

    Numba compiles each kernel on its first call and caches it under ``__pycache__``; on a
    fresh install that first call costs seconds to minutes, which a first run would otherwise
    spend inside its own timing. This runs each command's loops for two control periods, a
    progress line per step: the elbow's (measured and planned linearization, select and pinv;
    ``experiment osu2004``'s trials too), the minimum-jerk reference, the avatar's compiled loop
    (``animate``, ``track``, ``serve``), the avatar on the ground (``--root physics``: the pairs in the ground
    law's allocation) and the law on MuJoCo's muscles on the smallest model
    (:func:`limbctl.loop.precompile.warm_mujoco_law`) and on the ground (MyoSuite's legs standing,
    :func:`limbctl.loop.precompile.warm_ground_law`), so later runs only load the cache. ``tests/test_precompile.py``
    checks that the commands then compile nothing new. Of ``limbctl bench``, the elbow's loops
    (single limb, batch; :func:`limbctl.loop.precompile.warm_elbow_batch`); its other cases warm up
    before they time (its peers' loops, the allocation table's solvers), and its start-up row times
    the compile itself, in an empty cache.

    ``parallel`` (the default; ``limbctl precompile --serial`` turns it off): the law on MuJoCo's muscles
    compiles first in a second process beside the other steps (the machine's two cores), each process then taking
    the next unit of :data:`SHARED_ORDER` no other has claimed; then a fresh process runs every step serially from
    the cache, which loads in seconds and compiles anything the concurrent cache writes lost.
    """
    import subprocess
    import sys
    import tempfile
    import time

    from limbctl.errors import LimbctlError

    steps = _steps()
    t_all, cpu_all = time.perf_counter(), time.process_time()
    if not parallel:
        for i in range(1, len(steps) + 1):
            _run_step(steps, i, log)
    else:
        # the law on MuJoCo's muscles (its run_periods, the longest compile) first in a second process, the legs on
        # the ground (the same run_periods) after it there; the other steps (SHARED_ORDER) in this one, the second
        # taking those left when it is done. Then a fresh process loads every step from the cache, and compiles
        # whatever a concurrent cache-index write lost (Numba rewrites a function's index whole: two processes
        # adding different signatures of one function at once could keep only one) -- seconds when nothing was lost
        with tempfile.TemporaryDirectory(prefix="limbctl-precompile-") as claims:
            law = subprocess.Popen([sys.executable, "-c", LAW_PROCESS.format(claims=claims)])
            try:
                _run_shared(steps, claims, log)
                if law.wait() != 0:
                    raise LimbctlError(f"precompile: the second process (steps {LAW_STEP}-{LAW_STEP + 1}/{len(steps)} "
                                       f"and the shared units it took) failed (exit status {law.returncode})")
            finally:
                if law.poll() is None:
                    law.kill()
                    law.wait()
        log(f"precompile: every step again in a fresh process, from the cache ...")
        check = subprocess.run([sys.executable, "-m", "limbctl.cli", "precompile", "--serial"])
        if check.returncode != 0:
            raise LimbctlError(f"precompile: the check in a fresh process failed (exit status {check.returncode})")
    total = time.perf_counter() - t_all
    log(f"precompile: kernels compiled (or already cached) in {total:.1f} s ({time.process_time() - cpu_all:.1f} s "
        "of CPU in this process); later runs load them from the cache")
    return total
