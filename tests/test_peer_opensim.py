"""The OpenSim elbow peer: geometry, muscle gains against limbctl's Thelen forms, the task."""

import math
import sys
from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("opensim")

from limbctl.errors import LimbctlError  # noqa: E402
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane, InertiaModel  # noqa: E402
from limbctl.plants.muscle import (  # noqa: E402
    THELEN_GAMMA,
    CurveSet,
    fiber_state,
    force_length,
    force_length_slope,
    passive_force_length,
    passive_force_length_slope,
)
from limbctl.peers.opensim_elbow import OpenSimElbowPlant, run_task  # noqa: E402
from limbctl.plants.plant import Plant  # noqa: E402

THELEN = int(CurveSet.THELEN)


def test_is_a_plant_with_limbctls_layout():
    p = OpenSimElbowPlant()
    assert isinstance(p, Plant)
    assert (p.n_dof, p.n_muscles) == (1, 2)
    assert p.muscle_dof.tolist() == [0, 0]
    # the range is ElbowParams' own numbers, copied: exact
    assert p.joint_range.tolist() == [[0.0, math.radians(150.0)]]
    assert p.time == 0.0 and p.qd[0] == 0.0
    # the start angle is set as given; OpenSim stores it in a double: exact to rounding (1e-12 rad)
    assert p.q[0] == pytest.approx(math.radians(97.0), abs=1e-12)
    # every muscle starts at Thelen2003Muscle's activation floor, 0.01, set exactly
    assert p.activation.tolist() == [0.01, 0.01]


@pytest.mark.parametrize("q_deg", [20.0, 90.0, 140.0])
def test_moment_arms_are_constant_pulleys(q_deg):
    p = OpenSimElbowPlant(q0=math.radians(q_deg))
    # a path wrapped on a cylinder centred on the axis has -dl/dq = radius exactly; 1e-6 m leaves
    # room for OpenSim's wrap solver and computeMomentArm, both ~1e-12 m here
    assert p.moment_arms() == pytest.approx([0.03, -0.03], abs=1e-6)
    assert p.moment_arm_matrix() == pytest.approx(np.array([[0.03, -0.03]]), abs=1e-6)


def test_inertia_is_parallel_axis_and_inverse_dynamics_match_limbctl():
    for plane in GravityPlane:
        p = OpenSimElbowPlant(ElbowParams.table1(plane), q0=math.radians(97.0))
        # Table 1's 0.013 kg m^2 < m l_c^2, so it is taken about the COM: I = 0.013 + 1.6 * 0.16^2
        # (= 0.05396); calcM of a single pin is that sum in double precision: rel 1e-12
        assert p.inertia_model is InertiaModel.PARALLEL_AXIS
        assert p.joint_inertia == pytest.approx(0.013 + 1.6 * 0.16**2, rel=1e-12)
        ref = ElbowPlant(ElbowParams.table1(plane, InertiaModel.PARALLEL_AXIS), math.radians(97.0))
        for qdd in (0.0, -50.0, 120.0):
            # the same I qdd - m l_c (g_y cos q - g_x sin q), evaluated by OpenSim's kinematics
            # (COM position from the forearm's transform): agreement to rounding, 1e-9 N m
            assert p.inverse_dynamics(np.array([qdd]))[0] == pytest.approx(
                ref.inverse_dynamics(np.array([qdd]))[0], abs=1e-9)
    # an inertia above m l_c^2 is the joint inertia itself
    big = OpenSimElbowPlant(ElbowParams.table1(inertia_model=InertiaModel.PARALLEL_AXIS))
    assert big.inertia_model is InertiaModel.TABLE
    assert big.joint_inertia == pytest.approx(0.013 + 1.6 * 0.16**2, rel=1e-12)  # rounding only


