"""Feedback linearization of the musculoskeletal dynamics + PID (paper eq. 3-5).

Over one control period ``dt`` with the excitations held, the activation of
muscle ``j`` reaches ``a_j' = e_j (1 - E_j) + a_j E_j`` (under eq. 3). The
controller asks for the acceleration ``v`` of the PID and solves eq. 3 for the
excitations, inverting both the muscle model and the activation dynamics::

    M v + bias = sum_j r_j F0_j (f_p,j + a_j' f_l,j f_v,j)          (eq. 3)

so that the joint becomes a double integrator ``qdd = v`` (eq. 4). With
``g_j = r_j F0_j f_l,j f_v,j`` (the paper's alpha, beta) the torque the active
fibers must give is ``T = M v + bias - sum_j r_j F0_j f_p,j``.

Two allocations of ``T`` to an antagonist pair (:class:`Allocation`):

- ``PINV``: the paper's eq. 5, the minimum-norm excitation of
  ``A u = T - sum_j g_j a_j E_j`` with ``A = [(1-E_1) g_1, (1-E_2) g_2]``.
  Since ``g_1 > 0 > g_2`` it always asks one muscle for a negative
  excitation, which is clipped to 0 and flagged as saturation.
- ``SELECT``: the pulling muscle after Bonnet et al. 2009. With both muscles
  relaxed (``e = 0``) the pair would give ``T_0 = sum_j g_j a_j E_deact,j``;
  only the muscle whose moment arm has the sign of ``T - T_0`` is excited,
  solved exactly for its activation and then through the inverse activation
  dynamics; the other relaxes.

Impedance: the exact solution can be moved along the null space of the
allocation, ``(-g2, g1)``, which changes no net torque: to a co-contraction
level (the activation of the less active muscle) or to the co-contraction
that gives a target joint stiffness (:func:`limbctl.plants.muscle.pair_stiffness_terms`),
reported when it cannot be reached.

Where the muscles are inverted (:class:`Linearization`): at the measured state,
as the paper does, the loop is exactly linear and the muscles' own stiffness
and damping are cancelled with everything else; at the reference state, a
deviation from the plan meets the muscles' intrinsic impedance --
force-length and force-velocity slopes and short-range stiffness -- which
co-contraction raises (Hogan 1984, IEEE TAC 29:681; Osu et al. 2004). There
the short-range term is evaluated with the controller's own reference lengths,
advanced along the plan as the plant advances its own along the motion (the
plant's would tell the controller the stretch, a position feedback). The
rigid-body terms ``M v + bias`` and the activations are the measured ones in
both.

The PID acts on the error to a reference ``(q_r, qd_r, qdd_r)`` with the
reference acceleration fed forward::

    v = qdd_r + K_d (qd_r - qd) + K_p (q_r - q) + K_i int (q_r - q) dt

so the tracking error obeys ``e''' + K_d e'' + K_p e' + K_i e = 0`` on the
integral of the error; :meth:`PIDGains.critically_damped` places all three
poles at ``-omega_n``. Anti-windup is conditional integration (Astrom &
Hagglund 2006, sec. 3.5): a joint whose excitations saturated does not
integrate its error in that period.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numba import njit

from limbctl.plants.activation import excitation_update
from limbctl.errors import LimbctlError, check_nonnegative, check_positive


class Allocation(enum.IntEnum):
    """How the torque of a joint is shared by its antagonist pair (values go to kernels)."""

    SELECT = 0
    """Pulling-muscle selection (Bonnet et al. 2009), solved exactly."""
    PINV = 1
    """Pseudo-inverse of the paper's eq. 5, clipped to [0, 1]."""


class Linearization(enum.Enum):
    """The state at which the controller inverts the muscle model (eq. 3)."""

    MEASURED = "measured"
    """The plant's measured state: exact feedback linearization (the paper)."""
    PLANNED = "planned"
    """The reference state ``(q_r, qd_r)``, with the controller's own model of the muscles' short-range
    state along it: the muscles' impedance acts on deviations."""


