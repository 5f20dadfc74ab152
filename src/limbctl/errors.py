"""Errors and input validation.

Every check names the parameter and its allowed range, so that the CLI can
print one line and exit non-zero.
"""

from __future__ import annotations

import math

import numpy as np


class LimbctlError(ValueError):
    """Bad input: the message names the parameter and what is allowed."""


class SimulationDiverged(RuntimeError):
    """The state left the finite numbers; the message gives the time and state."""


def diverged_message(t: float, cause: str, t_state: float, names, q_deg, qd_deg) -> str:
    """One line for :class:`SimulationDiverged`: when, why, and the last sound state.

    ``t`` [s]: the end of the control period in which the state went bad;
    ``cause``: what was seen; ``t_state`` [s], ``q_deg``, ``qd_deg``: the state at
    the start of that period (after a bad acceleration MuJoCo resets its data, so
    the state at ``t`` is not the run's), per joint of ``names``.
    """
    q = ", ".join(f"{n}={x:.4g}" for n, x in zip(names, np.asarray(q_deg, float).tolist()))
    qd = ", ".join(f"{n}={x:.4g}" for n, x in zip(names, np.asarray(qd_deg, float).tolist()))
    return (f"state diverged at t={t:.6g} s ({cause}); state at t={t_state:.6g} s: q [deg] {q}; "
            f"qd [deg/s] {qd}")


def check_finite(name: str, value) -> None:
    """Raise if ``value`` (scalar or array) holds NaN or inf."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise LimbctlError(f"{name} must be finite, got {value!r}")


def check_positive(name: str, value: float, unit: str = "") -> None:
    """Raise unless ``value`` is a finite number > 0."""
    if not (np.isfinite(value) and value > 0):
        raise LimbctlError(f"{name} must be a finite number > 0{' ' + unit if unit else ''}, got {value!r}")


def check_nonnegative(name: str, value: float, unit: str = "") -> None:
    """Raise unless ``value`` is a finite number >= 0."""
    if not (np.isfinite(value) and value >= 0):
        raise LimbctlError(f"{name} must be a finite number >= 0{' ' + unit if unit else ''}, got {value!r}")


def check_range(name: str, value, lo: float, hi: float, unit: str = "") -> None:
    """Raise unless every element of ``value`` lies in the closed range [lo, hi]."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < lo) or np.any(arr > hi):
        u = f" {unit}" if unit else ""
        raise LimbctlError(f"{name} must be within [{lo:g}, {hi:g}]{u}, got {value!r}")


def check_range_deg(name: str, value_rad, lo_rad: float, hi_rad: float) -> None:
    """Like :func:`check_range` for angles held in radians but reported in degrees."""
    arr = np.asarray(value_rad, dtype=float)
    if not np.all(np.isfinite(arr)) or np.any(arr < lo_rad) or np.any(arr > hi_rad):
        shown = np.round(np.degrees(arr), 3)
        shown = float(shown) if shown.ndim == 0 else shown.tolist()
        raise LimbctlError(
            f"{name} must be within [{math.degrees(lo_rad):g}, {math.degrees(hi_rad):g}] deg, "
            f"got {shown}"
        )
