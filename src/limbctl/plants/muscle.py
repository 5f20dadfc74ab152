"""Hill-type muscle with a rigid tendon: curves and force (paper eq. 1).

Force of muscle ``j`` (Cruz Ruiz et al. 2014, eq. 1, normalized as in
Zajac 1989)::

    F_j = F0_j * (f_p(l~_j) + a_j * f_l(l~_j) * f_v(v~_j))

with ``l~ = l_fiber / l_opt`` and ``v~ = dl_fiber/dt / (v_max * l_opt)``
(lengthening positive). The tendon is rigid with a fixed length (Table 1), and
pennation is neglected, so fiber length and velocity follow from the joint
angle and velocity through the moment arm (:func:`fiber_state`).

The abstract takes its curves from Rengifo et al. 2010 without giving their
formulas or constants, so two standard closed forms are offered as a
:class:`CurveSet`:

- ``THELEN``: Thelen 2003 (J Biomech Eng 125:70), as in OpenSim's
  ``Thelen2003Muscle``.
- ``DEGROOTE``: De Groote et al. 2016 (Ann Biomed Eng 44:2922), smooth forms
  built for optimal control.

The curve functions are Numba ufuncs: they take arrays of any shape (a batch
of limbs, joints or avatars in one call) and are callable on scalars from
compiled loops, so the reference and the compiled paths share one source.
Each ufunc is its scalar body (``*_at``) with libm's ``exp``; the lane loops of
:mod:`limbctl.loop.elbow`, which LLVM vectorizes across limbs, call the same bodies with
``poly=True``: :func:`limbctl.numba_util.exp_poly` (<= 2 ulp from libm's) for ``exp``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from numba import njit, vectorize

from limbctl.errors import LimbctlError, check_positive
from limbctl.numba_util import exp_poly


FAST = {"arcp", "contract", "afn", "reassoc"}
"""LLVM fast-math flags of the hot kernels: reciprocals, fused multiply-add, fast
libm and reassociation; never the ``nnan``/``ninf`` flags, so NaN checks keep working."""


class CurveSet(enum.IntEnum):
    """Which closed-form Hill curves to use (values are passed to kernels)."""

    THELEN = 0
    DEGROOTE = 1


# --- Thelen 2003 constants (J Biomech Eng 125:70-77, eq. 1-6) ----------------
THELEN_GAMMA = 0.45
"""Shape factor of the Gaussian active force-length curve [-] (Thelen 2003)."""
THELEN_KPE = 5.0
"""Exponential shape factor of the passive curve [-] (Thelen 2003)."""
THELEN_E0 = 0.6
"""Passive strain at one max isometric force [-] (Thelen 2003, young adults)."""
THELEN_AF = 0.25
"""Force-velocity shape factor Af [-] (Thelen 2003)."""
THELEN_FLEN = 1.4
"""Eccentric force plateau [F0] (OpenSim Thelen2003Muscle default; 1.8 in the 2003 paper)."""

# --- De Groote et al. 2016 constants (Ann Biomed Eng 44:2922, Appendix) -----
_DG_B = np.array(
    [
        [0.814483478343008, 1.055033428970575, 0.162384573599574, 0.063303448465465],
        [0.433004984392647, 0.716775413397760, -0.029947116970696, 0.200356847296188],
        [0.100000000000000, 1.000000000000000, 0.353553390593274, 0.000000000000000],
    ]
)
DEGROOTE_KPE = 4.0
"""Exponential shape factor of the passive curve [-] (De Groote 2016)."""
DEGROOTE_E0 = 0.6
"""Passive strain at one max isometric force [-] (De Groote 2016)."""
_DG_D = (-0.318, -8.149, -0.374, 0.886)
"""Force-velocity constants d1..d4 [-] (De Groote 2016, eq. A6)."""


@njit(cache=True, fastmath=FAST, inline="always")
def _exp(x, poly):
    """``exp(x)``: libm's (``poly`` False, every scalar kernel) or :func:`limbctl.numba_util.exp_poly`
    (``poly`` True, the lane loops); ``poly`` is a constant where it is called, so one branch is compiled."""
    return exp_poly(x) if poly else np.exp(x)


@njit(cache=True, fastmath=FAST, inline="always")
def force_length_at(l_norm, curves, poly):
    """:func:`force_length` of one ``l_norm``; ``poly``: the ``exp`` (:func:`_exp`)."""
    if curves == 0:
        d = l_norm - 1.0
        return _exp(-d * d / THELEN_GAMMA, poly)
    f = 0.0
    for i in range(3):
        w = _DG_B[i, 2] + _DG_B[i, 3] * l_norm
        d = l_norm - _DG_B[i, 1]
        f += _DG_B[i, 0] * _exp(-0.5 * d * d / (w * w), poly)
    return f


@vectorize(["float64(float64, int64)"], cache=True, fastmath=FAST)
def force_length(l_norm, curves):
    """Active force-length multiplier ``f_l(l~)`` [-] (:func:`force_length_at` with libm's ``exp``).

    THELEN: ``exp(-(l~-1)^2 / gamma)`` (Thelen 2003, eq. 3).
    DEGROOTE: sum of three Gaussians (De Groote et al. 2016, eq. A2).

    Parameters
    ----------
    l_norm : array_like
        Normalized fiber length ``l_fiber / l_opt`` [-], any shape.
    curves : int
        A :class:`CurveSet` value.
    """
    return force_length_at(l_norm, curves, False)


@vectorize(["float64(float64, int64)"], cache=True, fastmath=FAST)
def force_length_slope(l_norm, curves):
    """Derivative ``d f_l / d l~`` of :func:`force_length` [-]."""
    if curves == 0:
        d = l_norm - 1.0
        return -2.0 * d / THELEN_GAMMA * np.exp(-d * d / THELEN_GAMMA)
    s = 0.0
    for i in range(3):
        w = _DG_B[i, 2] + _DG_B[i, 3] * l_norm
        d = l_norm - _DG_B[i, 1]
        g = _DG_B[i, 0] * np.exp(-0.5 * d * d / (w * w))
        # d/dl of -0.5 d^2 / w^2 with dw/dl = b4
        s += g * (-d / (w * w) + d * d * _DG_B[i, 3] / (w * w * w))
    return s


@njit(cache=True, fastmath=FAST, inline="always")
def passive_force_length_at(l_norm, curves, poly):
    """:func:`passive_force_length` of one ``l_norm``; ``poly``: the ``exp`` (:func:`_exp`; ``exp(kPE)``
    is a constant, libm's in both)."""
    if l_norm <= 1.0:
        return 0.0
    if curves == 0:
        kpe, e0 = THELEN_KPE, THELEN_E0
    else:
        kpe, e0 = DEGROOTE_KPE, DEGROOTE_E0
    return (_exp(kpe * (l_norm - 1.0) / e0, poly) - 1.0) / (np.exp(kpe) - 1.0)


@vectorize(["float64(float64, int64)"], cache=True, fastmath=FAST)
def passive_force_length(l_norm, curves):
    """Passive force-length multiplier ``f_p(l~)`` [-], zero at and below ``l~ = 1``.

    Both sets use ``(exp(kPE (l~-1)/e0) - 1) / (exp(kPE) - 1)`` for ``l~ > 1``
    (Thelen 2003, eq. 2; De Groote et al. 2016, eq. A3), with their own kPE.
    De Groote's form is slightly negative below optimal length; it is clipped
    to zero there (a slack fiber cannot push).
    """
    return passive_force_length_at(l_norm, curves, False)


@vectorize(["float64(float64, int64)"], cache=True, fastmath=FAST)
def passive_force_length_slope(l_norm, curves):
    """Derivative ``d f_p / d l~`` of :func:`passive_force_length` [-]."""
    if l_norm <= 1.0:
        return 0.0
    if curves == 0:
        kpe, e0 = THELEN_KPE, THELEN_E0
    else:
        kpe, e0 = DEGROOTE_KPE, DEGROOTE_E0
    return kpe / e0 * np.exp(kpe * (l_norm - 1.0) / e0) / (np.exp(kpe) - 1.0)


@njit(cache=True, fastmath=FAST, inline="always")
def force_velocity_at(v_norm, curves):
    """:func:`force_velocity` of one ``v_norm`` (no ``exp``: the lane loops inline it as it is)."""
    if curves == 0:
        if v_norm <= -1.0:
            return 0.0
        if v_norm <= 0.0:
            return (1.0 + v_norm) / (1.0 - v_norm / THELEN_AF)
        c = (2.0 + 2.0 / THELEN_AF) / (THELEN_FLEN - 1.0)
        return (1.0 + c * THELEN_FLEN * v_norm) / (1.0 + c * v_norm)
    x = _DG_D[1] * v_norm + _DG_D[2]
    f = _DG_D[0] * np.log(x + np.sqrt(x * x + 1.0)) + _DG_D[3]
    return f if f > 0.0 else 0.0


@vectorize(["float64(float64, int64)"], cache=True, fastmath=FAST)
def force_velocity(v_norm, curves):
    """Force-velocity multiplier ``f_v(v~)`` [-]; ``v~`` lengthening positive.

    THELEN: the Hill hyperbola of Thelen 2003 (eq. 6) solved for force at full
    activation and optimal length: ``(1 + v~)/(1 - v~/Af)`` when shortening
    (``f_v(-1) = 0``, ``f_v(0) = 1``), ``(1 + c Flen v~)/(1 + c v~)`` with
    ``c = (2 + 2/Af)/(Flen - 1)`` when lengthening (plateau ``Flen``).
    Thelen's activation-dependent ``v_max`` is left out so that force stays
    linear in activation, as eq. 3 of the paper requires. Clipped to 0 below
    ``v~ = -1``.
    DEGROOTE: ``d1 ln(d2 v~ + d3 + sqrt((d2 v~ + d3)^2 + 1)) + d4``
    (De Groote et al. 2016, eq. A6), clipped at 0.
    """
    return force_velocity_at(v_norm, curves)


@dataclass(frozen=True)
class MuscleParams:
    """One Hill-type muscle with a rigid tendon. Defaults are Table 1 of the paper.

    Attributes
    ----------
    max_isometric_force : float
        ``F0`` [N] (Table 1: 900, from Stroeve 1999).
    optimal_fiber_length : float
        ``l_opt`` [m] (Table 1: 0.13).
    tendon_slack_length : float
        Rigid tendon length [m] (Table 1: 0.02, fixed).
    max_contraction_velocity : float
        ``v_max`` [l_opt/s] (Thelen 2003 and De Groote 2016: 10).
    short_range_stiffness : float
        ``gamma`` [-]: short-range stiffness of the attached cross-bridges, as
        force per unit normalized stretch per unit active force (Rack & Westbury
        1974; Cui et al. 2008, J Biomech 41:1945: 23.4). 0 (default) is the
        paper's eq. 1; see :func:`pair_terms`.
    short_range_strain : float
        Normalized stretch ``delta`` [-] beyond which the short-range stiffness
        yields (Rack & Westbury 1974: about 1 % of fiber length).
    short_range_tau : float
        Time constant [s] with which the cross-bridges' reference length
        follows the fiber (their yielding under sustained stretch).
    """

    max_isometric_force: float = 900.0
    optimal_fiber_length: float = 0.13
    tendon_slack_length: float = 0.02
    max_contraction_velocity: float = 10.0
    short_range_stiffness: float = 0.0
    short_range_strain: float = 0.01
    short_range_tau: float = 0.05

    def __post_init__(self) -> None:
        check_positive("max_isometric_force", self.max_isometric_force, "N")
        check_positive("optimal_fiber_length", self.optimal_fiber_length, "m")
        check_positive("tendon_slack_length", self.tendon_slack_length, "m")
        check_positive("max_contraction_velocity", self.max_contraction_velocity, "l_opt/s")
        if not (np.isfinite(self.short_range_stiffness) and self.short_range_stiffness >= 0):
            raise LimbctlError(f"short_range_stiffness must be a finite number >= 0, got {self.short_range_stiffness!r}")
        check_positive("short_range_strain", self.short_range_strain, "")
        check_positive("short_range_tau", self.short_range_tau, "s")


@njit(cache=True, fastmath=FAST, inline="always")
def fiber_state(q, qd, r, q_rest, l_opt, v_max):
    """Normalized fiber length and velocity from the joint state (rigid tendon).

    ``l_fiber = l_opt - r (q - q_rest)`` so the fiber is at optimal length at
    the rest angle (Table 1) and a positive moment arm shortens with ``q``;
    ``dl_fiber/dt = -r qd``.

    Parameters
    ----------
    q, qd : float
        Joint angle [rad] and velocity [rad/s].
    r : float
        Moment arm [m]; positive for a flexor.
    q_rest : float
        Angle at which the fiber has its optimal length [rad].
    l_opt : float
        Optimal fiber length [m].
    v_max : float
        Max contraction velocity [l_opt/s].

    Returns
    -------
    (l_norm, v_norm) : tuple of float
        ``l~`` [-] and ``v~`` [-].
    """
    l_norm = 1.0 - r * (q - q_rest) / l_opt
    v_norm = -r * qd / (v_max * l_opt)
    return l_norm, v_norm


# --- an antagonist pair on one joint, packed for the compiled kernels ----------
(PR_R1, PR_R2, PR_QREST, PR_F0_1, PR_F0_2, PR_LOPT_1, PR_LOPT_2, PR_VMAX_1, PR_VMAX_2, PR_CURVES,
 PR_KL_1, PR_KL_2, PR_KV_1, PR_KV_2, PR_SRS_1, PR_SRS_2, PR_SRD_1, PR_SRD_2, PR_SRT_1, PR_SRT_2) = range(20)
N_PAIR = 20
"""Length of a packed pair row; bodies append their own fields after it."""
PAIR_FIELDS = ("r1", "r2", "q_rest", "f0_1", "f0_2", "l_opt_1", "l_opt_2", "v_max_1", "v_max_2", "curves",
               "kl_1", "kl_2", "kv_1", "kv_2", "srs_1", "srs_2", "srd_1", "srd_2", "srt_1", "srt_2")
"""The names of a pair row's slots, in slot order (``PR_R1`` is ``"r1"``, ...; ``_1`` the flexor,
``_2`` the extensor): moment arms [m], rest angle [rad], peak forces [N], optimal lengths [m], peak
velocities [l_opt/s], the curve set, the geometry coefficients ``r/l_opt`` and ``r/(v_max l_opt)``,
and the short-range stiffness, strain and time constant (:func:`pack_pair`)."""


def row_view(P: np.ndarray, fields: tuple) -> np.ndarray:
    """Named fields over packed float rows ``P`` ``(n, width)`` (C-contiguous, ``width >= len(fields)``):
    a structured view ``(n,)`` sharing ``P``'s memory, ``fields[i]`` at slot ``i``. The Python-level
    access to what the compiled kernels read by slot: ``row_view(P, PAIR_FIELDS)["r1"]`` are the
    flexors' moment arms [m], and writing a field writes the rows."""
    if P.ndim != 2 or P.dtype != np.float64 or not P.flags.c_contiguous or P.shape[1] < len(fields):
        raise LimbctlError(f"packed rows must be a C-contiguous float64 array (n, >= {len(fields)}), got "
                           f"{P.dtype} {P.shape}")
    dt = np.dtype({"names": list(fields), "formats": ["f8"] * len(fields),
                   "offsets": [8 * i for i in range(len(fields))], "itemsize": 8 * P.shape[1]})
    return P.view(dt)[:, 0]


def pair_view(P: np.ndarray) -> np.ndarray:
    """:func:`row_view` of pair rows (:data:`PAIR_FIELDS`), e.g. ``pair_view(P)["r2"]``."""
    return row_view(P, PAIR_FIELDS)


def pack_pair(r_flexor: float, r_extensor: float, rest_angle: float, flexor: MuscleParams,
              extensor: MuscleParams, curves: CurveSet) -> np.ndarray:
    """Pack a flexor/extensor pair on one joint into a row ``(N_PAIR,)`` for :func:`pair_terms`."""
    row = np.empty((1, N_PAIR))
    v = pair_view(row)
    v["r1"], v["r2"], v["q_rest"] = r_flexor, r_extensor, rest_angle
    v["f0_1"], v["f0_2"] = flexor.max_isometric_force, extensor.max_isometric_force
    v["l_opt_1"], v["l_opt_2"] = flexor.optimal_fiber_length, extensor.optimal_fiber_length
    v["v_max_1"], v["v_max_2"] = flexor.max_contraction_velocity, extensor.max_contraction_velocity
    v["curves"] = float(int(curves))
    # derived: the geometry of fiber_state as coefficients, l~ = 1 - kl (q - q_rest), v~ = -kv qd
    v["kl_1"], v["kl_2"] = r_flexor / v["l_opt_1"], r_extensor / v["l_opt_2"]
    v["kv_1"] = r_flexor / (v["v_max_1"] * v["l_opt_1"])
    v["kv_2"] = r_extensor / (v["v_max_2"] * v["l_opt_2"])
    v["srs_1"], v["srs_2"] = flexor.short_range_stiffness, extensor.short_range_stiffness
    v["srd_1"], v["srd_2"] = flexor.short_range_strain, extensor.short_range_strain
    v["srt_1"], v["srt_2"] = flexor.short_range_tau, extensor.short_range_tau
    row = row[0]
    return row


@njit(cache=True, inline="always")
def pair_fibers(q, qd, p):
    """``(l~1, v~1, l~2, v~2)`` of a pair row: :func:`fiber_state` with its coefficients packed
    (:func:`pack_pair`), so the hot loops divide by nothing."""
    dq = q - p[PR_QREST]
    return 1.0 - p[PR_KL_1] * dq, -p[PR_KV_1] * qd, 1.0 - p[PR_KL_2] * dq, -p[PR_KV_2] * qd


@njit(cache=True, inline="always")
def fiber_lengths(q, p):
    """Normalized fiber lengths ``(l~1, l~2)`` of a pair row at angle ``q`` [rad] (:func:`pair_fibers`)."""
    l1, _, l2, _ = pair_fibers(q, 0.0, p)
    return l1, l2


@njit(cache=True, inline="always")
def _clamp(x, d):
    return d if x > d else (-d if x < -d else x)


@njit(cache=True, inline="always")
def anchor_update(q, p, la1, la2, dt):
    """Cross-bridge reference lengths after ``dt`` [s]: they relax toward the fiber lengths at ``q``
    with ``short_range_tau`` (exact for a fiber held at that length), and never lag it by more
    than the yield stretch ``short_range_strain``."""
    if p[PR_SRS_1] == 0.0 and p[PR_SRS_2] == 0.0:
        return la1, la2  # no short-range stiffness: the reference lengths play no part
    return anchor_relax(q, p, la1, la2, np.exp(-dt / p[PR_SRT_1]), np.exp(-dt / p[PR_SRT_2]))


@njit(cache=True, inline="always")
def anchor_relax(q, p, la1, la2, E1, E2):
    """:func:`anchor_update` with its decays ``E = exp(-dt / short_range_tau)`` [-] given (the lane
    loops compute them once per limb)."""
    l1, l2 = fiber_lengths(q, p)
    la1 = l1 + _clamp(la1 - l1, p[PR_SRD_1]) * E1
    la2 = l2 + _clamp(la2 - l2, p[PR_SRD_2]) * E2
    return la1, la2


@njit(cache=True, fastmath=FAST, inline="always")
def pair_terms(q, qd, p, la1, la2):
    """``(g1, g2, fp1, fp2)``: force per unit activation and passive force [N] of the flexor (1)
    and extensor (2) of a pair row ``p`` at joint state ``(q, qd)``.

    Eq. 1 with the rigid-tendon geometry of :func:`fiber_state`:
    ``g = F0 f_l(l~) (f_v(v~) + gamma clamp(l~ - l~_a, +-delta))``, ``fp = F0 f_p(l~)``.
    The short-range term (zero with ``gamma = 0``, the paper's model) is the
    cross-bridges' elastic stretch from their reference length ``l~_a`` (``la1,
    la2``, see :func:`anchor_update`); it is proportional to activation, so
    eq. 3 stays linear in ``a`` and the inversion exact.
    """
    c = int(p[PR_CURVES])
    l1, v1, l2, v2 = pair_fibers(q, qd, p)
    fl1 = force_length(l1, c)
    fl2 = force_length(l2, c)
    return pair_forces(p, l1, l2, la1, la2, fl1, fl2, force_velocity(v1, c), force_velocity(v2, c),
                       passive_force_length(l1, c), passive_force_length(l2, c))


@njit(cache=True, fastmath=FAST, inline="always")
def pair_forces(p, l1, l2, la1, la2, fl1, fl2, fv1, fv2, fpl1, fpl2):
    """Eq. 1's ``(g1, g2, fp1, fp2)`` [N] of :func:`pair_terms` from the curves' values at the fibers
    (``fl``, ``fv``, ``fpl``: force-length, force-velocity and passive multipliers [-])."""
    g1 = p[PR_F0_1] * fl1 * fv1
    g2 = p[PR_F0_2] * fl2 * fv2
    if p[PR_SRS_1] != 0.0:
        g1 += p[PR_F0_1] * fl1 * p[PR_SRS_1] * _clamp(l1 - la1, p[PR_SRD_1])
    if p[PR_SRS_2] != 0.0:
        g2 += p[PR_F0_2] * fl2 * p[PR_SRS_2] * _clamp(l2 - la2, p[PR_SRD_2])
    fp1 = p[PR_F0_1] * fpl1
    fp2 = p[PR_F0_2] * fpl2
    return g1, g2, fp1, fp2


@njit(cache=True, fastmath=FAST, inline="always")
def pair_terms_lane(q, qd, p, la1, la2, curves):
    """:func:`pair_terms` for the lane loops: the curve set ``curves`` a constant of the loop (not read
    from the row), the curves inlined with :func:`limbctl.numba_util.exp_poly`, so a loop over limbs
    calling it vectorizes. Agrees with :func:`pair_terms` within the polynomial's 2 ulp per ``exp``."""
    l1, v1, l2, v2 = pair_fibers(q, qd, p)
    fl1 = force_length_at(l1, curves, True)
    fl2 = force_length_at(l2, curves, True)
    return pair_forces(p, l1, l2, la1, la2, fl1, fl2, force_velocity_at(v1, curves),
                       force_velocity_at(v2, curves), passive_force_length_at(l1, curves, True),
                       passive_force_length_at(l2, curves, True))


@njit(cache=True, fastmath=FAST, inline="always")
def pair_stiffness_terms(q, qd, p, la1, la2):
    """Joint stiffness of a pair row ``p``: ``(dk1, dk2, k0)`` [N m/rad].

    ``K = -d tau / d q = sum_j r_j^2 / l_opt,j dF_j/dl~_j`` (eq. 1 and the
    rigid-tendon geometry, ``dl~/dq = -r/l_opt``), with the reference lengths of
    the short-range term held (the instantaneous stiffness, for displacements
    faster than ``short_range_tau``). So ``K = dk1 a1 + dk2 a2 + k0`` with
    ``dk_j = r_j^2 F0_j / l_opt,j (f_l' (f_v + gamma s) + gamma f_l [|s| < delta])``,
    ``s = l~ - l~_a``, the stiffness per unit activation, and ``k0 = sum r^2 F0 f_p' / l_opt``.
    """
    c = int(p[PR_CURVES])
    l1, v1, l2, v2 = pair_fibers(q, qd, p)
    w1 = p[PR_R1] * p[PR_KL_1] * p[PR_F0_1]  # r^2 F0 / l_opt
    w2 = p[PR_R2] * p[PR_KL_2] * p[PR_F0_2]
    s1 = _clamp(l1 - la1, p[PR_SRD_1])
    s2 = _clamp(l2 - la2, p[PR_SRD_2])
    dk1 = w1 * (force_length_slope(l1, c) * (force_velocity(v1, c) + p[PR_SRS_1] * s1)
                + (force_length(l1, c) * p[PR_SRS_1] if abs(l1 - la1) < p[PR_SRD_1] else 0.0))
    dk2 = w2 * (force_length_slope(l2, c) * (force_velocity(v2, c) + p[PR_SRS_2] * s2)
                + (force_length(l2, c) * p[PR_SRS_2] if abs(l2 - la2) < p[PR_SRD_2] else 0.0))
    k0 = w1 * passive_force_length_slope(l1, c) + w2 * passive_force_length_slope(l2, c)
    return dk1, dk2, k0


@njit(cache=True, fastmath=False)
def pair_stiffness_batch(q, qd, P, LA, dk, k0):
    """:func:`pair_stiffness_terms` over ``n`` joints, into ``dk`` ``(n, 2)`` and ``k0`` ``(n,)``;
    ``LA`` ``(n, 2)`` are the short-range reference lengths."""
    for i in range(q.shape[0]):
        dk[i, 0], dk[i, 1], k0[i] = pair_stiffness_terms(q[i], qd[i], P[i], LA[i, 0], LA[i, 1])


@njit(cache=True, fastmath=False)
def anchors_at(q, P, LA):
    """Set the short-range reference lengths ``LA`` ``(n, 2)`` to the fiber lengths at ``q`` (no stretch)."""
    for i in range(q.shape[0]):
        LA[i, 0], LA[i, 1] = fiber_lengths(q[i], P[i])


@njit(cache=True, fastmath=False)
def anchors_update(q, P, LA, dt):
    """:func:`anchor_update` over ``n`` joints, in place."""
    for i in range(q.shape[0]):
        LA[i, 0], LA[i, 1] = anchor_update(q[i], P[i], LA[i, 0], LA[i, 1], dt)


@njit(cache=True, fastmath=False)
def pair_terms_batch(q, qd, P, LA, gain, passive):
    """:func:`pair_terms` over ``n`` joints or limbs, into ``gain`` and ``passive`` ``(n, 2)`` [N].

    ``P`` is ``(n, >= N_PAIR)``: rows may carry more fields after the pair's.
    ``LA`` ``(n, 2)``: the short-range reference lengths.
    """
    for i in range(q.shape[0]):
        g1, g2, fp1, fp2 = pair_terms(q[i], qd[i], P[i], LA[i, 0], LA[i, 1])
        gain[i, 0], gain[i, 1], passive[i, 0], passive[i, 1] = g1, g2, fp1, fp2
