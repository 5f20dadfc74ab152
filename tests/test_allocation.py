"""The allocation kernels (limbctl.control.allocation) against independent solvers and closed forms.

References: SciPy's SLSQP at ftol 1e-13 for the equality-constrained problem (SO), SciPy's
``lsq_linear`` (BVLS, tol 1e-15) for the least-squares torque of an infeasible one, ``np.linalg.pinv``
for eq. 5, and :func:`limbctl.control.controller.allocate_pair` for the pair's closed form.
"""

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest
from numba import njit
from scipy.optimize import lsq_linear, minimize

from limbctl.control.allocation import (
    STATUS_EXACT,
    AllocatorMode,
    STATUS_INFEASIBLE,
    STATUS_ITERATION_LIMIT,
    activation_boxes,
    allocate,
    make_work,
    pseudo_inverse,
    pseudo_inverse_toward,
    static_optimization,
    static_optimization_toward,
)
from limbctl.bench.allocation import real_shaped  # limb-shaped random problems (R diag(G), box)
from limbctl.control.pair_law import allocate_pair
from limbctl.errors import LimbctlError
from limbctl.plants.activation import excitation_update


class Solved(NamedTuple):
    activation: np.ndarray
    residual: np.ndarray
    status: int


def solve(A, b, lo, hi, w=None, toward=None, kernel=static_optimization):
    """One cold solve of a kernel from a box-clipped zero start (the retired ``Allocator.solve``, here for
    the tests alone: the loops call the kernels)."""
    A = np.ascontiguousarray(A, dtype=float)
    n, m = A.shape
    b, lo, hi = (np.ascontiguousarray(v, dtype=float).reshape(-1) for v in (b, lo, hi))
    w = np.ones(m) if w is None else np.ascontiguousarray(w, dtype=float)
    x, r, work = np.clip(np.zeros(m), lo, hi), np.empty(n), make_work(n, m)
    if toward is None:
        st = kernel(A, b, lo, hi, w, x, r, work)
    else:
        st = static_optimization_toward(A, b, lo, hi, w, np.ascontiguousarray(toward, dtype=float), x, r, work)
    return Solved(x, r, int(st))


def f0_weights(f0):
    """``w_j = F0_j / mean(F0)``: an activation costs in proportion to the muscle's strength."""
    f0 = np.asarray(f0, float)
    return f0 / f0.mean()


def excitations(a, x, ea, ed):
    """The pair law's inverse activation per muscle, clipped to [0, 1]."""
    return np.array([min(max(excitation_update(a[j], x[j], ea[j], ed[j]), 0.0), 1.0) for j in range(a.shape[0])])


def pair_select(A, b, lo, hi):
    """The pulling muscle of each pair in activations (:func:`limbctl.control.pair_law.pair_targets`'s closed
    form from the box's lower end), clipped to the box: the reference the pair law is checked against."""
    n = A.shape[0]
    x = np.empty(2 * n)
    for i in range(n):
        g1, g2 = A[i, 2 * i], A[i, 2 * i + 1]
        t1, t2 = lo[2 * i], lo[2 * i + 1]
        dT = b[i] - g1 * t1 - g2 * t2
        if dT > 0.0:
            t1 = hi[2 * i] if g1 <= 1e-12 else t1 + dT / g1
        elif dT < 0.0:
            t2 = hi[2 * i + 1] if g2 >= -1e-12 else t2 + dT / g2
        x[2 * i], x[2 * i + 1] = min(max(t1, lo[2 * i]), hi[2 * i]), min(max(t2, lo[2 * i + 1]), hi[2 * i + 1])
    return Solved(x, A @ x - b, STATUS_EXACT)


def slsqp(A, b, lo, hi, w):
    """The reference optimum of (SO) by SciPy's SLSQP at a tight tolerance."""
    x0 = np.clip(np.linalg.pinv(A) @ b, lo, hi)
    res = minimize(lambda x: w @ x**2, x0, jac=lambda x: 2 * w * x, bounds=list(zip(lo, hi)), method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda x: A @ x - b, "jac": lambda x: A}],
                   options={"ftol": 1e-13, "maxiter": 2000})
    # status 8 ("positive directional derivative") is SLSQP stalling at the optimum within its precision
    assert res.success or res.status == 8, res.message
    assert np.abs(A @ res.x - b).max() < 1e-8 * (1 + np.abs(b).max())  # the reference itself met the torque
    return res.x


