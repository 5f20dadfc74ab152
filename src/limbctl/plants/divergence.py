"""The divergence check, the one place: a compiled test of a state with its kinds as arguments, and the one
Python function that turns its result into :class:`~limbctl.errors.SimulationDiverged` (time and state).

Every closed loop calls :func:`state_divergence` after each period, each with the kinds that fit its plant:

===========================================  =====================================================================
path                                          kinds given
===========================================  =====================================================================
the elbow's compiled loops                    ``values = (q, qd)``, finite (``bound`` inf)
:func:`limbctl.simulation.simulate`          ``values = (q, qd, activation)``, finite
the law on MuJoCo's muscles                   ``values = (qpos, qvel, act)`` below MuJoCo's ``mjMAXVAL``; at a
(:mod:`limbctl.control.law`)                  chunk's end MuJoCo's warning counters too
the Hill pairs on a MuJoCo body (the avatar)  MuJoCo's warning counters; each joint's speed (:data:`QD_MAX`) and
                                              range (:data:`Q_BEYOND_RANGE`); on a free root (``--root physics``)
                                              ``values`` = the root's ``qpos`` (7) and ``qvel`` (6), finite
===========================================  =====================================================================

(:func:`limbctl.experiments.model_motion`'s check of a finished run against the joint ranges is a report on
the result, not a divergence check of the loop.) A kind is left out by giving it no entries (:data:`NO_VALUES`, :data:`NO_INDEX`, ...); the compiled loops
inline the check, so what is left out costs nothing.
"""

from __future__ import annotations

import enum
import math

import mujoco
import numpy as np
from numba import njit, types
from numba.extending import overload

from limbctl.errors import SimulationDiverged, diverged

QD_MAX = 1000.0
"""Joint speed beyond which the avatar's state counts as diverged [rad/s]. The fastest
human joint rotation measured, the shoulder's internal rotation in baseball pitching,
peaks near 7,000-9,000 deg/s = 120-160 rad/s (Fleisig et al. 1995, Am J Sports Med
23:233); 1000 rad/s is over six times that, which no muscle-driven limb reaches."""

Q_BEYOND_RANGE = math.pi
"""How far past its range a joint may be before the state counts as diverged [rad]:
half a turn, which a jointed body cannot take (MuJoCo's soft limits allow degrees)."""


class Divergence(enum.IntEnum):
    """Why :func:`state_divergence` found a state diverged (its int values are what the kernel returns)."""

    OK = 0
    MJ_QPOS = 1
    """MuJoCo's ``mjWARN_BADQPOS`` counter moved (MuJoCo reset its data)."""
    MJ_QVEL = 2
    """``mjWARN_BADQVEL``."""
    MJ_QACC = 3
    """``mjWARN_BADQACC``."""
    NONFINITE = 4
    """A joint's angle or speed is NaN or inf."""
    SPEED = 5
    """A joint turns faster than the speed bound (the avatar's :data:`QD_MAX`)."""
    RANGE = 6
    """A joint is further past its range than the range bound (the avatar's :data:`Q_BEYOND_RANGE`)."""
    ENTRY = 7
    """An entry of the state's arrays is not finite, or not below the bound (MuJoCo's ``mjMAXVAL``)."""


DIV_OK, DIV_MJ_QPOS, DIV_MJ_QVEL, DIV_MJ_QACC, DIV_NONFINITE, DIV_SPEED, DIV_RANGE, DIV_ENTRY = (
    int(c) for c in Divergence)
"""The :class:`Divergence` values as the compiled check returns them."""

_MJ_WARN = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
            int(mujoco.mjtWarning.mjWARN_BADQACC))

