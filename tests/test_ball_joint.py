"""Ball joints that muscles cross (issue 19 item 1): the law tracks a ball joint's orientation on SO(3),
``qdd* = alpha* + kd (omega* - omega) + kp log(q^-1 q*) + ki z``, with the joints' poles
(:func:`limbctl.control.so3.ball_acceleration`), on a user's MJCF (tests/fixtures/ball_shoulder.xml: a
shoulder on a ball joint crossed by twelve muscles on spatial tendons, gravity, Euler, 2 ms)."""

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from limbctl.control import so3
from limbctl.control.law import ST_EXACT
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.plants.mujoco_model import MuJoCoModel
from limbctl.stability import loop_matrix

XML = Path(__file__).parent / "fixtures" / "ball_shoulder.xml"


def shoulder(actearly=None):
    return MuJoCoModel.from_mjmodel(mujoco.MjModel.from_xml_path(str(XML)), actearly=actearly)


def quat(r):
    """The unit quaternion of the rotation vector ``r`` [rad] (MuJoCo's axis-angle)."""
    a = float(np.linalg.norm(r))
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(r, float) / a if a > 0 else np.array([1.0, 0.0, 0.0]), a)
    return q


def geodesic(loop, r1, move, n):
    """``n`` rows of the minimum-jerk turn from the identity to ``exp(r1)`` about the fixed axis of ``r1``
    over ``move`` [s] (Flash & Hogan's profile on the angle): ``q* = exp(s r1)``, ``omega* = s' r1``,
    ``alpha* = s'' r1`` (the same in the reference's frame: one axis)."""
    t = np.minimum(np.arange(n) * loop.dt / move, 1.0)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    sd = (30 * t**2 - 60 * t**3 + 30 * t**4) / move
    sdd = (60 * t - 180 * t**2 + 120 * t**3) / move**2
    r1 = np.asarray(r1, float)
    ref = np.zeros((n, 3, loop.model.n_c))
    return loop.ball_reference_rows(ref, "shoulder", np.array([quat(x * r1) for x in s]), np.outer(sd, r1),
                                    np.outer(sdd, r1)), s


def angle_error(res, ref):
    """Per row, the angle [rad] of ``log(q^-1 q*)`` between the recorded and the reference orientations."""
    e = np.zeros(3)
    out = np.empty(res.position.shape[0])
    for k in range(out.size):
        so3.quat_sub(quat(ref[k, 0, :3]), quat(res.position[k, :3]), e)
        out[k] = np.linalg.norm(e)
    return out


def test_so3_exp_and_log_are_mujocos():
    rng = np.random.default_rng(5)
    for _ in range(20):
        r = rng.normal(size=3)
        r *= rng.uniform(0.0, 3.0) / np.linalg.norm(r)  # a turn up to 172 deg
        q = np.zeros(4)
        so3.quat_exp(r, q)
        np.testing.assert_allclose(q, quat(r), rtol=0, atol=1e-15)  # the same formula, rounding only
        back, want = np.zeros(3), np.zeros(3)
        so3.quat_log(q, back)
        mujoco.mju_quat2Vel(want, q, 1.0)
        np.testing.assert_allclose(back, want, rtol=0, atol=1e-14)  # mju_quat2Vel's formula, rounding only
        np.testing.assert_allclose(back, r, rtol=0, atol=1e-12)  # |r| < pi: log inverts exp (rounding)


def test_model_controls_the_ball_joint_with_its_twelve_muscles():
    mdl = shoulder()
    assert mdl.ball_names == ("shoulder",) and mdl.n_c == 3 and mdl.nu == 12
    assert list(mdl.ball_row) == [0] and list(mdl.ball_qpos) == [0]
    assert mdl.controlled_names == ("shoulder",) * 3
    d = mdl.make_data(np.array([0.3, -0.2, 1.0]))
    np.testing.assert_allclose(d.qpos, quat([0.3, -0.2, 1.0]), rtol=0, atol=1e-15)  # set_pose: exp(r)
    np.testing.assert_allclose(mdl.controlled_positions(d.qpos), [0.3, -0.2, 1.0], rtol=0, atol=1e-14)  # log(exp r)


