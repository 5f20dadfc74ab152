"""The cost of ``MuscleLoop.control(state, reference_row)`` over the law itself (issue 18, item 5: at most
:data:`CONTROL_OVERHEAD_TARGET_US`), a row of ``limbctl bench`` (it was ``scripts/time_control.py``).

At one held state (the reference its own pose) of a MuJoCo muscle model, ``rounds`` rounds, each calling back
to back and timing apart: ``law_period`` from Python (the compiled period the loop runs: ``run_periods`` on
one row, not stepped, through the compiled entry ``control`` calls, ``ControlArgs.kernel``), MuJoCo's
``mj_step1`` from a compiled function (as ``run_periods`` calls it, by symbol), ``control_period`` from
Python (``run_periods`` on ``control``'s row, ``K_CONTROL``: the checks, ``mj_step1``, ``law_period``; the
key keeps its name) and ``loop.control``. Reported: each call's median, and the
medians of the per-round differences: a round's four calls share the machine's load, so a busy machine
shifts them alike and the difference stays (the medians of the calls themselves drift with the load).

``overhead_us`` (``control - law_period - mj_step1``) is the figure the target is about: what ``control``
costs a caller beyond the law and the ``mj_step1`` that MuJoCo's own ``mj_step`` repeats; ``method_us``
(``control - control_period``) is the Python method's share of it.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from limbctl.mjlib import mj_step1

CONTROL_OVERHEAD_TARGET_US = 2.0
"""Issue 18 (item 5): ``loop.control`` may cost at most this over the law itself [us per call]."""
ROUNDS = 200_000
"""Rounds of the full bench (``--quick``: :data:`QUICK_ROUNDS`) [-]: the medians settle to 0.01 us."""
QUICK_ROUNDS = 20_000
MODEL = "myo:elbow_1dof6muscles"
"""The model measured: MyoSuite's elbow (1 DOF, 6 muscles), the README's example."""


@njit(cache=True, fastmath=False)
def step1(ma, da):
    """MuJoCo's ``mj_step1`` called by symbol, as ``run_periods`` calls it (no bindings in between)."""
    mj_step1(ma, da)


def control_overhead(spec: str = MODEL, rounds: int = ROUNDS) -> dict:
    """Time ``loop.control`` against the law on ``spec`` (module docstring); the row's dict (times [us per
    call]). Raises :class:`limbctl.errors.LimbctlError` if the model cannot be loaded (``myo-sim`` missing)."""
    from limbctl.loop.muscle_loop import LawParams, MuscleLoop
    from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

    m = load_mjmodel(spec)
    loop = MuscleLoop(MuJoCoModel.from_mjmodel(m), LawParams())
    mdl = loop.model
    state = loop.start()
    d = state.data
    row = np.ascontiguousarray(np.stack([mdl.controlled_positions(d.qpos), np.zeros(mdl.n_c), np.zeros(mdl.n_c)]))
    loop.control(state, row)  # compiles, and fills the arguments control caches
    # control's own arguments of run_periods (MuscleLoop._control_setup): the model and data before the
    # row, the law's, one period's and the joints' ranges after it (k_last K_CONTROL); law_period: the same with
    # k_last 0 (the period alone, recorded, not stepped: the Python-stepped path's call)
    # run_periods through the entry control calls (its compiled entry for these types, no per-call typing)
    pre, post, run_periods = loop._control.before_row, loop._control.after_row, loop._control.kernel
    ma, da = pre[0], pre[1]
    from limbctl.control.law import K_CONTROL
    from limbctl.loop.muscle_loop import AFTER_ROW_K_LAST as K
    assert post[K] == K_CONTROL, "ControlArgs.after_row's k_last moved: AFTER_ROW_K_LAST"
    law_post = post[:K] + (0,) + post[K + 1:]
    ref = row[None]
    step1(ma, da)
    run_periods(*pre, ref, *law_post)
    run_periods(*pre, ref, *post)
    clock = time.perf_counter_ns
    t = np.empty((rounds, 4))
    for i in range(rounds):  # the measurement itself: one call of each per round, nothing else in between
        t0 = clock()
        run_periods(*pre, ref, *law_post)
        t1 = clock()
        step1(ma, da)
        t2 = clock()
        run_periods(*pre, ref, *post)
        t3 = clock()
        loop.control(state, row)
        t4 = clock()
        t[i] = t1 - t0, t2 - t1, t3 - t2, t4 - t3
    t /= 1e3
    law, s1, cp, ctl = (float(np.median(t[:, j])) for j in range(4))
    over = float(np.median(t[:, 3] - t[:, 0] - t[:, 1]))
    return {"case": f"loop.control over the law, {spec} ({mdl.n_c} controlled DOFs, {mdl.nu} muscles)",
            "model": spec, "rounds": int(rounds),
            "law_period_us": law, "mj_step1_us": s1, "control_period_us": cp, "control_us": ctl,
            "over_law_us": float(np.median(t[:, 3] - t[:, 0])), "overhead_us": over,
            "method_us": float(np.median(t[:, 3] - t[:, 2])),
            "overhead_target_us": CONTROL_OVERHEAD_TARGET_US, "meets_target": bool(over <= CONTROL_OVERHEAD_TARGET_US),
            "what": "medians per call [us]; overhead_us = median over rounds of control - law_period - mj_step1 "
                    "(the mj_step1 is MuJoCo's own work, repeated by the caller's mj_step); method_us = control - "
                    "control_period (the Python method's share)"}


def table_lines(r: dict) -> list[str]:
    """The row as the bench's text table gives it."""
    if "skipped" in r:
        return [f"{r['case']}: skipped ({r['skipped']})"]
    return [f"{r['case']}, medians of {r['rounds']} rounds: loop.control {r['control_us']:.2f} us a call, "
            f"law_period {r['law_period_us']:.2f} us and mj_step1 {r['mj_step1_us']:.2f} us from Python; control "
            f"adds {r['overhead_us']:.2f} us over the two (target <= {r['overhead_target_us']:g} us: "
            f"{'met' if r['meets_target'] else 'not met'}; {r['method_us']:.2f} us of it the Python method)"]
