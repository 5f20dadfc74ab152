"""The kernels over (model arrays, data arrays) of a :class:`~limbctl.plants.mujoco_model.MuJoCoModel`:
what the law reads the model through. None keeps state of its own.

What the control law needs at the current state, per control period:

* **Inverse dynamics** on the controlled DOFs,
  ``tau_c = T^T (M(q) v + h D v + qfrc_bias - qfrc_passive)`` with
  ``v = T v_c + (curvature of the couplings)``. ``T`` ``(nv, n_c)`` maps the
  controlled DOFs' accelerations to all DOFs: 1 on each controlled DOF, the
  slope ``dq_dep/dq_indep`` of a ``mjEQ_JOINT`` polynomial on the dependent DOF
  (so ``T^T`` removes the equality's constraint forces by virtual work), 0 on
  DOFs no muscle crosses. ``h D v`` (``h`` the timestep, ``D`` the DOF damping)
  is there because MuJoCo's Euler integrator treats joint damping implicitly
  (the ``eulerdamp`` flag): it advances ``qvel`` by ``h (M + h D)^-1 f``, so
  ``qvel`` gains ``h v`` exactly when ``f = (M + h D) v``. (:mod:`limbctl.plants.skeleton`
  disables the flag on its copy instead; here the model's own integration is kept.)
* **Moment arms** ``R_c = T^T R`` with ``R = -actuator_moment^T`` ``(nv, nu)``,
  read from MuJoCo's sparse rows (``moment_rownnz``, ``moment_rowadr``,
  ``moment_colind``; MuJoCo 3.x/4).
* **Muscle force, affine in activation**: ``F = F_p + G a`` with
  ``G = -mju_muscleGain(L, V, lengthrange, acc0, gainprm)`` and
  ``F_p = -mju_muscleBias(L, lengthrange, acc0, biasprm)`` at the actuator's
  ``actuator_length``/``actuator_velocity`` (MuJoCo docs, "Muscles"; the C
  functions are called by symbol, so the curves are MuJoCo's own).

Sign convention (limbctl's, :mod:`limbctl.plants.plant`): MuJoCo's ``actuator_moment``
is ``dl/dq`` and its muscle force is negative (pulling); here ``r = -dl/dq`` and
``F = -force >= 0``, so the generalized force ``qfrc_actuator = R F`` is the same.

**Activation** (MuJoCo's ``mju_muscleDynamics``, after Millard et al. 2013,
J. Biomech. Eng. 135:021005, eq. 4 with the activation-dependent time constants):
``da/dt = (u - a) / tau`` with ``u = clip(ctrl, 0, 1)`` (``ctrl`` first clamped to
``ctrlrange``), ``tau = tau_act (0.5 + 1.5 a~)`` when ``u > a`` and
``tau_deact / (0.5 + 1.5 a~)`` otherwise, ``a~ = clip(a, 0, 1)``; with a smoothing
width ``dynprm[2] > 0`` the switch is MuJoCo's quintic sigmoid
``tau = tau_d + (tau_a - tau_d) sigmoid((u - a)/width + 1/2)``. The Euler
integrator advances ``a += h da/dt`` per timestep (then clamps to ``actrange``
if ``actlimited``). ``actearly`` makes a step's force use the activation after
that step. :func:`activation_after` predicts the activation after ``n_sub``
timesteps with the excitation held; :func:`activation_bounds` turns
``e_lo <= e <= e_hi`` into the box on the next activation; :func:`excitation_for`
inverts it.

:func:`evaluate` is the Python-level evaluation of the terms (tests, inspection).
"""

from __future__ import annotations

from collections import namedtuple
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit, types

from limbctl.mjlib import (  # also loads MuJoCo's C library into LLVM's symbol table
    mj_comPos,
    mj_kinematics,
    mj_mulM,
    mj_tendon,
    mj_transmission,
)
from limbctl.plants.mujoco_model import MJ_MINVAL, MuJoCoModel

_F8 = types.float64
_P = types.uint64
mju_muscleGain = types.ExternalFunction("mju_muscleGain", _F8(_F8, _F8, _P, _F8, _P))
"""``mju_muscleGain(len, vel, lengthrange*, acc0, prm*)``: force per unit activation (negative) [N]."""
mju_muscleBias = types.ExternalFunction("mju_muscleBias", _F8(_F8, _P, _F8, _P))
"""``mju_muscleBias(len, lengthrange*, acc0, prm*)``: passive force (negative) [N]."""
mj_step = types.ExternalFunction("mj_step", types.void(_P, _P))
"""``mj_step(m, d)``: one whole timestep (the bare baseline of :mod:`limbctl.experiments.myo_elbow`)."""


