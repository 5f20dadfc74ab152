"""The analytic 1-DOF elbow driven by two antagonist muscles (paper eq. 2).

State space (eq. 2)::

    I qdd = r1 F1 + r2 F2 + G(q) + tau_limit(q, qd) + tau_ext

with ``q`` the elbow flexion angle (0 at full extension), muscle forces from
eq. 1 (:mod:`limbctl.plants.muscle`), activations from :mod:`limbctl.plants.activation`,
and the gravity torque of the forearm's weight (:func:`gravity_torque`).

The kernels are Numba functions over a batch of independent limbs, each with
its own packed parameter row (:func:`pack`), so the same code serves one limb,
ten thousand, and the compiled closed loop of :mod:`limbctl.loop.elbow`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from limbctl.plants.activation import ActivationParams, activation_at, activation_step
from limbctl.errors import LimbctlError, check_enum, check_finite, check_positive, check_range_deg
from limbctl.plants.muscle import (
    N_PAIR,
    PAIR_FIELDS,
    PR_R1,
    PR_R2,
    CurveSet,
    MuscleParams,
    anchor_update,
    anchors_at,
    pack_pair,
    pair_terms,
    row_view,
)
from limbctl.plants.plant import AntagonistPairs, LawTerms

G_EARTH = 9.81
"""Gravitational acceleration [m/s^2]."""


class GravityPlane(enum.Enum):
    """Orientation of the movement plane relative to gravity."""

    HORIZONTAL = "horizontal"
    """Forearm moves in a horizontal plane (arm on a table, as in Osu et al. 2004): no gravity torque."""
    VERTICAL = "vertical"
    """Upper arm hangs vertically, forearm swings in a vertical plane: ``G = -m g l_c sin q``."""


class Integrator(enum.IntEnum):
    """How the plant is integrated over one control period (values go to kernels)."""

    RK4 = 0
    """Classical RK4 on substeps, activations on their exact exponential (accurate; the default)."""
    EULER = 1
    """Semi-implicit Euler, one force evaluation per period at the start state with the activation
    reached at the period's end (the one eq. 3 targets): ``qd += dt qdd; q += dt qd``. With the
    feedback linearization this makes the discrete loop exactly ``qd_{k+1} = qd_k + dt v_k``.
    First order; the fast path for large batches."""


class InertiaModel(enum.Enum):
    """How Table 1's inertia enters eq. 2."""

    TABLE = "table"
    """Use 0.013 kg m^2 as the joint inertia, as eq. 2 does (the reproduction)."""
    PARALLEL_AXIS = "parallel-axis"
    """Table value taken about the forearm's centre of mass, moved to the elbow: ``I + m l_c^2``."""


def gravity_vector(plane: GravityPlane, g: float = G_EARTH) -> tuple[float, float, float]:
    """Gravity in the upper-arm frame [m/s^2] for a preset plane.

    The upper-arm frame has ``x`` along the upper arm, pointing distally (the
    forearm's direction at ``q = 0``), ``y`` the direction the forearm points
    at ``q = 90 deg`` (anterior), and ``z`` the elbow's flexion axis.
    """
    if plane is GravityPlane.HORIZONTAL:
        return (0.0, 0.0, -g)
    return (g, 0.0, 0.0)


