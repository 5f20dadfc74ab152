"""The public API (README, *Embedding the law*): the five names, ``MuscleLoop.control`` in a caller's own
``mj_step`` loop on the caller's own ``MjModel``/``MjData``, and the README's example run as written."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

import limbctl
from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.reference.targets import ReferenceMode, make_reference

README = Path(__file__).resolve().parents[1] / "README.md"
PUBLIC = ("MuscleLoop", "LawParams", "LoopState", "MuJoCoModel", "HillPairs")


def test_public_names_import_from_the_package():
    from limbctl import HillPairs, LawParams, LoopState, MuJoCoModel, MuscleLoop  # noqa: F401
    from limbctl.loop.muscle_loop import MuscleLoop as Inner

    assert MuscleLoop is Inner
    assert set(PUBLIC) <= set(limbctl.__all__) and set(PUBLIC) <= set(dir(limbctl))
    with pytest.raises(AttributeError):
        limbctl.NotAName  # noqa: B018


def test_import_limbctl_stays_light():
    """``import limbctl`` does not load the law (Numba, MuJoCo): the five names are imported on first use."""
    heavy = ("numba", "mujoco", "limbctl.control.law", "limbctl.loop.muscle_loop")
    code = f"import sys, limbctl; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


METHODS = {"MuscleLoop": ("start", "control", "advance", "run", "reference_rows", "reference_table",
                          "holding_activation", "set_stiffness", "set_cocontraction"),
           "MuJoCoModel": ("from_mjmodel", "make_data", "set_pose", "joint", "muscle"),
           "LawParams": (), "LoopState": (), "HillPairs": ()}
"""The methods README's *What is public* names, per public class."""


def test_public_methods_documented():
    """Each public class and each method README names has a docstring; control's gives its shapes."""
    for name, methods in METHODS.items():
        cls = getattr(limbctl, name)
        assert cls.__doc__, name
        for meth in methods:
            assert getattr(cls, meth).__doc__, f"{name}.{meth}"
    doc = limbctl.MuscleLoop.control.__doc__
    for part in ("Parameters", "Returns", "reference_row : array ``(3, n_c)``", "ndarray ``(nu,)``"):
        assert part in doc


@pytest.fixture(scope="module")
def elbow_mj():
    pytest.importorskip("myo_sim")
    from limbctl.plants.mujoco_model import load_mjmodel

    return load_mjmodel("myo:elbow_1dof6muscles")


@pytest.fixture(scope="module")
def move():
    return make_reference(ReferenceMode.SMOOTH, [math.radians(97)], [math.radians(41)], 20.0)


def _own_loop(loop, m, d, ref):
    """A user's loop: ``control`` then their own ``mj_step``s; the state at each period's start and the excitations."""
    state = loop.start(d=d)
    q, e = [], []
    for row in ref:
        q.append(d.qpos[0])
        ctrl = loop.control(state, row)
        d.ctrl[:] = ctrl
        e.append(ctrl)
        for _ in range(loop.n_sub):
            mujoco.mj_step(m, d)
    return state, np.array(q), np.array(e)


@pytest.mark.parametrize("dt", [0.002, 0.004])
def test_own_mj_step_loop_reproduces_run(elbow_mj, move, dt):
    """``control`` in the caller's ``mj_step`` loop on MyoSuite's elbow gives ``MuscleLoop.run``'s trajectory
    bit for bit: the same arithmetic (``mj_step`` is ``mj_step1`` then ``mj_step2``, and ``control``'s own
    ``mj_step1`` repeats the one the loop's kernel ran at the period's end on the same state)."""
    from limbctl import LawParams, MuJoCoModel, MuscleLoop

    loop = MuscleLoop(MuJoCoModel.from_mjmodel(elbow_mj), LawParams(dt=dt))
    N = int(round(0.6 / dt))
    res = loop.run(move, N * dt)
    d0 = loop.model.make_data(res.position[0])
    d0.act[loop.model.act_adr] = loop.holding_activation(d0)[0]  # run's start: rest, holding activations
    d = mujoco.MjData(elbow_mj)
    mujoco.mj_copyData(d, elbow_mj, d0)
    ref = loop.reference_table(move, N)
    state, q, e = _own_loop(loop, elbow_mj, d, ref[:N])
    # bitwise: the same floating-point operations in the same order
    np.testing.assert_array_equal(q, res.position[:N, 0])
    np.testing.assert_array_equal(e, res.excitation[:N])
    assert d.qpos[0] == res.position[N, 0]
    assert state.period_index == N and abs(d.time - N * dt) < 1e-12  # time: N * n_sub sums of the timestep
    assert abs(math.degrees(d.qpos[0]) - 41.0) < 0.5  # the move is done (run's own bar in the bench)