@pytest.mark.parametrize("q_deg", [60.0, 90.0, 120.0])
@pytest.mark.parametrize("a", [0.5, 1.0])
def test_muscle_gains_match_thelen_closed_forms(q_deg, a):
    p = OpenSimElbowPlant(q0=math.radians(q_deg))
    p.set_activation([a, a])  # at rest, fibers equilibrated: f_v = 1
    gain, passive = p.muscle_gains()
    f0 = 900.0
    # 1. OpenSim's multipliers are limbctl's THELEN closed forms at OpenSim's own fiber length:
    #    the same formula and constants in double precision (1e-9 relative); f_v = 1 at rest up to
    #    the fiber-equilibrium solve, which OpenSim converges to 1e-8 F0 (so 1e-6 relative)
    l_os = np.array([m.getNormalizedFiberLength(p._s) for m in p.muscles])
    assert gain == pytest.approx(f0 * force_length(l_os, THELEN), rel=1e-6)
    assert passive == pytest.approx(f0 * passive_force_length(l_os, THELEN), rel=1e-9, abs=1e-9)
    # and the reported force is the equilibrium tendon force = passive + a gain (1e-8 F0 solve tolerance)
    assert p.muscle_forces() == pytest.approx(passive + p.activation * gain, abs=1e-8 * f0 + 1e-9)

    # 2. against limbctl's rigid-tendon fiber length. OpenSim's tendon stretches by at most its
    #    strain at F0 (FmaxTendonStrain = 0.04) on l_s = 0.02 m, so the fiber is shorter by
    #    0 <= delta <= 0.02 * 0.04 / 0.13 = 0.0062 l_opt (forces here are below F0).
    eps0 = p.muscles[0].get_FmaxTendonStrain()
    delta_max = 0.02 * eps0 / 0.13
    l_rig = np.array([fiber_state(math.radians(q_deg), 0.0, r, math.pi / 2, 0.13, 10.0)[0]
                      for r in (0.03, -0.03)])
    delta = l_rig - l_os
    assert np.all(delta >= 0.0) and np.all(delta <= delta_max * (1 + 1e-9))  # rounding only
    # Taylor with |f_l''| <= 2/gamma: |f_l(l - d) - f_l(l)| <= |f_l'(l)| d + d^2/gamma, and f_p is
    # convex and increasing: 0 <= f_p(l) - f_p(l - d) <= f_p'(l) d. Both bounds are reached within
    # 0.1 % at a = 1 (the tendon then carries almost F0), so they get a 1.5x margin.
    tol_gain = f0 * (np.abs(force_length_slope(l_rig, THELEN)) * delta_max + delta_max**2 / THELEN_GAMMA)
    assert np.all(np.abs(gain - f0 * force_length(l_rig, THELEN)) <= 1.5 * tol_gain)
    tol_pas = f0 * passive_force_length_slope(l_rig, THELEN) * delta_max
    assert np.all(np.abs(passive - f0 * passive_force_length(l_rig, THELEN)) <= 1.5 * tol_pas + 1e-9)


def test_effective_activation_time_constants():
    p = OpenSimElbowPlant(accuracy=1e-10)
    p.set_activation([0.5, 0.5])
    # Thelen 2003: tau_act (0.5 + 1.5 a) rising, tau_deact / (0.5 + 1.5 a) falling (arithmetic, 1e-12)
    assert p.tau_act == pytest.approx([0.04 * 1.25] * 2, rel=1e-12)
    assert p.tau_deact == pytest.approx([0.04 / 1.25] * 2, rel=1e-12)
    # and they are OpenSim's: over 10 us, a moves by (e - a) dt / tau; the curvature of a(t) makes
    # the finite difference off by ~2e-4 relative, the 1e-10 integrator by far less: rel 1e-3
    a0 = p.activation.copy()
    dt = 1e-5
    p.step([1.0, 0.0], dt)
    rate = (p.activation - a0) / dt
    assert rate[0] == pytest.approx(0.5 / (0.04 * 1.25), rel=1e-3)
    assert rate[1] == pytest.approx(-0.5 / (0.04 / 1.25), rel=1e-3)


def test_external_torque_accelerates_by_tau_over_inertia():
    free, pushed = OpenSimElbowPlant(accuracy=1e-9), OpenSimElbowPlant(accuracy=1e-9)
    dt = 1e-4
    free.step([0.0, 0.0], dt)
    pushed.step([0.0, 0.0], dt, np.array([2.0]))
    dqd = pushed.qd[0] - free.qd[0]
    # 2 N m for 0.1 ms on I = 0.05396: 3.7e-3 rad/s. The relaxed muscles damp the extra motion
    # (Thelen's f_v is steep at a = 0.01): measured 7e-4 relative over 1 ms, 1e-5 over 0.1 ms;
    # rel 1e-3 checks sign, units and the actuator's gain with that margin
    assert dqd == pytest.approx(2.0 * dt / free.joint_inertia, rel=1e-3)


def test_task_tracks_in_both_planes(plane):
    res, wall = run_task(duration=1.0, dt=1e-3, wn=20.0, plane=plane)
    q = np.degrees(res.position[:, 0])
    assert res.time.size == 1001 and wall > 0.0
    # the requirement: final angle within 1 deg of 41 deg (measured: 41.00002)
    assert q[-1] == pytest.approx(41.0, abs=1.0)
    # limbctl's controller on OpenSim's body keeps within 0.2 deg of the reference throughout
    # (measured 0.074 deg horizontal, 0.081 deg vertical; the analytic elbow: 0.070 deg)
    assert np.max(np.abs(q - np.degrees(res.q_ref[:, 0]))) < 0.2
    # it starts at rest: holding activations balance the pose to the equilibrium solve (< 1e-3 rad/s
    # after the first 1 ms, against 0.3 rad/s at the move's first 30 ms)
    assert abs(res.qd[1, 0]) < 1e-3