SIZES = [(1, 6), (2, 6), (4, 5), (4, 20), (10, 63), (38, 63)]


# --- exactness ------------------------------------------------------------------------------------

@pytest.mark.parametrize("n,m", SIZES)
def test_feasible_matches_slsqp(n, m):
    """Random feasible problems: objective equal to SLSQP's to 1e-6 relative (the issue's bar), torque met."""
    rng = np.random.default_rng(100 + 7 * n + m)
    for uniform in (True, False):
        for _ in range(4):
            A, lo, hi = real_shaped(rng, n, m)
            b = A @ rng.uniform(lo, hi)  # reachable by construction
            f0 = rng.uniform(200.0, 2000.0, m)
            w = np.ones(m) if uniform else f0_weights(f0)
            res = solve(A, b, lo, hi, w)
            assert res.status == STATUS_EXACT
            assert np.all(res.activation >= lo) and np.all(res.activation <= hi)
            # the solver's own tolerance is 1e-10 of the torque scale (EQ_RTOL)
            np.testing.assert_allclose(A @ res.activation, b, rtol=0, atol=1e-9 * (np.abs(A).sum(axis=1).max()))
            # the residual returned is the solution's own (the Newton loop's last check of it, not recomputed):
            # A x - b to rounding (1e-12 of the torque scale, a few ulps of the row sums)
            np.testing.assert_allclose(res.residual, A @ res.activation - b, rtol=0,
                                       atol=1e-12 * (np.abs(b).max() + np.abs(A).sum(axis=1).max()))
            ref = slsqp(A, b, lo, hi, w)
            # the criterion; ours is never worse than the reference beyond rounding
            np.testing.assert_allclose(w @ res.activation**2, w @ ref**2, rtol=1e-6)
            assert w @ res.activation**2 <= w @ ref**2 * (1 + 1e-9)


def lexicographic_reference(A, b, lo, hi, w):
    """The least-squares torque by ``lsq_linear`` (BVLS), then an effort reaching it: SLSQP from the
    least-squares point (feasible), which may stall on this face but stays feasible."""
    ls = lsq_linear(A, b, bounds=(lo, hi), method="bvls", tol=1e-15)
    y = A @ ls.x
    res = minimize(lambda x: w @ x**2, ls.x, jac=lambda x: 2 * w * x, bounds=list(zip(lo, hi)), method="SLSQP",
                   constraints=[{"type": "eq", "fun": lambda x: A @ x - y, "jac": lambda x: A}],
                   options={"ftol": 1e-13, "maxiter": 2000})
    ok = np.abs(A @ res.x - y).max() < 1e-9 * (1 + np.abs(y).max()) and np.all(res.x >= lo - 1e-12) \
        and np.all(res.x <= hi + 1e-12)
    return ls, (res.x if ok else ls.x), ok


def out_of_reach(rng, A, lo, hi):
    """A torque that some DOFs cannot reach in the box (beyond ``sum_j max(A_ij lo_j, A_ij hi_j)`` or
    below the matching minimum) and the others can."""
    n = A.shape[0]
    b = A @ rng.uniform(lo, hi)
    top = np.maximum(A * lo, A * hi).sum(axis=1)
    bot = np.minimum(A * lo, A * hi).sum(axis=1)
    far = rng.random(n) < 0.4
    far[rng.integers(n)] = True
    up = rng.random(n) < 0.5
    b[far & up] = top[far & up] + rng.uniform(1.0, 20.0, n)[far & up]
    b[far & ~up] = bot[far & ~up] - rng.uniform(1.0, 20.0, n)[far & ~up]
    return b


@pytest.mark.parametrize("n,m", SIZES)
def test_infeasible_residual_is_least_squares(n, m):
    """Torques out of reach: the residual norm equals lsq_linear's optimum to 1e-6 and, among the
    least-squares points, the effort is the least (the lexicographic problem), to 1e-6."""
    rng = np.random.default_rng(200 + 7 * n + m)
    for _ in range(4):
        A, lo, hi = real_shaped(rng, n, m)
        b = out_of_reach(rng, A, lo, hi)
        res = solve(A, b, lo, hi)
        ls, ref, converged = lexicographic_reference(A, b, lo, hi, np.ones(m))
        assert res.status == STATUS_INFEASIBLE
        assert np.all(np.isfinite(res.activation)) and np.all(res.activation >= lo) and np.all(res.activation <= hi)
        np.testing.assert_allclose(np.linalg.norm(res.residual), np.linalg.norm(ls.fun), rtol=1e-6)
        np.testing.assert_allclose(res.residual, A @ res.activation - b, rtol=0, atol=1e-12 * np.abs(b).max())
        # the second level: no more effort than the reference's at the least-squares torque (SLSQP's, or
        # the least-squares point itself where SLSQP stalls)
        assert res.activation @ res.activation <= ref @ ref * (1 + 1e-6)
        if converged:  # and equal to SLSQP's optimum there (the 1e-6)
            np.testing.assert_allclose(res.activation @ res.activation, ref @ ref, rtol=1e-6)


