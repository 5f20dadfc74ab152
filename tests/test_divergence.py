"""The divergence check, the one place (:mod:`limbctl.plants.divergence`): each kind against states built to
fail it, and the one Python function that turns its result into the error."""

import math

import mujoco
import numpy as np
import pytest

from limbctl.errors import SimulationDiverged
from limbctl.plants.divergence import (
    DIV_ENTRY,
    DIV_MJ_QACC,
    DIV_MJ_QVEL,
    DIV_NONFINITE,
    DIV_OK,
    DIV_RANGE,
    DIV_SPEED,
    NO_INDEX,
    NO_RANGE,
    NO_STATE,
    NO_VALUES,
    NO_WARNINGS,
    Q_BEYOND_RANGE,
    QD_MAX,
    divergence_error,
    state_divergence,
)

MJ_MAXVAL = 1e10
"""MuJoCo's mjMAXVAL, the law's entry bound."""


def _joints(q, qd, warn=NO_WARNINGS, lastinfo=NO_WARNINGS, warn0=NO_WARNINGS):
    n = len(q)
    return state_divergence(NO_VALUES, math.inf, np.array(q, float), np.array(qd, float), np.arange(n),
                            np.arange(n), QD_MAX, np.tile([-1.0, 1.0], (n, 1)), Q_BEYOND_RANGE, warn, lastinfo, warn0)


def _entries(values, bound):
    return state_divergence(values, bound, NO_STATE, NO_STATE, NO_INDEX, NO_INDEX, 0.0, NO_RANGE, 0.0, NO_WARNINGS,
                            NO_WARNINGS, NO_WARNINGS)


def test_the_joint_kinds_find_the_first_cause():
    # the single pass over the joints for the usual sound state must leave the causes as a per-joint scan
    # finds them: NaN or inf (even where a bound test alone would pass), speed, range
    z = [0.0] * 4
    beyond = 1.0 + Q_BEYOND_RANGE
    assert _joints(z, z) == (DIV_OK, -1)
    assert _joints([0, 0.5, beyond - 1e-9, -beyond + 1e-9], [0, QD_MAX, -QD_MAX, 0]) == (DIV_OK, -1)  # on the bounds
    assert _joints([0, math.nan, 0, 0], z) == (DIV_NONFINITE, 1)
    assert _joints(z, [0, 0, -math.inf, 0]) == (DIV_NONFINITE, 2)
    assert _joints([0, 0, math.inf, 0], z) == (DIV_NONFINITE, 2)
    assert _joints(z, [0, 0, 0, QD_MAX * 1.001]) == (DIV_SPEED, 3)
    assert _joints([0, beyond + 1e-6, 0, 0], [0, 0, QD_MAX * 2, 0]) == (DIV_RANGE, 1)  # the first joint's cause
    assert _joints([0, 0, 0, -beyond - 1e-6], z) == (DIV_RANGE, 3)


def test_mujocos_warning_counters_come_first_and_only_when_given():
    warn0 = np.zeros(8, np.int32)
    warn, lastinfo = warn0.copy(), np.zeros(8, np.int32)
    warn[int(mujoco.mjtWarning.mjWARN_BADQACC)] = 1
    lastinfo[int(mujoco.mjtWarning.mjWARN_BADQACC)] = 5
    assert _joints([0.0], [math.nan], warn, lastinfo, warn0) == (DIV_MJ_QACC, 5)  # before the joint's NaN
    assert _joints([0.0], [0.0]) == (DIV_OK, -1)  # not given: not read
    warn[int(mujoco.mjtWarning.mjWARN_BADQVEL)] = 2
    assert _joints([0.0], [0.0], warn, lastinfo, warn0)[0] == DIV_MJ_QVEL  # qpos, qvel, qacc in MuJoCo's order


def test_the_entry_kind_bounds_arrays_and_numbers_laid_end_to_end():
    a, b, c = np.zeros(3), np.zeros(2), np.zeros(0)
    assert _entries((a, b, c), MJ_MAXVAL) == (DIV_OK, -1)
    b[1] = -MJ_MAXVAL  # |x| < bound: the bound itself is out, as MuJoCo's mj_checkPos has it
    assert _entries((a, b, c), MJ_MAXVAL) == (DIV_ENTRY, 4)
    assert _entries((a, b, c), math.inf) == (DIV_OK, -1)  # inf bound: finite only
    a[2] = math.nan
    assert _entries((a, b, c), math.inf) == (DIV_ENTRY, 2)
    assert _entries((0.5, -math.inf), math.inf) == (DIV_ENTRY, 1)  # numbers (the elbow's q, qd)
    assert _entries((0.5, 1e300), math.inf) == (DIV_OK, -1)


def test_the_error_names_the_time_the_cause_and_the_state():
    values = (np.array([0.1, 0.2]), np.array([0.0, math.inf]))
    cause, index = _entries(values, MJ_MAXVAL)
    exc = divergence_error(cause, index, 0.25, 0.24, ("a", "b"), [5.7, 11.5], [0.0, 1.0], values=values,
                           labels=("qpos", "qvel"), bound=MJ_MAXVAL, activation=np.zeros(2))
    assert isinstance(exc, SimulationDiverged)
    assert str(exc).startswith("state diverged at t=0.25 s (the state is not finite: qvel[1] = inf); "
                               "state at t=0.24 s, fastest: b 11.5 deg 1 deg/s")
    assert exc.state["t_s"] == 0.24 and "activation" in exc.state
    values = (np.array([2e10]),)
    exc = divergence_error(*_entries(values, MJ_MAXVAL), 1.0, 1.0, ("a",), [0.0], [0.0], values=values,
                           labels=("qpos",), bound=MJ_MAXVAL)
    assert "(the state passed the bound 1e+10: qpos = 2e+10)" in str(exc)


def test_a_hill_pair_joint_diverging_is_named():
    class Joints:
        joint_names = ("shoulder", "elbow")
        qadr = dadr = np.arange(2)
        joint_range = np.array([[-1.0, 1.0], [0.0, 2.0]])

    qpos, qvel = np.zeros(2), np.array([0.0, 2 * QD_MAX])
    cause, index = _joints(qpos, qvel)
    with pytest.raises(SimulationDiverged, match=r"t=0.1 s \(elbow turns at 1\.146e\+05 deg/s, beyond the bound "
                                                 r"5\.73e\+04 deg/s\)"):
        raise divergence_error(cause, index, 0.1, 0.09, Joints.joint_names, [0, 0], [0, 0], joints=Joints,
                               qpos=qpos, qvel=qvel)