# --- the arrays the kernels read, by name ----------------------------------------------------------
# Numba named tuples: a kernel reads ``MD.dof_ctl`` where it read ``MD[2]`` (the same compiled code;
# the classes live at module level so Numba's cache can name their types).

ModelArrays = namedtuple("ModelArrays", (
    "controlled", "controlled_qpos", "dof_ctl", "dep_master", "dep_master_dof", "dep_master_qpos",
    "dep_master_qpos0", "dep_poly", "damping", "e_lo", "e_hi", "tau_act", "tau_deact", "smooth", "act_adr",
    "act_limited", "act_lo", "act_hi", "lengthrange", "acc0", "gainprm", "biasprm", "ball_qpos", "ball_row"))
"""A :class:`~limbctl.plants.mujoco_model.MuJoCoModel`'s arrays as the compiled law reads them
(:func:`model_arrays`): each field the model's attribute of that name, except ``dep_master_dof``
``(nv,)``: the DOF address of each dependent DOF's independent joint (0 elsewhere); ``ball_qpos, ball_row``
``(n_b,)``: the controlled ball joints' quaternion addresses and first rows (empty: none)."""

DataArrays = namedtuple("DataArrays", (
    "qpos", "qvel", "act", "ctrl", "qfrc_bias", "qfrc_passive", "actuator_length", "actuator_velocity",
    "actuator_moment", "moment_rownnz", "moment_rowadr", "moment_colind"))
"""``MjData``'s arrays of the same names (views of its buffers, stable over its life; :func:`data_arrays`)."""


def model_arrays(model: MuJoCoModel, dep_master_dof: np.ndarray, dof_ctl: np.ndarray | None = None) -> ModelArrays:
    """The model's arrays in a :class:`ModelArrays` (``dof_ctl``: the law's own, e.g. extended by a free
    root's rows, :func:`limbctl.control.ground.extended_dof_ctl`; default the model's)."""
    return ModelArrays(
        model.controlled, model.controlled_qpos, model.dof_ctl if dof_ctl is None else dof_ctl, model.dep_master,
        dep_master_dof, model.dep_master_qpos, model.dep_master_qpos0, model.dep_poly, model.damping, model.e_lo,
        model.e_hi, model.tau_act, model.tau_deact, model.smooth, model.act_adr, model.act_limited, model.act_lo,
        model.act_hi, model.lengthrange, model.acc0, model.gainprm, model.biasprm, model.ball_qpos, model.ball_row)


def data_arrays(d: mujoco.MjData) -> DataArrays:
    """``d``'s arrays in a :class:`DataArrays`."""
    return DataArrays(d.qpos, d.qvel, d.act, d.ctrl, d.qfrc_bias, d.qfrc_passive, d.actuator_length,
                      d.actuator_velocity, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind)


# --- kernels over (model arrays, data arrays) ------------------------------------------------------

@njit(cache=True, inline="always")
def muscle_terms(L, V, lengthrange, acc0, gainprm, biasprm, G, Fp):
    """``G = -mju_muscleGain``, ``F_p = -mju_muscleBias`` [N] of each muscle at length ``L`` [m] and
    velocity ``V`` [m/s] (``actuator_length/velocity``), ``(nu,)`` out (MuJoCo's muscle model)."""
    for j in range(G.shape[0]):
        lr = lengthrange.ctypes.data + 16 * j
        G[j] = -mju_muscleGain(L[j], V[j], lr, acc0[j], gainprm.ctypes.data + 80 * j)
        Fp[j] = -mju_muscleBias(L[j], lr, acc0[j], biasprm.ctypes.data + 80 * j)


