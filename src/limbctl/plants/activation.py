"""First-order activation dynamics (the expression under eq. 3 of the paper).

``da/dt = (e - a) / tau`` with ``tau = tau_act`` while the excitation ``e``
exceeds the activation ``a`` and ``tau_deact`` otherwise (Zajac 1989; He et
al. 1991 for the two time constants). With ``e`` held constant over one
control period ``dt`` the solution is exact::

    a(t + dt) = e (1 - E) + a(t) E,    E = exp(-dt / tau)

which is the paper's ``a_j = e_j (1 - exp(-t/tau)) + a_oj exp(-t/tau)``.
Because ``a`` moves monotonically toward ``e``, the choice of ``tau`` made at
the start of the period holds for the whole period, so the update stays exact
with separate time constants.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, vectorize

from limbctl.errors import check_positive


@dataclass(frozen=True)
class ActivationParams:
    """Activation time constants.

    Attributes
    ----------
    tau_act : float
        Activation time constant [s] (Table 1: 0.04).
    tau_deact : float
        Deactivation time constant [s] (Table 1 gives one value for both: 0.04).
    """

    tau_act: float = 0.04
    tau_deact: float = 0.04

    def __post_init__(self) -> None:
        check_positive("tau_act", self.tau_act, "s")
        check_positive("tau_deact", self.tau_deact, "s")


@njit(cache=True, inline="always")
def period_decay(dt, tau):
    """``E = exp(-dt / tau)`` [-]: how much of an activation is left after a period ``dt`` [s] with time
    constant ``tau`` [s] (libm's ``exp``). The one place every pair path takes it from."""
    return math.exp(-dt / tau)


@njit(cache=True, fastmath=False)
def period_decays(dt, tau_act, tau_deact):
    """``(E_act, E_deact)``: :func:`period_decay` of each muscle's activation and deactivation time
    constants [s] (arrays of any one shape) over the period ``dt`` [s]."""
    ea, ed = np.empty_like(tau_act), np.empty_like(tau_deact)
    fa, fd, ta, td = ea.reshape(-1), ed.reshape(-1), tau_act.reshape(-1), tau_deact.reshape(-1)
    for j in range(fa.shape[0]):
        fa[j] = period_decay(dt, ta[j])
        fd[j] = period_decay(dt, td[j])
    return ea, ed


@njit(cache=True, inline="always")
def activation_box(a, E_act, E_deact):
    """``(lo, hi)``: the activations ``0 <= e <= 1`` can reach in one period, :func:`activation_update`
    at ``e = 0`` (``a E_deact``) and at ``e = 1`` (``a + (1 - a)(1 - E_act)``) [-]."""
    return a * E_deact, a + (1.0 - a) * (1.0 - E_act)


@njit(cache=True, inline="always")
def activation_update(a, e, E_act, E_deact):
    """``e (1 - E) + a E`` with ``E = exp(-dt/tau)`` given for rising (``E_act``) and falling (``E_deact``)."""
    E = E_act if e > a else E_deact
    return e * (1.0 - E) + a * E


@vectorize(["float64(float64, float64, float64, float64, float64)"], cache=True)
def activation_step(a, e, dt, tau_act, tau_deact):
    """Exact activation after ``dt`` [s] with excitation ``e`` held (eq. 3, below).

    Parameters are broadcast: ``a`` and ``e`` [-] may be arrays of any shape.
    """
    return activation_update(a, e, period_decay(dt, tau_act), period_decay(dt, tau_deact))


@vectorize(["float64(float64, float64, float64, float64, float64)"], cache=True)
def activation_at(a, e, t, tau_act, tau_deact):
    """Activation a time ``t`` in [0, dt] into a period with ``e`` held (same closed form)."""
    tau = tau_act if e > a else tau_deact
    E = np.exp(-t / tau)
    return e * (1.0 - E) + a * E


@njit(cache=True, inline="always")
def excitation_update(a, a_next, E_act, E_deact):
    """The inverse of :func:`activation_update`: ``a + (a_next - a) / (1 - E)`` (see :func:`excitation_step`).
    The one inverse activation of the pairs' law."""
    E = E_act if a_next > a else E_deact
    return a + (a_next - a) / (1.0 - E)


@vectorize(["float64(float64, float64, float64, float64, float64)"], cache=True)
def excitation_step(a, a_next, dt, tau_act, tau_deact):
    """Excitation that brings activation ``a`` to ``a_next`` in exactly ``dt`` [s].

    The inverse of :func:`activation_step`: the map ``e -> a(t+dt)`` is
    continuous and increasing, linear on each side of ``e = a``, so
    ``e = a + (a_next - a) / (1 - E)`` with ``E`` taken from ``tau_act`` when
    rising and ``tau_deact`` when falling. The result is not clipped: values
    outside [0, 1] mean ``a_next`` cannot be reached in one period.
    """
    return excitation_update(a, a_next, period_decay(dt, tau_act), period_decay(dt, tau_deact))
