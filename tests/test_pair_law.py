"""The pair law's period kernel (limbctl.control.pair_law): every pair path is the same arithmetic.

Oracles: the elbow's compiled scalar step (:func:`limbctl.loop.elbow.control_terms`, the loop of
``run_single``) and the controller over the plant's own terms (:func:`limbctl.control.pair_law.pair_law_batch`,
the path of OpenSim's elbow). Both are built from the same pieces as the kernel, without fast-math, so
they must agree with it to the bit on any state, not to a tolerance.
"""

import math

import numpy as np
import pytest
from numba import njit

from limbctl.control.controller import Allocation, FeedbackLinearizingController, Linearization, PIDGains
from limbctl.control.pair_law import integrate_error, pair_period_plant
from limbctl.loop.elbow import control_terms
from limbctl.plants.activation import activation_box, activation_update, period_decay, period_decays
from limbctl.plants.hill_pairs import PairModel, pair_arrays
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane, gravity_torque, pack
from limbctl.plants.muscle import MuscleParams, pair_terms

GAINS = PIDGains.critically_damped(20.0)


@njit
def _elbow_step(q, qd, a1, a2, z, qr, qdr, qddr, p, la1, la2, kp, kd, ki, ea, ed, mode, dt):
    """The elbow loop's period as ``run_single`` compiles it (the muscle terms inlined, no fast-math)."""
    g1, g2, fp1, fp2 = pair_terms(q, qd, p, la1, la2)
    return control_terms(q, qd, a1, a2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode, g1, g2, fp1, fp2,
                         gravity_torque(q, p), dt)


def _states(rng, n):
    """``n`` elbow states across the range, moving, part-active, with references nearby (real-shaped:
    a 56 deg move at up to 300 deg/s)."""
    q = np.radians(rng.uniform(10.0, 140.0, n))
    return (q, np.radians(rng.uniform(-300.0, 300.0, n)), rng.uniform(0.0, 0.6, (n, 2)),
            q + np.radians(rng.uniform(-5.0, 5.0, n)), np.radians(rng.uniform(-300.0, 300.0, n)),
            rng.uniform(-200.0, 200.0, n), rng.uniform(-1e-3, 1e-3, n))


@pytest.mark.parametrize("mode", list(Allocation), ids=lambda m: m.name.lower())
def test_elbow_on_the_kernel_equals_its_compiled_step(plane, mode):
    """The paper's elbow as a one-DOF plant on the kernel (its terms through arrays: ``q``, ``qd``, bias
    ``-G(q)``, no passive torque, the diagonal inertia) gives the elbow loop's excitations, saturation
    flag and PID integral, bit for bit, on 300 random states."""
    rng = np.random.default_rng(18)
    params = ElbowParams.table1(plane)
    p = pack(params)
    dt = 1e-3
    ea, ed = period_decay(dt, params.activation.tau_act), period_decay(dt, params.activation.tau_deact)
    q, qd, a, qr, qdr, qddr, z = _states(rng, 300)
    n_sat = 0
    for i in range(q.size):
        plant = ElbowPlant(params, q[i], qd0=qd[i], a0=a[i])
        terms = plant.law_terms()
        inertia, bias, passive, la = terms.inertia, terms.bias, terms.passive, terms.anchors
        idx = np.arange(1)
        PM = PairModel(idx, idx, plant.pair_rows, np.array([[ea, ea]]), np.array([[ed, ed]]), np.zeros((1, 2)),
                       np.zeros((1, 2)), plant.joint_range)
        PW = pair_arrays(1, 1)
        zk = np.array([z[i]])
        ref = np.array([[[qr[i]], [qdr[i]], [qddr[i]]]])
        st = pair_period_plant(0, 0, PM, plant.q, plant.qd, bias, passive, inertia, PW, plant.activation.reshape(1, 2),
                               la, la, zk, np.zeros(1), np.zeros(1), ref, GAINS.kp, GAINS.kd, GAINS.ki, dt,
                               int(mode), False)
        e1, e2, sat, zn = _elbow_step(q[i], qd[i], a[i, 0], a[i, 1], z[i], qr[i], qdr[i], qddr[i], p, la[0, 0],
                                      la[0, 1], GAINS.kp, GAINS.kd, GAINS.ki, ea, ed, int(mode), dt)
        assert (PW.excitation[0, 0], PW.excitation[0, 1], bool(PW.sat[0]), zk[0]) == (e1, e2, sat, zn)
        assert st == int(sat)
        n_sat += sat
    if mode is Allocation.PINV:
        assert n_sat > 0  # the pseudo-inverse asks one muscle for a negative excitation: the clipped branch ran