NO_VALUES = (np.zeros(0),)
"""``values`` of :func:`state_divergence` with no entries (the entry bound not checked)."""
NO_STATE = np.zeros(0)
"""``qpos``/``qvel`` when no joint is checked."""
NO_INDEX = np.zeros(0, np.int64)
"""``qadr``/``dadr`` with no joint: speed and range not checked."""
NO_RANGE = np.zeros((0, 2))
"""``jrange`` with no joint."""
NO_WARNINGS = np.zeros(0, np.int32)
"""``warn``/``lastinfo``/``warn0`` not given: MuJoCo's warning counters not read."""


def _first_unbounded(x, bound):
    """The first entry of ``x`` (an array, or a number: one entry) with ``|x| < bound`` false (NaN, inf,
    beyond ``bound``), or -1; :func:`_entries` its size. Compiled through the overloads below."""
    x = np.atleast_1d(np.asarray(x, float))
    bad = np.nonzero(~(np.abs(x) < bound))[0]
    return int(bad[0]) if bad.size else -1


def _entries(x):
    return int(np.asarray(x).size)


@overload(_first_unbounded)
def _first_unbounded_impl(x, bound):
    if isinstance(x, types.Array):
        def impl(x, bound):
            for i in range(x.shape[0]):
                if not abs(x[i]) < bound:
                    return i
            return -1
        return impl
    if isinstance(x, (types.Float, types.Integer)):
        def scalar(x, bound):
            return -1 if abs(x) < bound else 0
        return scalar
    return None


@overload(_entries)
def _entries_impl(x):
    if isinstance(x, types.Array):
        return lambda x: x.shape[0]
    if isinstance(x, (types.Float, types.Integer)):
        return lambda x: 1
    return None


@njit(cache=True, inline="always")
def state_divergence(values, bound, qpos, qvel, qadr, dadr, qd_max, jrange, beyond, warn, lastinfo, warn0):
    """``(cause, index)`` of a diverged state (a :class:`Divergence` value), or ``(DIV_OK, -1)``; the kinds
    of check are the arguments, each left out when given no entries.

    1. MuJoCo's warning counters (given when ``warn0`` has entries): ``warn``, ``lastinfo``
       (``MjData.warning.number`` and ``.lastinfo``, views of the live ``mjData``) against ``warn0``,
       the counters when the run started. MuJoCo answers a NaN, inf or huge ``qpos``/``qvel``/``qacc``
       (above 1e10) by resetting its data and counting a warning, after which the state looks sound:
       the counters are the only trace. ``index``: MuJoCo's DOF (or qpos) address.
    2. The entries of ``values`` (a tuple of 1-D arrays, or of numbers), each ``|x| < bound`` (``bound``
       inf: finite). ``index``: the entry's position in the values laid end to end.
    3. Each joint of ``qadr, dadr`` (addresses into ``qpos``, ``qvel``): finite, slower than ``qd_max``
       [rad/s] and within ``beyond`` [rad] of its range ``jrange`` ``(n, 2)`` [rad]. ``index``: the
       joint's position in ``qadr``.
    """
    if warn0.shape[0] > 0:
        for c in range(3):
            w = _MJ_WARN[c]  # mjWARN_BADQPOS, mjWARN_BADQVEL, mjWARN_BADQACC
            if warn[w] != warn0[w]:
                return DIV_MJ_QPOS + c, lastinfo[w]
    offset = 0
    for x in values:
        i = _first_unbounded(x, bound)
        if i >= 0:
            return DIV_ENTRY, offset + i
        offset += _entries(x)
    sound = True  # one pass without branches for the usual case (a NaN or inf fails a comparison too) ...
    for j in range(qadr.shape[0]):
        q = qpos[qadr[j]]
        sound &= ((abs(qvel[dadr[j]]) <= qd_max) & (q >= jrange[j, 0] - beyond) & (q <= jrange[j, 1] + beyond))
    if sound:
        return DIV_OK, -1
    for j in range(qadr.shape[0]):  # ... and the cause looked up only when one failed
        q = qpos[qadr[j]]
        qd = qvel[dadr[j]]
        if not (math.isfinite(q) and math.isfinite(qd)):
            return DIV_NONFINITE, j
        if abs(qd) > qd_max:
            return DIV_SPEED, j
        if q < jrange[j, 0] - beyond or q > jrange[j, 1] + beyond:
            return DIV_RANGE, j
    return DIV_OK, -1


