"""A body on the ground (limbctl.control.ground): the free root on SO(3), MuJoCo's contact rows read in
compiled code, and the one law standing MyoSuite's legs on the floor."""

import mujoco
import numpy as np
import pytest

from limbctl.control import ground as g
from limbctl.control.ground import GroundParams, ResidualMode
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel
from limbctl.plants.mujoco_terms import dependent_curvature


def test_quat_sub_is_mujocos():
    rng = np.random.default_rng(3)
    for _ in range(20):
        qa, qb = rng.normal(size=(2, 4))
        qa /= np.linalg.norm(qa)
        qb /= np.linalg.norm(qb)
        want = np.zeros(3)
        mujoco.mju_subQuat(want, qa, qb)
        got = np.zeros(3)
        g.quat_sub(qa, qb, got)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)  # the same formula, rounding only


def test_free_joint_angular_velocity_is_in_the_body_frame():
    """The frame the root's rotation error is taken in: MuJoCo integrates a free joint's qvel[3:6] as a
    body-frame rotation, q' = q exp(w h), so mju_subQuat(q', q) / h = w."""
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body>'
                                       '</worldbody></mujoco>')
    q = np.array([0, 0, 0, 0.9, 0.1, -0.3, 0.2])
    q[3:] /= np.linalg.norm(q[3:])
    w = np.array([0.3, -0.2, 0.5])
    q1 = q.copy()
    mujoco.mj_integratePos(m, q1, np.r_[0, 0, 0, w], 0.1)
    e = np.zeros(3)
    g.quat_sub(q1[3:], q[3:], e)
    np.testing.assert_allclose(e / 0.1, w, rtol=0, atol=1e-12)  # exact for a constant rate, rounding only


def test_relative_rotation_carries_a_vector_between_frames():
    rng = np.random.default_rng(4)
    q, qr = rng.normal(size=(2, 4))
    q /= np.linalg.norm(q)
    qr /= np.linalg.norm(qr)
    v = rng.normal(size=3)
    R, Rr = np.zeros(9), np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    mujoco.mju_quat2Mat(Rr, qr)
    out = np.zeros(3)
    g.quat_rel_rotate(q, qr, v, out)
    np.testing.assert_allclose(out, R.reshape(3, 3).T @ Rr.reshape(3, 3) @ v, rtol=0, atol=1e-13)  # rounding


def standing_legs():
    """MyoSuite's legs at qpos0 lowered onto the floor to where MuJoCo's soft contacts carry its weight
    at rest (:func:`limbctl.plants.floor.rest_on_floor`: bisection on the root height for the total
    vertical contact force of ``mj_forward`` at rest to equal m g)."""
    from limbctl.plants.floor import rest_on_floor

    m = load_mjmodel("myo:legs")
    return m, rest_on_floor(m)


@pytest.mark.parametrize("sparse", [False, True])
def test_contact_columns_are_the_projected_contact_jacobian(sparse):
    m, d = standing_legs()
    if sparse:
        m.opt.jacobian = int(mujoco.mjtJacobian.mjJAC_SPARSE)
        mujoco.mj_forward(m, d)
    assert bool(mujoco.mj_isSparse(m)) == sparse
    mdl = MuJoCoModel.from_mjmodel(m)
    root = g.find_root(m)
    assert root is not None and root.name == "root"
    dc = g.extended_dof_ctl(mdl.dof_ctl, root.dof, mdl.n_c)
    nr = mdl.n_c + 6
    slope, curv = np.zeros(m.nv), np.zeros(m.nv)
    dependent_curvature(d.qpos, mdl.dep_master, mdl.dep_master_qpos, mdl.dep_master_qpos0, mdl.dep_poly, slope, curv)
    rows, J = np.zeros(128, np.int64), np.zeros((nr, 128))
    n = g.contact_columns(d._address, g.efc_layout(), sparse, dc, mdl.dep_master, slope, nr, rows, J)
    contact = np.nonzero(np.isin(d.efc_type, [g.CONTACT_PYRAMIDAL, g.CONTACT_FRICTIONLESS]))[0]
    assert n == contact.size == 4 * d.ncon  # condim 3, pyramidal: 4 edges per contact
    np.testing.assert_array_equal(rows[:n], contact)
    Jd = np.zeros((d.nefc, m.nv))
    if sparse:
        mujoco.mju_sparse2dense(Jd, d.efc_J, d.efc_J_rownnz, d.efc_J_rowadr, d.efc_J_colind)
    else:
        Jd[:] = d.efc_J.reshape(d.nefc, m.nv)
    T = np.zeros((m.nv, nr))
    for dof in range(m.nv):
        if dc[dof] >= 0:
            T[dof, dc[dof]] = 1.0
        elif mdl.dep_master[dof] >= 0:
            T[dof, mdl.dep_master[dof]] = slope[dof]
    np.testing.assert_allclose(J[:, :n], (Jd[contact] @ T).T, rtol=0, atol=1e-12)  # sums of a few products