@dataclass(frozen=True)
class PIDGains:
    """PID gains on the joint angle, acting on the linearized joint ``qdd = v``.

    Attributes
    ----------
    kp : float
        Proportional gain [1/s^2].
    kd : float
        Derivative gain [1/s].
    ki : float
        Integral gain [1/s^3].
    """

    kp: float
    kd: float
    ki: float

    def __post_init__(self) -> None:
        check_positive("kp", self.kp, "1/s^2")
        check_positive("kd", self.kd, "1/s")
        check_nonnegative("ki", self.ki, "1/s^3")
        # Routh-Hurwitz for s^3 + kd s^2 + kp s + ki: stable iff kd kp > ki
        if not self.kd * self.kp > self.ki:
            raise LimbctlError(
                f"PID gains give an unstable loop: need kd*kp > ki, got kd*kp={self.kd * self.kp:g}, ki={self.ki:g}"
            )

    @classmethod
    def critically_damped(cls, wn: float, integral: bool = True) -> "PIDGains":
        """Gains placing every closed-loop pole at ``-wn`` [rad/s].

        With integral action the characteristic polynomial is
        ``(s + wn)^3``: ``kd = 3 wn, kp = 3 wn^2, ki = wn^3``. Without it,
        ``(s + wn)^2``: ``kd = 2 wn, kp = wn^2``.
        """
        check_positive("wn", wn, "rad/s")
        if integral:
            return cls(kp=3.0 * wn**2, kd=3.0 * wn, ki=wn**3)
        return cls(kp=wn**2, kd=2.0 * wn, ki=0.0)


SAT_TOL = 1e-12
"""How far beyond [0, 1] an excitation may fall by rounding before it counts as saturated [-]
(the inversion's 1/(1-E) ~ 40 lifts a 1e-16 rounding to ~1e-14)."""


@njit(cache=True, inline="always")
def pid_acceleration(qr, qdr, qddr, q, qd, z, kp, kd, ki):
    """Eq. 4: ``v = qdd_r + K_d (qd_r - qd) + K_p (q_r - q) + K_i z`` [rad/s^2] for one joint."""
    return qddr + kd * (qdr - qd) + kp * (qr - q) + ki * z


@njit(cache=True, inline="always")
def pair_targets(T, g1, g2, a1, a2, ea1, ed1, ea2, ed2, cc=0.0, k_target=0.0, dk1=0.0, dk2=0.0, k0=0.0):
    """The activations ``(t1, t2)`` a pair must reach after one period to give active torque ``T``
    (:data:`Allocation.SELECT`: the pulling muscle, Bonnet et al. 2009, lifted along the null space
    ``(-g2, g1)`` to the co-contraction ``cc`` or the target stiffness ``k_target``).

    Arguments as :func:`allocate_pair`. Returns ``(t1, t2, pull, lifted, unreachable, blocked)``:
    ``pull`` the pulling muscle (0 none, 1 flexor, 2 extensor); ``lifted`` whether the null-space
    move was taken; ``blocked`` 1 or 2 when the pulling muscle cannot give force (``g = 0``), else 0.
    """
    unreachable = False
    t1 = a1 * ed1  # activation reached after dt with e = 0
    t2 = a2 * ed2
    dT = T - g1 * t1 - g2 * t2
    pull = 0
    if dT > 0.0:
        if g1 <= 1e-12:
            return t1, t2, 1, False, unreachable, 1
        t1 += dT / g1
        pull = 1
    elif dT < 0.0:
        if g2 >= -1e-12:
            return t1, t2, 2, False, unreachable, 2
        t2 += dT / g2
        pull = 2
    if k_target > 0.0:
        # stiffness is affine in the activations: solve for the null-space amount
        n1, n2 = -g2, g1
        m = n1 if n1 > n2 else n2
        slope = (dk1 * n1 + dk2 * n2) / m if m > 0.0 else 0.0
        need = k_target - (k0 + dk1 * t1 + dk2 * t2)
        lam = 0.0
        # a slope within rounding of zero (antagonists' slopes cancelling) cannot stiffen the joint
        if slope > 1e-9 * (abs(dk1) + abs(dk2)) + 1e-12 and need >= 0.0:
            lam = need / slope
            # no further than full excitation of either muscle can take it this period
            lam_max = np.inf
            if n1 > 0.0:
                lam_max = min(lam_max, (a1 + (1.0 - a1) * (1.0 - ea1) - t1) * m / n1)
            if n2 > 0.0:
                lam_max = min(lam_max, (a2 + (1.0 - a2) * (1.0 - ea2) - t2) * m / n2)
            if lam > lam_max:
                lam = max(lam_max, 0.0)
                unreachable = True
        else:  # below the stiffness the net torque alone gives, or co-contraction cannot stiffen
            unreachable = abs(need) > 1e-9 * k_target
    elif cc > 0.0:
        # the least co-contraction that lifts the less active muscle of the pair to cc
        lam = 0.0
        n1, n2 = -g2, g1
        m = n1 if n1 > n2 else n2
        if m > 0.0:
            l1 = (cc - t1) * m / n1 if n1 > 0.0 else 0.0
            l2 = (cc - t2) * m / n2 if n2 > 0.0 else 0.0
            lam = max(0.0, max(l1, l2))
    else:
        lam = 0.0
    if lam > 0.0:
        n1, n2 = -g2, g1
        m = n1 if n1 > n2 else n2
        t1 += lam * n1 / m
        t2 += lam * n2 / m
    return t1, t2, pull, lam > 0.0, unreachable, 0


