"""Skeleton maps: which BVH joint drives each avatar body.

A map is a TOML file::

    name = "mine"                      # required
    description = "my studio's rig"    # optional
    prefixes = ["", "rig:"]            # optional: tried in turn in front of every name
    [bodies]                           # avatar body = BVH joint name, or a list of alternatives
    pelvis = "Hips"                    # required: the root of the retarget
    torso = ["Chest", "Spine1"]        # the first name the clip has is used
    upper_arm_l = "LeftArm"
    ...

Keys of ``[bodies]`` are the avatar's body names (:data:`limbctl.models.avatar.BODY_NAMES`).
Each avatar body takes the *orientation* of its BVH joint; the hinges between
two bodies get the relative rotation, so BVH joints between two mapped ones
(clavicles, extra spine or neck links) are folded into the avatar joint that
spans them, and BVH joints below a mapped leaf (toes, fingers) are dropped
(:mod:`limbctl.reference.retarget` lists both). A body a map leaves out is not
driven: its hinges stay at 0. Real skeletons are partial: an extremity (:data:`EXTREMITIES`: head, hands,
feet) whose names a clip lacks is held at neutral too and listed as missing; every other body a map names
must be in the clip. A prefix all of a clip's joint names carry (``Character1_Hips``, ...) is tried in front
of the map's own prefixes when they alone do not match (:func:`clip_prefix`).

Shipped maps (``maps/*.toml`` beside this module): ``limbctl`` (the avatar's
own BVH), ``cmu`` (MotionBuilder / CMU), ``mixamo`` and ``rigify``.
:func:`detect_map` picks the one whose names the clip has, when exactly one fits.

Every problem is one :class:`~limbctl.errors.LimbctlError` line naming the
file, the field and the allowed values, like motion files (:mod:`limbctl.reference.motion`).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

from limbctl.errors import LimbctlError, check_not_directory
from limbctl.reference.bvh_read import BvhClip

MAP_DIR = Path(__file__).resolve().parent / "maps"
"""Directory of the shipped maps."""

MAP_KEYS = ("name", "description", "prefixes", "bodies")
"""Allowed top-level fields of a map file."""

ROOT_BODY = "pelvis"
"""The avatar body every map must name: the root of the retarget."""

EXTREMITIES = ("head", "hand_r", "hand_l", "foot_r", "foot_l")
"""Avatar bodies a clip may lack (real skeletons are partial: no hand bones, no head): their joints are then
held at neutral and the bodies listed as missing. Any other body a map names must be in the clip."""

PREFIX_SEPARATORS = ":_|-. "
"""Characters that end a prefix common to all of a clip's joint names (``Character1_``, ``rig:``)."""


@dataclass(frozen=True)
class SkeletonMap:
    """A parsed skeleton map.

    Attributes
    ----------
    name : str
        The map's name.
    description : str
        One line for listings.
    source : str
        File the map was read from (for error messages).
    prefixes : tuple of str
        Prefixes tried in turn in front of every BVH name (``("",)`` by default).
    bodies : tuple of (str, tuple of str)
        Avatar body and its BVH joint names in order of preference, in file order.
    """

    name: str
    description: str
    source: str
    prefixes: tuple[str, ...]
    bodies: tuple[tuple[str, tuple[str, ...]], ...]


@dataclass(frozen=True)
class ResolvedMap:
    """A map matched against one clip.

    Attributes
    ----------
    map : SkeletonMap
    prefix : str
        The prefix that matched.
    joint_of : tuple of (str, int)
        Avatar body and the index of its BVH joint in the clip, in map order.
    missing : tuple of str
        Extremities (:data:`EXTREMITIES`) the map names but the clip lacks: not driven.
    """

    map: SkeletonMap
    prefix: str
    joint_of: tuple[tuple[str, int], ...]
    missing: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, int]:
        return dict(self.joint_of)


def shipped_maps() -> list[str]:
    """Names of the maps shipped with limbctl."""
    return sorted(p.stem for p in MAP_DIR.glob("*.toml"))


def _names(src: str, field: str, value) -> tuple[str, ...]:
    vals = [value] if isinstance(value, str) else value
    if not isinstance(vals, list) or not vals or not all(isinstance(v, str) and v.strip() for v in vals):
        raise LimbctlError(f"{src}: {field} must be a BVH joint name or a non-empty list of names, got {value!r}")
    return tuple(v.strip() for v in vals)