def test_ground_refuses_a_model_without_a_free_root():
    m = load_mjmodel("myo:elbow_1dof6muscles")
    with pytest.raises(LimbctlError, match="no free root"):
        MuscleLoop(MuJoCoModel.from_mjmodel(m), LawParams(), ground=GroundParams())


def test_ground_params_checked():
    with pytest.raises(LimbctlError, match="residuals"):
        GroundParams(residuals="on")
    with pytest.raises(LimbctlError, match="fall_drop"):
        GroundParams(fall_drop=0.0)


def _stand(mode, n, compiled=True, qfrc=None):
    m, d = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=mode))
    state = loop.start(d=d)
    ref = np.zeros((n, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    return m, loop, state, loop.advance(state, ref, compiled=compiled, qfrc=qfrc)


def test_standing_with_residuals_carries_body_weight():
    """At rest on both feet, PID at rest (no error, no velocity), the law's contact forces carry m g:
    the root's vertical row of M v + c - passive is m g (v = 0), the muscles move no root DOF, and a
    residual costs 1/N^2, so it is ~0. Over the next periods MuJoCo's contacts carry the weight on
    average (the root does not fall: its mean acceleration is ~0)."""
    m, loop, state, res = _stand(ResidualMode.ON, 50)
    bw = mujoco.mj_getTotalmass(m) * 9.81
    np.testing.assert_allclose(res.contact_force[0, 2], bw, rtol=1e-6)  # the solver's tolerance, and mN of residual
    # a residual of 1 N costs as much as a muscle at full activation: it takes only mN (traded against effort)
    assert np.abs(res.contact_force[0, :2]).max() < 0.01 * 9.81
    assert np.abs(res.root_wrench[0]).max() < 0.01
    assert state.fell is None
    # MuJoCo's soft contacts settle by ~1 mm in the first periods; 10 %: that transient over 0.1 s
    assert abs(res.contact_force_applied[:-1, 2].mean() - bw) < 0.10 * bw


def test_ground_compiled_equals_python_twin():
    _, _, _, a = _stand(ResidualMode.ON, 8, compiled=True)
    _, _, _, b = _stand(ResidualMode.ON, 8, compiled=False)
    for name in ("position", "qd", "excitation", "activation", "status", "root_q", "contact_force",
                 "contact_force_applied", "contact_gap", "root_wrench", "contact_rows"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)  # the same arithmetic


@pytest.mark.slow
def test_standing_without_residuals_holds_a_second():
    """Residuals off: nothing but MuJoCo's contacts moves the root, and the body stands 1 s without a
    fall. Its root settles into the soft contacts (~1.5 mm; 5 mm bound), so over the second its mean
    acceleration is ~0 and the contacts MuJoCo applied carry m g on average (1 %: the settling)."""
    m, loop, state, res = _stand(ResidualMode.OFF, 500)
    bw = mujoco.mj_getTotalmass(m) * 9.81
    assert state.fell is None and len(res) == 500
    assert res.root_q[0, 2] - res.root_q[:, 2].min() < 0.005
    assert abs(res.contact_force_applied[:-1, 2].mean() - bw) < 0.01 * bw


@pytest.mark.slow
def test_push_while_standing_without_residuals_recovers():
    """Residuals off, a 150 N push on the pelvis for 0.1 s (15 N s, 0.2 m/s of the body's 75 kg) from
    t = 0.2 s: the body does not fall within 1.5 s, and its joints come back toward the pose (the last
    0.1 s's largest error is below 60 % of the largest after the push; measured 3.5 deg against 7.9)."""
    m, d = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.OFF))
    state = loop.start(d=d)
    n = 750
    ref = np.zeros((n, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    xf = np.zeros((n, m.nbody, 6))
    xf[100:150, m.body("pelvis").id, 0] = 150.0
    res = loop.advance(state, ref, xfrc=xf)
    assert state.fell is None and len(res) == n
    err = np.degrees(np.abs(res.position - ref[:, 0]).max(axis=1))
    assert err[-50:].max() < 0.6 * err[100:].max()
    assert np.abs(res.root_wrench[100:150, :3]).max() > 10.0  # N: the push's root wrench is reported unmet


@pytest.mark.parametrize("mode", [ResidualMode.ON, ResidualMode.OFF])
def test_ground_control_in_the_callers_step_loop_equals_advance(mode):
    """loop.control + the caller's mj_step gives advance's trajectory bit for bit (one timestep per
    period): the contact forces MuJoCo applied are read back from the caller's step, and with residuals
    on the loop writes the residual on the root's qfrc_applied itself."""
    n = 12
    _, _, _, a = _stand(mode, n)
    m, d = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=mode))
    state = loop.start(d=d)
    row = np.zeros((3, mdl.n_c))
    row[0] = d.qpos[mdl.controlled_qpos]
    for k in range(n):
        np.testing.assert_array_equal(d.qpos[mdl.controlled_qpos], a.position[k])  # the same arithmetic
        np.testing.assert_array_equal(d.qpos[:7], a.root_q[k])
        d.ctrl[:] = loop.control(state, row)
        np.testing.assert_array_equal(d.ctrl, a.excitation[k])
        mujoco.mj_step(m, d, nstep=loop.n_sub)