def test_the_callers_model_is_the_one_used(elbow_mj):
    """No copy: the loop runs the caller's ``MjModel`` and ``MjData``; a change to the caller's gravity
    after the loop is built changes the excitations (the law's bias forces come from MuJoCo each period)."""
    from limbctl import MuJoCoModel, MuscleLoop

    from limbctl.plants.mujoco_model import load_mjmodel

    m = load_mjmodel("myo:elbow_1dof6muscles")  # its own, since its gravity is changed
    loop = MuscleLoop(MuJoCoModel.from_mjmodel(m))
    assert loop.model.mjmodel is m
    row = np.array([[math.radians(90)], [0.0], [0.0]])

    def first_excitations():
        d = mujoco.MjData(m)
        loop.model.set_pose(d, [math.radians(90)])
        state = loop.start(d=d)
        assert state.data is d
        e = loop.control(state, row)
        np.testing.assert_array_equal(d.ctrl, e)  # written to the caller's data
        return e

    e_g = first_excitations()
    m.opt.gravity[:] = 0.0
    e_0 = first_excitations()
    # the elbow at 90 deg held against gravity needs its flexors; without gravity much less
    assert np.abs(e_g - e_0).max() > 1e-3


def test_control_refuses_bad_rows_and_states(elbow_mj):
    from limbctl import HillPairs, MuJoCoModel, MuscleLoop  # noqa: F401

    loop = MuscleLoop(MuJoCoModel.from_mjmodel(elbow_mj))
    state = loop.start(q0=[1.0])
    with pytest.raises(LimbctlError, match=r"reference_row must have shape \(3, 1\)"):
        loop.control(state, np.zeros(3))
    with pytest.raises(LimbctlError, match="reference_row must be finite"):
        loop.control(state, [[np.nan], [0.0], [0.0]])
    with pytest.raises(LimbctlError, match="reference for joint r_elbow_flex must stay within"):
        loop.control(state, [[10.0], [0.0], [0.0]])
    state.stiffness[0] = -1.0
    with pytest.raises(LimbctlError, match="stiffness for joint r_elbow_flex must be >= 0"):
        loop.control(state, [[1.0], [0.0], [0.0]])
    state.stiffness[0] = 0.0
    assert state.period_index == 0 and np.all(state.integral == 0.0)  # refused: nothing advanced
    loop.control(state, [[1.0], [0.0], [0.0]])  # a list is taken too
    assert state.period_index == 1
    state.data.qvel[0] = np.inf
    with pytest.raises(SimulationDiverged, match=r"state diverged at t=0.002 s \(the state is not finite"):
        loop.control(state, [[1.0], [0.0], [0.0]])
    assert state.diverged
    with pytest.raises(LimbctlError, match="state has diverged"):
        loop.control(state, [[1.0], [0.0], [0.0]])


def test_hill_pairs_refused_by_control():
    """Hill pairs' forces and activations are limbctl's own (not MuJoCo's): ``control`` says to use ``advance``."""
    from limbctl import LawParams, MuscleLoop
    from limbctl.experiments import avatar_motion as am
    from limbctl.models import avatar
    from limbctl.plants.skeleton import SkeletonPlant

    params = avatar.AvatarParams()
    plant = SkeletonPlant(avatar.build_model(params), am.muscle_pairs(params), timestep=1e-3)
    loop = MuscleLoop(plant.pairs_model(), LawParams(dt=1e-3))
    state = loop.start()
    with pytest.raises(LimbctlError, match="Hill pairs are stepped by limbctl.*MuscleLoop.advance"):
        loop.control(state, np.zeros((3, loop.model.n_c)))


def _readme_example() -> str:
    text = README.read_text()
    sec = text.split("### Embedding the law", 1)[1]
    return re.search(r"```python\n(.*?)```", sec, re.S).group(1)


def test_readme_example_runs():
    """The README's *Embedding the law* example, as written (at most 10 lines): it holds the shipped
    muscle pair's elbow at 0.5 rad, from 0."""
    code = _readme_example()
    assert len(code.strip().splitlines()) <= 10
    ns: dict = {}
    exec(compile(code, str(README), "exec"), ns)
    state, d = ns["state"], ns["d"]
    assert state.period_index == 500
    # 1 s at omega_n = 20 from 0.5 rad away: the error decays as (1 + w t + (w t)^2 / 2) e^{-w t} ~ 4e-7
    assert abs(d.qpos[0] - 0.5) < 1e-3
