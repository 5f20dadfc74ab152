"""Dense kernels of static optimization (:func:`limbctl.control.allocation.static_optimization`).

The problem, after :mod:`limbctl.control.allocation`: ``min 1/2 sum_j w_j (x_j - c_j)^2`` subject to
``A x = b`` and ``lo <= x <= hi``, ``A`` ``(n, m)`` small and dense with few nonzeros per column. Three
pieces, all ``@njit`` over one preallocated float64 ``work`` array (:func:`work_size`):

- :func:`_ssn`: semismooth Newton on the dual over the equality (Hintermueller, Ito & Kunisch 2002,
  SIAM J. Optim. 13:865), with the exact step along each direction (:func:`_exact_step`); a DOF that no
  free muscle moves first takes that exact step along its own multiplier, and a modified Cholesky
  (:func:`_chol_mod`) keeps the Newton system definite on dependent ones; a Farkas certificate
  (:func:`_farkas`) proves a torque out of reach.
- :func:`_bvls`: bounded-variable least squares (Stark & Parker 1995, Comput. Stat. 10:129), the torque
  closest to ``b`` in the box.
- :func:`_pas`: a primal active-set method (Nocedal & Wright 2006, sec. 16.5) from a feasible point.

:func:`solve` chains them: Newton (one or two steps when warm); if it proves the torque out of reach,
or has not converged in :data:`SSN_MAXIT` steps, BVLS from the last least-squares point, the muscles
pinned in every least-squares minimizer fixed, and the least effort reaching that torque by Newton
from the last such solve's multipliers or, failing that, by the active-set method from the
least-squares point.

Numba caches each ``@njit`` function by its own file: after editing this module, delete the cached
``*.nbi``/``*.nbc`` of :mod:`limbctl.control.allocation` in ``__pycache__`` (its functions compile these in).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

STATUS_EXACT = 0
"""The torque is met: ``|r|_inf <= tol`` (:data:`EQ_RTOL`)."""
STATUS_INFEASIBLE = 1
"""The torque cannot be met in the box: ``x`` is the least-squares (then least-effort) point, ``r`` its residual."""
STATUS_ITERATION_LIMIT = 2
"""The solver stopped at its iteration limit: ``x`` is in the box and finite, ``r`` its residual."""

EQ_RTOL = 1e-10
"""Torque tolerance [-] relative to the problem's torque scale ``|b|_inf + max_i sum_j |A_ij| max(|lo_j|, |hi_j|)``."""
EQ_ATOL = 1e-12
"""Absolute floor of the torque tolerance [N m] (in the units of ``b``)."""
FARKAS_RTOL = 1e-9
"""Margin of a Farkas certificate ``y.b - max_box y.A x`` relative to its terms' magnitude [-]."""
CHOL_SKIP = 1e-11
"""Pivot of a semidefinite Cholesky below this fraction of its diagonal: the column is dependent [-]."""
SSN_MAXIT = 30
"""Newton steps per solve of (SO) [-]."""
HESS_UPDATE_MAX = 4
"""A Newton step's Hessian is the last one updated when at most ``1 / HESS_UPDATE_MAX`` of the columns
changed between free and bound, else summed anew [-] (an update costs a column's outer product, as the sum
does, plus two copies of the lower triangle)."""
SCHUR_PIVOT = 1e-8
"""With a dense block (:func:`_ssn`'s ``jd0 .. jd1``), the Newton system is solved through the factor of the
other columns' Hessian when each of its pivots is above this fraction of its row's curvature ``S_j`` (its
curvature were all columns free), else through the modified Cholesky of the whole Hessian [-]: the whole
Hessian's pivots are no smaller (it adds a semidefinite term), so above ``1e-13`` (:func:`_chol_mod`) its
factor would be the plain Cholesky, and the margin keeps the reduced factor well conditioned."""
SCHUR_MIN_ROWS = 40
"""Rows from which a dense block of up to six columns is kept out of the Newton system's factor (its envelope
Cholesky and the block by Woodbury, :func:`_schur_solve`) [-]: the captured standing QPs replayed, the full
body's 77 rows 165.0 -> 118.2 us a solve, the legs' 20 rows 15.4 -> 16.3 (their whole factor is 0.5 us; README,
*Bodies on the ground*)."""
BVLS_MAXIT = 6
"""Outer BVLS iterations per muscle [-]."""

_HDR = 7
"""Header slots of ``work``: 0 warm (multipliers held), 1-3 the last solve's Newton, BVLS and active-set
counts, 4 a least-squares point held, 5 least-effort multipliers held, 6 whether the last solve ended
exact at the Newton stage (then the next one skips the Farkas check before its first step)."""


# --- memory -------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def work_size(n_c, m):
    """Length of the ``work`` array of ``n_c`` DOFs and ``m`` muscles [-] (float64)."""
    return _hc_offset(n_c, m) + n_c * n_c + m + n_c


@njit(cache=True, inline="always")
def _rw_offset(n, m):
    """Offset into ``work`` of :func:`_ssn`'s per-solve constants, ``(3, m)``: ``1 / w``, and the values of
    ``u = A^T lam`` at which each muscle reaches its bounds, ``w (lo - c)`` and ``w (hi - c)`` (so the
    primal, the free test and the breakpoints take products and compares instead of divisions): after the
    nonzeros' values and ``q``."""
    return _val_offset(n, m) + m * n + m


@njit(cache=True, inline="always")
def _hc_offset(n, m):
    """Offset into ``work`` of :func:`_ssn`'s last generalized Hessian before its factor ``(n, n)``, the free
    set it was summed over ``(m,)`` (1 free) and each row's count of free nonzeros ``(n,)``: the next step's
    Hessian is that one updated by the muscles that entered or left the free set."""
    return _rw_offset(n, m) + 3 * m


@njit(cache=True, inline="always")
def _val_offset(n, m):
    """Offset into ``work`` of the nonzeros' values ``(m, n)``, column by column (:func:`_sparsity_scale`):
    after every region of :func:`_offsets`."""
    return _HDR + 8 * n + n * n + 15 * m + m * n + 2 * m * m


@njit(cache=True, inline="always")
def _offsets(n, m):
    """Offsets into ``work`` of: multipliers ``lam``, Newton step, residual, the least-effort stage's
    multipliers, its torque, two n-scratch, ``H`` (n, n), ``A^T lam`` and a scratch, the last
    least-squares point, the stage's box (2), the centre 0, BVLS/active-set state, step, free list,
    bars, column nonzero counts, gradient, nonzero rows (m, n), ``A^T A`` and its factor (m, m), the
    rows' full curvature, the breakpoints (2) and ``A^T dlam``."""
    o_lam = _HDR
    o_dl = o_lam + n
    o_g = o_dl + n
    o_lt = o_g + n
    o_b2 = o_lt + n
    o_y = o_b2 + n
    o_y2 = o_y + n
    o_H = o_y2 + n
    o_u = o_H + n * n
    o_ut = o_u + m
    o_xt = o_ut + m
    o_lo2 = o_xt + m
    o_hi2 = o_lo2 + m
    o_c0 = o_hi2 + m
    o_st = o_c0 + m
    o_s = o_st + m
    o_F = o_s + m
    o_ban = o_F + m
    o_cnt = o_ban + m
    o_gr = o_cnt + m
    o_idx = o_gr + m
    o_N = o_idx + m * n
    o_L = o_N + m * m
    o_S = o_L + m * m
    o_ta = o_S + n
    o_tb = o_ta + m
    o_v = o_tb + m
    return (o_lam, o_dl, o_g, o_lt, o_b2, o_y, o_y2, o_H, o_u, o_ut, o_xt, o_lo2, o_hi2, o_c0, o_st, o_s, o_F,
            o_ban, o_cnt, o_gr, o_idx, o_N, o_L, o_S, o_ta, o_tb, o_v)


# --- small dense kernels ------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _bounds_scale(b, lo, hi):
    """The prologue of :func:`_sparsity_scale` and :func:`_pattern_scale`: ``(max |b_i|, finite)``, ``finite``
    false if any entry of ``b``, ``lo`` or ``hi`` is not finite."""
    finite = True
    sb = 0.0
    for i in range(b.shape[0]):
        sb = max(sb, abs(b[i]))
        finite = finite and math.isfinite(b[i])
    for j in range(lo.shape[0]):
        finite = finite and math.isfinite(lo[j]) and math.isfinite(hi[j])
    return sb, finite


