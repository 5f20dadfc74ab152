"""The balance task of the ground law (``GroundParams.balance_task`` ``COM``, ``control/balance_task.py``):
the centre of mass's rows in the allocation with the contact constraint, on the avatar standing (issue 19 item 4)."""

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from limbctl.control.balance_task import (BAL_ACC, BAL_ANGMOM, BAL_COM, BAL_ERR, BAL_HREF, BAL_SAT, BAL_VEL, BAL_ZMP,
                                          GIVE_HOLD, _held)
from limbctl.control.ground import BalanceTask, ContactConstraint, GroundParams, ResidualMode
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.models import avatar

DT = 1e-3
COM = GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, balance_task=BalanceTask.COM)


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
    with pytest.raises(LimbctlError, match="balance_task=com needs contact_constraint=soft"):
        GroundParams(residuals=ResidualMode.OFF, balance_task=BalanceTask.COM)
    with pytest.raises(LimbctlError, match="com_frequency"):
        GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, com_frequency=0.0)
    with pytest.raises(LimbctlError, match="zmp_margin"):
        GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, zmp_margin=-0.01)
    with pytest.raises(LimbctlError, match="zmp_soft"):
        GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, zmp_soft=-0.01)
    with pytest.raises(LimbctlError, match="zmp_soft.*needs balance_task=com"):  # a bound on no task: refused
        GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT, zmp_soft=0.01)


def test_soft_zmp_bound_is_the_clamp_smoothed():
    """``_held`` (its Python body: no compile): ``soft`` 0 is the hard clamp exactly; ``soft`` 1 cm on a 10 cm box
    leaves ``z`` itself inside the band's inner edges, stays inside the bound (short of it at the bound), is monotone,
    and its slope is continuous where the clamp's jumps 1 -> 0 (finite differences 1e-6 m apart on either side of the inner edge agree
    to 1e-4: ``tanh x = x - x^3/3``, the slope's change there is of order ``(h/s)^2`` = 1e-8). Broken by the hard
    clamp for ``soft`` > 0: the slope is 0 past the bound and the values reach it."""
    held = _held.py_func
    z = np.linspace(-0.2, 0.3, 2001)
    assert all(held(x, 0.0, 0.1, 0.0) == min(max(x, 0.0), 0.1) for x in z)
    q = np.array([held(x, 0.0, 0.1, 0.01) for x in z])
    inner = (z >= 0.01) & (z <= 0.09)
    assert np.array_equal(q[inner], z[inner])
    assert q.min() >= 0.0 and q.max() <= 0.1 and np.all(np.diff(q) >= 0.0)
    assert held(0.1, 0.0, 0.1, 0.01) < 0.099  # at the bound itself still inside it (0.09 + 0.01 tanh 1)
    h = 1e-6
    for e in (0.01, 0.09):
        left = (held(e, 0.0, 0.1, 0.01) - held(e - h, 0.0, 0.1, 0.01)) / h
        right = (held(e + h, 0.0, 0.1, 0.01) - held(e, 0.0, 0.1, 0.01)) / h
        assert abs(left - right) < 1e-4
    assert held(5.0, 0.05, 0.05, 0.01) == 0.05  # a box shrunk to its centre: the centre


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


def _start(plant, ground):
    plant.reset(np.zeros(plant.n_dof))
    mdl = plant.pairs_model()
    loop = MuscleLoop(mdl, LawParams(dt=DT), ground=ground)
    return mdl, loop, loop.start(d=plant.data)


def test_integral_hold_where_the_task_overrides_a_joint(plant):
    """``GIVE_HOLD``: standing, pushed 60 N on the torso for 40 ms, then period by period: a joint whose give
    ``|g|`` exceeded :data:`GIVE_HOLD` that period keeps its PID integral bit for bit, every other joint (none
    saturated standing) integrates its error ``z += (q* - q) dt`` (to 1e-12 rad s: the one addition's rounding).
    Both sets must occur (the push makes the task override the lower body; measured: 5-20 of 25 joints held per
    period). Broken by removing the hold (``hold = s`` only in ``pair_law.pair_ground_period``): the held joints'
    integrals change and the first check fails."""
    mdl, loop, state = _start(plant, COM)
    torso = plant.model.body("torso").id
    push = np.zeros((40, plant.model.nbody, 6))
    push[:, torso, 0] = 60.0
    loop.advance(state, np.zeros((40, 3, mdl.n_c)), xfrc=push)
    n_held = n_free = 0
    for _ in range(40):
        z0 = state.integral.copy()
        q0 = state.data.qpos[mdl.qadr].copy()
        res = loop.advance(state, np.zeros((1, 3, mdl.n_c)))
        held = np.abs(state.ground_work.joint_give) > GIVE_HOLD
        free = ~held & ~res.saturated[0].astype(bool)  # a saturated joint holds too (its muscles' box)
        np.testing.assert_array_equal(state.integral[held], z0[held])
        np.testing.assert_allclose(state.integral[free], z0[free] - q0[free] * DT, rtol=0, atol=1e-12)
        n_held += int(held.sum())
        n_free += int(free.sum())
    assert n_held > 0 and n_free > 0  # both branches ran: the check can fail