@njit(cache=True, inline="always")
def controlled_terms(ma, da, controlled, dof_ctl, dep_master, dep_master_dof, slope, curv2, damp_h, damping,
                     qfrc_bias, qfrc_passive, qvel, v_c, moment, rownnz, rowadr, colind, vfull, Mv, tau_c, R_c):
    """Inverse dynamics and moment arms on the controlled DOFs at the current state.

    ``tau_c = T^T (M vfull + damp_h D vfull + qfrc_bias - qfrc_passive)`` [N m] ``(n_c,)`` out, with
    ``vfull = T v_c + curvature`` ``(nv,)`` (work); ``R_c = T^T (-actuator_moment^T)`` [m] ``(n_c, nu)``
    out. ``curv2[d]``: the coupling's second derivative ``d2q_d/dq_m2``; ``dep_master_dof[d]``: the DOF
    address of ``d``'s independent joint. ``mj_step1`` must have run for the state (``qM``,
    ``qfrc_bias``, ``qfrc_passive``, ``actuator_moment`` current). ``Mv`` ``(nv,)``: work.
    (:func:`inverse_dynamics` and the moment arms written dense; :func:`moment_arms_at_rows` writes them at
    their rows only.)
    """
    inverse_dynamics(ma, da, dof_ctl, dep_master, dep_master_dof, slope, curv2, damp_h, damping, qfrc_bias,
                     qfrc_passive, qvel, v_c, vfull, Mv, tau_c)
    R_c[:, :] = 0.0
    for j in range(rownnz.shape[0]):
        for k in range(rowadr[j], rowadr[j] + rownnz[j]):
            dof = colind[k]
            c = dof_ctl[dof]
            if c >= 0:
                R_c[c, j] -= moment[k]
            elif dep_master[dof] >= 0:
                R_c[dep_master[dof], j] -= slope[dof] * moment[k]


@njit(cache=True, inline="always")
def inverse_dynamics(ma, da, dof_ctl, dep_master, dep_master_dof, slope, curv2, damp_h, damping, qfrc_bias,
                     qfrc_passive, qvel, v_c, vfull, Mv, tau_c):
    """The inverse dynamics ``tau_c`` ``(nr,)`` [N m] of :func:`controlled_terms` alone (its arguments)."""
    nv = vfull.shape[0]
    for dof in range(nv):
        c = dof_ctl[dof]
        if c >= 0:
            vfull[dof] = v_c[c]
        elif dep_master[dof] >= 0:
            qdm = qvel[dep_master_dof[dof]]
            vfull[dof] = slope[dof] * v_c[dep_master[dof]] + curv2[dof] * qdm * qdm
        else:
            vfull[dof] = 0.0
    mj_mulM(ma, da, Mv.ctypes.data, vfull.ctypes.data)
    for c in range(tau_c.shape[0]):
        tau_c[c] = 0.0
    for dof in range(nv):
        f = Mv[dof] + damp_h * damping[dof] * vfull[dof] + qfrc_bias[dof] - qfrc_passive[dof]
        c = dof_ctl[dof]
        if c >= 0:
            tau_c[c] += f
        elif dep_master[dof] >= 0:
            tau_c[dep_master[dof]] += slope[dof] * f


@njit(cache=True, inline="always")
def moment_arms_at_rows(moment, rownnz, rowadr, colind, dof_ctl, dep_master, slope, cnt, rows, R_c):
    """The moment arms ``R_c`` of :func:`controlled_terms` written at each muscle's rows only, and those rows, in
    one pass over MuJoCo's sparse moment arms (``moment_rownnz``, ``moment_rowadr``, ``moment_colind``: muscle
    ``j``'s DOFs, each DOF's row ``dof_ctl`` or its independent joint's, ``dep_master``): ``rows[j, :cnt[j]]``
    ascending, without repeats (``rows`` ``(nu, nr)``, ``cnt`` ``(nu,)`` int64; ``R_c`` is zero at the other rows
    whatever the moment arms' values). An entry
    is zeroed when its row is first met, then summed over the moment arms in the same order as
    :func:`controlled_terms` sums it, so it is that function's to the bit; ``R_c``'s other entries (zero
    there) are not written. The full body's ``R_c`` is ``(77, 416)`` with ~3.2 rows a muscle."""
    for j in range(rownnz.shape[0]):
        n = 0
        for k in range(rowadr[j], rowadr[j] + rownnz[j]):
            dof = colind[k]
            i = dof_ctl[dof]
            f = moment[k]
            if i < 0:
                i = dep_master[dof]
                if i < 0:
                    continue
                f = slope[dof] * moment[k]
            p = n  # insertion into the sorted list (the DOFs mostly come in their rows' order)
            while p > 0 and rows[j, p - 1] > i:
                p -= 1
            if not (p > 0 and rows[j, p - 1] == i):
                for q in range(n, p, -1):
                    rows[j, q] = rows[j, q - 1]
                rows[j, p] = i
                n += 1
                R_c[i, j] = 0.0
            R_c[i, j] -= f
        cnt[j] = n


