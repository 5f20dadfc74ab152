"""Orientation on SO(3), compiled: the pieces the law's free root (:mod:`limbctl.control.ground`) and its
ball joints (:func:`ball_acceleration`, :func:`limbctl.control.law.law_period`) share.

Quaternions are MuJoCo's: ``(w, x, y, z)``, Hamilton's product, a joint's ``qpos`` the rotation from its
parent's frame to its child's. An angular velocity is in the child (body) frame, as MuJoCo's ball- and
free-joint ``qvel`` (``q' = q exp(omega h)``, ``mj_integratePos``). The error of an orientation ``q``
toward a reference ``q*`` is the rotation vector ``log(q^-1 q*)`` in ``q``'s frame, the shorter way round
(MuJoCo's ``mju_subQuat(q*, q)``; Bullo & Murray 1995, the PD on SO(3) with ``log``), so that the
orientation's PID (:func:`rotation_pid`) is the joints' own, no Euler angles and no branch to pick.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def _conj_mul(qa, qb):
    """The quaternion product ``conj(qa) * qb`` as ``(w, x, y, z)`` (Hamilton, MuJoCo's order ``w, x, y, z``)."""
    w1, x1, y1, z1 = qa[0], -qa[1], -qa[2], -qa[3]
    w2, x2, y2, z2 = qb[0], qb[1], qb[2], qb[3]
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    return w, x, y, z


@njit(cache=True, inline="always")
def _quat2vel(w, x, y, z, res):
    """``res`` (3,) = MuJoCo's ``mju_quat2Vel(res, (w, x, y, z), 1)``: the rotation vector [rad] of the
    quaternion, the shorter way round (angle in ``[-pi, pi]``)."""
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-15:
        res[0] = res[1] = res[2] = 0.0
        return
    ang = 2.0 * math.atan2(s, w)
    if ang > math.pi:
        ang -= 2.0 * math.pi
    res[0], res[1], res[2] = x / s * ang, y / s * ang, z / s * ang


@njit(cache=True, inline="always")
def quat_sub(qa, qb, res):
    """``res`` (3,) = MuJoCo's ``mju_subQuat(qa, qb)``: the rotation vector ``log(qb^-1 qa)`` [rad] in
    ``qb``'s frame (``qb * quat(res) = qa``), the shorter way round."""
    w, x, y, z = _conj_mul(qb, qa)  # dq = conj(qb) * qa
    _quat2vel(w, x, y, z, res)  # mju_quat2Vel(res, dq, 1)


@njit(cache=True, inline="always")
def quat_log(q, res):
    """``res`` (3,): the rotation vector [rad] of the quaternion ``q`` (4,) (``mju_quat2Vel(res, q, 1)``)."""
    _quat2vel(q[0], q[1], q[2], q[3], res)


@njit(cache=True, inline="always")
def quat_exp(r, q):
    """``q`` (4,): the unit quaternion of the rotation vector ``r`` (3,) [rad] (a turn of ``|r|`` about
    ``r``; MuJoCo's ``mju_axisAngle2Quat``); any ``|r|``, beyond ``pi`` too."""
    a = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if a < 1e-15:
        q[0], q[1], q[2], q[3] = 1.0, 0.0, 0.0, 0.0
        return
    s = math.sin(0.5 * a) / a
    q[0], q[1], q[2], q[3] = math.cos(0.5 * a), r[0] * s, r[1] * s, r[2] * s


@njit(cache=True, inline="always")
def quat_rel_rotate(q, qr, v, out):
    """``out`` (3,) = ``v`` (3,) given in the frame of ``qr`` expressed in the frame of ``q``: the
    rotation of ``q^-1 qr`` applied to ``v``."""
    w, x, y, z = _conj_mul(q, qr)
    n = w * w + x * x + y * y + z * z
    # rotation matrix of the unit quaternion (w, x, y, z) / sqrt(n)
    s = 2.0 / n
    r00, r01, r02 = 1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)
    r10, r11, r12 = s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)
    r20, r21, r22 = s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)
    a, b, c = v[0], v[1], v[2]
    out[0] = r00 * a + r01 * b + r02 * c
    out[1] = r10 * a + r11 * b + r12 * c
    out[2] = r20 * a + r21 * b + r22 * c


@njit(cache=True, inline="always")
def rotation_pid(q, qs, ws, als, qvel, dadr, z, kp, kd, ki, v, e, tmp):
    """The PID of an orientation (Cruz Ruiz et al. 2014 eq. 4 on SO(3)): ``v`` (3,) out, the angular
    acceleration ``alpha* + kd (omega* - omega) + kp e + ki z`` [rad/s^2] in ``q``'s frame, and ``e`` (3,)
    out, the error ``log(q^-1 q*)`` [rad] (:func:`quat_sub`).

    ``q`` (4,): the orientation; ``qs`` (4,): the reference ``q*``; ``ws``, ``als`` (3,): ``omega*``
    [rad/s] and ``alpha*`` [rad/s^2] in ``q*``'s frame (carried into ``q``'s, :func:`quat_rel_rotate`);
    ``omega = qvel[dadr:dadr+3]`` [rad/s] in ``q``'s frame; ``z`` (3,): the error's integral [rad s];
    ``tmp`` (6,): work. Linearized (``q`` near ``q*``, ``qdd = v``) the error obeys the joints' own
    ``e'' + kd e' + kp e + ki z = 0``; about one fixed axis exactly."""
    quat_sub(qs, q, e)
    quat_rel_rotate(q, qs, ws, tmp[0:3])  # omega*, alpha* in the current frame
    quat_rel_rotate(q, qs, als, tmp[3:6])
    for i in range(3):
        v[i] = tmp[3 + i] + kd * (tmp[i] - qvel[dadr + i]) + kp * e[i] + ki * z[i]


@njit(cache=True, inline="always")
def ball_acceleration(qpos, qvel, qadr, dadr, r, wr, ar, z, kp, kd, ki, v, e, tmp):
    """A ball joint's PID acceleration ``v`` (3,) out and its error ``e`` (3,) out (:func:`rotation_pid`),
    its orientation ``qpos[qadr:qadr+4]`` and angular velocity ``qvel[dadr:dadr+3]`` (child frame) toward
    the reference ``q* = exp(r)`` (``r`` (3,) the rotation vector [rad], :func:`quat_exp`), ``omega* = wr``,
    ``alpha* = ar`` (3,) in ``q*``'s frame. ``z`` (3,): the integrals [rad s]; ``tmp`` (10,): work."""
    qs = tmp[0:4]
    quat_exp(r, qs)
    rotation_pid(qpos[qadr:qadr + 4], qs, wr, ar, qvel, dadr, z, kp, kd, ki, v, e, tmp[4:10])


@njit(cache=True, inline="always")
def ball_positions(qpos, ball_qpos, ball_row, q):
    """Each ball joint's orientation as its rotation vector [rad] into ``q[ball_row[b]:ball_row[b]+3]``
    (:func:`quat_log` of ``qpos[ball_qpos[b]:ball_qpos[b]+4]``): a ball's coordinates in the law's rows."""
    for b in range(ball_qpos.shape[0]):
        a, c = ball_qpos[b], ball_row[b]
        quat_log(qpos[a:a + 4], q[c:c + 3])