@njit(cache=True, fastmath=False)
def _sparsity_scale(A, b, lo, hi, cnt, idx, val, rowsum):
    """Row indices of the nonzeros of each column of ``A`` into ``idx`` ``(m, n)``, their count into
    ``cnt`` and their values into ``val`` ``(m, n)``, and :func:`_scale`, in one pass over ``A`` (the
    same sums in the same order: each row's in column order; ``rowsum`` ``(n,)`` unused). Returns the
    scale, NaN if any entry of ``A, b, lo, hi`` is not finite.

    Row by row, along ``A``'s memory (C order): each column's nonzeros still come in row order, and each
    row's sum in column order, kept in a register (the legs' standing QPs replayed: the whole solve
    17.7 -> 15.0 us a period with the int64 views of :func:`_ssn`; README, *Bodies on the ground*)."""
    n, m = A.shape
    sb, finite = _bounds_scale(b, lo, hi)
    for j in range(m):
        cnt[j] = 0
    sa = 0.0
    for i in range(n):
        s = 0.0
        for j in range(m):
            a = A[i, j]
            if a != 0.0:  # a zero adds nothing to a row's sum (bound finite; else the problem is refused)
                c = cnt[j]
                idx[j, c] = i
                val[j, c] = a
                cnt[j] = c + 1
                s += abs(a) * max(abs(lo[j]), abs(hi[j]))
                finite = finite and math.isfinite(a)
        sa = max(sa, s)
    return sb + sa if finite else np.nan


@njit(cache=True, fastmath=False)
def _pattern_scale(A, b, lo, hi, pcnt, prow, cnt, idx, val, rowsum):
    """:func:`_sparsity_scale` with each column's sparsity known: column ``j`` is read only at its candidate
    rows ``prow[j, :pcnt[j]]`` (ascending; a superset of its nonzeros: ``A`` is zero elsewhere in that column;
    ``pcnt[j] < 0``: every row). The same ``cnt``, ``idx``, ``val`` (an exact zero among the candidates is
    skipped, as the scan skips it) and the same scale to the bit: each row's sum ``rowsum`` ``(n,)`` is taken
    in column order, the columns' terms added into it column by column. Returns the scale, NaN if any
    entry of ``b, lo, hi`` or a read entry of ``A`` is not finite (the entries outside the candidates are
    the caller's zeros, not read)."""
    n, m = A.shape
    sb, finite = _bounds_scale(b, lo, hi)
    for i in range(n):
        rowsum[i] = 0.0
    for j in range(m):
        bj = max(abs(lo[j]), abs(hi[j]))
        c = 0
        pc = pcnt[j]
        for k in range(pc if pc >= 0 else n):
            i = prow[j, k] if pc >= 0 else k
            a = A[i, j]
            if a != 0.0:
                idx[j, c] = i
                val[j, c] = a
                c += 1
                rowsum[i] += abs(a) * bj
                finite = finite and math.isfinite(a)
        cnt[j] = c
    sa = 0.0
    for i in range(n):
        sa = max(sa, rowsum[i])
    return sb + sa if finite else np.nan


@njit(cache=True, inline="always")
def _atv(val, cnt, idx, y, out):
    """:func:`_at` from the nonzeros' values ``val`` (:func:`_sparsity_scale`): the same products and sums."""
    for j in range(cnt.shape[0]):
        s = 0.0
        for k in range(int(cnt[j])):
            s += val[j, k] * y[int(idx[j, k])]
        out[j] = s


@njit(cache=True, inline="always")
def _axv(val, cnt, idx, x, out):
    """:func:`_ax` from the nonzeros' values ``val``: the same products and sums."""
    out[:] = 0.0
    for j in range(cnt.shape[0]):
        xj = x[j]
        if xj != 0.0:
            for k in range(int(cnt[j])):
                out[int(idx[j, k])] += val[j, k] * xj


@njit(cache=True, inline="always")
def _residual_sparse(cnt, idx, val, x, b, r):
    """:func:`_residual` over the nonzeros (each row's sum in column order, as there): ``r = A x - b``;
    returns ``|r|_inf`` (inf if not finite)."""
    n = b.shape[0]
    for i in range(n):
        r[i] = -b[i]
    for j in range(cnt.shape[0]):
        xj = x[j]
        for k in range(int(cnt[j])):
            i = int(idx[j, k])
            r[i] += val[j, k] * xj
    worst = 0.0
    for i in range(n):
        s = r[i]
        if not abs(s) <= worst:
            worst = abs(s) if math.isfinite(s) else np.inf
    return worst


@njit(cache=True, inline="always")
def _at(A, cnt, idx, y, out):
    """``out = A^T y`` over the nonzeros."""
    for j in range(A.shape[1]):
        s = 0.0
        for k in range(int(cnt[j])):
            i = int(idx[j, k])
            s += A[i, j] * y[i]
        out[j] = s


@njit(cache=True, inline="always")
def _ax(A, cnt, idx, x, out):
    """``out = A x`` over the nonzeros."""
    out[:] = 0.0
    for j in range(A.shape[1]):
        xj = x[j]
        if xj != 0.0:
            for k in range(int(cnt[j])):
                i = int(idx[j, k])
                out[i] += A[i, j] * xj


@njit(cache=True, fastmath=False)
def _chol(L, k, skip):
    """In-place lower Cholesky of the leading ``k x k`` of the symmetric positive semidefinite ``L``.

    Reads the lower triangle. A pivot below ``skip`` times its diagonal marks
    a column dependent on the earlier ones: it is zeroed, and
    :func:`_chol_solve` gives that unknown 0 (a basic solution).
    """
    for j in range(k):
        d0 = L[j, j]
        d = d0
        for p in range(j):
            d -= L[j, p] * L[j, p]
        if not d > skip * d0 or d0 <= 0.0:
            for i in range(j, k):
                L[i, j] = 0.0
            continue
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, k):
            s = L[i, j]
            for p in range(j):
                s -= L[i, p] * L[j, p]
            L[i, j] = s / ljj


@njit(cache=True, fastmath=False)
def _chol_solve(L, k, v):
    """Solve ``L L^T z = v`` in place on ``v[:k]`` with the factor of :func:`_chol` (skipped unknowns: 0)."""
    for i in range(k):
        if L[i, i] == 0.0:
            v[i] = 0.0
            continue
        s = v[i]
        for p in range(i):
            s -= L[i, p] * v[p]
        v[i] = s / L[i, i]
    for i in range(k - 1, -1, -1):
        if L[i, i] == 0.0:
            v[i] = 0.0
            continue
        s = v[i]
        for p in range(i + 1, k):
            s -= L[p, i] * v[p]
        v[i] = s / L[i, i]


@njit(cache=True, fastmath=False)
def _scale(A, b, lo, hi):
    """The torque scale of the problem [N m]: ``|b|_inf + max_i sum_j |A_ij| max(|lo_j|, |hi_j|)``; NaN
    if any of ``A, b, lo, hi`` is not finite."""
    n, m = A.shape
    sb = 0.0
    total = 0.0
    for i in range(n):
        sb = max(sb, abs(b[i]))
        total += b[i]
    for j in range(m):
        total += lo[j] + hi[j]
    sa = 0.0
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += abs(A[i, j]) * max(abs(lo[j]), abs(hi[j]))
            total += A[i, j]
        sa = max(sa, s)
    return sb + sa if math.isfinite(total) else np.nan


@njit(cache=True, fastmath=False)
def eq5_multipliers(A, b, w, c, H, y):
    """The multipliers of the problem without the box into ``y`` ``(n,)``: ``(A W^-1 A^T)^+ (b - A c)``
    (the paper's eq. 5, weighted and centred on ``c``), with ``H`` ``(n, n)`` as scratch for the
    factor (a dependent row is dropped, as :func:`_chol` does)."""
    n, m = A.shape
    for i in range(n):
        acc = b[i]
        for j in range(m):
            acc -= A[i, j] * c[j]
        y[i] = acc
        for k in range(i + 1):
            acc = 0.0
            for j in range(m):
                acc += A[i, j] * A[k, j] / w[j]
            H[i, k] = acc
    _chol(H, n, CHOL_SKIP)
    _chol_solve(H, n, y)


@njit(cache=True, fastmath=False)
def _residual(A, x, b, r):
    """``r = A x - b``; returns ``|r|_inf`` (inf if not finite)."""
    n, m = A.shape
    worst = 0.0
    for i in range(n):
        s = -b[i]
        for j in range(m):
            s += A[i, j] * x[j]
        r[i] = s
        if not abs(s) <= worst:
            worst = abs(s) if math.isfinite(s) else np.inf
    return worst


@njit(cache=True, fastmath=False)
def _farkas(val, cnt, idx, b, lo, hi, y, c):
    """Whether ``y`` certifies that no ``x`` in the box has ``A x = b`` (Farkas): ``y.b > max_box (A^T y).x``
    (``A`` by its nonzeros, :func:`_sparsity_scale`)."""
    _atv(val, cnt, idx, y, c)
    yb = 0.0
    mag = 0.0
    for i in range(b.shape[0]):
        yb += y[i] * b[i]
        mag += abs(y[i] * b[i])
    sup = 0.0
    for j in range(c.shape[0]):
        cj = c[j]
        sup += max(cj * lo[j], cj * hi[j])
        mag += abs(cj) * max(abs(lo[j]), abs(hi[j]))
    return mag > 0.0 and yb - sup > FARKAS_RTOL * mag