@njit(cache=True, inline="always")
def allocate_pair(T, g1, g2, a1, a2, ea1, ed1, ea2, ed2, mode, cc=0.0, k_target=0.0, dk1=0.0, dk2=0.0, k0=0.0):
    """Excitations of one antagonist pair that give active torque ``T`` after one period.

    Parameters
    ----------
    T : float
        Torque the active fibers must give at the end of the period [N m].
    g1, g2 : float
        Torque per unit activation ``r_j F0_j f_l,j f_v,j`` [N m]; ``g1 > 0``
        (flexor), ``g2 < 0`` (extensor).
    a1, a2 : float
        Current activations [-].
    ea1, ed1, ea2, ed2 : float
        ``exp(-dt/tau_act)`` and ``exp(-dt/tau_deact)`` of each muscle [-].
    mode : int
        An :class:`Allocation` value.
    cc : float
        Co-contraction level [-]: the activation of the less active muscle of
        the pair. The exact (least-activation) solution is moved along the
        null space of the allocation, ``(-g2, g1)``, just far enough; the net
        torque does not change.
    k_target : float
        Joint stiffness to reach [N m/rad] (0: off). Overrides ``cc`` with the
        co-contraction that gives ``k0 + dk1 a1' + dk2 a2' = k_target``.
    dk1, dk2, k0 : float
        Stiffness per unit activation of each muscle and passive stiffness
        [N m/rad] (:func:`limbctl.plants.muscle.pair_stiffness_terms`).

    Returns
    -------
    (e1, e2, saturated, unreachable) : (float, float, bool, bool)
        Excitations in [0, 1]; whether any was clipped (or the pulling muscle
        could not give force: ``g = 0``, then it is fully excited); whether
        ``k_target`` cannot be reached by co-contraction at this state.
    """
    unreachable = False
    if mode == 1:
        # paper eq. 5 (consistent form, NOTES.md): u = A^T (A A^T)^-1 (T - b)
        A1 = (1.0 - ea1) * g1
        A2 = (1.0 - ea2) * g2
        rhs = T - g1 * a1 * ea1 - g2 * a2 * ea2
        den = A1 * A1 + A2 * A2
        if den <= 1e-300:
            return 1.0, 1.0, True, unreachable
        e1 = A1 * rhs / den
        e2 = A2 * rhs / den
    else:
        t1, t2, pull, lifted, unreachable, blocked = pair_targets(T, g1, g2, a1, a2, ea1, ed1, ea2, ed2, cc,
                                                                  k_target, dk1, dk2, k0)
        if blocked == 1:
            return 1.0, 0.0, True, unreachable
        if blocked == 2:
            return 0.0, 1.0, True, unreachable
        if lifted:
            e1 = excitation_update(a1, t1, ea1, ed1)
            e2 = excitation_update(a2, t2, ea2, ed2)
        else:
            # the relaxed muscle gets exactly e = 0
            e1 = excitation_update(a1, t1, ea1, ed1) if pull == 1 else 0.0
            e2 = excitation_update(a2, t2, ea2, ed2) if pull == 2 else 0.0
    # clip to [0, 1]; beyond rounding (SAT_TOL) that is saturation. A co-contraction capped at full
    # excitation lands on 1 in exact arithmetic, and must not be flagged by the last bit's luck
    sat = e1 < -SAT_TOL or e1 > 1.0 + SAT_TOL or e2 < -SAT_TOL or e2 > 1.0 + SAT_TOL
    e1 = min(max(e1, 0.0), 1.0)
    e2 = min(max(e2, 0.0), 1.0)
    return e1, e2, sat, unreachable


