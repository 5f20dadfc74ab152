"""The balance task of the ground law (``GroundParams.balance`` ``COM``, ``control/ground.py`` ``balance_targets``):
the centre of mass's rows in the allocation with the contact constraint, on the avatar standing (issue 19 item 4)."""

import mujoco
import numpy as np
import pytest

from limbctl.control.ground import (BAL_COM, BAL_ERR, BAL_VEL, BalanceTask, ContactConstraint, GroundParams, ResidualMode)
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.models import avatar

DT = 1e-3
COM = GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, balance=BalanceTask.COM)


@pytest.fixture(scope="module")
def plant():
    return avatar.muscled_plant(pelvis=avatar.PelvisJoint.FREE, timestep=DT)


def test_com_rows_are_newtons_law_and_the_error_the_reference_postures(plant):
    """Standing at q = 0, nudged by 40 N on the torso for 30 ms, then stepped period by period: (1) the planned
    centre-of-mass acceleration of the task's rows, ``sum_k u_k f_k / m`` over the stance edges' planned forces, is
    MuJoCo's (the change of ``subtree_linvel`` over the period / dt) to 0.01 m/s^2 (the plan is MuJoCo's soft
    contact at the period's start, the step's drift of the state its gap; measured 0.003 m/s^2 at most, of 0.094);
    (2) the task's horizontal error ``J_com (q* - q)`` is the reference posture's centre of mass minus the body's
    (``mj_comPos`` at the reference pose: the joints at 0, the root at its start pose) to first order: within
    1e-6 m (the second-order term of errors of ~1e-3 rad on a 1 m lever; measured 2.6e-9 m of errors up to 1 mm)."""
    plant.reset(np.zeros(plant.n_dof))
    m = plant.model
    mdl = plant.pairs_model()
    loop = MuscleLoop(mdl, LawParams(dt=DT), ground=COM)
    state = loop.start(d=plant.data)
    torso = m.body("torso").id
    push = np.zeros((30, m.nbody, 6))
    push[:, torso, 0] = 40.0
    loop.advance(state, np.zeros((30, 3, mdl.n_c)), xfrc=push)
    gw = state.ground_work
    root = loop.root
    q0 = np.array(state.root_hold[:7])
    rb = int(m.jnt_bodyid[root.joint])
    mass = float(m.body_subtreemass[rb])
    scratch = mujoco.MjData(m)  # the reference posture: the joints at 0, the root at its start pose
    scratch.qpos[:] = state.data.qpos
    scratch.qpos[root.qpos:root.qpos + 7] = q0
    scratch.qpos[mdl.qadr] = 0.0
    mujoco.mj_kinematics(m, scratch)
    mujoco.mj_comPos(m, scratch)
    c_ref = scratch.subtree_com[rb, :2].copy()
    planned, applied, err_fd, err_task = [], [], [], []
    for k in range(60):
        loop.advance(state, np.zeros((1, 3, mdl.n_c)))
        nk = int(gw.info[1])
        plan = gw.task_cols[:2, :nk] @ gw.force[:nk]  # u_k / m times the planned edge forces [N]
        v0 = gw.balance[BAL_VEL:BAL_VEL + 2].copy()
        e_task = gw.balance[BAL_ERR:BAL_ERR + 2].copy()
        c_now = gw.balance[BAL_COM:BAL_COM + 2].copy()  # at the period's start, as the task's error
        if k > 0:
            applied.append((v0 - v_prev) / DT)
            planned.append(plan_prev)
            err_fd.append(c_ref - c_now)
            err_task.append(e_task)
        v_prev, plan_prev = v0, plan
    planned, applied = np.array(planned), np.array(applied)
    assert np.abs(planned).max() > 0.05  # the nudge moves the centre of mass (m/s^2): the check can fail
    np.testing.assert_allclose(planned, applied, atol=0.01)
    err_fd, err_task = np.array(err_fd), np.array(err_task)
    assert np.abs(err_fd).max() > 5e-4  # m: an error to check (measured 1 mm)
    np.testing.assert_allclose(err_task, err_fd, atol=1e-6)
    assert mass > 70.0


def test_balance_task_needs_the_contact_constraint():
    """COM's rows are the stance contacts' forces: without SOFT it is refused in one line naming the parameter."""
    with pytest.raises(LimbctlError, match="balance=com needs contact_constraint=soft"):
        GroundParams(residuals=ResidualMode.OFF, balance=BalanceTask.COM)
    with pytest.raises(LimbctlError, match="com_frequency"):
        GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, com_frequency=0.0)
    with pytest.raises(LimbctlError, match="zmp_margin"):
        GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, zmp_margin=-0.01)


def test_cli_balance_task_needs_soft(tmp_path, capsys):
    """``animate --balance-task com`` without ``--contact-constraint soft``: exit 2, one line, nothing written."""
    from limbctl.cli import main

    out = tmp_path / "run"
    assert main(["animate", "--root", "physics", "--balance-task", "com", "--no-video", "--quiet",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--balance-task com needs --contact-constraint soft" in err and not out.exists()


def test_cli_balance_task_needs_the_ground(tmp_path, capsys):
    """``animate --balance-task`` on the welded avatar (no ``--root physics``): exit 2, one line, nothing written,
    as ``--contact-constraint`` there."""
    from limbctl.cli import main

    out = tmp_path / "run"
    assert main(["animate", "--balance-task", "none", "--no-video", "--quiet", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--balance-task applies to --root physics" in err and not out.exists()
