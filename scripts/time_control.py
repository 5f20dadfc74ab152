"""Per-call cost of ``MuscleLoop.control`` against the compiled law called directly on the same arrays
(issue 18, item 5: at most 2 us over the law). A measurement, not a test.

    PYTHONPATH=src python scripts/time_control.py [MODEL]      (default myo:elbow_1dof6muscles)

At one held state (the reference its own pose), 200,000 rounds, each calling back to back and timing
apart: ``law_period`` from Python (what the compiled loop runs per period), MuJoCo's ``mj_step1`` from a
compiled function (as ``control_period`` calls it), ``control_period`` from Python (the checks,
``mj_step1``, ``law_period``) and ``loop.control``. Reported: each call's median, and the medians of the
per-round differences (a round's calls share the machine's load, so a busy machine shifts them alike).
"""

from __future__ import annotations

import sys
import time

import numpy as np
from numba import njit

from limbctl import LawParams, MuJoCoModel, MuscleLoop
from limbctl.control.law import control_period, law_period
from limbctl.mjlib import mj_step1
from limbctl.plants.mujoco_model import load_mjmodel

ROUNDS = 200_000


@njit
def step1(ma, da):
    """MuJoCo's ``mj_step1`` called by symbol, as ``control_period`` calls it (no bindings in between)."""
    mj_step1(ma, da)


def main(spec: str = "myo:elbow_1dof6muscles") -> None:
    m = load_mjmodel(spec)
    loop = MuscleLoop(MuJoCoModel.from_mjmodel(m), LawParams())
    mdl = loop.model
    state = loop.start()
    d = state.data
    row = np.ascontiguousarray(np.stack([d.qpos[mdl.controlled_qpos], np.zeros(mdl.n_c), np.zeros(mdl.n_c)]))
    loop.control(state, row)  # compile, and the arguments control caches
    pre, post = loop._control[8], loop._control[9]
    (ma, da, MD, D, W, S, x, w), (rng, kp, kd, ki, z, damp_h, h, n_sub, dt) = pre, post
    qr, qdr, qddr = (np.ascontiguousarray(r) for r in row)
    step1(ma, da)
    clock = time.perf_counter_ns
    t = np.empty((ROUNDS, 4))
    for i in range(ROUNDS):
        t0 = clock()
        law_period(ma, da, MD, D, W, S, x, w, qr, qdr, qddr, kp, kd, ki, z, damp_h, h, n_sub, dt)
        t1 = clock()
        step1(ma, da)
        t2 = clock()
        control_period(*pre, row, *post)
        t3 = clock()
        loop.control(state, row)
        t4 = clock()
        t[i] = t1 - t0, t2 - t1, t3 - t2, t4 - t3
    t /= 1e3
    law, s1, cp, ctl = (np.median(t[:, j]) for j in range(4))
    print(f"{spec}: {mdl.n_c} controlled DOFs, {mdl.nu} muscles; medians of {ROUNDS} rounds [us per call]")
    for name, v in (("law_period (from Python)", law), ("mj_step1 (compiled call)", s1),
                    ("control_period (from Python)", cp), ("loop.control", ctl)):
        print(f"  {name:30s} {v:8.3f}")
    for name, v in (("loop.control - law_period", t[:, 3] - t[:, 0]),
                    ("loop.control - law_period - mj_step1", t[:, 3] - t[:, 0] - t[:, 1]),
                    ("loop.control - control_period (the method)", t[:, 3] - t[:, 2])):
        print(f"  {name:44s} {np.median(v):8.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:])