def parse_map(doc: dict, src: str, body_names: tuple[str, ...]) -> SkeletonMap:
    """Check a map document (already TOML-decoded) against the avatar's body names."""
    unknown = set(doc) - set(MAP_KEYS)
    if unknown:
        raise LimbctlError(f"{src}: unknown field {sorted(unknown)[0]!r}; allowed: {', '.join(MAP_KEYS)}")
    name = doc.get("name")
    if not isinstance(name, str) or not name.strip():
        raise LimbctlError(f"{src}: name must be a non-empty string, got {name!r}")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise LimbctlError(f"{src}: description must be a string, got {description!r}")
    prefixes = doc.get("prefixes", [""])
    if not isinstance(prefixes, list) or not prefixes or not all(isinstance(p, str) for p in prefixes):
        raise LimbctlError(f"{src}: prefixes must be a non-empty list of strings, got {prefixes!r}")
    bodies = doc.get("bodies")
    if not isinstance(bodies, dict) or not bodies:
        raise LimbctlError(f"{src}: bodies must be a table of avatar body = BVH joint name ([bodies])")
    out = []
    for body, value in bodies.items():
        if body not in body_names:
            raise LimbctlError(f"{src}: bodies.{body}: unknown avatar body; allowed: {', '.join(body_names)}")
        out.append((body, _names(src, f"bodies.{body}", value)))
    if ROOT_BODY not in bodies:
        raise LimbctlError(f"{src}: bodies.{ROOT_BODY} is required (the BVH joint of the avatar's root)")
    return SkeletonMap(name.strip(), description, src, tuple(prefixes), tuple(out))


def load_map(name_or_file: str | Path, body_names: tuple[str, ...]) -> SkeletonMap:
    """A shipped map by name, or a user's TOML map file.

    Raises
    ------
    LimbctlError
        Unknown name or missing file, malformed TOML, an unknown field or
        avatar body, a malformed name list (one line naming file and field).
    """
    p = Path(name_or_file)
    if str(name_or_file) in shipped_maps():
        p = MAP_DIR / f"{name_or_file}.toml"
    elif not p.is_file():
        check_not_directory("--skeleton", p)
        raise LimbctlError(
            f"--skeleton must be a map file or one of {', '.join(shipped_maps())}; got {str(name_or_file)!r}"
        )
    src = str(p)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise LimbctlError(f"{src}: malformed TOML: {exc}") from None
    except UnicodeDecodeError:
        raise LimbctlError(f"{src}: not a UTF-8 text file") from None
    return parse_map(doc, src, body_names)


def clip_prefix(clip: BvhClip) -> str:
    """A prefix every joint name of ``clip`` carries (``Character1_`` of ``Character1_Hips``, ...), up to its last
    :data:`PREFIX_SEPARATORS` character; ``""`` if there is none."""
    common = os.path.commonprefix(list(clip.names)) if len(clip.names) > 1 else ""
    cut = max((common.rfind(c) for c in PREFIX_SEPARATORS), default=-1)
    return common[: cut + 1]


def _try(smap: SkeletonMap, clip: BvhClip, behind: str = "") -> tuple[ResolvedMap | None, list[str]]:
    """Resolve with the best of the map's prefixes, each behind ``behind``; returns (resolved or None, missing
    bodies for the best prefix). Missing extremities do not prevent a match (:attr:`ResolvedMap.missing`)."""
    names = {n: k for k, n in enumerate(clip.names)}
    prefixes = [behind + p for p in smap.prefixes]
    best: tuple[int, list[str]] | None = None
    hit_best: ResolvedMap | None = None
    for prefix in prefixes:
        found, missing = [], []
        for body, alts in smap.bodies:
            hit = next((names[prefix + a] for a in alts if prefix + a in names), None)
            (missing.append(body) if hit is None else found.append((body, hit)))
        required = [b for b in missing if b not in EXTREMITIES]
        if not required and found and (hit_best is None or len(missing) < len(hit_best.missing)):
            hit_best = ResolvedMap(smap, prefix, tuple(found), tuple(missing))
        if best is None or len(missing) < best[0]:
            best = (len(missing), required + [b for b in missing if b in EXTREMITIES])
    if hit_best is not None:
        return hit_best, []
    return None, best[1] if best else []