def test_bad_inputs():
    with pytest.raises(LimbctlError, match="CurveSet.THELEN"):
        OpenSimElbowPlant(ElbowParams.table1(curves=CurveSet.DEGROOTE))
    with pytest.raises(LimbctlError, match="start angle"):
        OpenSimElbowPlant(q0=math.radians(170.0))
    p = OpenSimElbowPlant()
    with pytest.raises(LimbctlError, match="activation"):
        p.set_activation([0.5, 1.5])
    with pytest.raises(LimbctlError, match="excitation"):
        p.step([0.5], 1e-3)


def test_missing_opensim_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "opensim", None)  # `import opensim` now raises ImportError
    with pytest.raises(LimbctlError, match=r"pip install -e '\.\[bench\]'"):
        OpenSimElbowPlant()


# --- the bench's OpenSim peers: the law written directly against OpenSim (limbctl.peers.opensim_loops) ---

def _task():
    from limbctl.peers.mujoco_loops import Task

    return Task(math.radians(97.0), math.radians(41.0), 20.0, 1e-3, 1000)


def test_lean_loop_is_limbctls_law_on_the_same_model():
    from limbctl.peers import opensim_loops as ol

    # the vertical plane, so that the lean loop's own gravity torque is exercised
    lean, _ = ol.lean_python(ElbowParams.table1(GravityPlane.VERTICAL), _task(),
                             method=ol.OpenSimIntegrator.RUNGE_KUTTA_MERSON)
    res, _ = run_task(plane=GravityPlane.VERTICAL)
    # the same law, integrator and accuracy as limbctl's controller over the OpenSim plant: the
    # excitations agree to rounding (measured 4e-15) until the pulling muscle's choice, made on a
    # torque near 0 while the compliant tendon settles (~20 ms), amplifies a last-bit difference
    np.testing.assert_allclose(lean.ctrl[:20], res.excitation[:20], rtol=0, atol=1e-9)
    # after which both track: the trajectories stay within 0.1 deg (measured 0.004 deg)
    assert np.degrees(np.max(np.abs(lean.angle - res.position[:, 0]))) < 0.1
    assert lean.final_deg == pytest.approx(41.0, abs=1.0)


def test_lean_loop_tracks_and_the_floor_retraces_it():
    from limbctl.peers import opensim_loops as ol

    params, task = ElbowParams.table1(GravityPlane.HORIZONTAL), _task()
    lean, y0 = ol.lean_python(params, task)  # the bench's integrator (SemiExplicitEuler2) and accuracy (1e-5)
    # the requirement of a bench row: within 1 deg of 41 deg (measured 40.99999)
    assert lean.final_deg == pytest.approx(41.0, abs=1.0)

    def off(run):
        return np.degrees(np.abs(run.angle - lean.angle[::100]))

    # 1. the floor replays the lean run's controls on the same model from the same state: integrated
    #    tightly (Runge-Kutta-Merson at 1e-7: within 0.0011 deg of 1e-9, 1 us ramps included), it is the
    #    trajectory those held excitations give, and the lean run, which restarts the integrator every
    #    period and so integrates each 1 ms afresh at 1e-5, stays within its own integration error of it:
    #    measured 0.019-0.023 deg over 18 runs whose inputs differ in their last bits (see 2.)
    tight = ol.floor(params, task, y0, lean.ctrl, accuracy=1e-7, method=ol.OpenSimIntegrator.RUNGE_KUTTA_MERSON)
    assert np.max(off(tight)) < 0.05, off(tight)
    # and the check can fail: the controls one period late give another trajectory (0.31 deg at 0.1 s,
    # against the 0.05 above), checked over the first 100 ms only
    first = replace(task, n_steps=100)
    late = ol.floor(params, first, y0, np.vstack([lean.ctrl[:1], lean.ctrl[:99]]),
                    accuracy=1e-7, method=ol.OpenSimIntegrator.RUNGE_KUTTA_MERSON)
    assert np.degrees(abs(late.angle[1] - lean.angle[100])) > 0.2, late.angle

    # 2. the bench's floor: one integration at 1e-5 across the 1000 ramps, open loop, nothing correcting
    #    its error. That error is chaotic in the last bits of the input: an ulp of wn, or excitations
    #    perturbed by 1e-15, move its peak anywhere in 0.03-0.41 deg and the final angle in 0.004-0.052 deg
    #    (measured over 31 such runs). So the one run's peak is a sample, not a property: 0.11 deg on the
    #    2026-12-15 bench VM (an Intel Xeon), 0.22 deg on an AMD EPYC with the same OpenSim (both 4.6
    #    wheel builds), numpy, SciPy, Numba and MuJoCo (4.0.1 and 4.1.0) alike, where the lean run ends
    #    1e-7 deg from that VM's: inputs differing in their last bits. The bounds leave 1.5-2x on those
    #    spreads: they catch a replay that is not the run's (a wrong state or unapplied controls part by
    #    degrees) and leave the replay's fidelity to 1.
    flo = ol.floor(params, task, y0, lean.ctrl)  # the angle every 100 ms
    assert off(flo)[-1] < 0.1, off(flo)  # the final angle: the retrace the bench reports
    assert np.max(off(flo)) < 0.6, off(flo)
