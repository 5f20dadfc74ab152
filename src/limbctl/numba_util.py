"""Numba helpers shared by the compiled loops (:mod:`limbctl.loop.elbow`, :mod:`limbctl.control.law`, :mod:`limbctl.loop.muscle_loop`)."""

from __future__ import annotations

from numba import carray, njit, types
from numba.extending import intrinsic


@intrinsic
def _data_pointer(typingctx, arr):
    """The typed pointer to an array's data (what :func:`numba.carray` takes)."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return types.CPointer(arr.dtype)(arr), codegen


@njit(cache=True, inline="always")
def borrowed(P):
    """``P`` (a C-contiguous array) as an array without a reference count, of the same dtype and shape.

    A hot loop takes a row view ``P[i]`` per limb or joint and step; each view of a
    reference-counted array costs an atomic increment and decrement (~13 % of a
    batch limb-step). Rows of the borrowed array cost nothing. Use it only on a
    kernel's argument (alive for the whole call), never on a temporary.
    """
    if not P.flags.c_contiguous:
        raise ValueError("the packed parameter rows must be a C-contiguous array")
    return carray(_data_pointer(P), P.shape)
