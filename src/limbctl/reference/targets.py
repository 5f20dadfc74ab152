"""Reference trajectories: what the joint controllers are asked to follow.

Each reference gives ``(q_r, qd_r, qdd_r)`` at any time, for ``n`` joints at
once, and accepts an array of times (then the result has shape
``(len(t), n)``). The controller feeds ``qdd_r`` forward and closes a PID on
the error (:mod:`limbctl.control.controller`).

- :class:`StepReference`: the target at once (a raw step).
- :class:`SmoothStep`: the step through the critically damped third-order
  filter ``wn^3 / (s + wn)^3``. With the PID's poles at the same ``-wn`` this
  is the textbook two-degree-of-freedom PID with set-point weights 0 on the
  proportional and derivative terms (I-PD; Astrom & Hagglund 2006, sec. 3.4):
  a step then gives no overshoot, where a PID with integral action on a raw
  step must overshoot (the integral of the error has to return to zero).
- :class:`MinimumJerk`: Flash & Hogan 1985's minimum-jerk profile over a
  given movement duration.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from numba import njit

from limbctl.errors import check_finite, check_nonnegative, check_positive

REF_STEP, REF_SMOOTH, REF_MINJERK = 0, 1, 2
"""Reference kinds inside the compiled kernels (see :func:`reference_point`)."""


@njit(cache=True, inline="always")
def reference_point(kind, q0, q1, prm, t):
    """``(q_r, qd_r, qdd_r)`` of one joint at time ``t`` [s] after the move starts (``t >= 0``).

    ``kind``: ``REF_STEP`` (``prm`` unused), ``REF_SMOOTH`` (``prm = wn`` [rad/s]:
    ``q0 + D (1 - e^-x (1 + x + x^2/2))``, ``x = wn t``) or ``REF_MINJERK``
    (``prm`` = duration [s]: ``q0 + D (10 s^3 - 15 s^4 + 6 s^5)``, Flash & Hogan 1985).
    """
    D = q1 - q0
    if kind == REF_STEP:
        return q1, 0.0, 0.0
    if kind == REF_SMOOTH:
        x = prm * t
        ex = np.exp(-x)
        return q0 + D * (1.0 - ex * (1.0 + x + 0.5 * x * x)), D * prm * 0.5 * x * x * ex, \
            D * prm * prm * ex * (x - 0.5 * x * x)
    s = t / prm
    if s > 1.0:
        s = 1.0
    s2 = s * s
    return (q0 + D * s2 * s * (10.0 - 15.0 * s + 6.0 * s2), D * s2 * (30.0 - 60.0 * s + 30.0 * s2) / prm,
            D * s * (60.0 - 180.0 * s + 120.0 * s2) / (prm * prm))


@njit(cache=True, fastmath=False)
def reference_table(kind, q0, q1, prm, t0, t, out_q, out_qd, out_qdd):
    """:func:`reference_point` for joints ``(n,)`` at times ``(m,)`` into ``(m, n)`` arrays.

    Before ``t0`` the reference rests at ``q0``.
    """
    for i in range(t.shape[0]):
        for j in range(q0.shape[0]):
            if t[i] < t0:
                out_q[i, j], out_qd[i, j], out_qdd[i, j] = q0[j], 0.0, 0.0
            else:
                out_q[i, j], out_qd[i, j], out_qdd[i, j] = reference_point(kind, q0[j], q1[j], prm, t[i] - t0)


def evaluate_reference(kind, start, target, prm, t0, t):
    """Reference of ``kind`` for joints ``start, target`` ``(n,)`` at scalar or array times ``t`` [s].

    Returns ``(q, qd, qdd)``, each ``(n,)`` for a scalar ``t``, else ``t.shape + (n,)``.
    """
    t = np.asarray(t, dtype=float)
    ts = np.atleast_1d(t)
    shape = (ts.size, start.shape[0])
    q, qd, qdd = np.empty(shape), np.empty(shape), np.empty(shape)
    reference_table(kind, start, target, float(prm), float(t0), ts, q, qd, qdd)
    if t.ndim == 0:
        return q[0], qd[0], qdd[0]
    return q.reshape(t.shape + (-1,)), qd.reshape(t.shape + (-1,)), qdd.reshape(t.shape + (-1,))


class ReferenceMode(enum.Enum):
    """How a step to a target becomes a reference trajectory."""

    STEP = "step"
    SMOOTH = "smooth"
    MINJERK = "minjerk"


def _as_row(x) -> np.ndarray:
    return np.atleast_1d(np.asarray(x, dtype=float))


def _check_move(ref) -> None:
    """Coerce ``start, target`` of a frozen reference to float rows and validate ``t0``."""
    object.__setattr__(ref, "start", _as_row(ref.start))
    object.__setattr__(ref, "target", _as_row(ref.target))
    check_finite("start", ref.start)
    check_finite("target", ref.target)
    check_nonnegative("t0", ref.t0, "s")


@dataclass(frozen=True)
class StepReference:
    """A step from ``start`` to ``target`` [rad] at time ``t0`` [s]."""

    start: np.ndarray
    target: np.ndarray
    t0: float = 0.0

    def __post_init__(self) -> None:
        _check_move(self)

    def __call__(self, t):
        return evaluate_reference(REF_STEP, self.start, self.target, 0.0, self.t0, t)


@dataclass(frozen=True)
class SmoothStep:
    """A step shaped by ``wn^3/(s + wn)^3`` [rad, rad/s, rad/s^2].

    ``q_r = q0 + D (1 - exp(-x) (1 + x + x^2/2))`` with ``x = wn (t - t0)`` and
    ``D = target - start``; its derivatives are exact.
    """

    start: np.ndarray
    target: np.ndarray
    wn: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        _check_move(self)
        check_positive("wn", self.wn, "rad/s")

    def __call__(self, t):
        return evaluate_reference(REF_SMOOTH, self.start, self.target, self.wn, self.t0, t)


@dataclass(frozen=True)
class MinimumJerk:
    """Minimum-jerk move (Flash & Hogan 1985) from ``start`` to ``target`` [rad] over ``duration`` [s].

    ``q_r = q0 + D (10 s^3 - 15 s^4 + 6 s^5)`` with ``s = (t - t0)/duration`` clipped to [0, 1].
    """

    start: np.ndarray
    target: np.ndarray
    duration: float
    t0: float = 0.0

    def __post_init__(self) -> None:
        _check_move(self)
        check_positive("duration", self.duration, "s")

    def __call__(self, t):
        return evaluate_reference(REF_MINJERK, self.start, self.target, self.duration, self.t0, t)


CSV_COLUMNS = {"t_s": "s", "q_deg": "deg", "qdot_deg_s": "deg/s", "qddot_deg_s2": "deg/s^2"}
"""The columns :class:`CsvReference` reads, with their units; others are ignored."""


def read_reference_csv(path) -> dict[str, np.ndarray]:
    """The known columns (:data:`CSV_COLUMNS`) of a reference CSV, each checked.

    The file must be UTF-8 text (a byte-order mark is dropped), with a header row
    naming ``t_s`` and ``q_deg`` (spaces around names are ignored) and at least two
    data rows, none with more values than the header has names. Every value read must be a
    finite number, and ``t_s`` strictly increasing. Raises :class:`~limbctl.errors.LimbctlError`
    with one line naming the file, the column and the row (file line number) otherwise.
    """
    import csv
    import io

    from limbctl.errors import LimbctlError

    name = str(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise LimbctlError(f"--reference-csv: cannot read {name!r} ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise LimbctlError(f"--reference-csv {name}: not UTF-8 text (byte {exc.start}); "
                           "expected a CSV with columns t_s, q_deg") from None
    if "\0" in text:
        raise LimbctlError(f"--reference-csv {name}: not a text file (it holds NUL bytes); "
                           "expected a CSV with columns t_s, q_deg")
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise LimbctlError(f"--reference-csv {name}: malformed CSV ({exc})") from None
    rows = [(i + 1, r) for i, r in enumerate(rows) if any(c.strip() for c in r)]  # (file line, cells)
    if not rows:
        raise LimbctlError(f"--reference-csv {name}: empty; needs a header row with t_s, q_deg")
    header = [h.strip() for h in rows[0][1]]
    missing = [c for c in ("t_s", "q_deg") if c not in header]
    if missing:
        found = ", ".join(repr(h) for h in header)
        raise LimbctlError(f"--reference-csv {name}: no column {', '.join(missing)} (needs t_s, q_deg; optional "
                           f"qdot_deg_s, qddot_deg_s2); the header has {found}")
    dup = sorted({h for h in header if h in CSV_COLUMNS and header.count(h) > 1})
    if dup:
        raise LimbctlError(f"--reference-csv {name}: column {', '.join(dup)} appears twice")
    data = rows[1:]
    if len(data) < 2:
        raise LimbctlError(f"--reference-csv {name}: needs at least 2 data rows, got {len(data)}")
    for line, r in data:
        if any(c.strip() for c in r[len(header):]):  # a trailing empty cell (a spreadsheet's comma) is no value
            raise LimbctlError(f"--reference-csv {name}: line {line} has {len(r)} cells, more than the header's "
                               f"{len(header)} ({', '.join(header)})")
    cols = {}
    for c in CSV_COLUMNS:
        if c not in header:
            continue
        j = header.index(c)
        vals = np.empty(len(data))
        for i, (line, r) in enumerate(data):
            cell = r[j].strip() if j < len(r) else ""
            try:
                vals[i] = float(cell)
            except ValueError:
                raise LimbctlError(f"--reference-csv {name}: {c} on line {line} must be a number, "
                                   f"got {cell!r}") from None
            if not math.isfinite(vals[i]):
                raise LimbctlError(f"--reference-csv {name}: {c} on line {line} must be finite, got {cell!r}")
        cols[c] = vals
    bad = np.nonzero(np.diff(cols["t_s"]) <= 0)[0]
    if bad.size:
        i = bad[0] + 1
        raise LimbctlError(f"--reference-csv {name}: t_s must be strictly increasing; line {data[i][0]} has "
                           f"{cols['t_s'][i]:g} s after {cols['t_s'][i - 1]:g} s")
    return cols


class CsvReference:
    """A user's reference trajectory from a CSV file, for one joint.

    Columns ``t_s`` and ``q_deg`` are required; ``qdot_deg_s`` and
    ``qddot_deg_s2`` are used if present, else the derivatives come from a
    cubic spline through the samples (``scipy.interpolate.CubicSpline``, natural
    ends). After the last sample the reference holds its last angle. The file is
    read and checked by :func:`read_reference_csv`.
    """

    def __init__(self, path, joint_range: tuple[float, float]):
        from scipy.interpolate import CubicSpline

        from limbctl.errors import LimbctlError

        name = str(path)
        cols = read_reference_csv(path)
        t, q = cols["t_s"], np.radians(cols["q_deg"])
        lo, hi = joint_range
        if np.any(q < lo) or np.any(q > hi):
            raise LimbctlError(f"{name}: q_deg must be within [{np.degrees(lo):g}, {np.degrees(hi):g}] deg")
        self.t = t
        self.start = q[:1]
        self.target = q[-1:]
        with np.errstate(all="ignore"):  # an overflowing spline is refused below
            try:
                spline = CubicSpline(t, q, bc_type="natural")
            except ValueError:  # scipy refuses slopes that overflow
                spline = None
        if spline is None or not np.all(np.isfinite(spline.c)):
            steps = np.diff(t)
            raise LimbctlError(f"--reference-csv {name}: t_s steps from {steps.min():g} to {steps.max():g} s (t_s "
                               f"{t[0]:g} .. {t[-1]:g} s) overflow the cubic spline through q_deg; give times in "
                               "seconds on the run's scale")
        self._q = spline
        self._qd = (lambda x: np.interp(x, t, np.radians(cols["qdot_deg_s"]))) if "qdot_deg_s" in cols \
            else spline.derivative(1)
        self._qdd = (lambda x: np.interp(x, t, np.radians(cols["qddot_deg_s2"]))) if "qddot_deg_s2" in cols \
            else spline.derivative(2)

    def __call__(self, t):
        tc = min(max(float(t), self.t[0]), self.t[-1])
        if t > self.t[-1]:
            return np.array([self._q(tc)]), np.zeros(1), np.zeros(1)
        return np.array([self._q(tc)]), np.array([self._qd(tc)]), np.array([self._qdd(tc)])


def make_reference(mode: ReferenceMode, start, target, wn: float, duration: float | None = None, t0: float = 0.0):
    """The reference of ``mode`` for a move from ``start`` to ``target`` [rad]."""
    if mode is ReferenceMode.STEP:
        return StepReference(start, target, t0)
    if mode is ReferenceMode.SMOOTH:
        return SmoothStep(start, target, wn, t0)
    if duration is None:
        raise ValueError("minimum-jerk reference needs a movement duration [s]")
    return MinimumJerk(start, target, duration, t0)
