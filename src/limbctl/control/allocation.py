"""Muscle allocation: the next activations that give the torque the control law asks for.

Over one control period ``dt`` with excitations ``e`` held, activation reaches
``a' = e (1 - E) + a E`` (``E = exp(-dt/tau)``, ``tau_act`` rising,
``tau_deact`` falling; :mod:`limbctl.plants.activation`). The map ``e -> a'`` is
increasing, so ``0 <= e <= 1`` is the box ``lo <= a' <= hi`` with
``lo = a E_deact`` and ``hi = a + (1 - a)(1 - E_act)`` (:func:`activation_boxes`).
With muscle force affine in activation, ``F = F_p + G a'`` (MuJoCo's bias and
gain, limbctl's Hill curves), and moment arms ``R`` ``(n_c, m)`` on the
controlled DOFs, the torque ``tau`` of the feedback-linearizing law (paper
eq. 3) is reached when::

    A x = b,   A = R diag(G)  (n_c, m),   b = tau - R F_p  (n_c,),   lo <= x <= hi  (m,)

Every allocation here solves that problem for ``x = a'`` and writes the
residual ``r = A x - b`` [N m]. Two allocations, one argument convention
``(A, b, lo, hi, w, x, r, work) -> status`` so a compiled loop dispatches on an
:class:`AllocatorMode` (:func:`allocate`); the third, the pulling muscle of one antagonist pair per DOF
(Bonnet et al. 2009), is the pair law's closed form (:func:`limbctl.control.pair_law.allocate_pair`),
which every Hill-pair path calls:

- :func:`pseudo_inverse` (``AllocatorMode.PSEUDO_INVERSE``): the paper's eq. 5, the
  minimum-norm solution ``x = W^-1 A^T (A W^-1 A^T)^+ b`` clipped to the box.
- :func:`static_optimization` (``AllocatorMode.STATIC_OPTIMIZATION``)::

      min  sum_j w_j x_j^2   s.t.  A x = b,  lo <= x <= hi                      (SO)

  the static optimization of Crowninshield & Brand 1981 / OpenSim's
  StaticOptimization tool (``activation_exponent = 2``), with weights
  (:class:`limbctl.loop.muscle_loop.Weights`). When ``b`` cannot be reached in the box the problem
  is taken lexicographically: first the torque closest to ``b`` in the box,
  ``min ||A x - b||^2`` (its ``A x`` is unique), then among those minimizers
  the least ``sum w x^2``; the residual ``r`` is reported and the status is
  ``STATUS_INFEASIBLE``. This is the "closest feasible problem" that an
  augmented Lagrangian reaches on an infeasible QP (Chiche & Gilbert 2016,
  J. Convex Anal. 23:425).

Solver (:mod:`limbctl.control.qp`). (SO) is, after scaling ``z = sqrt(w) x``,
the projection of 0 onto a polytope; its dual over the equality alone,
``d(lam) = min_{lo<=x<=hi} 1/2 sum w x^2 - lam.(A x - b)``, is unconstrained,
concave and piecewise quadratic, with ``x(lam) = clip(A^T lam / w, lo, hi)``
and gradient ``b - A x(lam)``. A semismooth Newton method maximizes it
(Hintermueller, Ito & Kunisch 2002, SIAM J. Optim. 13:865): each step solves
one ``n_c x n_c`` system over the muscles strictly inside their box, built
from the nonzeros of ``A``, then steps exactly to the maximum along that
direction (a DOF that no free muscle moves is first stepped alone along its
own multiplier, through the muscles it brings into their box). Once the active set is right the step is exact: the torque is met
to rounding (``EQ_RTOL``). Warm-started from the last period's multipliers
(kept in ``work``) a solve takes one or two steps. A torque out of reach is
proved so by Farkas' lemma; then a bounded-variable least squares (Stark &
Parker 1995) from the last least-squares point gives the closest torque, the
muscles pinned in every least-squares minimizer are fixed, and the least
effort reaching that torque is found by the Newton method (warm) or a primal
active-set method from the least-squares point (finite). The Newton method
falls back to the same exact path if it has not converged in ``SSN_MAXIT``
steps. No path returns NaN.

Why this and not a PyPI QP: measured with :mod:`limbctl.bench.allocation`
(``limbctl bench``; 2-core VM shared with other jobs, best of 3, microseconds
per solve on a smooth trajectory of 500 real-shaped problems, ``w = 1``)::

    muscles DOFs   pinv  SO warm  SO cold  SO out of reach  quadprog  daqp
          6    1   0.35     1.12     1.17             1.83      16.4   5.8
          6    4   0.48     1.25     1.96             2.10      16.8   5.7
         20    4   0.72     1.77     3.94             3.54      33.4   8.3
         20   20   7.20     3.43     8.05             7.21      41.6  10.5
         63    1   0.55     2.84     4.32             4.58     466.0  65.4
         63   10   6.09     4.56    23.64            16.24     498.7  93.2
         63   38  69.0     19.1    209.8             49.5      593.8 110.7

(216 muscles, 30 / 60 DOFs, a torso's size, in a later and busier run:
warm 32 / 65, cold 347 / 1255, out of reach 672 / 894; daqp 2670 / 2811.)

``quadprog`` and ``daqp`` agree with it to 1e-11 but are called from Python
(they cannot be called from ``@njit`` code without leaving it), and neither
gives the least-squares residual on an out-of-reach torque (both report
infeasibility). The compiled solver is exact to the same tolerance, warm-starts,
handles infeasibility as specified, and inside a compiled loop is, warm, 5-23x
faster than ``daqp`` and 15-160x faster than ``quadprog``. Neither peer is a dependency.
"""

