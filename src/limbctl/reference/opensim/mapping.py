"""Coordinate mappings: an OpenSim model's coordinates onto a MuJoCo model's joints.

A mapping is a TOML file (:data:`SHIPPED`: ``gait2392``, ``rajagopal``; or the user's ``--map FILE.toml``):

.. code-block:: toml

    name = "gait2392"
    [root]                       # the pelvis's six coordinates -> the model's free root
    rotation = ["pelvis_tilt", "pelvis_list", "pelvis_rotation"]
    rotation_order = "ZXY"       # body-fixed (intrinsic) order of those rotations
    translation = ["pelvis_tx", "pelvis_ty", "pelvis_tz"]   # in OpenSim's ground (Y up)
    source_height_m = 0.934      # pelvis origin above the calcaneus origin, standing [m] (scale = "height")
    [feet]                       # the model's feet (each with its subtree); default calcn_r / calcn_l
    right = ["calcn_r"]
    left = ["calcn_l"]
    [coordinates]                # q_model = sign * gain * q_file + offset; unlisted coordinates map by name
    knee_angle_r = { sign = -1 }
    knee_r = { joint = "knee_angle_r", sign = 1, offset_deg = 0 }   # another name; offset_m for a slide
    lumbar_extension = { joint = "flex_extension", gain = 0.5333 }  # one joint of a coupled chain (> 0)

Every key is checked (a typo is refused, not ignored). With ``--map auto`` (:func:`detect`), the file's own
coordinates choose between the shipped maps: a ``knee_angle_r_beta`` column is Rajagopal's; otherwise knee
angles that are never above 10 deg and go below -5 deg are Gait2392's convention (its range -120..10 deg),
and knee angles within 0..120 deg are Rajagopal's (MyoSuite's convention).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from limbctl.errors import LimbctlError, check_not_directory

SHIPPED = ("gait2392", "rajagopal")
"""The mappings shipped in ``reference/opensim/maps/``."""
AUTO = "auto"
ORDERS = {"".join(p) for p in __import__("itertools").permutations("XYZ")}
_TOP = {"name", "description", "root", "feet", "coordinates"}
_ROOT = {"rotation", "rotation_order", "translation", "source_height_m"}
_COORD = {"joint", "sign", "gain", "offset_deg", "offset_m"}
KNEE_GAIT2392_MAX_DEG = 10.0
"""Gait2392's knee range ends at +10 deg (``knee_angle_r`` in -120..10 deg, gait2392_simbody.osim)."""
KNEE_GAIT2392_EVIDENCE_DEG = -5.0
"""A knee angle below this [deg] in a file is flexion in Gait2392's convention (Rajagopal's and MyoSuite's
knee stop at 0 deg)."""


@dataclass(frozen=True)
class CoordinateMap:
    """One file coordinate onto one model joint: ``q_model = sign * gain * q_file + offset`` (``offset`` [rad]
    for a hinge, [m] for a slide; ``gain`` > 0 [-], 1 unless the model's joint drives a chain of joints coupled
    to it, as MyoSuite's lumbar coordinates each turn five vertebrae: the file's angle over the chain's total
    rotation per unit of the joint)."""

    coordinate: str
    joint: str
    sign: float
    offset: float
    gain: float = 1.0


@dataclass(frozen=True)
class Mapping:
    """A parsed mapping (see the module docstring).

    Attributes
    ----------
    name, source : str
        Its name, and the file it came from.
    rotation, translation : tuple of str
        The root's three rotational and three translational coordinates (empty: the file has no root).
    rotation_order : str
        Body-fixed order of ``rotation`` (``"ZXY"``: OpenSim's pelvis).
    source_height_m : float | None
        Standing height of the source model's pelvis origin above its calcaneus origin [m].
    feet : dict
        ``"right"`` / ``"left"`` -> the model's foot body names.
    coordinates : dict
        File coordinate -> :class:`CoordinateMap`, for the coordinates listed (the others map by name).
    """

    name: str
    source: str
    rotation: tuple
    translation: tuple
    rotation_order: str
    source_height_m: float | None
    feet: dict
    coordinates: dict

    def coordinate(self, name: str) -> CoordinateMap:
        """The map of ``name``: the listed one, else by name with sign +1 and offset 0."""
        return self.coordinates.get(name) or CoordinateMap(name, name, 1.0, 0.0)

    def describe(self) -> dict:
        """The mapping as ``summary.json`` reports it."""
        return {"name": self.name, "source": self.source, "root_rotation": list(self.rotation),
                "root_rotation_order": self.rotation_order, "root_translation": list(self.translation),
                "source_height_m": self.source_height_m, "feet": {k: list(v) for k, v in self.feet.items()},
                "listed": {k: {"joint": c.joint, "sign": c.sign, "gain": c.gain, "offset": c.offset}
                           for k, c in self.coordinates.items()}}


def shipped_path(name: str):
    """The shipped mapping ``name``'s file (a :class:`importlib.resources` traversable)."""
    return resources.files("limbctl.reference.opensim") / "maps" / f"{name}.toml"


def load_mapping(spec: str, flag: str = "--map") -> Mapping:
    """A shipped mapping by name (:data:`SHIPPED`) or a TOML file's path; one-line errors name the key."""
    if spec in SHIPPED:
        text, src = shipped_path(spec).read_text(), f"{spec} (shipped)"
    else:
        p = Path(spec)
        if p.suffix.lower() != ".toml" and not p.exists():
            raise LimbctlError(f"{flag} {spec!r}: not a shipped mapping ({', '.join(SHIPPED)}, {AUTO}) nor a TOML file")
        check_not_directory(flag, p)
        if not p.is_file():
            raise LimbctlError(f"{flag}: no such file {spec!r}")
        text, src = p.read_text(), str(p)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise LimbctlError(f"{flag}: {src}: not valid TOML ({exc})") from None
    return parse_mapping(doc, src, flag)


