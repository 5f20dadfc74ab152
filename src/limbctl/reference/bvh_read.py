"""BVH (Biovision Hierarchy) reader: any channel order, 0-6 channels per joint, End Sites, any unit.

Why limbctl owns this parser
----------------------------
The two maintained-looking readers on PyPI were measured on a 9,000-frame
(5 min at 30 fps) file of the avatar's own BVH (15 joints, 48 channels):

* ``bvh`` 0.3 (2017): parses in 0.33 s but returns every value through
  per-frame Python lookups; extracting all channels took 17.7 s.
* ``bvhio`` 1.5.4 (2025): reads in 0.46 s into per-frame ``glm`` objects, but
  a misspelt channel name is silently skipped (the values after it shift to
  the wrong joints), ``nan`` is accepted, and a frame line with extra values
  or a ``Frames:`` count below the data is not reported. It also pulls in PyGLM
  and SpatialTransform.

Neither meets "bad input is one clear line, and several minutes parse in well
under a second", so the MOTION block is parsed here in one vectorized numpy
conversion (the hierarchy is small and tokenized in Python).

Conventions (those of the format, as Blender's importer and MotionBuilder read it)
---------------------------------------------------------------------------------
* A joint's rotation channels compose in listed order, the first listed
  outermost: ``R = R_c1 R_c2 R_c3`` (intrinsic rotations, e.g.
  ``Zrotation Xrotation Yrotation`` is ``Rotation.from_euler("ZXY", ...)``).
  Angles are in degrees.
* A joint's position channels, where present, replace its ``OFFSET`` as the
  translation from the parent joint (the ROOT's are absolute), in file units;
  an axis without a position channel keeps the OFFSET's value.
* The file's unit is not stated by the format; :mod:`limbctl.reference.retarget`
  detects it from the skeleton's size.

Bad input raises :class:`~limbctl.errors.LimbctlError` with one line naming
the file and what is wrong.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from limbctl.errors import LimbctlError, check_not_directory

CHANNEL_NAMES: tuple[str, ...] = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
"""The six channel names the format defines (case as written by every exporter; matched case-insensitively)."""

_TOKEN = re.compile(r"[{}]|[^\s{}]+")

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf|infinity)", re.IGNORECASE | re.ASCII)
"""A number as the format writes it: Python's ``float()`` also takes ``1_0`` (10) and non-ASCII digits, which
no exporter writes; NaN and inf are matched here to be refused as not finite."""

FRAME_TIME_RANGE_S = (1e-4, 1.0)
"""Accepted ``Frame Time`` [s]: 10,000 to 1 frames per second (optical systems record at 30-2,000 fps,
high-speed ones up to 10,000; keyframed exports at 24-60). A longer frame time is no motion capture
(``1e6`` s would be a clip of weeks between two poses)."""

SIZE_RANGE = (0.1, 1e4)
"""Accepted size of the rest skeleton [file units]: its largest extent along a file axis (OFFSETs and End
Sites). A body of 0.5-2.5 m spans 0.5-2.5 in metres, 20-100 in inches, 50-250 in centimetres, 500-2,500 in
millimetres; 0.1 and 10,000 leave a factor 4 beyond these (a 1e30 OFFSET is no skeleton in any unit)."""

ROTATION_LIMIT_DEG = 1e6
"""Largest accepted rotation channel value [deg] (2,778 turns): a spinning root unwrapped over a long take
stays far below it; beyond ~1e13 deg a double cannot resolve 1e-3 deg, and 1e308 is no angle."""

POSITION_LIMIT_SIZES = 1e3
"""Largest accepted position channel value [rest skeleton sizes, :data:`SIZE_RANGE`]: 1.75 km for a
1.75 m body, beyond any capture volume (optical ones are 5-50 m across)."""

STEP_LIMIT_SIZES = 10.0
"""Largest accepted change of a position channel between two frames [rest skeleton sizes]: a sprint
(12 m/s, 7 heights of a 1.75 m body per second) moves less than one size per frame at 1 fps and
above; 10 also passes a spliced take's jump back to its start. A root moving 1e6 m per frame is a
corrupt file."""


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH file.

    Attributes
    ----------
    source : str
        The file name (or ``"<text>"``), used in error messages.
    names : tuple of str
        Joint names in file (depth-first) order; ``names[0]`` is the ROOT.
    parents : tuple of int
        Index of each joint's parent in :attr:`names`; -1 for the ROOT.
    offsets : ndarray, shape (J, 3)
        ``OFFSET`` of each joint from its parent [file units, the file's axes].
    channels : tuple of tuple of str
        Each joint's channel names in file order (canonical case, from :data:`CHANNEL_NAMES`).
    channel_start : tuple of int
        Column of each joint's first channel in :attr:`motion`.
    end_sites : tuple of (tuple of float or None)
        Each joint's ``End Site`` offset [file units], mean of them if several, else None.
    frame_time : float
        ``Frame Time`` [s].
    motion : ndarray, shape (F, C)
        Channel values, one row per frame [file units for positions, degrees for rotations].
    """

    source: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: tuple[int, ...]
    end_sites: tuple[tuple[float, float, float] | None, ...]
    frame_time: float
    motion: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last frame [s]."""
        return (self.n_frames - 1) * self.frame_time

    def index(self, name: str) -> int:
        """Index of joint ``name`` (raises ``LimbctlError`` if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise LimbctlError(f"{self.source}: no joint {name!r}; joints: {', '.join(self.names)}") from None

    def children(self, j: int) -> list[int]:
        return [k for k, p in enumerate(self.parents) if p == j]

    def rest_positions(self) -> np.ndarray:
        """Joint positions of the rest pose (all channels zero, OFFSETs only) [file units], shape (J, 3)."""
        pos = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):  # depth-first: a parent precedes its children
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos

    def rotation_order(self, j: int) -> str:
        """Upper-case axis letters of joint ``j``'s rotation channels in file order (``""`` if none)."""
        return "".join(c[0] for c in self.channels[j] if c.endswith("rotation"))

    def local_rotations(self, j: int) -> Rotation:
        """Joint ``j``'s rotation relative to its parent, one per frame: ``R = R_c1 R_c2 R_c3``."""
        cols = [self.channel_start[j] + k for k, c in enumerate(self.channels[j]) if c.endswith("rotation")]
        if not cols:
            return Rotation.identity(self.n_frames)
        return Rotation.from_euler(self.rotation_order(j), self.motion[:, cols], degrees=True)

    def local_translations(self, j: int) -> np.ndarray:
        """Joint ``j``'s translation from its parent per frame [file units], shape (F, 3)."""
        out = np.repeat(self.offsets[j][None, :], self.n_frames, axis=0)
        for k, c in enumerate(self.channels[j]):
            if c.endswith("position"):
                out[:, "XYZ".index(c[0])] = self.motion[:, self.channel_start[j] + k]
        return out

    def global_rotations(self) -> list[Rotation]:
        """Every joint's orientation in the file's world frame, per frame (parents composed outermost)."""
        out: list[Rotation] = []
        for j, p in enumerate(self.parents):
            local = self.local_rotations(j)
            out.append(local if p < 0 else out[p] * local)
        return out


