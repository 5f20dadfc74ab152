"""The balance task of the ground law (:attr:`limbctl.control.ground.GroundParams.balance_task` ``COM``): rows of the one
allocation (:func:`limbctl.control.ground.ground_allocation`) with the contact constraint, each with a slack
unknown, above the joints' posture and below the dynamics (Righetti et al. 2013's weighted whole-body inverse
dynamics; Herzog et al. 2016's priorities by weights).

* :func:`balance_targets`: the rows' coefficients of each stance edge's force and their targets: the centre of
  mass's horizontal acceleration toward a PD on the reference posture's, its ZMP held in the stance contacts, and
  the centroidal angular momentum's rate toward the reference's (Orin & Goswami 2013; Wensing & Orin 2016).
* :func:`task_rows`: those rows in the allocation's unknowns, each stance edge's force MuJoCo's soft contact's.
* :data:`GIVE_HOLD`: a joint the task overrides holds its PID integral (the period kernels', ``law.py`` and
  ``pair_law.py``).

Below :mod:`limbctl.control.ground` (which calls it and re-exports :class:`BalanceTask`); it reads ``mjData`` by the
:class:`~limbctl.control.ground.EfcLayout`'s offsets through :mod:`limbctl.control.mjdata`."""

from __future__ import annotations

import enum
import math

from numba import carray, njit

from limbctl.control.mjdata import _i4, _ptr_f8, _ptr_i4, _u8
from limbctl.mjlib import mj_comVel, mj_jacSubtreeCom, mj_subtreeVel


class BalanceTask(enum.Enum):
    """A balance task of the allocation with the contact constraint (:attr:`GroundParams.balance_task`,
    :func:`balance_targets`; ``--balance-task``)."""

    NONE = "none"
    """None: the posture's PIDs and the root's alone (the law before it, bit for bit)."""
    COM = "com"
    """The centre of mass's horizontal acceleration (Newton: the stance forces' horizontal sum over the mass) toward
    a PD on the reference posture's centre of mass (:attr:`GroundParams.com_frequency`), its desired ZMP held inside
    the stance contacts by :attr:`GroundParams.zmp_margin` (the capture point's support, Pratt et al. 2006;
    Stephens & Atkeson 2010), and the centroidal angular momentum's rate toward the reference motion's momentum
    (``h_G' = h_ref' - k (h_G - h_ref)``, ``h_ref = A_G(q) q'*``; Orin & Goswami 2013, Wensing & Orin 2016;
    :attr:`GroundParams.angmom_rate`): rows of the allocation with slack unknowns weighted
    :attr:`GroundParams.com_weight` / :attr:`GroundParams.angmom_weight`, above the joints' give (priority over the
    posture, Righetti et al. 2013's weighted whole-body inverse dynamics), below the dynamics (equalities)."""


NT = 5
"""Rows of the balance task (:func:`balance_targets`): the centre of mass's two horizontal accelerations, the
centroidal angular momentum's three rates."""
BAL_COM, BAL_VEL, BAL_ERR, BAL_ACC, BAL_ZMP, BAL_SAT, BAL_ANGMOM, BAL_PREV, BAL_HREF = 0, 3, 6, 8, 10, 12, 13, 16, 17
"""Slots of :attr:`GroundArrays.balance`: the centre of mass [m] (3, world), its velocity [m/s] (3), its error
to the reference posture's (2, horizontal), the desired acceleration [m/s^2] (2, after the ZMP's clamp), the desired
ZMP [m] (2), 1 when the ZMP was clamped (with :attr:`GroundParams.zmp_soft` > 0: when it lay past the band's
inner edge, the smooth saturation acting), the centroidal angular momentum [kg m^2/s] (3), 1 once ``jac_prev`` and
the reference's momentum hold a period's, the reference's centroidal angular momentum ``A_G(q) q'*`` [kg m^2/s]
(3)."""
NB = 20

GIVE_HOLD = 0.1
""":attr:`BalanceTask.COM`: a joint whose acceleration give ``|g|`` exceeds this [rad/s^2] holds its PID integral
for the period (conditional integration, Astrom & Hagglund 2006 sec. 3.5, as where its muscles saturate): the
balance task overrides the posture there, and an integral wound up against it grew the give without bound
(standing, 10 rad/s^2 after 0.3 s and 42 after 2 s, the joints held 0.1 deg off). The contact constraint alone gives
~1e-3 rad/s^2 standing (its runs are unchanged: the hold applies with the balance task only)."""

