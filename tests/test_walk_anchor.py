"""The walk's reference re-anchored to the body (reference/walk_anchor.py): the planar rigid motion of the root's
reference rows, its update toward a measured root, and the capture point's offset on the linear inverted pendulum
(Pratt et al. 2006). Pure numpy: no kernel, no model."""

import math

import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.reference.walk_anchor import Anchor, apply, capture_offset, follow, quat_mul, yaw_between


def _quat(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[math.cos(angle / 2), math.sin(angle / 2) * a]


def _rows(n=50, dt=0.01, v=(1.0, 0.2), yaw=0.3, tilt=0.1):
    """A root walking straight at ``v`` [m/s], its heading ``yaw``, pitched by ``tilt`` [rad]: (n, 19) rows."""
    t = dt * np.arange(n)
    rows = np.zeros((n, 19))
    rows[:, 0:2] = np.outer(t, v) + [0.4, -0.7]
    rows[:, 2] = 0.93
    rows[:, 3:7] = quat_mul(_quat([0, 0, 1], yaw), _quat([0, 1, 0], tilt))
    rows[:, 7:9] = v
    rows[:, 10:13] = [0.5, -0.2, 0.1]  # angular, the root's own frame: kept
    rows[:, 13:15] = [0.3, -0.1]
    return t, rows


def test_yaw_between_is_the_twist_about_z():
    q_ref = quat_mul(_quat([0, 0, 1], 0.4), _quat([1, 0, 0], 0.2))
    q = quat_mul(_quat([0, 0, 1], -0.35), q_ref)  # turned by -0.35 rad about world z
    assert yaw_between(q, q_ref) == pytest.approx(-0.35, abs=1e-12)  # exact: a pure twist, rounding only
    assert yaw_between(q_ref, q_ref) == pytest.approx(0.0, abs=1e-15)


def test_apply_moves_the_path_rigidly_and_rotates_its_rates():
    t, rows = _rows()
    a = Anchor(yaw=0.5, pivot=(0.4, -0.7), shift=(0.1, 0.2))
    out = apply(rows, a)
    R = a.rotation()
    np.testing.assert_allclose(out[:, 2], rows[:, 2], rtol=0, atol=0)  # the height as it was
    np.testing.assert_allclose(out[:, 10:13], rows[:, 10:13], rtol=0, atol=0)  # angular rows: the root's frame
    np.testing.assert_allclose(out[:, 7:9], rows[:, 7:9] @ R.T, rtol=0, atol=1e-15)
    # the moved path's finite-difference velocity is the rotated velocity row (a straight path: exact to rounding)
    np.testing.assert_allclose(np.gradient(out[:, 0:2], t, axis=0), out[:, 7:9], rtol=0, atol=1e-12)
    # the heading turned by the anchor's yaw, the tilt kept (the quaternion's twist about z)
    for r0, r1 in zip(rows, out):
        assert yaw_between(r1[3:7], r0[3:7]) == pytest.approx(0.5, abs=1e-12)
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:7], axis=1), 1.0, atol=1e-15)
    np.testing.assert_array_equal(apply(rows, Anchor()), rows)


@pytest.mark.parametrize("heading", [True, False])
def test_follow_gain_one_puts_the_reference_on_the_body(heading):
    t, rows = _rows()
    meas = np.r_[rows[10, 0:2] + [-0.12, 0.05], 0.85,
                 quat_mul(_quat([0, 0, 1], 0.25), quat_mul(_quat([1, 0, 0], 0.05), rows[10, 3:7]))]
    a = follow(Anchor(yaw=-0.1, pivot=(0.0, 0.0), shift=(0.02, 0.0)), rows[10], meas, 1.0, heading)
    out = apply(rows, a)
    np.testing.assert_allclose(out[10, 0:2], meas[0:2], rtol=0, atol=1e-12)  # exactly: gain 1
    assert out[10, 2] == rows[10, 2]  # the height is not followed (the fall's drop stays the reference's)
    yaw = yaw_between(meas[3:7], out[10, 3:7])
    assert yaw == pytest.approx(0.0, abs=1e-12) if heading else abs(yaw) > 0.1
    # half the gain takes out half the error (from the anchored reference, in the plane)
    a0 = Anchor(yaw=-0.1, pivot=(0.0, 0.0), shift=(0.02, 0.0))
    cur = apply(rows[10:11], a0)[0]
    half = apply(rows[10:11], follow(a0, rows[10], meas, 0.5, heading))[0]
    np.testing.assert_allclose(half[0:2], 0.5 * (cur[0:2] + meas[0:2]), rtol=0, atol=1e-12)
    with pytest.raises(LimbctlError, match="gain"):
        follow(a0, rows[10], meas, 1.5)