class _Tokens:
    """Hierarchy tokens with their line numbers, for one-line error messages."""

    def __init__(self, lines: list[str], src: str):
        self.items: list[tuple[str, int]] = []
        for n, line in enumerate(lines, start=1):
            for tok in _TOKEN.findall(line):
                self.items.append((tok, n))
        self.k = 0
        self.src = src

    def peek(self) -> str | None:
        return self.items[self.k][0] if self.k < len(self.items) else None

    def line(self) -> int:
        return self.items[min(self.k, len(self.items) - 1)][1] if self.items else 0

    def next(self, what: str) -> str:
        if self.k >= len(self.items):
            raise LimbctlError(f"{self.src}: the HIERARCHY ends early; expected {what}")
        tok = self.items[self.k][0]
        self.k += 1
        return tok

    def expect(self, want: str) -> None:
        line = self.line()
        tok = self.next(repr(want))
        if tok.upper() != want.upper():
            raise LimbctlError(f"{self.src}: line {line}: expected {want!r}, got {tok!r}")

    def number(self, what: str) -> float:
        line = self.line()
        tok = self.next(what)
        try:
            value = _float(tok)
        except ValueError:
            raise LimbctlError(f"{self.src}: line {line}: {what} must be a number, got {tok!r}") from None
        if not np.isfinite(value):
            raise LimbctlError(f"{self.src}: line {line}: {what} must be finite, got {tok!r}")
        return value


def _float(tok: str) -> float:
    """``float(tok)`` for a token :data:`_NUMBER` matches, else ``ValueError``."""
    if not _NUMBER.fullmatch(tok):
        raise ValueError(tok)
    return float(tok)


