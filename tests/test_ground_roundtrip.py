"""A round trip on the ground (issue 19, item 10): a motion simulated forward by limbctl itself, with
MuJoCo's contacts and no residual, tracked back with residuals on: the residual stays ~0 and the
ground reaction the trajectory implies is recovered.

Forward: MyoSuite's legs standing on the floor (``standing_legs``), the law with residuals ``OFF`` (only
muscles and contacts move the body) through a gentle squat: hips 5 deg, knees 10 deg, ankles 5 deg
(the shank tilt, so the feet stay flat), minimum jerk over 0.5 s, the root's reference lowered with the
heels kept in place (forward kinematics, 4.1 mm), 0.6 s in all. Every period's full ``qpos``, ``qvel``,
activations and excitations are recorded.

Back: the record as reference rows. The model steps once per period (timestep = dt = 2 ms, Euler), so
``qvel_{k+1} = qvel_k + h qacc_k`` exactly and ``(qvel_{k+1} - qvel_k) / h`` is the acceleration MuJoCo
integrated over period k, with no finite-difference error: the rows are the record's own positions,
velocities and accelerations (root: position, quaternion, free-joint ``qvel`` and its difference).
"""

import mujoco
import numpy as np
import pytest
from test_ground import standing_legs

from limbctl.control.ground import GroundParams, ResidualMode
from limbctl.loop.muscle_loop import LawParams, MuscleLoop, replay_bare
from limbctl.plants.mujoco_model import MuJoCoModel

N = 300  # periods recorded (0.6 s at 2 ms)
T_SQUAT = 0.5  # s, the minimum-jerk squat's duration


def _minimum_jerk(n, dt, T):
    """``(s, s', s'')`` of the minimum-jerk blend 10 s^3 - 15 s^4 + 6 s^5 (Flash & Hogan 1985) at ``k dt``."""
    s = np.clip(np.arange(n) * dt / T, 0.0, 1.0)
    on = s < 1.0
    return (10 * s**3 - 15 * s**4 + 6 * s**5, (30 * s**2 - 60 * s**3 + 30 * s**4) / T * on,
            (60 * s - 180 * s**2 + 120 * s**3) / T**2 * on)


class Record:
    """The forward run: ``qpos (N+1, nq)``, ``qvel (N+1, nv)``, ``act (N+1, nu)`` at each period's
    start, ``exc (N, nu)``, ``cfa (N, 3)`` (contact force MuJoCo applied, world frame [N]), ``gap (N,)``
    (its gap to the planned one [N]), and the start."""


@pytest.fixture(scope="module")
def forward():
    m, d = standing_legs()
    mdl = MuJoCoModel.from_mjmodel(m)
    names = mdl.controlled_names
    delta = np.zeros(mdl.n_c)
    for side in "rl":
        for joint, deg in (("hip_flexion", 5.0), ("knee_angle", 10.0), ("ankle_angle", 5.0)):
            delta[names.index(f"{joint}_{side}")] = np.radians(deg)
    # the root's shift that keeps the heels where they are (forward kinematics, the root fixed)
    dk = mujoco.MjData(m)
    dk.qpos[:] = d.qpos
    mujoco.mj_kinematics(m, dk)
    heels = [m.body("calcn_r").id, m.body("calcn_l").id]
    p0 = dk.xpos[heels].mean(axis=0).copy()
    dk.qpos[mdl.controlled_qpos] += delta
    mujoco.mj_kinematics(m, dk)
    shift = p0 - dk.xpos[heels].mean(axis=0)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.OFF))
    s, sd, sdd = _minimum_jerk(N, loop.dt, T_SQUAT)
    q0 = d.qpos[mdl.controlled_qpos].copy()
    ref = loop.reference_rows(q0 + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta)
    z3 = np.zeros((N, 3))
    root = loop.root_reference_rows(d.qpos[:3] + s[:, None] * shift, np.broadcast_to(d.qpos[3:7], (N, 4)),
                                    np.c_[sd[:, None] * shift, z3], np.c_[sdd[:, None] * shift, z3])
    state = loop.start(d=d)
    start = mujoco.MjData(m)
    mujoco.mj_copyData(start, m, d)  # after start: the holding activations are in d.act
    rec = Record()
    rec.m, rec.mdl, rec.start, rec.ref = m, mdl, start, ref
    rec.qpos, rec.qvel, rec.act = np.zeros((N + 1, m.nq)), np.zeros((N + 1, m.nv)), np.zeros((N + 1, m.nu))
    rec.exc, rec.cfa, rec.gap = np.zeros((N, m.nu)), np.zeros((N, 3)), np.zeros(N)
    for k in range(N):
        rec.qpos[k], rec.qvel[k], rec.act[k] = d.qpos, d.qvel, d.act
        chunk = loop.advance(state, ref[k:k + 1], root_ref=root[k:k + 1])
        rec.exc[k], rec.cfa[k], rec.gap[k] = chunk.excitation[0], chunk.contact_force_applied[0], chunk.contact_gap[0]
    rec.qpos[N], rec.qvel[N], rec.act[N] = d.qpos, d.qvel, d.act
    rec.fell = state.fell
    rec.bw = mujoco.mj_getTotalmass(m) * 9.81
    return rec