# --- (SO) by semismooth Newton on the dual ------------------------------------------------------

@njit(cache=True, inline="always")
def _primal(u, iw, c, lo, hi, x):
    """``x = clip(c + u / w, lo, hi)`` (``iw = 1 / w``)."""
    for j in range(x.shape[0]):
        v = c[j] + u[j] * iw[j]
        x[j] = min(max(v, lo[j]), hi[j])


@njit(cache=True, fastmath=False)
def _chol_mod(H, n, S):
    """In-place lower Cholesky of the ``n x n`` positive semidefinite ``H`` with small pivots raised.

    A pivot below ``1e-13 S_j`` (``S_j`` the curvature of row ``j`` were all its muscles free) means no
    free muscle moves that direction: it is raised to ``S_j`` (1 if the row of ``A`` is empty), so the
    step there is a scaled gradient step and a Newton step elsewhere (a modified Cholesky, after Gill &
    Murray 1974). The factor is positive definite.

    The dot products of its rows are summed in four interleaved partial sums (:func:`_dot4`; rounding
    differs from one running sum by a few ulps, the latency chain is a quarter as long), four rows at once
    against each pivot row (:func:`_dot4x4`, the same sums: the full body's 77-row factor 25 -> 16.5 us).
    """
    for j in range(n):
        d = H[j, j] - _dot4(H, j, j, j)
        if not d > 1e-13 * S[j]:
            d = S[j] if S[j] > 0.0 else 1.0
        ljj = math.sqrt(d)
        H[j, j] = ljj
        rl = 1.0 / ljj
        i = j + 1
        while i + 4 <= n:  # four rows at once against row j: 16 independent sums, row j's loads shared
            d0, d1, d2, d3 = _dot4x4(H, i, j, j)
            H[i, j] = (H[i, j] - d0) * rl
            H[i + 1, j] = (H[i + 1, j] - d1) * rl
            H[i + 2, j] = (H[i + 2, j] - d2) * rl
            H[i + 3, j] = (H[i + 3, j] - d3) * rl
            i += 4
        while i < n:
            H[i, j] = (H[i, j] - _dot4(H, i, j, j)) * rl
            i += 1


@njit(cache=True, inline="always")
def _dot4(H, i, j, k):
    """``sum_{p < k} H[i, p] H[j, p]`` in four partial sums (``p`` mod 4), added pairwise."""
    return _dot4_from(H, i, j, 0, k)


@njit(cache=True, inline="always")
def _dot4_from(H, i, j, p0, k):
    """:func:`_dot4` over ``p0 <= p < k`` (the partial sums by ``p - p0`` mod 4)."""
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    p = p0
    while p + 4 <= k:
        s0 += H[i, p] * H[j, p]
        s1 += H[i, p + 1] * H[j, p + 1]
        s2 += H[i, p + 2] * H[j, p + 2]
        s3 += H[i, p + 3] * H[j, p + 3]
        p += 4
    while p < k:
        s0 += H[i, p] * H[j, p]
        p += 1
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, inline="always")
def _dot4x4(H, i, j, k):
    """:func:`_dot4` of rows ``i .. i + 3`` against row ``j`` at once (each the same four partial sums in the
    same order, so the same numbers): sixteen independent sums where one row's four were bound by the adds'
    latency, and row ``j``'s values loaded once for the four."""
    return _dot4x4_from(H, i, j, 0, k)


@njit(cache=True, inline="always")
def _dot4x4_from(H, i, j, p0, k):
    """:func:`_dot4x4` over ``p0 <= p < k``."""
    a0 = a1 = a2 = a3 = b0 = b1 = b2 = b3 = 0.0
    c0 = c1 = c2 = c3 = e0 = e1 = e2 = e3 = 0.0
    p = p0
    while p + 4 <= k:
        h0 = H[j, p]
        h1 = H[j, p + 1]
        h2 = H[j, p + 2]
        h3 = H[j, p + 3]
        a0 += H[i, p] * h0
        a1 += H[i, p + 1] * h1
        a2 += H[i, p + 2] * h2
        a3 += H[i, p + 3] * h3
        b0 += H[i + 1, p] * h0
        b1 += H[i + 1, p + 1] * h1
        b2 += H[i + 1, p + 2] * h2
        b3 += H[i + 1, p + 3] * h3
        c0 += H[i + 2, p] * h0
        c1 += H[i + 2, p + 1] * h1
        c2 += H[i + 2, p + 2] * h2
        c3 += H[i + 2, p + 3] * h3
        e0 += H[i + 3, p] * h0
        e1 += H[i + 3, p + 1] * h1
        e2 += H[i + 3, p + 2] * h2
        e3 += H[i + 3, p + 3] * h3
        p += 4
    while p < k:
        h0 = H[j, p]
        a0 += H[i, p] * h0
        b0 += H[i + 1, p] * h0
        c0 += H[i + 2, p] * h0
        e0 += H[i + 3, p] * h0
        p += 1
    return (((a0 + a1) + (a2 + a3)), ((b0 + b1) + (b2 + b3)), ((c0 + c1) + (c2 + c3)), ((e0 + e1) + (e2 + e3)))


@njit(cache=True, fastmath=False)
def _chol_solve_pd(L, n, v):
    """Solve ``L L^T z = v`` in place on ``v[:n]`` with the positive definite factor of :func:`_chol_mod`
    (the forward sweep's dot products in four partial sums, :func:`_dot4`'s order)."""
    for i in range(n):
        s0 = 0.0
        s1 = 0.0
        s2 = 0.0
        s3 = 0.0
        p = 0
        while p + 4 <= i:
            s0 += L[i, p] * v[p]
            s1 += L[i, p + 1] * v[p + 1]
            s2 += L[i, p + 2] * v[p + 2]
            s3 += L[i, p + 3] * v[p + 3]
            p += 4
        while p < i:
            s0 += L[i, p] * v[p]
            p += 1
        v[i] = (v[i] - ((s0 + s1) + (s2 + s3))) / L[i, i]
    for i in range(n - 1, -1, -1):
        v[i] = v[i] / L[i, i]
        vi = v[i]
        for p in range(i):  # the column of L^T, subtracted along the row of L (its memory)
            v[p] -= L[i, p] * vi


@njit(cache=True, fastmath=False)
def _chol_env(H, n, S, fe, rd, lr):
    """In-place lower Cholesky of the ``n x n`` symmetric ``H`` within its envelope: row ``i``'s entries left
    of column ``fe[i]`` (``fe[i] <= i``) are zero, so are its factor's (a Cholesky factor fills no entry
    outside the envelope; George & Liu 1981, *Computer Solution of Large Sparse Positive Definite Systems*,
    ch. 4). Column by column as :func:`_chol_mod`, four rows at once against each pivot row, each dot product
    from the later of the rows' first columns (the four rows': the earliest of them, an entry left of a row's
    own first column a zero), down to the last row whose envelope reaches the column (``lr`` ``(n,)``
    scratch); ``rd`` ``(n,)`` the pivots' reciprocals. Returns whether every pivot ``d_j`` was above
    ``SCHUR_PIVOT S_j`` (else ``H`` is left part factored: the caller refactors)."""
    for j in range(n):
        lr[j] = -1.0
    for i in range(n):
        f = int(fe[i])
        if i > lr[f]:
            lr[f] = i
    last = -1.0
    for j in range(n):
        last = lr[j] if lr[j] > last else last
        lr[j] = last
    for j in range(n):
        fj = int(fe[j])
        d = H[j, j] - _dot4_from(H, j, j, fj, j)
        if not d > SCHUR_PIVOT * S[j]:
            return False
        ljj = math.sqrt(d)
        H[j, j] = ljj
        rl = 1.0 / ljj
        rd[j] = rl
        i = j + 1
        end = int(lr[j]) + 1
        while i + 4 <= end:
            f0 = min(min(fe[i], fe[i + 1]), min(fe[i + 2], fe[i + 3]))
            if f0 <= j:
                p0 = int(f0) if f0 > fj else fj
                d0, d1, d2, d3 = _dot4x4_from(H, i, j, p0, j)
                H[i, j] = (H[i, j] - d0) * rl
                H[i + 1, j] = (H[i + 1, j] - d1) * rl
                H[i + 2, j] = (H[i + 2, j] - d2) * rl
                H[i + 3, j] = (H[i + 3, j] - d3) * rl
            i += 4
        while i < end:
            fi = int(fe[i])
            if fi <= j:
                H[i, j] = (H[i, j] - _dot4_from(H, i, j, fi if fi > fj else fj, j)) * rl
            i += 1
    return True


