"""Muscle allocation: the next activations that give the torque the control law asks for.

Over one control period ``dt`` with excitations ``e`` held, activation reaches
``a' = e (1 - E) + a E`` (``E = exp(-dt/tau)``, ``tau_act`` rising,
``tau_deact`` falling; :mod:`limbctl.plants.activation`). The map ``e -> a'`` is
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
:class:`AllocatorMode` (:func:`allocate`):

- :func:`pair_select` (``AllocatorMode.PAIR_SELECT``): the pulling muscle of one
  antagonist pair per DOF (Bonnet et al. 2009), the closed form of
  :func:`limbctl.control.controller.allocate_pair` written in activations.
- :func:`pseudo_inverse` (``AllocatorMode.PSEUDO_INVERSE``): the paper's eq. 5, the
  minimum-norm solution ``x = W^-1 A^T (A W^-1 A^T)^+ b`` clipped to the box.
- :func:`static_optimization` (``AllocatorMode.STATIC_OPTIMIZATION``)::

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
from dataclasses import dataclass
from typing import Protocol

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

class AllocationStatus(enum.IntEnum):
    """The status an allocation kernel returns."""

    EXACT = STATUS_EXACT
    INFEASIBLE = STATUS_INFEASIBLE
    ITERATION_LIMIT = STATUS_ITERATION_LIMIT


class AllocatorMode(enum.IntEnum):
    """Which kernel :func:`allocate` runs (members go to compiled loops as they are: Numba compiles an
    IntEnum member to its int)."""

    PAIR_SELECT = 0
    """:func:`pair_select`."""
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
    return solve(A, b, lo, hi, w, c0, x, r, work)


@njit(cache=True)
def static_optimization_toward(A, b, lo, hi, w, c, x, r, work):
    """(SO) toward a co-contraction pattern ``c`` (m,) [-]: ``min sum_j w_j (x_j - c_j)^2``, same constraints.

    The torque is met exactly as by :func:`static_optimization`; what is left
    free (the null space of ``A`` inside the box) goes to the activations
    nearest ``c``: ``c_j = k`` for all ``j`` raises every muscle toward the
    level ``k`` without changing the net torque, the many-muscle form of the
    pair's co-contraction (:func:`limbctl.control.controller.allocate_pair`'s ``cc``;
    Hogan 1984 for co-contraction as stiffness). Arguments as
    :func:`static_optimization`.
    """
    return solve(A, b, lo, hi, w, c, x, r, work)


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def pseudo_inverse_toward(A, b, lo, hi, w, c, x, r, work):
    """Eq. 5 about a point ``c`` (m,): ``x = c + W^-1 A^T (A W^-1 A^T)^+ (b - A c)``, clipped to the box.

    The paper writes eq. 5 in excitations, ``u = A_e^T (A_e A_e^T)^-1 (T - sum g a E)``
    with ``A_e = A diag(1 - E)``. With one ``E`` per muscle (``tau_act = tau_deact``),
    ``a' = e (1 - E) + a E`` makes that exactly this with ``w = (1 - E)^-2`` and
    ``c = a E``, and the box of ``e`` in [0, 1] is :func:`activation_box`'s:
    :func:`limbctl.control.controller.allocate_pair`'s ``PINV`` (tested).
    """
    return _pinv(A, b, lo, hi, w, c, x, r, work)


@njit(cache=True)
def pair_select(A, b, lo, hi, w, x, r, work):
    """The pulling muscle of each antagonist pair (Bonnet et al. 2009), in activations.

    Muscles ``2i`` and ``2i+1`` are DOF ``i``'s pair; only ``g1 = A[i, 2i]``
    and ``g2 = A[i, 2i+1]`` are used, one of each sign (the current
    controller's ``g1 > 0 > g2``). Both relaxed (``e = 0``, ``x = lo``) give
    ``T0 = g1 lo1 + g2 lo2``; only the muscle whose torque has the sign of
    ``b - T0`` moves off ``lo``, solved exactly, the other stays relaxed; a
    muscle with ``|g| <= 1e-12`` that must pull goes to ``hi``. Then the box
    clips. The same closed form as :func:`limbctl.control.controller.allocate_pair`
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
    """Dispatch on an :class:`AllocatorMode` ``mode``; arguments and status as :func:`static_optimization`."""
    if mode == AllocatorMode.PAIR_SELECT:
        return pair_select(A, b, lo, hi, w, x, r, work)
    if mode == AllocatorMode.PSEUDO_INVERSE:
        return pseudo_inverse(A, b, lo, hi, w, x, r, work)
    return static_optimization(A, b, lo, hi, w, x, r, work)


# --- activation dynamics at the two ends ---------------------------------------------------------

@njit(cache=True)
def activation_box(a, E_act, E_deact, lo, hi):
    """The next activations ``0 <= e <= 1`` can reach in one period: ``lo = a E_deact``, ``hi = a + (1 - a)(1 - E_act)``.

    ``a, E_act, E_deact, lo, hi`` (m,): activations [-] and ``exp(-dt/tau)``
    rising and falling [-] (:func:`limbctl.plants.activation.activation_update` at
    ``e = 0`` and ``e = 1``).
    """
    for j in range(a.shape[0]):
        lo[j] = a[j] * E_deact[j]
        hi[j] = a[j] + (1.0 - a[j]) * (1.0 - E_act[j])


@njit(cache=True)
def excitations(a, x, E_act, E_deact, e):
    """Excitations ``e`` (m,) [-] that take activations ``a`` to ``x`` in one period, clipped to [0, 1].

    The inverse of the activation dynamics, ``e = a + (x - a) / (1 - E)``
    (:func:`limbctl.plants.activation.excitation_update`).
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


def weights_for(mode: WeightMode, m: int, f0=None, l_opt=None) -> np.ndarray:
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

    activation: np.ndarray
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

    def weight_vector(self, m: int) -> np.ndarray: ...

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
    return AllocationResult(activation=x, residual=r, status=AllocationStatus(status))


@dataclass(frozen=True)
class PairSelect:
    """The pulling muscle of each antagonist pair (:func:`pair_select`): muscles ``2i, 2i+1`` on DOF ``i``."""

    @property
    def mode(self) -> AllocatorMode:
        return AllocatorMode.PAIR_SELECT

    @property
    def kernel(self):
        return pair_select

    def weight_vector(self, m: int) -> np.ndarray:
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

    def weight_vector(self, m: int) -> np.ndarray:
        return np.ones(m)

    def solve(self, A, b, lo, hi, x0=None, work=None) -> AllocationResult:
        return _solve(pseudo_inverse, A, b, lo, hi, np.ones(np.shape(A)[-1]), x0, work)


@dataclass(frozen=True, eq=False)
class StaticOptimization:
    """Static optimization, ``min sum_j w_j a_j'^2`` with the torque met (:func:`static_optimization`).

    Attributes
    ----------
    weights : WeightMode or array_like
        How ``w`` is chosen, or the weights themselves ``(m,)`` [-], > 0.
    f0 : array_like or None
        Max isometric force of each muscle [N] ``(m,)`` (``WeightMode.F0``, ``VOLUME``).
    l_opt : array_like or None
        Optimal fiber length of each muscle [m] ``(m,)`` (``WeightMode.VOLUME``).
    """

    weights: object = WeightMode.UNIFORM
    f0: object = None
    l_opt: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.weights, WeightMode):
            w = np.array(self.weights, dtype=float).reshape(-1)
            if w.size < 1 or not np.all(np.isfinite(w)) or np.any(w <= 0):
                raise LimbctlError(f"weights must be a WeightMode or finite values > 0, got {self.weights!r}")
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

    def weight_vector(self, m: int) -> np.ndarray:
        """The weight vector ``(m,)`` [-]."""
        if isinstance(self.weights, WeightMode):
            return weights_for(self.weights, m, self.f0, self.l_opt)
        if self.weights.shape != (m,):
            raise LimbctlError(f"weights: {m} values are needed, got {self.weights.size}")
        return self.weights.copy()

    def solve(self, A, b, lo, hi, x0=None, work=None, toward=None) -> AllocationResult:
        """Solve (SO); ``toward`` (m,) [-]: a co-contraction pattern (:func:`static_optimization_toward`)."""
        w = self.weight_vector(np.shape(A)[-1])
        if toward is None:
            return _solve(static_optimization, A, b, lo, hi, w, x0, work)
        c = np.ascontiguousarray(toward, dtype=float).reshape(-1)
        if c.shape != w.shape or not np.all(np.isfinite(c)):
            raise LimbctlError(f"toward must be {w.size} finite activations, got {toward!r}")

        def kernel(A, b, lo, hi, w, x, r, work):
            return static_optimization_toward(A, b, lo, hi, w, c, x, r, work)

        return _solve(kernel, A, b, lo, hi, w, x0, work)
