"""Muscle allocation: the next activations that give the torque the control law asks for.

Over one control period ``dt`` with excitations ``e`` held, activation reaches
``a' = e (1 - E) + a E`` (``E = exp(-dt/tau)``, ``tau_act`` rising,
``tau_deact`` falling; :mod:`limbctl.activation`). The map ``e -> a'`` is
increasing, so ``0 <= e <= 1`` is the box ``lo <= a' <= hi`` with
``lo = a E_deact`` and ``hi = a + (1 - a)(1 - E_act)`` (:func:`activation_box`).
With muscle force affine in activation, ``F = F_p + G a'`` (MuJoCo's bias and
gain, limbctl's Hill curves), and moment arms ``R`` ``(n_c, m)`` on the
controlled DOFs, the torque ``tau`` of the feedback-linearizing law (paper
eq. 3) is reached when::

    A x = b,   A = R diag(G)  (n_c, m),   b = tau - R F_p  (n_c,),   lo <= x <= hi  (m,)

Every allocation here solves that problem for ``x = a'`` and writes the
residual ``r = A x - b`` [N m]. Three allocations, one argument convention
``(A, b, lo, hi, w, x, r, work) -> status`` so a compiled loop dispatches on an
int (:func:`allocate`):

- :func:`pair_select` (``MODE_PAIR_SELECT``): the pulling muscle of one
  antagonist pair per DOF (Bonnet et al. 2009), the closed form of
  :func:`limbctl.controller.allocate_pair` written in activations.
- :func:`pseudo_inverse` (``MODE_PSEUDO_INVERSE``): the paper's eq. 5, the
  minimum-norm solution ``x = W^-1 A^T (A W^-1 A^T)^+ b`` clipped to the box.
- :func:`static_optimization` (``MODE_STATIC_OPTIMIZATION``)::

      min  sum_j w_j x_j^2   s.t.  A x = b,  lo <= x <= hi                      (SO)

  the static optimization of Crowninshield & Brand 1981 / OpenSim's
  StaticOptimization tool (``activation_exponent = 2``), with weights
  (:class:`WeightMode`). When ``b`` cannot be reached in the box the problem
  is taken lexicographically: first the torque closest to ``b`` in the box,
  ``min ||A x - b||^2`` (its ``A x`` is unique), then among those minimizers
  the least ``sum w x^2``; the residual ``r`` is reported and the status is
  ``STATUS_INFEASIBLE``. This is the "closest feasible problem" that an
  augmented Lagrangian reaches on an infeasible QP (Chiche & Gilbert 2016,
  J. Convex Anal. 23:425).

Solver (measured, see ``limbctl bench`` and the report of the allocation work):
(SO) is a projection, after scaling ``z = sqrt(w) x``, of the point 0 onto a
polytope; its dual over the equality alone is unconstrained and concave,
``d(lam) = min_{lo<=x<=hi} 1/2 sum w x^2 - lam.(A x - b)`` with the inner
minimizer ``x(lam) = clip(A^T lam / w, lo, hi)`` and gradient ``b - A x(lam)``,
piecewise quadratic. We maximize it by a semismooth Newton method with an
Armijo line search (the primal-dual active-set method of Hintermueller, Ito &
Kunisch 2002, SIAM J. Optim. 13:865): each step solves one ``n_c x n_c``
system ``(A_F W_F^-1 A_F^T) dlam = b - A x`` over the muscles ``F`` strictly
inside their box, built from the nonzeros of ``A`` (a muscle crosses few
joints). Once the active set is right the step is exact, so the equality is
met to rounding; warm-started from the last period's multipliers (kept in
``work``) a solve takes one or two steps. Infeasibility is certified by
Farkas' lemma (``y.b > max_{box} y.A x`` for ``y`` the residual or the Newton
step); then a bounded-variable least squares (BVLS, Stark & Parker 1995,
Comput. Stat. 10:129) gives the closest torque, the muscles whose gradient
does not vanish there are fixed at their bounds, and the Newton method runs
again on the rest toward that torque. Everything is in ``@njit`` code with
preallocated memory (:func:`make_work`): a compiled control loop calls it
directly, where a C-extension QP (``quadprog``, ``daqp``) would need a return
to Python per period.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numba import njit

from limbctl.errors import LimbctlError

STATUS_EXACT = 0
"""The torque is met: ``|r|_inf <= tol`` (:data:`EQ_RTOL`)."""
STATUS_INFEASIBLE = 1
"""The torque cannot be met in the box: ``x`` is the least-squares (then least-effort) point, ``r`` its residual."""
STATUS_ITERATION_LIMIT = 2
"""The solver stopped at its iteration limit: ``x`` is in the box and finite, ``r`` its residual."""

MODE_PAIR_SELECT = 0
MODE_PSEUDO_INVERSE = 1
MODE_STATIC_OPTIMIZATION = 2

EQ_RTOL = 1e-10
"""Torque tolerance [-] relative to the problem's torque scale ``|b|_inf + max_i sum_j |A_ij| max(|lo_j|, |hi_j|)``."""
EQ_ATOL = 1e-12
"""Absolute floor of the torque tolerance [N m] (in the units of ``b``)."""
FARKAS_RTOL = 1e-9
"""Margin of a Farkas certificate ``y.b - max_box y.A x`` relative to its terms' magnitude [-]."""
CHOL_SKIP = 1e-11
"""Pivot of a semidefinite Cholesky below this fraction of its diagonal: the column is dependent [-]."""
SSN_MAXIT = 20
"""Newton steps per solve of (SO) [-]."""
BVLS_MAXIT = 6
"""Outer BVLS iterations per muscle [-]."""

