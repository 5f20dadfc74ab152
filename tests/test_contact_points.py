"""The law's own contact points (limbctl.control.contact_points, GroundParams(contacts=POINTS)): the
analysis mode's ground reaction, computed by the allocation and applied by the law, as the GRF
prediction of Fluit et al. 2014."""

import mujoco
import numpy as np
import pytest

from limbctl.control.contact_points import ContactModel, PointContacts, pyramid
from limbctl.control.ground import GroundParams, ResidualMode
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.plants.floor import rest_on_floor
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel


def test_pyramid_edges_lie_on_coulombs_cone():
    """Each edge has tangential/normal = mu exactly (on the cone), and equal forces on all edges are
    purely normal (the pyramid is centred on the normal)."""
    for mu, n in ((0.5, 4), (0.8, 6)):
        e = pyramid(mu, n)
        np.testing.assert_allclose(np.hypot(e[:, 0], e[:, 1]) / e[:, 2], mu, rtol=1e-15)  # rounding
        np.testing.assert_allclose(e.sum(axis=0)[:2], 0.0, atol=1e-15)  # cos/sin sums, rounding


def test_point_params_checked():
    for bad in (dict(height=0.0), dict(speed=-1.0), dict(friction=float("nan")), dict(edges=3),
                dict(bodies="calcn_r")):
        with pytest.raises(LimbctlError, match="points\\."):
            PointContacts(**bad)
    with pytest.raises(LimbctlError, match="contacts must be one of mujoco, points"):
        GroundParams(contacts="points")