def _track_back(rec, dz=0.0):
    """Residuals on, the record's own rows tracked from the record's start; ``dz`` [m] shifts the root's
    reference height (the oracle's check that it can fail)."""
    m, mdl = rec.m, rec.mdl
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, rec.start)
    loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=ResidualMode.ON))
    h = m.opt.timestep
    assert loop.n_sub == 1 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER  # the exact differences
    acc = np.diff(rec.qvel, axis=0) / h
    c, r = mdl.controlled, loop.root
    ref = loop.reference_rows(rec.qpos[:-1, mdl.controlled_qpos], rec.qvel[:-1, c], acc[:, c])
    root = loop.root_reference_rows(rec.qpos[:-1, r.qpos:r.qpos + 3] + np.array([0.0, 0.0, dz]),
                                    rec.qpos[:-1, r.qpos + 3:r.qpos + 7], rec.qvel[:-1, r.dof:r.dof + 6],
                                    acc[:, r.dof:r.dof + 6])
    state = loop.start(d=d, hold_start=False)  # the record's start activations, as they are
    np.testing.assert_array_equal(d.act, rec.act[0])
    return loop, state, loop.advance(state, ref, root_ref=root)


def test_the_forward_record_is_mujocos_own_physics(forward):
    """The squat stands (no fall) and its excitations, replayed through MuJoCo's bare mj_step from the same
    start, give the recorded states bit for bit: nothing but muscles and contacts moved the body (no
    residual, no applied force)."""
    rec = forward
    assert rec.fell is None
    d = mujoco.MjData(rec.m)
    mujoco.mj_copyData(d, rec.m, rec.start)
    replay_bare(rec.m._address, d._address, d.ctrl, np.ascontiguousarray(rec.exc), 1)
    np.testing.assert_array_equal(d.qpos, rec.qpos[-1])  # the same arithmetic
    np.testing.assert_array_equal(d.act, rec.act[-1])
    # it moved: the knees bent by ~10 deg and the pelvis came down by ~4 mm
    knee = rec.mdl.controlled_qpos[list(rec.mdl.controlled_names).index("knee_angle_r")]
    assert np.degrees(rec.qpos[-1, knee] - rec.qpos[0, knee]) > 8.0
    assert rec.qpos[0, 2] - rec.qpos[-1, 2] > 0.003


