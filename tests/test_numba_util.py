"""The lane loops' polynomial exp against libm's, over the range the Hill curves use and over its whole domain."""

import math

import numpy as np
import pytest
from numba import njit

from limbctl.numba_util import EXP_POLY_HI, EXP_POLY_LO, EXP_POLY_ULP, exp_poly


@njit(cache=True)
def _exp_poly_array(x, out):
    for i in range(x.shape[0]):
        out[i] = exp_poly(x[i])


def _ulp_error(x):
    """|exp_poly(x) - math.exp(x)| in ulp of math.exp(x) (np.spacing: the gap to the next float)."""
    y = np.empty_like(x)
    _exp_poly_array(x, y)
    ref = np.array([math.exp(v) for v in x])
    return np.abs(y - ref) / np.spacing(ref)


@pytest.mark.parametrize("lo, hi", [
    (-2.0, 0.0),               # Thelen's force-length argument -(l~-1)^2/gamma over l~ in [0.05, 1.95]
    (-8.4, 8.4),               # the passive curve's kPE (l~-1)/e0 = 8.3 (l~-1) over |l~-1| <= 1, both sides of 0
    (-50.0, 0.0),              # De Groote's three Gaussians -0.5 d^2/w^2
    (EXP_POLY_LO, EXP_POLY_HI),  # the whole range the bound is stated on
], ids=["thelen-fl", "passive", "degroote-fl", "domain"])
def test_exp_poly_within_its_ulp_bound(lo, hi):
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(lo, hi, 200_000), np.linspace(lo, hi, 20_001)])
    err = _ulp_error(x)
    # EXP_POLY_ULP (2 ulp) is the stated bound; measured it is 1 ulp, and most results are libm's exactly
    assert err.max() <= EXP_POLY_ULP
    assert np.mean(err == 0.0) > 0.8


def test_exp_poly_at_the_edges():
    x = np.array([0.0, -0.0, 1e-300, -1e-17, 1.0, EXP_POLY_LO, EXP_POLY_HI, EXP_POLY_LO - 1e-9, EXP_POLY_HI + 1e-9,
                  -1e4, 1e4, -np.inf, np.inf, np.nan])
    y = np.empty_like(x)
    _exp_poly_array(x, y)
    assert y[0] == 1.0 and y[1] == 1.0 and y[2] == 1.0 and y[3] == math.exp(-1e-17)  # exact at 0
    assert y[4] == pytest.approx(math.e, rel=EXP_POLY_ULP * 2.0**-52)
    assert y[5] == pytest.approx(math.exp(EXP_POLY_LO), rel=EXP_POLY_ULP * 2.0**-52)
    assert y[6] == pytest.approx(math.exp(EXP_POLY_HI), rel=EXP_POLY_ULP * 2.0**-52)
    # outside the range: 0 below (libm: < 3.4e-308), inf above (libm overflows above 709.78); NaN stays NaN
    assert y[7] == 0.0 and y[8] == np.inf and y[9] == 0.0 and y[10] == np.inf
    assert y[11] == 0.0 and y[12] == np.inf and np.isnan(y[13])
