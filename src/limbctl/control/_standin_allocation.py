"""TEMPORARY stand-in for limbctl.control.allocation (helper "alloc"); deleted before the final commit.

One torque row only: min sum w x^2 s.t. A x = b, lo <= x <= hi, by bisection on the multiplier.
"""

import numpy as np
from numba import njit


@njit(cache=True)
def static_optimization(A, b, lo, hi, w, x, r, work):
    m = A.shape[1]
    a = A[0]

    def g(lam):
        s = 0.0
        for j in range(m):
            s += a[j] * min(max(lam * a[j] / w[j], lo[j]), hi[j])
        return s

    L, H = -1.0, 1.0
    while g(L) > b[0] and L > -1e30:
        L *= 2.0
    while g(H) < b[0] and H < 1e30:
        H *= 2.0
    status = 0
    for _ in range(200):
        M = 0.5 * (L + H)
        if g(M) < b[0]:
            L = M
        else:
            H = M
    lam = 0.5 * (L + H)
    for j in range(m):
        x[j] = min(max(lam * a[j] / w[j], lo[j]), hi[j])
    s = 0.0
    for j in range(m):
        s += a[j] * x[j]
    r[0] = s - b[0]
    if abs(r[0]) > 1e-9 * (1.0 + abs(b[0])):
        status = 1
    return status
