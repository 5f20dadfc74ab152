"""OpenSim Storage files (``.sto``) out: time series OpenSim's ``TimeSeriesTable`` and ``Storage`` load.

The format written is OpenSim 4's (``STOFileAdapter``): a name line, ``version=1``, ``nRows=``,
``nColumns=`` (``time`` included), ``inDegrees=yes|no``, ``endheader``, a tab-separated label row
beginning with ``time``, then tab-separated rows, numbers in ``%.9g`` (nine significant digits: a float32's
precision and more; an activation of 0.123456789 round-trips to 1e-9). Files are written through an
:class:`limbctl.io.OutputSet` (atomically, with the rest of a run's outputs).
"""

from __future__ import annotations

import io as _io

import numpy as np

from limbctl.errors import LimbctlError


def storage_text(name: str, time: np.ndarray, labels, data: np.ndarray, in_degrees: bool = False,
                 comments=(), fmt: str = "%.9g") -> str:
    """A Storage file's text: ``time`` ``(F,)`` [s] strictly increasing, ``data`` ``(F, n)`` finite, one
    column per label (labels: no tab, newline or blank; unique, none ``time``). ``comments``: free-text
    header lines (no ``=``, no ``endheader``)."""
    t = np.asarray(time, float)
    x = np.asarray(data, float).reshape(t.size, -1)
    labels = [str(s) for s in labels]
    if x.shape[1] != len(labels):
        raise LimbctlError(f"storage {name!r}: {x.shape[1]} data columns but {len(labels)} labels")
    if t.ndim != 1 or t.size < 1 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
        raise LimbctlError(f"storage {name!r}: time must be finite and strictly increasing")
    if not np.all(np.isfinite(x)):
        r, c = (int(v[0]) for v in np.nonzero(~np.isfinite(x)))
        raise LimbctlError(f"storage {name!r}: column {labels[c]!r} at t={t[r]:.6g} s is not finite")
    bad = [s for s in labels if not s or any(ch.isspace() for ch in s) or s.lower() == "time"]
    if bad or len(set(labels)) != len(labels):
        raise LimbctlError(f"storage {name!r}: labels must be unique, non-empty, without blanks and not 'time', "
                           f"got {bad[0] if bad else 'a duplicate'!r}")
    for c in comments:
        if "=" in c or "\n" in c or c.strip().lower() == "endheader":
            raise LimbctlError(f"storage {name!r}: a header comment may not hold '=', a newline or endheader: {c!r}")
    buf = _io.StringIO()
    buf.write(f"{name}\nversion=1\nnRows={t.size}\nnColumns={len(labels) + 1}\n"
              f"inDegrees={'yes' if in_degrees else 'no'}\n")
    for c in comments:
        buf.write(c + "\n")
    buf.write("endheader\n")
    buf.write("\t".join(["time", *labels]) + "\n")
    np.savetxt(buf, np.column_stack([t, x]), fmt=fmt, delimiter="\t")
    return buf.getvalue()


def write_storage(out, filename: str, name: str, time, labels, data, in_degrees: bool = False, comments=()) -> None:
    """:func:`storage_text` into the output set ``out`` as ``filename``."""
    out.write_text(filename, storage_text(name, time, labels, data, in_degrees, comments))