def test_tracking_the_record_back_needs_no_residual(forward):
    """The recorded squat is feasible with contacts alone, so tracked back with residuals on the residual
    wrench stays ~0, and the ground reaction the trajectory implies (the world-frame total contact force
    m a_com - m g, g the gravity vector) is what the back run plans.

    Bounds: the residual 0.1 N and 0.1 N m, 1.4e-4 of body weight (735.5 N): a residual costs 1 per N^2
    against 1e-3 per body weight^2 for contacts, so the allocation trades only mN for effort (measured
    0.020 N, 0.026 N m); the differences are exact (one Euler step per period), no finite-difference error.
    Joints within 1 deg and the root within 0.5 mm of the record (measured 0.66 deg, 0.10 mm): MuJoCo's
    soft contacts apply a load spread that differs from the planned one (the contact gap, up to 40 N in
    the back run), which the PID corrects. The total contact force planned within 3 % of body weight
    (22 N) of the forward's applied one: the root's rows fix it to m a - m g at the recorded accelerations
    up to the PID's correction of that drift (K_p 0.1 mm m = 9 N and the K_d term; measured 14.1 N).

    The activations are not recovered muscle by muscle, and cannot be: the forward's activations are the
    least effort for the joint torques left after the contact forces the law *planned*, while MuJoCo's
    soft contacts applied others (the forward's contact gap, measured up to 67 N); the back run plans
    its own, and in double stance the load's split between the feet and over each foot's contact points
    is redundant (the contacts' weight is a regularization) and sets the ankle and knee torques. So the
    same criterion meets different joint torques (measured: ankle torques differ by up to 9 N m;
    activations by 0.0075 rms, largest 0.21, of a mean 0.027). What the whole task fixes is compared: the
    total effort sum a^2 within 30 % after the first 0.1 s (the holding start's transient; measured
    0.91-1.21 of the forward's).
    """
    rec = forward
    loop, state, back = _track_back(rec)
    assert state.fell is None and len(back) == N and np.all(back.status == 0)
    assert np.abs(back.root_wrench[:, :3]).max() < 0.1  # N
    assert np.abs(back.root_wrench[:, 3:]).max() < 0.1  # N m
    q_err = np.degrees(np.abs(back.position - rec.qpos[:-1, rec.mdl.controlled_qpos]).max())
    assert q_err < 1.0
    assert np.abs(back.root_q[:, :3] - rec.qpos[:-1, :3]).max() < 5e-4
    np.testing.assert_allclose(back.contact_force, rec.cfa, rtol=0, atol=0.03 * rec.bw)
    effort_fwd, effort_back = (rec.act[50:-1] ** 2).sum(axis=1), (back.activation[50:] ** 2).sum(axis=1)
    np.testing.assert_allclose(effort_back / effort_fwd, 1.0, rtol=0, atol=0.3)


def test_a_trajectory_the_contacts_cannot_carry_needs_a_residual(forward):
    """The oracle can fail: the record with the root's reference 1 cm lower asks, in the first period
    (no velocity error, no integral yet), a downward acceleration K_p e = 1200 * 0.01 = 12 m/s^2, more
    than gravity; contacts only push, so the residual carries m (K_p e - g) = 75.0 * 2.19 = 164 N
    downward (5 %: the record's joint accelerations couple into the root's row; measured 169.3 N), and
    over the run it grows far beyond the feasible record's (measured 1725 N against 0.02 N).

    A wrong record the contacts *can* carry (velocities delayed one period, so every acceleration is the
    period before's) needs no residual (measured 0.034 N: contacts take it), but its ground reaction is
    not the forward's: the total contact force misses the applied one by more than the 3 % bound of the
    faithful record (measured 38.4 N against 14.1 N)."""
    rec = forward
    loop, state, back = _track_back(rec, dz=-0.01)
    kp = loop.gains[0]
    want = mujoco.mj_getTotalmass(rec.m) * (kp * 0.01 - 9.81)
    np.testing.assert_allclose(-back.root_wrench[0, 2], want, rtol=0.05)
    assert np.abs(back.root_wrench[:, :3]).max() > 100.0  # N: 1000x the feasible record's bound
    delayed = Record()
    delayed.__dict__.update(rec.__dict__)
    delayed.qvel = np.concatenate([rec.qvel[:1], rec.qvel[:-1]])
    _, _, back = _track_back(delayed)
    assert np.abs(back.contact_force - rec.cfa).max() > 0.03 * rec.bw