def _check_tree(res: ResolvedMap, clip: BvhClip, parent_body: dict[str, str | None]) -> None:
    """Each mapped BVH joint must lie below the BVH joint of its avatar parent, and be used once."""
    joint_of = res.as_dict()
    src = res.map.source
    seen: dict[int, str] = {}
    for body, j in res.joint_of:
        if j in seen:
            raise LimbctlError(
                f"{src}: bodies.{body} and bodies.{seen[j]} both name BVH joint {clip.names[j]!r}; one joint per body"
            )
        seen[j] = body
    for body, j in res.joint_of:
        up = parent_body.get(body)
        while up is not None and up not in joint_of:
            up = parent_body.get(up)
        if up is None:
            continue
        anc, k = joint_of[up], clip.parents[j]
        while k >= 0 and k != anc:
            k = clip.parents[k]
        if k != anc:
            raise LimbctlError(
                f"{src}: bodies.{body} = {clip.names[j]!r} is not below bodies.{up} = {clip.names[anc]!r} in "
                f"{clip.source}'s hierarchy; a map must follow the avatar's tree"
            )


def _prefix_note(clip: BvhClip) -> str:
    p = clip_prefix(clip)
    return f"; tried behind the prefix {p!r} every joint name carries too" if p else ""


def resolve(smap: SkeletonMap, clip: BvhClip, parent_body: dict[str, str | None]) -> ResolvedMap:
    """Match ``smap`` against ``clip``'s joint names.

    Raises
    ------
    LimbctlError
        If a body's names are all absent from the clip (but for :data:`EXTREMITIES`), or the map crosses the
        clip's tree.
    """
    res, missing = _try(smap, clip)
    if res is None and clip_prefix(clip):
        res, _ = _try(smap, clip, clip_prefix(clip))
    if res is None:
        alts = dict(smap.bodies)[missing[0]]
        shown = " or ".join(repr(smap.prefixes[0] + a) for a in alts)
        raise LimbctlError(
            f"{clip.source}: map {smap.name!r} ({smap.source}): bodies.{missing[0]}: no joint {shown} in the clip "
            f"({len(missing)} of {len(smap.bodies)} bodies unmatched{_prefix_note(clip)}); the clip's joints: "
            f"{', '.join(clip.names[:12])}{', ...' if len(clip.names) > 12 else ''}"
        )
    _check_tree(res, clip, parent_body)
    return res


def detect_map(clip: BvhClip, body_names: tuple[str, ...], parent_body: dict[str, str | None]) -> ResolvedMap:
    """The shipped map whose names the clip has, when exactly one fits.

    Raises
    ------
    LimbctlError
        If no shipped map fits (naming the closest), or several fit with different joints.
    """
    fits: list[ResolvedMap] = []
    closest: tuple[int, str, str] | None = None
    maps = [load_map(name, body_names) for name in shipped_maps()]
    for behind in dict.fromkeys(["", clip_prefix(clip)]):  # the maps' own prefixes first, then behind the clip's
        for smap in maps:
            res, missing = _try(smap, clip, behind)
            if res is not None:
                fits.append(res)
            elif closest is None or len(missing) < closest[0]:
                closest = (len(missing), smap.name, missing[0])
        if fits:
            break
    if not fits:
        n, name, body = closest  # type: ignore[misc]
        raise LimbctlError(
            f"{clip.source}: the joint names match no skeleton map ({', '.join(shipped_maps())}; closest: {name}, "
            f"{n} bodies unmatched, first {body}{_prefix_note(clip)}); give a map file with --skeleton MAP.toml"
        )
    fewest = min(len(r.missing) for r in fits)  # a map that finds more of the clip's extremities first
    fits = [r for r in fits if len(r.missing) == fewest]
    distinct = {r.joint_of for r in fits}
    if len(distinct) > 1:
        raise LimbctlError(
            f"{clip.source}: the joint names fit several skeleton maps ({', '.join(r.map.name for r in fits)}); "
            f"choose one with --skeleton"
        )
    _check_tree(fits[0], clip, parent_body)
    return fits[0]