def test_warm_start_same_answer():
    """A sequence of slowly moving problems (a pose changing): warm-started solves equal cold ones."""
    rng = np.random.default_rng(3)
    A0, lo, hi = real_shaped(rng, 10, 63)
    x_target = rng.uniform(lo, hi)
    n, m = A0.shape
    w = np.ones(m)
    x_w, r_w, work_w = np.zeros(m), np.zeros(n), make_work(n, m)
    for k in range(30):
        A = A0 * (1.0 + 0.05 * math.sin(0.2 * k))
        b = A @ x_target * (1.0 + 0.3 * math.sin(0.1 * k))
        st_w = static_optimization(A, b, lo, hi, w, x_w, r_w, work_w)
        x_c, r_c = np.zeros(m), np.zeros(n)
        st_c = static_optimization(A, b, lo, hi, w, x_c, r_c, make_work(n, m))
        assert st_w == st_c
        # both are the unique optimum, each to the solver's 1e-10 torque tolerance
        np.testing.assert_allclose(x_w, x_c, rtol=0, atol=1e-8)
        # the warm solve's residual is its solution's (to rounding of the torque scale)
        np.testing.assert_allclose(r_w, A @ x_w - b, rtol=0, atol=1e-12 * np.abs(A).sum(axis=1).max())
    assert work_w[1] <= 3  # warm: the last solve took few Newton steps
    # out of reach, moving: the warm path (last least-squares point, last multipliers) = the cold one
    b_far = out_of_reach(rng, A0, lo, hi)
    for k in range(30):
        A = A0 * (1.0 + 0.05 * math.sin(0.2 * k))
        b = b_far * (1.0 + 0.1 * math.sin(0.1 * k))
        st_w = static_optimization(A, b, lo, hi, w, x_w, r_w, work_w)
        x_c, r_c = np.zeros(m), np.zeros(n)
        st_c = static_optimization(A, b, lo, hi, w, x_c, r_c, make_work(n, m))
        assert st_w == st_c == STATUS_INFEASIBLE
        np.testing.assert_allclose(r_w, r_c, rtol=0, atol=1e-9)  # the unique least-squares residual
        np.testing.assert_allclose(x_w, x_c, rtol=0, atol=1e-8)  # the unique least-effort point among those
    assert work_w[3] == 0  # the last one needed no active-set fallback


def test_degenerate_problems_never_nan():
    """A zero column, a zero row, dependent rows (consistent or not), a pinned muscle, an all-zero A:
    always finite, in the box, with the least-squares residual."""
    rng = np.random.default_rng(4)
    A, lo, hi = real_shaped(rng, 4, 12)
    x_in = rng.uniform(lo, hi)
    cases = {}
    Z = A.copy()
    Z[:, 3] = 0.0
    cases["zero column"] = (Z, Z @ x_in)
    Z = A.copy()
    Z[2] = 0.0
    cases["zero row, b=0"] = (Z, Z @ x_in)
    b = Z @ x_in
    b[2] = 5.0
    cases["zero row, b!=0"] = (Z, b)
    D = A.copy()
    D[3] = 2.0 * D[1]
    cases["dependent rows, consistent"] = (D, D @ x_in)
    b = D @ x_in
    b[3] += 3.0
    cases["dependent rows, inconsistent"] = (D, b)
    cases["all zero"] = (np.zeros_like(A), np.ones(4))
    for name, (M, b) in cases.items():
        lo2, hi2 = lo.copy(), hi.copy()
        lo2[5] = hi2[5] = 0.3  # a muscle pinned by its box
        res = solve(M, b, lo2, hi2)
        assert np.all(np.isfinite(res.activation)) and np.all(np.isfinite(res.residual)), name
        assert np.all(res.activation >= lo2) and np.all(res.activation <= hi2), name
        # the least-squares optimum: the better of SciPy's BVLS and TRF (with the pinned muscle, lo == hi,
        # BVLS can stop at a worse point: 17.6 against 11.4 N m on one draw; TRF then agrees to 2e-11)
        opt = min(np.linalg.norm(lsq_linear(M, b, bounds=(lo2, np.nextafter(hi2, np.inf)), method=meth,
                                            tol=1e-15).fun) for meth in ("bvls", "trf"))
        # residual norm as the least-squares optimum (1e-6 relative, 1e-9 N m when both vanish)
        np.testing.assert_allclose(np.linalg.norm(res.residual), opt, rtol=1e-6, atol=1e-9, err_msg=name)
        want = STATUS_EXACT if opt < 1e-9 else STATUS_INFEASIBLE
        assert res.status == want, name
    # a NaN reaching the kernel itself (a diverging plant upstream): x stays finite in the box, flagged
    n, m = A.shape
    x, r = np.full(m, np.nan), np.zeros(n)
    bad = A.copy()
    bad[0, 0] = np.nan
    st = static_optimization(bad, np.ones(n), lo, hi, np.ones(m), x, r, make_work(n, m))
    assert st == STATUS_ITERATION_LIMIT and np.all(np.isfinite(x)) and np.all((x >= lo) & (x <= hi))


