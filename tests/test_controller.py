"""Feedback linearization + PID: exactness against the designed linear error dynamics."""

import math

import numpy as np
import pytest

from conftest import make_loop
from limbctl.plants.activation import activation_step
from limbctl.control.controller import Allocation, FeedbackLinearizingController, PIDGains, allocate_pair
from limbctl.errors import LimbctlError
from limbctl.experiments import elbow_extension as ex
from limbctl.plants.limb import GravityPlane
from limbctl.simulation import simulate
from limbctl.reference.targets import SmoothStep, StepReference

WN = 20.0


def _step_run(plane, q0_deg, step_deg, dt, integral=True):
    plant, ctl = make_loop(plane, q0_deg, WN, dt, integral=integral)
    q0 = math.radians(q0_deg)
    ref = StepReference(q0, q0 + math.radians(step_deg))
    return simulate(plant, ctl, ref, 1.0, dt), q0, math.radians(step_deg)


def _deviation(res, q0, E0, integral=True):
    x = WN * res.time
    if integral:   # (s + wn)^3 on the integral z of the error: z(0)=0, z'(0)=E0, z''(0)=0
        e = E0 * np.exp(-x) * (1 + x - x * x)
    else:          # (s + wn)^2: e(0)=E0, e'(0)=0
        e = E0 * np.exp(-x) * (1 + x)
    return np.max(np.abs(res.position[:, 0] - (q0 + E0 - e)))


@pytest.mark.parametrize("q0_deg", [40.0, 97.0, 125.0])
@pytest.mark.parametrize("integral", [True, False], ids=["pid", "pd"])
def test_closed_loop_follows_designed_error_dynamics(plane, q0_deg, integral):
    """Unsaturated raw step: the angle is the analytic solution of the designed linear ODE.

    Tolerance from the control period: excitations are held for dt, so the loop sees its
    command up to one period late; a timing error of at most dt moves the response by at
    most dt * max|q'|, and for the designed response max|q'| = 0.80 wn E0 (PID) or
    0.37 wn E0 (PD). So |q - q_ideal| <= 0.80 wn dt E0. The deviation must also be first
    order in dt (halving dt halves it), which an unrelated error would not be.
    """
    E0_deg = 1.0  # small enough that no excitation saturates at dt = 1 ms
    devs = []
    for dt in (2e-3, 1e-3):
        res, q0, E0 = _step_run(plane, q0_deg, E0_deg, dt, integral)
        assert not res.saturated.any(), "the exactness test needs an unsaturated loop"
        dev = _deviation(res, q0, E0, integral)
        assert dev <= 0.80 * WN * dt * E0
        devs.append(dev)
    assert 1.7 < devs[0] / devs[1] < 2.3  # first-order convergence to the continuous design


def test_smooth_reference_tracked_within_period_bound(plane):
    # the paper's move, shaped: error to the reference bounded by dt * max|qd_r| (same argument)
    plant, ctl = make_loop(plane, 97.0, WN)
    ref = SmoothStep(math.radians(97), math.radians(41), WN)
    res = simulate(plant, ctl, ref, 1.0, 1e-3)
    assert not res.saturated.any()
    bound = 1e-3 * np.max(np.abs(res.qd_ref))
    assert np.max(np.abs(res.position - res.q_ref)) <= bound


@pytest.mark.parametrize("ta,td", [(0.04, 0.04), (0.015, 0.06)])
def test_select_allocation_is_exact(ta, td):
    """With the returned excitations, the activations after one period give exactly T
    (also with separate activation and deactivation time constants)."""
    rng = np.random.default_rng(11)
    dt = 1e-3
    EA, ED = math.exp(-dt / ta), math.exp(-dt / td)
    n_checked = 0
    for _ in range(2000):
        g1, g2 = rng.uniform(1, 30), -rng.uniform(1, 30)
        a1, a2 = rng.uniform(0, 0.5, 2)
        T = rng.uniform(-0.5, 0.5) + g1 * a1 * ED + g2 * a2 * ED
        e1, e2, sat, _ = allocate_pair(T, g1, g2, a1, a2, EA, ED, EA, ED, int(Allocation.SELECT))
        if sat:
            continue
        n_checked += 1
        assert e1 == 0.0 or e2 == 0.0  # only the pulling muscle is excited
        n1 = activation_step(a1, e1, dt, ta, td)
        n2 = activation_step(a2, e2, dt, ta, td)
        # the inversion is algebraic: rounding only, amplified by 1/(1-E) ~ 40
        assert g1 * n1 + g2 * n2 == pytest.approx(T, abs=1e-11)
    assert n_checked > 1000  # most draws are unsaturated: the check ran