def _stand(n, compiled=True, points=PointContacts()):
    m = load_mjmodel("myo:legs")
    d = rest_on_floor(m)  # the feet on the floor (MuJoCo's contacts carry m g there), then MuJoCo's are off
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(contacts=ContactModel.POINTS, points=points))
    state = loop.start(d=d)
    d0 = mujoco.MjData(m)
    mujoco.mj_copyData(d0, m, d)
    ref = np.zeros((n, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    return m, loop, state, d0, loop.advance(state, ref, compiled=compiled)


def test_points_refuse_residuals_off():
    m = load_mjmodel("myo:legs")
    with pytest.raises(LimbctlError, match="contacts=points is the analysis mode"):
        MuscleLoop(MuJoCoModel.from_mjmodel(m), LawParams(),
                   ground=GroundParams(residuals=ResidualMode.OFF, contacts=ContactModel.POINTS))


def test_standing_on_the_laws_points_carries_body_weight():
    """Standing still on both feet: the law's vertical contact forces sum to m g, what it planned is what
    acted (the generalized force recorded is sum_p J_p^T F_p by mj_jac at the start state, and MuJoCo's
    contacts are off), and the body stands with its joints held."""
    m, loop, state, d0, res = _stand(200)
    bw = mujoco.mj_getTotalmass(m) * 9.81
    # first period at rest: the root's vertical row is m g (v = 0), a residual costs 1/N^2 (mN of it)
    np.testing.assert_allclose(res.contact_force[0, 2], bw, rtol=1e-5)
    assert np.abs(res.root_wrench).max() < 0.1  # N, N m: the contacts take it all, the residual only mN
    # planned = applied, exactly: the record's applied force is the plan, and no MuJoCo contact acts
    np.testing.assert_array_equal(res.contact_force_applied[:-1], res.contact_force[:-1])
    assert state.data.ncon == 0 and m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    # the generalized force applied is J^T F over the points (oracle: MuJoCo's mj_jac in Python)
    cp = loop.points
    jac = np.zeros((3, m.nv))
    want = np.zeros(m.nv)
    for p in range(len(cp.names)):
        g = cp.geom[p]
        pw = d0.geom_xpos[g] + d0.geom_xmat[g].reshape(3, 3) @ cp.local[p] - [0.0, 0.0, cp.radius[p]]
        mujoco.mj_jac(m, d0, jac, None, pw, int(cp.body[p]))
        want += jac.T @ res.contact_point_force[0, p]
    np.testing.assert_allclose(res.contact_qfrc[0], want, rtol=0, atol=1e-9 * bw)  # summation order only
    np.testing.assert_allclose(res.contact_point_force[:, :, 2].sum(axis=1), res.contact_force[:, 2], rtol=1e-12)
    # held still 0.4 s: the mean vertical contact force is m g; 0.5 %: the first ~50 ms dip (to 715 N) as the
    # start's activations (held without contacts, MuscleLoop.holding_activation) settle onto the standing ones
    assert abs(res.contact_force[:, 2].mean() - bw) < 5e-3 * bw
    assert abs(res.contact_force[-1, 2] - bw) < 1e-3 * bw  # settled: within 0.1 % (measured 0.03 N)
    assert np.degrees(np.abs(res.position - res.q_ref).max()) < 0.5  # deg: measured 0.14 (the activation's lag)
    assert state.fell is None and np.abs(res.root_q[-1, :3] - res.root_q[0, :3]).max() < 1e-4  # m


def test_points_compiled_equals_python_twin():
    *_, a = _stand(6, compiled=True)
    *_, b = _stand(6, compiled=False)
    for name in ("position", "qd", "excitation", "activation", "status", "root_q", "contact_force",
                 "contact_force_applied", "root_wrench", "contact_rows", "contact_point_force", "contact_qfrc"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)  # the same arithmetic


def test_capacity_step_is_c1_and_falls_to_zero_at_the_thresholds():
    """PointContacts.capacity_bw's step phi(x) = 1 - 3x^2 + 2x^3: 1 at rest on the floor (x <= 0), 0 at and past
    a threshold (x >= 1), phi(1/2) = 1/2 by symmetry, and its slope is 0 at both ends (C1: a point's capacity has
    no kink where it enters or leaves the band) and -6 x (1 - x) inside (the cubic's derivative)."""
    from limbctl.control.contact_points import smooth_fall

    assert smooth_fall(-0.3) == 1.0 and smooth_fall(0.0) == 1.0 and smooth_fall(1.0) == 0.0 and smooth_fall(2.0) == 0.0
    assert smooth_fall(0.5) == 0.5  # exact in binary: 1 - 0.25 * 2
    h = 1e-6
    for x in (0.0, 1.0):  # one-sided slopes at the ends: O(h) of 0 (the curvature, 6, times h)
        assert abs(smooth_fall(x + h) - smooth_fall(x - h)) / (2 * h) < 1e-5
    for x in (0.2, 0.5, 0.9):  # central differences of a cubic: exact to O(h^2) and rounding (1e-10 / h)
        np.testing.assert_allclose((smooth_fall(x + h) - smooth_fall(x - h)) / (2 * h), -6 * x * (1 - x), atol=1e-7)
    for bad in (0.0, -0.1, 11.0, float("inf")):
        with pytest.raises(LimbctlError, match="points.capacity_bw"):
            PointContacts(capacity_bw=bad)
    with pytest.raises(LimbctlError, match="residual_bound_bw"):
        GroundParams(residual_bound_bw=0.0)
    with pytest.raises(LimbctlError, match="residual_bound_bw bounds the residual"):
        GroundParams(residuals=ResidualMode.OFF, residual_bound_bw=0.05)
    with pytest.raises(LimbctlError, match="residual_bound_shape must be one of axis, vector"):
        GroundParams(residual_bound_shape="vector")


def test_residual_bound_per_axis_or_on_the_vector():
    """GroundParams.residual_bound_shape: AXIS bounds each force at residual_bound_bw body weights (in optimal
    forces: the allocation's unknowns), so (1, 1, 1) x the bound is feasible and the vector reaches sqrt(3) x it;
    VECTOR at the bound / sqrt(3), the box inscribed in the ball: its corner, the largest vector, is exactly the
    bound. The moments keep residual_max. Exact arithmetic up to rounding (1e-12 relative)."""
    from limbctl.control.ground import ResidualBound, residual_box

    fopt, bw = np.array([100.0, 100.0, 200.0, 80.0, 80.0, 80.0]), 735.5
    box = residual_box(GroundParams(residual_bound_bw=0.05), bw, fopt)
    np.testing.assert_allclose(box[:3] * fopt[:3], 0.05 * bw, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(box[:3] * fopt[:3]), 3 ** 0.5 * 0.05 * bw, rtol=1e-12)
    vec = residual_box(GroundParams(residual_bound_bw=0.05, residual_bound_shape=ResidualBound.VECTOR), bw, fopt)
    np.testing.assert_allclose(np.linalg.norm(vec[:3] * fopt[:3]), 0.05 * bw, rtol=1e-12)
    assert np.all(vec[3:] == GroundParams().residual_max) and np.all(box[3:] == vec[3:])


def test_capacity_bounds_each_points_load_standing():
    """PointContacts.capacity_bw: standing still (each point at rest on the floor, phi ~ 1), no point's vertical
    force passes its 4 edges' capacity, 4 * 0.02 body weights; the points together still carry m g (the load
    spreads over more of them: 14 points loaded against 12 without, whose most loaded point carries 0.19 body
    weights, past the bound)."""
    cap = 0.02
    m, loop, state, d0, res = _stand(100, points=PointContacts(capacity_bw=cap))
    bw = mujoco.mj_getTotalmass(m) * 9.81
    fz = res.contact_point_force[..., 2]
    assert fz.max() <= 4 * cap * bw * (1 + 1e-9)  # the bound, to the solver's rounding
    assert abs(res.contact_force[-1, 2] - bw) < 1e-2 * bw  # still m g: measured 0.3 % under (still settling)
    *_, free = _stand(100)
    assert free.contact_point_force[..., 2].max() > 4 * cap * bw