# --- the classic checks ---------------------------------------------------------------------------

def test_synergists_share_load_by_strength():
    """Three synergists with the same moment arm ``r`` and strengths ``G_j`` (torque per activation),
    one antagonist, torque ``tau`` within reach:

    KKT of ``min sum w_j a_j^2, sum G_j a_j = tau``: ``2 w_j a_j = lam G_j``, so
    ``a_j = tau (G_j / w_j) / sum_k (G_k^2 / w_k)`` for the muscles off their bounds, and the
    antagonist (``G < 0``) stays at its lower bound 0.

    - ``w = 1`` (UNIFORM): ``a_j`` in proportion to ``G_j``; forces ``a_j F0_j`` go as ``F0_j^2``.
    - ``w_j ~ F0_j`` (F0): equal activations ``a = tau / sum G_k``; forces in proportion to ``F0_j``:
      synergists share the load in proportion to their strength.
    """
    r = 0.03
    f0 = np.array([300.0, 600.0, 1200.0, 800.0])
    A = np.array([[r * f0[0], r * f0[1], r * f0[2], -r * f0[3]]])
    tau = 20.0
    lo, hi = np.zeros(4), np.ones(4)
    a_u = solve(A, [tau], lo, hi).activation
    G = A[0, :3]
    np.testing.assert_allclose(a_u[:3], tau * G / (G @ G), rtol=1e-12)  # closed form, rounding only
    assert a_u[3] == 0.0
    res = solve(A, [tau], lo, hi, f0_weights(f0))
    np.testing.assert_allclose(res.activation[:3], tau / G.sum(), rtol=1e-12)
    force = res.activation[:3] * f0[:3]
    np.testing.assert_allclose(force / force.sum(), f0[:3] / f0[:3].sum(), rtol=1e-12)




def myo_problem(name, qpos):
    """``(A, b, lo, hi, f0)`` of a MyoSuite model held still at ``qpos`` under gravity: ``R`` from
    MuJoCo's ``actuator_moment`` (``qfrc_actuator = R F``), ``F = F_p + G a`` from ``actuator_force`` at
    ``act = 0`` and ``act = 1``, and ``b = qfrc_inverse - R F_p`` at ``qvel = qacc = 0`` (gravity and
    passive forces); the box is [0, 1]."""
    myo_sim = pytest.importorskip("myo_sim")
    mujoco = pytest.importorskip("mujoco")
    path = Path(myo_sim.__file__).parent / "models" / name
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.qvel[:] = 0.0
    F = []
    for act in (0.0, 1.0):
        d.act[:] = act
        mujoco.mj_forward(m, d)
        F.append(d.actuator_force.copy())
    Rt = np.zeros((m.nu, m.nv))
    mujoco.mju_sparse2dense(Rt, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)
    R = Rt.T
    d.qacc[:] = 0.0
    mujoco.mj_inverse(m, d)
    b = d.qfrc_inverse - R @ F[0]
    f0 = m.actuator_gainprm[:, 2].copy()
    return R * (F[1] - F[0]), b, np.zeros(m.nu), np.ones(m.nu), f0