def test_ball_closed_loop_follows_the_designed_error_dynamics():
    """The strongest check: a 1 deg rotation error about an oblique axis, held reference at the identity,
    unsaturated. With ``actearly`` on and one timestep per period MuJoCo's Euler step is exactly
    ``omega' = omega + h v`` and ``q' = q exp(h omega')``, so about one fixed axis the error angle follows the
    discrete map of the designed loop (:func:`limbctl.stability.loop_matrix` with ``n_sub=1, early=True``:
    the poles at ``-omega_n`` of the PID, integrated by Euler) exactly, gravity and the arm's inertia about a
    non-principal axis cancelled by the inverse dynamics. What is left is the allocation's tolerance."""
    mdl = shoulder(actearly=True)
    params = LawParams(omega_n=20.0, dt=mdl.timestep)
    loop = MuscleLoop(mdl, params)
    u = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    th0 = math.radians(1.0)  # small enough that no excitation saturates (the activation box of one period)
    n = 300  # 0.6 s: the error falls below 0.1 % of its start (triple pole at -20 rad/s)
    ref = loop.ball_reference_rows(np.zeros((n, 3, 3)), "shoulder", np.tile([1.0, 0, 0, 0], (n, 1)))
    state = loop.start(q0=th0 * u)
    res = loop.advance(state, ref)
    # unsaturated: every period's torque met (the activation box never binds it) and no excitation at its top
    # (the muscles the allocation leaves at 0 are its choice, not a bound it hit)
    assert np.all(res.status == ST_EXACT) and res.excitation.max() < 0.5 * mdl.e_hi.min()
    kp, kd, ki = loop.gains
    A = loop_matrix(kp, kd, ki, loop.dt, 0.01, n_sub=1, early=True)
    x = np.array([th0, 0.0, 0.0, 0.0])
    want = np.empty(n)
    for k in range(n):
        want[k] = x[0]
        x = A @ x
    np.testing.assert_allclose(res.position, np.outer(want, u), rtol=0, atol=1e-8)
    # 1e-8 rad (measured 7e-11): the static optimization meets the torque to ~1e-8 N m, over the arm's inertia
    # (~0.06 kg m^2) and a period's h^2 that is ~1e-12 rad per period, summed over the stable loop's few
    # hundred periods; a wrong frame, sign or gain would miss by the error itself (1 deg = 0.017 rad)
    assert abs(res.position[-1] @ u) < 1e-3 * th0  # decayed as the poles say


def test_3d_reach_is_tracked():
    """A 50 deg reach about an oblique axis (swing and twist together) in 0.8 s, minimum jerk, MyoSuite's
    muscles as they are (``actearly`` off: a period's torque acts one period late). The error bound is the
    period's: the law sees its command ~1-2 periods late, so |log(q^-1 q*)| <= 2 dt max|omega*|."""
    mdl = shoulder()
    loop = MuscleLoop(mdl, LawParams(omega_n=20.0, dt=mdl.timestep))
    r1 = np.array([0.5, -0.4, 0.6])
    n = 600
    ref, _ = geodesic(loop, r1, 0.8, n)
    res = loop.advance(loop.start(q0=ref[0, 0]), ref)
    err = angle_error(res, ref)
    w_max = 1.875 / 0.8 * np.linalg.norm(r1)  # the minimum-jerk peak rate
    assert np.all(res.status == ST_EXACT)
    assert err.max() <= 2 * loop.dt * w_max  # 0.47 deg; measured 0.069 deg
    assert err[-1] < math.radians(0.05)  # settled on the target 0.4 s after the move (measured 0.0006 deg)


def test_large_rotation_is_tracked_on_so3():
    """A 150 deg turn (past 90 deg, where a Euler-angle error would wrap or change branch), mostly about the
    arm's long axis: tracked within the same period bound, and the end pose reached."""
    mdl = shoulder()
    loop = MuscleLoop(mdl, LawParams(omega_n=20.0, dt=mdl.timestep))
    u = np.array([0.2, -0.2, 1.0]) / np.linalg.norm([0.2, -0.2, 1.0])
    r1 = math.radians(150.0) * u
    n = 750
    ref, _ = geodesic(loop, r1, 1.0, n)
    res = loop.advance(loop.start(q0=ref[0, 0]), ref)
    err = angle_error(res, ref)
    w_max = 1.875 / 1.0 * np.linalg.norm(r1)
    assert np.all(res.status == ST_EXACT)
    assert err.max() <= 2 * loop.dt * w_max  # 1.125 deg; measured 0.66 deg
    assert err[-1] < math.radians(0.05)  # measured 0.0013 deg


