"""Numba helpers shared by the compiled loops (:mod:`limbctl.loop.elbow`, :mod:`limbctl.control.law`, :mod:`limbctl.loop.muscle_loop`)."""

from __future__ import annotations

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic, overload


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


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (LLVM's ``llvm.fma.f64``: a ``vfmadd`` on x86 with FMA)."""
    if not all(isinstance(t, types.Float) and t.bitwidth == 64 for t in (a, b, c)):
        return None

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def _f64_bits(typingctx, x):
    """The bits of a float64 as an int64 (a bit cast, no conversion)."""
    if not (isinstance(x, types.Float) and x.bitwidth == 64):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.int64))

    return types.int64(types.float64), codegen


@intrinsic
def _bits_f64(typingctx, k):
    """The float64 whose bits are the int64 ``k`` (a bit cast, no conversion)."""
    if not (isinstance(k, types.Integer) and k.bitwidth == 64):
        return None

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))

    return types.float64(types.int64), codegen


# --- exp as straight-line arithmetic, for loops that LLVM vectorizes across lanes -----------------
_LOG2E = 1.4426950408889634
"""log2(e) rounded to float64."""
_LN2_HI = 6.93147180369123816490e-01
"""ln 2's high part, 32 significant bits (fdlibm's ``ln2HI``)."""
_LN2_LO = 1.90821492927058770002e-10
"""ln 2 minus :data:`_LN2_HI` (fdlibm's ``ln2LO``)."""
_SHIFT = 6755399441055744.0
"""1.5 * 2^52: adding it rounds a float of magnitude < 2^51 to an integer held in the low mantissa bits."""
EXP_POLY_LO = -708.0
"""Below this, :func:`exp_poly` returns 0 (``math.exp`` there is < 3.4e-308, at most subnormal)."""
EXP_POLY_HI = 709.0
"""Above this, :func:`exp_poly` returns inf (``math.exp(709) = 8.2e307``; it overflows above 709.78)."""
EXP_POLY_ULP = 2.0
"""The bound on :func:`exp_poly`'s error against ``math.exp`` over [EXP_POLY_LO, EXP_POLY_HI]: 2 ulp of
the result (measured: 1 ulp at most, ``tests/test_numba_util.py``): the degree-13 Taylor remainder on
|r| <= ln2/2 is 4e-18 relative, the Cody-Waite reduction with FMA loses < 0.5 ulp, Horner's 13 FMAs
about 0.5 ulp, and the scaling by 2^k is exact."""


@njit(cache=True, inline="always")
def exp_poly(x):
    """``exp(x)`` [-] in straight-line float arithmetic (no libm call), so that a loop calling it
    vectorizes (LLVM here has no vector math library: a libm ``exp`` in a loop keeps it scalar).

    Reduction ``x = k ln2 + r``, ``|r| <= ln2/2``, with ``k`` rounded by the 1.5*2^52 shift and ``ln2``
    in two parts (Cody & Waite 1980; Tang 1989, ACM TOMS 15:144); ``exp(r)`` by its Taylor polynomial
    of degree 13 in Horner form with fused multiply-adds; then ``2^k`` built in the exponent bits.
    Error against ``math.exp``: at most :data:`EXP_POLY_ULP` ulp on [:data:`EXP_POLY_LO`,
    :data:`EXP_POLY_HI`]; 0 below, inf above, NaN for NaN. Use it only in lane loops: every scalar
    kernel keeps libm's ``exp`` (their results are the reference, bit for bit).
    """
    t = _fma(x, _LOG2E, _SHIFT)
    kf = t - _SHIFT  # k = round(x / ln2), exactly
    r = _fma(-kf, _LN2_HI, x)
    r = _fma(-kf, _LN2_LO, r)
    p = 1.0 / 6227020800.0  # 1/13!
    p = _fma(p, r, 1.0 / 479001600.0)
    p = _fma(p, r, 1.0 / 39916800.0)
    p = _fma(p, r, 1.0 / 3628800.0)
    p = _fma(p, r, 1.0 / 362880.0)
    p = _fma(p, r, 1.0 / 40320.0)
    p = _fma(p, r, 1.0 / 5040.0)
    p = _fma(p, r, 1.0 / 720.0)
    p = _fma(p, r, 1.0 / 120.0)
    p = _fma(p, r, 1.0 / 24.0)
    p = _fma(p, r, 1.0 / 6.0)
    p = _fma(p, r, 0.5)
    p = _fma(p, r, 1.0)
    p = _fma(p, r, 1.0)
    k = _f64_bits(t) - _f64_bits(_SHIFT)
    y = p * _bits_f64((k + 1023) << 52)
    y = 0.0 if x < EXP_POLY_LO else y
    return np.inf if x > EXP_POLY_HI else y


@njit(cache=True, inline="always")
def fixed_view(buf, shape):
    """The memory of ``buf`` (a C-contiguous array with at least ``prod(shape)`` items) seen as a C array
    of ``shape``, without a reference count (as :func:`borrowed`; use it only while ``buf`` lives).
    Called with a shape of compile-time constants, the compiled code knows every stride: the rows of
    such an array are at constant distances, which LLVM's vectorizer needs to prove that a loop's
    loads and stores into different rows never overlap."""
    return carray(_data_pointer(buf), shape)


def borrowed_fields(t):
    """The named tuple ``t`` with each array field :func:`borrowed` (other fields as they are): a kernel's
    tuple argument unpacked in an inlined period function without reference counting. Compiled code only."""
    raise TypeError("borrowed_fields is for compiled code (numba.njit) only")


@overload(borrowed_fields, inline="always")
def _borrowed_fields(t):
    if not isinstance(t, types.BaseNamedTuple):
        return None
    cls = t.instance_class
    args = ", ".join(f"_b(t[{i}])" if isinstance(ty, types.Array) else f"t[{i}]" for i, ty in enumerate(t.types))
    ns = {"cls": cls, "_b": borrowed}
    exec(f"def impl(t):\n    return cls({args})\n", ns)  # one field per argument: the tuple's arity is its type's
    return ns["impl"]
