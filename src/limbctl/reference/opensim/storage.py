"""OpenSim's Storage files (``.mot``, ``.sto``): a header up to ``endheader``, a row of column labels, and
rows of numbers, the first column ``time``.

The header styles read (OpenSim's ``Storage`` and ``TimeSeriesTable`` write the first; older tools the
others; OpenSim 4's documentation of the file formats, "Storage (.sto) Files" and "Motion (.mot) Files"):

- version 1: a name line, then ``key=value`` lines (``version=1``, ``nRows=``, ``nColumns=``,
  ``inDegrees=yes|no``, free text), ``endheader``;
- version 0 / SIMM's motion files: a name line, ``nRows=`` / ``nColumns=`` or ``datarows N`` /
  ``datacolumns N`` (whitespace instead of ``=``), ``range T0 T1``, ``endheader``.

Everything is checked on reading, and every refusal is one line naming the file and the line (and the
column): a missing ``endheader`` or ``time`` column, a row of the wrong length, a value that is not a
number or is NaN/infinite, a time column that does not increase, ``nRows``/``nColumns`` that disagree
with the table, duplicate labels, an ``inDegrees`` that is neither ``yes`` nor ``no`` (and, for a file of
coordinates, a missing one: whether 90 is degrees or radians cannot be guessed).
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from limbctl.errors import LimbctlError, check_not_directory

HEADER_LINES_MAX = 10_000
"""A file with no ``endheader`` in this many lines is refused (it is not a Storage file) [-]."""


@dataclass(frozen=True)
class Storage:
    """A Storage file's contents.

    Attributes
    ----------
    source : str
        The file's path, as given.
    name : str
        The header's first line (OpenSim's name of the table).
    header : dict
        Header ``key -> value`` (strings, keys lower-cased), free-text lines left out.
    labels : tuple of str
        Column labels, ``time`` first.
    time : ndarray ``(F,)``
        The time column [s], strictly increasing.
    data : ndarray ``(F, n)``
        The other columns, as written (degrees when :attr:`in_degrees`, for the rotational ones).
    in_degrees : bool | None
        ``inDegrees`` (None: the header has none).
    first_data_line : int
        The file's line number (1-based) of the first row, for messages.
    """

    source: str
    name: str
    header: dict
    labels: tuple
    time: np.ndarray
    data: np.ndarray
    in_degrees: bool | None
    first_data_line: int
    _index: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def columns(self) -> tuple:
        """The labels of :attr:`data`'s columns (every label but ``time``)."""
        return self.labels[1:]

    def column(self, label: str) -> np.ndarray:
        """The column ``label`` ``(F,)``, as written."""
        if not self._index:
            self._index.update({n: i for i, n in enumerate(self.columns)})
        try:
            return self.data[:, self._index[label]]
        except KeyError:
            raise LimbctlError(f"{self.source}: no column {label!r}") from None

    @property
    def frame_time(self) -> float:
        """Mean sampling interval [s]."""
        return float((self.time[-1] - self.time[0]) / max(self.time.size - 1, 1))


_KEY = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_ ]*?)\s*(?:=\s*|\s+)(.*?)\s*$")
_ALIASES = {"datarows": "nrows", "datacolumns": "ncolumns"}


def _int(source: str, line: int, key: str, value: str) -> int:
    try:
        return int(value)
    except ValueError:
        raise LimbctlError(f"{source}: line {line}: {key}={value!r} must be a whole number") from None