def test_compiled_equals_python_on_a_ball_joint():
    mdl = shoulder()
    loop = MuscleLoop(mdl, LawParams(omega_n=20.0, dt=mdl.timestep))
    ref, _ = geodesic(loop, [0.3, 0.2, -0.4], 0.1, 40)
    sa = loop.start(q0=ref[0, 0])
    a = loop.advance(sa, ref)
    b = loop.advance(loop.start(q0=ref[0, 0]), ref, compiled=False)
    np.testing.assert_array_equal(a.position, b.position)  # the same arithmetic, bit for bit
    np.testing.assert_array_equal(a.excitation, b.excitation)
    st = loop.start(q0=ref[0, 0])  # and the caller's own mj_step loop (MuscleLoop.control)
    e = []
    for row in ref:
        e.append(loop.control(st, row))
        mujoco.mj_step(mdl.mjmodel, st.data, nstep=loop.n_sub)
    np.testing.assert_array_equal(np.array(e), a.excitation)  # bit for bit
    np.testing.assert_array_equal(st.data.qpos, sa.data.qpos)  # the same quaternion at the end, bit for bit


BALL_UNCROSSED = """<mujoco><compiler angle="degree" autolimits="true"/><option integrator="Euler"/>
  <worldbody><body name="upper"><joint name="elbow" type="hinge" axis="0 1 0" range="-90 90"/>
    <geom type="capsule" fromto="0 0 0 .3 0 0" size=".03"/>
    <body name="hand" pos=".3 0 0"><joint name="wrist" type="ball"/><geom type="sphere" size=".04"/></body>
  </body></worldbody>
  <actuator><muscle name="lift" joint="elbow" gear=".04" force="200"/>
    <muscle name="lower" joint="elbow" gear="-.04" force="200"/></actuator></mujoco>"""


def test_ball_joint_without_muscles_is_refused():
    mdl = MuJoCoModel.from_mjmodel(mujoco.MjModel.from_xml_string(BALL_UNCROSSED))
    assert mdl.ball_names == () and mdl.uncrossed == ("wrist",)
    loop = MuscleLoop(mdl, LawParams(dt=mdl.timestep))
    with pytest.raises(LimbctlError, match=r"^ball_reference_rows: joint 'wrist' must be a controlled ball joint "
                                           r"\(the model has none\); it is uncrossed") as ex:
        loop.ball_reference_rows(np.zeros((2, 3, 1)), "wrist", np.tile([1.0, 0, 0, 0], (2, 1)))
    assert "\n" not in str(ex.value)
    with pytest.raises(LimbctlError, match=r"^control: joint 'wrist' cannot be controlled \(no muscle crosses it"):
        MuJoCoModel.from_mjmodel(mujoco.MjModel.from_xml_string(BALL_UNCROSSED), control=["elbow", "wrist"])


def test_non_unit_quaternion_rows_are_refused():
    mdl = shoulder()
    loop = MuscleLoop(mdl, LawParams(dt=mdl.timestep))
    qs = np.tile([1.0, 0, 0, 0], (3, 1))
    qs[1] = [0.9, 0.1, 0.0, 0.0]
    with pytest.raises(LimbctlError, match=r"^quat for ball joint 'shoulder' must be unit quaternions \(\|q\| within "
                                           r"1e-06 of 1\), row 1 has \|q\| = 0.905538514$") as ex:
        loop.ball_reference_rows(np.zeros((3, 3, 3)), "shoulder", qs)
    assert "\n" not in str(ex.value)
    with pytest.raises(LimbctlError, match=r"stiffness: ball joint 'shoulder' takes no stiffness target"):
        loop.set_stiffness(loop.start(), 10.0)


def test_a_motion_gives_a_ball_joint_a_rotation_vector_in_degrees(tmp_path):
    """``animate --model``'s motion file: a ball joint's target is a rotation vector [x, y, z] in deg (the turn
    |r| about r, MuJoCo's axis-angle), reached along the geodesic with the minimum-jerk profile."""
    from limbctl.experiments import model_motion as mm

    f = tmp_path / "reach.toml"
    f.write_text('name = "reach"\n[[pose]]\nname = "up"\nmove = 0.6\nhold = 0.3\n'
                 'joints = { shoulder = [30.0, -20.0, 40.0] }\n')
    cfg = mm.config(str(XML), str(f))
    run = mm.run(cfg)
    s = mm.summarize(run, cfg)
    r1 = np.radians([30.0, -20.0, 40.0])
    np.testing.assert_allclose(run.result.q_ref[-1], r1, rtol=0, atol=1e-12)  # the pose, held (rounding)
    w_max = 1.875 / 0.6 * np.linalg.norm(r1)
    assert s["max_error_deg"]["shoulder"] <= math.degrees(2 * run.built.loop.dt * w_max)  # the period bound, 0.6 deg
    assert s["final_error_deg"]["shoulder"] < 0.05  # settled within the hold
    from limbctl.plotting import tracking_figure

    fig = tracking_figure(run.result)  # one panel per component of the rotation vector
    assert sorted(ax.get_title() for ax in fig.axes) == [f"shoulder (r_{c})" for c in "xyz"]
    with pytest.raises(LimbctlError, match=r"shoulder: a ball joint's target must be a rotation vector \[x, y, z\] in deg"):
        f.write_text('[[pose]]\nmove = 0.6\njoints = { shoulder = 30.0 }\n')
        mm.build(mm.config(str(XML), str(f)))