@pytest.mark.parametrize("weights", ["uniform", "f0"])
def test_myosuite_elbow_held_pose(weights):
    """MyoSuite's elbow (1 DOF, 6 muscles) held at 60 deg against gravity: activations non-negative,
    ``sum w a^2`` as small as SLSQP finds (1e-6), the torque met, and the 1-DOF KKT closed form:
    ``a_j = max(0, lam A_j / w_j)``, the muscles pulling the right way share in proportion to
    ``A_j / w_j`` (their strength over their weight), the antagonists relaxed."""
    A, b, lo, hi, f0 = myo_problem("legacy/elbow/myoelbow_1dof6muscles.xml", math.radians(60.0))
    w = np.ones(A.shape[1]) if weights == "uniform" else f0_weights(f0)
    res = solve(A, b, lo, hi, w)
    assert res.status == STATUS_EXACT
    assert np.all(res.activation >= 0.0)
    ref = slsqp(A, b, lo, hi, w)
    np.testing.assert_allclose(w @ res.activation**2, w @ ref**2, rtol=1e-6)
    pull = A[0] * np.sign(b[0]) > 0
    assert pull.sum() >= 2 and (~pull).sum() >= 2  # synergists and antagonists both present
    lam = b[0] / np.sum(A[0, pull] ** 2 / w[pull])
    np.testing.assert_allclose(res.activation[pull], lam * A[0, pull] / w[pull], rtol=1e-9)  # solver tolerance 1e-10
    assert np.all(res.activation[~pull] == 0.0)


@pytest.mark.parametrize("name,q_lo,q_hi", [
    ("legacy/elbow/myoelbow_2dof6muscles.xml", [-1.0, 0.2], [1.4, 2.0]),  # shoulder elevation, elbow
    ("legacy/finger/myofinger_v0.xml", [-0.3, -0.3, 0.1, 0.1], [0.3, 0.9, 0.9, 0.9]),  # 4 DOF, 5 tendons
])
def test_myosuite_random_poses(name, q_lo, q_hi):
    """MyoSuite's elbow with shoulder (2 DOF, 6 muscles) and finger (4 DOF, 5 multi-joint muscles): ``R`` and
    ``G`` from MuJoCo at random poses within the joint ranges, torques from random activations, against
    SLSQP at 1e-6; and out of reach, the residual against lsq_linear at 1e-6."""
    rng = np.random.default_rng(6)
    for _ in range(5):
        A, _, lo, hi, _ = myo_problem(name, rng.uniform(q_lo, q_hi))
        m = A.shape[1]
        b = A @ rng.uniform(0.0, 0.7, m)
        res = solve(A, b, lo, hi)
        assert res.status == STATUS_EXACT
        ref = slsqp(A, b, lo, hi, np.ones(m))
        np.testing.assert_allclose(res.activation @ res.activation, ref @ ref, rtol=1e-6)
        far = out_of_reach(rng, A, lo, hi)
        res = solve(A, far, lo, hi)
        ls = lsq_linear(A, far, bounds=(lo, hi), method="bvls", tol=1e-15)
        assert res.status == STATUS_INFEASIBLE
        np.testing.assert_allclose(np.linalg.norm(res.residual), np.linalg.norm(ls.fun), rtol=1e-6)


# --- the other allocations ------------------------------------------------------------------------

def test_pair_select_equals_controller():
    """On random pair states, the pulling muscle written in activations (this file's reference), through
    the inverse activation dynamics, gives the excitations of the pair law's allocate_pair (SELECT, no
    co-contraction) to 1e-12."""
    rng = np.random.default_rng(7)
    n = 200
    g1 = rng.uniform(0.0, 30.0, n)
    g2 = -rng.uniform(0.0, 30.0, n)
    g1[:5] = 0.0  # a flexor without force (saturated branch)
    g2[5:10] = 0.0
    a = rng.uniform(0.0, 1.0, (n, 2))
    ea, ed = rng.uniform(0.5, 0.99, (n, 2)), rng.uniform(0.5, 0.99, (n, 2))
    T = rng.uniform(-40.0, 40.0, n)
    A = np.zeros((n, 2 * n))
    A[np.arange(n), 2 * np.arange(n)] = g1
    A[np.arange(n), 2 * np.arange(n) + 1] = g2
    lo, hi = np.empty(2 * n), np.empty(2 * n)
    activation_boxes(a.reshape(-1), ea.reshape(-1), ed.reshape(-1), lo, hi)
    res = pair_select(A, T, lo, hi)
    e = excitations(a.reshape(-1), res.activation, ea.reshape(-1), ed.reshape(-1))
    for i in range(n):
        e1, e2, sat, _ = allocate_pair(T[i], g1[i], g2[i], a[i, 0], a[i, 1], ea[i, 0], ed[i, 0], ea[i, 1], ed[i, 1], 0)
        np.testing.assert_allclose(e[2 * i:2 * i + 2], [e1, e2], rtol=0, atol=1e-12)
        if not sat:  # unsaturated pairs meet their torque
            assert abs(res.residual[i]) <= 1e-9 * (1 + abs(T[i]))


