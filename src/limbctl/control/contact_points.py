"""Contact forces the law computes and applies itself: points on the feet (analysis mode).

Ground-reaction prediction from kinematics (Fluit et al. 2014, *Prediction of ground reaction forces
and moments during various activities of daily living*, J Biomech 47:2321; Skals et al. 2017,
Multibody Syst Dyn 39:175; AnyBody's ``FootPlateConditionalContact``, their implementation): a set of
contact points on each foot, each **active** in a period when it is within a height band of the floor
and slower than a speed threshold, each with a **friction pyramid** whose edge forces are unknowns of
the same allocation as the muscles and the root residual (:func:`limbctl.control.ground.ground_allocation`).

* **The points** (:func:`contact_points`): the end centres of each capsule and the centre of each
  sphere among the collision geoms of the foot bodies, lowered by the geom's radius along the floor
  normal (the lowest point of that end's sphere; box geoms: their eight corners). On MyoSuite's legs:
  the calcaneus's two capsules ``foot_col1``/``foot_col3`` and the toes' ``bofoot_col1/2``, 8 points per
  foot, heel to toe tips (ellipsoids, such as ``foot_col4``, are not taken: their lowest point is
  within 2 mm of the capsules').
* **Active** when the point's height over the floor is at most :attr:`PointContacts.height` [m] and its
  speed at most :attr:`PointContacts.speed` [m/s], at the period's start (a period's decision, as
  the conditional contacts' of Fluit et al.).
* **Capacity** (:attr:`PointContacts.capacity_bw`, off by default): each edge force bounded by a C1
  function of the point's height and speed that falls to 0 at both thresholds, so a point's load is
  continuous in time (it neither appears nor vanishes at a threshold).
* **The pyramid**: ``edges`` directions ``n + mu (cos th_e t1 + sin th_e t2)``, ``th_e = 2 pi e / edges``,
  each force ``>= 0`` (so the force is inside the pyramid inscribed in Coulomb's cone of ``mu``, the
  convention of MuJoCo's ``cone="pyramidal"`` rows).
* **Columns**: each edge's generalized force ``J_p^T d_e`` (``mj_jac`` of the point on its body) projected
  as the law's ``tau`` (controlled and root rows; a dependent DOF onto its master), filled into the same
  ``J`` the allocation reads MuJoCo's ``efc_J`` rows into; the full ``(nv,)`` vector is kept, and the
  planned forces are applied through ``qfrc_applied`` (``sum_e f_e J_p^T d_e``), so what the law plans is
  what acts, exactly. MuJoCo's own contacts are off (``opt.disableflags |= mjDSBL_CONTACT``, set by
  :class:`limbctl.loop.muscle_loop.MuscleLoop`): the points are the only contacts.

What it is: an analysis (inverse-dynamics) contact model, as the GRF-prediction literature's, not a
physical one: a point may push while 3 cm above the floor, and nothing stops a foot going through it.
"""

from __future__ import annotations

import enum
import math
from collections import namedtuple
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numba import njit

from limbctl.errors import LimbctlError
from limbctl.mjlib import mj_jac


class ContactModel(enum.Enum):
    """Where a body on the ground's contact forces come from (``--contacts mujoco|points``)."""

    MUJOCO = "mujoco"
    """MuJoCo's own soft contacts: the law plans on their rows, MuJoCo applies its own force."""
    POINTS = "points"
    """The law's contact points (this module): planned and applied by the law, MuJoCo's contacts off."""


RAMP_MIN = 0.01
"""The strength ramp's least factor ``s`` [-] (:attr:`PointContacts.ramp`): a point at a threshold costs
1e4 times one at rest on the floor, not an infinite amount (its columns stay in the problem)."""

AUTO_BAND = 0.1
"""Foot bodies found by :func:`foot_bodies`: those with a collision geom whose lowest point at ``qpos0``
is within this of the body's lowest [m] (MyoSuite's legs: calcaneus and toes, 5.3-5.5 cm up; the
tibiae's next geoms are 20 cm higher)."""