def test_the_ground_law_is_the_hanging_laws_compiled_kernel():
    """One compiled run_periods for a body hanging and on the ground (the ground's arguments have the
    hanging law's types): `limbctl precompile` (the law on a hanging pair) compiles the ground's too. And
    `loop.control` and the Python-stepped path call that same kernel (one period; before, `control_period`,
    a second kernel inlining the whole law, compiled inside the tests)."""
    from limbctl.control import law

    m, d = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams())
    state = loop.start(d=d)
    ref = np.zeros((2, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    loop.advance(state, ref)
    before = set(law.run_periods.signatures)
    _stand(ResidualMode.ON, 2)
    loop.control(state, ref[0])
    loop.advance(state, ref, compiled=False)
    m2, d2 = standing_legs()
    ground = MuscleLoop(MuJoCoModel.from_mjmodel(m2), LawParams(), ground=GroundParams())
    gs = ground.start(d=d2)
    ground.control(gs, ref[0])
    ground.advance(gs, ref, compiled=False)
    ground.advance(gs, ref[:1])  # a chunk of one row: its root rows writable too, as control's
    assert set(law.run_periods.signatures) == before
    assert len(before) == 1  # whatever ran before in this process (control's root row was read-only at first)


def test_a_fall_ends_the_run_with_its_time():
    """Residuals off, the standing pose 0.3 m above the floor: nothing holds the root, it falls freely
    (its acceleration gives way to gravity; the joints are held), and the fall (the root 0.25 m below its
    reference, GroundParams.fall_drop) is reported at sqrt(2 * 0.25 / g) = 0.2258 s, before the feet land
    (0.247 s), within 2 periods (the check runs once per 2 ms period)."""
    m, d = standing_legs()
    d.qpos[2] += 0.3
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.OFF))
    state = loop.start(d=d)
    ref = np.zeros((250, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    res = loop.advance(state, ref)
    t_fall = np.sqrt(2 * 0.25 / 9.81)
    assert state.fell is not None and abs(state.fell - t_fall) <= 2 * loop.dt
    assert res.fell == state.fell and len(res) == round(state.fell / loop.dt)
    assert res.contact_rows[0] == 0
    with pytest.raises(LimbctlError, match="fallen"):
        loop.advance(state, ref[:1])


def test_reserve_torques_give_what_weak_muscles_cannot():
    """Muscles at 2 % of their strength cannot hold the standing pose: without reserves the torque is out
    of reach in every period; with reserve torques on each joint (1 N m optimal) the torque is met and the
    reserves, applied and recorded, carry the rest. The compiled path equals the Python twin."""
    def run(reserve, compiled=True):
        m, d = standing_legs()
        m.actuator_gainprm[:, 2] *= 0.02
        mdl = MuJoCoModel.from_mjmodel(m)
        loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.ON, reserve_torque=reserve))
        state = loop.start(d=d)
        ref = np.zeros((5, 3, mdl.n_c))
        ref[:, 0] = d.qpos[mdl.controlled_qpos]
        return loop.advance(state, ref, compiled=compiled)

    weak = run(0.0)
    assert weak.reserve is None and np.all(weak.status == 1)
    a, b = run(1.0), run(1.0, compiled=False)
    assert np.all(a.status == 0) and np.abs(a.reserve).max() > 1.0  # N m: what the weak muscles miss
    for name in ("position", "excitation", "reserve", "root_q", "contact_force_applied"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)  # the same arithmetic