@njit(cache=True, inline="always")
def pair_excitations(tau, r1, r2, g1, g2, fp1, fp2, a1, a2, ea1, ed1, ea2, ed2, mode, cc=0.0, k_target=0.0,
                     dk1=0.0, dk2=0.0, k0=0.0):
    """Eq. 3 for one joint's pair, the pair law's allocation: the active torque
    ``T = tau - (r1 fp1 + r2 fp2)`` the fibers must give (``tau``: the rigid-body torque of the PID's
    acceleration [N m]; ``r``: moment arms [m]; ``g``, ``fp``: force per activation and passive force
    [N] at the state the muscles are inverted at), shared by :func:`allocate_pair` with torque per
    activation ``r g``. Returns ``(e1, e2, saturated, unreachable, T)``. Every pair path calls it: the
    controller (:func:`pair_law_batch`), the elbow's compiled loops (:func:`limbctl.loop.elbow.control_limb`)
    and the core's Hill-pair law (:func:`limbctl.control.law.pair_law_period`)."""
    T = tau - (r1 * fp1 + r2 * fp2)
    e1, e2, sat, unreach = allocate_pair(T, r1 * g1, r2 * g2, a1, a2, ea1, ed1, ea2, ed2, mode, cc, k_target,
                                         dk1, dk2, k0)
    return e1, e2, sat, unreach, T


@njit(cache=True)
def pair_law_batch(tau, R, G, FP, A, EA, ED, mode, CC, KT, DK, K0, err, dt, z, e_out, sat_out, unreach_out):
    """:func:`pair_excitations` over ``n`` joints, and the conditional integration of the PID
    (``z += err dt`` where no excitation saturated; Astrom & Hagglund 2006, sec. 3.5).

    Shapes: ``tau, CC, KT, K0, err, z`` ``(n,)``; ``R, G, FP, A, EA, ED, DK, e_out`` ``(n, 2)``;
    ``sat_out, unreach_out`` ``(n,)`` bool.
    """
    for i in range(tau.shape[0]):
        e1, e2, s, u, _ = pair_excitations(tau[i], R[i, 0], R[i, 1], G[i, 0], G[i, 1], FP[i, 0], FP[i, 1], A[i, 0],
                                           A[i, 1], EA[i, 0], ED[i, 0], EA[i, 1], ED[i, 1], mode, CC[i], KT[i],
                                           DK[i, 0], DK[i, 1], K0[i])
        e_out[i, 0], e_out[i, 1], sat_out[i], unreach_out[i] = e1, e2, s, u
        if not s:
            z[i] += err[i] * dt


@njit(cache=True)
def hold_pairs_kernel(T, G, cc, out):
    """The activations ``out`` ``(n, 2)`` that give active torques ``T`` ``(n,)`` at once: :func:`pair_targets`
    from relaxed muscles (``a = 0``) with torque per activation ``G`` ``(n, 2)`` and co-contraction
    ``cc`` ``(n,)``. Returns the first joint that cannot be held (its pulling muscle gives no force,
    or it needs activation > 1, or a non-finite one), or -1."""
    bad = -1
    for i in range(T.shape[0]):
        t1, t2, _, _, _, blocked = pair_targets(T[i], G[i, 0], G[i, 1], 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, cc[i])
        out[i, 0], out[i, 1] = t1, t2
        if bad < 0 and (blocked != 0 or not (t1 <= 1.0 and t2 <= 1.0)):
            bad = i
    return bad


