"""File output: atomic writes, and output sets that land whole or not at all.

A run writes every file of its output set into a staging directory inside the
target directory and swaps the set in only once everything has been written (the
earlier set moved aside, the new one moved in, the earlier one put back if any
rename fails), so a failure (bad input found late, a diverging simulation, a
full disk, a rename refused midway, Ctrl-C) leaves the earlier set as it was and
no partial file behind.
"""

from __future__ import annotations

import csv
import io as _io
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from limbctl import interrupts
from limbctl.errors import LimbctlError


def check_out_dir(path: str | os.PathLike, flag: str = "--out") -> Path:
    """Check that ``path`` is, or can be created as, a writable directory; create nothing.

    Raises :class:`LimbctlError` naming ``flag``. Used before a long run, so
    that a bad ``--out`` fails at once and a failed run leaves nothing behind.
    An empty path is refused (it would write into the working directory).
    """
    if str(path).strip() == "":
        raise LimbctlError(f"{flag} must name a directory, got '' (use . for the working directory)")
    p = Path(path)
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise LimbctlError(f"{flag}: cannot write to directory {str(p)!r} ({str(probe)!r} is not a directory)")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise LimbctlError(f"{flag}: cannot write to directory {str(p)!r} (permission denied)")
    return p


def prepare_out_dir(path: str | os.PathLike) -> tuple[Path, bool]:
    """Create ``path`` if needed and check it is writable.

    Returns ``(path, created)``. Raises :class:`LimbctlError` naming ``--out``.
    """
    check_out_dir(path)
    p = Path(path)
    created = not p.exists()
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p, prefix=".limbctl-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise LimbctlError(f"--out: cannot write to directory {str(p)!r} ({exc.strerror or exc})") from None
    return p, created


class OutputSet:
    """Files that appear together or not at all.

    Usage::

        with OutputSet(out_dir) as out:
            np.savez(out.path("run.npz"), ...)
            out.write_text("summary.json", text)

    The files are written into a staging directory ``.limbctl-new-*`` inside the
    directory. On success the set is swapped in whole: every file of the earlier set
    is moved aside into ``.limbctl-old-*``, every new one moved in, and the earlier
    set then deleted; if any rename fails (or Ctrl-C comes), the new files are taken
    out and the earlier ones put back, so the directory holds the earlier set as it
    was. On error nothing is moved, and the staging directory is removed (and the
    directory too, if this set created it and it is empty). Files that are not
    members of the set are never touched. A process killed outright (SIGKILL, power
    loss) in the middle of a swap leaves the earlier set in ``.limbctl-old-*``.

    ``members``: every file name this kind of output set can hold (e.g. both
    ``motion.mp4`` and ``motion.gif``, written or not). On commit, a member
    left in the directory by an earlier run but not written this time is
    removed, so the folder never mixes two runs; :attr:`removed` lists them.
    """

    def __init__(self, directory: str | os.PathLike, members: frozenset[str] | set[str] | tuple = ()):
        self.directory, self._created = prepare_out_dir(directory)
        self._stage = Path(tempfile.mkdtemp(dir=self.directory, prefix=".limbctl-new-"))
        self._names: dict[str, None] = {}  # the names written, in order
        self.members = frozenset(members)
        self.removed: list[str] = []
        """Names of stale members removed on commit (see ``members``)."""

    def path(self, name: str) -> Path:
        """The path to write ``name`` at: in the staging directory, it becomes ``directory / name`` on commit."""
        self._names[name] = None
        return self._stage / name

    def write_text(self, name: str, text: str) -> Path:
        self.path(name).write_text(text)
        return self.directory / name

    def write_bytes(self, name: str, data: bytes) -> Path:
        self.path(name).write_bytes(data)
        return self.directory / name

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        committed = False
        try:
            if exc_type is None:
                interrupts.check()  # a Ctrl-C a library swallowed: nothing lands
                self._swap()
                committed = True
        finally:
            shutil.rmtree(self._stage, ignore_errors=True)
            if not committed and self._created:
                try:
                    self.directory.rmdir()
                except OSError:
                    pass

    def _swap(self) -> None:
        """Move the earlier set aside, the new one in; on any failure put the earlier set back."""
        new = list(self._names)
        old = [n for n in sorted(self.members | set(new))
               if (self.directory / n).is_symlink() or (self.directory / n).is_file()]
        aside = Path(tempfile.mkdtemp(dir=self.directory, prefix=".limbctl-old-"))
        moved, placed = [], []
        try:
            for name in old:
                os.replace(self.directory / name, aside / name)
                moved.append(name)
            for name in new:
                os.replace(self._stage / name, self.directory / name)
                placed.append(name)
        except BaseException as err:
            try:
                for n in moved:
                    os.replace(aside / n, self.directory / n)  # over the new file of that name, if placed
                for n in set(placed) - set(moved):
                    (self.directory / n).unlink()
                aside.rmdir()
            except OSError as undo:
                raise LimbctlError(f"--out: cannot write {str(self.directory / name)!r} ({_why(err)}), nor put the "
                                   f"earlier files back ({_why(undo)}): they are in {str(aside)!r}") from None
            if isinstance(err, OSError):
                raise LimbctlError(f"--out: cannot write {str(self.directory / name)!r} ({_why(err)}); the earlier "
                                   "files are as they were") from None
            raise
        self.removed = [n for n in moved if n not in self._names]
        shutil.rmtree(aside, ignore_errors=True)


def _why(err: BaseException) -> str:
    return (err.strerror if isinstance(err, OSError) else None) or str(err) or type(err).__name__


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    p = Path(path)
    with OutputSet(p.parent) as out:
        out.write_text(p.name, text)


def csv_text(columns: dict[str, np.ndarray], fmt: str = "%.9g") -> str:
    """A CSV table (header + rows) of equal-length 1-D columns."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=float) for k in names])
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for row in data:
        w.writerow([fmt % x for x in row])
    return buf.getvalue()


def json_safe(obj):
    """``obj`` with numpy scalars and arrays made Python, and every non-finite float made ``None``.

    Strict JSON has no NaN or infinity; an undefined metric (the rise time of a
    hold, a recovery that never came) is written as ``null``. Dict keys, lists,
    tuples and nested arrays are converted recursively.
    """
    if isinstance(obj, dict):
        return {(k.item() if isinstance(k, np.generic) else k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def json_text(obj) -> str:
    """Strict JSON (non-finite numbers as ``null``, see :func:`json_safe`), indented for people."""

    def default(o):
        raise TypeError(f"not JSON serializable: {type(o).__name__}")

    return json.dumps(json_safe(obj), indent=2, allow_nan=False, default=default) + "\n"


def factor_text(x) -> str:
    """A ratio such as the real-time factor [-] for a summary table, to 2 significant digits
    (``0.34x``, ``4.5x``, ``1200x``), or ``unknown`` when there is none (no wall time)."""
    if x is None or not math.isfinite(x):
        return "unknown"
    return f"{float(f'{x:.2g}'):g}x"