def test_two_states_on_one_ground_loop_do_not_share_the_contact_warm_start():
    """Each state owns its contact allocation's warm start and last period's forces (issue 18, item 3): two
    states advanced in turn on one loop give, bit for bit, what each gives on a loop of its own."""
    n = 6
    _, _, _, alone = _stand(ResidualMode.ON, 2 * n)
    m, d1 = standing_legs()
    _, d2 = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.ON))
    s1, s2 = loop.start(d=d1), loop.start(d=d2)
    assert s1.ground_work.work is not s2.ground_work.work
    ref = np.zeros((n, 3, mdl.n_c))
    ref[:, 0] = d1.qpos[mdl.controlled_qpos]
    parts = {1: [], 2: []}
    for _ in range(2):
        parts[1].append(loop.advance(s1, ref))
        parts[2].append(loop.advance(s2, ref))
    for i in (1, 2):
        for name in ("position", "excitation", "contact_force", "root_wrench"):
            got = np.concatenate([getattr(c, name) for c in parts[i]])
            np.testing.assert_array_equal(got, getattr(alone, name), err_msg=f"state {i}: {name}")  # same arithmetic


def test_contact_prediction_is_mujocos_force_at_its_acceleration():
    """Oracle: at MuJoCo's own ``qacc`` the prediction ``max(0, D (aref - J a))`` per pyramid edge is the
    ``efc_force`` MuJoCo's Newton solver returns, at rest and with a push on the root that changes the
    contacts' load."""
    m, d = standing_legs()
    J = np.zeros((d.nefc, m.nv))
    mujoco.mju_sparse2dense(J, d.efc_J, d.efc_J_rownnz, d.efc_J_rowadr, d.efc_J_colind) if mujoco.mj_isSparse(m) \
        else J.__setitem__(slice(None), d.efc_J.reshape(d.nefc, m.nv))
    for push in (0.0, 300.0):
        d.qfrc_applied[:] = 0.0
        d.qfrc_applied[2] = -push  # down on the root: the feet carry more
        mujoco.mj_forward(m, d)
        contact = np.nonzero(np.isin(d.efc_type, [g.CONTACT_PYRAMIDAL, g.CONTACT_FRICTIONLESS]))[0]
        nk = contact.size
        f = np.zeros(nk)
        g.contact_prediction(d._address, g.efc_layout(), contact.astype(np.int64), np.ascontiguousarray(J[contact].T),
                             nk, d.qacc.copy(), m.nv, np.zeros(6), False, f)
        # the solver's tolerance (1e-8 relative on the cost) leaves ~1e-6 of the edge forces (up to ~100 N)
        np.testing.assert_allclose(f, d.efc_force[contact], rtol=0, atol=1e-4)
        assert f.sum() > 100.0
    with pytest.raises(LimbctlError, match="contact_target"):
        GroundParams(contact_target="predicted")