from __future__ import annotations

import enum
import numpy as np
from numba import njit

from limbctl.control.qp import (
    EQ_ATOL,
    EQ_RTOL,
    STATUS_EXACT,
    STATUS_INFEASIBLE,
    STATUS_ITERATION_LIMIT,
    _offsets,
    _residual,
    _scale,
    eq5_multipliers,
    solve,
    work_size,
)
from limbctl.errors import LimbctlError
from limbctl.plants.activation import activation_box

class AllocatorMode(enum.IntEnum):
    """Which kernel :func:`allocate` runs (the bench's allocation rows dispatch on it; members go to
    compiled loops as they are: Numba compiles an IntEnum member to its int)."""

    PSEUDO_INVERSE = 1
    """:func:`pseudo_inverse`."""
    STATIC_OPTIMIZATION = 2
    """:func:`static_optimization`."""


# --- memory -------------------------------------------------------------------------------------

def make_work(n_c: int, m: int) -> np.ndarray:
    """A zeroed ``work`` array for ``n_c`` DOFs and ``m`` muscles, ``(work_size(n_c, m),)`` float64.

    Layout: ``work[0]`` is 1 once it holds the multipliers of a solved problem
    (``work[6:6+n_c]``, the warm start of the next solve; set it to 0 to start
    cold); ``work[1]``, ``work[2]``, ``work[3]`` count the Newton steps, BVLS and
    active-set iterations of the last solve (diagnostics); ``work[4]`` is 1 once
    it holds a least-squares point and ``work[5]`` once it holds least-effort
    multipliers of an out-of-reach solve (the starts of the next one); the
    rest is scratch. A NaN or inf in a problem clears all three flags.
    """
    if n_c < 1 or m < 1:
        raise LimbctlError(f"allocation needs n_c >= 1 DOFs and m >= 1 muscles, got n_c={n_c}, m={m}")
    return np.zeros(work_size(n_c, m))


@njit(cache=True, fastmath=False)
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
        Weights > 0 [-] (:func:`limbctl.loop.muscle_loop.weights_for`).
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
    return solve(A, b, lo, hi, w, c0, x, r, work)


@njit(cache=True, fastmath=False)
def static_optimization_toward(A, b, lo, hi, w, c, x, r, work):
    """(SO) toward a co-contraction pattern ``c`` (m,) [-]: ``min sum_j w_j (x_j - c_j)^2``, same constraints.

    The torque is met exactly as by :func:`static_optimization`; what is left
    free (the null space of ``A`` inside the box) goes to the activations
    nearest ``c``: ``c_j = k`` for all ``j`` raises every muscle toward the
    level ``k`` without changing the net torque, the many-muscle form of the
    pair's co-contraction (:func:`limbctl.control.pair_law.allocate_pair`'s ``cc``;
    Hogan 1984 for co-contraction as stiffness). Arguments as
    :func:`static_optimization`.
    """
    return solve(A, b, lo, hi, w, c, x, r, work)


