"""Activation dynamics against its closed form and an independent ODE solution."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from limbctl.plants.activation import activation_at, activation_step, excitation_step


def test_step_response_matches_closed_form():
    # e = 1 from a = 0 for 200 periods of 1 ms: a(t) = 1 - exp(-t/tau) exactly.
    tau, dt = 0.04, 1e-3
    a = 0.0
    got = []
    for _ in range(200):
        a = activation_step(a, 1.0, dt, tau, tau)
        got.append(a)
    t = dt * np.arange(1, 201)
    # exact composition of exponentials: only rounding error accumulates (200 steps x 1e-16)
    np.testing.assert_allclose(got, 1.0 - np.exp(-t / tau), rtol=0, atol=1e-13)


def test_separate_time_constants_match_ode():
    # rise with tau_act, fall with tau_deact; compare with a tightly solved ODE
    ta, td, dt = 0.01, 0.05, 1e-3
    e_of_k = np.r_[np.full(60, 0.8), np.full(140, 0.1)]
    a, traj = 0.05, [0.05]
    for e in e_of_k:
        a = activation_step(a, e, dt, ta, td)
        traj.append(a)

    def rhs(t, y):
        e = e_of_k[min(int(t / dt), e_of_k.size - 1)]
        tau = ta if e > y[0] else td
        return [(e - y[0]) / tau]

    t_eval = dt * np.arange(e_of_k.size + 1)
    sol = solve_ivp(rhs, (0, t_eval[-1]), [0.05], t_eval=t_eval, rtol=1e-11, atol=1e-13, max_step=dt / 4)
    # the solver's tolerance is 1e-11 relative; 1e-8 absolute leaves room for its steps at the switches
    np.testing.assert_allclose(traj, sol.y[0], rtol=0, atol=1e-8)


def test_activation_at_end_of_period_equals_step():
    a = np.linspace(0, 1, 11)
    e = a[::-1]
    # same closed form evaluated at t = dt: identical up to rounding
    np.testing.assert_allclose(activation_at(a, e, 1e-3, 0.02, 0.06), activation_step(a, e, 1e-3, 0.02, 0.06),
                               rtol=0, atol=1e-15)


@pytest.mark.parametrize("ta,td", [(0.04, 0.04), (0.015, 0.06)])
def test_excitation_inverts_activation_step(ta, td):
    rng = np.random.default_rng(3)
    dt = 1e-3
    a = rng.uniform(0, 1, 1000)
    # any reachable target: between relaxing (e = 0) and full excitation (e = 1)
    lo = activation_step(a, 0.0, dt, ta, td)
    hi = activation_step(a, 1.0, dt, ta, td)
    target = lo + rng.uniform(0, 1, a.size) * (hi - lo)
    e = excitation_step(a, target, dt, ta, td)
    assert np.all(e >= -1e-12) and np.all(e <= 1 + 1e-12)
    # the forward map is linear on each side of e = a, so the inverse is exact to rounding (x 1/(1-E) ~ 40)
    np.testing.assert_allclose(activation_step(a, e, dt, ta, td), target, rtol=0, atol=1e-13)