def test_efc_layout_is_mujocos_declared_struct_on_any_state():
    """The offsets come from MuJoCo's own declaration of mjData (mujoco.introspect), not from a search:
    on the standing legs (84 constraint rows, a model other than the probe) every pointer and size read
    at them is what the bindings give, including efc_force beside iefc_force (the same address when
    there is one island, which a search by pointer value could not tell apart). No module state."""
    import ctypes

    m, d = standing_legs()
    mujoco.mj_step(m, d)
    lay = g.efc_layout()
    assert lay == g.efc_layout() and not hasattr(g, "_LAYOUT")
    base = d._address
    for name in ("nefc", "nJ"):
        assert ctypes.c_int32.from_address(base + getattr(lay, name)).value == getattr(d, name)
    pointers = g.EfcLayout._fields[2:g._DATA_FIELDS - 1]  # the arrays; then mjContact's pointer, size, pos offset
    for name in pointers:
        assert ctypes.c_uint64.from_address(base + getattr(lay, name)).value == getattr(d, name).ctypes.data, name
    assert g.EfcLayout._fields[g._DATA_FIELDS - 1:] == ("contact", "contact_size", "contact_pos", "contact_geom",
                                                         "time")
    adr = ctypes.c_uint64.from_address(base + lay.contact).value
    assert d.ncon >= 2
    for k in (0, d.ncon - 1):  # each contact's pos and geoms read at the layout's stride and offsets, the bindings'
        pos = (ctypes.c_double * 3).from_address(adr + k * lay.contact_size + lay.contact_pos)
        np.testing.assert_array_equal(np.array(pos[:]), d.contact.pos[k])
        geom = (ctypes.c_int32 * 2).from_address(adr + k * lay.contact_size + lay.contact_geom)
        np.testing.assert_array_equal(np.array(geom[:]), d.contact.geom[k])
    assert ctypes.c_double.from_address(base + lay.time).value == d.time > 0
    from mujoco.introspect import structs

    cls = g._c_struct("mjData", structs.STRUCTS, {})
    assert lay.efc_force == cls.efc_force.offset != cls.iefc_force.offset
    np.testing.assert_array_equal(g.efc_force_view(d._address, lay), d.efc_force)  # read in compiled code


def test_reserve_torques_by_joint_name_are_checked():
    """``reserve_torques`` maps controlled joint names to optimal torques [N m], >= 0; a mapping is stored as
    sorted pairs; a name the model does not control is refused when the law is built, naming the allowed."""
    p = GroundParams(reserve_torques={"b": 2.0, "a": 1.0})
    assert p.reserve_torques == (("a", 1.0), ("b", 2.0))
    np.testing.assert_array_equal(g.reserve_optimal(GroundParams(reserve_torque=0.5, reserve_torques={"b": 3.0}),
                                                    ["a", "b", "c"]), [0.5, 3.0, 0.5])
    for bad in ({"a": -1.0}, {"a": float("nan")}, (("a",),), "a"):
        with pytest.raises(LimbctlError, match="reserve_torques"):
            GroundParams(reserve_torques=bad)
    with pytest.raises(LimbctlError, match="residual_force_vertical"):
        GroundParams(residual_force_vertical=0.0)
    with pytest.raises(LimbctlError, match="'nope' is not a controlled joint"):
        g.reserve_optimal(GroundParams(reserve_torques={"nope": 1.0}), ["a", "b"])


def test_cmc_actuator_set_maps_onto_myo_legs_by_name():
    """``ActuatorSet.CMC`` is gait2392_CMC_Actuators.xml on MyoSuite's legs (the same coordinate names): the
    reserves 1 N m on every hip/knee/ankle/subtalar coordinate and 100 N m on each mtp, all 14 joints mapped;
    the residual 200 N along gravity (MuJoCo's z, OpenSim's FY), 100 N on the horizontal axes, 80 N m."""
    pytest.importorskip("myo_sim")
    m, _ = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    p = g.with_actuators(GroundParams(), g.ActuatorSet.CMC, mdl.controlled_names)
    t = g.reserve_optimal(p, mdl.controlled_names)
    want = [100.0 if n.startswith("mtp") else 1.0 for n in mdl.controlled_names]
    assert len(mdl.controlled_names) == 14 and t.tolist() == want
    np.testing.assert_array_equal(g.residual_optimal(p, m), [100.0, 100.0, 200.0, 80.0, 80.0, 80.0])
    assert g.with_actuators(GroundParams(), g.ActuatorSet.NONE, mdl.controlled_names) == GroundParams()