def read_storage(path: str | os.PathLike, flag: str = "--mot", coordinates: bool = False) -> Storage:
    """Read an OpenSim Storage file (``.mot``/``.sto``, any header style of the module docstring).

    ``flag``: the option the file came from, for messages about the file itself (missing, a directory).
    ``coordinates``: the file holds coordinates (an IK result), so ``inDegrees`` must be given.
    Raises :class:`LimbctlError` (one line: file, line, column) on any defect listed in the module docstring.
    """
    p = Path(path)
    src = str(path)
    check_not_directory(flag, p)
    if not p.is_file():
        raise LimbctlError(f"{flag}: no such file {src!r}")
    try:
        text = p.read_text(encoding="utf-8", errors="strict")
    except UnicodeDecodeError as exc:
        raise LimbctlError(f"{flag}: {src!r} is not a text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise LimbctlError(f"{flag}: cannot read {src!r} ({exc.strerror or exc})") from None
    lines = text.splitlines()
    end = None
    for i, line in enumerate(lines[:HEADER_LINES_MAX]):
        if line.strip().lower() == "endheader":
            end = i
            break
    if end is None:
        raise LimbctlError(f"{src}: no 'endheader' line: not an OpenSim Storage (.mot/.sto) file")
    name = lines[0].strip() if end > 0 else ""
    header: dict = {}
    for i in range(1, end):
        m = _KEY.match(lines[i])
        if not m or " " in m.group(1):
            continue  # free text ("Units are S.I. units ...")
        key = m.group(1).lower()
        header[_ALIASES.get(key, key)] = (m.group(2), i + 1)
    in_degrees = None
    if "indegrees" in header:
        v, ln = header["indegrees"]
        if v.strip().lower() not in ("yes", "no"):
            raise LimbctlError(f"{src}: line {ln}: inDegrees={v!r} must be yes or no")
        in_degrees = v.strip().lower() == "yes"
    elif coordinates:
        raise LimbctlError(f"{src}: the header (lines 1-{end + 1}) has no inDegrees=yes|no: whether its angles are "
                           "degrees or radians cannot be guessed; add the line before endheader")
    # the labels: the first non-empty line after endheader
    k = end + 1
    while k < len(lines) and not lines[k].strip():
        k += 1
    if k >= len(lines):
        raise LimbctlError(f"{src}: nothing after endheader (line {end + 1}): no column labels")
    labels = tuple(lines[k].split("\t") if "\t" in lines[k] else lines[k].split())
    labels = tuple(s.strip() for s in labels)
    while labels and labels[-1] == "":
        labels = labels[:-1]  # a trailing tab (OpenSim's GRF files have them)
    if not labels or labels[0].lower() != "time":
        raise LimbctlError(f"{src}: line {k + 1}: the first column must be 'time', got {labels[0] if labels else ''!r}")
    if "" in labels:
        raise LimbctlError(f"{src}: line {k + 1}: column {labels.index('') + 1} has an empty label")
    seen = set()
    for c, lab in enumerate(labels):
        if lab in seen:
            raise LimbctlError(f"{src}: line {k + 1}: column {c + 1} label {lab!r} appears twice")
        seen.add(lab)
    n = len(labels)
    if "ncolumns" in header:
        v, ln = header["ncolumns"]
        nc = _int(src, ln, "nColumns", v)
        if nc != n:
            raise LimbctlError(f"{src}: line {ln}: nColumns={nc} but line {k + 1} labels {n} columns")
    first = k + 1
    rows, line_no = [], []
    for i in range(first, len(lines)):
        s = lines[i]
        if not s.strip():
            continue
        parts = s.split()
        if len(parts) != n:
            raise LimbctlError(f"{src}: line {i + 1}: {len(parts)} values, the labels (line {k + 1}) name {n} columns")
        rows.append(parts)
        line_no.append(i + 1)
    if not rows:
        raise LimbctlError(f"{src}: no data rows after the labels (line {k + 1})")
    try:
        table = np.array(rows, dtype=float)
    except ValueError:
        for r, parts in enumerate(rows):
            for c, s in enumerate(parts):
                try:
                    float(s)
                except ValueError:
                    raise LimbctlError(f"{src}: line {line_no[r]}, column {c + 1} ({labels[c]}): {s!r} is not a "
                                       "number") from None
        raise
    bad = ~np.isfinite(table)
    if bad.any():
        r, c = (int(x[0]) for x in np.nonzero(bad))
        raise LimbctlError(f"{src}: line {line_no[r]}, column {c + 1} ({labels[c]}): {rows[r][c]} (values must be "
                           "finite numbers)")
    if "nrows" in header:
        v, ln = header["nrows"]
        nr = _int(src, ln, "nRows", v)
        if nr != len(rows):
            raise LimbctlError(f"{src}: line {ln}: nRows={nr} but the file has {len(rows)} rows")
    t = table[:, 0]
    dt = np.diff(t)
    if np.any(dt <= 0):
        r = int(np.argmax(dt <= 0)) + 1
        raise LimbctlError(f"{src}: line {line_no[r]}: time {t[r]:.9g} s does not increase from the row before "
                           f"(line {line_no[r - 1]}: {t[r - 1]:.9g} s); the time column must increase strictly")
    data = table[:, 1:].copy()
    t = t.copy()
    t.flags.writeable = False
    data.flags.writeable = False
    return Storage(src, name, {key: v for key, (v, _) in header.items()}, labels, t, data, in_degrees, first)


def check_uniform(st: Storage, what: str = "the motion") -> float:
    """The frame time [s] of a uniformly sampled file, or :class:`LimbctlError` naming the first row off
    the uniform grid by more than a quarter frame (files round their times, 60 Hz to 8 decimals; a zero-phase
    filter needs a uniform sampling)."""
    ft = st.frame_time
    if st.time.size < 2:
        raise LimbctlError(f"{st.source}: {what} has one row only: at least 2 are needed")
    off = np.abs(st.time - (st.time[0] + ft * np.arange(st.time.size)))
    if off.max() > 0.25 * ft:
        r = int(np.argmax(off > 0.25 * ft))
        raise LimbctlError(f"{st.source}: line {st.first_data_line + r}: time {st.time[r]:.9g} s is off the uniform "
                           f"sampling of {what} ({ft:.6g} s per row) by {off[r]:.3g} s; resample it uniformly")
    if not math.isfinite(ft) or ft <= 0:
        raise LimbctlError(f"{st.source}: bad sampling interval {ft!r} s")
    return ft