def test_pseudo_inverse_is_eq5():
    """Unclipped (a wide box), the pseudo-inverse kernel is ``pinv(A) b`` (the minimum-norm solution, eq. 5);
    with a zero row it drops the row as pinv does."""
    rng = np.random.default_rng(8)
    for n, m in SIZES:
        A, _, _ = real_shaped(rng, n, m)
        b = rng.normal(0.0, 10.0, n)
        big = np.full(m, 1e6)
        res = solve(A, b, -big, big, kernel=pseudo_inverse)
        np.testing.assert_allclose(res.activation, np.linalg.pinv(A) @ b, rtol=1e-9, atol=1e-12)  # conditioning of A A^T
        assert res.status == STATUS_EXACT
    A[1] = 0.0
    res = solve(A, b, -big, big, kernel=pseudo_inverse)
    np.testing.assert_allclose(res.activation, np.linalg.pinv(A) @ b, rtol=1e-9, atol=1e-12)
    assert res.status == STATUS_INFEASIBLE  # the zero row's torque is not met


def test_pseudo_inverse_is_the_controllers_pinv():
    """With ``tau_act = tau_deact`` (Table 1), eq. 5 in activations about ``c = a E`` with
    ``w = (1 - E)^-2`` is the controller's PINV in excitations (allocate_pair mode 1) to 1e-12."""
    rng = np.random.default_rng(11)
    n = 100
    g1, g2 = rng.uniform(0.5, 30.0, n), -rng.uniform(0.5, 30.0, n)
    a = rng.uniform(0.0, 1.0, (n, 2))
    E = rng.uniform(0.5, 0.99, (n, 2))
    T = rng.uniform(-40.0, 40.0, n)
    for i in range(n):
        A = np.array([[g1[i], g2[i]]])
        lo, hi = np.empty(2), np.empty(2)
        activation_boxes(a[i], E[i], E[i], lo, hi)
        x, r = np.empty(2), np.empty(1)
        pseudo_inverse_toward(A, T[i:i + 1], lo, hi, (1.0 - E[i]) ** -2, a[i] * E[i], x, r, make_work(1, 2))
        e = excitations(a[i], x, E[i], E[i])
        e1, e2, _, _ = allocate_pair(T[i], g1[i], g2[i], a[i, 0], a[i, 1], E[i, 0], E[i, 0], E[i, 1], E[i, 1], 1)
        np.testing.assert_allclose(e, [e1, e2], rtol=0, atol=1e-12)  # rounding of 1/(1-E) <= 50


def test_cocontraction_toward_level():
    """``static_optimization_toward`` with ``c = k`` meets the torque exactly and, off the bounds, is
    the closed form ``x = c + W^-1 A^T (A W^-1 A^T)^-1 (b - A c)``: the co-contraction level k plus
    the least correction that gives the torque."""
    rng = np.random.default_rng(9)
    A, _, _ = real_shaped(rng, 3, 12)
    n, m = A.shape
    lo, hi = np.zeros(m), np.ones(m)
    c = np.full(m, 0.4)
    b = A @ rng.uniform(0.35, 0.45, m)
    w = np.ones(m)
    x, r = np.zeros(m), np.zeros(n)
    st = static_optimization_toward(A, b, lo, hi, w, c, x, r, make_work(n, m))
    assert st == STATUS_EXACT
    want = c + A.T @ np.linalg.solve(A @ A.T, b - A @ c)
    assert np.all((want > 0) & (want < 1))  # the closed form applies (no bound active)
    np.testing.assert_allclose(x, want, rtol=0, atol=1e-10)
    res = solve(A, b, lo, hi, toward=c)  # the same kernel from a cold start
    np.testing.assert_allclose(res.activation, want, rtol=0, atol=1e-10)
    plain = solve(A, b, lo, hi).activation
    assert res.activation.min() > plain.min() + 0.1  # the level lifts the least active muscle (co-contraction)