def test_a_joint_without_a_reserve_gets_none():
    """Per-joint reserves: with a reserve on one knee only (the others 0 N m), weak muscles leave every other
    joint's torque short, and the recorded reserve is exactly 0 there and the knee's nonzero; the knee's
    reserve is applied (the compiled path equals the Python twin to the bit)."""
    def run(compiled=True):
        m, d = standing_legs()
        m.actuator_gainprm[:, 2] *= 0.02
        mdl = MuJoCoModel.from_mjmodel(m)
        only = {n: (1.0 if n == "knee_angle_r" else 0.0) for n in mdl.controlled_names}
        loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.ON, reserve_torques=only))
        state = loop.start(d=d)
        ref = np.zeros((5, 3, mdl.n_c))
        ref[:, 0] = d.qpos[mdl.controlled_qpos]
        return mdl, loop.advance(state, ref, compiled=compiled)

    mdl, a = run()
    _, b = run(compiled=False)
    knee = mdl.controlled_names.index("knee_angle_r")
    others = np.delete(a.reserve, knee, axis=1)
    assert np.all(others == 0.0) and np.abs(a.reserve[:, knee]).max() > 0.1  # N m: the weak knee's shortfall
    for name in ("position", "excitation", "reserve"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


def test_root_mass_columns_read_from_sparse_M_are_mj_mulM_of_unit_vectors():
    """``root_mass_index`` finds, in MuJoCo 4's sparse lower triangle ``MjData.M``, every entry of the free
    root's six columns of the mass matrix: the columns it reads are bit for bit ``mj_mulM`` of each unit
    root acceleration (what ``root_mass_columns`` computed before), on a state with the body bent."""
    m, d = standing_legs()
    d.qpos[7:] += 0.1 * np.sin(np.arange(m.nq - 7))  # every joint off zero: no entry zero by symmetry
    mujoco.mj_step1(m, d)
    root = g.find_root(m)
    idx = g.root_mass_index(m, root.dof)
    assert idx.shape == (m.nv, 6) and np.all(idx >= 0)  # one tree: every DOF couples to the root
    e, out = np.zeros(m.nv), np.zeros(m.nv)
    for i in range(6):
        e[:] = 0.0
        e[root.dof + i] = 1.0
        mujoco.mj_mulM(m, d, out, e)
        np.testing.assert_array_equal(d.M[idx[:, i]], out)  # exact: mj_mulM's one nonzero product is the entry
    assert g.ground_consts(GroundParams(residuals=ResidualMode.OFF), m, period=m.opt.timestep).mass_size == d.M.shape[0]


_TWO_TREES_XML = """<mujoco><worldbody>
<body name="a"><freejoint/><geom size=".1" mass="2"/>
  <body pos="0 0 -.3"><joint type="hinge" axis="0 1 0"/><geom size=".05" mass="1"/>
    <body pos="0 0 -.3"><joint type="hinge" axis="1 0 0"/><geom size=".05" mass=".5"/></body></body></body>
<body name="b" pos="1 0 0"><joint type="slide" axis="0 0 1"/><geom size=".1" mass="3"/></body>
</worldbody></mujoco>"""


def test_mass_index_reads_the_full_mass_matrix():
    """ground.mass_index: each entry of the dense mass matrix (mj_fullM) is MjData.M at its index, a
    structural zero at -1 (exact: the same numbers, read in another order), on a body with a free root."""
    m = mujoco.MjModel.from_xml_string(_TWO_TREES_XML)
    d = mujoco.MjData(m)
    d.qpos[:] = np.random.default_rng(3).uniform(-0.3, 0.3, m.nq)
    d.qpos[3:7] = [0.9, 0.1, -0.3, 0.3] / np.linalg.norm([0.9, 0.1, -0.3, 0.3])
    mujoco.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, full)
    idx = g.mass_index(m)
    got = np.where(idx >= 0, d.M[np.maximum(idx, 0)], 0.0)
    np.testing.assert_array_equal(got, full)
    assert (idx < 0).any()  # the two trees' cross terms are structural zeros


