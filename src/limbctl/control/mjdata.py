"""``mjData``'s fields read by address in compiled code: a pointer of a dtype from an integer address
(:func:`_ptr_f8`, :func:`_ptr_i4`, :func:`_ptr_u8`, a Numba intrinsic's ``inttoptr``) and the scalars at an address
(:func:`_i4`, :func:`_u8`). The addresses are a state's ``MjData._address`` plus the offsets of
:class:`limbctl.control.ground.EfcLayout` (MuJoCo's own declaration of the struct); :mod:`limbctl.control.ground`
and :mod:`limbctl.control.balance_task` read the constraint rows, the mass matrix and the subtrees through them."""

from __future__ import annotations

from numba import carray, njit, types
from numba.extending import intrinsic


def _pointer_intrinsic(dtype):
    @intrinsic
    def ptr(typingctx, addr):
        if not isinstance(addr, types.Integer):
            return None
        sig = types.CPointer(dtype)(addr)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return ptr


_ptr_i4 = _pointer_intrinsic(types.int32)
_ptr_u8 = _pointer_intrinsic(types.uint64)
_ptr_f8 = _pointer_intrinsic(types.float64)


@njit(cache=True, inline="always")
def _i4(addr):
    return carray(_ptr_i4(addr), 1)[0]


@njit(cache=True, inline="always")
def _u8(addr):
    return carray(_ptr_u8(addr), 1)[0]
