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

from limbctl.control.pair_law import (  # noqa: F401  (the pair law's pieces, named here for callers)
    SAT_TOL,
    allocate_pair,
    hold_pairs_kernel,
    pair_excitations,
    pair_law_batch,
    pair_period_plant,
    pair_targets,
    pid_acceleration,
)
from limbctl.errors import LimbctlError, check_enum, check_nonnegative, check_positive
from limbctl.plants.activation import period_decays
from limbctl.plants.hill_pairs import PairModel, pair_arrays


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
        check_enum("allocation", allocation, Allocation)
        check_enum("linearization", linearization, Linearization)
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
        self._zero1 = np.zeros(n)  # contiguous, as stiffness_terms' K0: pair_law_batch compiles once (not per layout)
        self.planned_anchors: np.ndarray | None = None
        """:attr:`Linearization.PLANNED`: the short-range reference lengths along the plan ``(n, 2)``,
        taken from the plant at the first update and advanced with the reference."""
        self._idx = np.arange(n)
        self._pw = pair_arrays(n, n)
        self._ref = np.empty((1, 3, n))

    def reset(self) -> None:
        """Zero the PID integral and forget the planned short-range state."""
        self.integral[:] = 0.0
        self.planned_anchors = None

    def update(self, plant, q_r, qd_r, qdd_r) -> ControlOutput:
        """Excitations for the coming period, from the plant's state and the reference.

        A plant driven by limbctl's pairs gives its terms through ``law_terms()``
        (:class:`~limbctl.plants.plant.LawTerms`: the paper's elbow, :class:`~limbctl.plants.limb.ElbowPlant`,
        and the avatar, :class:`~limbctl.plants.skeleton.SkeletonPlant`) and runs the pair law's period
        kernel itself (:func:`limbctl.control.pair_law.pair_law_period`, the kernel of the avatar's loop).
        A plant with muscles of its own (OpenSim's elbow, MuJoCo's muscles) evaluates its inverse dynamics
        and muscles, and the kernel's per-joint law (:func:`limbctl.control.pair_law.pair_joint`) takes them.

        Parameters
        ----------
        plant : limbctl.plants.plant.Plant
        q_r, qd_r, qdd_r : array_like
            Reference angle [rad], velocity [rad/s] and acceleration [rad/s^2], ``(n_dof,)``.
        """
        q_r, qd_r, qdd_r = (np.asarray(x, float) for x in (q_r, qd_r, qdd_r))
        planned = self.linearization is Linearization.PLANNED
        if planned and self.planned_anchors is None:  # (a plant without them refuses in muscle_gains)
            self.planned_anchors = getattr(plant, "anchors", None)
        terms = getattr(plant, "law_terms", None)
        if terms is not None:
            out = self._update_kernel(plant, terms(), q_r, qd_r, qdd_r, planned)
        else:
            out = self._update_terms(plant, q_r, qd_r, qdd_r, planned)
        if planned and self.planned_anchors is not None:
            plant.advance_anchors(self.planned_anchors, q_r, self.dt)
        return out

    def _decays(self, plant) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(tau_act, tau_deact, E_act, E_deact)`` ``(n, 2)`` of the plant's muscles now: their time
        constants [s] and ``exp(-dt/tau)`` [-] (:func:`limbctl.plants.activation.period_decays`), taken at
        every update (MuJoCo's and OpenSim's plants give them at the current activation)."""
        n = self.n_dof
        ta = np.ascontiguousarray(plant.tau_act, dtype=float).reshape(n, 2)
        td = np.ascontiguousarray(plant.tau_deact, dtype=float).reshape(n, 2)
        return (ta, td, *period_decays(self.dt, ta, td))

    def _update_kernel(self, plant, terms, q_r, qd_r, qdd_r, planned) -> ControlOutput:
        """:meth:`update` by the period kernel over the plant's :class:`~limbctl.plants.plant.LawTerms`."""
        g = self.gains
        n = self.n_dof
        ta, td, EA, ED = self._decays(plant)
        # the addresses as int64 whatever the plant keeps (MuJoCo's are int32, the elbow's int64): one compiled
        # signature of pair_period_plant, the one `limbctl precompile` makes on the elbow, not a second for the avatar
        PM = PairModel(np.asarray(terms.qadr, dtype=np.int64), np.asarray(terms.dadr, dtype=np.int64),
                       np.ascontiguousarray(plant.pair_rows), EA, ED, ta, td, np.ascontiguousarray(plant.joint_range))
        nv = terms.qvel.shape[0]
        if self._pw.Mv.shape[0] != nv:
            self._pw = pair_arrays(n, nv)
        PW = self._pw
        PW.vfull[:] = 0.0  # the DOFs without a pair are not accelerated
        ref = self._ref
        ref[0, 0], ref[0, 1], ref[0, 2] = q_r, qd_r, qdd_r
        A = np.ascontiguousarray(plant.activation, dtype=float).reshape(n, 2)
        la = terms.anchors
        LAP = self.planned_anchors if planned else la
        pair_period_plant(terms.ma, terms.da, PM, terms.qpos, terms.qvel, terms.bias, terms.passive, terms.inertia,
                          PW, A, la, LAP, self.integral, self.cocontraction, self.stiffness, ref, g.kp, g.kd, g.ki,
                          self.dt, int(self.allocation), planned)
        return ControlOutput(PW.excitation.reshape(-1).copy(), PW.sat.copy(), PW.vfull[terms.dadr], PW.unreach.copy())

    def _update_terms(self, plant, q_r, qd_r, qdd_r, planned) -> ControlOutput:
        """:meth:`update` over a plant's own inverse dynamics and muscle terms (:func:`pair_law_batch`)."""
        g = self.gains
        n = self.n_dof
        err = q_r - plant.q
        v = pid_acceleration(q_r, qd_r, qdd_r, plant.q, plant.qd, self.integral, g.kp, g.kd, g.ki)
        tau = plant.inverse_dynamics(v)
        # the state the muscle model is inverted at (None: the plant's own)
        at = (q_r, qd_r, self.planned_anchors) if planned else (None, None, None)
        gain, passive = plant.muscle_gains(*at)
        R = plant.moment_arms().reshape(n, 2)
        _, _, EA, ED = self._decays(plant)
        A = plant.activation.reshape(n, 2)
        if np.any(self.stiffness > 0):
            DK, K0 = plant.stiffness_terms(*at)
            DK = DK.reshape(n, 2)
        else:
            DK, K0 = self._zero2, self._zero1
        # eq. 3 per pair and the conditional integration (saturated joints do not wind up)
        pair_law_batch(np.ascontiguousarray(tau, dtype=float), R, gain.reshape(n, 2), passive.reshape(n, 2), A, EA,
                       ED, int(self.allocation), self.cocontraction, self.stiffness, DK, K0, err, self.dt,
                       self.integral, self._e, self._sat, self._unreach)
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
    return pulling_activation(plant, np.zeros(plant.n_dof), cocontraction)


