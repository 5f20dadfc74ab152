"""The elbow plant: gravity, static equilibrium, integration accuracy, joint range."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from limbctl.plants.activation import activation_at
from limbctl.plants.muscle import fiber_lengths
from limbctl.control.controller import holding_activation
from limbctl.errors import LimbctlError
from limbctl.plants.limb import (
    ElbowParams,
    ElbowPlant,
    GravityPlane,
    InertiaModel,
    acceleration,
    pack,
)


def test_gravity_torque_presets():
    v = ElbowPlant(ElbowParams.table1(GravityPlane.VERTICAL), math.radians(90))
    h = ElbowPlant(ElbowParams.table1(GravityPlane.HORIZONTAL), math.radians(90))
    # NOTES.md: -m g l_c sin q = -1.6 * 9.81 * 0.16 = -2.511 N m at 90 deg (exact arithmetic)
    assert v.gravity()[0] == pytest.approx(-1.6 * 9.81 * 0.16, rel=1e-12)
    assert h.gravity()[0] == 0.0


def test_gravity_torque_any_orientation():
    # upper arm pointing forward-horizontal (gravity along -y in its frame): G = -m g l_c cos q
    p = ElbowParams.table1(gravity=(0.0, -9.81, 0.0))
    for q in (0.2, 1.0, 2.0):
        pl = ElbowPlant(p, q)
        assert pl.gravity()[0] == pytest.approx(-1.6 * 9.81 * 0.16 * math.cos(q), rel=1e-12)


def test_parallel_axis_inertia():
    p = ElbowParams.table1(inertia_model=InertiaModel.PARALLEL_AXIS)
    assert p.inertia == pytest.approx(0.013 + 1.6 * 0.16**2, rel=1e-12)  # 0.054 kg m^2 (NOTES.md)


@pytest.mark.parametrize("q_deg", [10, 41, 70, 97, 140])
def test_static_equilibrium_at_hold(plane, q_deg):
    pl = ElbowPlant(ElbowParams.table1(plane), math.radians(q_deg))
    a = holding_activation(pl)
    pl.set_activation(a)
    # exactly one muscle holds; the net torque is zero to rounding (torques ~ 1 N m, eps ~ 1e-16)
    assert np.count_nonzero(a) <= 1
    l1, l2 = fiber_lengths(pl.q[0], pl.pair_rows[0])
    acc = acceleration(pl.q[0], 0.0, a[0], a[1], l1, l2, 0.0, pl.pair_rows[0])
    assert abs(acc * pl.params[0].inertia) < 1e-12
    # and it stays put open loop with e = a (activation constant): drift < 1e-9 rad over 0.5 s
    for _ in range(500):
        pl.step(a, 1e-3)
    assert abs(pl.q[0] - math.radians(q_deg)) < 1e-9


def test_integration_matches_tight_ode(plane):
    # open loop, piecewise-constant excitations; compare RK4 (2 substeps / ms) with solve_ivp at 1e-10
    p = ElbowParams.table1(plane)
    dt = 1e-3
    rng = np.random.default_rng(7)
    e_seq = rng.uniform(0, 0.3, (300, 2))
    pl = ElbowPlant(p, math.radians(80))
    qs = [pl.q[0]]
    for e in e_seq:
        pl.step(e, dt)
        qs.append(pl.q[0])
    row = pack(p)


    # precompute period-start activations so the oracle is not quadratic
    a_starts = [np.zeros(2)]
    for e in e_seq:
        a_starts.append(np.array([activation_at(a_starts[-1][j], e[j], dt, 0.04, 0.04) for j in range(2)]))

    def rhs(t, y):
        k = min(int(t / dt), len(e_seq) - 1)
        a = [activation_at(a_starts[k][j], e_seq[k, j], t - k * dt, 0.04, 0.04) for j in range(2)]
        return [y[1], acceleration(y[0], y[1], a[0], a[1], 0.0, 0.0, 0.0, row)]  # no short-range term (gamma = 0)

    t_eval = dt * np.arange(len(e_seq) + 1)
    sol = solve_ivp(rhs, (0, t_eval[-1]), [math.radians(80), 0.0], t_eval=t_eval,
                    rtol=1e-10, atol=1e-12, max_step=dt / 2)
    # RK4 at h = 0.5 ms on dynamics with rates < ~100 1/s: local error ~ (h w)^5 -> global < 1e-7 rad
    np.testing.assert_allclose(qs, sol.y[0], rtol=0, atol=1e-7)


def test_joint_range_enforced_by_limit_spring():
    pl = ElbowPlant(ElbowParams.table1(), math.radians(100))
    for _ in range(1000):
        pl.step([1.0, 0.0], 1e-3)  # full flexor drive into the 150 deg stop
    # 27 N m against a 200 N m/rad spring stalls within ~8 deg past the stop (27/200 rad = 7.7 deg)
    assert math.degrees(pl.q[0]) < 150 + 9.0
    assert math.degrees(pl.q[0]) > 150.0


@pytest.mark.parametrize("bad,msg", [
    (dict(inertia=-1.0), "inertia"),
    (dict(moment_arms=(-0.03, 0.03)), "moment_arms"),
    (dict(joint_range=(1.0, 0.5)), "joint_range"),
    (dict(gravity=(float("nan"), 0.0, 0.0)), "gravity"),
])
def test_bad_params_are_named(bad, msg):
    with pytest.raises(LimbctlError, match=msg):
        ElbowParams.table1(**bad)


def test_start_outside_range_rejected():
    with pytest.raises(LimbctlError, match=r"start angle must be within \[0, 150\] deg"):
        ElbowPlant(ElbowParams.table1(), math.radians(170))


def test_named_views_read_the_packed_slots():
    """The Python-level names (limb_view, pair_view) are the kernels' slots: every field reads back
    the ElbowParams value it was packed from (exact: stored floats), and writing one writes the row."""
    from limbctl.plants.limb import LIMB_FIELDS, N_PARAMS, limb_view, pack
    from limbctl.plants.muscle import PR_SRT_2, pair_view

    p = ElbowParams.table1()
    P = np.stack([pack(p), pack(p)])
    v = limb_view(P)
    assert len(LIMB_FIELDS) == N_PARAMS
    named = {"r1": p.moment_arms[0], "r2": p.moment_arms[1], "q_rest": p.rest_angle,
             "f0_1": p.flexor.max_isometric_force, "f0_2": p.extensor.max_isometric_force,
             "l_opt_1": p.flexor.optimal_fiber_length, "l_opt_2": p.extensor.optimal_fiber_length,
             "v_max_1": p.flexor.max_contraction_velocity, "v_max_2": p.extensor.max_contraction_velocity,
             "curves": float(int(p.curves)), "srt_2": p.extensor.short_range_tau,
             "inertia": p.inertia, "mass": p.forearm_mass, "com_distance": p.com_distance, "gx": p.gravity[0],
             "gy": p.gravity[1], "tau_act": p.activation.tau_act, "tau_deact": p.activation.tau_deact,
             "q_min": p.joint_range[0], "q_max": p.joint_range[1], "limit_stiffness": p.limit_stiffness,
             "limit_damping": p.limit_damping}
    for name, value in named.items():
        np.testing.assert_array_equal(v[name], value, err_msg=name)
    # and each name is the slot the kernels read (their constants)
    from limbctl.plants import limb, muscle

    slots = {"inertia": limb.P_INERTIA, "mass": limb.P_MASS, "com_distance": limb.P_COM, "gx": limb.P_GX,
             "gy": limb.P_GY, "tau_act": limb.P_TAU_ACT, "tau_deact": limb.P_TAU_DEACT, "q_min": limb.P_QMIN,
             "q_max": limb.P_QMAX, "limit_stiffness": limb.P_KLIM, "limit_damping": limb.P_DLIM}
    slots.update({f: getattr(muscle, "PR_" + f.replace("l_opt", "lopt").replace("v_max", "vmax")
                                           .replace("q_rest", "qrest").upper())
                  for f in muscle.PAIR_FIELDS})
    assert sorted(slots.values()) == list(range(N_PARAMS))
    for name, slot in slots.items():
        assert LIMB_FIELDS[slot] == name
    np.testing.assert_array_equal(pair_view(P)["srt_2"], P[:, PR_SRT_2])
    v["mass"] = [1.0, 2.0]
    np.testing.assert_array_equal(P[:, LIMB_FIELDS.index("mass")], [1.0, 2.0])