@njit(cache=True, fastmath=False)
def _schur_solve(L, n, fe, rd, D, iw, free, jd0, Z, C, v):
    """Solve ``(L L^T + U U^T) z = v`` in place on ``v[:n]``: ``L`` the envelope factor of :func:`_chol_env`
    (the Hessian of the sparse columns), ``U`` ``(n, 6)`` the free dense columns ``D[p] / sqrt(w)`` (``D``
    ``(nd, n)``, ``nd <= 6``; ``free[jd0 + p]`` 1 if column ``jd0 + p`` is free, a bound one's column of ``U``
    zero). By the Sherman-Morrison-Woodbury identity on the factored form ``L (I + Y Y^T) L^T``,
    ``Y = L^-1 U``: ``z = L^-T (v' - Y (I + Y^T Y)^-1 Y^T v')``, ``v' = L^-1 v`` (Golub & Van Loan 2013,
    *Matrix Computations*, 4th ed., sec. 2.1.4), so the dense columns' rank-6 part stays out of the factor.
    ``Y`` and ``v'`` in one pass over ``L``'s envelope (seven independent sums), ``Y^T Y`` and ``Y^T v'``
    summed as ``Y``'s rows come. ``Z`` ``(n, 6)``, ``C`` ``(7, 6)``: scratch."""
    nd = D.shape[0]
    for i in range(n):
        for k in range(6):
            Z[i, k] = 0.0
    for p in range(nd):
        if free[jd0 + p] != 0.0:
            sc = math.sqrt(iw[jd0 + p])
            for i in range(n):
                Z[i, p] = D[p, i] * sc
    c00 = c10 = c11 = c20 = c21 = c22 = c30 = c31 = c32 = c33 = 0.0
    c40 = c41 = c42 = c43 = c44 = c50 = c51 = c52 = c53 = c54 = c55 = 0.0
    t0 = t1 = t2 = t3 = t4 = t5 = 0.0
    for i in range(n):
        vi = v[i]
        z0 = Z[i, 0]
        z1 = Z[i, 1]
        z2 = Z[i, 2]
        z3 = Z[i, 3]
        z4 = Z[i, 4]
        z5 = Z[i, 5]
        for p in range(int(fe[i]), i):
            lp = L[i, p]
            vi -= lp * v[p]
            z0 -= lp * Z[p, 0]
            z1 -= lp * Z[p, 1]
            z2 -= lp * Z[p, 2]
            z3 -= lp * Z[p, 3]
            z4 -= lp * Z[p, 4]
            z5 -= lp * Z[p, 5]
        ri = rd[i]
        vi *= ri
        z0 *= ri
        z1 *= ri
        z2 *= ri
        z3 *= ri
        z4 *= ri
        z5 *= ri
        v[i] = vi
        Z[i, 0] = z0
        Z[i, 1] = z1
        Z[i, 2] = z2
        Z[i, 3] = z3
        Z[i, 4] = z4
        Z[i, 5] = z5
        c00 += z0 * z0
        c10 += z1 * z0
        c11 += z1 * z1
        c20 += z2 * z0
        c21 += z2 * z1
        c22 += z2 * z2
        c30 += z3 * z0
        c31 += z3 * z1
        c32 += z3 * z2
        c33 += z3 * z3
        c40 += z4 * z0
        c41 += z4 * z1
        c42 += z4 * z2
        c43 += z4 * z3
        c44 += z4 * z4
        c50 += z5 * z0
        c51 += z5 * z1
        c52 += z5 * z2
        c53 += z5 * z3
        c54 += z5 * z4
        c55 += z5 * z5
        t0 += z0 * vi
        t1 += z1 * vi
        t2 += z2 * vi
        t3 += z3 * vi
        t4 += z4 * vi
        t5 += z5 * vi
    C[0, 0] = 1.0 + c00
    C[1, 0] = c10
    C[1, 1] = 1.0 + c11
    C[2, 0] = c20
    C[2, 1] = c21
    C[2, 2] = 1.0 + c22
    C[3, 0] = c30
    C[3, 1] = c31
    C[3, 2] = c32
    C[3, 3] = 1.0 + c33
    C[4, 0] = c40
    C[4, 1] = c41
    C[4, 2] = c42
    C[4, 3] = c43
    C[4, 4] = 1.0 + c44
    C[5, 0] = c50
    C[5, 1] = c51
    C[5, 2] = c52
    C[5, 3] = c53
    C[5, 4] = c54
    C[5, 5] = 1.0 + c55
    t = C[6]
    t[0] = t0
    t[1] = t1
    t[2] = t2
    t[3] = t3
    t[4] = t4
    t[5] = t5
    # C = I + Y^T Y (>= I: its pivots >= 1), its Cholesky, and t = C^-1 Y^T v'
    for k in range(6):
        d = C[k, k]
        for p in range(k):
            d -= C[k, p] * C[k, p]
        C[k, k] = math.sqrt(d)
        for k2 in range(k + 1, 6):
            s = C[k2, k]
            for p in range(k):
                s -= C[k2, p] * C[k, p]
            C[k2, k] = s / C[k, k]
    for k in range(6):
        s = t[k]
        for p in range(k):
            s -= C[k, p] * t[p]
        t[k] = s / C[k, k]
    for k in range(5, -1, -1):
        s = t[k]
        for p in range(k + 1, 6):
            s -= C[p, k] * t[p]
        t[k] = s / C[k, k]
    # v' - Y t, then L^-T
    t0, t1, t2, t3, t4, t5 = t[0], t[1], t[2], t[3], t[4], t[5]
    for i in range(n):
        v[i] -= ((Z[i, 0] * t0 + Z[i, 1] * t1) + (Z[i, 2] * t2 + Z[i, 3] * t3)) + (Z[i, 4] * t4 + Z[i, 5] * t5)
    for i in range(n - 1, -1, -1):
        vi = v[i] * rd[i]
        v[i] = vi
        for p in range(int(fe[i]), i):  # the column of L^T, subtracted along the row of L (its memory)
            v[p] -= L[i, p] * vi


@njit(cache=True, fastmath=False)
def _exact_step(u, v, iw, ulo, uhi, slope, ta, tb, q):
    """The exact maximizer ``t > 0`` of the dual along a direction: ``phi(t) = d(lam + t dlam)``.

    ``u = A^T lam``, ``v = A^T dlam`` (m,), ``slope = phi'(0) > 0``. ``phi'`` is piecewise linear and
    decreasing: muscle ``j`` is free (its ``x_j`` follows ``c_j + (u_j + t v_j) / w_j``) for
    ``t`` in ``(ta_j, tb_j)`` and adds ``v_j^2 / w_j`` to the curvature there. Walks the breakpoints
    from 0 to the root of ``phi'``. Returns ``-1`` if ``phi'`` stays positive for ever: then ``dlam`` is a
    Farkas certificate of infeasibility. ``q`` (m,): scratch, each muscle's ``v_j^2 / w_j``. ``iw = 1 / w``,
    ``ulo = w (lo - c)``, ``uhi = w (hi - c)`` (:func:`_rw_offset`): the breakpoints ``(ulo_j - u_j) / v_j``
    and ``(uhi_j - u_j) / v_j`` by one division each.
    """
    m = u.shape[0]
    for j in range(m):
        vj = v[j]
        if vj == 0.0:
            ta[j] = np.inf
            tb[j] = -np.inf
            q[j] = 0.0
            continue
        q[j] = vj * vj * iw[j]
        rv = 1.0 / vj
        t1 = (ulo[j] - u[j]) * rv
        t2 = (uhi[j] - u[j]) * rv
        swap = t1 > t2  # selects, not a branch: the sign of v_j is not predictable
        ta[j] = t2 if swap else t1
        tb[j] = t1 if swap else t2
    t = 0.0
    d1 = slope
    for _k in range(2 * m + 2):
        # the curvature and the next breakpoint by selects (adding 0.0 and taking inf change nothing: the
        # same sums in the same order, the same minimum)
        kap = 0.0
        t_next = np.inf
        for j in range(m):
            a = ta[j]
            bj = tb[j]
            kap += q[j] if (a <= t and t < bj) else 0.0
            na = a if t < a else np.inf
            nb = bj if t < bj else np.inf
            t_next = na if na < t_next else t_next
            t_next = nb if nb < t_next else t_next
        if kap > 0.0 and d1 <= kap * (t_next - t):
            return t + d1 / kap
        if t_next == np.inf:
            return -1.0
        d1 -= kap * (t_next - t)
        t = t_next
        if d1 <= 0.0:
            return t
    return t


