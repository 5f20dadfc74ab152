"""MuJoCo's C functions for compiled loops, and the few MuJoCo helpers every layer shares (its joint
types as ints, :func:`free_joint`, :func:`copy_data`).

The ``mujoco`` Python package ships its C library. Importing this module
loads that library into LLVM's symbol table (the very file ``mujoco`` has
loaded, so the same code and state), and declares ``mj_step1``,
``mj_step2``, ``mj_mulM`` and the position stages below as Numba external functions:
``@njit`` code calls them by name with the raw ``MjModel``/``MjData``
addresses (``model._address``, ``data._address``), so a whole control loop
runs without returning to Python, and stays cacheable (the calls are
resolved by symbol when the cached code is loaded).

Why not ``ctypes`` function objects as arguments: Numba's dispatcher has no
fast path for them, and one such argument makes it type every argument of
the call in Python -- about 0.5 ms per call of the avatar loop, which is
called once per motion segment.
"""

from __future__ import annotations

from pathlib import Path

import llvmlite.binding as llvm
import mujoco
from numba import types

from limbctl.errors import LimbctlError


def library_path() -> Path:
    """The MuJoCo C library inside the installed ``mujoco`` package."""
    pkg = Path(mujoco.__file__).parent
    candidates = sorted(pkg.glob("libmujoco.so*")) + sorted(pkg.glob("libmujoco*.dylib")) + \
        sorted(pkg.glob("mujoco*.dll"))
    if not candidates:
        raise LimbctlError(f"cannot find MuJoCo's C library in {pkg}; the compiled avatar loop needs it")
    return candidates[0]


llvm.load_library_permanently(str(library_path()))

JNT_FREE, JNT_BALL, JNT_SLIDE, JNT_HINGE = (int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL),
                                            int(mujoco.mjtJoint.mjJNT_SLIDE), int(mujoco.mjtJoint.mjJNT_HINGE))
"""MuJoCo's joint types (``mjtJoint``) as the ints ``MjModel.jnt_type`` holds."""


def free_joint(m: mujoco.MjModel, need: str = "this needs a free root") -> int:
    """The index of ``m``'s first free joint; :class:`LimbctlError` (``the model has no free joint: need``) if it
    has none."""
    free = [j for j in range(m.njnt) if int(m.jnt_type[j]) == JNT_FREE]
    if not free:
        raise LimbctlError(f"the model has no free joint: {need}")
    return free[0]


def copy_data(m: mujoco.MjModel, src: mujoco.MjData) -> mujoco.MjData:
    """A new ``MjData`` of ``m`` holding ``src``'s whole state (``mj_copyData``)."""
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, src)
    return d

_MODEL_DATA = types.void(types.uint64, types.uint64)
mj_step1 = types.ExternalFunction("mj_step1", _MODEL_DATA)
"""``mj_step1(m, d)``: position and velocity stages (``qfrc_bias``, ``qM`` at the current state)."""
mj_step2 = types.ExternalFunction("mj_step2", _MODEL_DATA)
"""``mj_step2(m, d)``: forces, acceleration and integration."""
mj_mulM = types.ExternalFunction("mj_mulM", types.void(types.uint64, types.uint64, types.uint64, types.uint64))
"""``mj_mulM(m, d, res, vec)``: ``res = M vec`` (addresses of ``nv`` doubles)."""
mj_kinematics = types.ExternalFunction("mj_kinematics", _MODEL_DATA)
"""``mj_kinematics(m, d)``: body, site and geom poses from ``qpos``."""
mj_comPos = types.ExternalFunction("mj_comPos", _MODEL_DATA)
"""``mj_comPos(m, d)``: centres of mass and ``cdof`` (what ``mj_jac`` reads)."""
mj_tendon = types.ExternalFunction("mj_tendon", _MODEL_DATA)
"""``mj_tendon(m, d)``: tendon lengths and Jacobians (wrapping included)."""
mj_transmission = types.ExternalFunction("mj_transmission", _MODEL_DATA)
"""``mj_transmission(m, d)``: ``actuator_length`` and the sparse ``actuator_moment``.

These four are the part of ``mj_fwdPosition`` that actuator lengths and moment arms depend on
(MuJoCo's pipeline order); :func:`limbctl.plants.mujoco_terms.stiffness_rows` calls them on a
scratch ``MjData`` at a perturbed pose."""
mj_jac = types.ExternalFunction("mj_jac", types.void(types.uint64, types.uint64, types.uint64, types.uint64,
                                                     types.uint64, types.int32))
"""``mj_jac(m, d, jacp, jacr, point, body)``: the ``(3, nv)`` translational (``jacp``) and rotational
(``jacr``) Jacobians of the world point ``point`` (3 doubles) attached to ``body`` (addresses; 0 for a
Jacobian not wanted). Needs ``mj_comPos`` current (``mj_step1`` has run)."""
mj_jacSubtreeCom = types.ExternalFunction("mj_jacSubtreeCom", types.void(types.uint64, types.uint64, types.uint64,
                                                                         types.int32))
"""``mj_jacSubtreeCom(m, d, jacp, body)``: the ``(3, nv)`` translational Jacobian of the centre of mass of
``body``'s subtree (``jacp`` the address of ``3 nv`` doubles). Needs ``mj_comPos`` current (``mj_step1``)."""
mj_comVel = types.ExternalFunction("mj_comVel", _MODEL_DATA)
"""``mj_comVel(m, d)``: the bodies' spatial velocities ``cvel`` and ``cdof_dot`` at the current ``qvel`` (part of
``mj_fwdVelocity``; ``mj_subtreeVel`` reads ``cvel``, so a pass at other velocities needs it first and after)."""
mj_subtreeVel = types.ExternalFunction("mj_subtreeVel", _MODEL_DATA)
"""``mj_subtreeVel(m, d)``: each subtree's linear velocity (``subtree_linvel``, of its centre of mass, world
frame) and angular momentum about its centre of mass (``subtree_angmom``, world frame), at the current
``qpos``/``qvel`` (the position and velocity stages current: after ``mj_step1``)."""
