"""The compiled kernels' numerics do not depend on which caller compiled a callee first.

Numba's CPU target passes a caller's ``fastmath`` down to a callee that sets none itself
(``numba/core/cpu.py``: ``flags.inherit_if_not_set("fastmath")``), and its cache keys a compiled
callee by its types only, not by those flags. So an ``@njit`` callee shared by a ``fastmath`` kernel
(the avatar's pairs, ``pair_law.run_pair_ground_periods``) and a plain one (the law, ``law.run_periods``)
was compiled with or without fused multiply-adds by whichever compiled it first: ``limbctl precompile``'s
two processes race there, and two fresh builds of the same source gave the pelvis push joints 1.4e-2 rad
apart (2026-12-25). Every non-inlined kernel therefore names its ``fastmath`` (an inlined one,
``inline="always"``, is compiled inside its caller, with the caller's flags, whoever calls it).
"""

import ast
from pathlib import Path

import numpy as np
import pytest
from numba import njit

import limbctl
from limbctl.plants.muscle import FAST

SRC = Path(limbctl.__file__).parent


def _njit_calls():
    """Every ``njit(...)`` decorator in the package: (file, line, its keyword names and values)."""
    for path in sorted(SRC.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.FunctionDef):
                for dec in node.decorator_list:
                    if isinstance(dec, ast.Call) and getattr(dec.func, "id", getattr(dec.func, "attr", "")) == "njit":
                        kw = {k.arg: k.value for k in dec.keywords}
                        yield path.relative_to(SRC), node.lineno, node.name, kw


def test_every_kernel_not_inlined_names_its_fastmath():
    found = list(_njit_calls())
    assert len(found) > 100  # the scan sees the package's kernels (176 decorators on 2026-12-25)
    loose = [f"{p}:{line} {name}" for p, line, name, kw in found
             if "fastmath" not in kw and not (isinstance(kw.get("inline"), ast.Constant) and kw["inline"].value == "always")]
    assert loose == [], f"@njit without an explicit fastmath (it would inherit its first caller's): {loose}"


def _fused(asm: str) -> int:
    return sum(asm.count(op) for op in ("vfmadd", "vfnmadd", "vfmsub", "vfnmsub"))


def _cpu_has_fma() -> bool:
    try:
        return " fma " in Path("/proc/cpuinfo").read_text().replace("\n", " ")
    except OSError:
        return False


@pytest.mark.skipif(not _cpu_has_fma(), reason="the CPU has no fused multiply-add: nothing to inherit")
def test_an_explicit_fastmath_false_callee_is_not_compiled_fast_by_a_fast_caller():
    """The mechanism the rule above relies on, on Numba as installed: a Cholesky-like loop (``d -= L[j,p]**2``, where
    ``contract`` fuses the multiply and the subtract) called first from a ``fastmath=FAST`` kernel is compiled with fused
    multiply-adds when it names no flags (the control: the check can fail), and without any when it names
    ``fastmath=False``. Not cached: a fresh compile each (~1 s)."""
    def callee(L, k):
        for j in range(k):
            d = L[j, j]
            for p in range(j):
                d -= L[j, p] * L[j, p]
            L[j, j] = d

    def compiled_under_fast(**flags):
        c = njit(**flags)(callee)

        @njit(fastmath=FAST)
        def caller(L):
            c(L, 4)

        caller(np.eye(4))
        return _fused(c.inspect_asm(c.signatures[0]))

    assert compiled_under_fast() > 0  # inherited: Numba's behaviour the rule guards against
    assert compiled_under_fast(fastmath=False) == 0