@njit(cache=True, fastmath=False)
def _ssn(A, b, lo, hi, w, c, x, work, tol, certify, farkas_first=True, jd0=0, jd1=0):
    """Maximize the dual of ``min 1/2 sum w (x - c)^2, A x = b, lo <= x <= hi`` from ``lam = work[o_lam:]``.

    Each step: the generalized Newton direction ``(A_F W_F^-1 A_F^T) dlam = b - A x`` over the muscles
    ``F`` strictly inside their box (:func:`_chol_mod` where ``F`` leaves a direction empty), then the
    exact step along it (:func:`_exact_step`). Returns ``(status, steps)``: ``STATUS_EXACT`` with ``x`` the
    solution and the multipliers in ``work``; ``STATUS_INFEASIBLE`` when a Farkas certificate is found
    (only if ``certify``); ``STATUS_ITERATION_LIMIT`` otherwise. ``x`` is always in the box. The column
    sparsity must be in ``work`` (:func:`_sparsity_scale`).

    ``farkas_first`` false: no Farkas check before the first step (a warm start from a problem solved
    exactly is rarely a certificate; the check follows every later step, and a direction along which the
    dual rises for ever is checked as always). Each step's Hessian after the first is the last one updated
    by the muscles that entered or left the free set, when few did (:data:`HESS_UPDATE_MAX`).

    Columns ``jd0 .. jd1 - 1``: a dense block (the free root's six, nonzero on nearly every row): in a Hessian
    summed anew they are added row by row of ``H`` from a dense copy (``D`` ``(jd1 - jd0, n)``, zeros
    included, in the scratch of :func:`_bvls`' normal equations), each entry's terms in the same column order
    as the sparse sum (a zero adds nothing), so the same Hessian to the bit with contiguous inner loops
    (``jd0 = jd1``: none). On :data:`SCHUR_MIN_ROWS` rows or more a block of up to six columns stays out of the
    Hessian instead: the others' Hessian is factored within its envelope (:func:`_chol_env`, each row's first
    column tracked as it is summed and updated) and the block's rank-``nd`` term solved by Woodbury
    (:func:`_schur_solve`); a step whose reduced pivot falls below :data:`SCHUR_PIVOT` takes the whole
    Hessian's modified Cholesky (the same Newton step within rounding either way).
    """
    n, m = A.shape
    (o_lam, o_dl, o_g, _, _, _, _, o_H, o_u, o_ut, _, _, _, _, _, _, _, _, o_cnt, _, o_idx, o_N, _,
     o_S, o_ta, o_tb, o_v) = _offsets(n, m)
    lam = work[o_lam:o_lam + n]
    dl = work[o_dl:o_dl + n]
    g = work[o_g:o_g + n]
    H = work[o_H:o_H + n * n].reshape((n, n))
    u = work[o_u:o_u + m]
    ut = work[o_ut:o_ut + m]
    v = work[o_v:o_v + m]
    ta = work[o_ta:o_ta + m]
    tb = work[o_tb:o_tb + m]
    S = work[o_S:o_S + n]
    cnt = work[o_cnt:o_cnt + m].view(np.int64)  # nonzeros per column, stored as int64
    idx = work[o_idx:o_idx + m * n].view(np.int64).reshape((m, n))  # row indices, stored as int64
    o_val = _val_offset(n, m)
    val = work[o_val:o_val + m * n].reshape((m, n))
    q = work[o_val + m * n:o_val + m * n + m]
    o_rw = _rw_offset(n, m)
    iw = work[o_rw:o_rw + m]
    ulo = work[o_rw + m:o_rw + 2 * m]
    uhi = work[o_rw + 2 * m:o_rw + 3 * m]
    S[:] = 0.0
    for j in range(m):
        iwj = 1.0 / w[j]
        iw[j] = iwj
        ulo[j] = w[j] * (lo[j] - c[j])
        uhi[j] = w[j] * (hi[j] - c[j])
        if hi[j] > lo[j]:
            for k in range(int(cnt[j])):
                vk = val[j, k]
                S[int(idx[j, k])] += vk * vk * iwj
    nd = jd1 - jd0
    nd = nd if 0 <= jd0 <= jd1 <= m and nd * n <= 2 * m * m else 0
    D = work[o_N:o_N + nd * n].reshape((nd, n))
    # the dense block kept out of the factor (_schur_solve); its scratch after D, where the work has room for it
    schur = 0 < nd <= 6 and n >= SCHUR_MIN_ROWS and (nd + 9) * n + 42 <= 2 * m * m
    o_z = o_N + nd * n
    ns = n if schur else 0  # empty otherwise: a small problem's work may end before them
    Zs = work[o_z:o_z + 6 * ns].reshape((ns, 6))
    fe = work[o_z + 6 * ns:o_z + 7 * ns]  # each row's first column in the sparse columns' Hessian
    rd = work[o_z + 7 * ns:o_z + 8 * ns]
    lr = work[o_z + 8 * ns:o_z + 9 * ns]
    Cs = work[o_z + 9 * ns:o_z + 9 * ns + (42 if schur else 0)].reshape((7 if schur else 0, 6))
    for p in range(nd):
        for i in range(n):
            D[p, i] = 0.0
        j = jd0 + p
        for k in range(int(cnt[j])):
            D[p, int(idx[j, k])] = val[j, k]
    jd1 = jd0 + nd
    _atv(val, cnt, idx, lam, u)
    _primal(u, iw, c, lo, hi, x)
    o_hc = _hc_offset(n, m)
    Hc = work[o_hc:o_hc + n * n].reshape((n, n))
    pf = work[o_hc + n * n:o_hc + n * n + m]
    rc = work[o_hc + n * n + m:o_hc + n * n + m + n]
    have_h = False
    for it in range(SSN_MAXIT):
        _axv(val, cnt, idx, x, g)
        gn = 0.0
        for i in range(n):
            g[i] = b[i] - g[i]
            gn = max(gn, abs(g[i]))
        if gn <= tol:
            return STATUS_EXACT, it
        if certify and (it > 0 or farkas_first) and _farkas(val, cnt, idx, b, lo, hi, g, ut):
            return STATUS_INFEASIBLE, it
        # generalized Hessian over the muscles strictly inside their box (lower triangle): the last step's
        # updated by the muscles that entered or left when few did (a row no free muscle keeps is zeroed
        # exactly), else summed anew
        nchg = 0
        if have_h:
            for j in range(m):
                fr = 1.0 if ulo[j] < u[j] < uhi[j] else 0.0  # lo < c + u / w < hi
                nchg += fr != pf[j]
        if have_h and HESS_UPDATE_MAX * nchg <= m:
            for i in range(n):
                for k in range(i + 1):
                    H[i, k] = Hc[i, k]
            for j in range(m):
                fr = 1.0 if ulo[j] < u[j] < uhi[j] else 0.0
                if fr != pf[j]:
                    pf[j] = fr
                    sg = iw[j] if fr != 0.0 else -iw[j]
                    dc = 1.0 if fr != 0.0 else -1.0
                    if schur and jd0 <= j < jd1:  # the dense block stays out of H (_schur_solve)
                        for k1 in range(int(cnt[j])):
                            rc[int(idx[j, k1])] += dc
                        continue
                    r0 = float(idx[j, 0]) if cnt[j] > 0 else 0.0
                    for k1 in range(int(cnt[j])):
                        i1 = int(idx[j, k1])
                        rc[i1] += dc
                        if schur and fr != 0.0 and r0 < fe[i1]:  # fe is a superset of the envelope: widened only
                            fe[i1] = r0
                        f = val[j, k1] * sg
                        for k2 in range(k1 + 1):
                            H[i1, int(idx[j, k2])] += f * val[j, k2]
            for i in range(n):
                if rc[i] == 0.0:
                    for k in range(i + 1):
                        H[i, k] = 0.0
                    for k in range(i + 1, n):
                        H[k, i] = 0.0
        else:
            for i in range(n):
                rc[i] = 0.0
                if schur:
                    fe[i] = i
                for k in range(i + 1):
                    H[i, k] = 0.0
            for j in range(m):
                if jd0 <= j < jd1:  # the dense block, after the columns before it (below)
                    pf[j] = 1.0 if ulo[j] < u[j] < uhi[j] else 0.0
                    if schur:  # kept out of H (_schur_solve): counted only
                        if pf[j] != 0.0:
                            for k1 in range(int(cnt[j])):
                                rc[int(idx[j, k1])] += 1.0
                        continue
                    if j == jd1 - 1:
                        for i in range(n):
                            for p in range(nd):
                                if pf[jd0 + p] != 0.0:
                                    if D[p, i] != 0.0:
                                        rc[i] += 1.0
                                        f = D[p, i] * iw[jd0 + p]
                                        for k in range(i + 1):
                                            H[i, k] += f * D[p, k]
                    continue
                if ulo[j] < u[j] < uhi[j]:  # lo < c + u / w < hi
                    pf[j] = 1.0
                    iwj = iw[j]
                    r0 = float(idx[j, 0]) if cnt[j] > 0 else 0.0
                    for k1 in range(int(cnt[j])):
                        i1 = int(idx[j, k1])
                        rc[i1] += 1.0
                        if schur and r0 < fe[i1]:
                            fe[i1] = r0
                        f = val[j, k1] * iwj
                        for k2 in range(k1 + 1):
                            H[i1, int(idx[j, k2])] += f * val[j, k2]
                else:
                    pf[j] = 0.0
        for i in range(n):
            for k in range(i + 1):
                Hc[i, k] = H[i, k]
        have_h = True
        # a DOF no free muscle moves: d is linear in its multiplier there, so step that multiplier alone
        # to its exact maximum (through the muscles it brings into their box) before any Newton step
        moved = False
        for i in range(n):
            if (H[i, i] != 0.0) if not schur else (rc[i] != 0.0):
                continue
            gi = b[i]
            for j in range(m):
                gi -= A[i, j] * x[j]
            if abs(gi) <= tol:
                continue
            sgn = 1.0 if gi > 0.0 else -1.0
            for j in range(m):
                v[j] = sgn * A[i, j]
            t = _exact_step(u, v, iw, ulo, uhi, abs(gi), ta, tb, q)
            if t < 0.0:  # unbounded along this multiplier: a certificate, or left to the Newton step
                if certify:
                    dl[:] = 0.0
                    dl[i] = sgn
                    if _farkas(val, cnt, idx, b, lo, hi, dl, ut):
                        return STATUS_INFEASIBLE, it
                continue
            lam[i] += sgn * t
            for j in range(m):
                if v[j] != 0.0:
                    u[j] += t * v[j]
                    x[j] = min(max(c[j] + u[j] * iw[j], lo[j]), hi[j])
            moved = True
        if moved:
            _atv(val, cnt, idx, lam, u)
            _primal(u, iw, c, lo, hi, x)
            continue
        for i in range(n):
            H[i, i] *= 1.0 + 1e-14  # the Newton step stays exact; rounding cannot make a pivot negative
            dl[i] = g[i]
        if schur and _chol_env(H, n, S, fe, rd, lr):  # the sparse columns' factor, the dense block by Woodbury
            _schur_solve(H, n, fe, rd, D, iw, pf, jd0, Zs, Cs, dl)
        else:
            if schur:  # a small pivot without the dense block: the whole Hessian's modified Cholesky
                for i in range(n):
                    for k in range(i + 1):
                        H[i, k] = Hc[i, k]
                for i in range(n):
                    for p in range(nd):
                        if pf[jd0 + p] != 0.0 and D[p, i] != 0.0:
                            f = D[p, i] * iw[jd0 + p]
                            for k in range(i + 1):
                                H[i, k] += f * D[p, k]
                    H[i, i] *= 1.0 + 1e-14
            _chol_mod(H, n, S)
            _chol_solve_pd(H, n, dl)
        slope = 0.0
        for i in range(n):
            slope += g[i] * dl[i]
        _atv(val, cnt, idx, dl, v)
        t = _exact_step(u, v, iw, ulo, uhi, slope, ta, tb, q)
        if t < 0.0:
            if certify and _farkas(val, cnt, idx, b, lo, hi, dl, ut):
                return STATUS_INFEASIBLE, it
            t = 1.0
        for i in range(n):
            lam[i] += t * dl[i]
        _atv(val, cnt, idx, lam, u)
        _primal(u, iw, c, lo, hi, x)
    _axv(val, cnt, idx, x, g)
    gn = 0.0
    for i in range(n):
        g[i] = b[i] - g[i]  # the residual, as after every step (solve reads it)
        gn = max(gn, abs(g[i]))
    return (STATUS_EXACT if gn <= tol else STATUS_ITERATION_LIMIT), SSN_MAXIT


