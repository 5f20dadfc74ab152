"""Force plates: OpenSim's ground-reaction files and ExternalLoads, and which foot each force acts on.

Column names (OpenSim's conventions; the example trials of opensim-models use the first two):

- ``ground_force_vx/vy/vz`` (force [N]), ``ground_force_px/py/pz`` (centre of pressure [m]),
  ``ground_torque_x/y/z`` (free torque [N m]), one plate per prefix: none, ``1_``, ``2_``...;
- ``R_ground_force_vx`` / ``L_ground_force_vx`` (and ``r_``/``l_``): a plate per side.

All expressed in OpenSim's ground (Y up). A column matching none of these is refused (one line), as is
a plate missing a force or centre-of-pressure component; a missing torque is zero.

Which body each plate pushes on: OpenSim's ExternalLoads XML (``--grf-loads``) says it (``ExternalForce``:
``applied_to_body``, ``force_identifier``, ``point_identifier``, ``torque_identifier``,
``force_expressed_in_body`` and ``point_expressed_in_body``, which must be ``ground``). Without one, each
plate's force goes, frame by frame, to the foot nearest its centre of pressure (:func:`assign_nearest`),
and the choice is reported.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from limbctl.errors import LimbctlError, check_not_directory
from limbctl.reference.opensim.storage import Storage

_COLUMN = re.compile(r"^(?P<prefix>(?:\d+_|[RLrl]_)?)(?P<kind>ground_force_v|ground_force_p|ground_torque_)"
                     r"(?P<axis>[xyz])$")
LOADED_N = 20.0
"""A plate carries load when its vertical force exceeds this [N]: the usual gait-event threshold
(about 3 % of body weight; Winter 2009, force-plate heel strike and toe off at 10-20 N)."""
SIDES = ("right", "left")


@dataclass(frozen=True)
class Plate:
    """One force plate's (or one side's) columns.

    Attributes
    ----------
    name : str
        Its identifier prefix (``""``, ``"1_"``, ``"R_"``...).
    force, point, torque : ndarray ``(F, 3)``
        Force [N], centre of pressure [m] and free torque [N m] in OpenSim's ground (Y up), per row of
        :attr:`Plates.time`.
    identifiers : tuple of str
        The force, point and torque identifiers (``ground_force_v``...), as ExternalLoads name them.
    """

    name: str
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray
    identifiers: tuple


@dataclass(frozen=True)
class Plates:
    """The plates of a ground-reaction file.

    Attributes
    ----------
    source : str
    time : ndarray ``(F,)`` [s]
    plates : tuple of Plate
    """

    source: str
    time: np.ndarray
    plates: tuple


def read_plates(st: Storage) -> Plates:
    """The plates of the Storage ``st`` (a ``--grf`` file), or a one-line :class:`LimbctlError` naming the
    first column that is not OpenSim's, or a plate's missing component."""
    groups: dict = {}
    bad = []
    for i, lab in enumerate(st.columns):
        m = _COLUMN.match(lab)
        if not m:
            bad.append(lab)
            continue
        groups.setdefault(m["prefix"], {})[(m["kind"], m["axis"])] = i
    if bad:
        raise LimbctlError(
            f"{st.source}: {len(bad)} column(s) are not OpenSim ground-reaction columns, first {bad[0]!r}; allowed: "
            "[N_|R_|L_]ground_force_vx/vy/vz (force, N), [N_|R_|L_]ground_force_px/py/pz (centre of pressure, m), "
            "[N_|R_|L_]ground_torque_x/y/z (N m)")
    if not groups:
        raise LimbctlError(f"{st.source}: no ground-reaction columns (ground_force_vx ...)")
    plates = []
    for prefix, cols in groups.items():
        arrays = {}
        for kind in ("ground_force_v", "ground_force_p", "ground_torque_"):
            have = [cols.get((kind, a)) for a in "xyz"]
            if kind == "ground_torque_" and all(h is None for h in have):
                arrays[kind] = np.zeros((st.time.size, 3))
                continue
            if any(h is None for h in have):
                miss = next(f"{prefix}{kind}{a}" for a, h in zip("xyz", have) if h is None)
                raise LimbctlError(f"{st.source}: plate {prefix or '(no prefix)'!r} has no column {miss!r} (a plate "
                                   "needs its force vx/vy/vz and centre of pressure px/py/pz)")
            arrays[kind] = st.data[:, have]
        plates.append(Plate(prefix, arrays["ground_force_v"], arrays["ground_force_p"], arrays["ground_torque_"],
                            (f"{prefix}ground_force_v", f"{prefix}ground_force_p", f"{prefix}ground_torque_")))
    return Plates(st.source, st.time, tuple(plates))


@dataclass(frozen=True)
class ExternalForce:
    """One ``ExternalForce`` of an ExternalLoads file: the plate (by identifiers) and the body it acts on."""

    name: str
    body: str
    force_identifier: str
    point_identifier: str
    torque_identifier: str


def read_external_loads(path: str | os.PathLike, flag: str = "--grf-loads") -> tuple[ExternalForce, ...]:
    """The enabled ``ExternalForce`` objects of OpenSim's ExternalLoads XML at ``path``; refuses (one line)
    a file that is not one, a force missing its body or identifiers, or one expressed in a body other than
    ground (what the force-plate files give)."""
    p = Path(path)
    check_not_directory(flag, p)
    if not p.is_file():
        raise LimbctlError(f"{flag}: no such file {str(path)!r}")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        raise LimbctlError(f"{flag}: {str(path)!r} is not XML ({exc})") from None
    forces = root.findall(".//ExternalLoads//ExternalForce") or root.findall(".//ExternalForce")
    if not forces:
        raise LimbctlError(f"{flag}: {str(path)!r} has no ExternalForce (not an OpenSim ExternalLoads file)")
    out = []
    for f in forces:
        name = f.get("name", "?")

        def get(tag, default=None):
            e = f.find(tag)
            v = e.text.strip() if e is not None and e.text else ""
            if not v:
                if default is None:
                    raise LimbctlError(f"{flag}: {str(path)!r}: ExternalForce {name!r} has no <{tag}>")
                return default
            return v

        if get("isDisabled", "false").lower() == "true":
            continue
        for tag in ("force_expressed_in_body", "point_expressed_in_body"):
            v = get(tag, "ground")
            if v != "ground":
                raise LimbctlError(f"{flag}: {str(path)!r}: ExternalForce {name!r}: <{tag}> is {v!r}; only ground "
                                   "(force-plate data) is supported")
        out.append(ExternalForce(name, get("applied_to_body"), get("force_identifier"), get("point_identifier"),
                                 get("torque_identifier", "")))
    return tuple(out)


def assign_loads(plates: Plates, loads: tuple[ExternalForce, ...], side_of_body: dict, source: str) -> list:
    """Each plate's foot from the ExternalLoads ``loads``: a list, per plate, of ``(side, how)``.

    ``side_of_body``: the model's foot body names (OpenSim's, e.g. ``calcn_r``) -> ``"right"`` / ``"left"``.
    Refuses a force whose identifiers match no plate, or whose body is not a foot the mapping knows."""
    by_id = {p.identifiers[0]: i for i, p in enumerate(plates.plates)}
    sides: list = [None] * len(plates.plates)
    for ef in loads:
        if ef.force_identifier not in by_id:
            raise LimbctlError(f"{source}: ExternalForce {ef.name!r}: force_identifier {ef.force_identifier!r} "
                               f"matches no plate of {plates.source} (its plates: "
                               f"{', '.join(p.identifiers[0] for p in plates.plates)})")
        i = by_id[ef.force_identifier]
        if ef.point_identifier != plates.plates[i].identifiers[1]:
            raise LimbctlError(f"{source}: ExternalForce {ef.name!r}: point_identifier {ef.point_identifier!r} is not "
                               f"its plate's {plates.plates[i].identifiers[1]!r}")
        if ef.body not in side_of_body:
            raise LimbctlError(f"{source}: ExternalForce {ef.name!r}: applied_to_body {ef.body!r} is not a foot of the "
                               f"mapping ({', '.join(sorted(side_of_body))})")
        sides[i] = (side_of_body[ef.body], f"ExternalLoads {ef.name!r}: {ef.body}")
    for i, s in enumerate(sides):
        if s is None:
            raise LimbctlError(f"{source}: no ExternalForce uses plate {plates.plates[i].identifiers[0]!r} of "
                               f"{plates.source}")
    return sides


def assign_nearest(cop_world: np.ndarray, loaded: np.ndarray, feet_world: np.ndarray) -> np.ndarray:
    """Per plate and frame, the foot nearest its centre of pressure.

    ``cop_world`` ``(P, F, 3)`` [m] the plates' centres of pressure, ``loaded`` ``(P, F)`` whether each
    carries load, ``feet_world`` ``(S, F, G, 3)`` [m] points of each foot (its collision geoms' centres,
    heel to toe) at the same frames. Returns ``(P, F)`` int: the foot's index, -1 where the plate carries no
    load. The distance is horizontal (the centre of pressure lies in the floor, the foot's points above it),
    to the foot's nearest point (at heel strike the pressure is under the heel, at toe-off under the toes)."""
    d = np.linalg.norm(cop_world[:, None, :, None, :2] - feet_world[None, :, :, :, :2], axis=-1).min(axis=-1)
    return np.where(loaded, np.argmin(d, axis=1), -1)


def combine(force: np.ndarray, point: np.ndarray, torque: np.ndarray, foot: np.ndarray, n_sides: int) -> tuple:
    """Per foot, the wrench of every plate on it: force ``(S, F, 3)`` [N], centre of pressure ``(S, F, 3)``
    [m] and free torque ``(S, F, 3)`` [N m] about it, from the plates' ``(P, F, 3)`` arrays and ``foot``
    ``(P, F)`` (:func:`assign_nearest`). Two plates on one foot: the force summed, the point their
    vertical-force-weighted mean, the torque the rest of their moment about it (an equivalent wrench)."""
    P, F, _ = force.shape
    f = np.zeros((n_sides, F, 3))
    moment = np.zeros((n_sides, F, 3))
    wsum = np.zeros((n_sides, F))
    psum = np.zeros((n_sides, F, 3))
    for p in range(P):
        for s in range(n_sides):
            on = foot[p] == s
            if not on.any():
                continue
            f[s, on] += force[p, on]
            moment[s, on] += np.cross(point[p, on], force[p, on]) + torque[p, on]
            w = np.abs(force[p, on, 2]) + 1e-12
            wsum[s, on] += w
            psum[s, on] += w[:, None] * point[p, on]
    cop = np.where(wsum[..., None] > 0, psum / np.maximum(wsum, 1e-300)[..., None], np.nan)
    tq = moment - np.cross(np.nan_to_num(cop), f)
    return f, cop, tq


@dataclass(frozen=True)
class FootLoads:
    """The force plates' wrenches per foot, in the model's world frame (Z up).

    Attributes
    ----------
    time : ndarray ``(F,)`` [s]
        The plate file's times.
    sides : tuple of str
        ``("right", "left")``.
    force, point, torque : ndarray ``(S, F, 3)``
        Force [N], centre of pressure [m] (NaN where the foot carries nothing) and free torque [N m].
    report : dict
        How each plate was assigned (ExternalLoads, or nearest foot with the fraction of loaded frames per foot).
    """

    time: np.ndarray
    sides: tuple
    force: np.ndarray
    point: np.ndarray
    torque: np.ndarray
    report: dict

    def vertical(self) -> np.ndarray:
        """Vertical force per foot ``(S, F)`` [N]."""
        return self.force[..., 2]


def foot_loads(plates: Plates, ground, feet_time: np.ndarray, feet_points: dict, loads=None,
               side_of_body: dict | None = None, loads_source: str = "--grf-loads") -> FootLoads:
    """The plates' wrenches per foot in the world frame.

    ``ground``: OpenSim's ground to the world (:class:`~limbctl.reference.opensim.trajectory.GroundTransform`);
    ``feet_time`` ``(K,)`` [s] and ``feet_points`` (``side -> (K, G, 3)`` [m]): each foot's points over the
    motion (:func:`~limbctl.reference.opensim.trajectory.feet_clearance`), interpolated to the plates'
    times, for :func:`assign_nearest` when ``loads`` (ExternalForces)
    is None; ``side_of_body``: the foot bodies' sides, for ``loads``."""
    P, F = len(plates.plates), plates.time.size
    force = np.stack([ground.vectors(p.force) for p in plates.plates])
    point = np.stack([ground.points(p.point) for p in plates.plates])
    torque = np.stack([ground.vectors(p.torque) for p in plates.plates])
    loaded = force[..., 2] > LOADED_N
    report: dict = {"threshold_N": LOADED_N, "plates": {}}
    if loads is not None:
        sides = assign_loads(plates, loads, side_of_body or {}, loads_source)
        foot = np.empty((P, F), dtype=int)
        for i, (side, how) in enumerate(sides):
            foot[i] = SIDES.index(side)
            report["plates"][plates.plates[i].identifiers[0]] = {"foot": side, "by": how}
        report["by"] = "ExternalLoads"
    else:
        fp = np.stack([_interp_rows(plates.time, feet_time, feet_points[s]) for s in SIDES])
        foot = assign_nearest(point, loaded, fp)
        within = (plates.time >= feet_time[0]) & (plates.time <= feet_time[-1])  # the feet known there only
        for i, p in enumerate(plates.plates):
            n = max(int((loaded[i] & within).sum()), 1)
            report["plates"][p.identifiers[0]] = {
                "by": "nearest foot to the centre of pressure, per loaded frame within the motion's time",
                **{s: float(np.sum((foot[i] == k) & within) / n) for k, s in enumerate(SIDES)}}
        report["by"] = "nearest foot"
        # frames a plate carries no load: its (small) force goes nowhere; give it to its usual foot
        for i in range(P):
            usual = int(np.argmax([np.sum(foot[i] == k) for k in range(len(SIDES))]))
            foot[i] = np.where(foot[i] < 0, usual, foot[i])
    f, cop, tq = combine(force, point, torque, foot, len(SIDES))
    return FootLoads(plates.time, SIDES, f, cop, tq, report)


def _interp_rows(t: np.ndarray, tp: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``x`` ``(K, ...)`` sampled at ``tp`` ``(K,)``, linearly interpolated at ``t`` (held beyond the ends)."""
    flat = x.reshape(x.shape[0], -1)
    out = np.column_stack([np.interp(t, tp, flat[:, i]) for i in range(flat.shape[1])])
    return out.reshape((t.size,) + x.shape[1:])