@njit(cache=True, fastmath=False)
def _pinv(A, b, lo, hi, w, c, x, r, work):
    """``x = c + W^-1 A^T (A W^-1 A^T)^+ (b - A c)`` clipped to the box (see :func:`pseudo_inverse`)."""
    n, m = A.shape
    o_y, o_H = _offsets(n, m)[5], _offsets(n, m)[7]
    H = work[o_H:o_H + n * n].reshape((n, n))
    y = work[o_y:o_y + n]
    eq5_multipliers(A, b, w, c, H, y)
    for j in range(m):
        acc = 0.0
        for i in range(n):
            acc += A[i, j] * y[i]
        x[j] = min(max(c[j] + acc / w[j], lo[j]), hi[j])
    res = _residual(A, x, b, r)
    return STATUS_EXACT if res <= EQ_RTOL * _scale(A, b, lo, hi) + EQ_ATOL else STATUS_INFEASIBLE


@njit(cache=True, fastmath=False)
def pseudo_inverse(A, b, lo, hi, w, x, r, work):
    """The paper's eq. 5: the minimum-norm ``x = W^-1 A^T (A W^-1 A^T)^+ b``, clipped to the box.

    With ``w = 1`` this is ``pinv(A) b`` whenever ``A`` has full row rank or
    ``b`` is in its range; a row dependent on the earlier ones is dropped (a
    zero row, as ``pinv`` does). Arguments and status as
    :func:`static_optimization` (``x`` is output only; :data:`STATUS_INFEASIBLE`
    when clipping leaves a residual beyond the tolerance).
    """
    n, m = A.shape
    o_c0 = _offsets(n, m)[13]
    c0 = work[o_c0:o_c0 + m]
    c0[:] = 0.0
    return _pinv(A, b, lo, hi, w, c0, x, r, work)


@njit(cache=True, fastmath=False)
def pseudo_inverse_toward(A, b, lo, hi, w, c, x, r, work):
    """Eq. 5 about a point ``c`` (m,): ``x = c + W^-1 A^T (A W^-1 A^T)^+ (b - A c)``, clipped to the box.

    The paper writes eq. 5 in excitations, ``u = A_e^T (A_e A_e^T)^-1 (T - sum g a E)``
    with ``A_e = A diag(1 - E)``. With one ``E`` per muscle (``tau_act = tau_deact``),
    ``a' = e (1 - E) + a E`` makes that exactly this with ``w = (1 - E)^-2`` and
    ``c = a E``, and the box of ``e`` in [0, 1] is :func:`activation_box`'s:
    :func:`limbctl.control.pair_law.allocate_pair`'s ``PINV`` (tested).
    """
    return _pinv(A, b, lo, hi, w, c, x, r, work)


@njit(cache=True, fastmath=False)
def allocate(mode, A, b, lo, hi, w, x, r, work):
    """Dispatch on an :class:`AllocatorMode` ``mode``; arguments and status as :func:`static_optimization`."""
    if mode == AllocatorMode.PSEUDO_INVERSE:
        return pseudo_inverse(A, b, lo, hi, w, x, r, work)
    return static_optimization(A, b, lo, hi, w, x, r, work)


# --- activation dynamics at the two ends ---------------------------------------------------------

@njit(cache=True, fastmath=False)
def activation_boxes(a, E_act, E_deact, lo, hi):
    """The next activations ``0 <= e <= 1`` can reach in one period, ``(m,)`` each:
    :func:`limbctl.plants.activation.activation_box` per muscle (``a, E_act, E_deact`` (m,):
    activations [-] and ``exp(-dt/tau)`` rising and falling [-]). The inverse activation of the
    pairs is :func:`limbctl.plants.activation.excitation_update`; MuJoCo's muscles have their own
    (:func:`limbctl.plants.mujoco_terms.excitation_for`)."""
    for j in range(a.shape[0]):
        lo[j], hi[j] = activation_box(a[j], E_act[j], E_deact[j])
