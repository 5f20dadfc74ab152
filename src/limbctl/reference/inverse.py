"""The avatar's hinge angles put back on a clip's own skeleton: the inverse of :func:`~limbctl.reference.retarget.retarget`.

A tracked motion is written on the **input clip's** hierarchy, offsets and
channel order, so it drops into the pipeline the clip came from. With the
rest-pose alignment of the retarget (``A``, ``C_b``, the map; :class:`~limbctl.reference.retarget.Alignment`):

1. The avatar's segment frames from the angles: ``V_b = V_parent R_hinges(q_b)``,
   the pelvis' ``V = G_pelvis A^T C_pelvis`` from the clip (the root is the
   clip's; the retarget drives no pelvis hinge).
2. Each mapped BVH joint's world orientation ``G_b = V_b C_b^-1 A`` (step 3 of
   the retarget, solved for ``G``).
3. Walking the clip's tree parents first, a mapped joint gets the local
   rotation ``G_parent^-1 G_b`` against what has been written above it, in its
   own channel order (intrinsic Euler: of its two solutions and their whole turns, the one nearest the clip's own values); an unmapped joint
   keeps the clip's own rotation, so a folded joint (a clavicle) keeps its
   motion and the mapped joint below it (the shoulder) takes the difference.
   Position channels are the clip's.

What the avatar could not do (the retarget's residual) and the angles clipped to
its ranges are therefore absent from the result; everything else is returned
exactly: an angle array from :func:`retarget` itself gives the clip's rotations back
wherever its residual is zero.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.spatial.transform import Rotation

from limbctl.errors import LimbctlError
from limbctl.reference.bvh_read import BvhClip
from limbctl.reference.retarget import Retargeted, _chain


def clip_motion(clip: BvhClip, ret: Retargeted, q: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Channel values of ``clip`` (shape ``(len(frames), C)``) whose mapped joints make the angles ``q``.

    Parameters
    ----------
    clip : BvhClip
        The clip ``ret`` was retargeted from.
    ret : Retargeted
        With its :attr:`~Retargeted.alignment`.
    q : ndarray, shape (len(frames), n_joints)
        The avatar's hinge angles [rad], columns as :attr:`Retargeted.joint_names`.
    frames : ndarray of int
        The clip frames the rows of ``q`` belong to (their root and unmapped joints are the clip's).

    Returns
    -------
    ndarray
        Channel values in file order [file units, deg].
    """
    al = ret.alignment
    if al is None:
        raise LimbctlError(f"{clip.source}: the retarget kept no alignment; cannot write on the clip's skeleton")
    frames = np.asarray(frames, dtype=int)
    q = np.asarray(q, dtype=float)
    if q.shape != (frames.size, len(ret.joint_names)):
        raise LimbctlError(f"q must have shape ({frames.size}, {len(ret.joint_names)}), got {q.shape}")
    n = frames.size
    A, C, joint_of = al.axes, al.corrections, al.joint_of
    pelvis_seg = next(s for s in al.segments if s.parent is None)

    def clip_local(j: int) -> Rotation:
        cols = [clip.channel_start[j] + k for k, c in enumerate(clip.channels[j]) if c.endswith("rotation")]
        if not cols:
            return Rotation.identity(n)
        return Rotation.from_euler(clip.rotation_order(j), clip.motion[np.ix_(frames, cols)], degrees=True)

    # the clip's world orientation of the pelvis' BVH joint
    chain, k = [], joint_of[pelvis_seg.body]
    while k >= 0:
        chain.append(k)
        k = clip.parents[k]
    g = Rotation.identity(n)
    for k in reversed(chain):
        g = g * clip_local(k)

    V: dict[str, Rotation] = {}
    for s in al.segments:
        L = _chain(s.hinges, q[:, [h.index for h in s.hinges]]) if s.hinges else Rotation.identity(n)
        if s.parent is None:
            V[s.body] = (g * (A.inv() * C[s.body])) * L
        else:
            V[s.body] = V[s.parent] * L
    target = {joint_of[b]: V[b] * (C[b].inv() * A) for b in joint_of}

    needed: set[int] = set()
    for j in target:
        while j >= 0 and j not in needed:
            needed.add(j)
            j = clip.parents[j]
    out = np.array(clip.motion[frames], dtype=float)
    written: dict[int, Rotation] = {}
    for j in sorted(needed):  # depth-first: parents first
        p = clip.parents[j]
        order = clip.rotation_order(j)
        cols = [clip.channel_start[j] + k for k, c in enumerate(clip.channels[j]) if c.endswith("rotation")]
        if j in target and len(order) == 3:
            local = target[j] if p < 0 else written[p].inv() * target[j]
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Gimbal lock detected")
                ang = local.as_euler(order, degrees=True)
            # of the two Euler solutions, the one nearest the clip's own values (a pipeline sees the same branch)
            alt = np.stack([ang[:, 0] + 180.0, (-ang[:, 1] if order[0] == order[2] else 180.0 - ang[:, 1]),
                            ang[:, 2] + 180.0], axis=1)
            own = out[:, cols]
            ang, alt = (own + (x - own + 180.0) % 360.0 - 180.0 for x in (ang, alt))
            use_alt = np.sum(np.abs(alt - own), axis=1) < np.sum(np.abs(ang - own), axis=1)
            out[:, cols] = np.where(use_alt[:, None], alt, ang)
            local = Rotation.from_euler(order, out[:, cols], degrees=True)
        else:  # unmapped (or fewer than three rotation channels): the clip's own rotation
            local = clip_local(j)
        written[j] = local if p < 0 else written[p] * local
    return out + 0.0