_HDR = 4


class AllocationStatus(enum.IntEnum):
    """The status an allocation kernel returns."""

    EXACT = STATUS_EXACT
    INFEASIBLE = STATUS_INFEASIBLE
    ITERATION_LIMIT = STATUS_ITERATION_LIMIT


class AllocatorMode(enum.IntEnum):
    """Which kernel :func:`allocate` runs (values go to compiled loops)."""

    PAIR_SELECT = MODE_PAIR_SELECT
    PSEUDO_INVERSE = MODE_PSEUDO_INVERSE
    STATIC_OPTIMIZATION = MODE_STATIC_OPTIMIZATION


# --- memory -------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def work_size(n_c, m):
    """Length of the ``work`` array of ``n_c`` DOFs and ``m`` muscles [-] (float64)."""
    return _HDR + 8 * n_c + n_c * n_c + 15 * m + m * n_c + 2 * m * m


@njit(cache=True, inline="always")
def _offsets(n, m):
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


def make_work(n_c: int, m: int) -> np.ndarray:
    """A zeroed ``work`` array for ``n_c`` DOFs and ``m`` muscles, ``(work_size(n_c, m),)`` float64.

    Layout: ``work[0]`` is 1 once it holds the multipliers of a solved problem
    (``work[4:4+n_c]``, the warm start of the next solve; set it to 0 to start
    cold); ``work[1]`` the Newton steps and ``work[2]`` the BVLS iterations of
    the last solve (diagnostics); the rest is scratch.
    """
    if n_c < 1 or m < 1:
        raise LimbctlError(f"allocation needs n_c >= 1 DOFs and m >= 1 muscles, got n_c={n_c}, m={m}")
    return np.zeros(work_size(n_c, m))


# --- small dense kernels ------------------------------------------------------------------------

@njit(cache=True)
def _sparsity(A, cnt, idx):
    """Row indices of the nonzeros of each column of ``A`` into ``idx`` ``(m, n)``, their count into ``cnt``."""
    n, m = A.shape
    for j in range(m):
        c = 0
        for i in range(n):
            if A[i, j] != 0.0:
                idx[j, c] = i
                c += 1
        cnt[j] = c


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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _scale(A, b, lo, hi):
    """The torque scale of the problem [N m]: ``|b|_inf + max_i sum_j |A_ij| max(|lo_j|, |hi_j|)``."""
    n, m = A.shape
    sb = 0.0
    for i in range(n):
        sb = max(sb, abs(b[i]))
    sa = 0.0
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += abs(A[i, j]) * max(abs(lo[j]), abs(hi[j]))
        sa = max(sa, s)
    return sb + sa


@njit(cache=True)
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