@dataclass
class ControlOutput:
    """What one control update decided (arrays owned by the caller's record)."""

    excitation: np.ndarray
    """Excitations [-], ``(n_muscles,)``."""
    saturated: np.ndarray
    """Per joint: an excitation was clipped this period, ``(n_dof,)`` bool."""
    acceleration: np.ndarray
    """Commanded acceleration ``v`` [rad/s^2] (eq. 4), ``(n_dof,)``."""
    stiffness_unreachable: np.ndarray | None = None
    """Per joint: the target stiffness could not be reached this period, ``(n_dof,)`` bool."""


class FeedbackLinearizingController:
    """Joint-space feedback linearization with PID, for any plant of antagonist pairs.

    The plant must give each joint ``i`` exactly two muscles, ``2i`` with a
    positive and ``2i+1`` with a negative moment arm (checked at
    construction). The controller keeps the PID integral as its only state.

    Parameters
    ----------
    plant : limbctl.plants.plant.Plant
        Used to check the muscle structure and size the state.
    gains : PIDGains
    dt : float
        Control period [s]; the excitations are held over it.
    allocation : Allocation
    linearization : Linearization
        Where the muscle model is inverted (default: the measured state, the paper's).
    """

    def __init__(self, plant, gains: PIDGains, dt: float, allocation: Allocation = Allocation.SELECT,
                 linearization: Linearization = Linearization.MEASURED):
        check_positive("dt", dt, "s")
        if not isinstance(allocation, Allocation):
            raise LimbctlError(f"allocation must be one of {[a.name.lower() for a in Allocation]}")
        if not isinstance(linearization, Linearization):
            raise LimbctlError(f"linearization must be one of {[x.value for x in Linearization]}")
        n = plant.n_dof
        md = np.asarray(plant.muscle_dof)
        if plant.n_muscles != 2 * n or not np.array_equal(md, np.repeat(np.arange(n), 2)):
            raise LimbctlError(
                "the controller needs one antagonist pair per joint (muscles 2i, 2i+1 on joint i); "
                "this plant's muscle_dof does not have that form"
            )
        r = np.asarray(plant.moment_arms()).reshape(n, 2)
        if not (np.all(r[:, 0] > 0) and np.all(r[:, 1] < 0)):
            raise LimbctlError("each pair needs a flexor (moment arm > 0) then an extensor (< 0)")
        tmax = float(np.max(np.maximum(plant.tau_act, plant.tau_deact)))
        if dt / tmax < 1e-9:
            raise LimbctlError(
                f"dt must be >= 1e-9 * tau (= {1e-9 * tmax:g} s): 1 - exp(-dt/tau) vanishes and "
                "the activation cannot be inverted"
            )
        self.gains = gains
        self.dt = float(dt)
        self.allocation = allocation
        self.linearization = linearization
        self.n_dof = n
        self.integral = np.zeros(n)
        self.cocontraction = np.zeros(n)
        """Co-contraction level per joint [-]: activation of the less active muscle (:func:`allocate_pair`)."""
        self.stiffness = np.zeros(n)
        """Target joint stiffness per joint [N m/rad]; 0 = off. Overrides ``cocontraction`` where set."""
        self._e = np.empty((n, 2))
        self._sat = np.empty(n, dtype=np.bool_)
        self._unreach = np.zeros(n, dtype=np.bool_)
        self._zero2 = np.zeros((n, 2))
        self.planned_anchors: np.ndarray | None = None
        """:attr:`Linearization.PLANNED`: the short-range reference lengths along the plan ``(n, 2)``,
        taken from the plant at the first update and advanced with the reference."""

    def reset(self) -> None:
        """Zero the PID integral and forget the planned short-range state."""
        self.integral[:] = 0.0
        self.planned_anchors = None

    def update(self, plant, q_r, qd_r, qdd_r) -> ControlOutput:
        """Excitations for the coming period, from the plant's state and the reference.

        Parameters
        ----------
        plant : limbctl.plants.plant.Plant
        q_r, qd_r, qdd_r : array_like
            Reference angle [rad], velocity [rad/s] and acceleration [rad/s^2], ``(n_dof,)``.
        """
        g = self.gains
        n = self.n_dof
        err = np.asarray(q_r, float) - plant.q
        v = pid_acceleration(np.asarray(q_r, float), np.asarray(qd_r, float), np.asarray(qdd_r, float), plant.q,
                             plant.qd, self.integral, g.kp, g.kd, g.ki)
        tau = plant.inverse_dynamics(v)
        # the state the muscle model is inverted at (None: the plant's own)
        at = (None, None, None)
        if self.linearization is Linearization.PLANNED:
            if self.planned_anchors is None:  # (a plant without them refuses in muscle_gains)
                self.planned_anchors = getattr(plant, "anchors", None)
            at = (np.asarray(q_r, float), np.asarray(qd_r, float), self.planned_anchors)
        gain, passive = plant.muscle_gains(*at)
        R = plant.moment_arms().reshape(n, 2)
        EA = np.exp(-self.dt / plant.tau_act).reshape(n, 2)
        ED = np.exp(-self.dt / plant.tau_deact).reshape(n, 2)
        A = plant.activation.reshape(n, 2)
        if np.any(self.stiffness > 0):
            DK, K0 = plant.stiffness_terms(*at)
            DK = DK.reshape(n, 2)
        else:
            DK, K0 = self._zero2, self._zero2[:, 0]
        # eq. 3 per pair and the conditional integration (saturated joints do not wind up)
        pair_law_batch(np.ascontiguousarray(tau, dtype=float), R, gain.reshape(n, 2), passive.reshape(n, 2), A, EA,
                       ED, int(self.allocation), self.cocontraction, self.stiffness, DK, K0, err, self.dt,
                       self.integral, self._e, self._sat, self._unreach)
        if self.linearization is Linearization.PLANNED and self.planned_anchors is not None:
            plant.advance_anchors(self.planned_anchors, at[0], self.dt)
        return ControlOutput(self._e.reshape(-1).copy(), self._sat.copy(), v, self._unreach.copy())