def _lip(x0, v0, p, w0, t):
    """The linear inverted pendulum x'' = w0^2 (x - p) from (x0, v0): its closed form at times t."""
    return p + (x0 - p) * np.cosh(w0 * t) + v0 / w0 * np.sinh(w0 * t)


def test_capture_offset_brings_a_perturbed_pendulum_to_rest_over_the_moved_foot():
    g, z = 9.81, 0.92
    w0 = math.sqrt(g / z)
    x_ref, v_ref = np.array([0.0, 0.0]), np.array([1.01, 0.05])  # the reference's centre of mass and its velocity
    p_ref = x_ref + v_ref / w0  # the reference's foot: its capture point (it comes to rest over it)
    x, v = x_ref + [-0.10, 0.03], v_ref + [-0.20, 0.08]  # the body: 10 cm behind, 0.2 m/s slower, drifting right
    p = p_ref + capture_offset(x, v, x_ref, v_ref, z, g)
    np.testing.assert_allclose(p, x + v / w0, rtol=0, atol=1e-15)  # eq. 7 of Pratt et al. 2006
    # integrated (RK4, 1 ms, 3 s: 3.2 time constants of the divergent mode each second), it comes to rest over p
    h, n = 1e-3, 3000
    s = np.r_[x, v]
    f = lambda s: np.r_[s[2:], w0 ** 2 * (s[:2] - p)]
    for _ in range(n):
        k1 = f(s); k2 = f(s + h / 2 * k1); k3 = f(s + h / 2 * k2); k4 = f(s + h * k3)
        s = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    # the convergent mode's e^(-w0 t) after 3 s leaves ~1e-5 m of 0.2 m; RK4's error excites the divergent mode by
    # ~h^4 w0^5 per step, grown by e^(w0 t) ~ 1e4: under 1 mm. 2 mm and 5 mm/s bound both
    assert np.abs(s[:2] - p).max() < 2e-3 and np.abs(s[2:]).max() < 5e-3
    # the foot at the reference's place (no offset) instead: the same body runs off by metres (closed form)
    assert np.abs(_lip(x, v, p_ref, w0, 3.0) - p_ref).max() > 1.0
    with pytest.raises(LimbctlError, match="height"):
        capture_offset(x, v, x_ref, v_ref, 0.0)


