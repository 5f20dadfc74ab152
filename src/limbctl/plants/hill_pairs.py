"""limbctl's Hill antagonist pairs on a MuJoCo body: the second muscle kind of the core plant.

Each controlled hinge has one flexor/extensor pair (:mod:`limbctl.plants.muscle`, paper eq. 1; Thelen 2003
or De Groote 2016 curves) with constant moment arms, first-order activation with ``tau_act`` /
``tau_deact`` (:mod:`limbctl.plants.activation`) and, optionally, short-range stiffness whose reference
lengths are muscle state. MuJoCo is only the rigid-body engine: the muscle torques are written to
``qfrc_applied``. The force is affine in activation, ``F = F_p + G a``, as for MuJoCo's own muscles
(:mod:`limbctl.plants.mujoco_model`), and the same control law drives both
(:class:`limbctl.loop.muscle_loop.MuscleLoop`).

:class:`HillPairs` is the static description (arrays, never changed by a run); :class:`PairState`
the muscles' state (activations, short-range reference lengths), kept apart, next to MuJoCo's
``MjData``. :func:`pair_step` advances the body and the muscles one control period with the
excitations held (compiled; :func:`pair_step_python` is its twin over MuJoCo's Python bindings).
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple
from dataclasses import dataclass

import mujoco
import numpy as np
from numba import njit

from limbctl.plants.activation import activation_at, activation_update, period_decays
from limbctl.errors import LimbctlError
from limbctl.mjlib import mj_step1, mj_step2
from limbctl.plants.muscle import FAST, PR_R1, PR_R2, anchors_at, anchors_update, pair_terms, pair_view


@njit(cache=True, fastmath=False)
def pair_torques_at(q, qd, a0, e, t, ta, td, P, LA, force, tau):
    """Muscle forces [N] and joint torques [N m] a time ``t`` into a control period.

    Activations are on their exact exponential from ``a0`` toward the held
    excitations ``e`` (both ``(n, 2)``); forces from eq. 1 (``force`` out,
    ``(n, 2)``), torques ``r1 F1 + r2 F2`` (``tau`` out, ``(n,)``); ``LA``
    ``(n, 2)``: short-range reference lengths.
    """
    for i in range(q.shape[0]):
        g1, g2, fp1, fp2 = pair_terms(q[i], qd[i], P[i], LA[i, 0], LA[i, 1])
        a1 = activation_at(a0[i, 0], e[i, 0], t, ta[i, 0], td[i, 0])
        a2 = activation_at(a0[i, 1], e[i, 1], t, ta[i, 1], td[i, 1])
        force[i, 0] = fp1 + a1 * g1
        force[i, 1] = fp2 + a2 * g2
        tau[i] = P[i, PR_R1] * force[i, 0] + P[i, PR_R2] * force[i, 1]


@dataclass(frozen=True, eq=False)
class HillPairs:
    """A MuJoCo model of hinges, each driven by one limbctl Hill pair (the avatar's muscles).

    Attributes
    ----------
    mjmodel : mujoco.MjModel
        The body (Euler damping disabled, so ``M qdd + bias = tau + passive`` holds exactly).
    joint_names : tuple of str
        The controlled hinges, in the order of the pairs.
    qadr, dadr : ndarray of int ``(n,)``
        Their ``qpos`` / ``qvel`` addresses.
    pair_rows : ndarray ``(n, N_PAIR)``
        Packed pair rows (:func:`limbctl.plants.muscle.pack_pair`; kernels only).
    tau_act, tau_deact : ndarray ``(n, 2)``
        Activation and deactivation time constants [s] of each flexor, extensor.
    joint_range : ndarray ``(n, 2)``
        Joint ranges [rad].
    """

    mjmodel: mujoco.MjModel
    joint_names: tuple
    qadr: np.ndarray
    dadr: np.ndarray
    pair_rows: np.ndarray
    tau_act: np.ndarray
    tau_deact: np.ndarray
    joint_range: np.ndarray

    @classmethod
    def from_plant(cls, plant) -> HillPairs:
        """The description of a :class:`limbctl.plants.skeleton.SkeletonPlant` (sharing its ``MjModel``)."""
        n = plant.n_dof
        return cls(mjmodel=plant.model, joint_names=tuple(plant.joint_names), qadr=plant.qadr.copy(),
                   dadr=plant.dadr.copy(), pair_rows=np.ascontiguousarray(plant.pair_rows),
                   tau_act=np.ascontiguousarray(plant.tau_act.reshape(n, 2)),
                   tau_deact=np.ascontiguousarray(plant.tau_deact.reshape(n, 2)),
                   joint_range=np.ascontiguousarray(plant.joint_range))

    # --- the names and sizes the loop reads (as MuJoCoModel's) --------------------------------
    @property
    def n_c(self) -> int:
        """Controlled DOFs: every hinge with a pair."""
        return len(self.joint_names)

    @property
    def nu(self) -> int:
        """Muscles: two per controlled DOF (flexor ``2i``, extensor ``2i+1``)."""
        return 2 * len(self.joint_names)

    @property
    def timestep(self) -> float:
        return float(self.mjmodel.opt.timestep)

    @property
    def controlled(self) -> np.ndarray:
        return self.dadr

    @property
    def controlled_qpos(self) -> np.ndarray:
        return self.qadr

    @property
    def controlled_names(self) -> tuple:
        return self.joint_names

    @property
    def controlled_range(self) -> np.ndarray:
        return self.joint_range

    @property
    def moment_arms(self) -> np.ndarray:
        """``(n, 2)`` constant moment arms [m] of each flexor (> 0) and extensor (< 0)."""
        v = pair_view(self.pair_rows)
        return np.stack([v["r1"], v["r2"]], axis=1)

    @functools.cached_property
    def muscle_names(self) -> tuple:
        """``<joint>_flexor``, ``<joint>_extensor`` per joint."""
        return tuple(f"{j}_{side}" for j in self.joint_names for side in ("flexor", "extensor"))

    def make_data(self, q0=None) -> mujoco.MjData:
        """A fresh state at rest at ``q0`` [rad] ``(n,)`` (default ``qpos0``), ``mj_step1`` current."""
        m = self.mjmodel
        d = mujoco.MjData(m)
        if q0 is not None:
            q0 = np.asarray(q0, float).reshape(-1)
            if q0.shape != (self.n_c,):
                raise LimbctlError(f"q0 must give the {self.n_c} controlled joints, got {q0.shape[0]}")
            lo, hi = self.joint_range.T
            bad = np.nonzero(~np.isfinite(q0) | (q0 < lo - 1e-9) | (q0 > hi + 1e-9))[0]
            if bad.size:
                j = bad[0]
                raise LimbctlError(f"initial angle of {self.joint_names[j]} must be within "
                                   f"[{math.degrees(lo[j]):g}, {math.degrees(hi[j]):g}] deg, got "
                                   f"{math.degrees(q0[j]):g}")
            d.qpos[self.qadr] = q0
        mujoco.mj_forward(m, d)
        mujoco.mj_step1(m, d)
        return d

    def rest_state(self, d: mujoco.MjData, activation=None) -> PairState:
        """Muscle state at ``d``'s pose: activations (default 0), cross-bridges unstretched."""
        n = self.n_c
        a = np.zeros((n, 2)) if activation is None else np.array(activation, float).reshape(n, 2)
        la = np.empty((n, 2))
        anchors_at(np.ascontiguousarray(d.qpos[self.qadr]), self.pair_rows, la)
        return PairState(activation=a, la=la)


@dataclass
class PairState:
    """The pairs' muscle state (arrays updated in place by a run).

    Attributes
    ----------
    activation : ndarray ``(n, 2)``
        Activations of each flexor, extensor [-].
    la : ndarray ``(n, 2)``
        Short-range reference lengths [l_opt] (:func:`limbctl.plants.muscle.anchor_update`).
    la_planned : ndarray ``(n, 2)`` or None
        The controller's own reference lengths along the plan
        (:attr:`limbctl.control.controller.Linearization.PLANNED`); taken from ``la`` at the first period.
    """

    activation: np.ndarray
    la: np.ndarray
    la_planned: np.ndarray | None = None


PairModel = namedtuple("PairModel", ("qadr", "dadr", "rows", "EA", "ED", "tau_act", "tau_deact", "joint_range"))
PairModel.__doc__ = """The pairs' arrays as the pair kernels read them (:func:`pair_model_tuple`; a Numba named tuple:
``PM.rows`` compiles to the same code as a positional slot).

Fields: ``qadr, dadr`` ``(n,)`` the joints' ``qpos``/``qvel`` addresses; ``rows`` ``(n, >= N_PAIR)`` packed pair
rows (:func:`limbctl.plants.muscle.pack_pair`); ``EA, ED`` ``(n, 2)`` ``exp(-dt/tau)`` of activation and
deactivation over the period [-]; ``tau_act, tau_deact`` ``(n, 2)`` [s]; ``joint_range`` ``(n, 2)`` [rad]."""

PairArrays = namedtuple("PairArrays", ("position", "qd", "excitation", "force", "tau_m", "sat", "unreach", "resid",
                                       "Mv", "vfull", "qs", "qds", "force_s", "tau_s"))
PairArrays.__doc__ = """Scratch of the pair law and step (:class:`PairWork`), a Numba named tuple.

What the law found at the period's start (the compiled loop passes its record's rows instead): ``position, qd``
``(n,)`` [rad, rad/s], ``excitation`` ``(n, 2)`` [-], forces ``force`` ``(n, 2)`` [N] and joint torques
``tau_m`` ``(n,)`` [N m] at the period's start, ``sat`` and ``unreach`` ``(n,)`` bool, ``resid`` ``(n,)``
[N m]; the law's scratch ``Mv, vfull`` ``(nv,)``; the state and muscles at the later substeps of
:func:`pair_step` (``qs, qds, force_s, tau_s``)."""


def pair_model_tuple(model: HillPairs, dt: float) -> PairModel:
    """The pairs' arrays in the order the pair kernels read them, with ``exp(-dt/tau)`` for the period
    (:func:`limbctl.plants.activation.period_decays`)."""
    EA, ED = period_decays(float(dt), np.ascontiguousarray(model.tau_act, dtype=float),
                           np.ascontiguousarray(model.tau_deact, dtype=float))
    return PairModel(model.qadr, model.dadr, model.pair_rows, EA, ED, model.tau_act, model.tau_deact,
                     model.joint_range)


class PairWork:
    """Scratch arrays of the pair law and step (no state: overwritten every period)."""

    def __init__(self, model: HillPairs):
        n, nv = model.n_c, model.mjmodel.nv
        self.arrays = pair_arrays(n, nv)
        """:class:`PairArrays`."""


def pair_arrays(n: int, nv: int) -> PairArrays:
    """Fresh :class:`PairArrays` for ``n`` joints on a body of ``nv`` DOFs."""
    z = np.zeros
    return PairArrays(z(n), z(n), z((n, 2)), z((n, 2)), z(n), np.zeros(n, np.bool_), np.zeros(n, np.bool_), z(n),
                      z(nv), z(nv), z(n), z(n), z((n, 2)), z(n))


@njit(cache=True, fastmath=FAST, inline="always")
def pair_substep_forces(PM, qfrc_applied, PW, A, LA, k, qfrc, s, h):
    """Before MuJoCo's substep ``s`` of :func:`pair_step` (of ``h`` [s]): the muscle torques at ``s h`` into the
    period (``PW``'s ``tau_m`` at ``s = 0``, else :func:`pair_torques_at` from the substep state ``PW``'s
    ``qs, qds``) plus ``qfrc[k]`` (none if ``qfrc`` has no rows) written to ``qfrc_applied``."""
    dadr, P, TA, TD = PM.dadr, PM.rows, PM.tau_act, PM.tau_deact
    E, tau_m, qs, qds, force_s, tau_s = PW.excitation, PW.tau_m, PW.qs, PW.qds, PW.force_s, PW.tau_s
    n = tau_m.shape[0]
    tau = tau_m  # at s = 0 the forces are the ones just recorded (same state, a(0) = A)
    if s > 0:
        pair_torques_at(qs, qds, A, E, s * h, TA, TD, P, LA, force_s, tau_s)
        tau = tau_s
    if qfrc.shape[0] > 0:
        for i in range(qfrc_applied.shape[0]):
            qfrc_applied[i] = qfrc[k, i]
        for j in range(n):
            qfrc_applied[dadr[j]] = tau[j] + qfrc[k, dadr[j]]
    else:
        for j in range(n):
            qfrc_applied[dadr[j]] = tau[j]


@njit(cache=True, fastmath=FAST, inline="always")
def pair_substep_state(PM, qpos, qvel, PW):
    """After a substep of :func:`pair_step`: the joints' state into ``PW``'s ``qs, qds``."""
    qadr, dadr, qs, qds = PM.qadr, PM.dadr, PW.qs, PW.qds
    for j in range(qs.shape[0]):
        qs[j] = qpos[qadr[j]]
        qds[j] = qvel[dadr[j]]


@njit(cache=True, fastmath=FAST, inline="always")
def pair_period_end(PM, PW, A, LA, LAP, ref, k, dt, planned):
    """The end of :func:`pair_step`'s period: the short-range reference lengths (``LA``; ``LAP`` along the
    reference ``ref[k, 0]`` when ``planned``) and the activations ``A`` advanced by the period ``dt``."""
    P, EA, ED = PM.rows, PM.EA, PM.ED
    q, E = PW.position, PW.excitation
    anchors_update(q, P, LA, dt)
    if planned:
        anchors_update(ref[k, 0], P, LAP, dt)
    for j in range(q.shape[0]):
        A[j, 0] = activation_update(A[j, 0], E[j, 0], EA[j, 0], ED[j, 0])
        A[j, 1] = activation_update(A[j, 1], E[j, 1], EA[j, 1], ED[j, 1])


@njit(cache=True, fastmath=FAST, inline="always")
def pair_step(ma, da, PM, qpos, qvel, qfrc_applied, PW, A, LA, LAP, ref, k, qfrc, n_sub, dt, planned):
    """Advance the body and the pairs one control period ``dt`` with the excitations ``PW``'s ``E`` held.

    ``n_sub`` MuJoCo steps of ``dt / n_sub``: before each, the muscle torques at that instant
    (activations on their exact exponential toward ``E``, :func:`pair_torques_at`,
    into ``PW``'s substep arrays; the first step's are ``PW``'s ``tau_m``, computed by the law at the
    same state; ``PW``'s period-start arrays are only read) plus ``qfrc[k]``
    (external generalized forces ``(nv,)``; none if ``qfrc`` has no rows) go to ``qfrc_applied``
    (:func:`pair_substep_forces`). Then the short-range reference lengths (``LA``; ``LAP`` along the
    reference ``ref[k, 0]`` when ``planned``) and the activations ``A`` advance by the period
    (:func:`pair_period_end`).
    """
    h = dt / n_sub
    for s in range(n_sub):
        pair_substep_forces(PM, qfrc_applied, PW, A, LA, k, qfrc, s, h)
        mj_step2(ma, da)
        mj_step1(ma, da)
        if s + 1 < n_sub:
            pair_substep_state(PM, qpos, qvel, PW)
    pair_period_end(PM, PW, A, LA, LAP, ref, k, dt, planned)


def pair_step_python(m, d, PM, PW, A, LA, LAP, qr, ext, n_sub, dt, planned) -> None:
    """:func:`pair_step` over MuJoCo's Python bindings (the Python-stepped path)."""
    qadr, dadr, P, EA, ED, TA, TD = PM.qadr, PM.dadr, PM.rows, PM.EA, PM.ED, PM.tau_act, PM.tau_deact
    q, E, tau_m, qs, qds, force_s, tau_s = PW.position, PW.excitation, PW.tau_m, PW.qs, PW.qds, PW.force_s, PW.tau_s
    h = dt / n_sub
    for s in range(n_sub):
        tau = tau_m
        if s > 0:
            pair_torques_at(qs, qds, A, E, s * h, TA, TD, P, LA, force_s, tau_s)
            tau = tau_s
        if ext.shape[0]:
            d.qfrc_applied[:] = ext
            d.qfrc_applied[dadr] = tau + ext[dadr]
        else:
            d.qfrc_applied[dadr] = tau
        mujoco.mj_step2(m, d)
        mujoco.mj_step1(m, d)
        if s + 1 < n_sub:
            qs[:] = d.qpos[qadr]
            qds[:] = d.qvel[dadr]
    anchors_update(q, P, LA, dt)
    if planned:
        anchors_update(np.ascontiguousarray(qr), P, LAP, dt)
    _activations_update(A, E, EA, ED)


@njit(cache=True, fastmath=False)
def _activations_update(A, E, EA, ED):
    for j in range(A.shape[0]):
        A[j, 0] = activation_update(A[j, 0], E[j, 0], EA[j, 0], ED[j, 0])
        A[j, 1] = activation_update(A[j, 1], E[j, 1], EA[j, 1], ED[j, 1])