ZMP_MIN_HEIGHT = 0.05
"""The centre of mass's least height over the stance contacts' mean [m] for the ZMP's clamp of
:func:`balance_targets` (the linear inverted pendulum's ``w^2 = g / z_c``, Kajita et al. 2003, grows without bound
as ``z_c`` falls): below it (a body lying on the floor, never a stance) the centre of mass's PD acceleration is
taken unclamped. 5 cm, a tenth of the avatar's lowest stance centre of mass (~0.5 m squatting) and far below its
standing ~0.95 m."""


@njit(cache=True, inline="always")
def _row_of(dof, dof_ctl, dep_master, slope):
    """The law's row of ``dof`` and its factor: ``dof_ctl``'s (1), an equality-coupled DOF's master's (its slope),
    or ``(-1, 0)`` for a DOF of no row."""
    r, t = dof_ctl[dof], 1.0
    if r < 0:
        r, t = dep_master[dof], slope[dof]
    return r, t


@njit(cache=True, inline="always")
def _held(z, b0, b1, soft):
    """The desired ZMP coordinate ``z`` held in ``[b0, b1]`` [m]: ``soft`` 0 the hard clamp ``min(max(z, b0), b1)``;
    ``soft`` > 0 (:attr:`GroundParams.zmp_soft`) a smooth saturation (ours, ad hoc: no source; a C^2 stand-in for the
    clamp, measured on the throw in README "The lean corrected in the loop"), ``z`` itself inside ``[b0 + s, b1 - s]``
    and ``e + s tanh((z - e) / s)`` beyond an inner edge ``e`` (``s = min(soft, (b1 - b0) / 2)``): it meets the
    identity with its first two derivatives (``tanh x = x - x^3/3 + ...``) and tends to the bound, so the
    answer's slope in the state is continuous where the clamp's jumps from 1 to 0."""
    if soft <= 0.0:
        return min(max(z, b0), b1)
    s = min(soft, 0.5 * (b1 - b0))
    if s <= 0.0:
        return b0
    e = b1 - s
    if z > e:
        return e + s * math.tanh((z - e) / s)
    e = b0 + s
    if z < e:
        return e + s * math.tanh((z - e) / s)
    return z


