"""Is there ground under a model? Its floor and the contacts MuJoCo can make with it.

A body on a free root (MyoSuite's legs and full body) stands only on contacts: with no floor, or a
floor that no geom of the body can touch, it falls whatever its muscles do. :func:`ground_note`
says so in one line, for the commands that load such a model (issue 19, item 5).

MuJoCo's collision rule (MuJoCo documentation, "Computation / Collision detection"): two geoms of
different bodies, neither body the other's parent (the world apart), can collide when
``contype_a & conaffinity_b`` or ``contype_b & conaffinity_a`` is non-zero; a ``<pair>`` collides
its two geoms regardless; an ``<exclude>`` removes a body pair.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from limbctl.errors import LimbctlError


@dataclass(frozen=True)
class Ground:
    """What holds a model up.

    Attributes
    ----------
    free_roots : tuple of str
        Its free joints (a floating base), by name.
    floors : tuple of str
        Its plane geoms (MuJoCo's floor), by name (``geom<i>`` when unnamed).
    touching : int
        Geoms of bodies other than the world that can collide with a floor (masks or ``<pair>``).
    """

    free_roots: tuple
    floors: tuple
    touching: int


def _name(m: mujoco.MjModel, obj, i: int, kind: str) -> str:
    return mujoco.mj_id2name(m, obj, i) or f"{kind}{i}"


def ground(m: mujoco.MjModel) -> Ground:
    """:class:`Ground` of ``m`` (read from the model alone: no simulation)."""
    free = tuple(_name(m, mujoco.mjtObj.mjOBJ_JOINT, j, "joint") for j in range(m.njnt)
                 if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE)
    planes = np.nonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)[0]
    others = np.nonzero(m.geom_bodyid != 0)[0]
    can = np.zeros(m.ngeom, dtype=bool)
    sig = [int(x) for x in m.exclude_signature]  # (body1 << 16) + body2, MuJoCo's encoding
    excluded = {(x >> 16, x & 0xFFFF) for x in sig}
    for f in planes:
        fb = int(m.geom_bodyid[f])
        ok = ((m.geom_contype[f] & m.geom_conaffinity[others]) | (m.geom_contype[others] & m.geom_conaffinity[f])) != 0
        ok &= m.geom_bodyid[others] != fb
        for k, g in enumerate(others):
            b = int(m.geom_bodyid[g])
            if ok[k] and ((b, fb) in excluded or (fb, b) in excluded):
                ok[k] = False
        can[others[ok]] = True
    for p in range(m.npair):
        g1, g2 = int(m.pair_geom1[p]), int(m.pair_geom2[p])
        if g1 in planes and m.geom_bodyid[g2] != 0:
            can[g2] = True
        if g2 in planes and m.geom_bodyid[g1] != 0:
            can[g1] = True
    return Ground(free, tuple(_name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g), "geom") for g in planes), int(can.sum()))


def ground_note(m: mujoco.MjModel) -> str | None:
    """One line when ``m`` has a free root but no floor, or a floor nothing of it can touch; else None."""
    g = ground(m)
    if not g.free_roots:
        return None
    root = ", ".join(repr(r) for r in g.free_roots)
    if not g.floors:
        return (f"no floor: this model has a free root ({root}) and no plane geom, so nothing but a residual "
                "can hold it up; it falls under gravity")
    if g.touching == 0:
        return (f"no contacts: this model has a free root ({root}) and a floor ({', '.join(g.floors)}), but no geom "
                "of its bodies can touch the floor (contype/conaffinity, <pair>); it falls through it")
    return None


def rest_on_floor(m: mujoco.MjModel, lo: float = 0.5, hi: float = 1.2, iters: int = 40) -> mujoco.MjData:
    """``m`` at ``qpos0`` lowered onto its floor to where MuJoCo's soft contacts carry its weight at rest:
    bisection on the height of its first free root [m] between ``lo`` and ``hi`` (``iters`` halvings: 0.7 m
    / 2**40 < 1e-12 m) for the total vertical contact force of ``mj_forward`` at rest to equal m g (the force
    grows as the feet sink in). The normal force of each contact (``mj_contactForce``, contact frame) is
    projected on the vertical. Returns the state at the upper bracket after ``mj_forward`` and
    ``mj_step1`` (the state the law starts from); MyoSuite's legs standing (issue 19)."""
    free = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE]
    if not free:
        raise LimbctlError("rest_on_floor needs a model with a free root (a free joint); this one has none")
    z = int(m.jnt_qposadr[free[0]]) + 2
    d = mujoco.MjData(m)
    bw = mujoco.mj_getTotalmass(m) * float(np.linalg.norm(m.opt.gravity))
    f = np.zeros(6)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        d.qpos[:] = m.qpos0
        d.qpos[z] = mid
        mujoco.mj_forward(m, d)
        fz = 0.0
        for i in range(d.ncon):
            mujoco.mj_contactForce(m, d, i, f)
            fz += f[0] * abs(d.contact.frame[i, 2])
        lo, hi = (mid, hi) if fz > bw else (lo, mid)
    d.qpos[:] = m.qpos0
    d.qpos[z] = hi
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    return d