@dataclass(frozen=True)
class PointContacts:
    """The law's contact points (:class:`ContactModel` ``POINTS``).

    Attributes
    ----------
    height : float
        A point is active when its height over the floor is at most this [m] (0.03; AnyBody's
        ``FootPlateConditionalContact``, the GRF prediction of Fluit et al. 2014, has ``LimitDistHigh``
        0.04: on OpenSim's example walk, whole, 0.03 gave the vertical GRF's correlation 0.913 / 0.938
        and a residual peak of 1.37 body weights against 0.896 / 0.947 and 1.99 at 0.04, the joints
        within 0.5 deg of each other; its stance foot is 0-2.3 cm above the floor).
    speed : float
        ... and its speed at most this [m/s] (0.8: the same template's ``LimitVelHigh``).
    friction : float
        Friction coefficient ``mu`` of each point's pyramid [-] (0.5: that template's
        ``FrictionCoefficient``; walking needs ~0.2 at heel strike).
    edges : int
        Edges of each point's friction pyramid [-] (>= 4; 4, MuJoCo's pyramidal cone of condim 3).
    bodies : tuple of str
        The foot bodies the points are on, by name; empty (default): every body with a collision geom
        within :data:`AUTO_BAND` of the model's lowest at ``qpos0`` (:func:`foot_bodies`).
    ramp : bool
        The strength ramp (default on): each active point's edge forces cost ``w_f / s^2`` with
        ``s = (1 - h / height) (1 - v / speed)``, at least :data:`RAMP_MIN`, so the load leaves a point
        smoothly as it nears either threshold, the way AnyBody's conditional contacts ramp their strength
        over the trigger band (Fluit et al. 2014; Skals et al. 2017), rather than all at once as it crosses
        it. Off: every active point at ``w_f``, the load cut when a point crosses a threshold.
    hold : bool
        A point that carried load the period before stays active within the height band whatever its
        speed (at the ramp's least factor past the threshold) (off by default). Measured on 0.5-2.0 s of
        the example walk (height 0.04 m): the left ankle and toes 4.2 / 2.4 deg RMS (10.0 / 11.4 off), but the right ones
        10.1 / 13.7 (10.0 / 11.3), the right knee 1.9 (0.7), the vertical GRF's correlation 0.85 / 0.89
        (0.91 / 0.94 off, below issue 19's 0.9) and the residual peak 1.22 body weights (1.05).
    floor_velocity : tuple of float
        The floor's velocity, world frame [m/s] (a treadmill's belt; default at rest): a point's speed
        is taken relative to it. OpenSim's example walk, centred on the model, is a treadmill walk: its
        stance foot moves backward at ~1.0 m/s, so against a floor at rest no point would be slow enough.
    capacity_bw : float or None
        Each active point's pyramid-edge force is at most ``capacity_bw * phi(h / height) * phi(v / speed)``
        [body weights], ``phi(x) = 1 - 3 x^2 + 2 x^3`` on ``[0, 1]`` (:func:`smooth_fall`: 1 on the floor and
        at rest, 0 at either threshold, C1 in both): the contact law continuous in time, a point's load
        fading in and out as it nears the floor or slows, not cut when it crosses a threshold (AnyBody's
        conditional contacts ramp the contact actuators' strength over the trigger band the same way,
        Skals et al. 2017; here their strength is an upper bound). None (default): no bound but
        :attr:`limbctl.control.ground.GroundParams.contact_max_bw` (earlier runs). Measured on OpenSim's
        whole example walk (README, "What stands, analysis mode"; with the residual bounded,
        ``GroundParams.residual_bound_bw`` 0.05, and ``contact_track_weight`` 10): 0.5 (4 edges: a point at
        rest on the floor carries up to 2 body weights) gave the vertical GRF 5.6 / 7.3 % of body weight RMS
        from the plates (right / left), 9.6 / 11.0 % without a capacity; 0.2-1.0 gave 5.6-14.9 %, not
        monotonic (0.25: 8.0 / 10.6 %, 1.0: 9.4 / 10.8 %).
    """

    height: float = 0.03
    speed: float = 0.8
    friction: float = 0.5
    edges: int = 4
    bodies: tuple = field(default=())
    ramp: bool = True
    hold: bool = False
    floor_velocity: tuple = (0.0, 0.0, 0.0)
    capacity_bw: float | None = None

    def __post_init__(self) -> None:
        for name, unit, lo, hi in (("height", "m", 0.0, 1.0), ("speed", "m/s", 0.0, 100.0),
                                   ("friction", "-", 0.0, 10.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo < v <= hi):
                raise LimbctlError(f"points.{name} must be in ({lo:g}, {hi:g}] {unit}, got {v!r}")
        if not (isinstance(self.edges, int) and 4 <= self.edges <= 32):
            raise LimbctlError(f"points.edges must be an integer in [4, 32] (a friction pyramid), got {self.edges!r}")
        fv = self.floor_velocity
        if not (isinstance(fv, tuple) and len(fv) == 3 and all(isinstance(x, (int, float)) and math.isfinite(x)
                                                                 and abs(x) <= 100.0 for x in fv)):
            raise LimbctlError(f"points.floor_velocity must be 3 finite speeds within 100 m/s (world x, y, z), got {fv!r}")
        if self.capacity_bw is not None and not (isinstance(self.capacity_bw, (int, float))
                                                 and math.isfinite(self.capacity_bw) and 0.0 < self.capacity_bw <= 10.0):
            raise LimbctlError(f"points.capacity_bw must be in (0, 10] body weights (or None: off), got {self.capacity_bw!r}")
        if not (isinstance(self.bodies, tuple) and all(isinstance(b, str) for b in self.bodies)):
            raise LimbctlError(f"points.bodies must be a tuple of body names (empty: found), got {self.bodies!r}")


@dataclass(frozen=True)
class ContactPoints:
    """The points of a model (:func:`contact_points`): ``P`` points.

    Attributes
    ----------
    names : tuple of str
        ``geom:end`` per point.
    body : ndarray ``(P,)`` int32
        The body each point is on.
    geom : ndarray ``(P,)`` int64
        The geom it is taken from.
    local : ndarray ``(P, 3)``
        Its centre in the geom's frame [m].
    radius : ndarray ``(P,)``
        The geom's radius there [m]: the point is the centre lowered by it along the floor normal.
    floor_z : float
        The floor's height [m] (world z of the highest static collision geom under the model's root at
        ``qpos0``).
    edges : ndarray ``(E, 3)``
        The pyramid's edge directions (world frame, normal +z).
    """

    names: tuple
    body: np.ndarray
    geom: np.ndarray
    local: np.ndarray
    radius: np.ndarray
    floor_z: float
    edges: np.ndarray


def pyramid(mu: float, n_edges: int) -> np.ndarray:
    """``(n_edges, 3)`` edge directions ``(mu cos th, mu sin th, 1)``, ``th = 2 pi e / n_edges``: forces
    ``>= 0`` along them span the pyramid inscribed in Coulomb's cone ``|f_t| <= mu f_n`` (normal +z)."""
    th = 2.0 * np.pi * np.arange(n_edges) / n_edges
    return np.ascontiguousarray(np.stack([mu * np.cos(th), mu * np.sin(th), np.ones(n_edges)], axis=1))


def _collides(m: mujoco.MjModel) -> np.ndarray:
    return (m.geom_contype | m.geom_conaffinity) > 0


def foot_bodies(m: mujoco.MjModel, names: tuple = ()) -> np.ndarray:
    """The bodies the contact points go on: ``names`` (one line if one is missing), or every body (not the
    world) with a collision geom whose lowest point at ``qpos0`` is within :data:`AUTO_BAND` of the
    lowest of them."""
    if names:
        out = []
        for n in names:
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)
            if i < 0:
                raise LimbctlError(f"points.bodies: the model has no body {n!r}")
            out.append(i)
        return np.array(out, dtype=np.int64)
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    g = np.nonzero(_collides(m) & (m.geom_bodyid != 0))[0]
    if g.size == 0:
        raise LimbctlError("contacts=points: no geom of the model's bodies can collide (contype/conaffinity), so "
                           "there is no foot to put contact points on")
    low = d.geom_xpos[g, 2] - m.geom_rbound[g]
    for i, gi in enumerate(g):  # capsules and spheres exactly (the others by their bounding sphere)
        if m.geom_type[gi] == mujoco.mjtGeom.mjGEOM_CAPSULE:
            rz = d.geom_xmat[gi].reshape(3, 3)[2, 2]
            low[i] = d.geom_xpos[gi, 2] - abs(rz) * m.geom_size[gi, 1] - m.geom_size[gi, 0]
        elif m.geom_type[gi] == mujoco.mjtGeom.mjGEOM_SPHERE:
            low[i] = d.geom_xpos[gi, 2] - m.geom_size[gi, 0]
    return np.unique(m.geom_bodyid[g[low <= low.min() + AUTO_BAND]]).astype(np.int64)