def test_a_ball_joints_coordinates_are_its_rotation_vector_and_its_error_is_on_so3():
    """The one reader of the controlled coordinates (``MuJoCoModel.controlled_positions``, what the live page,
    ``track --model`` and the bench read): a ball's three are ``log(q)``, not ``qpos``'s quaternion entries; its
    error (``controlled_errors``) is MuJoCo's ``mju_subQuat(q, q*)`` whatever branch the rotation vectors are on."""
    mdl = shoulder()
    assert mdl.dof_names == ("shoulder:x", "shoulder:y", "shoulder:z") and mdl.controlled_joints == ("shoulder",)
    rng = np.random.default_rng(11)
    r, rr = rng.normal(size=(2, 40, 3))
    r *= rng.uniform(0.0, 3.0, (40, 1)) / np.linalg.norm(r, axis=1, keepdims=True)  # turns up to 172 deg
    rr *= rng.uniform(0.0, 3.0, (40, 1)) / np.linalg.norm(rr, axis=1, keepdims=True)
    qpos = np.array([quat(x) for x in r])  # (40, nq = 4): a record's rows
    np.testing.assert_allclose(mdl.controlled_positions(qpos), r, rtol=0, atol=1e-12)  # |r| < pi: log(exp r), rounding
    np.testing.assert_allclose(mdl.controlled_positions(qpos[3]), r[3], rtol=0, atol=1e-12)  # one state
    e = mdl.controlled_errors(r, rr)
    want = np.zeros((40, 3))
    for k in range(40):
        mujoco.mju_subQuat(want[k], quat(r[k]), quat(rr[k]))
    np.testing.assert_allclose(e, want, rtol=0, atol=1e-12)  # MuJoCo's formula, rounding only
    other = r - 2 * np.pi * r / np.linalg.norm(r, axis=1, keepdims=True)  # the same turns the long way round
    np.testing.assert_allclose(mdl.controlled_errors(other, r), 0.0, rtol=0, atol=1e-12)  # no error, rounding
    np.testing.assert_allclose(mdl.joint_errors(r, rr)[:, 0], np.degrees(np.linalg.norm(want, axis=1)),
                               rtol=0, atol=1e-10)  # the angle [deg], rounding


def test_the_live_page_reads_a_ball_joint_as_its_rotation_vector(tmp_path):
    """``serve --model`` on the ball shoulder: the page's joint angles and errors are the rotation vector and the
    error on SO(3) (before, ``qpos[controlled_qpos]`` gave the quaternion's ``w`` three times), its DOFs are named
    ``shoulder:x/y/z``, and the stiffness slider offers no ball joint (the law refuses a ball's stiffness)."""
    from limbctl.serve.live_model import LiveModel

    f = tmp_path / "reach.toml"
    f.write_text('name = "reach"\n[[pose]]\nname = "up"\nmove = 0.6\nhold = 0.3\n'
                 'joints = { shoulder = [30.0, -20.0, 40.0] }\n')
    lm = LiveModel(str(XML), motion=str(f))
    lm.step(200)  # 0.4 s into the 0.6 s move
    want = np.zeros(3)
    mujoco.mju_quat2Vel(want, lm.state.data.qpos[0:4], 1.0)
    np.testing.assert_allclose(lm.q, want, rtol=0, atol=1e-12)  # log(q), rounding
    err = np.zeros(3)
    mujoco.mju_subQuat(err, quat(lm.q), quat(lm.q_ref))
    fr = lm.frame()
    np.testing.assert_allclose(fr.error, err, rtol=0, atol=1e-12)
    w_max = 1.875 / 0.6 * np.linalg.norm(np.radians([30.0, -20.0, 40.0]))
    bound = math.degrees(2 * lm.dt * w_max)  # the period bound of the animate run it is, 0.6 deg
    assert lm.deviation_deg() == pytest.approx(math.degrees(np.linalg.norm(err)), abs=1e-9) and lm.deviation_deg() < bound
    assert np.max(lm.trace()[1]) < bound
    assert lm.joint_names == ("shoulder:x", "shoulder:y", "shoulder:z") and lm.describe()["joints"] == list(lm.joint_names)
    assert lm.group_choices == ("all",)
    lm.set_stiffness("all", 5.0)  # every hinge and slide: none here (a ball's would be refused)
    with pytest.raises(LimbctlError, match=r"^group must be one of all; got 'shoulder:x'$"):
        lm.set_stiffness("shoulder:x", 5.0)