@njit(cache=True, inline="always")
def dependent_curvature(qpos, dep_master, dep_master_qpos, dep_master_qpos0, dep_poly, slope, curv2):
    """``slope[d] = dq_d/dq_m`` and ``curv2[d] = d2q_d/dq_m2`` of each dependent DOF at ``qpos`` (0 elsewhere)."""
    for dof in range(slope.shape[0]):
        slope[dof] = 0.0
        curv2[dof] = 0.0
        if dep_master[dof] >= 0:
            x = qpos[dep_master_qpos[dof]] - dep_master_qpos0[dof]
            c = dep_poly[dof]
            slope[dof] = c[1] + x * (2.0 * c[2] + x * (3.0 * c[3] + x * 4.0 * c[4]))
            curv2[dof] = 2.0 * c[2] + x * (6.0 * c[3] + x * 12.0 * c[4])


STIFFNESS_EPS = 1e-6
"""Half-step of the central differences in :func:`stiffness_rows` [rad]: truncation ``O(eps^2)``
and rounding ``~1e-16 |tau| / eps`` both far below the 1e-6 relative tolerance the law reaches
the target to."""


@njit(cache=True, inline="always")
def stiffness_rows(ma, da2, qpos, qvel, qpos2, alen2, moment2, rownnz2, rowadr2, colind2, cq, dof_ctl,
                   dep_master, dep_qpos, dep_qpos0, dep_master_qpos, dep_master_qpos0, dep_poly, lengthrange, acc0,
                   gainprm, biasprm, kt, slope2, curv2, V2, G2, Fp2, krow, k0):
    """Joint stiffness affine in the next activations: ``K_c = k0_c + sum_j krow_cj a'_j`` [N m/rad]
    on each controlled DOF ``c`` with a target ``kt[c] > 0`` (rows of the others are left as they are).

    With the muscle torque ``tau_c = sum_j R_cj(q) F_j(q, qd, a)`` and ``F = F_p + G a`` (MuJoCo's
    bias and gain), the stiffness ``K = -d tau / d q`` at frozen activation (Hogan 1985, J. Dyn. Syst.
    Meas. Control 107:1; as co-activation sets it, Cruz Ruiz et al. 2014) is
    ``K_c = -sum_j (dR_cj/dq_c F_j + R_cj dF_j/dq_c)``: the geometric term of the moment arm's change
    and the muscles' own ``R (dF/dl) R``, both affine in ``a``. Here
    ``krow_cj = -d(R_cj G_j)/dq_c`` and ``k0_c = -d(sum_j R_cj F_p,j)/dq_c`` by central differences
    (:data:`STIFFNESS_EPS`) of MuJoCo's own moment arms and muscle curves: ``qpos2`` is set to ``qpos``
    with ``q_c`` moved (its equality-coupled dependents moved along their couplings), and MuJoCo's
    position stages (``mj_kinematics``, ``mj_comPos``, ``mj_tendon``, ``mj_transmission``) run on
    the scratch data ``da2`` (whose ``qpos``, ``actuator_length`` and sparse moment are ``qpos2``,
    ``alen2``, ``moment2``...). The velocity is held: ``V = -R^T qd`` at the moved pose. The DOF
    moved is the controlled one; cross terms ``d tau_c / d q_c'`` are not formed.
    ``dep_qpos[d]``: ``qpos`` address of dependent DOF ``d``. ``slope2, curv2, V2, G2, Fp2``: work.
    """
    n_c = kt.shape[0]
    nu = G2.shape[0]
    eps = STIFFNESS_EPS
    for c in range(n_c):
        if not kt[c] > 0.0:
            continue
        for j in range(nu):
            krow[c, j] = 0.0
        k0[c] = 0.0
        for side in range(2):
            sgn = 1.0 if side == 0 else -1.0
            for i in range(qpos.shape[0]):
                qpos2[i] = qpos[i]
            qpos2[cq[c]] = qpos[cq[c]] + sgn * eps
            dependent_curvature(qpos2, dep_master, dep_master_qpos, dep_master_qpos0, dep_poly, slope2, curv2)
            for dof in range(dep_master.shape[0]):
                if dep_master[dof] == c:
                    x = qpos2[dep_master_qpos[dof]] - dep_master_qpos0[dof]
                    p = dep_poly[dof]
                    qpos2[dep_qpos[dof]] = dep_qpos0[dof] + p[0] + x * (p[1] + x * (p[2] + x * (p[3] + x * p[4])))
            mj_kinematics(ma, da2)
            mj_comPos(ma, da2)
            mj_tendon(ma, da2)
            mj_transmission(ma, da2)
            for j in range(nu):  # actuator velocity at the moved pose, qd held (MuJoCo: moment . qvel)
                acc = 0.0
                for k in range(rowadr2[j], rowadr2[j] + rownnz2[j]):
                    acc += moment2[k] * qvel[colind2[k]]
                V2[j] = acc
            muscle_terms(alen2, V2, lengthrange, acc0, gainprm, biasprm, G2, Fp2)
            w = -sgn / (2.0 * eps)
            for j in range(nu):
                r = 0.0  # R_cj = -(dl_j/dq_c + sum of coupled dependents' slope dl_j/dq_d)
                for k in range(rowadr2[j], rowadr2[j] + rownnz2[j]):
                    dof = colind2[k]
                    if dof_ctl[dof] == c:
                        r -= moment2[k]
                    elif dep_master[dof] == c:
                        r -= slope2[dof] * moment2[k]
                krow[c, j] += w * r * G2[j]
                k0[c] += w * r * Fp2[j]