def _canonical_channel(tok: str, joint: str, line: int, src: str) -> str:
    for c in CHANNEL_NAMES:
        if tok.lower() == c.lower():
            return c
    raise LimbctlError(
        f"{src}: line {line}: joint {joint!r}: unknown channel {tok!r}; allowed: {', '.join(CHANNEL_NAMES)}"
    )


def _parse_hierarchy(tk: _Tokens):
    src = tk.src
    names: list[str] = []
    parents: list[int] = []
    offsets: list[tuple[float, float, float]] = []
    channels: list[tuple[str, ...]] = []
    ends: list[list[tuple[float, float, float]]] = []

    def offset(owner: str) -> tuple[float, float, float]:
        tk.expect("OFFSET")
        return tuple(tk.number(f"{owner} OFFSET {a}") for a in "xyz")  # type: ignore[return-value]

    def joint(parent: int) -> None:
        line = tk.line()
        name = tk.next("a joint name")
        if name in ("{", "}"):
            raise LimbctlError(f"{src}: line {line}: expected a joint name, got {name!r}")
        if name in names:
            raise LimbctlError(f"{src}: line {line}: joint name {name!r} appears twice; names must be unique")
        idx = len(names)
        names.append(name)
        parents.append(parent)
        ends.append([])
        tk.expect("{")
        offsets.append(offset(f"joint {name!r}"))
        if (tk.peek() or "").upper() == "CHANNELS":
            tk.next("CHANNELS")
            line = tk.line()
            count = tk.number(f"joint {name!r} CHANNELS count")
            if count != int(count) or not 0 <= count <= 6:
                raise LimbctlError(f"{src}: line {line}: joint {name!r}: CHANNELS count must be 0 to 6, got {count:g}")
            chans = []
            for _ in range(int(count)):
                cl = tk.line()
                tok = tk.next(f"a channel name of joint {name!r}")
                if tok in ("{", "}") or tok.upper() in ("JOINT", "END", "OFFSET"):
                    raise LimbctlError(
                        f"{src}: line {cl}: joint {name!r}: CHANNELS {int(count)} but fewer channel names are listed"
                    )
                chans.append(_canonical_channel(tok, name, cl, src))
            if len(set(chans)) != len(chans):
                raise LimbctlError(f"{src}: line {line}: joint {name!r}: a channel is listed twice: {' '.join(chans)}")
            nxt = tk.peek()
            if nxt is not None and any(nxt.lower() == c.lower() for c in CHANNEL_NAMES):
                raise LimbctlError(
                    f"{src}: line {tk.line()}: joint {name!r}: CHANNELS {int(count)} but more channel names are listed"
                )
            channels.append(tuple(chans))
        else:
            channels.append(())
        while True:
            line = tk.line()
            tok = tk.next(f"'JOINT', 'End Site' or '}}' closing joint {name!r}")
            up = tok.upper()
            if up == "JOINT":
                joint(idx)
            elif up == "END":
                tk.expect("Site")
                tk.expect("{")
                ends[idx].append(offset(f"End Site of {name!r}"))
                tk.expect("}")
            elif tok == "}":
                return
            else:
                raise LimbctlError(f"{src}: line {line}: expected 'JOINT', 'End Site' or '}}' in joint {name!r}, got {tok!r}")

    line = tk.line()
    tok = tk.next("ROOT")
    if tok.upper() != "ROOT":
        raise LimbctlError(f"{src}: line {line}: the HIERARCHY must start with ROOT, got {tok!r}")
    joint(-1)
    if tk.peek() is not None:
        tok = tk.peek()
        raise LimbctlError(
            f"{src}: line {tk.line()}: unexpected {tok!r} after the ROOT's closing brace (a BVH file holds one hierarchy)"
        )
    end_sites = tuple(tuple(np.mean(e, axis=0).tolist()) if e else None for e in ends)
    return names, parents, np.array(offsets, dtype=float).reshape(-1, 3), channels, end_sites


def _header_value(line: str, key: str, src: str, lineno: int) -> str:
    pattern = r"\s+".join(key.split())
    m = re.match(rf"\s*{pattern}\s*:?\s*(\S+)\s*$", line, flags=re.IGNORECASE)
    if not m:
        raise LimbctlError(f"{src}: line {lineno}: expected '{key}: <value>' after MOTION, got {line.strip()!r}")
    return m.group(1)