def test_callable_from_njit_and_dispatch():
    """The kernels run inside another @njit function (the core's loop), dispatched by an AllocatorMode."""

    @njit
    def loop(mode, A, b, lo, hi, w, x, r, work, n_iter):
        s = 0
        for k in range(n_iter):
            s += allocate(mode, A, b * (1.0 + 0.01 * k), lo, hi, w, x, r, work)
        return s

    rng = np.random.default_rng(10)
    A, lo, hi = real_shaped(rng, 2, 4, biarticular=0.0)
    A = np.array([[abs(A[0, 0]), -abs(A[0, 1]), 0, 0], [0, 0, abs(A[1, 2]), -abs(A[1, 3])]])
    b = A @ rng.uniform(lo, hi)
    kernels = {AllocatorMode.PSEUDO_INVERSE: pseudo_inverse, AllocatorMode.STATIC_OPTIMIZATION: static_optimization}
    for mode, kernel in kernels.items():
        x, r, work = np.zeros(4), np.zeros(2), make_work(2, 4)
        total = loop(mode, A, b, lo, hi, np.ones(4), x, r, work, 3)
        # the dispatch returns what the mode's own kernel returns, call by call (each status summed)
        x1, r1, work1 = np.zeros(4), np.zeros(2), make_work(2, 4)
        own = sum(kernel(A, b * (1.0 + 0.01 * k), lo, hi, np.ones(4), x1, r1, work1) for k in range(3))
        assert total == own
        np.testing.assert_allclose(x, x1, rtol=0, atol=0)  # the same kernel on the same problems: the same bits
        if mode is AllocatorMode.STATIC_OPTIMIZATION:  # meets a reachable torque exactly
            assert total == 3 * STATUS_EXACT
        np.testing.assert_allclose(x, solve(A, b * 1.02, lo, hi, kernel=kernel).activation, rtol=0, atol=1e-10)


def test_bad_input_is_one_line():
    with pytest.raises(LimbctlError, match="n_c >= 1"):
        make_work(0, 3)


NO_ALLOC_SCRIPT = """
import numpy as np
from numba import njit
from numba.core.runtime import rtsys
from limbctl.control.allocation import make_work, static_optimization
from limbctl.bench.allocation import trajectory

@njit
def loop(As, bs, lo, hi, w, x, r, work):
    s = 0
    for k in range(bs.shape[0]):
        s += static_optimization(As[k], bs[k], lo, hi, w, x, r, work)
    return s

rng = np.random.default_rng(0)
for reach in (False, True):
    As, bs, lo, hi = trajectory(rng, 10, 63, 200, reach)
    w, x, r, work = np.ones(63), np.zeros(63), np.zeros(10), make_work(10, 63)
    loop(As[:3], bs[:3], lo, hi, w, x, r, work)
    counts = []
    for K in (5, 200):
        s0 = rtsys.get_allocation_stats().alloc
        loop(As[:K], bs[:K], lo, hi, w, x, r, work)
        counts.append(rtsys.get_allocation_stats().alloc - s0)
    print(counts[0], counts[1])
"""


def test_kernel_allocates_nothing_per_solve():
    """Inside a compiled loop, 200 solves allocate no more than 5 (Numba's allocation counter, in a
    process with NUMBA_NRT_STATS=1): the kernel works in the caller's arrays only, feasible or not."""
    import os
    import subprocess
    import sys

    src = Path(__file__).resolve().parents[1] / "src"
    env = dict(os.environ, NUMBA_NRT_STATS="1", PYTHONPATH=str(src))
    out = subprocess.run([sys.executable, "-c", NO_ALLOC_SCRIPT], env=env, capture_output=True, text=True,
                         timeout=300, check=True).stdout.split("\n")
    for line in out[:2]:
        few, many = map(int, line.split())
        assert few == many  # whatever the call boundary allocates, the solves add nothing


# --- one DOF: the exact 1-D root in the multiplier ------------------------------------------------