def test_solver_reads_the_muscle_columns_at_their_moment_arms_rows_only():
    """The ground QP's solver (qp.solve_pattern) reads each muscle's column only at the rows MuJoCo's sparse
    moment arms give it (mujoco_terms.moment_arms_at_rows, filled by the law each period): standing with residuals off
    (the root's six dense columns as a block), the column sparsity the solver left in its work is exactly the
    dense scan's of the period's A (every nonzero, in row order, the same values), and each muscle's candidate
    rows are ascending, without repeats, and hold all of its column's nonzeros."""
    from limbctl.control import qp

    mj, _, state, res = _stand(ResidualMode.OFF, 10)
    assert state.fell is None and np.all(res.status == 0)
    GW = state.ground_work
    nu = mj.nu
    nr = GW.pat_rows.shape[1]
    nk = int(GW.info[g.INFO_TAKEN])
    m = nu + nk + 6
    A = GW.Ab[:nr * m].reshape((nr, m))
    offs = qp._offsets.py_func(nr, m)
    cnt = GW.work[offs[18]:offs[18] + m].view(np.int64)
    idx = GW.work[offs[20]:offs[20] + m * nr].view(np.int64).reshape((m, nr))
    o_val = qp._val_offset.py_func(nr, m)
    val = GW.work[o_val:o_val + m * nr].reshape((m, nr))
    for j in range(m):
        rows = np.flatnonzero(A[:, j])
        assert cnt[j] == rows.size, j
        np.testing.assert_array_equal(idx[j, :cnt[j]], rows, err_msg=str(j))
        np.testing.assert_array_equal(val[j, :cnt[j]], A[rows, j], err_msg=str(j))  # copies: no tolerance
        if j < nu:
            cand = GW.pat_rows[j, :GW.pat_cnt[j]]
            assert GW.pat_cnt[j] >= 1 and np.all(np.diff(cand) > 0), j
            assert set(rows.tolist()) <= set(cand.tolist()), j
    assert sum(cnt[:nu]) > 0.9 * GW.pat_cnt[:nu].sum()  # the candidates are the nonzeros, not every row
    # the last Newton step's Hessian (the root's six columns summed by rows, the others by their nonzeros) is
    # A_F W_F^-1 A_F^T over the free set it was summed over (kept after it in the work, qp._hc_offset)
    assert GW.work[1] >= 1  # the last solve took a Newton step: its Hessian is this period's
    o_hc = o_val + m * nr + m + 3 * m
    Hc = GW.work[o_hc:o_hc + nr * nr].reshape((nr, nr))
    free = GW.work[o_hc + nr * nr:o_hc + nr * nr + m] != 0.0
    assert free[nu + nk:nu + nk + 6].all()  # the root's unknowns are free (its box is wide)
    AF = A[:, free]
    ref = np.tril(AF @ (AF / GW.wb[:m][free]).T)
    # rounding only: the updates of later steps add and take out columns (a few ulps of the largest entry)
    np.testing.assert_allclose(np.tril(Hc), ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def test_the_muscle_rows_written_at_their_moment_arms_rows_are_the_dense_product():
    """law_period writes the moment arms R, A = R G and b = tau - R F_p at each muscle's moment-arm rows only
    (mujoco_terms.moment_arms_at_rows), and ground_allocation copies A into the QP's matrix at
    those rows: standing with residuals off, the period's QP matrix (its muscle block) and b equal, to the bit,
    the dense R (every DOF's moment arm summed as controlled_terms sums it) times G, and tau minus the dense
    row sums in column order, written out here from MuJoCo's sparse moment arms at the period's state."""
    m, d = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.OFF))
    state = loop.start(d=d)
    ref = np.zeros((10, 3, mdl.n_c))
    ref[:, 0] = d.qpos[mdl.controlled_qpos]
    loop.advance(state, ref[:9])
    d0 = mujoco.MjData(m)
    mujoco.mj_copyData(d0, m, d)  # the last period's state (mj_step1 has run: its moment arms)
    res = loop.advance(state, ref[9:])
    assert state.fell is None and res.status[-1] == 0
    W, GW = loop._work.arrays, state.ground_work
    dof_ctl, dep, slope = loop._MD.dof_ctl, loop._MD.dep_master, W.slope
    nr, nu = W.moment_arm.shape
    R = np.zeros((nr, nu))
    for j in range(nu):  # controlled_terms' dense moment arms, in its order
        for k in range(d0.moment_rowadr[j], d0.moment_rowadr[j] + d0.moment_rownnz[j]):
            dof = d0.moment_colind[k]
            if dof_ctl[dof] >= 0:
                R[dof_ctl[dof], j] -= d0.actuator_moment[k]
            elif dep[dof] >= 0:
                R[dep[dof], j] -= slope[dof] * d0.actuator_moment[k]
    assert np.count_nonzero(R) > 2 * nu and np.any(dep >= 0)  # several rows a muscle, couplings among them
    b = W.tau.copy()
    for c in range(nr):
        for j in range(nu):  # the dense loop's order: column after column
            b[c] -= R[c, j] * W.passive[j]
    nk = int(GW.info[g.INFO_TAKEN])
    Ag = GW.Ab[:nr * (nu + nk + 6)].reshape((nr, nu + nk + 6))
    np.testing.assert_array_equal(Ag[:, :nu], R * W.gain)  # the same products: no tolerance
    np.testing.assert_array_equal(W.alloc_rhs, b)  # the same sums in the same order
    for j in range(nu):  # and the law's R at each muscle's rows is the dense one's (the rest is not written)
        rows = GW.pat_rows[j, :GW.pat_cnt[j]]
        np.testing.assert_array_equal(W.moment_arm[rows, j], R[rows, j], err_msg=str(j))