@dataclass(frozen=True)
class ElbowParams:
    """The 1-DOF elbow of the paper. Defaults are Table 1 (from Stroeve 1999).

    Attributes
    ----------
    inertia : float
        Joint inertia ``I`` in eq. 2 [kg m^2] (Table 1: 0.013).
    forearm_mass : float
        ``m`` [kg] (Table 1: 1.6).
    com_distance : float
        Elbow to forearm centre of mass ``l_c`` [m] (Table 1: 0.16).
    forearm_length : float
        [m] (Table 1: 0.32); used for drawing and export only.
    rest_angle : float
        Angle at which both fibers are at optimal length [rad] (Table 1: pi/2).
    moment_arms : tuple of float
        ``(r_flexor, r_extensor)`` [m] (Table 1: +0.03, -0.03).
    flexor, extensor : MuscleParams
        Hill muscles (Table 1: 900 N, l_opt 0.13 m, tendon 0.02 m).
    activation : ActivationParams
        Time constants (Table 1: 0.04 s for both).
    gravity : tuple of float
        Gravity in the upper-arm frame [m/s^2] (see :func:`gravity_vector`);
        any upper-arm orientation can be given. Default: horizontal plane.
    joint_range : tuple of float
        ``(q_min, q_max)`` [rad]: 0 to 150 deg, the elbow's flexion range
        (Soucie et al. 2011, Haemophilia 17:500, normal males 0-145 deg, rounded up).
    limit_stiffness : float
        Stiffness of the joint-limit spring beyond the range [N m/rad]
        (a one-sided spring-damper as in OpenSim's CoordinateLimitForce).
    limit_damping : float
        Damping of the joint-limit spring beyond the range [N m s/rad].
    curves : CurveSet
        Which Hill curves the muscles use.
    """

    inertia: float = 0.013
    forearm_mass: float = 1.6
    com_distance: float = 0.16
    forearm_length: float = 0.32
    rest_angle: float = math.pi / 2
    moment_arms: tuple[float, float] = (0.03, -0.03)
    flexor: MuscleParams = field(default_factory=MuscleParams)
    extensor: MuscleParams = field(default_factory=MuscleParams)
    activation: ActivationParams = field(default_factory=ActivationParams)
    gravity: tuple[float, float, float] = (0.0, 0.0, -G_EARTH)
    joint_range: tuple[float, float] = (0.0, math.radians(150.0))
    limit_stiffness: float = 200.0
    limit_damping: float = 2.0
    curves: CurveSet = CurveSet.THELEN

    def __post_init__(self) -> None:
        check_positive("inertia", self.inertia, "kg m^2")
        check_positive("forearm_mass", self.forearm_mass, "kg")
        check_positive("com_distance", self.com_distance, "m")
        check_positive("forearm_length", self.forearm_length, "m")
        check_finite("rest_angle", self.rest_angle)
        check_finite("gravity", self.gravity)
        check_finite("joint_range", self.joint_range)
        r1, r2 = self.moment_arms
        check_finite("moment_arms", self.moment_arms)
        if not (r1 > 0 > r2):
            raise LimbctlError(
                f"moment_arms must be (flexor > 0, extensor < 0) m, got {self.moment_arms!r}"
            )
        lo, hi = self.joint_range
        if not lo < hi:
            raise LimbctlError(f"joint_range must have q_min < q_max, got {self.joint_range!r}")
        check_positive("limit_stiffness", self.limit_stiffness, "N m/rad")
        check_positive("limit_damping", self.limit_damping, "N m s/rad")
        check_enum("curves", self.curves, CurveSet)
        # every fiber must stay at a positive length over the whole range
        for name, r, m in (("flexor", r1, self.flexor), ("extensor", r2, self.extensor)):
            for qq in (lo, hi):
                if 1.0 - r * (qq - self.rest_angle) / m.optimal_fiber_length <= 0.05:
                    raise LimbctlError(
                        f"{name} fiber length falls below 0.05 l_opt inside joint_range; "
                        "reduce the moment arm or the range"
                    )

    @classmethod
    def table1(
        cls,
        plane: GravityPlane = GravityPlane.HORIZONTAL,
        inertia_model: InertiaModel = InertiaModel.TABLE,
        curves: CurveSet = CurveSet.THELEN,
        **overrides,
    ) -> "ElbowParams":
        """Table 1 of the paper, in a chosen gravity plane, inertia model and curve set."""
        p = cls(gravity=gravity_vector(plane), curves=curves)
        if inertia_model is InertiaModel.PARALLEL_AXIS:
            p = replace(p, inertia=p.inertia + p.forearm_mass * p.com_distance**2)
        return replace(p, **overrides) if overrides else p


# --- packed parameter rows for the compiled kernels --------------------------
# A limb row is the muscle pair's row (limbctl.plants.muscle.pack_pair) followed by the limb's fields.
(
    P_INERTIA, P_MASS, P_COM, P_GX, P_GY, P_TAU_ACT, P_TAU_DEACT, P_QMIN, P_QMAX, P_KLIM, P_DLIM,
) = range(N_PAIR, N_PAIR + 11)
N_PARAMS = N_PAIR + 11
LIMB_FIELDS = PAIR_FIELDS + ("inertia", "mass", "com_distance", "gx", "gy", "tau_act", "tau_deact", "q_min",
                             "q_max", "limit_stiffness", "limit_damping")
"""The names of a limb row's slots (``P_INERTIA`` is ``"inertia"``, ...; :func:`pack` fills them from
:class:`ElbowParams`): :func:`limb_view`. Units: inertia [kg m^2] about the joint, mass [kg], com_distance
[m], gx and gy [m/s^2] (gravity in the joint's frame), tau_act and tau_deact [s], q_min and q_max [rad],
limit_stiffness [N m/rad], limit_damping [N m s/rad]."""


