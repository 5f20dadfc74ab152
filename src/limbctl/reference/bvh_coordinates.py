"""A BVH clip as OpenSim coordinates, for ``limbctl track --model MODEL --bvh CLIP`` (issue 19, item 3).

A BVH clip reaches a MuJoCo model with a free root through the avatar's retargeting
(:func:`limbctl.reference.retarget.retarget`, ``RootMode.FOLLOW``: rest-pose alignment, the ISB-style
segment-frame decomposition, the unit detected) and then through the same path as an OpenSim motion
(:mod:`limbctl.reference.opensim.trajectory`): :func:`bvh_storage` writes the retargeted clip as an in-memory
:class:`~limbctl.reference.opensim.storage.Storage` of OpenSim's Rajagopal 2016 coordinates (the names and
signs MyoSuite's legs share, :data:`LEG_COORDINATES`), whose pelvis six are the clip's root. ``track --model
--bvh`` then maps, scales, filters and tracks it exactly as ``--mot`` (the shipped ``rajagopal`` mapping
unless ``--map`` is given).

Conventions, from the avatar's (``models/avatar.xml``; z up, +x forward, +y left, every hinge 0 standing) to
OpenSim's (Delp et al. 1990; Rajagopal et al. 2016, IEEE TBME 63:2068; ground X forward, Y up, Z right):

* hip: flexion and rotation (internal positive) keep their sign; the avatar's abduction is OpenSim's
  adduction negated;
* knee: flexion positive in both (Rajagopal's and MyoSuite's ``knee_angle``, 0-120 deg);
* ankle: dorsiflexion positive in both (``ankle_angle``).

``tests/test_bvh_coordinates.py`` checks each sign on the models themselves: each coordinate turns the
MyoSuite body about the axis the avatar's hinge turns its body. The avatar's spine, neck and arms have no
counterpart on MyoSuite's legs and are not carried (listed in the report); ``subtalar_angle`` and
``mtp_angle`` are not in the avatar, so the model holds them.

The root: the pelvis position [m] (the clip's, in metres by the retarget's detected unit) goes to
``pelvis_tx/ty/tz`` in OpenSim's ground (``X = x``, ``Y = z``, ``Z = -y``), and its orientation ``W`` to
``pelvis_tilt``, ``pelvis_list``, ``pelvis_rotation``: the body-fixed ZXY Euler angles of ``P W P^T`` (``P``
the avatar's axes to OpenSim's), the order the shipped mappings compose them in. A clip whose root has no
position channels has no root path and is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from limbctl.errors import LimbctlError
from limbctl.reference.opensim.storage import Storage

ROOT_ROTATION = ("pelvis_tilt", "pelvis_list", "pelvis_rotation")
"""The root's rotational coordinates, composed body-fixed in :data:`ROTATION_ORDER` (Rajagopal 2016)."""
ROTATION_ORDER = "ZXY"
ROOT_TRANSLATION = ("pelvis_tx", "pelvis_ty", "pelvis_tz")
"""The root's translational coordinates [m, OpenSim ground]."""
MAPPING = "rajagopal"
"""The shipped mapping (:mod:`limbctl.reference.opensim.mapping`) the columns are named for."""

LEG_COORDINATES = tuple(
    (f"{a}_{s}", f"{o}_{s}", sign) for s in ("r", "l") for a, o, sign in (
        ("hip_flex", "hip_flexion", 1.0), ("hip_abd", "hip_adduction", -1.0), ("hip_rot", "hip_rotation", 1.0),
        ("knee_flex", "knee_angle", 1.0), ("ankle_flex", "ankle_angle", 1.0)))
"""``(avatar hinge, OpenSim coordinate, sign)``: ``q_opensim = sign * q_avatar`` (module docstring)."""