# --- activation over one control period ------------------------------------------------------------

@njit(cache=True, inline="always")
def _sigmoid(x):
    """MuJoCo's ``mju_sigmoid``: the quintic smoothstep ``x^3 (6x^2 - 15x + 10)`` on [0, 1]."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


@njit(cache=True, inline="always")
def activation_rate(u, a, tau_a, tau_d, smooth):
    """``da/dt`` [1/s] of MuJoCo's ``mju_muscleDynamics`` (Millard et al. 2013) for a clamped control ``u``."""
    ac = min(max(a, 0.0), 1.0)
    ta = tau_a * (0.5 + 1.5 * ac)
    td = tau_d / (0.5 + 1.5 * ac)
    du = u - a
    if smooth < MJ_MINVAL:
        tau = ta if du > 0.0 else td
    else:
        tau = td + (ta - td) * _sigmoid(du / smooth + 0.5)
    return du / max(MJ_MINVAL, tau)


@njit(cache=True, inline="always")
def activation_after(a, e, h, n_sub, tau_a, tau_d, smooth, limited, lo, hi):
    """The activation after ``n_sub`` Euler timesteps ``h`` [s] with excitation ``e`` held (MuJoCo's
    ``ctrl``, already within ``ctrlrange``): ``a += h da/dt``, clamped to ``[lo, hi]`` if ``limited``."""
    u = min(max(e, 0.0), 1.0)
    for _ in range(n_sub):
        a = a + h * activation_rate(u, a, tau_a, tau_d, smooth)
        if limited:
            a = min(max(a, lo), hi)
    return a


@njit(cache=True, inline="always")
def activation_bounds(act, act_adr, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, limited, act_lo, act_hi,
                      lo, hi, a_now):
    """Box ``lo <= a' <= hi`` ``(nu,)`` out on the activations after one control period of ``n_sub``
    timesteps: the activations that ``e_lo`` and ``e_hi`` would reach (the map is increasing in
    ``e``). ``a_now`` ``(nu,)`` out: the current activations."""
    for j in range(lo.shape[0]):
        a = act[act_adr[j]]
        a_now[j] = a
        lo[j] = activation_after(a, e_lo[j], h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                 act_hi[j])
        hi[j] = activation_after(a, e_hi[j], h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                 act_hi[j])