# --- bounded-variable least squares -------------------------------------------------------------

@njit(cache=True, fastmath=False)
def _bvls(A, b, lo, hi, x, work, tol_g):
    """``min ||A x - b||^2`` over the box (Stark & Parker 1995), from ``x`` (clipped into the box).

    An active-set method: the free muscles take the least-squares step of
    their normal equations (semidefinite Cholesky: dependent columns stay
    put), a step that leaves the box stops at the first bound; then the bound
    muscle whose gradient points most into the box is freed, until none does
    (KKT). A freed muscle that the next step would push straight back out is
    barred until some step moves. Returns the outer iterations; the gradient
    ``A^T (b - A x)`` at the end is left in ``work[o_gr:]``.
    """
    n, m = A.shape
    (_, _, _, _, _, o_y, _, _, _, _, _, _, _, _, o_st, o_s, o_F, o_ban, o_cnt, o_gr, o_idx, o_N, o_L, _, _, _, _) = _offsets(n, m)
    st = work[o_st:o_st + m]
    s = work[o_s:o_s + m]
    F = work[o_F:o_F + m]
    ban = work[o_ban:o_ban + m]
    cnt = work[o_cnt:o_cnt + m].view(np.int64)  # nonzeros per column, stored as int64
    gr = work[o_gr:o_gr + m]
    y = work[o_y:o_y + n]
    idx = work[o_idx:o_idx + m * n].view(np.int64).reshape((m, n))  # row indices, stored as int64
    N = work[o_N:o_N + m * m].reshape((m, m))
    L = work[o_L:o_L + m * m].reshape((m, m))
    for j in range(m):
        for k in range(j + 1):
            acc = 0.0
            for i in range(n):
                acc += A[i, j] * A[i, k]
            N[j, k] = acc
            N[k, j] = acc
    for j in range(m):
        ban[j] = 0.0
        if not hi[j] > lo[j]:
            x[j] = lo[j]
            st[j] = 2.0  # fixed
        elif not x[j] > lo[j]:  # also NaN
            x[j] = lo[j]
            st[j] = -1.0
        elif x[j] >= hi[j]:
            x[j] = hi[j]
            st[j] = 1.0
        else:
            st[j] = 0.0
    freed = -1
    maxit = BVLS_MAXIT * m + 10
    outer = 0
    while outer < maxit:
        outer += 1
        for _inner in range(m + 1):
            k = 0
            for j in range(m):
                if st[j] == 0.0:
                    F[k] = j
                    k += 1
            if k == 0:
                break
            _ax(A, cnt, idx, x, y)
            for i in range(n):
                y[i] = b[i] - y[i]
            for a in range(k):
                ja = int(F[a])
                acc = 0.0
                for q in range(int(cnt[ja])):
                    i = int(idx[ja, q])
                    acc += A[i, ja] * y[i]
                s[a] = acc
                for c2 in range(a + 1):
                    L[a, c2] = N[ja, int(F[c2])]
            _chol(L, k, CHOL_SKIP)
            _chol_solve(L, k, s)
            alpha = 1.0
            hit = -1
            hitv = 0.0
            for a in range(k):
                j = int(F[a])
                d = s[a]
                if x[j] + d < lo[j] and d < 0.0:
                    al = (lo[j] - x[j]) / d
                    if al < alpha:
                        alpha, hit, hitv = al, j, lo[j]
                elif x[j] + d > hi[j] and d > 0.0:
                    al = (hi[j] - x[j]) / d
                    if al < alpha:
                        alpha, hit, hitv = al, j, hi[j]
            alpha = max(alpha, 0.0)
            for a in range(k):
                j = int(F[a])
                x[j] = min(max(x[j] + alpha * s[a], lo[j]), hi[j])
            if hit < 0:
                for j in range(m):
                    ban[j] = 0.0
                break
            x[hit] = hitv
            for a in range(k):  # the muscles the step took to a bound
                j = int(F[a])
                if x[j] <= lo[j]:
                    x[j], st[j] = lo[j], -1.0
                elif x[j] >= hi[j]:
                    x[j], st[j] = hi[j], 1.0
            if alpha > 0.0:
                for j in range(m):
                    ban[j] = 0.0
            elif hit == freed:
                ban[hit] = 1.0
        # KKT: the bound muscle whose negative gradient points most into the box
        _ax(A, cnt, idx, x, y)
        for i in range(n):
            y[i] = b[i] - y[i]
        _at(A, cnt, idx, y, gr)
        best = tol_g
        jb = -1
        for j in range(m):
            if ban[j] != 0.0:
                continue
            if st[j] == -1.0 and gr[j] > best:
                best, jb = gr[j], j
            elif st[j] == 1.0 and -gr[j] > best:
                best, jb = -gr[j], j
        if jb < 0:
            break
        st[jb] = 0.0
        freed = jb
    return outer


# --- primal active set and the chain -----------------------------------------------------------