@njit(cache=True)
def _farkas(A, cnt, idx, b, lo, hi, y, c):
    """Whether ``y`` certifies that no ``x`` in the box has ``A x = b`` (Farkas): ``y.b > max_box (A^T y).x``."""
    _at(A, cnt, idx, y, c)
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
def _primal(u, w, c, lo, hi, x):
    """``x = clip(c + u / w, lo, hi)``; returns the dual value's box part ``sum u x - 1/2 w (x - c)^2``."""
    s = 0.0
    for j in range(x.shape[0]):
        v = c[j] + u[j] / w[j]
        v = min(max(v, lo[j]), hi[j])
        x[j] = v
        s += u[j] * v - 0.5 * w[j] * (v - c[j]) ** 2
    return s


@njit(cache=True)
def _chol_mod(H, n, S):
    """In-place lower Cholesky of the ``n x n`` positive semidefinite ``H`` with small pivots raised.

    A pivot below ``1e-13 S_j`` (``S_j`` the curvature of row ``j`` were all its muscles free) means no
    free muscle moves that direction: it is raised to ``S_j`` (1 if the row of ``A`` is empty), so the
    step there is a scaled gradient step and a Newton step elsewhere (a modified Cholesky, after Gill &
    Murray 1974). The factor is positive definite.
    """
    for j in range(n):
        d = H[j, j]
        for p in range(j):
            d -= H[j, p] * H[j, p]
        if not d > 1e-13 * S[j]:
            d = S[j] if S[j] > 0.0 else 1.0
        ljj = math.sqrt(d)
        H[j, j] = ljj
        for i in range(j + 1, n):
            acc = H[i, j]
            for p in range(j):
                acc -= H[i, p] * H[j, p]
            H[i, j] = acc / ljj


@njit(cache=True)
def _exact_step(u, v, w, c, lo, hi, slope, ta, tb):
    """The exact maximizer ``t > 0`` of the dual along a direction: ``phi(t) = d(lam + t dlam)``.

    ``u = A^T lam``, ``v = A^T dlam`` (m,), ``slope = phi'(0) > 0``. ``phi'`` is piecewise linear and
    decreasing: muscle ``j`` is free (its ``x_j`` follows ``c_j + (u_j + t v_j) / w_j``) for
    ``t`` in ``(ta_j, tb_j)`` and adds ``v_j^2 / w_j`` to the curvature there. Walks the breakpoints
    from 0 to the root of ``phi'``. Returns ``-1`` if ``phi'`` stays positive for ever: then ``dlam`` is a
    Farkas certificate of infeasibility.
    """
    m = u.shape[0]
    for j in range(m):
        vj = v[j]
        if vj == 0.0:
            ta[j] = np.inf
            tb[j] = -np.inf
            continue
        t1 = (w[j] * (lo[j] - c[j]) - u[j]) / vj
        t2 = (w[j] * (hi[j] - c[j]) - u[j]) / vj
        if t1 > t2:
            t1, t2 = t2, t1
        ta[j] = t1
        tb[j] = t2
    t = 0.0
    d1 = slope
    for _k in range(2 * m + 2):
        kap = 0.0
        t_next = np.inf
        for j in range(m):
            if ta[j] <= t < tb[j]:
                kap += v[j] * v[j] / w[j]
            if t < ta[j] < t_next:
                t_next = ta[j]
            if t < tb[j] < t_next:
                t_next = tb[j]
        if kap > 0.0 and d1 <= kap * (t_next - t):
            return t + d1 / kap
        if t_next == np.inf:
            return -1.0
        d1 -= kap * (t_next - t)
        t = t_next
        if d1 <= 0.0:
            return t
    return t