@njit(cache=True, inline="always")
def balance_targets(ma, da, lay, GW, GP, rows, J, nk, dof_ctl, dep_master, slope):
    """The balance task's coefficients ``GW.task_cols`` and targets ``GW.task_target`` (:class:`BalanceTask` ``COM``;
    ``mj_step1`` current), its state into ``GW.balance`` (:data:`BAL_COM` ...).

    * **Centre of mass** (rows 0, 1): with residuals off only the contacts and gravity act on the body, so its
      centre of mass accelerates by ``c'' = g + (1/m) sum_k u_k f_k`` (Newton; ``u_k`` the edge's world direction,
      the root's translational rows of its column: ``J_c^T f`` on the free joint's world-frame DOFs): the row's
      coefficient of ``f_k`` is ``u_k / m`` (x, y), exact at the period's state, no ``J_com'`` term needed. Its
      target: a PD toward the reference posture's centre of mass, ``a = J_com q''* + J_com' q' + K_p e_c + K_d e_c'``
      with ``e_c = J_com (q* - q)`` and ``e_c' = J_com (q*' - q')`` (``J_com`` MuJoCo's ``mj_jacSubtreeCom`` of the
      root's subtree, the rows' errors ``GW.row_err``/``row_rate`` and reference accelerations ``GW.row_acc``
      projected as ``tau`` is: the reference posture's centre of mass to first order, its feedforward's
      ``J_com' q'`` by the Jacobian's change over the last period, :attr:`GroundConsts.period`), then its ZMP on the
      linear inverted pendulum, ``p = c - a z_c / |g|`` (Kajita et al. 2003; ``z_c`` the centre of mass over the
      contacts' mean height, at least :data:`ZMP_MIN_HEIGHT`), held in the box of the contact points shrunk by
      :attr:`GroundParams.zmp_margin` (hard, or saturated smoothly over :attr:`GroundParams.zmp_soft`:
      :func:`_held`) and the acceleration that of the held ZMP (the support's limit, Pratt et
      al. 2006's capture region; Stephens & Atkeson 2010).
    * **Centroidal angular momentum** (rows 2-4, :attr:`GroundParams.angmom_weight` > 0): ``h_G' = sum_k
      (p_k - c) x u_k f_k`` (Orin & Goswami 2013; gravity acts at ``c``), ``p_k`` the edge's contact point
      (``mjContact.pos`` by ``efc_id``); target ``h_ref' - k (h_G - h_ref)`` (:attr:`GroundParams.angmom_rate`;
      ``h_G`` MuJoCo's ``subtree_angmom`` of the root, about the subtree's centre of mass, world frame,
      ``mj_subtreeVel``), ``h_ref = A_G(q) q'*`` the reference velocities' centroidal momentum at the current
      posture (Orin & Goswami 2013's centroidal momentum matrix ``A_G``, applied by one ``mj_comVel`` + ``mj_subtreeVel`` pass
      with ``qvel`` set to the rows' reference velocities ``q' + GW.row_rate``, then restored and both rerun; Wensing & Orin 2016's
      momentum reference), ``h_ref'`` its change over the last period. A motion's own swing (an arm's wave) is then
      the momentum the task asks for, not one it damps; standing (``q'* = 0``) it is the damping ``-k h_G``."""
    rb = GP.root_body
    nv = dof_ctl.shape[0]
    qvel = carray(_ptr_f8(_u8(da + lay.qvel)), nv)
    com = carray(_ptr_f8(_u8(da + lay.subtree_com)), 3 * (rb + 1))
    lin = carray(_ptr_f8(_u8(da + lay.subtree_linvel)), 3 * (rb + 1))
    ang = carray(_ptr_f8(_u8(da + lay.subtree_angmom)), 3 * (rb + 1))
    err, rate, acc, P, tgt, BAL = GW.row_err, GW.row_rate, GW.row_acc, GW.task_cols, GW.task_target, GW.balance
    qs = GW.qvel_save
    for dof in range(nv):  # h_ref = A_G(q) q'*: the reference's velocities for one pass
        qs[dof] = qvel[dof]
        r, t = _row_of(dof, dof_ctl, dep_master, slope)
        if r >= 0:
            qvel[dof] += t * rate[r]
    mj_comVel(ma, da)  # cvel, which mj_subtreeVel reads, at the reference's velocities
    mj_subtreeVel(ma, da)
    hr0, hr1, hr2 = ang[3 * rb], ang[3 * rb + 1], ang[3 * rb + 2]
    for dof in range(nv):
        qvel[dof] = qs[dof]
    mj_comVel(ma, da)  # the state's own again (the same values: the same arithmetic on the same qvel)
    mj_subtreeVel(ma, da)
    jac, jp = GW.jac_com, GW.jac_prev
    mj_jacSubtreeCom(ma, da, jac.ctypes.data, rb)
    nefc = _i4(da + lay.nefc)
    efc_id = carray(_ptr_i4(_u8(da + lay.efc_id)), nefc)
    con = _u8(da + lay.contact)
    ec0, ec1, ed0, ed1, ff0, ff1 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for dof in range(nv):
        r, t = _row_of(dof, dof_ctl, dep_master, slope)
        if r < 0:
            continue
        ec0 += jac[0, dof] * t * err[r]
        ec1 += jac[1, dof] * t * err[r]
        ed0 += jac[0, dof] * t * rate[r]
        ed1 += jac[1, dof] * t * rate[r]
        ff0 += jac[0, dof] * t * acc[r]
        ff1 += jac[1, dof] * t * acc[r]
    c0, c1, c2 = com[3 * rb], com[3 * rb + 1], com[3 * rb + 2]
    hd0, hd1, hd2 = 0.0, 0.0, 0.0
    if BAL[BAL_PREV] > 0.0 and GP.period > 0.0:  # J_com' q' and h_ref' by their change over the period
        for i in range(2):
            jq = 0.0
            for dof in range(nv):
                jq += (jac[i, dof] - jp[i, dof]) * qvel[dof]
            if i == 0:
                ff0 += jq / GP.period
            else:
                ff1 += jq / GP.period
        hd0 = (hr0 - BAL[BAL_HREF]) / GP.period
        hd1 = (hr1 - BAL[BAL_HREF + 1]) / GP.period
        hd2 = (hr2 - BAL[BAL_HREF + 2]) / GP.period
    for i in range(3):
        for dof in range(nv):
            jp[i, dof] = jac[i, dof]
    BAL[BAL_PREV] = 1.0
    BAL[BAL_HREF], BAL[BAL_HREF + 1], BAL[BAL_HREF + 2] = hr0, hr1, hr2
    a0 = ff0 + GP.com_kp * ec0 + GP.com_kd * ed0
    a1 = ff1 + GP.com_kp * ec1 + GP.com_kd * ed1
    lo0, hi0, lo1, hi1, zs = math.inf, -math.inf, math.inf, -math.inf, 0.0
    n_c = J.shape[0] - 6
    inv_m = 1.0 / GP.mass
    for k in range(nk):
        p = carray(_ptr_f8(con + efc_id[rows[k]] * lay.contact_size + lay.contact_pos), 3)
        lo0, hi0, lo1, hi1 = min(lo0, p[0]), max(hi0, p[0]), min(lo1, p[1]), max(hi1, p[1])
        zs += p[2]
        u0, u1, u2 = J[n_c, k], J[n_c + 1, k], J[n_c + 2, k]
        r0, r1, r2 = p[0] - c0, p[1] - c1, p[2] - c2
        P[0, k], P[1, k] = u0 * inv_m, u1 * inv_m
        P[2, k], P[3, k], P[4, k] = r1 * u2 - r2 * u1, r2 * u0 - r0 * u2, r0 * u1 - r1 * u0
    sat = 0.0
    zmp0, zmp1 = c0, c1
    if nk > 0:
        h = c2 - zs / nk
        if h > ZMP_MIN_HEIGHT:  # the pendulum's ZMP held in the contacts' box
            w2 = GP.gravity / h
            mg = GP.zmp_margin
            zmp0, zmp1 = c0 - a0 / w2, c1 - a1 / w2
            b0, b1 = lo0 + mg, hi0 - mg
            if b0 > b1:
                b0 = b1 = 0.5 * (lo0 + hi0)
            q0 = _held(zmp0, b0, b1, GP.zmp_soft)
            b0, b1 = lo1 + mg, hi1 - mg
            if b0 > b1:
                b0 = b1 = 0.5 * (lo1 + hi1)
            q1 = _held(zmp1, b0, b1, GP.zmp_soft)
            if q0 != zmp0 or q1 != zmp1:
                sat = 1.0
            zmp0, zmp1 = q0, q1
            a0, a1 = w2 * (c0 - zmp0), w2 * (c1 - zmp1)
    k_h = GP.am_rate
    tgt[0], tgt[1] = a0, a1
    tgt[2] = hd0 - k_h * (ang[3 * rb] - hr0)
    tgt[3] = hd1 - k_h * (ang[3 * rb + 1] - hr1)
    tgt[4] = hd2 - k_h * (ang[3 * rb + 2] - hr2)
    for i in range(3):
        BAL[BAL_COM + i] = com[3 * rb + i]
        BAL[BAL_VEL + i] = lin[3 * rb + i]
        BAL[BAL_ANGMOM + i] = ang[3 * rb + i]
    BAL[BAL_ERR], BAL[BAL_ERR + 1] = ec0, ec1
    BAL[BAL_ACC], BAL[BAL_ACC + 1] = a0, a1
    BAL[BAL_ZMP], BAL[BAL_ZMP + 1] = zmp0, zmp1
    BAL[BAL_SAT] = sat