def test_one_dof_closed_form_equals_the_general_solver():
    """n_c = 1 takes the breakpoint root (_so_1d); padding the same row with a zero row (b = 0) sends it
    through the general semismooth Newton / BVLS path instead. Both are exact: equal to 1e-9, feasible
    or not, with and without a co-contraction target."""
    from limbctl.control.allocation import static_optimization_toward

    rng = np.random.default_rng(11)
    for trial in range(60):
        m = int(rng.integers(2, 12))
        A, lo, hi = real_shaped(rng, 1, m)
        A[0, rng.random(m) < 0.15] = 0.0  # muscles that do not cross the DOF
        b = A @ rng.uniform(lo, hi) if trial % 3 else out_of_reach(rng, A, lo, hi)
        w = rng.uniform(0.5, 2.0, m)
        c = rng.uniform(0.0, 0.6, m) if trial % 2 else np.zeros(m)
        x1, r1, w1 = np.zeros(m), np.zeros(1), make_work(1, m)
        st1 = static_optimization_toward(A, b, lo, hi, w, c, x1, r1, w1)
        A2 = np.vstack([A, np.zeros((1, m))])
        x2, r2 = np.zeros(m), np.zeros(2)
        st2 = static_optimization_toward(A2, np.array([b[0], 0.0]), lo, hi, w, c, x2, r2, make_work(2, m))
        assert st1 == st2, trial
        np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-9)  # the unique optimum, to both solvers' rounding
        assert np.all(x1 >= lo) and np.all(x1 <= hi)
        np.testing.assert_allclose(r1[0], r2[0], rtol=0, atol=1e-9 * (1 + abs(b[0])))


def test_one_dof_warm_start_takes_one_linear_step_while_the_active_set_holds():
    """Slowly moving one-DOF problems (the elbow's periods): warm solves equal cold ones, and once warm a
    solve is the linear step on the last active set (work[1] == 2: two passes), where it holds."""
    rng = np.random.default_rng(12)
    A0, lo, hi = real_shaped(rng, 1, 6)
    x_t = rng.uniform(lo, hi)
    w = np.ones(6)
    x_w, r_w, work_w = np.zeros(6), np.zeros(1), make_work(1, 6)
    passes = []
    for k in range(40):
        A = A0 * (1.0 + 0.01 * math.sin(0.1 * k))
        b = A @ x_t * (1.0 + 0.02 * math.sin(0.05 * k))
        st = static_optimization(A, b, lo, hi, w, x_w, r_w, work_w)
        x_c, r_c = np.zeros(6), np.zeros(1)
        assert st == static_optimization(A, b, lo, hi, w, x_c, r_c, make_work(1, 6)) == STATUS_EXACT
        np.testing.assert_allclose(x_w, x_c, rtol=0, atol=1e-12)  # the same formula on the same active set
        passes.append(work_w[1])
    assert passes[0] > 2 and sum(p == 2 for p in passes[1:]) >= 35  # cold first, then mostly one step


def _dot4_reference(a, b, k):
    """qp._dot4's sum in plain Python floats: four partial sums (p mod 4) added pairwise."""
    s = [0.0, 0.0, 0.0, 0.0]
    p = 0
    while p + 4 <= k:
        for q in range(4):
            s[q] += float(a[p + q]) * float(b[p + q])
        p += 4
    while p < k:
        s[0] += float(a[p]) * float(b[p])
        p += 1
    return (s[0] + s[1]) + (s[2] + s[3])


def test_modified_cholesky_four_rows_at_once_is_row_by_row():
    """qp._chol_mod factors four rows at a time (qp._dot4x4) with each dot product in the same partial sums as
    one row alone: the factor equals, bit for bit, the row-by-row modified Cholesky written out in Python,
    on the Newton systems' sizes (the legs' 20 rows, the full body's 77, sizes with a 1-3 row tail) and on a
    semidefinite matrix whose dependent pivots are raised to S."""
    from limbctl.control.qp import _chol_mod

    rng = np.random.default_rng(13)
    for n, dependent in ((20, False), (77, False), (7, True), (14, True), (5, False)):
        B = rng.standard_normal((n, 3 * n)) * (rng.random((n, 3 * n)) < 0.3)
        if dependent:  # rows 1 and 3 copies of row 0 (a DOF no free column moves on its own)
            B[1] = B[0]
            B[3] = 2.0 * B[0]
        H = np.tril(B @ B.T)
        S = np.diag(H).copy() + 1.0
        L = H.copy()
        for j in range(n):  # the reference: row by row, qp._chol_mod's formula
            d = L[j, j] - _dot4_reference(L[j], L[j], j)
            if not d > 1e-13 * S[j]:
                d = S[j] if S[j] > 0.0 else 1.0
            L[j, j] = math.sqrt(d)
            rl = 1.0 / L[j, j]
            for i in range(j + 1, n):
                L[i, j] = (L[i, j] - _dot4_reference(L[i], L[j], j)) * rl
        out = H.copy()
        _chol_mod(out, n, S)
        assert np.array_equal(np.tril(out), np.tril(L)), n  # the same arithmetic: no tolerance