@njit(cache=True)
def _ssn(A, b, lo, hi, w, c, x, work, tol, certify):
    """Maximize the dual of ``min 1/2 sum w (x - c)^2, A x = b, lo <= x <= hi`` from ``lam = work[o_lam:]``.

    Each step: the generalized Newton direction ``(A_F W_F^-1 A_F^T) dlam = b - A x`` over the muscles
    ``F`` strictly inside their box (:func:`_chol_mod` where ``F`` leaves a direction empty), then the
    exact step along it (:func:`_exact_step`). Returns ``(status, steps)``: ``STATUS_EXACT`` with ``x`` the
    solution and the multipliers in ``work``; ``STATUS_INFEASIBLE`` when a Farkas certificate is found
    (only if ``certify``); ``STATUS_ITERATION_LIMIT`` otherwise. ``x`` is always in the box. The column
    sparsity must be in ``work`` (:func:`_sparsity`).
    """
    n, m = A.shape
    (o_lam, o_dl, o_g, _, _, _, _, o_H, o_u, o_ut, _, _, _, _, _, _, _, _, o_cnt, _, o_idx, _, _,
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
    cnt = work[o_cnt:o_cnt + m]
    idx = work[o_idx:o_idx + m * n].reshape((m, n))
    S[:] = 0.0
    for j in range(m):
        if hi[j] > lo[j]:
            for k in range(int(cnt[j])):
                i = int(idx[j, k])
                S[i] += A[i, j] ** 2 / w[j]
    _at(A, cnt, idx, lam, u)
    _primal(u, w, c, lo, hi, x)
    for it in range(SSN_MAXIT):
        _ax(A, cnt, idx, x, g)
        gn = 0.0
        for i in range(n):
            g[i] = b[i] - g[i]
            gn = max(gn, abs(g[i]))
        if gn <= tol:
            return STATUS_EXACT, it
        if certify and _farkas(A, cnt, idx, b, lo, hi, g, ut):
            return STATUS_INFEASIBLE, it
        # generalized Hessian over the muscles strictly inside their box (lower triangle)
        for i in range(n):
            for k in range(i + 1):
                H[i, k] = 0.0
        for j in range(m):
            z = c[j] + u[j] / w[j]
            if lo[j] < z < hi[j]:
                iw = 1.0 / w[j]
                for k1 in range(int(cnt[j])):
                    i1 = int(idx[j, k1])
                    f = A[i1, j] * iw
                    for k2 in range(k1 + 1):
                        i2 = int(idx[j, k2])
                        H[i1, i2] += f * A[i2, j]
        for i in range(n):
            H[i, i] *= 1.0 + 1e-14  # the Newton step stays exact; rounding cannot make a pivot negative
            dl[i] = g[i]
        _chol_mod(H, n, S)
        _chol_solve(H, n, dl)
        slope = 0.0
        for i in range(n):
            slope += g[i] * dl[i]
        _at(A, cnt, idx, dl, v)
        t = _exact_step(u, v, w, c, lo, hi, slope, ta, tb)
        if t < 0.0:
            if certify and _farkas(A, cnt, idx, b, lo, hi, dl, ut):
                return STATUS_INFEASIBLE, it
            t = 1.0
        for i in range(n):
            lam[i] += t * dl[i]
        _at(A, cnt, idx, lam, u)
        _primal(u, w, c, lo, hi, x)
    _ax(A, cnt, idx, x, g)
    gn = 0.0
    for i in range(n):
        gn = max(gn, abs(b[i] - g[i]))
    return (STATUS_EXACT if gn <= tol else STATUS_ITERATION_LIMIT), SSN_MAXIT


# --- bounded-variable least squares -------------------------------------------------------------

@njit(cache=True)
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
    cnt = work[o_cnt:o_cnt + m]
    gr = work[o_gr:o_gr + m]
    y = work[o_y:o_y + n]
    idx = work[o_idx:o_idx + m * n].reshape((m, n))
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


# --- the three allocations ----------------------------------------------------------------------

@njit(cache=True)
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
    cnt = work[o_cnt:o_cnt + m]
    idx = work[o_idx:o_idx + m * n].reshape((m, n))
    xs = 0.0
    freed = -1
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
        pmax = 0.0
        for j in range(m):
            p[j] = c[j] - x[j] + ut[j] / w[j] if st[j] == 0.0 else 0.0
            pmax = max(pmax, abs(p[j]))
        if pmax <= 1e-12 * xs:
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
        work[0] = 0.0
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


@njit(cache=True)
def _so(A, b, lo, hi, w, c, x, r, work):
    """(SO) centred on ``c`` (``min sum w (x - c)^2``); see :func:`static_optimization`."""
    n, m = A.shape
    if n == 1:  # one DOF: the exact 1-D root in the multiplier, without the general solver's set-up
        return _so_1d(A, b, lo, hi, w, c, x, r, work)
    (o_lam, _, _, _, o_b2, _, _, _, _, _, _, o_lo2, o_hi2, _, _, _, _, _, o_cnt, o_gr, o_idx, _, _,
     _, _, _, _) = _offsets(n, m)
    cnt = work[o_cnt:o_cnt + m]
    idx = work[o_idx:o_idx + m * n].reshape((m, n))
    _sparsity(A, cnt, idx)
    lam = work[o_lam:o_lam + n]
    if work[0] != 1.0:
        lam[:] = 0.0
    for j in range(m):
        if not math.isfinite(x[j]):
            x[j] = lo[j]
    scale = _scale(A, b, lo, hi)
    if not math.isfinite(scale):  # NaN or inf in the problem: stay in the box, flag it
        for j in range(m):
            x[j] = min(max(x[j], lo[j]), hi[j]) if math.isfinite(lo[j] + hi[j]) else 0.0
        r[:] = np.inf
        return STATUS_ITERATION_LIMIT
    tol = EQ_RTOL * scale + EQ_ATOL
    status, steps = _ssn(A, b, lo, hi, w, c, x, work, tol, True)
    work[1] = steps
    work[2] = 0.0
    work[3] = 0.0
    if status == STATUS_EXACT:
        work[0] = 1.0
        _residual(A, x, b, r)
        return STATUS_EXACT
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
    work[2] = _bvls(A, b, lo, hi, x, work, tol_g)
    res = _residual(A, x, b, r)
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
    # ... then the least effort reaching it, from that feasible point
    xs = 0.0
    for j in range(m):
        xs = max(xs, abs(lo[j]), abs(hi[j]), abs(c[j]))
    it = _pas(A, b2, lo2, hi2, w, c, x, work, 1e-11 * wmax * xs)
    work[3] = it
    res = _residual(A, x, b, r)
    work[0] = 1.0 if it >= 0 else 0.0
    if res <= tol:
        return STATUS_EXACT if it >= 0 else STATUS_ITERATION_LIMIT
    return STATUS_INFEASIBLE


@njit(cache=True)
def static_optimization(A, b, lo, hi, w, x, r, work):
    """Static optimization (SO): ``min sum_j w_j x_j^2`` s.t. ``A x = b``, ``lo <= x <= hi``.

    Parameters
    ----------
    A : (n_c, m) float64
        ``R diag(G)``: torque on each controlled DOF per unit activation of each muscle [N m].
    b : (n_c,) float64
        Torque the activations must give, ``tau - R F_p`` [N m].
    lo, hi : (m,) float64
        Box of the next activations [-] (:func:`activation_box`), ``lo <= hi``.
    w : (m,) float64
        Weights > 0 [-] (:class:`WeightMode`).
    x : (m,) float64, in/out
        In: the last period's activations (the start of the least-squares stage).
        Out: the solution, always in the box and finite.
    r : (n_c,) float64, out
        Torque residual ``A x - b`` [N m].
    work : (work_size(n_c, m),) float64, in/out
        :func:`make_work`; keeps the multipliers as the next solve's warm start.

    Returns
    -------
    int
        :data:`STATUS_EXACT`, :data:`STATUS_INFEASIBLE` (lexicographic least
        squares, then least effort; residual in ``r``) or
        :data:`STATUS_ITERATION_LIMIT`.
    """
    n, m = A.shape
    o_c0 = _offsets(n, m)[13]
    c0 = work[o_c0:o_c0 + m]
    c0[:] = 0.0
    return _so(A, b, lo, hi, w, c0, x, r, work)


@njit(cache=True)
def static_optimization_toward(A, b, lo, hi, w, c, x, r, work):
    """(SO) toward a co-contraction pattern ``c`` (m,) [-]: ``min sum_j w_j (x_j - c_j)^2``, same constraints.

    The torque is met exactly as by :func:`static_optimization`; what is left
    free (the null space of ``A`` inside the box) goes to the activations
    nearest ``c``: ``c_j = k`` for all ``j`` raises every muscle toward the
    level ``k`` without changing the net torque, the many-muscle form of the
    pair's co-contraction (:func:`limbctl.controller.allocate_pair`'s ``cc``;
    Hogan 1984 for co-contraction as stiffness). Arguments as
    :func:`static_optimization`.
    """
    return _so(A, b, lo, hi, w, c, x, r, work)


@njit(cache=True)
def pseudo_inverse(A, b, lo, hi, w, x, r, work):
    """The paper's eq. 5: ``x = W^-1 A^T (A W^-1 A^T)^+ b``, clipped to the box.

    With ``w = 1`` this is ``pinv(A) b`` (the minimum-norm solution) whenever
    ``A`` has full row rank or ``b`` is in its range; a row dependent on the
    earlier ones is dropped (a zero row, as ``pinv`` does). Arguments and
    status as :func:`static_optimization` (``x`` is output only;
    :data:`STATUS_INFEASIBLE` when clipping leaves a residual beyond the
    tolerance).
    """
    n, m = A.shape
    o_y, o_H = _offsets(n, m)[5], _offsets(n, m)[7]
    H = work[o_H:o_H + n * n].reshape((n, n))
    y = work[o_y:o_y + n]
    for i in range(n):
        for k in range(i + 1):
            acc = 0.0
            for j in range(m):
                acc += A[i, j] * A[k, j] / w[j]
            H[i, k] = acc
        y[i] = b[i]
    _chol(H, n, CHOL_SKIP)
    _chol_solve(H, n, y)
    for j in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[i, j] * y[i]
        x[j] = min(max(acc / w[j], lo[j]), hi[j])
    res = _residual(A, x, b, r)
    return STATUS_EXACT if res <= EQ_RTOL * _scale(A, b, lo, hi) + EQ_ATOL else STATUS_INFEASIBLE


@njit(cache=True)
def pair_select(A, b, lo, hi, w, x, r, work):
    """The pulling muscle of each antagonist pair (Bonnet et al. 2009), in activations.

    Muscles ``2i`` and ``2i+1`` are DOF ``i``'s pair; only ``g1 = A[i, 2i]``
    and ``g2 = A[i, 2i+1]`` are used, one of each sign (the current
    controller's ``g1 > 0 > g2``). Both relaxed (``e = 0``, ``x = lo``) give
    ``T0 = g1 lo1 + g2 lo2``; only the muscle whose torque has the sign of
    ``b - T0`` moves off ``lo``, solved exactly, the other stays relaxed; a
    muscle with ``|g| <= 1e-12`` that must pull goes to ``hi``. Then the box
    clips. The same closed form as :func:`limbctl.controller.allocate_pair`
    (without co-contraction), before its inverse activation dynamics:
    ``excitation_update(a, x, E_act, E_deact)`` of the result is its excitation.
    ``w`` and ``work`` are not used. Returns :data:`STATUS_INFEASIBLE` if ``A``
    is not ``(n, 2n)`` or a clip leaves a residual.
    """
    n, m = A.shape
    if m != 2 * n:
        for j in range(m):
            x[j] = lo[j]
        _residual(A, x, b, r)
        return STATUS_INFEASIBLE
    for i in range(n):
        j1, j2 = 2 * i, 2 * i + 1
        g1, g2 = A[i, j1], A[i, j2]
        p, q = j1, j2  # p pushes the torque up (g > 0), q down
        if g1 < 0.0 or g2 > 0.0:
            p, q = j2, j1
            g1, g2 = g2, g1
        t1, t2 = lo[p], lo[q]
        dT = b[i] - g1 * t1 - g2 * t2
        if dT > 0.0:
            t1 = hi[p] if g1 <= 1e-12 else t1 + dT / g1
        elif dT < 0.0:
            t2 = hi[q] if g2 >= -1e-12 else t2 + dT / g2
        x[p] = min(max(t1, lo[p]), hi[p])
        x[q] = min(max(t2, lo[q]), hi[q])
    res = _residual(A, x, b, r)
    return STATUS_EXACT if res <= EQ_RTOL * _scale(A, b, lo, hi) + EQ_ATOL else STATUS_INFEASIBLE


@njit(cache=True)
def allocate(mode, A, b, lo, hi, w, x, r, work):
    """Dispatch on an :class:`AllocatorMode` int; arguments and status as :func:`static_optimization`."""
    if mode == MODE_PAIR_SELECT:
        return pair_select(A, b, lo, hi, w, x, r, work)
    if mode == MODE_PSEUDO_INVERSE:
        return pseudo_inverse(A, b, lo, hi, w, x, r, work)
    return static_optimization(A, b, lo, hi, w, x, r, work)


# --- activation dynamics at the two ends ---------------------------------------------------------

@njit(cache=True)
def activation_box(a, E_act, E_deact, lo, hi):
    """The next activations ``0 <= e <= 1`` can reach in one period: ``lo = a E_deact``, ``hi = a + (1 - a)(1 - E_act)``.

    ``a, E_act, E_deact, lo, hi`` (m,): activations [-] and ``exp(-dt/tau)``
    rising and falling [-] (:func:`limbctl.activation.activation_update` at
    ``e = 0`` and ``e = 1``).
    """
    for j in range(a.shape[0]):
        lo[j] = a[j] * E_deact[j]
        hi[j] = a[j] + (1.0 - a[j]) * (1.0 - E_act[j])


@njit(cache=True)
def excitations(a, x, E_act, E_deact, e):
    """Excitations ``e`` (m,) [-] that take activations ``a`` to ``x`` in one period, clipped to [0, 1].

    The inverse of the activation dynamics, ``e = a + (x - a) / (1 - E)``
    (:func:`limbctl.activation.excitation_update`).
    """
    for j in range(a.shape[0]):
        E = E_act[j] if x[j] > a[j] else E_deact[j]
        e[j] = min(max(a[j] + (x[j] - a[j]) / (1.0 - E), 0.0), 1.0)


# --- Python level ---------------------------------------------------------------------------------

class WeightMode(enum.Enum):
    """The weights ``w`` of static optimization's ``sum_j w_j a_j^2``."""

    UNIFORM = enum.auto()
    """``w_j = 1``: OpenSim's StaticOptimization (``activation_exponent = 2``, no weights). Synergists with the
    same moment arm take activations in proportion to their strength ``G_j``, so forces go as ``F0_j^2``."""
    F0 = enum.auto()
    """``w_j = F0_j / mean(F0)``: an activation costs in proportion to the muscle's strength, so synergists with
    the same moment arm and curves take equal activations and forces in proportion to ``F0_j``
    (the equal-stress sharing of Crowninshield & Brand 1981's criterion in its min-max limit)."""
    VOLUME = enum.auto()
    """``w_j = V_j / mean(V)``, ``V_j = F0_j l_opt_j`` (volume = PCSA x optimal fiber length, PCSA = F0 / sigma):
    the volume-weighted activation squared, a metabolic-energy proxy."""


def weight_vector(mode: WeightMode, m: int, f0=None, l_opt=None) -> np.ndarray:
    """The weights ``(m,)`` [-] of ``mode`` for ``m`` muscles of max isometric force ``f0`` [N] and optimal
    fiber length ``l_opt`` [m] (each ``(m,)``; needed by ``F0`` and ``VOLUME``)."""
    if mode is WeightMode.UNIFORM:
        return np.ones(m)
    f = _positive("f0", f0, m, "N")
    if mode is WeightMode.F0:
        return f / f.mean()
    v = f * _positive("l_opt", l_opt, m, "m")
    return v / v.mean()


def _positive(name, v, m, unit) -> np.ndarray:
    if v is None:
        raise LimbctlError(f"{name}: {m} values > 0 [{unit}] are needed for these weights, got None")
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (m,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise LimbctlError(f"{name} must be {m} finite values > 0 [{unit}], got {v!r}")
    return a


@dataclass(frozen=True)
class AllocationResult:
    """One allocation: the next activations, the torque residual and how it ended."""

    x: np.ndarray
    """Next activations ``a'`` [-], ``(m,)``, in the box."""
    residual: np.ndarray
    """Torque residual ``A x - b`` [N m], ``(n_c,)``."""
    status: AllocationStatus


class Allocator(Protocol):
    """An allocation: ``mode`` (an :class:`AllocatorMode`, what a compiled loop dispatches on through
    :func:`allocate`), ``kernel`` (the ``@njit`` function itself), the weights and a Python ``solve``."""

    @property
    def mode(self) -> AllocatorMode: ...

    @property
    def kernel(self): ...

    def weights(self, m: int) -> np.ndarray: ...

    def solve(self, A, b, lo, hi, x0=None, work=None) -> AllocationResult: ...


def _solve(kernel, A, b, lo, hi, w, x0, work) -> AllocationResult:
    A = np.ascontiguousarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] < 1 or A.shape[1] < 1:
        raise LimbctlError(f"A must be a 2-D array (n_c, m) with n_c, m >= 1, got shape {A.shape}")
    n, m = A.shape
    vec = {}
    for name, v, k in (("b", b, n), ("lo", lo, m), ("hi", hi, m), ("w", w, m)):
        a = np.ascontiguousarray(v, dtype=float).reshape(-1)
        if a.shape != (k,) or not np.all(np.isfinite(a)):
            raise LimbctlError(f"{name} must be {k} finite values, got shape {a.shape}")
        vec[name] = a
    if not np.all(np.isfinite(A)):
        raise LimbctlError("A must be finite")
    if np.any(vec["lo"] > vec["hi"]):
        j = int(np.argmax(vec["lo"] > vec["hi"]))
        raise LimbctlError(f"lo must be <= hi: muscle {j} has lo={vec['lo'][j]:g} > hi={vec['hi'][j]:g}")
    if np.any(vec["w"] <= 0):
        raise LimbctlError(f"w must be > 0, got min {vec['w'].min():g}")
    x = np.clip(np.zeros(m) if x0 is None else np.array(x0, dtype=float).reshape(m), vec["lo"], vec["hi"])
    if work is None:
        work = make_work(n, m)
    elif work.shape != (work_size(n, m),) or work.dtype != np.float64:
        raise LimbctlError(f"work must be make_work({n}, {m}), got shape {work.shape}, dtype {work.dtype}")
    r = np.empty(n)
    status = kernel(A, vec["b"], vec["lo"], vec["hi"], vec["w"], x, r, work)
    return AllocationResult(x=x, residual=r, status=AllocationStatus(status))


@dataclass(frozen=True)
class PairSelect:
    """The pulling muscle of each antagonist pair (:func:`pair_select`): muscles ``2i, 2i+1`` on DOF ``i``."""

    @property
    def mode(self) -> AllocatorMode:
        return AllocatorMode.PAIR_SELECT

    @property
    def kernel(self):
        return pair_select

    def weights(self, m: int) -> np.ndarray:
        return np.ones(m)

    def solve(self, A, b, lo, hi, x0=None, work=None) -> AllocationResult:
        return _solve(pair_select, A, b, lo, hi, np.ones(np.shape(A)[-1]), x0, work)


@dataclass(frozen=True)
class PseudoInverse:
    """The paper's eq. 5, minimum-norm activations clipped to the box (:func:`pseudo_inverse`, ``w = 1``)."""

    @property
    def mode(self) -> AllocatorMode:
        return AllocatorMode.PSEUDO_INVERSE

    @property
    def kernel(self):
        return pseudo_inverse

    def weights(self, m: int) -> np.ndarray:
        return np.ones(m)

    def solve(self, A, b, lo, hi, x0=None, work=None) -> AllocationResult:
        return _solve(pseudo_inverse, A, b, lo, hi, np.ones(np.shape(A)[-1]), x0, work)


@dataclass(frozen=True, eq=False)
class StaticOptimization:
    """Static optimization, ``min sum_j w_j a_j'^2`` with the torque met (:func:`static_optimization`).

    Attributes
    ----------
    weights_mode : WeightMode or array_like
        How ``w`` is chosen, or the weights themselves ``(m,)`` [-], > 0.
    f0 : array_like or None
        Max isometric force of each muscle [N] ``(m,)`` (``WeightMode.F0``, ``VOLUME``).
    l_opt : array_like or None
        Optimal fiber length of each muscle [m] ``(m,)`` (``WeightMode.VOLUME``).
    """

    weights_mode: object = WeightMode.UNIFORM
    f0: object = None
    l_opt: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.weights_mode, WeightMode):
            w = np.array(self.weights_mode, dtype=float).reshape(-1)
            if w.size < 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise LimbctlError(f"weights must be a WeightMode or finite values > 0, got {self.weights_mode!r}")
            w.setflags(write=False)
            object.__setattr__(self, "weights_mode", w)
        for name in ("f0", "l_opt"):
            v = getattr(self, name)
            if v is not None:
                a = np.array(v, dtype=float).reshape(-1)
                a.setflags(write=False)
                object.__setattr__(self, name, a)

    @property
    def mode(self) -> AllocatorMode:
        return AllocatorMode.STATIC_OPTIMIZATION

    @property
    def kernel(self):
        return static_optimization

    def weights(self, m: int) -> np.ndarray:
        """The weight vector ``(m,)`` [-]."""
        if isinstance(self.weights_mode, WeightMode):
            return weight_vector(self.weights_mode, m, self.f0, self.l_opt)
        if self.weights_mode.shape != (m,):
            raise LimbctlError(f"weights: {m} values are needed, got {self.weights_mode.size}")
        return self.weights_mode.copy()

    def solve(self, A, b, lo, hi, x0=None, work=None) -> AllocationResult:
        return _solve(static_optimization, A, b, lo, hi, self.weights(np.shape(A)[-1]), x0, work)