def test_zmp_clamp_holds_the_desired_zmp_in_the_support(plant):
    """The ZMP clamp of ``balance_targets``: with ``zmp_margin`` 0.2 m (wider than half the stance box, 10 x 26 cm)
    the box shrinks to its centre, so every period's desired ZMP is the centre of the stance contacts' box (to
    1e-4 m: the contact points move by the period's step before they are read here, ~1e-5 m standing) and flagged
    clamped, and the desired acceleration is the pendulum's of that ZMP, ``w^2 (c - p)`` with ``w^2 = g / z_c``
    (to 1e-6 m/s^2, exact but for the contact heights' same drift). Broken by skipping the clamp (``zmp0, zmp1`` left
    the PD's): the ZMP is the PD's, centimetres from the centre, and the first check fails."""
    gp = replace(COM, zmp_margin=0.2)
    mdl, loop, state = _start(plant, gp)
    loop.advance(state, np.zeros((20, 3, mdl.n_c)))
    g = float(np.linalg.norm(plant.model.opt.gravity))
    gw, d = state.ground_work, state.data
    for _ in range(5):
        loop.advance(state, np.zeros((1, 3, mdl.n_c)))
        bal = gw.balance
        pos = d.contact.pos[:d.ncon]
        centre = 0.5 * (pos[:, :2].min(axis=0) + pos[:, :2].max(axis=0))
        assert bal[BAL_SAT] == 1.0
        np.testing.assert_allclose(bal[BAL_ZMP:BAL_ZMP + 2], centre, rtol=0, atol=1e-4)
        z_c = bal[BAL_COM + 2] - pos[:, 2].mean()
        np.testing.assert_allclose(bal[BAL_ACC:BAL_ACC + 2], g / z_c * (bal[BAL_COM:BAL_COM + 2] - bal[BAL_ZMP:BAL_ZMP + 2]),
                                   rtol=1e-3, atol=1e-6)


def test_angular_momentum_rows_track_the_references_momentum(plant):
    """The angular-momentum rows' reference ``h_ref = A_G(q) q'*`` (Orin & Goswami 2013): standing, the right
    shoulder's reference swung at 1 rad/s (a ramp from the current angle), each period's ``h_ref`` is MuJoCo's
    ``subtree_angmom`` of the root at the period's start state with ``qvel`` set to the reference velocities (the
    joints' ``q'*``, the root's reference 0), to 1e-9 kg m^2/s (the same sums), and nonzero (the
    arm's swing, 0.024 kg m^2/s measured); the rows' target is ``h_ref' - k (h_G - h_ref)`` (``h_ref'`` the change over the
    period) to 1e-9. Broken by the damping toward zero (``h_ref = 0``): the first check fails by the swing's
    momentum."""
    mdl, loop, state = _start(plant, COM)
    m = plant.model
    j = list(mdl.joint_names).index("shoulder_abd_r")
    loop.advance(state, np.zeros((10, 3, mdl.n_c)))
    root = loop.root
    rb = int(m.jnt_bodyid[root.joint])
    scratch = mujoco.MjData(m)
    gw = state.ground_work
    k_h = COM.angmom_rate
    prev = None
    for k in range(8):
        ref = np.zeros((1, 3, mdl.n_c))
        ref[0, 0, j], ref[0, 1, j] = (k + 1) * DT, 1.0
        scratch.qpos[:] = state.data.qpos
        scratch.qvel[:] = 0.0
        scratch.qvel[mdl.dadr] = ref[0, 1]
        mujoco.mj_kinematics(m, scratch)
        mujoco.mj_comPos(m, scratch)
        mujoco.mj_comVel(m, scratch)
        mujoco.mj_subtreeVel(m, scratch)
        h_ref = scratch.subtree_angmom[rb].copy()
        loop.advance(state, ref)
        bal = gw.balance
        np.testing.assert_allclose(bal[BAL_HREF:BAL_HREF + 3], h_ref, rtol=0, atol=1e-9)
        assert np.linalg.norm(h_ref) > 0.01  # kg m^2/s: the swing has a momentum (measured 0.024), the check can fail
        if prev is not None:
            want = (h_ref - prev) / DT - k_h * (bal[BAL_ANGMOM:BAL_ANGMOM + 3] - h_ref)
            np.testing.assert_allclose(gw.task_target[2:5], want, rtol=1e-9, atol=1e-9)
        prev = h_ref