def divergence_cause(cause: int, index: int, *, joints=None, qpos=None, qvel=None, values=(), labels=(),
                     bound: float = math.inf, qd_max: float = QD_MAX, beyond: float = Q_BEYOND_RANGE) -> str:
    """The words for a :func:`state_divergence` result, naming the joint or the entry.

    ``joints``: anything with ``joint_names``, ``qadr``, ``dadr`` and ``joint_range`` (a
    :class:`~limbctl.plants.skeleton.SkeletonPlant`, its :class:`~limbctl.plants.hill_pairs.HillPairs`, a
    :class:`~limbctl.plants.mujoco_model.MuJoCoModel`), with the ``qpos``, ``qvel`` checked; ``values``,
    ``labels``, ``bound``, ``qd_max``, ``beyond``: as the check was given them.
    """
    cause = Divergence(cause)
    if cause in (Divergence.MJ_QPOS, Divergence.MJ_QVEL, Divergence.MJ_QACC):
        adr = None if joints is None else (joints.qadr if cause is Divergence.MJ_QPOS else joints.dadr)
        hit = np.nonzero(adr == index)[0] if adr is not None else np.zeros(0, int)
        where = joints.joint_names[hit[0]] if hit.size else f"address {index}"
        what = {Divergence.MJ_QPOS: "qpos", Divergence.MJ_QVEL: "qvel", Divergence.MJ_QACC: "qacc"}[cause]
        return f"MuJoCo: NaN, inf or huge value in {what} at {where}; MuJoCo reset its state"
    if cause is Divergence.ENTRY:
        for label, x in zip(labels, values):
            x = np.atleast_1d(np.asarray(x, float)).ravel()
            if index < x.size:
                v = float(x[index])
                name = f"{label}[{index}]" if x.size > 1 else label
                if not math.isfinite(v):
                    return f"the state is not finite: {name} = {v}"
                return f"the state passed the bound {bound:g}: {name} = {v:.4g}"
            index -= x.size
        return "the state is not finite"
    if cause is Divergence.OK:
        return "the state is sound"
    name = joints.joint_names[index]
    if cause is Divergence.NONFINITE:
        return f"{name} is not finite"
    if cause is Divergence.SPEED:
        v = float(qvel[joints.dadr[index]]) if qvel is not None else float("nan")
        return f"{name} turns at {math.degrees(v):.4g} deg/s, beyond the bound {math.degrees(qd_max):.4g} deg/s"
    lo, hi = np.degrees(joints.joint_range[index])
    x = float(qpos[joints.qadr[index]]) if qpos is not None else float("nan")
    return (f"{name} at {math.degrees(x):.4g} deg, more than {math.degrees(beyond):g} deg beyond its range "
            f"[{lo:g}, {hi:g}] deg")


def divergence_error(cause: int, index: int, t: float, t_state: float, names, q_deg, qd_deg, *, joints=None,
                     qpos=None, qvel=None, values=(), labels=(), bound: float = math.inf, **more) -> SimulationDiverged:
    """The one Python turn of a :func:`state_divergence` result into the error to raise: the words of
    :func:`divergence_cause` (keywords as there) in :func:`limbctl.errors.diverged`'s one line, at time
    ``t`` [s], with the last state known at ``t_state`` [s] (``names``, ``q_deg``, ``qd_deg``, ``more``:
    as there)."""
    words = divergence_cause(cause, index, joints=joints, qpos=qpos, qvel=qvel, values=values, labels=labels,
                             bound=bound)
    return diverged(t, words, t_state, names, q_deg, qd_deg, **more)