_LEG = """
<mujoco>
  <worldbody>
    <body name="pelvis" pos="0 0 1">
      <freejoint/>
      <geom type="sphere" size="0.1" mass="10"/>
      <body name="femur" pos="0 -0.1 0">
        <joint name="hip_flexion" axis="0 1 0"/>
        <joint name="hip_adduction" axis="1 0 0"/>
        <joint name="hip_rotation" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.45" size="0.05" mass="5"/>
        <body name="tibia" pos="0 0 -0.45">
          <joint name="knee" axis="0 1 0" range="-2.5 0" limited="true"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.43" size="0.04" mass="3"/>
          <body name="talus" pos="0 0 -0.43">
            <joint name="ankle" axis="0 1 0"/>
            <geom type="sphere" size="0.02" mass="0.1"/>
            <body name="calcn" pos="0 0 -0.05">
              <joint name="subtalar" axis="1 0 0"/>
              <geom type="box" size="0.1 0.04 0.02" pos="0.05 0 0" mass="1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_placement_change_moves_the_foot_by_the_offset_its_height_and_orientation_kept():
    import mujoco

    from limbctl.reference.walk_anchor import leg_hinges, placement_change

    m = mujoco.MjModel.from_xml_string(_LEG)
    d = mujoco.MjData(m)
    foot = m.body("calcn").id
    hinges = leg_hinges(m, [foot])
    assert [m.joint(j).name for j in hinges] == ["subtalar", "ankle", "knee", "hip_flexion", "hip_adduction",
                                                 "hip_rotation"]
    q = m.qpos0.copy()
    q[m.jnt_qposadr[m.joint("knee").id]] = -1.0  # a bent knee: far from the straight leg's singularity
    q[m.jnt_qposadr[m.joint("hip_flexion").id]] = -0.3
    q[m.jnt_qposadr[m.joint("ankle").id]] = 0.1
    delta = np.array([0.04, -0.02])
    dq = placement_change(m, d, q, foot, hinges, delta)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    x0, R0 = d.xpos[foot].copy(), d.xmat[foot].reshape(3, 3).copy()
    q1 = q.copy()
    q1[m.jnt_qposadr[hinges]] += dq
    d.qpos[:] = q1
    mujoco.mj_kinematics(m, d)
    moved = d.xpos[foot] - x0
    # Gauss-Newton on a well-conditioned leg: converged far below 0.1 mm (a bound on rounding and damping)
    np.testing.assert_allclose(moved[:2], delta, atol=1e-4)
    assert abs(moved[2]) < 1e-4
    turn = np.linalg.norm(mujoco_rotvec(R0.T @ d.xmat[foot].reshape(3, 3)))
    assert turn < 1e-3  # rad: the orientation rows held (0.1 mm over the 0.1 m lever)


def mujoco_rotvec(R):
    c = np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)
    a = math.acos(c)
    if a < 1e-12:
        return np.zeros(3)
    return a / (2 * math.sin(a)) * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def test_smoothstep_blend_rates_are_the_derivatives_of_its_positions():
    from limbctl.reference.walk_anchor import smoothstep, smoothstep_rates

    span, n = 0.4, 4001
    t = np.linspace(-0.1, 0.5, n)
    u = t / span
    s = smoothstep(u)
    d1, d2 = smoothstep_rates(u, span)
    h = t[1] - t[0]
    # central differences on a 0.15 ms grid: O(h^2 s''') ~ 1e-6 relative; 1e-4 of the peaks (1.875/span, 5.77/span^2)
    np.testing.assert_allclose(np.gradient(s, h)[1:-1], d1[1:-1], atol=1e-4 * 1.875 / span)
    np.testing.assert_allclose(np.gradient(d1, h)[2:-2], d2[2:-2], atol=2e-3 * 5.77 / span ** 2)
    assert s[0] == 0.0 and s[-1] == 1.0 and d1[0] == d1[-1] == 0.0


def test_foot_placement_lands_a_slow_body_s_swing_foot_by_its_capture_point_offset():
    """A leg model whose reference walks along +x at 1 m/s; the body measured at the reference's pose at the swing's
    start but 0.2 m/s slower: the swing foot's landing (the table's hinges at the heel strike) moves back by
    0.2 / omega0, blended in over the swing and out over the next stance, the rates the blend's derivatives."""
    import mujoco

    from limbctl.reference.walk_anchor import FootPlacement

    m = mujoco.MjModel.from_xml_string(_LEG)
    foot = m.body("calcn").id
    dt, n1 = 0.002, 601
    t = dt * np.arange(n1)
    qpos_ref = np.tile(m.qpos0, (n1, 1))
    qpos_ref[:, 0] = 1.0 * t  # the root along +x at 1 m/s
    hinge = {n: m.jnt_qposadr[m.joint(n).id] for n in ("knee", "hip_flexion", "ankle")}
    qpos_ref[:, hinge["knee"]], qpos_ref[:, hinge["hip_flexion"]] = -1.0, -0.3
    ctl = np.arange(6, m.nv)  # every hinge's DOF, in order
    table = np.zeros((n1, 3, ctl.size))
    table[:, 0] = qpos_ref[:, 7:]
    ranges = np.tile([-3.0, 3.0], (ctl.size, 1))
    stance = np.ones((n1, 1), bool)
    stance[100:300, 0] = False  # swing 0.2-0.6 s, then stance to the end
    fp = FootPlacement(m, qpos_ref, dt, stance, [np.array([foot])], ctl, ranges, table.copy(), m.body("pelvis").id)
    data = mujoco.MjData(m)
    k = 120  # the chunk's first period, in the swing
    data.qpos[:] = qpos_ref[k]
    data.qvel[0] = 0.8  # 0.2 m/s slower than the reference
    fp.step(k, data, Anchor())
    assert len(fp.log) == 1
    w0 = math.sqrt(9.81 / fp.com_ref[k, 2])
    np.testing.assert_allclose(fp.log[0][2], [-0.2 / w0, 0.0], atol=1e-9)  # eq. 7's velocity term; the same pose
    d = mujoco.MjData(m)

    def foot_at(i, q_hinges):
        d.qpos[:] = qpos_ref[i]
        d.qpos[7:] = q_hinges
        mujoco.mj_kinematics(m, d)
        return d.xpos[foot].copy()

    moved = foot_at(300, fp.table[300, 0]) - foot_at(300, table[300, 0])
    np.testing.assert_allclose(moved, [-0.2 / w0, 0.0, 0.0], atol=1e-4)  # the IK's convergence: below 0.1 mm
    np.testing.assert_array_equal(fp.table[:k], table[:k])  # nothing before the plan
    np.testing.assert_allclose(fp.table[n1 - 1], table[n1 - 1], atol=1e-15)  # blended out by the stance's end
    h = np.gradient(fp.table[:, 0] - table[:, 0], dt, axis=0)
    # the rate rows are the blend's derivative (central differences on 2 ms over a 0.36 s blend: ~1e-4 relative)
    np.testing.assert_allclose(h[k + 1:-1], (fp.table[:, 1] - table[:, 1])[k + 1:-1], atol=2e-3 * np.abs(h).max())
    fp.step(k + 25, data, Anchor())
    assert len(fp.log) == 1  # one plan per swing
