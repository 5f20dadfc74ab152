"""Allocation speed for ``limbctl bench``: microseconds per solve, from a compiled loop.

Each size runs a trajectory of problems shaped like a limb's (:func:`real_shaped`): the moment arms
scale with a pose and the torque moves smoothly over ``K`` control periods, as in a control loop.
Static optimization is timed warm (multipliers kept from the last period: the loop's case), cold
(every solve from scratch) and on torques out of reach (the least-squares path, warm). The peers
``quadprog`` (Goldfarb-Idnani) and ``daqp`` (dual active set), when installed, solve the same
problems called from Python, as a loop would have to call them; their rows include that call.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from limbctl.control.allocation import (
    AllocatorMode,
    activation_boxes,
    allocate,
    make_work,
)

SIZES = ((6, 1), (6, 2), (6, 4), (20, 1), (20, 4), (20, 10), (20, 20), (63, 1), (63, 4), (63, 10), (63, 20),
         (63, 38))
"""(muscles, controlled DOFs) timed: MyoSuite's elbow (6), a limb (20) and its arm (63 muscles, 38 DOFs)."""


def real_shaped(rng: np.random.Generator, n: int, m: int, biarticular: float = 0.2):
    """``(A, lo, hi)``: ``A = R diag(G)`` ``(n, m)`` with each muscle on DOF ``j mod n`` (moment arm
    1-5 cm of either sign), a fraction ``biarticular`` also on the next DOF, strengths 200-2000 N;
    the activation box of a 10 ms period (tau 10 / 40 ms) around activations in [0, 0.6]."""
    R = np.zeros((n, m))
    for j in range(m):
        i = j % n
        R[i, j] = rng.choice([-1.0, 1.0]) * rng.uniform(0.01, 0.05)
        if n > 1 and rng.random() < biarticular:
            R[(i + 1) % n, j] = rng.choice([-1.0, 1.0]) * rng.uniform(0.01, 0.05)
    a = rng.uniform(0.0, 0.6, m)
    lo, hi = np.empty(m), np.empty(m)
    activation_boxes(a, np.full(m, math.exp(-1.0)), np.full(m, math.exp(-0.25)), lo, hi)
    return R * rng.uniform(200.0, 2000.0, m), lo, hi


def trajectory(rng: np.random.Generator, n: int, m: int, K: int, out_of_reach: bool):
    """``K`` problems ``(As (K, n, m), bs (K, n), lo, hi)`` along a smooth move (or a torque 1-20 N m
    beyond what the box reaches on some DOFs)."""
    A0, lo, hi = real_shaped(rng, n, m)
    x1, x2 = rng.uniform(lo, hi), rng.uniform(lo, hi)
    top = np.maximum(A0 * lo, A0 * hi).sum(axis=1)
    far = A0 @ x1
    far[:: 2] = top[:: 2] + rng.uniform(1.0, 20.0, far[:: 2].shape)
    As, bs = np.empty((K, n, m)), np.empty((K, n))
    for k in range(K):
        s = 0.5 - 0.5 * math.cos(math.pi * k / K)
        As[k] = A0 * (1.0 + 0.1 * math.sin(2.0 * math.pi * k / K))
        bs[k] = far * (1.0 + 0.1 * s) if out_of_reach else As[k] @ ((1.0 - s) * x1 + s * x2)
    return As, bs, lo, hi


@njit(cache=True, fastmath=False)
def _loop(mode, As, bs, lo, hi, w, x, r, work, warm):
    bad = 0
    for k in range(bs.shape[0]):
        if not warm:
            work[0] = 0.0
            work[4] = 0.0
            work[5] = 0.0
        bad += allocate(mode, As[k], bs[k], lo, hi, w, x, r, work) == 2
    return bad


def _time_loop(mode, As, bs, lo, hi, warm: bool, rounds: int) -> float:
    K, n, m = As.shape
    w, x, r, work = np.ones(m), np.zeros(m), np.zeros(n), make_work(n, m)
    _loop(mode, As[:2], bs[:2], lo, hi, w, x, r, work, warm)
    best = np.inf
    for _ in range(rounds):
        x[:] = 0.0
        work[:] = 0.0
        t0 = time.perf_counter()
        _loop(mode, As, bs, lo, hi, w, x, r, work, warm)
        best = min(best, time.perf_counter() - t0)
    return best / K * 1e6


def _time_peer(name: str, As, bs, lo, hi, rounds: int, calls: int = 100):
    try:
        if name == "quadprog":
            import quadprog
        else:
            import daqp
    except ImportError:
        return None
    from ctypes import c_int

    K, n, m = As.shape
    ks = np.linspace(0, K - 1, calls).astype(int)
    P, f = 2.0 * np.eye(m), np.zeros(m)
    sense = np.concatenate([np.zeros(m), np.full(n, 5)]).astype(c_int)  # daqp: equality rows
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for k in ks:
            A, b = As[k], bs[k]
            if name == "quadprog":
                quadprog.solve_qp(P, f, np.hstack([A.T, np.eye(m), -np.eye(m)]), np.concatenate([b, lo, -hi]), n)
            else:
                daqp.solve(P, f, A, np.concatenate([hi, b]), np.concatenate([lo, b]), sense)
        best = min(best, time.perf_counter() - t0)
    return best / calls * 1e6


def scaling_allocation(rng: np.random.Generator, K: int = 500, rounds: int = 3) -> list[dict]:
    """One row per (muscles, DOFs) of :data:`SIZES`: microseconds per solve (best of ``rounds``)."""
    rows = []
    for m, n in SIZES:
        As, bs, lo, hi = trajectory(rng, n, m, K, False)
        Ai, bi, loi, hii = trajectory(rng, n, m, K, True)
        rows.append({
            "muscles": m, "dofs": n,
            "pseudo_inverse_us": _time_loop(AllocatorMode.PSEUDO_INVERSE, As, bs, lo, hi, True, rounds),
            "so_warm_us": _time_loop(AllocatorMode.STATIC_OPTIMIZATION, As, bs, lo, hi, True, rounds),
            "so_cold_us": _time_loop(AllocatorMode.STATIC_OPTIMIZATION, As, bs, lo, hi, False, rounds),
            "so_out_of_reach_us": _time_loop(AllocatorMode.STATIC_OPTIMIZATION, Ai, bi, loi, hii, True, rounds),
            "quadprog_us": _time_peer("quadprog", As, bs, lo, hi, rounds),
            "daqp_us": _time_peer("daqp", As, bs, lo, hi, rounds),
        })
    return rows


def table_lines(rows: list[dict]) -> list[str]:
    """The allocation rows as text."""
    def us(v):
        return f"{v:>9.2f}" if v is not None else f"{'-':>9}"

    lines = [f"{'muscles':>7} {'DOFs':>5} {'pinv':>9} {'SO warm':>9} {'SO cold':>9} {'SO reach':>9} "
             f"{'quadprog':>9} {'daqp':>9}   [us per solve; SO reach: torque out of reach]"]
    lines += [f"{r['muscles']:>7} {r['dofs']:>5} {us(r['pseudo_inverse_us'])} {us(r['so_warm_us'])} "
              f"{us(r['so_cold_us'])} {us(r['so_out_of_reach_us'])} {us(r['quadprog_us'])} {us(r['daqp_us'])}"
              for r in rows]
    return lines