def floor_height(m: mujoco.MjModel, d: mujoco.MjData, xy) -> float:
    """The height [m] of the highest static collision geom (a floor, a pedestal) under ``xy`` [m], by a
    ray cast down from 10 m (MuJoCo's ``mju_rayGeom``); one line if there is none."""
    pnt = np.array([xy[0], xy[1], 10.0])
    down = np.array([0.0, 0.0, -1.0])
    best = math.inf
    for g in np.nonzero((m.geom_bodyid == 0) & _collides(m))[0]:
        dist = mujoco.mju_rayGeom(d.geom_xpos[g], d.geom_xmat[g], m.geom_size[g], pnt, down, int(m.geom_type[g]))
        if dist >= 0:
            best = min(best, dist)
    if not math.isfinite(best):
        raise LimbctlError("contacts=points: no floor under the model (no static collision geom below its root)")
    return 10.0 - best


def contact_points(m: mujoco.MjModel, params: PointContacts, root_body: int) -> ContactPoints:
    """The contact points of ``m``'s feet (module docstring) and the floor under ``root_body`` at ``qpos0``.
    Refuses a model whose gravity is not along -z (the floor normal is +z)."""
    gv = np.asarray(m.opt.gravity, dtype=float)
    if not (gv[2] < 0 and np.allclose(gv[:2], 0.0)):
        raise LimbctlError(f"contacts=points needs gravity along -z (a level floor, normal +z), got {gv.tolist()}")
    bodies = foot_bodies(m, params.bodies)
    G = mujoco.mjtGeom
    names, body, geom, local, radius = [], [], [], [], []
    for g in np.nonzero(np.isin(m.geom_bodyid, bodies) & _collides(m))[0]:
        t, s = int(m.geom_type[g]), m.geom_size[g]
        gname = m.geom(int(g)).name or f"geom{g}"
        if t == G.mjGEOM_CAPSULE:
            ends = [((0.0, 0.0, -s[1]), "a"), ((0.0, 0.0, s[1]), "b")]
            r = float(s[0])
        elif t == G.mjGEOM_SPHERE:
            ends, r = [((0.0, 0.0, 0.0), "c")], float(s[0])
        elif t == G.mjGEOM_BOX:
            ends = [((sx * s[0], sy * s[1], sz * s[2]), f"{i}") for i, (sx, sy, sz) in
                    enumerate([(a, b, c) for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])]
            r = 0.0
        else:
            continue
        for loc, tag in ends:
            names.append(f"{gname}:{tag}")
            body.append(int(m.geom_bodyid[g]))
            geom.append(int(g))
            local.append(loc)
            radius.append(r)
    if not names:
        raise LimbctlError("contacts=points: the foot bodies have no capsule, sphere or box collision geom to put "
                           "contact points on")
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    floor = floor_height(m, d, d.xpos[root_body, :2])
    return ContactPoints(tuple(names), np.array(body, np.int32), np.array(geom, np.int64),
                         np.ascontiguousarray(np.array(local, float).reshape(-1, 3)), np.array(radius, float),
                         float(floor), pyramid(params.friction, params.edges))