@njit(cache=True, inline="always")
def task_rows(da, lay, rows, J, nk, stance, v, n_c, nu, n_res, n_t, P, tgt, m0, Ag, bb):
    """The balance task's rows ``nr .. nr + n_t - 1`` of ``Ag``, ``bb`` (:func:`balance_targets`), each stance
    edge's force MuJoCo's ``D_k (aref_k - J_k a)`` as in :func:`constraint_columns`::

        sum_k P_tk D_k (aref_k - J_k a) - e_t = target_t

    (``a`` the joints' ``v + g``, the root's ``s``; ``e_t`` the row's slack, column ``m0 + t``): the row in the
    unknowns ``s`` and ``g``, the known part on the right."""
    nr = J.shape[0]
    m = Ag.shape[1]
    nefc = _i4(da + lay.nefc)
    Dv = carray(_ptr_f8(_u8(da + lay.efc_D)), nefc)
    aref = carray(_ptr_f8(_u8(da + lay.efc_aref)), nefc)
    s0, g0 = nu + nk, nu + nk + 6 + n_res
    for t in range(n_t):
        i = nr + t
        for j in range(m):
            Ag[i, j] = 0.0
        Ag[i, m0 + t] = -1.0
        rhs = tgt[t]
        for k in range(nk):
            if stance[k] == 0.0 or P[t, k] == 0.0:
                continue
            e = rows[k]
            d = Dv[e]
            f0 = aref[e]
            for c in range(n_c):
                f0 -= J[c, k] * v[c]
            rhs -= P[t, k] * d * f0
            pd = P[t, k] * d
            for q in range(6):
                Ag[i, s0 + q] -= pd * J[n_c + q, k]
            for c in range(n_c):
                Ag[i, g0 + c] -= pd * J[c, k]
        bb[i] = rhs