def _ball_on_ground():
    """The ball shoulder on a free torso standing on a floor, a pedestal under it: ``(MjModel, MuJoCoModel)``."""
    xml = XML.read_text().replace('<body name="torso" pos="0 0 1.5">', '<body name="torso" pos="0 0 1.0">'
                                  '<freejoint name="root"/><geom name="pedestal" type="box" size="0.1 0.1 0.4" '
                                  'pos="-0.12 0 -0.6" mass="20"/>', 1)
    xml = xml.replace("<worldbody>", '<worldbody><geom name="floor" type="plane" size="2 2 0.1"/>', 1)
    m = mujoco.MjModel.from_xml_string(xml)
    return m, MuJoCoModel.from_mjmodel(m)


def test_a_ball_joints_reserves_are_per_dof():
    """``GroundParams.reserve_torques`` on the ball shoulder on the ground: the joint's name gives each of its three
    DOFs the reserve, a DOF's name (``shoulder:y``, :attr:`MuJoCoModel.dof_names`) that DOF alone (over its joint's
    entry, in either order), in the law's constants (keyed by the joint's name, repeated per DOF, only its last DOF
    took it and a DOF's name was refused)."""
    from limbctl.control.ground import GroundParams, ResidualMode, reserve_optimal

    m, mdl = _ball_on_ground()
    assert mdl.dof_names == ("shoulder:x", "shoulder:y", "shoulder:z")
    for reserves, want in (({"shoulder": 2.0}, [2.0, 2.0, 2.0]), ({"shoulder:y": 3.0}, [0.0, 3.0, 0.0]),
                           ((("shoulder:z", 5.0), ("shoulder", 2.0)), [2.0, 2.0, 5.0])):  # the DOF's wins
        loop = MuscleLoop(mdl, LawParams(omega_n=20.0, dt=mdl.timestep),
                          ground=GroundParams(residuals=ResidualMode.ON, reserve_torques=reserves))
        np.testing.assert_array_equal(loop._GR.consts.reserve_opt, want)  # exact: copies of the given torques
    with pytest.raises(LimbctlError, match=r"'shoulder:w' is not a controlled joint or DOF of the model \(allowed: "
                                           r"shoulder, shoulder:x, shoulder:y, shoulder:z\)"):
        reserve_optimal(GroundParams(reserve_torques={"shoulder:w": 1.0}), mdl.dof_names, mdl.controlled_names)


def test_a_ball_joint_on_a_body_on_the_ground_is_tracked():
    """The ball shoulder on a free torso standing on a floor (a pedestal under it, MuJoCo's contacts, the law on the
    ground with residuals on, the root held at its start): the ball's three rows are rows of the same ground
    allocation, tracked within the hanging law's period bound, and the root stays put."""
    from limbctl.control.ground import GroundParams, ResidualMode
    from limbctl.plants.floor import rest_on_floor

    m, mdl = _ball_on_ground()
    assert mdl.ball_names == ("shoulder",) and mdl.n_c == 3  # the free root is the ground law's, not a row
    d = rest_on_floor(m)
    loop = MuscleLoop(mdl, LawParams(omega_n=20.0, dt=mdl.timestep), ground=GroundParams(residuals=ResidualMode.ON))
    d.act[mdl.act_adr] = loop.holding_activation(d)[0]
    state = loop.start(d=d)
    r1 = np.array([0.3, -0.2, 0.4])
    ref, _ = geodesic(loop, r1, 0.4, 400)
    res = loop.advance(state, ref)
    err = angle_error(res, ref)
    w_max = 1.875 / 0.4 * np.linalg.norm(r1)
    assert state.fell is None and len(res) == 400
    assert err.max() <= 2 * loop.dt * w_max  # the period bound, as hanging: 0.58 deg; measured 0.31 deg
    assert err[-1] < math.radians(0.05)  # settled 0.4 s after the move (measured 0.018 deg)
    drift = np.abs(res.root_q[:, :3] - res.root_q[0, :3]).max()
    assert drift < 1e-3  # the root held by its residual and the contacts: 1 mm (measured 0.13 mm)