PointArgs = namedtuple("PointArgs", (
    "on", "geom", "body", "local", "radius", "prm", "edges", "pw", "jac", "geom_xpos", "geom_xmat", "qvel"))
"""The points' kernel argument ``PT`` (:func:`point_columns`): ``on`` (false: MuJoCo's contacts,
:func:`points_off`), per point its geom, body, position in the geom's frame [m] and radius [m];
``prm`` ``[floor_z, height, speed, floor velocity (3), ramp, RAMP_MIN, hold]`` [m, m/s]; ``edges``
``(E, 3)`` the pyramid's unit directions; ``pw`` (3,), ``jac`` ``(3, nv)`` work; the state's
``geom_xpos``, ``geom_xmat``, ``qvel`` (views of its ``MjData``, :func:`points_tuple`)."""


def points_static(cp: ContactPoints, params: PointContacts, nv: int) -> tuple:
    """The loop's part of the points' kernel tuple ``PT`` (:func:`point_columns`): the first nine fields
    of :class:`PointArgs`; a state's ``(geom_xpos, geom_xmat, qvel)`` are added per state
    (:func:`points_tuple`)."""
    prm = np.array([cp.floor_z, params.height, params.speed] + [float(x) for x in params.floor_velocity]
                   + [1.0 if params.ramp else 0.0, RAMP_MIN, 1.0 if params.hold else 0.0,
                      0.0 if params.capacity_bw is None else float(params.capacity_bw)])
    return (True, cp.geom.copy(), cp.body.copy(), cp.local.copy(), cp.radius.copy(), prm, cp.edges.copy(),
            np.zeros(3), np.zeros((3, nv)))


