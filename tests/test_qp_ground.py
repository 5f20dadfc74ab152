"""The ground QP's solver paths (limbctl.control.qp.solve_pattern) against the plain solver (qp.solve: the scan of
A, the whole Hessian's modified Cholesky), on a standing period's QP of MyoSuite's legs and on that QP doubled
(two copies of its rows sharing the root's six columns: 40 rows, where the root's dense block is kept out of the
factor, qp.SCHUR_MIN_ROWS), with and without dependent rows. The kernels are the ones the standing law loads (the
same array types): no compile of their own."""

import numpy as np
import pytest

from limbctl.control import qp
from limbctl.control.allocation import make_work
from limbctl.control.ground import GroundParams, ResidualMode
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.plants.floor import rest_on_floor
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel


@pytest.fixture(scope="module")
def standing_qp():
    """The last QP of 10 standing periods of MyoSuite's legs, residuals off (the root's six columns, dense, last):
    ``(A, b, lo, hi, w, c, pat_cnt, pat_rows, jd0)``, copies."""
    m = load_mjmodel("myo:legs")
    d = rest_on_floor(m)
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.OFF))
    state = loop.start(d=d)
    ref = np.zeros((10, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    res = loop.advance(state, ref, compiled=True)
    assert state.fell is None and np.all(res.status == qp.STATUS_EXACT)
    GW = state.ground_work
    nr = GW.pat_rows.shape[1]
    jd0 = mdl.nu + int(GW.info[1])  # the muscles' and the contact edges' columns, then the root's six
    mm = jd0 + 6
    A = GW.Ab[:nr * mm].reshape((nr, mm)).copy()
    return (A, loop._work.arrays.alloc_rhs[:nr].copy(), GW.lob[:mm].copy(), GW.hib[:mm].copy(), GW.wb[:mm].copy(),
            GW.cb[:mm].copy(), GW.pat_cnt[:mm].copy(), GW.pat_rows[:mm].copy(), jd0)


def _doubled(A, b, lo, hi, w, c, jd0):
    """Two copies of the QP's rows, each with its own muscles and edges, sharing the root's six columns (dense on
    both copies' rows); the second copy's torque 2 % smaller. 2 n rows, 2 jd0 + 6 columns."""
    n, m = A.shape
    A2 = np.zeros((2 * n, 2 * jd0 + 6))
    A2[:n, :jd0] = A[:, :jd0]
    A2[n:, jd0:2 * jd0] = A[:, :jd0]
    A2[:n, 2 * jd0:] = A[:, jd0:]
    A2[n:, 2 * jd0:] = A[:, jd0:]
    cat = (lambda v: np.concatenate([v[:jd0], v[:jd0], v[jd0:]]))
    return A2, np.concatenate([b, 0.98 * b]), cat(lo), cat(hi), cat(w), cat(c), 2 * jd0


def _run(fn, A, b, lo, hi, w, c, *pattern):
    """One cold solve from the centre (the multipliers of the problem without the box): several Newton steps."""
    x, r, wk = c.copy(), np.zeros(A.shape[0]), make_work(*A.shape)
    st = fn(A, b, lo, hi, w, c, x, r, wk, *pattern)
    return x, r, int(st), int(wk[1]), wk


def _every_row(m, n):
    return np.full(m, -1, np.int64), np.zeros((m, n), np.int64)  # the candidate rows of every column: all


def _tol(A, b, lo, hi):
    return qp.EQ_RTOL * qp._scale.py_func(A, b, lo, hi) + qp.EQ_ATOL


def _last_factor(wk, A, w):
    """``L L^T`` of the last Newton step's factor (in ``H``'s slot), the Hessian kept for the next step (the
    columns but a dense block kept out of the factor, ``qp._hc_offset``) and the whole Hessian
    ``A_F W_F^-1 A_F^T`` over the free set (lower triangles)."""
    n, m = A.shape
    o_h = qp._offsets.py_func(n, m)[7]
    L = np.tril(wk[o_h:o_h + n * n].reshape((n, n)))
    o_hc = qp._val_offset.py_func(n, m) + m * n + m + 3 * m  # qp._hc_offset's (its Python twin: no compile)
    Hc = np.tril(wk[o_hc:o_hc + n * n].reshape((n, n)))
    free = wk[o_hc + n * n:o_hc + n * n + m] != 0.0
    return np.tril(L @ L.T), Hc, np.tril((A[:, free] / w[free]) @ A[:, free].T)


def test_solve_pattern_is_the_scan_to_the_bit(standing_qp):
    """Reading each muscle's column at its moment arms' rows only gives the scan's solve bit for bit: the same
    column sparsity, torque scale, Hessians and steps; on the legs' 20 rows (below qp.SCHUR_MIN_ROWS) also with
    the root's six columns as a dense block (its Hessian terms summed by rows, the same sums)."""
    A, b, lo, hi, w, c, pc, pr, jd0 = standing_qp
    assert A.shape[0] < qp.SCHUR_MIN_ROWS
    x0, r0, s0, k0, _ = _run(qp.solve, A, b, lo, hi, w, c)
    assert s0 == qp.STATUS_EXACT and k0 >= 2
    for jd1 in (jd0, jd0 + 6):
        x1, r1, s1, k1, _ = _run(qp.solve_pattern, A, b, lo, hi, w, c, pc, pr, jd0, jd1)
        assert s1 == s0 and k1 == k0
        assert np.array_equal(x0, x1) and np.array_equal(r0, r1)  # the same arithmetic: no tolerance


def test_dense_root_block_by_woodbury_is_the_whole_factor(standing_qp):
    """On 40 rows the root's six dense columns are kept out of the factor (the other columns' envelope Cholesky,
    the six by Sherman-Morrison-Woodbury): qp.solve's solve within the solver's tolerance (the torque met to
    qp.EQ_RTOL of its scale, the same status and Newton steps, activations within 1e-7: a Newton step's
    rounding through the system's conditioning, each solve stopping anywhere inside the torque tolerance); the
    last step's factor is the sparse columns' Hessian alone."""
    A, b, lo, hi, w, c, _, _, jd0 = standing_qp
    A, b, lo, hi, w, c, jd0 = _doubled(A, b, lo, hi, w, c, jd0)
    assert A.shape[0] >= qp.SCHUR_MIN_ROWS
    x0, _, s0, k0, _ = _run(qp.solve, A, b, lo, hi, w, c)
    x1, r1, s1, k1, wk = _run(qp.solve_pattern, A, b, lo, hi, w, c, *_every_row(*A.shape[::-1]), jd0, jd0 + 6)
    assert s0 == s1 == qp.STATUS_EXACT and k0 == k1 >= 2
    tol = _tol(A, b, lo, hi)
    assert np.abs(A @ x1 - b).max() <= tol and np.abs(r1).max() <= tol
    np.testing.assert_allclose(x1, x0, rtol=0, atol=1e-7)
    LLt, Hs, H = _last_factor(wk, A, w)
    np.testing.assert_allclose(LLt, Hs, rtol=0, atol=1e-12 * np.abs(Hs).max())  # rounding of a factor
    # and it is not the whole Hessian's: the root's terms (its weight 1e4: small) are far above that rounding
    assert np.abs(H - Hs).max() > 1e-9 * np.abs(H).max()


@pytest.mark.parametrize("case", ["covered", "dependent"])
def test_dense_block_with_dependent_rows_falls_back_to_the_modified_cholesky(standing_qp, case):
    """Rows the sparse columns leave dependent, on the doubled QP: "covered", a row only the root's block reaches
    (the others zeroed there: the sparse Hessian is singular, the whole one not); "dependent", a row half of
    another in every column (the whole Hessian singular: its modified Cholesky raises the pivot). Either way the
    solve falls back to the whole Hessian's modified Cholesky (its factor is the last step's) and gives
    qp.solve's solution within the solver's tolerance, the same status and steps (1e-7: as above)."""
    A, b, lo, hi, w, c, _, _, jd0 = standing_qp
    A, b, lo, hi, w, c, jd0 = _doubled(A, b, lo, hi, w, c, jd0)
    n = A.shape[0] // 2
    i = 1 + int(np.flatnonzero((A[1:n, jd0:] != 0.0).all(1))[0])  # a row of the first copy the root's six all reach
    if case == "covered":
        A[i, :jd0] = 0.0
    else:
        A[i] = 0.5 * A[i - 1]
        b[i] = 0.5 * b[i - 1]
    x0, _, s0, k0, _ = _run(qp.solve, A, b, lo, hi, w, c)
    x1, _, s1, k1, wk = _run(qp.solve_pattern, A, b, lo, hi, w, c, *_every_row(*A.shape[::-1]), jd0, jd0 + 6)
    assert s0 == s1 and k0 == k1 >= 1
    if s0 == qp.STATUS_EXACT:
        assert np.abs(A @ x1 - b).max() <= _tol(A, b, lo, hi)
    np.testing.assert_allclose(x1, x0, rtol=0, atol=1e-7)
    LLt, _, H = _last_factor(wk, A, w)
    act = hi > lo
    S = ((A[:, act] ** 2) / w[act]).sum(1)  # each row's curvature were all columns free (a raised pivot's value)
    raised = np.abs(np.diag(LLt) - np.diag(H)) > 1e-9 * S
    assert raised.sum() == (1 if case == "dependent" else 0)
    keep = ~raised
    np.testing.assert_allclose(LLt[np.ix_(keep, keep)], H[np.ix_(keep, keep)], rtol=0, atol=1e-12 * np.abs(H).max())
