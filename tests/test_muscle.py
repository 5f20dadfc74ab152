"""Hill curve identities, slopes and the fiber geometry of NOTES.md."""

import math

import numpy as np
import pytest

from limbctl.plants.muscle import (
    CurveSet,
    fiber_state,
    force_length,
    force_length_slope,
    force_velocity,
    passive_force_length,
    passive_force_length_slope,
)

# De Groote et al. 2016 publish fitted constants: their curves meet the identities only to the
# fit's residual (f_l(1) = 0.99943, f_v(0) = 1.0023, f_v(-1) = 0.0121). Thelen's closed forms are exact.
ID_TOL = {CurveSet.THELEN: (1e-12, 1e-12, 1e-12), CurveSet.DEGROOTE: (1e-3, 3e-3, 0.015)}


@pytest.mark.parametrize("curves", list(CurveSet), ids=lambda c: c.name.lower())
def test_curve_identities(curves):
    c = int(curves)
    tol_l, tol_v0, tol_v1 = ID_TOL[curves]
    assert force_length(1.0, c) == pytest.approx(1.0, abs=tol_l)
    assert force_velocity(0.0, c) == pytest.approx(1.0, abs=tol_v0)
    assert force_velocity(-1.0, c) == pytest.approx(0.0, abs=tol_v1)
    # passive force is exactly zero at and below optimal length
    assert np.all(passive_force_length(np.linspace(0.3, 1.0, 50), c) == 0.0)
    # the passive curves are normalized to one F0 at strain e0 = 0.6
    assert passive_force_length(1.6, c) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("curves", list(CurveSet), ids=lambda c: c.name.lower())
def test_curve_monotonicity(curves):
    c = int(curves)
    l = np.linspace(1.0 + 1e-6, 1.8, 400)
    assert np.all(np.diff(passive_force_length(l, c)) > 0)
    v = np.linspace(-1.0, 1.0, 401)
    assert np.all(np.diff(force_velocity(v, c)) >= 0)
    assert np.all(np.diff(force_velocity(v[v > -0.95], c)) > 0)
    # active force-length rises to its peak near l~ = 1 and falls after it
    grid = np.linspace(0.5, 1.6, 2201)
    f = force_length(grid, c)
    peak = grid[np.argmax(f)]
    assert abs(peak - 1.0) < 0.02  # De Groote's peak is at 1.013
    assert np.all(np.diff(f[grid < peak - 1e-3]) > 0) and np.all(np.diff(f[grid > peak + 1e-3]) < 0)


@pytest.mark.parametrize("curves", list(CurveSet), ids=lambda c: c.name.lower())
def test_slopes_match_finite_differences(curves):
    c = int(curves)
    l = np.linspace(0.6, 1.5, 37) + 1e-3  # off the passive kink at 1
    h = 1e-6
    # central differences are accurate to O(h^2 f''') ~ 1e-11; 1e-6 leaves room for rounding / h
    np.testing.assert_allclose(force_length_slope(l, c),
                               (force_length(l + h, c) - force_length(l - h, c)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(passive_force_length_slope(l, c),
                               (passive_force_length(l + h, c) - passive_force_length(l - h, c)) / (2 * h),
                               atol=1e-6)


def test_fiber_geometry_matches_notes():
    # NOTES.md: at 97 deg the flexor is at 0.972 l_opt, at 41 deg at 1.197 (rigid tendon, r = 0.03 m)
    l97, _ = fiber_state(math.radians(97), 0.0, 0.03, math.pi / 2, 0.13, 10.0)
    l41, _ = fiber_state(math.radians(41), 0.0, 0.03, math.pi / 2, 0.13, 10.0)
    assert l97 == pytest.approx(0.972, abs=5e-4)  # NOTES gives 3 decimals
    assert l41 == pytest.approx(1.197, abs=5e-4)
    # flexing shortens the flexor: v~ = -r qd / (v_max l_opt)
    _, v = fiber_state(1.0, 2.0, 0.03, math.pi / 2, 0.13, 10.0)
    assert v == pytest.approx(-0.03 * 2.0 / 1.3, rel=1e-12)