def _check_plausible(clip: BvhClip, lineno: list[int]) -> None:
    """Refuse a finite but absurd clip (see :data:`SIZE_RANGE` and the limits after it); ``lineno``: each
    frame's file line."""
    src, names, offsets, motion = clip.source, clip.names, clip.offsets, clip.motion
    with np.errstate(over="ignore", invalid="ignore"):  # an OFFSET near 1e308 sums to inf: refused below
        pos = clip.rest_positions()
        pts = np.vstack([pos] + [pos[j] + np.asarray(e) for j, e in enumerate(clip.end_sites) if e is not None])
        size = float(np.max(np.ptp(pts, axis=0)))
    lo, hi = SIZE_RANGE
    if size > 0 and not lo <= size <= hi:  # no size at all is the retarget's to refuse (no up direction)
        far = int(np.argmax(np.max(np.abs(offsets), axis=1)))
        raise LimbctlError(
            f"{src}: the rest skeleton spans {size:.4g} file units (joint {names[far]!r} OFFSET "
            f"{' '.join(f'{x:g}' for x in offsets[far])}); a body in metres, centimetres, millimetres or inches "
            f"spans {lo:g} to {hi:g} of them")
    kinds = [c for ch in clip.channels for c in ch]
    rot = np.array([c.endswith("rotation") for c in kinds], dtype=bool)

    def refuse(k: int, c: int, what: str) -> None:
        j = int(np.searchsorted(clip.channel_start, c, side="right") - 1)
        raise LimbctlError(f"{src}: line {lineno[k]}: frame {k + 1}, joint {names[j]!r} {kinds[c]} {what}")

    if rot.any():
        big = np.abs(motion[:, rot]) > ROTATION_LIMIT_DEG
        if big.any():
            k, c = np.argwhere(big)[0]
            c = int(np.flatnonzero(rot)[c])
            refuse(int(k), c, f"is {motion[k, c]:g} deg; rotations must be within +-{ROTATION_LIMIT_DEG:g} deg")
    if (~rot).any() and size > 0:
        cols = np.flatnonzero(~rot)
        p = motion[:, cols]
        big = np.abs(p) > POSITION_LIMIT_SIZES * size
        if big.any():
            k, c = np.argwhere(big)[0]
            refuse(int(k), int(cols[c]), f"is {p[k, c]:g} file units; positions must be within "
                                         f"+-{POSITION_LIMIT_SIZES:g} rest skeleton sizes ({size:.4g} units)")
        step = np.abs(np.diff(p, axis=0)) > STEP_LIMIT_SIZES * size
        if step.any():
            k, c = np.argwhere(step)[0]
            refuse(int(k) + 1, int(cols[c]), f"moves {p[k + 1, c] - p[k, c]:g} file units from the frame before; "
                                             f"a position may move at most {STEP_LIMIT_SIZES:g} rest skeleton sizes "
                                             f"({size:.4g} units) per frame")