def pulling_activation(plant, qdd, cocontraction=0.0, clip: bool = False) -> np.ndarray:
    """Activations that give the acceleration ``qdd`` [rad/s^2] ``(n_dof,)`` at the plant's state at once,
    one pulling muscle per joint (:func:`hold_pairs_kernel`, the pair law's own targets from relaxed
    muscles): :func:`holding_activation` with eq. 3's ``v = qdd``. A joint that cannot be given it raises,
    or, with ``clip``, gets its activations clipped to [0, 1] (a clip entered mid-motion,
    :func:`limbctl.experiments.mocap_track.start_activation`)."""
    n = plant.n_dof
    gain, passive = plant.muscle_gains()
    r = plant.moment_arms()
    T = plant.inverse_dynamics(np.asarray(qdd, float)) - (r * passive).reshape(n, 2).sum(axis=1)
    return _hold(T, (r * gain).reshape(n, 2), cocontraction, clip)


def hold_pairs(model, d, muscles, cocontraction=0.0, standing: bool = False) -> np.ndarray:
    """:func:`holding_activation` for a :class:`limbctl.plants.hill_pairs.HillPairs` model at the state
    ``d`` (``mj_step1`` current) with muscle state ``muscles``: flat ``(2 n,)``. ``standing``: a body on a
    free root standing on its contacts; the joint torques are then those the contact forces that balance
    the root at rest leave (:func:`limbctl.control.pair_law.standing_contacts`: ``bias - passive - J_c^T f``),
    the weight carried through the legs, not hanging from the pelvis."""
    from limbctl.plants.muscle import pair_terms_batch

    n = model.n_c
    gain, passive = np.empty((n, 2)), np.empty((n, 2))
    pair_terms_batch(np.ascontiguousarray(d.qpos[model.qadr]), np.ascontiguousarray(d.qvel[model.dadr]), model.pair_rows,
                     muscles.la, gain, passive)
    r = model.moment_arms
    if standing:
        from limbctl.control.ground import find_root
        from limbctl.control.pair_law import standing_contacts

        _, _, tau = standing_contacts(model.mjmodel, d, find_root(model.mjmodel).dof)
        T = tau[model.dadr] - (r * passive).sum(axis=1)
    else:
        T = (d.qfrc_bias - d.qfrc_passive)[model.dadr] - (r * passive).sum(axis=1)
    return _hold(T, r * gain, cocontraction)


def _hold(T, G, cocontraction, clip: bool = False) -> np.ndarray:
    """The pulling muscle of each pair giving ``T`` ``(n,)`` with torque per activation ``G`` ``(n, 2)``
    (:func:`hold_pairs_kernel`: the pair law's own targets); ``clip``: clipped to [0, 1] instead of refused."""
    n = T.shape[0]
    a = np.empty((n, 2))
    # a copy, always writable: a broadcast view stays read-only for n = 1 (one joint), a second signature of the kernel
    cc = np.array(np.broadcast_to(np.asarray(cocontraction, float), (n,)))
    bad = hold_pairs_kernel(np.ascontiguousarray(T, dtype=float), np.ascontiguousarray(G, dtype=float), cc, a)
    if clip:
        return np.clip(a, 0.0, 1.0).reshape(-1)
    if bad >= 0:
        raise LimbctlError(f"joint {bad} cannot be held in this pose: it needs activation > 1")
    return a.reshape(-1)