def test_singular_gain_falls_back_without_nan():
    # the flexor can give no force (f_v = 0, shortening at v_max): full excitation, flagged
    e1, e2, sat, _ = allocate_pair(1.0, 0.0, -20.0, 0.1, 0.1, 0.97, 0.97, 0.97, 0.97, int(Allocation.SELECT))
    assert (e1, e2, sat) == (1.0, 0.0, True)
    e1, e2, sat, _ = allocate_pair(1.0, 0.0, 0.0, 0.1, 0.1, 0.97, 0.97, 0.97, 0.97, int(Allocation.PINV))
    assert sat and np.isfinite([e1, e2]).all()


def test_saturation_flagged_and_bounded_with_anti_windup():
    # a raw 56 deg step asks for far more than one period can give
    plant, ctl = make_loop(GravityPlane.HORIZONTAL, 97.0, WN)
    steps = []  # per period: (integral before, integral after, angle error, saturated)
    update = ctl.update

    def recorded(plant_, q_r, qd_r, qdd_r):
        z0, err = ctl.integral.copy(), np.asarray(q_r, float) - plant_.q
        out = update(plant_, q_r, qd_r, qdd_r)
        steps.append((z0, ctl.integral.copy(), err, out.saturated.copy()))
        return out

    ctl.update = recorded
    res = simulate(plant, ctl, StepReference(math.radians(97), math.radians(41)), 1.5, 1e-3)
    assert res.saturated.any()
    # conditional integration (Astrom & Hagglund 2006, sec. 3.5): a saturated period leaves the integral as it
    # was, exactly; any other adds err dt (one multiply-add: rounding only, 1e-15 on an integral below ~0.1 rad s)
    z0, z1, err, sat = (np.array(x) for x in zip(*steps))
    assert sat.sum() > 10 and (~sat).sum() > 10  # both kinds of period were checked
    np.testing.assert_array_equal(z1[sat], z0[sat])
    np.testing.assert_allclose(z1[~sat], z0[~sat] + err[~sat] * 1e-3, rtol=0, atol=1e-15)
    # and what it is for: the swing past 41 deg is 10.1 deg (17.9 deg integrating through the saturation)
    assert 41.0 - math.degrees(res.position[:, 0].min()) < 12.0
    assert res.excitation.min() >= 0.0 and res.excitation.max() <= 1.0
    assert np.isfinite(res.position).all()
    # the loop settles (2 % band by 1.5 s)
    assert abs(math.degrees(res.position[-1, 0]) - 41.0) < 0.02 * 56
    summary = ex.summarize(res)
    assert summary["saturated_fraction"] > 0


def test_pinv_allocation_always_clips():
    # NOTES.md: the minimum-norm solution asks one muscle for a negative excitation
    cfg = ex.config(allocation=Allocation.PINV)
    res = ex.run(cfg)
    assert np.mean(np.any(res.saturated[:-1], axis=1)) > 0.9
    assert res.excitation.min() >= 0.0


def test_bad_controller_input():
    plant, _ = make_loop(GravityPlane.HORIZONTAL, 90.0)
    with pytest.raises(LimbctlError, match="dt must be a finite number > 0"):
        FeedbackLinearizingController(plant, PIDGains.critically_damped(WN), 0.0)
    with pytest.raises(LimbctlError, match="kd\\*kp > ki"):
        PIDGains(kp=1.0, kd=1.0, ki=5.0)
    with pytest.raises(LimbctlError, match="wn must be a finite number > 0"):
        PIDGains.critically_damped(float("nan"))


def test_reproduction_pattern_horizontal():
    """The abstract's Section 3: extensor high first, decays, holds; flexor only brakes."""
    res = ex.run(ex.config())
    s = ex.summarize(res)
    t = res.time
    flex, ext = res.excitation[:-1, 0], res.excitation[:-1, 1]
    assert s["final_deg"] == pytest.approx(41.0, abs=0.01)
    assert s["overshoot_deg"] < 0.01  # no oscillation: smoothed step, critically damped
    assert s["saturated_fraction"] == 0.0
    # the extensor's peak comes first, and it exceeds 3x its holding level
    assert t[np.argmax(ext)] < t[np.argmax(flex)]
    assert s["peak_excitation_extensor"] > 3 * s["steady_excitation_extensor"] > 0
    # flexor: a brief braking burst, off at the hold
    active = t[:-1][flex > 1e-4]
    assert active.size > 0 and active.max() - active.min() < 0.25
    assert s["steady_excitation_flexor"] == 0.0


def test_reproduction_pattern_vertical():
    # arm hanging: gravity pulls toward extension, so the flexor holds and the extensor is quiet
    s = ex.summarize(ex.run(ex.config(plane=GravityPlane.VERTICAL)))
    assert s["final_deg"] == pytest.approx(41.0, abs=0.01)
    assert s["steady_excitation_flexor"] > 0.0 and s["steady_excitation_extensor"] == 0.0