def parse_bvh(text: str, source: str = "<text>") -> BvhClip:
    """Parse the text of a BVH file.

    Parameters
    ----------
    text : str
        The whole file.
    source : str
        Name used in error messages (the file path).

    Returns
    -------
    BvhClip

    Raises
    ------
    LimbctlError
        One line naming ``source`` and what is wrong: no ``HIERARCHY`` or
        ``MOTION``, a malformed joint, an unknown or repeated channel name, a
        ``Frames:`` count that disagrees with the frame lines, a frame line with
        the wrong number of values, a value that is not a number, NaN or inf; a
        ``Frame Time`` outside :data:`FRAME_TIME_RANGE_S`, a rest skeleton outside
        :data:`SIZE_RANGE`, a channel beyond :data:`ROTATION_LIMIT_DEG` or
        :data:`POSITION_LIMIT_SIZES`, a position jumping over :data:`STEP_LIMIT_SIZES`
        in one frame. A leading UTF-8 byte-order mark is skipped.
    """
    src = source
    lines = text.removeprefix("\ufeff").splitlines()
    first = next((k for k, l in enumerate(lines) if l.strip()), None)
    if first is None or lines[first].strip().upper() != "HIERARCHY":
        raise LimbctlError(f"{src}: no HIERARCHY section (a BVH file starts with the line HIERARCHY)")
    m_idx = next((k for k in range(first + 1, len(lines)) if lines[k].strip().upper() == "MOTION"), None)
    if m_idx is None:
        raise LimbctlError(f"{src}: no MOTION section after the HIERARCHY")
    tk = _Tokens(lines[first + 1 : m_idx], src)
    for k in range(len(tk.items)):  # report hierarchy lines as file lines
        tk.items[k] = (tk.items[k][0], tk.items[k][1] + first + 1)
    names, parents, offsets, channels, end_sites = _parse_hierarchy(tk)
    starts = np.concatenate([[0], np.cumsum([len(c) for c in channels])]).astype(int)
    n_ch = int(starts[-1])

    body = [(k, lines[k]) for k in range(m_idx + 1, len(lines)) if lines[k].strip()]
    if len(body) < 2:
        raise LimbctlError(f"{src}: the MOTION section needs 'Frames: N' and 'Frame Time: S' lines")
    n_txt = _header_value(body[0][1], "Frames", src, body[0][0] + 1)
    if not (n_txt.isascii() and n_txt.isdigit() and int(n_txt) >= 1):  # int() also takes 1_0 and non-ASCII digits
        raise LimbctlError(f"{src}: line {body[0][0] + 1}: Frames must be a whole number >= 1, got {n_txt!r}")
    n_frames = int(n_txt)
    ft_txt = _header_value(body[1][1], "Frame Time", src, body[1][0] + 1)
    try:
        frame_time = _float(ft_txt)
    except ValueError:
        frame_time = float("nan")
    if not (np.isfinite(frame_time) and frame_time > 0):
        raise LimbctlError(f"{src}: line {body[1][0] + 1}: Frame Time must be a number > 0 s, got {ft_txt!r}")
    lo, hi = FRAME_TIME_RANGE_S
    if not lo <= frame_time <= hi:
        raise LimbctlError(f"{src}: line {body[1][0] + 1}: Frame Time must be within [{lo:g}, {hi:g}] s "
                           f"({1 / hi:g} to {1 / lo:g} frames per second), got {ft_txt}")

    rows = body[2:]
    if len(rows) != n_frames:
        raise LimbctlError(f"{src}: Frames: {n_frames} but the MOTION section has {len(rows)} frame lines")
    split = [r[1].split() for r in rows]
    lens = np.fromiter((len(s) for s in split), dtype=np.int64, count=len(split))
    bad = np.flatnonzero(lens != n_ch)
    if bad.size:
        k = int(bad[0])
        raise LimbctlError(
            f"{src}: line {rows[k][0] + 1}: frame {k + 1} has {lens[k]} values; the HIERARCHY declares {n_ch} channels"
        )
    flat = [tok for s in split for tok in s]
    # numpy, as float(), also reads 1_0 as 10 and non-ASCII digits: lines with either are read token by token
    try:
        motion = None if any("_" in r or not r.isascii() for _, r in rows) else np.array(flat, dtype=np.float64)
    except ValueError:
        motion = None
    if motion is None:
        for k, s in enumerate(split):
            for tok in s:
                if not _NUMBER.fullmatch(tok):
                    raise LimbctlError(f"{src}: line {rows[k][0] + 1}: frame {k + 1}: {tok!r} is not a number")
        raise AssertionError("numpy refused a value _NUMBER matches")  # pragma: no cover
    motion = motion.reshape(n_frames, n_ch)
    finite = np.isfinite(motion)
    if not finite.all():
        k, c = (int(x) for x in np.argwhere(~finite)[0])
        j = int(np.searchsorted(starts, c, side="right") - 1)
        raise LimbctlError(
            f"{src}: line {rows[k][0] + 1}: frame {k + 1}, joint {names[j]!r} {channels[j][c - starts[j]]} is "
            f"{motion[k, c]}; channel values must be finite"
        )
    motion.flags.writeable = False
    offsets.flags.writeable = False
    clip = BvhClip(
        source=src,
        names=tuple(names),
        parents=tuple(parents),
        offsets=offsets,
        channels=tuple(channels),
        channel_start=tuple(int(s) for s in starts[:-1]),
        end_sites=end_sites,
        frame_time=frame_time,
        motion=motion,
    )
    _check_plausible(clip, [r[0] + 1 for r in rows])
    return clip


def read_bvh(path: str | os.PathLike) -> BvhClip:
    """Read and parse a BVH file (see :func:`parse_bvh`).

    Raises
    ------
    LimbctlError
        If the file is missing, not UTF-8/Latin-1 text, or not valid BVH (one line naming the file).
    """
    p = Path(path)
    check_not_directory("--bvh", p)
    if not p.is_file():
        raise LimbctlError(f"--bvh: no such file {str(p)!r}")
    raw = p.read_bytes()
    if b"\0" in raw[:4096]:
        raise LimbctlError(f"{p}: not a text file (a BVH file is text)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")  # some exporters write Latin-1 joint names
    return parse_bvh(text, str(p))