AVATAR_TO_OPENSIM = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""``P``: a vector in the avatar's axes (x forward, y left, z up) to OpenSim's ground (X forward, Y up, Z right)."""


@dataclass(frozen=True)
class BvhCoordinates:
    """A clip as OpenSim coordinates (:func:`bvh_storage`).

    Attributes
    ----------
    storage : Storage
        Time from the clip's first frame [s], angles in degrees (``inDegrees=yes``), translations [m].
    report : dict
        The retarget's summary (map, unit, residuals per joint, clipped fractions, folded and dropped BVH
        joints), the coordinates carried and the avatar joints not carried.
    """

    storage: Storage
    report: dict


def bvh_storage(path: str, skeleton: str | None = None) -> BvhCoordinates:
    """Read the BVH clip ``path``, retarget it onto the avatar with its root (``skeleton``: a map name or file,
    None to detect it) and give it as OpenSim coordinates (module docstring). One-line
    :class:`LimbctlError` on a clip no map fits, a map naming joints the clip lacks, or a root without
    position channels."""
    from limbctl.models import avatar
    from limbctl.reference.bvh_read import read_bvh
    from limbctl.reference.retarget import RootMode, retarget

    clip = read_bvh(path)
    model = avatar.build_model()
    ret = retarget(clip, skeleton, model, RootMode.FOLLOW)
    # the root's path: the BVH joints down to the mapped pelvis must carry position channels somewhere
    j = ret.alignment.joint_of["pelvis"]
    chain = []
    while j >= 0:
        chain.append(j)
        j = clip.parents[j]
    if not any(c.endswith("position") for k in chain for c in clip.channels[k]):
        raise LimbctlError(f"--bvh {path}: the clip's root {clip.names[chain[-1]]!r} has no position channels, so it "
                           "gives no path for the model's free root (a clip with a root: 6 channels on its ROOT)")
    if ret.n_frames < 4:
        raise LimbctlError(f"--bvh {path}: {ret.n_frames} frame(s); a tracked reference needs at least 4")
    col = {n: k for k, n in enumerate(ret.joint_names)}
    P = AVATAR_TO_OPENSIM
    W = Rotation.from_quat(np.asarray(ret.root.orientation)[:, [1, 2, 3, 0]]).as_matrix()
    euler = Rotation.from_matrix(P @ W @ P.T).as_euler(ROTATION_ORDER)  # upper case: body-fixed
    euler = np.unwrap(euler, axis=0)
    pos = np.asarray(ret.root.position_m) @ P.T
    labels = ["time", *ROOT_ROTATION, *ROOT_TRANSLATION]
    data = [np.degrees(euler), pos]
    carried = {}
    for a, o, sign in LEG_COORDINATES:
        if a in col:
            labels.append(o)
            data.append(sign * np.degrees(ret.angles[:, col[a]])[:, None])
            carried[o] = {"avatar_joint": a, "sign": sign}
    legs = {a for a, _, _ in LEG_COORDINATES}
    dropped = [n for n in ret.joint_names if n and n not in legs]
    report = {**ret.summary(), "via": "the avatar's retargeting (RootMode.FOLLOW), then OpenSim's Rajagopal "
                                      "coordinates", "coordinates": carried,
              "root": {"rotation": list(ROOT_ROTATION), "rotation_order": ROTATION_ORDER,
                       "translation": list(ROOT_TRANSLATION),
                       "path_m": {"start": pos[0].tolist(), "end": pos[-1].tolist()}},
              "not_carried": dropped}
    t = ret.times
    st = Storage(source=str(path), name=f"{path} (retargeted)", header={"indegrees": "yes"}, labels=tuple(labels),
                 time=np.asarray(t, float), data=np.ascontiguousarray(np.column_stack(data)), in_degrees=True,
                 first_data_line=1)
    if not np.all(np.isfinite(st.data)):
        k = int(np.argmax(~np.all(np.isfinite(st.data), axis=1)))
        raise LimbctlError(f"--bvh {path}: frame {k + 1} retargets to a non-finite coordinate")
    return BvhCoordinates(st, report)