def limb_view(P: np.ndarray) -> np.ndarray:
    """Named fields over packed limb rows ``P`` ``(n, N_PARAMS)`` (:func:`limbctl.plants.muscle.row_view`
    with :data:`LIMB_FIELDS`): ``limb_view(P)["mass"]`` are the forearm masses [kg]."""
    return row_view(P, LIMB_FIELDS)


def pack(params: ElbowParams) -> np.ndarray:
    """Pack one :class:`ElbowParams` into a float row ``(N_PARAMS,)`` for the kernels."""
    row = np.empty((1, N_PARAMS))
    row[0, :N_PAIR] = pack_pair(params.moment_arms[0], params.moment_arms[1], params.rest_angle,
                                params.flexor, params.extensor, params.curves)
    v = limb_view(row)
    v["inertia"], v["mass"], v["com_distance"] = params.inertia, params.forearm_mass, params.com_distance
    v["gx"], v["gy"] = params.gravity[0], params.gravity[1]
    v["tau_act"], v["tau_deact"] = params.activation.tau_act, params.activation.tau_deact
    v["q_min"], v["q_max"] = params.joint_range
    v["limit_stiffness"], v["limit_damping"] = params.limit_stiffness, params.limit_damping
    row = row[0]
    return row


@njit(cache=True, inline="always")
def gravity_torque(q, p):
    """Torque of the forearm's weight about the elbow [N m].

    ``G = m l_c (g_y cos q - g_x sin q)``: the z-component of ``c x m g`` with
    the centre of mass at ``c = l_c (cos q, sin q, 0)`` in the upper-arm frame
    (:func:`gravity_vector`). Hanging arm (``g = (g, 0, 0)``): ``-m g l_c sin q``.
    """
    if p[P_GX] == 0.0 and p[P_GY] == 0.0:
        return 0.0  # horizontal plane: skip the trigonometry
    return p[P_MASS] * p[P_COM] * (p[P_GY] * math.cos(q) - p[P_GX] * math.sin(q))


@njit(cache=True, inline="always")
def limit_torque(q, qd, p):
    """One-sided spring-damper that enforces the joint range [N m] (zero inside it)."""
    if q < p[P_QMIN]:
        t = p[P_KLIM] * (p[P_QMIN] - q) - p[P_DLIM] * qd
        return t if t > 0.0 else 0.0
    if q > p[P_QMAX]:
        t = -p[P_KLIM] * (q - p[P_QMAX]) - p[P_DLIM] * qd
        return t if t < 0.0 else 0.0
    return 0.0


@njit(cache=True, fastmath=False)
def acceleration(q, qd, a1, a2, la1, la2, tau_ext, p):
    """Joint acceleration [rad/s^2] from eq. 2 with muscle forces from eq. 1 (``la``: the
    short-range reference lengths, :func:`limbctl.plants.muscle.pair_terms`)."""
    g1, g2, fp1, fp2 = pair_terms(q, qd, p, la1, la2)
    f1 = fp1 + a1 * g1
    f2 = fp2 + a2 * g2
    tau = p[PR_R1] * f1 + p[PR_R2] * f2 + gravity_torque(q, p) + limit_torque(q, qd, p) + tau_ext
    return tau / p[P_INERTIA]


@njit(cache=True, fastmath=False)
def step_limb(q, qd, a1, a2, e1, e2, la1, la2, tau_ext, dt, n_sub, p):
    """Advance one limb by one control period ``dt`` [s] with excitations held.

    Activations follow their exact exponential (:func:`activation_at`) and
    ``(q, qd)`` are integrated by classical RK4 on ``n_sub`` equal substeps,
    with the activations evaluated at each stage time. The short-range
    reference lengths ``la1, la2`` are held over the period.

    Returns ``(q, qd, a1, a2)`` at ``t + dt``.
    """
    ta, td = p[P_TAU_ACT], p[P_TAU_DEACT]
    h = dt / n_sub
    for k in range(n_sub):
        t0 = k * h
        b1 = activation_at(a1, e1, t0, ta, td)
        b2 = activation_at(a2, e2, t0, ta, td)
        m1 = activation_at(a1, e1, t0 + 0.5 * h, ta, td)
        m2 = activation_at(a2, e2, t0 + 0.5 * h, ta, td)
        c1 = activation_at(a1, e1, t0 + h, ta, td)
        c2 = activation_at(a2, e2, t0 + h, ta, td)
        k1q = qd
        k1v = acceleration(q, qd, b1, b2, la1, la2, tau_ext, p)
        k2q = qd + 0.5 * h * k1v
        k2v = acceleration(q + 0.5 * h * k1q, k2q, m1, m2, la1, la2, tau_ext, p)
        k3q = qd + 0.5 * h * k2v
        k3v = acceleration(q + 0.5 * h * k2q, k3q, m1, m2, la1, la2, tau_ext, p)
        k4q = qd + h * k3v
        k4v = acceleration(q + h * k3q, k4q, c1, c2, la1, la2, tau_ext, p)
        q = q + h / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q)
        qd = qd + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
    a1n = activation_step(a1, e1, dt, ta, td)
    a2n = activation_step(a2, e2, dt, ta, td)
    return q, qd, a1n, a2n


