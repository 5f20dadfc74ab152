"""Errors and input validation.

Every check names the parameter and its allowed range, so that the CLI can
print one line and exit non-zero.
"""

from __future__ import annotations

import contextlib
import math
import os
import warnings

import numpy as np


class LimbctlError(ValueError):
    """Bad input: the message names the parameter and what is allowed."""


class SimulationDiverged(RuntimeError):
    """The state left the finite numbers; the message gives the time and state (:func:`diverged`)."""


DIVERGED_JOINTS_SHOWN = 3
"""Joints a :func:`diverged` message names (the fastest); the exception's ``state`` holds them all."""


def diverged(t: float, cause: str, t_state: float, names, q_deg, qd_deg, **more) -> SimulationDiverged:
    """A :class:`SimulationDiverged` of one short line: when, why, and the joints turning fastest.

    ``t`` [s]: the end of the control period in which the state went bad; ``cause``: what was
    seen; ``t_state`` [s], ``q_deg``, ``qd_deg`` ``(n_joints,)``: the last state known (after a
    bad acceleration MuJoCo resets its data, so the state at ``t`` is not the run's), per joint of
    ``names``. The message names the :data:`DIVERGED_JOINTS_SHOWN` fastest joints (a non-finite
    one first), about 300 characters where the whole state of 25 joints took 2,000; the
    exception's ``state`` holds it all (``t_s``, ``joints``, ``q_deg``, ``qd_deg`` and ``more``,
    e.g. the activations).
    """
    q, qd = np.asarray(q_deg, float), np.asarray(qd_deg, float)
    speed = np.where(np.isfinite(q) & np.isfinite(qd), np.abs(qd), np.inf)
    fastest = np.argsort(-speed, kind="stable")[:DIVERGED_JOINTS_SHOWN]
    shown = ", ".join(f"{names[i]} {q[i]:.3g} deg {qd[i]:.3g} deg/s" for i in fastest)
    rest = f" ({len(fastest)} of {len(names)}; all in SimulationDiverged.state)" if len(names) > len(fastest) else ""
    exc = SimulationDiverged(f"state diverged at t={t:.6g} s ({cause}); state at t={t_state:.6g} s, fastest: "
                             f"{shown}{rest}")
    exc.state = {"t_s": t_state, "joints": tuple(names), "q_deg": q, "qd_deg": qd, **more}
    return exc


@contextlib.contextmanager
def warnings_held():
    """Python warnings raised in the block, shown when it ends, unless it ends refusing (bad input,
    a divergence) or interrupted.

    A check often refuses bad input after a library has warned about it (scipy's overflow in a
    reference CSV with a time of 1e300, numpy's in a BVH offset of 1e308): the refusal is then one
    line, not a line after warnings about its cause. Otherwise the warnings are issued again, as
    they came (the filters in force apply).
    """
    refused = False
    try:
        with warnings.catch_warnings(record=True) as held:
            try:
                yield
            except (LimbctlError, SimulationDiverged, KeyboardInterrupt):
                refused = True
                raise
    finally:
        if not refused:
            for w in held:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)


def check_not_directory(flag: str, path) -> None:
    """Raise if the input file ``path`` given to ``flag`` is a directory (else "no such file" would be said)."""
    if os.path.isdir(path):
        raise LimbctlError(f"{flag}: {str(path)!r} is a directory, not a file")


def check_finite(name: str, value) -> None:
    """Raise if ``value`` (scalar or array) holds NaN or inf."""
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise LimbctlError(f"{name} must be finite, got {value!r}")


def enum_choices(kind) -> str:
    """The members of the Enum ``kind`` as a user spells them, comma-separated: each one's value, or for an
    ``IntEnum`` (whose values are codes) its lower-case name, as the CLI's choices (:func:`limbctl.cli.flags.enum_type`)."""
    return ", ".join(m.name.lower() if isinstance(m, int) else str(m.value) for m in kind)


def check_enum(name: str, value, kind, error: type = LimbctlError) -> None:
    """Raise ``error`` (a :class:`LimbctlError`) unless ``value`` is a member of the Enum ``kind``: the one message
    of every Enum check, ``NAME must be one of A, B, got VALUE`` (:func:`enum_choices`)."""
    if not isinstance(value, kind):
        raise error(f"{name} must be one of {enum_choices(kind)}, got {value!r}")


def parse_enum(name: str, text, kind, error: type = LimbctlError):
    """The member of the Enum ``kind`` a user spelled ``text`` (:func:`enum_choices`: a value, or an ``IntEnum``'s
    lower-case name); else :func:`check_enum`'s message."""
    for m in kind:
        if isinstance(text, str) and text == (m.name.lower() if isinstance(m, int) else m.value):
            return m
        if text is m:  # already a member
            return m
    check_enum(name, text, kind, error)
    raise error(f"{name} must be one of {enum_choices(kind)}, got {text!r}")  # not reached: check_enum raised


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
