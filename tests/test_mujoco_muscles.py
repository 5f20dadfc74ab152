"""MuJoCo's native muscles behind the per-joint plant interface (plants.joint_plant.JointPlant): conventions
and forces match MuJoCo's own; and the bench's MuJoCo peers."""

import math

import mujoco
import numpy as np
import pytest

from limbctl.control.controller import FeedbackLinearizingController, PIDGains, holding_activation
from limbctl.plants.limb import ElbowParams, GravityPlane
from limbctl.peers.mujoco_elbow import elbow_mjmodel, elbow_plant
from limbctl.simulation import simulate
from limbctl.reference.targets import SmoothStep


@pytest.mark.parametrize("q_deg", [30.0, 90.0, 130.0])
def test_conventions_and_forces_match_mujoco(q_deg):
    plant = elbow_plant(ElbowParams.table1(), math.radians(q_deg))
    # limbctl's sign convention: flexor +r, extensor -r (MuJoCo's moment is dl/dq = -r); exact: fixed tendons
    np.testing.assert_allclose(plant.moment_arms(), [0.03, -0.03], rtol=0, atol=1e-15)
    m, d = plant.model.mjmodel, plant.data
    d.act[:] = [0.3, 0.6]
    mujoco.mj_forward(m, d)
    # limbctl's force (>= 0, pulling) is minus MuJoCo's actuator force, from MuJoCo's own gain and bias functions
    np.testing.assert_allclose(plant.muscle_forces(), -d.actuator_force, rtol=1e-12, atol=1e-9)
    # and the joint torque is R F
    np.testing.assert_allclose(plant.moment_arm_matrix() @ plant.muscle_forces(), d.qfrc_actuator, rtol=1e-12,
                               atol=1e-9)


def test_inverse_dynamics_is_the_joint_inertia_and_gravity():
    plant = elbow_plant(ElbowParams.table1(GravityPlane.VERTICAL), math.radians(90))
    # 0.013 about the centre of mass + m l_c^2 = 0.05396 kg m^2; gravity -m g l_c sin q at 90 deg
    tau0 = plant.inverse_dynamics(np.zeros(1))[0]
    tau1 = plant.inverse_dynamics(np.ones(1))[0]
    assert tau1 - tau0 == pytest.approx(0.013 + 1.6 * 0.16**2, rel=1e-9)
    assert tau0 == pytest.approx(1.6 * 9.81 * 0.16, rel=1e-9)  # the torque needed to hold it


def test_controller_drives_mujoco_muscles():
    plant = elbow_plant(ElbowParams.table1(), math.radians(97))
    plant.set_activation(holding_activation(plant))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3)
    res = simulate(plant, ctl, SmoothStep(math.radians(97), math.radians(41), 20.0), 1.0, 1e-3)
    # MuJoCo's activation dynamics differ from ours (tau scaled by 0.5 + 1.5 a, Euler): tracking within 0.3 deg
    assert np.degrees(np.abs(res.position - res.q_ref)).max() < 0.3
    assert abs(np.degrees(res.position[-1, 0]) - 41.0) < 0.01


# --- the bench's MuJoCo peers: the law written directly against MuJoCo (limbctl.peers.mujoco_loops) ---

def _task_and_start(plane):
    from limbctl.peers.mujoco_loops import Task

    plant = elbow_plant(ElbowParams.table1(plane), math.radians(97), 1e-3)
    m = elbow_mjmodel(ElbowParams.table1(plane), 1e-3)  # the peers drive MuJoCo's own model, not limbctl's
    return plant, m, Task(math.radians(97), math.radians(41), 20.0, 1e-3, 1000), holding_activation(plant)


def test_lean_loop_is_limbctls_law_and_tracks(plane):
    from limbctl.peers import mujoco_loops as ml

    plant, m, task, a0 = _task_and_start(plane)
    lean = ml.lean_python(m, task, a0)
    # the requirement of a bench row: within 1 deg of 41 deg (measured 40.99996 horizontal)
    assert lean.final_deg == pytest.approx(41.0, abs=1.0)
    # it is the same law as limbctl's controller over the same muscles, written in scalars: the
    # trajectories agree to rounding (measured 0 rad; 1e-9 rad leaves room for exp's last bit, fed back)
    plant.set_activation(a0)
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3)
    res = simulate(plant, ctl, SmoothStep(math.radians(97), math.radians(41), 20.0), 1.0, 1e-3)
    np.testing.assert_allclose(lean.angle, res.position[:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(lean.ctrl, res.excitation[:-1], rtol=0, atol=1e-9)


def test_compiled_loop_and_floors_retrace_the_lean_run():
    from limbctl.peers import mujoco_loops as ml

    _, m, task, a0 = _task_and_start(GravityPlane.HORIZONTAL)
    lean = ml.lean_python(m, task, a0)
    comp = ml.compiled(m, task, a0)
    # the compiled loop is the lean one statement for statement, with MuJoCo's own muscle functions
    # called by symbol: agreement to rounding (measured 2e-16 rad, excitations 3e-14)
    np.testing.assert_allclose(comp.angle, lean.angle, rtol=0, atol=1e-9)
    np.testing.assert_allclose(comp.ctrl, lean.ctrl, rtol=0, atol=1e-9)
    floors = ml.floor(m, task, a0, lean.ctrl)
    assert set(floors) == {ml.FloorMethod.MJ_STEP, ml.FloorMethod.ROLLOUT, ml.FloorMethod.COMPILED}
    for name, run in floors.items():
        # mj_step is mj_step1 then mj_step2 for the Euler integrator: every replay is the same
        # arithmetic on the same state: the whole trajectory is equal to the last bit (measured 0 rad)
        np.testing.assert_allclose(run.angle, lean.angle, rtol=0, atol=1e-12, err_msg=name)
    # and the check can fail: the run's controls one period late give another trajectory (> 1e-4 rad)
    late = ml.floor(m, task, a0, np.vstack([lean.ctrl[:1], lean.ctrl[:-1]]))
    for name, run in late.items():
        assert np.max(np.abs(run.angle - lean.angle)) > 1e-4, name