def points_off(nv: int) -> tuple:
    """``PT`` of a loop without the law's points (``on`` false; the same types as :func:`points_tuple`)."""
    z = np.zeros
    return PointArgs(False, z(1, np.int64), z(1, np.int32), z((1, 3)), z(1), z(10), z((1, 3)), z(3), z((3, nv)),
                     z((1, 3)), z((1, 9)), z(nv))


def points_tuple(static: tuple, d: mujoco.MjData) -> PointArgs:
    """``PT`` of :func:`point_columns` for the state ``d``: ``static`` and its ``geom_xpos``, ``geom_xmat``,
    ``qvel`` (views of ``d``'s buffers)."""
    return PointArgs(*static, d.geom_xpos, d.geom_xmat, d.qvel)


@njit(cache=True, inline="always")
def smooth_fall(x):
    """``1 - 3 x^2 + 2 x^3`` on ``[0, 1]`` (1 below, 0 above): 1 at 0 and 0 at 1 with zero slope at both,
    so C1 everywhere (the cubic Hermite step, "smoothstep", reversed)."""
    if x <= 0.0:
        return 1.0
    if x >= 1.0:
        return 0.0
    return 1.0 - x * x * (3.0 - 2.0 * x)


@njit(cache=True, inline="always")
def point_columns(ma, da, PT, dof_ctl, dep_master, slope, nr, rows, J, Jfull, wscale, fprev, wcap):
    """The active points' pyramid edges as columns of the law's rows (as
    :func:`limbctl.control.ground.contact_columns` fills MuJoCo's rows): ``J`` ``(nr, kmax)`` out, column
    ``k`` the generalized force of a unit force along edge ``e`` of point ``p`` (``rows[k] = p E + e``),
    ``J_p^T d_e`` projected as the law's ``tau``; ``Jfull`` ``(kmax, nv)`` out: the same unprojected (what
    ``qfrc_applied`` gets). A point is active when within ``prm[1]`` [m] of the floor ``prm[0]`` and slower
    than ``prm[2]`` [m/s] relative to the floor's velocity ``prm[3:6]`` (its velocity ``J_p qvel``);
    ``wscale`` ``(kmax,)`` out: each column's weight factor, ``1 / s^2`` of the strength ramp with
    ``prm[6]`` (else 1; ``s >= prm[7]``, :attr:`PointContacts.ramp`). With ``prm[8]``
    (:attr:`PointContacts.hold`) a point that carried load the
    period before (``fprev`` ``(P E,)`` [N], its edges' forces) stays active within the height band
    whatever its speed (at the ramp's least factor past the speed threshold): once in contact a point
    leaves it by rising, or by the load moving off it, not by a period's speed, which the contact's own
    force changes (switched on and off by speed alone, the landing foot's points chattered period to
    period at heel strike, the residual alternating 0.8-1.4 kN). Returns the number of edge columns (more than
    ``kmax``: only the first ``kmax`` are taken). ``mj_step1``'s position stage current (``mj_jac``
    reads ``cdof`` and ``subtree_com``)."""
    geom, body, local, radius, prm, edges = PT.geom, PT.body, PT.local, PT.radius, PT.prm, PT.edges
    pw, jac, gxpos, gxmat, qvel = PT.pw, PT.jac, PT.geom_xpos, PT.geom_xmat, PT.qvel
    floor_z, h_max, v_max = prm[0], prm[1], prm[2]
    nv = dof_ctl.shape[0]
    ne = edges.shape[0]
    kmax = rows.shape[0]
    k = 0
    for p in range(geom.shape[0]):
        g = geom[p]
        for i in range(3):
            pw[i] = gxpos[g, i] + gxmat[g, 3 * i] * local[p, 0] + gxmat[g, 3 * i + 1] * local[p, 1] \
                + gxmat[g, 3 * i + 2] * local[p, 2]
        pw[2] -= radius[p]
        if pw[2] - floor_z > h_max:
            continue
        mj_jac(ma, da, jac.ctypes.data, 0, pw.ctypes.data, body[p])
        sp = 0.0
        for i in range(3):
            vi = -prm[3 + i]
            for j in range(nv):
                vi += jac[i, j] * qvel[j]
            sp += vi * vi
        loaded = False
        if prm[8] > 0.0:
            for e in range(ne):
                if fprev[p * ne + e] > 0.0:
                    loaded = True
        if sp > v_max * v_max and not loaded:
            continue
        cap = math.inf
        if prm[9] > 0.0:  # the capacity: C1 in height and speed, 0 at either threshold
            cap = prm[9] * smooth_fall(max(pw[2] - floor_z, 0.0) / h_max) * smooth_fall(math.sqrt(sp) / v_max)
        ws = 1.0
        if prm[6] > 0.0:
            st = (1.0 - max(pw[2] - floor_z, 0.0) / h_max) * max(1.0 - math.sqrt(sp) / v_max, 0.0)
            st = max(st, prm[7])
            ws = 1.0 / (st * st)
        for e in range(ne):
            if k < kmax:
                rows[k] = p * ne + e
                wscale[k] = ws
                wcap[k] = cap
                for i in range(nr):
                    J[i, k] = 0.0
                for j in range(nv):
                    gj = edges[e, 0] * jac[0, j] + edges[e, 1] * jac[1, j] + edges[e, 2] * jac[2, j]
                    Jfull[k, j] = gj
                    c = dof_ctl[j]
                    if c >= 0:
                        J[c, k] += gj
                    elif dep_master[j] >= 0:
                        J[dep_master[j], k] += slope[j] * gj
            k += 1
    return k


@njit(cache=True, inline="always")
def point_forces(PT, rows, f, nk, Jfull, qfrc, fpt):
    """The planned edge forces ``f`` ``(nk,)`` [N] as the generalized force ``qfrc`` ``(nv,)`` out
    (``sum_k f_k Jfull_k``: what goes into ``qfrc_applied``) and each point's world force ``fpt``
    ``(P, 3)`` out [N]."""
    edges = PT.edges
    ne = edges.shape[0]
    for j in range(qfrc.shape[0]):
        acc = 0.0
        for k in range(nk):
            acc += f[k] * Jfull[k, j]
        qfrc[j] = acc
    for p in range(fpt.shape[0]):
        fpt[p, 0] = fpt[p, 1] = fpt[p, 2] = 0.0
    for k in range(nk):
        p, e = rows[k] // ne, rows[k] % ne
        for i in range(3):
            fpt[p, i] += f[k] * edges[e, i]
