"""MyoSuite's tutorial loops (limbctl.peers.myosuite_tutorials): the bench's tuned copy is the same computation."""

import copy
import math

import mujoco
import numpy as np
import pytest

pytest.importorskip("myo_sim")
pytest.importorskip("qpsolvers")
pytest.importorskip("osqp")

from limbctl.experiments import myo_elbow as me  # noqa: E402
from limbctl.peers import myosuite_tutorials as mt  # noqa: E402


@pytest.fixture(scope="module")
def elbow():
    model, loop, ref = me.build(me.config())
    start = model.make_data([math.radians(97.0)])
    start.act[model.act_adr] = loop.holding_activation(start)[0]
    return model, ref, start


def _run(elbow, fn, how, n):
    model, ref, start = elbow
    m = copy.copy(model.mjmodel)
    d = mujoco.MjData(m)
    mujoco.mj_copyData(d, m, start)
    return fn(m, d, ref, n, copy=how)


@pytest.mark.parametrize("fn", [mt.inverse_dynamics_qp, mt.computed_muscle_control])
def test_mj_copydata_gives_the_tutorials_own_trajectory(elbow, fn):
    # deepcopy and mj_copyData copy the same state: the two runs agree to the last bit (exact equality)
    a = _run(elbow, fn, mt.Copy.DEEPCOPY, 8)
    b = _run(elbow, fn, mt.Copy.MJ_COPYDATA, 8)
    assert np.array_equal(a.angle, b.angle) and np.array_equal(a.ctrl, b.ctrl)
    assert np.all((b.ctrl >= 0) & (b.ctrl <= 1))  # both tutorials clip their controls to [0, 1]


def test_the_qp_loop_moves_toward_the_target(elbow):
    # 0.1 s into the 97 -> 41 deg move the reference has fallen 18 deg (to 78.9); the loop follows within
    # 3 deg (measured 0.86 deg ahead of it: the one-step inverse dynamics overshoots the step's velocity)
    model, ref, _ = elbow
    run = _run(elbow, mt.inverse_dynamics_qp, mt.Copy.MJ_COPYDATA, 50)
    q_ref = np.degrees(np.asarray(ref(np.arange(51) * model.timestep)[0]).reshape(-1))
    assert q_ref[-1] < 90.0
    assert np.degrees(run.angle[-1, 0]) == pytest.approx(q_ref[-1], abs=3.0)