@njit(cache=True, inline="always")
def euler_update(q, qd, a1n, a2n, g1, g2, fp1, fp2, grav, tau_ext, dt, p):
    """Semi-implicit Euler over ``dt`` with muscle terms ``(g, fp)`` and gravity torque ``grav``
    of the start state and the end-of-period activations ``a1n, a2n`` (:attr:`Integrator.EULER`).
    Returns ``(q, qd)``."""
    tau = p[PR_R1] * (fp1 + a1n * g1) + p[PR_R2] * (fp2 + a2n * g2)
    tau += grav + limit_torque(q, qd, p) + tau_ext
    qd = qd + dt * tau / p[P_INERTIA]
    return q + dt * qd, qd


@njit(cache=True, fastmath=False)
def step_limb_euler(q, qd, a1, a2, e1, e2, la1, la2, tau_ext, dt, p):
    """One control period by :attr:`Integrator.EULER`. Returns ``(q, qd, a1, a2)``."""
    g1, g2, fp1, fp2 = pair_terms(q, qd, p, la1, la2)
    a1n = activation_step(a1, e1, dt, p[P_TAU_ACT], p[P_TAU_DEACT])
    a2n = activation_step(a2, e2, dt, p[P_TAU_ACT], p[P_TAU_DEACT])
    q, qd = euler_update(q, qd, a1n, a2n, g1, g2, fp1, fp2, gravity_torque(q, p), tau_ext, dt, p)
    return q, qd, a1n, a2n


@njit(cache=True, fastmath=False)
def step_batch(q, qd, a, e, LA, tau_ext, dt, n_sub, integrator, P):
    """One control period for a batch, in place, by :class:`Integrator` ``integrator``.

    Shapes: ``q, qd, tau_ext`` ``(n,)``; ``a, e, LA`` ``(n, 2)``; ``P`` ``(n, N_PARAMS)``.
    The short-range reference lengths ``LA`` are held over the period, then
    relax toward the fiber lengths of the period's start (:func:`limbctl.plants.muscle.anchor_update`).
    """
    for i in range(q.shape[0]):
        q0 = q[i]
        if integrator == 1:
            q[i], qd[i], a[i, 0], a[i, 1] = step_limb_euler(
                q[i], qd[i], a[i, 0], a[i, 1], e[i, 0], e[i, 1], LA[i, 0], LA[i, 1], tau_ext[i], dt, P[i])
        else:
            q[i], qd[i], a[i, 0], a[i, 1] = step_limb(
                q[i], qd[i], a[i, 0], a[i, 1], e[i, 0], e[i, 1], LA[i, 0], LA[i, 1], tau_ext[i], dt, n_sub, P[i])
        LA[i, 0], LA[i, 1] = anchor_update(q0, P[i], LA[i, 0], LA[i, 1], dt)


@njit(cache=True, fastmath=False)
def inverse_dynamics_batch(q, qdd, P, out):
    """Torque ``I qdd - G(q)`` [N m] for each limb, into ``out`` ``(n,)``."""
    for i in range(q.shape[0]):
        out[i] = P[i, P_INERTIA] * qdd[i] - gravity_torque(q[i], P[i])