class _TermsOnly:
    """A plant as a plant without ``law_terms()`` is seen (the controller then takes its own terms)."""

    def __init__(self, plant):
        self._p = plant

    def __getattr__(self, name):
        if name == "law_terms":
            raise AttributeError(name)
        return getattr(self._p, name)


@pytest.mark.parametrize("linearization", list(Linearization), ids=lambda x: x.value)
def test_controller_kernel_equals_its_terms_path(linearization):
    """:class:`FeedbackLinearizingController` on an :class:`ElbowPlant` (the kernel) and on the same plant
    seen without ``law_terms`` (its own inverse dynamics and muscle terms, the OpenSim peer's path) choose
    the same excitations and integrals, to the bit, over 300 periods of a move with short-range stiffness,
    co-contraction and a stiffness target."""
    m = MuscleParams(short_range_stiffness=23.4)
    params = ElbowParams.table1(GravityPlane.VERTICAL, flexor=m, extensor=m)

    runs = []
    for wrap in (False, True):
        plant = ElbowPlant(params, math.radians(97.0), a0=0.05)
        ctl = FeedbackLinearizingController(plant, GAINS, 1e-3, linearization=linearization)
        ctl.cocontraction[:] = 0.05
        seen = _TermsOnly(plant) if wrap else plant
        rec = []
        for k in range(300):
            t = k * 1e-3
            ctl.stiffness[:] = 8.0 if k >= 150 else 0.0
            qr = math.radians(97.0 - 56.0 * min(t / 0.25, 1.0))
            out = ctl.update(seen, [qr], [0.0], [0.0])
            rec.append(np.concatenate([out.excitation, out.saturated, out.stiffness_unreachable, ctl.integral]))
            plant.step(out.excitation, 1e-3)
        runs.append(np.array(rec))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_pieces():
    """The pieces against their closed forms: ``E = exp(-dt/tau)`` (libm's, elementwise as the scalar),
    the box is the activation after ``e = 0`` and ``e = 1``, conditional integration holds on saturation."""
    tau = np.array([[0.04, 0.01], [0.06, 0.02]])
    ea, ed = period_decays(1e-3, tau, 2 * tau)
    assert ea.shape == tau.shape
    for j in np.ndindex(tau.shape):
        assert ea[j] == math.exp(-1e-3 / tau[j]) and ed[j] == math.exp(-1e-3 / (2 * tau[j]))
    for a in (0.0, 0.3, 1.0):
        lo, hi = activation_box(a, 0.9, 0.8)
        assert lo == activation_update(a, 0.0, 0.9, 0.8) and hi == pytest.approx(activation_update(a, 1.0, 0.9, 0.8),
                                                                                 rel=0, abs=1e-16)  # rounding
    assert integrate_error(1.0, 0.5, 0.1, True) == 1.0 and integrate_error(1.0, 0.5, 0.1, False) == 1.05


def test_avatar_plant_on_the_kernel_equals_its_terms_path():
    """The avatar's Python-stepped plant (MuJoCo's ``M v``, ``qfrc_bias``, ``qfrc_passive`` through
    :class:`~limbctl.plants.plant.LawTerms`) on the kernel chooses the excitations its own inverse dynamics
    and muscle terms give (:func:`limbctl.control.pair_law.pair_law_batch`), bit for bit, over 40 periods
    of the wave."""
    from limbctl.experiments import avatar_motion as am

    cfg = am.config(motion="wave")
    runs = []
    for wrap in (False, True):
        plant, ctl, motion, reference = am.build(cfg)
        seen = _TermsOnly(plant) if wrap else plant
        rec = []
        for k in range(40):
            reference.update(k * cfg.dt, plant.q)
            out = ctl.update(seen, *reference(k * cfg.dt))
            rec.append(np.concatenate([out.excitation, out.saturated, out.acceleration, ctl.integral]))
            plant.step(out.excitation, cfg.dt)
        runs.append(np.array(rec))
    assert np.any(runs[0][:, :50] > 0)  # the muscles worked
    np.testing.assert_array_equal(runs[0], runs[1])