@njit(cache=True, fastmath=False)
def _pas(A, b, lo, hi, w, c, x, work, tol_mu):
    """(SO) by a primal active-set method from ``x`` in the box with ``A x = b`` (Nocedal & Wright 2006, 16.5).

    The bound muscles stay at their bounds; the free ones take the step ``p`` of
    ``min 1/2 sum w (x + p - c)^2`` with ``A_F p = 0``: ``p = c - x + W^-1 A^T lam``,
    ``(A_F W_F^-1 A_F^T) lam = A_F (x_F - c_F)`` (consistent, so a semidefinite Cholesky gives a basic
    ``lam`` when ``A_F`` loses rank). A step leaving the box stops at the first bound; at ``p = 0`` the
    bound muscle with the most negative multiplier is freed, until none is (KKT); one freed and pushed
    straight back by a zero step (degeneracy) is barred until a step moves. Finite; the torque stays
    met to rounding. Returns the iterations, ``-1`` at the iteration limit; ``lam`` is left in ``work``.
    """
    n, m = A.shape
    (o_lam, _, _, _, _, _, _, o_H, _, o_ut, _, _, _, _, o_st, o_s, _, o_ban, o_cnt, _, o_idx, _, _,
     _, _, _, _) = _offsets(n, m)
    ban = work[o_ban:o_ban + m]
    lam = work[o_lam:o_lam + n]
    H = work[o_H:o_H + n * n].reshape((n, n))
    ut = work[o_ut:o_ut + m]
    st = work[o_st:o_st + m]
    p = work[o_s:o_s + m]
    cnt = work[o_cnt:o_cnt + m].view(np.int64)  # nonzeros per column, stored as int64
    idx = work[o_idx:o_idx + m * n].view(np.int64).reshape((m, n))  # row indices, stored as int64
    xs = 0.0
    freed = -1
    at_min = False
    for j in range(m):
        ban[j] = 0.0
        xs = max(xs, abs(lo[j]), abs(hi[j]), abs(c[j]))
        if not hi[j] > lo[j]:
            x[j], st[j] = lo[j], 2.0
        elif x[j] <= lo[j]:
            x[j], st[j] = lo[j], -1.0
        elif x[j] >= hi[j]:
            x[j], st[j] = hi[j], 1.0
        else:
            st[j] = 0.0
    for it in range(BVLS_MAXIT * m + 10):
        for i in range(n):
            lam[i] = 0.0
            for k in range(i + 1):
                H[i, k] = 0.0
        for j in range(m):
            if st[j] == 0.0:
                d = x[j] - c[j]
                iw = 1.0 / w[j]
                for k1 in range(int(cnt[j])):
                    i1 = int(idx[j, k1])
                    lam[i1] += A[i1, j] * d
                    f = A[i1, j] * iw
                    for k2 in range(k1 + 1):
                        i2 = int(idx[j, k2])
                        H[i1, i2] += f * A[i2, j]
        _chol(H, n, CHOL_SKIP)
        _chol_solve(H, n, lam)
        _at(A, cnt, idx, lam, ut)
        if not at_min:
            pmax = 0.0
            for j in range(m):
                p[j] = c[j] - x[j] + ut[j] / w[j] if st[j] == 0.0 else 0.0
                pmax = max(pmax, abs(p[j]))
            at_min = pmax <= 1e-12 * xs
        if at_min:  # the minimizer on this working set (after a full step, or no step): KKT
            worst = -tol_mu
            jb = -1
            for j in range(m):
                if ban[j] != 0.0:
                    continue
                mu = w[j] * (x[j] - c[j]) - ut[j]  # multiplier of the bound (>= 0 at lo, <= 0 at hi)
                if st[j] == -1.0 and mu < worst:
                    worst, jb = mu, j
                elif st[j] == 1.0 and -mu < worst:
                    worst, jb = -mu, j
            if jb < 0:
                return it
            st[jb] = 0.0
            freed = jb
            at_min = False
            continue
        alpha = 1.0
        hit = -1
        for j in range(m):
            if p[j] < 0.0 and x[j] + p[j] < lo[j]:
                al = (lo[j] - x[j]) / p[j]
                if al < alpha:
                    alpha, hit = al, j
            elif p[j] > 0.0 and x[j] + p[j] > hi[j]:
                al = (hi[j] - x[j]) / p[j]
                if al < alpha:
                    alpha, hit = al, j
        alpha = max(alpha, 0.0)
        for j in range(m):
            if st[j] == 0.0:
                x[j] = min(max(x[j] + alpha * p[j], lo[j]), hi[j])
        if alpha > 0.0:
            ban[:] = 0.0
        at_min = hit < 0
        if hit >= 0:
            x[hit] = lo[hit] if p[hit] < 0.0 else hi[hit]
            st[hit] = -1.0 if p[hit] < 0.0 else 1.0
            if alpha == 0.0 and hit == freed:  # freed and pushed straight back (degenerate): bar it a while
                ban[hit] = 1.0
    return -1


@njit(cache=True, inline="always")
def _g1(a, q, c, lo, hi, lam, x):
    """One row: ``x(lam) = clip(c + lam q, lo, hi)`` (``q = a / w``) into ``x``; returns ``(g, F, C, S)`` with
    ``g = a.x(lam)``, ``F`` the torque of the muscles at a bound, ``C = sum_free a c`` and
    ``S = sum_free a q`` (the slope of ``g`` there)."""
    g = 0.0
    F = 0.0
    C = 0.0
    S = 0.0
    for j in range(a.shape[0]):
        aj = a[j]
        v = c[j] + lam * q[j]
        if v <= lo[j]:
            x[j] = lo[j]
            F += aj * lo[j]
        elif v >= hi[j]:
            x[j] = hi[j]
            F += aj * hi[j]
        else:
            x[j] = v
            C += aj * c[j]
            S += aj * q[j]
    g = F + C + lam * S
    return g, F, C, S


@njit(cache=True, inline="always")
def _so_1d(A, b, lo, hi, w, c, x, r, work):
    """(SO) with one equality row (``n_c = 1``), exactly: the multiplier ``lam`` of ``a.x = b`` is the
    root of the nondecreasing, piecewise-linear ``g(lam) = sum_j a_j clip(c_j + lam a_j / w_j, lo_j, hi_j)``
    (the KKT conditions of the separable problem; Brucker 1984, Oper. Res. Lett. 3:163, for the
    continuous quadratic knapsack). Warm start: from the last period's ``lam`` one linear step on its
    active set, accepted if it meets the torque (the active set did not change: two passes over the
    muscles). Otherwise the breakpoints ``lam = (bound - c_j) w_j / a_j`` are sorted and bisected, and
    the root solved on its linear piece. Out of reach (``b`` beyond ``sum max/min(a lo, a hi)``) the
    muscles sit at the bounds nearest ``b`` (the least-squares torque; muscles with ``a_j = 0`` at
    ``clip(c_j)``, the least effort): the lexicographic problem of :func:`static_optimization`."""
    m = A.shape[1]
    a = A[0]
    bb = b[0]
    offs = _offsets(1, m)
    o_t = offs[24]
    q = work[offs[8]:offs[8] + m]  # a / w (the general solver's u, unused here)
    work[2] = 0.0
    work[3] = 0.0
    gmin = 0.0
    gmax = 0.0
    scale = abs(bb)  # the torque scale of _scale, in the same pass
    for j in range(m):
        aj = a[j]
        q[j] = aj / w[j]
        scale += abs(aj) * max(abs(lo[j]), abs(hi[j]))
        if aj > 0.0:
            gmin += aj * lo[j]
            gmax += aj * hi[j]
        elif aj < 0.0:
            gmin += aj * hi[j]
            gmax += aj * lo[j]
    if not math.isfinite(scale + gmin + gmax):  # NaN or inf in the problem: stay in the box, flag it
        for j in range(m):
            x[j] = min(max(x[j], lo[j]), hi[j]) if math.isfinite(x[j]) and math.isfinite(lo[j] + hi[j]) else (
                lo[j] if math.isfinite(lo[j]) else 0.0)
        r[:] = np.inf
        work[0] = work[4] = work[5] = 0.0
        return STATUS_ITERATION_LIMIT
    tol = EQ_RTOL * scale + EQ_ATOL
    if bb >= gmax or bb <= gmin:  # at or beyond the edge of the reachable torque: every muscle at a bound
        up = bb >= gmax
        for j in range(m):
            if a[j] == 0.0:
                x[j] = min(max(c[j], lo[j]), hi[j])
            elif (a[j] > 0.0) == up:
                x[j] = hi[j]
            else:
                x[j] = lo[j]
        work[0] = 0.0
        work[1] = 1.0
        res = _residual(A, x, b, r)
        return STATUS_EXACT if res <= tol else STATUS_INFEASIBLE
    lam0 = work[_HDR]
    if work[0] == 1.0 and math.isfinite(lam0):  # warm: one linear step on the last active set
        g, F, C, S = _g1(a, q, c, lo, hi, lam0, x)
        if S > 0.0:
            lam = (bb - F - C) / S
            g = _g1(a, q, c, lo, hi, lam, x)[0]
            if abs(g - bb) <= tol:
                work[_HDR] = lam
                work[1] = 2.0
                r[0] = g - bb
                return STATUS_EXACT
    # cold: the breakpoints, sorted (insertion: m is small), then bisection to the piece holding the root
    t = work[o_t:o_t + 2 * m]
    nb = 0
    for j in range(m):
        if a[j] != 0.0:
            for bound in (lo[j], hi[j]):
                v = (bound - c[j]) / q[j]
                k = nb
                while k > 0 and t[k - 1] > v:
                    t[k] = t[k - 1]
                    k -= 1
                t[k] = v
                nb += 1
    # g(t[0]) = gmin < b < gmax = g(t[nb-1]): find k with g(t[k]) <= b <= g(t[k+1])
    i0 = 0
    i1 = nb - 1
    evals = 0
    while i1 - i0 > 1:
        mid = (i0 + i1) // 2
        evals += 1
        if _g1(a, q, c, lo, hi, t[mid], x)[0] <= bb:
            i0 = mid
        else:
            i1 = mid
    g, F, C, S = _g1(a, q, c, lo, hi, 0.5 * (t[i0] + t[i1]), x)  # the active set of that piece
    if S > 0.0:
        lam = min(max((bb - F - C) / S, t[i0]), t[i1])
    else:  # a flat piece at b: any lam in it
        lam = t[i0]
    _g1(a, q, c, lo, hi, lam, x)
    work[_HDR] = lam
    work[0] = 1.0
    work[1] = 2.0 + evals
    res = _residual(A, x, b, r)
    return STATUS_EXACT if res <= tol else STATUS_ITERATION_LIMIT