class ElbowPlant(AntagonistPairs):
    """A batch of ``n`` independent elbows implementing :class:`limbctl.plants.plant.Plant`.

    Joint ``i`` is limb ``i``; muscles ``2i`` (flexor) and ``2i+1``
    (extensor) span it. Parameters may differ per limb.

    Parameters
    ----------
    params : ElbowParams or sequence of ElbowParams
        One for all limbs, or one per limb.
    q0 : float or array_like
        Initial angle(s) [rad], inside each joint range.
    n : int, optional
        Batch size when ``params`` is a single value (default 1).
    substeps : int
        RK4 substeps per control period (default 2).
    integrator : Integrator
        RK4 (default) or the semi-implicit Euler fast path.
    a0 : float or array_like, optional
        Initial activations [-], broadcast to ``(n, 2)``. Default: 0.
    qd0 : float or array_like
        Initial velocities [rad/s]. Default: 0.
    """

    def __init__(self, params, q0, n: int | None = None, substeps: int = 2, a0=0.0, qd0=0.0,
                 integrator: Integrator = Integrator.RK4):
        plist = [params] if isinstance(params, ElbowParams) else list(params)
        if not plist:
            raise LimbctlError("params must hold at least one ElbowParams")
        if n is None:
            n = len(plist)
        if len(plist) == 1:
            plist = plist * n
        if len(plist) != n or n < 1:
            raise LimbctlError(f"n must be >= 1 and match the number of params ({len(plist)}), got {n}")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise LimbctlError(f"substeps must be an integer >= 1, got {substeps!r}")
        self.params = tuple(plist)
        self.pair_rows = np.stack([pack(p) for p in plist])
        self.substeps = substeps
        check_enum("integrator", integrator, Integrator)
        self.integrator = integrator
        self._q = np.broadcast_to(np.asarray(q0, dtype=float), (n,)).copy()
        self._qd = np.broadcast_to(np.asarray(qd0, dtype=float), (n,)).copy()
        self._a = np.broadcast_to(np.asarray(a0, dtype=float), (n, 2)).copy()
        rng = self.joint_range
        for i in range(n):
            check_range_deg("start angle", self._q[i], rng[i, 0], rng[i, 1])
        check_finite("start velocity", self._qd)
        if np.any(self._a < 0) or np.any(self._a > 1):
            raise LimbctlError(f"initial activation must be within [0, 1], got {a0!r}")
        self._t = 0.0
        self._gain = np.empty((n, 2))
        self._passive = np.empty((n, 2))
        self._la = np.empty((n, 2))
        anchors_at(self._q, self.pair_rows, self._la)  # cross-bridges unstretched at the start
        self._muscle_dof = np.repeat(np.arange(n), 2)

    # --- Plant protocol -----------------------------------------------------
    @property
    def n_dof(self) -> int:
        return self._q.shape[0]

    @property
    def n_muscles(self) -> int:
        return 2 * self._q.shape[0]

    @property
    def muscle_dof(self) -> np.ndarray:
        return self._muscle_dof

    @property
    def time(self) -> float:
        return self._t

    @property
    def q(self) -> np.ndarray:
        return self._q

    @property
    def qd(self) -> np.ndarray:
        return self._qd

    @property
    def activation(self) -> np.ndarray:
        return self._a.reshape(-1)

    @property
    def joint_range(self) -> np.ndarray:
        v = limb_view(self.pair_rows)
        return np.stack([v["q_min"], v["q_max"]], axis=1)

    @property
    def tau_act(self) -> np.ndarray:
        return np.repeat(limb_view(self.pair_rows)["tau_act"], 2)

    @property
    def tau_deact(self) -> np.ndarray:
        return np.repeat(limb_view(self.pair_rows)["tau_deact"], 2)


    def inverse_dynamics(self, qdd: np.ndarray) -> np.ndarray:
        out = np.empty(self.n_dof)
        inverse_dynamics_batch(self._q, np.asarray(qdd, dtype=float), self.pair_rows, out)
        return out

    def law_terms(self) -> LawTerms:
        """What the pair law's period kernel reads of this plant (:class:`~limbctl.plants.plant.LawTerms`):
        the joint inertia ``I`` [kg m^2] (eq. 2; the limbs are independent, so the inertia is diagonal),
        the bias ``-G(q)`` and no passive joint torque (the range limit is not inverted) [N m], so that
        ``tau = I v - G(q)``, and the muscles' short-range reference lengths."""
        n = self.n_dof
        idx = np.arange(n)
        return LawTerms(0, 0, self._q, self._qd, idx, idx, self.inverse_dynamics(np.zeros(n)), np.zeros(n),
                        np.ascontiguousarray(self.pair_rows[:, P_INERTIA]), self._la)

    def gravity(self) -> np.ndarray:
        """Gravity torque on each limb [N m]."""
        return -self.inverse_dynamics(np.zeros(self.n_dof))

    def set_activation(self, activation) -> None:
        """Set the activations [-] in [0, 1], ``(n_muscles,)``."""
        a = np.asarray(activation, dtype=float).reshape(self.n_dof, 2)
        if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 1):
            raise LimbctlError("activation must be finite and within [0, 1]")
        self._a[:] = a

    def step(self, excitation, dt: float, external_torque=None) -> None:
        e = np.asarray(excitation, dtype=float).reshape(self.n_dof, 2)
        tau = np.zeros(self.n_dof) if external_torque is None else np.asarray(external_torque, float)
        step_batch(self._q, self._qd, self._a, e, self._la, tau, float(dt), self.substeps, int(self.integrator),
                   self.pair_rows)
        self._t += dt
