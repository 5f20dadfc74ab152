"""Step-response and tracking metrics of a recorded run."""

from __future__ import annotations

import numpy as np


def rise_time(t: np.ndarray, y: np.ndarray, y0: float, y1: float, lo: float = 0.1, hi: float = 0.9) -> float:
    """Time [s] from ``lo`` to ``hi`` of the way from ``y0`` to ``y1`` (NaN if never reached, or no move)."""
    if y1 == y0:
        return float("nan")
    frac = (y - y0) / (y1 - y0)
    i_lo = np.argmax(frac >= lo)
    i_hi = np.argmax(frac >= hi)
    if frac[i_lo] < lo or frac[i_hi] < hi:
        return float("nan")
    return float(t[i_hi] - t[i_lo])


def settling_time(t: np.ndarray, y: np.ndarray, y0: float, y1: float, band: float = 0.02) -> float:
    """First time [s] after which ``y`` stays within ``band`` of the step ``|y1 - y0|`` around ``y1``."""
    outside = np.abs(y - y1) > band * abs(y1 - y0)
    if outside[-1]:
        return float("nan")
    if not outside.any():
        return float(t[0])
    last = np.nonzero(outside)[0][-1]
    return float(t[last + 1])


def overshoot(y: np.ndarray, y0: float, y1: float) -> float:
    """Largest excursion beyond ``y1`` in the direction of the move (>= 0, same units as ``y``)."""
    direction = np.sign(y1 - y0)
    return float(max(0.0, np.max(direction * (y - y1))))


def max_deviation(y: np.ndarray, y_ref: np.ndarray) -> float:
    """``max |y - y_ref|``."""
    return float(np.max(np.abs(y - y_ref)))


def recovery_time(t: np.ndarray, y: np.ndarray, y_ref: np.ndarray, t_start: float, tol: float) -> float:
    """Time [s] after ``t_start`` until ``|y - y_ref|`` stays below ``tol`` (NaN if never)."""
    after = t >= t_start
    dev = np.abs(y - y_ref) > tol
    idx = np.nonzero(dev & after)[0]
    if idx.size == 0:
        return 0.0
    if idx[-1] == t.size - 1:
        return float("nan")
    return float(t[idx[-1] + 1] - t_start)


def bursts(t: np.ndarray, e: np.ndarray, t_end: float, rise: float = 0.25) -> list[dict]:
    """Bursts of one muscle's excitation before ``t_end`` [s].

    A burst is a run of samples above ``hold + rise (peak - hold)``, where
    ``hold`` is the excitation at ``t_end`` (the holding level) and ``peak`` the
    largest excitation before it. Returns ``[{onset_s, offset_s, peak, peak_s}]``
    in time order (empty if the muscle never rises above its hold).
    """
    win = t <= t_end
    tt, ee = t[win], e[win]
    hold = float(ee[-1])
    peak = float(ee.max())
    if peak - hold <= 1e-6:
        return []
    above = ee > hold + rise * (peak - hold)
    out = []
    k = 0
    while k < above.size:
        if not above[k]:
            k += 1
            continue
        j = k
        while j + 1 < above.size and above[j + 1]:
            j += 1
        i = k + int(np.argmax(ee[k:j + 1]))
        out.append({"onset_s": float(tt[k]), "offset_s": float(tt[j]), "peak": float(ee[i]), "peak_s": float(tt[i])})
        k = j + 1
    return out


def is_triphasic(agonist: list[dict], antagonist: list[dict]) -> bool:
    """Agonist burst, then an antagonist burst, then a second agonist burst (Osu et al. 2004)."""
    for a1 in agonist:
        for b in antagonist:
            if b["onset_s"] > a1["onset_s"]:
                for a2 in agonist:
                    if a2["onset_s"] > b["onset_s"]:
                        return True
    return False


REACH_TOLERANCE_DEG = 1.0
"""Final error [deg] beyond which a run has not reached its target: the bench's criterion for
a peer to count (within 1 deg of 41 deg), ~2 % of the paper's 56 deg move (its settling band)."""

RANGE_TOLERANCE_DEG = 1.0
"""How far past its range [deg] a joint may go before the run is flagged as leaving it. The
elbow's soft limit (200 N m/rad) gives 1 deg under 3.5 N m, twice the forearm's weight torque:
a limb resting on its stop. Beyond that, something drove it through the stop."""