@pytest.mark.parametrize("constraint", [g.ContactConstraint.NONE, g.ContactConstraint.SOFT])
def test_a_foot_the_reference_lifts_gives_the_plan_no_contact_edge(constraint):
    """StanceSource.REFERENCE (g.planned_stance): standing on both feet, a plan that lifts the left foot takes its
    contact edges out of the allocation (NONE: bound to 0; SOFT: out of the stance, force 0) and keeps the right
    foot's, which then carries the load alone; with the plan's flags all 1 (both planted) the left foot's edges carry
    load as with MuJoCo's own stance. One period, the law's compiled kernel of the other standing tests."""
    from limbctl.mjlib import copy_data
    from limbctl.reference.opensim.trajectory import collision_geoms

    m, d0 = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    params = GroundParams(residuals=ResidualMode.OFF, contact_constraint=constraint,
                          stance_from=g.StanceSource.REFERENCE)
    loop = MuscleLoop(mdl, LawParams(), ground=params)
    feet = {s: np.array([m.body(f"calcn_{s}").id, m.body(f"toes_{s}").id]) for s in ("r", "l")}
    geom_foot = np.full(m.ngeom, -1, np.int64)
    for i, s in enumerate(("r", "l")):
        geom_foot[collision_geoms(m, feet[s])] = i

    def planned(flags):  # each contact edge's foot and planned force [N] after one period
        state = loop.start(d=copy_data(m, d0))
        state.ground_work = g.with_foot_plan(state.ground_work, np.array([flags], float), state.data.time,
                                             loop.period.dt, geom_foot)
        ref = np.zeros((1, 3, mdl.n_c))
        ref[:, 0] = d0.qpos[mdl.controlled_qpos]
        loop.advance(state, ref, final=True)  # the period allocated at the state, not stepped
        gw, d = state.ground_work, state.data
        nk = int(gw.info[g.INFO_TAKEN])
        con = d.efc_id[gw.rows[:nk]]
        foot = np.max(geom_foot[d.contact.geom[con]], axis=1)  # the floor's geom is no foot's (-1)
        return foot, gw.force[:nk].copy(), gw.stance[:nk].copy()

    foot, f_both, _ = planned([1.0, 1.0])
    assert set(foot) == {0, 1}  # both feet on the floor
    assert f_both[foot == 1].sum() > 0.2 * f_both.sum()  # planted, the left foot carries a share
    foot, f, st = planned([1.0, 0.0])
    assert np.all(f[foot == 1] == 0.0)  # exactly: bound (NONE) or out of the stance (SOFT)
    assert f[foot == 0].sum() > 0.5 * f_both.sum()  # the right foot takes the load (the root gives the rest)
    if constraint is g.ContactConstraint.SOFT:
        assert np.all(st[foot == 1] == 0.0) and st[foot == 0].any()