def holding_activation(plant, cocontraction=0.0) -> np.ndarray:
    """Activations that hold the plant still in its current pose, one pulling muscle per joint.

    Eq. 3 with ``v = 0`` (at the plant's current velocity, normally 0): the
    torque ``T = bias - passive`` is given by the flexor if positive, else by
    the extensor, the other muscle relaxed; with ``cocontraction`` [-] (scalar
    or per joint) the pair is then lifted along the null space until its less
    active muscle reaches that level, as :func:`allocate_pair` does. Raises if
    a joint cannot be held with activations in [0, 1].
    """
    n = plant.n_dof
    gain, passive = plant.muscle_gains()
    r = plant.moment_arms()
    T = plant.inverse_dynamics(np.zeros(n)) - (r * passive).reshape(n, 2).sum(axis=1)
    return _hold(T, (r * gain).reshape(n, 2), cocontraction)


def hold_pairs(model, d, muscles, cocontraction=0.0) -> np.ndarray:
    """:func:`holding_activation` for a :class:`limbctl.plants.hill_pairs.HillPairs` model at the state
    ``d`` (``mj_step1`` current) with muscle state ``muscles``: flat ``(2 n,)``."""
    from limbctl.plants.muscle import pair_terms_batch

    n = model.n_c
    gain, passive = np.empty((n, 2)), np.empty((n, 2))
    pair_terms_batch(np.ascontiguousarray(d.qpos[model.qadr]), np.ascontiguousarray(d.qvel[model.dadr]), model.pair_rows,
                     muscles.la, gain, passive)
    r = model.moment_arms
    T = (d.qfrc_bias - d.qfrc_passive)[model.dadr] - (r * passive).sum(axis=1)
    return _hold(T, r * gain, cocontraction)


def _hold(T, G, cocontraction) -> np.ndarray:
    """The pulling muscle of each pair giving ``T`` ``(n,)`` with torque per activation ``G`` ``(n, 2)``
    (:func:`hold_pairs_kernel`: the pair law's own targets)."""
    n = T.shape[0]
    a = np.empty((n, 2))
    cc = np.ascontiguousarray(np.broadcast_to(np.asarray(cocontraction, float), (n,)))
    bad = hold_pairs_kernel(np.ascontiguousarray(T, dtype=float), np.ascontiguousarray(G, dtype=float), cc, a)
    if bad >= 0:
        raise LimbctlError(f"joint {bad} cannot be held in this pose: it needs activation > 1")
    return a.reshape(-1)