@njit(cache=True, fastmath=False)
def solve(A, b, lo, hi, w, c, x, r, work):
    """``min sum w (x - c)^2`` s.t. ``A x = b`` in the box, lexicographic least squares first when out of
    reach; arguments and status as :func:`limbctl.control.allocation.static_optimization` (``c`` (m,))."""
    n, m = A.shape
    if n == 1:  # one DOF: the exact 1-D root in the multiplier, without the general solver's set-up
        return _so_1d(A, b, lo, hi, w, c, x, r, work)
    o_cnt, o_idx = _offsets(n, m)[18], _offsets(n, m)[20]
    cnt = work[o_cnt:o_cnt + m].view(np.int64)  # nonzeros per column, stored as int64
    idx = work[o_idx:o_idx + m * n].view(np.int64).reshape((m, n))  # row indices, stored as int64
    o_val = _val_offset(n, m)
    val = work[o_val:o_val + m * n].reshape((m, n))
    scale = _sparsity_scale(A, b, lo, hi, cnt, idx, val, r)  # r: scratch until the residual is written
    return _solve_scaled(A, b, lo, hi, w, c, x, r, work, scale, m, m)  # m, m: no dense block (not the literal 0:
    # a literal argument is a signature of its own, the whole solver compiled twice)


@njit(cache=True, fastmath=False)
def solve_pattern(A, b, lo, hi, w, c, x, r, work, pcnt, prow, jd0, jd1):
    """:func:`solve` with each column's sparsity known (:func:`_pattern_scale`: ``prow[j, :pcnt[j]]``
    ascending candidate rows of column ``j``, ``A`` zero at its other rows; ``pcnt[j] < 0``: all rows), so that
    only the candidates of those columns are read for the column sparsity, the same sparsity and scale as
    :func:`solve`'s scan (the full body's muscle block is ~5 % nonzero: ``A = R G`` with the sparsity of MuJoCo's
    moment arms, :func:`limbctl.plants.mujoco_terms.moment_arms_at_rows`); columns ``jd0 .. jd1 - 1`` a dense
    block whose Hessian terms are summed by rows (:func:`_ssn`: the free root's six; ``jd0 = jd1``: none). Below
    :data:`SCHUR_MIN_ROWS` rows the same solution, status and steps as :func:`solve` to the bit; from it, with the
    dense block, the Newton system by Woodbury on the block (:func:`_schur_solve`): the same within the solver's
    tolerance (:data:`EQ_RTOL`). ``n >= 2``."""
    n, m = A.shape
    o_cnt, o_idx = _offsets(n, m)[18], _offsets(n, m)[20]
    cnt = work[o_cnt:o_cnt + m].view(np.int64)
    idx = work[o_idx:o_idx + m * n].view(np.int64).reshape((m, n))
    o_val = _val_offset(n, m)
    val = work[o_val:o_val + m * n].reshape((m, n))
    scale = _pattern_scale(A, b, lo, hi, pcnt, prow, cnt, idx, val, r)  # r: scratch, as in solve
    return _solve_scaled(A, b, lo, hi, w, c, x, r, work, scale, jd0, jd1)


@njit(cache=True, fastmath=False)
def _solve_scaled(A, b, lo, hi, w, c, x, r, work, scale, jd0, jd1):
    """:func:`solve` once the column sparsity is in ``work`` and the torque scale is ``scale``; columns
    ``jd0 .. jd1 - 1`` a dense block (:func:`_ssn`; ``jd0 = jd1``: none)."""
    n, m = A.shape
    (o_lam, _, o_g, o_lt, o_b2, _, _, _, _, _, _, o_lo2, o_hi2, _, _, _, _, _, o_cnt, o_gr, o_idx, _, _,
     _, _, _, _) = _offsets(n, m)
    cnt = work[o_cnt:o_cnt + m].view(np.int64)  # nonzeros per column, stored as int64
    idx = work[o_idx:o_idx + m * n].view(np.int64).reshape((m, n))  # row indices, stored as int64
    o_val = _val_offset(n, m)
    val = work[o_val:o_val + m * n].reshape((m, n))
    if not math.isfinite(scale):  # NaN or inf in the problem: stay in the box, flag it, forget the warm start
        for j in range(m):
            v = x[j] if math.isfinite(x[j]) else 0.0
            x[j] = min(max(v, lo[j]), hi[j]) if math.isfinite(lo[j] + hi[j]) else 0.0
        r[:] = np.inf
        work[0] = work[4] = work[5] = work[6] = 0.0
        return STATUS_ITERATION_LIMIT
    lam = work[o_lam:o_lam + n]
    if work[0] != 1.0:  # cold: the multipliers of the problem without the box (eq. 5's)
        eq5_multipliers(A, b, w, c, work[_offsets(n, m)[7]:_offsets(n, m)[7] + n * n].reshape((n, n)), lam)
    for j in range(m):
        if not math.isfinite(x[j]):
            x[j] = lo[j]
    tol = EQ_RTOL * scale + EQ_ATOL
    yes = n > 0  # true, not the literal True: one compile of _ssn for both calls (literals are signatures)
    status, steps = _ssn(A, b, lo, hi, w, c, x, work, tol, yes, not (work[0] == 1.0 and work[6] == 1.0), jd0, jd1)
    work[1] = steps
    work[2] = 0.0
    work[3] = 0.0
    if status == STATUS_EXACT:
        work[0] = 1.0
        work[6] = 1.0
        g = work[o_g:o_g + n]  # b - A x at the solution, the last residual _ssn checked
        for i in range(n):
            r[i] = -g[i]
        return STATUS_EXACT
    work[6] = 0.0
    # the torque closest to b in the box (its A x is unique; b itself if Newton stalled on a feasible b) ...
    colmax = 0.0
    wmax = 0.0
    for j in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[i, j] ** 2
        colmax = max(colmax, math.sqrt(acc))
        wmax = max(wmax, w[j])
    tol_g = 1e-10 * (scale + EQ_ATOL) * colmax
    xls = work[_offsets(n, m)[10]:_offsets(n, m)[10] + m]
    if work[4] == 1.0:  # start from the last least-squares point: its active set is likely this one's
        x[:] = xls
    work[2] = _bvls(A, b, lo, hi, x, work, tol_g)
    xls[:] = x
    work[4] = 1.0
    res = _residual_sparse(cnt, idx, val, x, b, r)
    gr = work[o_gr:o_gr + m]
    lo2 = work[o_lo2:o_lo2 + m]
    hi2 = work[o_hi2:o_hi2 + m]
    b2 = work[o_b2:o_b2 + n]
    for j in range(m):
        if res > tol and abs(gr[j]) > tol_g:  # pinned at its bound in every least-squares minimizer
            lo2[j] = x[j]
            hi2[j] = x[j]
        else:
            lo2[j] = lo[j]
            hi2[j] = hi[j]
    for i in range(n):
        b2[i] = b[i] + r[i]
    # ... then the least effort reaching it: Newton from the last such solve's multipliers, else the
    # active-set method from the least-squares point (feasible)
    lam2 = work[o_lt:o_lt + n]
    if work[5] == 1.0:
        lam[:] = lam2
        st2, steps2 = _ssn(A, b2, lo2, hi2, w, c, x, work, tol, not yes, yes, jd0, jd1)
        work[1] += steps2
    else:
        st2 = STATUS_ITERATION_LIMIT
    it = 0
    if st2 != STATUS_EXACT:
        x[:] = xls
        xs = 0.0
        for j in range(m):
            xs = max(xs, abs(lo[j]), abs(hi[j]), abs(c[j]))
        it = _pas(A, b2, lo2, hi2, w, c, x, work, 1e-11 * wmax * xs)
        work[3] = it
    res = _residual_sparse(cnt, idx, val, x, b, r)
    work[0] = 1.0 if it >= 0 else 0.0
    if res > tol:
        lam2[:] = lam
        work[5] = work[0]
        return STATUS_INFEASIBLE
    return STATUS_EXACT if it >= 0 else STATUS_ITERATION_LIMIT