def _check_keys(where: str, got, allowed: set, flag: str) -> None:
    if not isinstance(got, dict):
        raise LimbctlError(f"{flag}: {where} must be a table, got {type(got).__name__}")
    extra = sorted(set(got) - allowed)
    if extra:
        raise LimbctlError(f"{flag}: {where}: unknown key {extra[0]!r}; allowed: {', '.join(sorted(allowed))}")


def _names(where: str, v, n: int | None, flag: str) -> tuple:
    if not isinstance(v, list) or not all(isinstance(s, str) and s for s in v) or (n is not None and len(v) != n):
        what = f"{n} coordinate names" if n else "a list of names"
        raise LimbctlError(f"{flag}: {where} must be {what}, got {v!r}")
    return tuple(v)


def parse_mapping(doc: dict, source: str, flag: str = "--map") -> Mapping:
    """A :class:`Mapping` from a TOML document (checked key by key)."""
    _check_keys(source, doc, _TOP, flag)
    root = doc.get("root", {})
    _check_keys(f"{source} [root]", root, _ROOT, flag)
    rot = _names(f"{source} [root] rotation", root["rotation"], 3, flag) if "rotation" in root else ()
    tr = _names(f"{source} [root] translation", root["translation"], 3, flag) if "translation" in root else ()
    if bool(rot) != bool(tr):
        raise LimbctlError(f"{flag}: {source} [root]: give both rotation and translation (3 names each), or neither")
    order = root.get("rotation_order", "ZXY")
    if order not in ORDERS:
        raise LimbctlError(f"{flag}: {source} [root] rotation_order must be a permutation of XYZ, got {order!r}")
    h = root.get("source_height_m")
    if h is not None and not (isinstance(h, (int, float)) and math.isfinite(h) and 0.1 <= h <= 3.0):
        raise LimbctlError(f"{flag}: {source} [root] source_height_m must be within [0.1, 3] m, got {h!r}")
    feet_doc = doc.get("feet", {})
    _check_keys(f"{source} [feet]", feet_doc, {"right", "left"}, flag)
    feet = {"right": ("calcn_r",), "left": ("calcn_l",)}
    for side, v in feet_doc.items():
        feet[side] = _names(f"{source} [feet] {side}", v, None, flag)
    coords = {}
    table = doc.get("coordinates", {})
    _check_keys(f"{source} [coordinates]", table, set(table) if isinstance(table, dict) else set(), flag)
    for name, spec in table.items():
        where = f"{source} [coordinates] {name}"
        _check_keys(where, spec, _COORD, flag)
        joint = spec.get("joint", name)
        sign = spec.get("sign", 1)
        if sign not in (1, -1):
            raise LimbctlError(f"{flag}: {where}: sign must be 1 or -1, got {sign!r}")
        if "offset_deg" in spec and "offset_m" in spec:
            raise LimbctlError(f"{flag}: {where}: give offset_deg (a hinge) or offset_m (a slide), not both")
        off = spec.get("offset_deg", spec.get("offset_m", 0.0))
        if not (isinstance(off, (int, float)) and math.isfinite(off)):
            raise LimbctlError(f"{flag}: {where}: the offset must be a finite number, got {off!r}")
        if not isinstance(joint, str) or not joint:
            raise LimbctlError(f"{flag}: {where}: joint must be a joint name, got {joint!r}")
        gain = spec.get("gain", 1.0)
        if isinstance(gain, bool) or not (isinstance(gain, (int, float)) and math.isfinite(gain) and gain > 0):
            raise LimbctlError(f"{flag}: {where}: gain must be a positive number, got {gain!r}")
        off = math.radians(off) if "offset_deg" in spec else float(off)
        coords[name] = CoordinateMap(name, joint, float(sign), off, float(gain))
    return Mapping(str(doc.get("name", Path(source).stem)), source, rot, tr, order,
                   None if h is None else float(h), feet, coords)


def detect(columns, column, in_degrees: bool) -> tuple[str, str]:
    """``--map auto``: the shipped mapping the file's coordinates fit, and why (module docstring).

    ``columns``: the file's labels; ``column(label)``: a column's values; ``in_degrees``: its unit."""
    cols = set(columns)
    if "knee_angle_r_beta" in cols or "knee_angle_l_beta" in cols:
        return "rajagopal", "the file has knee_angle_*_beta, Rajagopal's coordinate"
    knees = [c for c in ("knee_angle_r", "knee_angle_l") if c in cols]
    if not knees:
        return "gait2392", "the file has no knee_angle_r/l: OpenSim's names, Gait2392's signs assumed"
    k = np.concatenate([np.asarray(column(c), float) for c in knees])
    k = k if in_degrees else np.degrees(k)
    lo, hi = float(k.min()), float(k.max())
    if hi <= KNEE_GAIT2392_MAX_DEG and lo < KNEE_GAIT2392_EVIDENCE_DEG:
        return "gait2392", (f"knee angles within [{lo:.3g}, {hi:.3g}] deg: flexion negative, Gait2392's convention "
                            "(range -120..10 deg)")
    return "rajagopal", (f"knee angles within [{lo:.3g}, {hi:.3g}] deg: flexion positive, Rajagopal's and "
                         "MyoSuite's convention (0..120 deg)")