@njit(cache=True, inline="always")
def excitation_for(a_next, a_now, e_lo, e_hi, h, n_sub, tau_a, tau_d, smooth, limited, act_lo, act_hi, e):
    """Invert :func:`activation_after`: the excitation ``e`` ``(nu,)`` out that brings ``a_now`` to
    ``a_next`` in ``n_sub`` timesteps ``h``, within ``[e_lo, e_hi]``.

    One hard-switching Euler step (``n_sub == 1``, no smoothing) is inverted in closed form:
    ``e = a + (a' - a) tau / h`` with ``tau`` the activation (``a' > a``) or deactivation constant
    at ``a``. Otherwise the increasing map is solved by the Illinois variant of regula falsi
    (Dowell & Jarratt 1971) on the bracket ``[e_lo, e_hi]``, from the one-step closed form over
    ``n_sub h`` as the first guess, to ``|a_n(e) - a'| <= 1e-14`` (or a bracket of 1e-15).
    """
    for j in range(e.shape[0]):
        a = a_now[j]
        target = a_next[j]
        ac = min(max(a, 0.0), 1.0)
        if target > a:
            tau = tau_a[j] * (0.5 + 1.5 * ac)
        else:
            tau = tau_d[j] / (0.5 + 1.5 * ac)
        if n_sub == 1 and smooth[j] < MJ_MINVAL:
            x = a + (target - a) * max(MJ_MINVAL, tau) / h
        else:
            x0, x1 = e_lo[j], e_hi[j]
            f0 = activation_after(a, x0, h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                  act_hi[j]) - target
            f1 = activation_after(a, x1, h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                  act_hi[j]) - target
            if f0 >= 0.0:
                x = x0
            elif f1 <= 0.0:
                x = x1
            else:
                x = a + (target - a) * max(MJ_MINVAL, tau) / (n_sub * h)  # first guess
                if not (x0 < x < x1):
                    x = x0 - f0 * (x1 - x0) / (f1 - f0)
                side = 0
                for _ in range(100):
                    f = activation_after(a, x, h, n_sub, tau_a[j], tau_d[j], smooth[j], limited[j], act_lo[j],
                                         act_hi[j]) - target
                    if abs(f) <= 1e-14:
                        break
                    if f < 0.0:
                        x0, f0 = x, f
                        if side == -1:
                            f1 *= 0.5
                        side = -1
                    else:
                        x1, f1 = x, f
                        if side == 1:
                            f0 *= 0.5
                        side = 1
                    if x1 - x0 <= 1e-15:
                        break
                    x = x0 - f0 * (x1 - x0) / (f1 - f0)
        e[j] = min(max(x, e_lo[j]), e_hi[j])


# --- Python-level evaluation (tests, inspection) ------------------------------------------------------

@dataclass(frozen=True)
class Terms:
    """What the law needs at one state, on the controlled DOFs.

    Attributes
    ----------
    tau : ndarray ``(n_c,)``
        Joint torque [N m] giving acceleration ``v`` (inverse dynamics).
    moment_arm : ndarray ``(n_c, nu)``
        Moment arms ``R`` [m], ``r = -dl/dq``.
    gain : ndarray ``(nu,)``
        Muscle force per unit activation ``G`` [N].
    passive : ndarray ``(nu,)``
        Passive muscle force ``F_p`` [N].
    """

    tau: np.ndarray
    moment_arm: np.ndarray
    gain: np.ndarray
    passive: np.ndarray


class Work:
    """Scratch arrays of the kernels for one model (allocated once; no state kept between calls); the
    last four are :class:`Terms`' fields of the same names."""

    def __init__(self, model: MuJoCoModel):
        nv, nu, n_c = model.mjmodel.nv, model.nu, model.n_c
        self.vfull = np.zeros(nv)
        self.Mv = np.zeros(nv)
        self.slope = np.zeros(nv)
        self.curv2 = np.zeros(nv)
        self.dep_master_dof = np.where(
            model.dep_master >= 0, model.controlled[np.maximum(model.dep_master, 0)], 0).astype(np.int64)
        self.tau = np.zeros(n_c)
        self.moment_arm = np.zeros((n_c, nu))
        self.gain = np.zeros(nu)
        self.passive = np.zeros(nu)


def evaluate(model: MuJoCoModel, d: mujoco.MjData, v, work: Work | None = None) -> Terms:
    """:class:`Terms` at the state ``d`` (``mj_step1`` has run) for controlled accelerations ``v`` [rad/s^2]."""
    w = work or Work(model)
    m = model.mjmodel
    v = np.ascontiguousarray(np.broadcast_to(np.asarray(v, float), (model.n_c,)))
    dependent_curvature(d.qpos, model.dep_master, model.dep_master_qpos, model.dep_master_qpos0, model.dep_poly,
                        w.slope, w.curv2)
    controlled_terms(m._address, d._address, model.controlled, model.dof_ctl, model.dep_master, w.dep_master_dof,
                     w.slope, w.curv2, model.damp_h, model.damping, d.qfrc_bias, d.qfrc_passive, d.qvel, v,
                     d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind, w.vfull, w.Mv, w.tau,
                     w.moment_arm)
    muscle_terms(d.actuator_length, d.actuator_velocity, model.lengthrange, model.acc0, model.gainprm,
                 model.biasprm, w.gain, w.passive)
    return Terms(w.tau.copy(), w.moment_arm.copy(), w.gain.copy(), w.passive.copy())

