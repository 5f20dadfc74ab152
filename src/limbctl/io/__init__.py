"""File output: atomic writes, and output sets that land whole or not at all.

A run writes every file of its output set to a temporary name in the target
directory and renames them all only once everything has been written, so a
failure (bad input found late, a diverging simulation, a full disk) leaves no
partial file behind.
"""

from __future__ import annotations

import csv
import io as _io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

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

    On success every temporary file is renamed to its final name; on error
    they are all removed (and the directory too, if this set created it and
    it is empty).

    ``members``: every file name this kind of output set can hold (e.g. both
    ``motion.mp4`` and ``motion.gif``, written or not). On commit, a member
    left in the directory by an earlier run but not written this time is
    removed, so the folder never mixes two runs; :attr:`removed` lists them.
    """

    def __init__(self, directory: str | os.PathLike, members: frozenset[str] | set[str] | tuple = ()):
        self.directory, self._created = prepare_out_dir(directory)
        self._pending: list[tuple[Path, Path]] = []
        self.members = frozenset(members)
        self.removed: list[str] = []
        """Names of stale members removed on commit (see ``members``)."""

    def path(self, name: str) -> Path:
        """A temporary path in the directory that becomes ``name`` on commit."""
        final = self.directory / name
        suffix = "".join(Path(name).suffixes)
        fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=f".{Path(name).stem}-", suffix=suffix)
        os.close(fd)
        self._pending.append((Path(tmp), final))
        return Path(tmp)

    def write_text(self, name: str, text: str) -> Path:
        tmp = self.path(name)
        tmp.write_text(text)
        return self.directory / name

    def write_bytes(self, name: str, data: bytes) -> Path:
        tmp = self.path(name)
        tmp.write_bytes(data)
        return self.directory / name

    def __enter__(self) -> "OutputSet":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            umask = os.umask(0)
            os.umask(umask)
            try:
                for tmp, final in self._pending:
                    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
                    os.replace(tmp, final)
                written = {final.name for _, final in self._pending}
                for name in sorted(self.members - written):
                    stale = self.directory / name
                    if stale.is_file() or stale.is_symlink():
                        stale.unlink()
                        self.removed.append(name)
            except OSError as err:
                for tmp, _ in self._pending:
                    tmp.unlink(missing_ok=True)
                self._pending.clear()
                raise LimbctlError(f"--out: cannot write {str(final)!r} ({err.strerror or err})") from None
        else:
            for tmp, _ in self._pending:
                tmp.unlink(missing_ok=True)
            if self._created:
                try:
                    self.directory.rmdir()
                except OSError:
                    pass
        self._pending.clear()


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