def left_range(t: np.ndarray, q: np.ndarray, lo, hi, tol: float) -> dict | None:
    """The first excursion of ``q`` ``(N+1, n)`` past ``[lo, hi]`` ``(n,)`` by more than ``tol`` (same units).

    Returns ``None`` if it stays within, else ``{joint, t_s, extreme, extreme_t_s}``: the
    joint's index, when it first left, and its angle furthest out (and when) over the run.
    """
    q = np.asarray(q, float).reshape(len(t), -1)
    lo = np.broadcast_to(np.asarray(lo, float), q.shape[1:])
    hi = np.broadcast_to(np.asarray(hi, float), q.shape[1:])
    beyond = np.maximum(lo - q, q - hi)  # > 0 outside
    out = beyond > tol
    if not out.any():
        return None
    k, j = np.argwhere(out)[0]
    i = int(np.argmax(beyond[:, j]))
    return {"joint": int(j), "t_s": float(t[k]), "extreme": float(q[i, j]), "extreme_t_s": float(t[i])}


GRF_LOADED_N = 20.0
"""A foot carries load when its vertical force exceeds this [N] (the gait-event threshold,
:data:`limbctl.reference.opensim.forces.LOADED_N`)."""
AXES = ("x", "y", "z")


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    """Pearson's correlation, None with fewer than 3 samples or a constant series."""
    if a.size < 3 or np.std(a) == 0 or np.std(b) == 0:
        return None
    return float(np.corrcoef(a, b)[0, 1])


def grf_comparison(model_force: np.ndarray, plate_force: np.ndarray, body_weight_n: float, forward, up,
                   sides=("right", "left"), loaded_n: float = GRF_LOADED_N) -> dict:
    """Computed against measured ground reaction, per foot: ``vertical`` (along ``up``) and ``fore_aft``
    (along ``forward``), each ``rms_N``, ``rms_bw`` (over ``body_weight_n`` [N]), ``correlation`` (Pearson)
    and ``n_frames``, over the frames where the plate and the model both carry load (vertical force above
    ``loaded_n`` [N]).

    ``model_force``, ``plate_force``: ``(S, F, 3)`` [N] in the world frame at the same frames."""
    out = {}
    for k, side in enumerate(sides):
        mv, pv = model_force[k] @ up, plate_force[k] @ up
        both = (mv > loaded_n) & (pv > loaded_n)
        res = {"n_frames": int(both.sum()),
               "fraction_of_plate_stance": float(both.sum() / max((pv > loaded_n).sum(), 1))}
        for name, axis in (("vertical", up), ("fore_aft", forward)):
            a, b = model_force[k][both] @ axis, plate_force[k][both] @ axis
            rms = float(np.sqrt(np.mean((a - b) ** 2))) if a.size else None
            res[name] = {"rms_N": rms, "rms_bw": None if rms is None else rms / body_weight_n,
                         "correlation": _corr(a, b)}
        out[side] = res
    return out


def residual_summary(force: np.ndarray, moment: np.ndarray, body_weight_n: float, axes=AXES) -> dict:
    """The root's residual wrench over a run, as OpenSim's CMC reports it: ``force_N`` and ``moment_Nm``,
    each with ``peak`` (largest magnitude), ``rms`` and ``mean`` per axis, ``peak_force_bw``: the
    largest magnitude of the force vector over ``body_weight_n`` [N] (at least any one axis' peak), and
    ``peak_force_axis_bw``: each axis' peak over ``body_weight_n`` (OpenSim reports its residual actuators
    per axis; a bound of ``b`` per axis lets the vector reach ``sqrt(3) b``).

    ``force`` [N], ``moment`` [N m]: ``(F, 3)`` per frame."""
    def per(x):
        return {"peak": {a: float(np.abs(x[:, i]).max()) for i, a in enumerate(axes)},
                "rms": {a: float(np.sqrt(np.mean(x[:, i] ** 2))) for i, a in enumerate(axes)},
                "mean": {a: float(np.mean(x[:, i])) for i, a in enumerate(axes)}}

    force, moment = np.asarray(force, float), np.asarray(moment, float)
    return {"force_N": per(force), "moment_Nm": per(moment),
            "peak_force_bw": float(np.linalg.norm(force, axis=1).max() / body_weight_n),
            "peak_force_axis_bw": {a: float(np.abs(force[:, i]).max() / body_weight_n) for i, a in enumerate(axes)},
            "axes": list(axes)}
