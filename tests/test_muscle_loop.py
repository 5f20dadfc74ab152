"""Stateful stepping of the core loop: ``MuscleLoop.start`` / ``advance`` in chunks, pushes, observers."""

from __future__ import annotations

import math
import re

import mujoco
import numpy as np
import pytest

pytest.importorskip("myo_sim")

from limbctl.control.controller import PIDGains  # noqa: E402
from limbctl.loop.muscle_loop import ControlPeriod, LawParams, MuscleLoop  # noqa: E402
from limbctl.loop.record import LoopResult  # noqa: E402
from limbctl.errors import LimbctlError, SimulationDiverged  # noqa: E402
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel  # noqa: E402
from limbctl.reference.targets import ReferenceMode, make_reference  # noqa: E402

FIELDS = ("time", "position", "qd", "q_ref", "qd_ref", "qdd_ref", "excitation", "activation", "force", "status",
          "residual")


@pytest.fixture(scope="module")
def elbow():
    return MuJoCoModel.from_mjmodel(load_mjmodel("myo:elbow_1dof6muscles"))


@pytest.fixture(scope="module")
def move():
    return make_reference(ReferenceMode.SMOOTH, [math.radians(97)], [math.radians(41)], 20.0)


def _chunked(loop, ref_table, sizes, compiled=True, **kw):
    state = loop.start(q0=ref_table[0, 0])
    chunks, k = [], 0
    for n in sizes:
        chunks.append(loop.advance(state, ref_table[k:k + n], compiled=compiled, **kw))
        k += n
    return state, LoopResult.concatenate(chunks)


def test_chunks_reproduce_run(elbow, move):
    """``run`` is ``start`` + one ``advance``: chunks of any sizes give the same records and state."""
    loop = MuscleLoop(elbow, LawParams())
    N = 150
    whole = loop.run(move, N * loop.dt)
    table = loop.reference_table(move, N)
    state, joined = _chunked(loop, table, [1, 7, 50, 42, 51])  # 151 rows: the end instant is the last chunk's
    for f in FIELDS:
        # the same compiled period function on the same state, with the PID integral and the allocation's
        # warm start carried in the state: to the bit
        np.testing.assert_array_equal(getattr(joined, f), getattr(whole, f), err_msg=f)
    assert state.period_index == N + 1 and state.time == pytest.approx((N + 1) * loop.dt, rel=1e-12)  # s; rounding of k dt


def test_push_deflects_then_the_law_recovers(elbow, move):
    """A 0.1 s, 20 N sideways-free push on the forearm (MuJoCo ``xfrc_applied``) moves the elbow off the
    reference by more than a degree; the law brings it back within 0.5 deg within 0.4 s. The compiled and
    Python-stepped paths see the same push; a callable of the period index equals the array."""
    m = elbow.mjmodel
    loop = MuscleLoop(elbow, LawParams())
    N = 500
    table = loop.reference_table(move, N - 1)
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "r_ulna_radius_hand")
    xfrc = np.zeros((N, m.nbody, 6))
    k_on, k_off = 150, 200  # 0.30 .. 0.40 s
    xfrc[k_on:k_off, body, 2] = -20.0  # N, downwards: gravity's direction, so it extends/flexes the elbow
    _, free = _chunked(loop, table, [N])
    _, pushed = _chunked(loop, table, [100, 250, 150], xfrc=lambda k: xfrc[k])
    _, pushed_py = _chunked(loop, table, [N], compiled=False, xfrc=xfrc)
    dev = np.degrees(np.abs(pushed.position - free.position)[:, 0])
    assert dev[:k_on].max() < 1e-12  # deg; nothing before the push: same arithmetic
    assert dev[k_on:k_off + 20].max() > 1.0  # deg: the push is felt (about 20 N on a 1.5 kg forearm)
    err = np.degrees(np.abs(pushed.position - pushed.q_ref)[:, 0])
    assert err[k_off + 200:].max() < 0.5  # deg: recovered within 0.4 s (closed-loop poles at -20 rad/s)
    for f in ("position", "qd", "activation"):
        # compiled vs Python: the same kernel compiled inlined and alone, equal to rounding (see test_law)
        np.testing.assert_allclose(pushed.__getattribute__(f), pushed_py.__getattribute__(f), rtol=1e-9, atol=1e-11)


def test_observers_get_every_period_once(elbow, move):
    loop = MuscleLoop(elbow, LawParams())
    table = loop.reference_table(move, 59)
    seen, per = [], []

    class PerPeriod:
        per_period = True

        def __call__(self, chunk, state):
            per.append(float(chunk.time[0]))

    state = loop.start(q0=table[0, 0])
    out = [loop.advance(state, table[i:i + 20], observers=(lambda c, s: seen.append(c), PerPeriod()))
           for i in (0, 20, 40)]
    assert len(seen) == 3 and all(a is b for a, b in zip(seen, out))
    assert np.allclose(per, np.arange(60) * loop.dt, rtol=0, atol=1e-12)  # s: one call per period, in order


def test_divergence_marks_the_state(elbow, move):
    loop = MuscleLoop(elbow, LawParams())
    table = loop.reference_table(move, 30)
    got = []
    state = loop.start(q0=table[0, 0])
    loop.advance(state, table[:10])
    state.data.qvel[:] = np.nan
    mujoco.mj_step1(elbow.mjmodel, state.data)
    with pytest.raises(SimulationDiverged, match=r"t=0.022 s.*fastest: \w+ nan deg"):
        loop.advance(state, table[10:20], observers=(lambda c, s: got.append(c),))
    assert state.diverged and len(got) == 1 and len(got[0]) == 1  # the period in which it went bad
    with pytest.raises(LimbctlError, match="diverged"):
        loop.advance(state, table[20:30])


def test_bad_rows_refused_in_one_line(elbow, move):
    loop = MuscleLoop(elbow, LawParams())
    state = loop.start(q0=[math.radians(97)])
    table = loop.reference_table(move, 9)
    with pytest.raises(LimbctlError, match=r"ref must have shape \(n, 3, 1\)"):
        loop.advance(state, table[:, :2])
    with pytest.raises(LimbctlError, match=r"xfrc must have shape"):
        loop.advance(state, table, xfrc=np.zeros((3, 2, 6)))
    assert state.period_index == 0  # refused before any step


# --- one owner of time: the loop validates dt once, derives the substeps once, checks stability ---

def test_the_loop_refuses_a_period_it_cannot_be_stable_at(elbow):
    """MuJoCo steps MyoSuite's elbow once per period (dt = its 2 ms timestep) with the muscles' force
    at the step's start: a whole period of delay, stable only for ``wn dt < 0.2536`` whatever the
    activation time constants (limbctl.stability; the avatar's bound). The old loop ran any gains."""
    assert MuscleLoop(elbow, LawParams(omega_n=126.0)).period.radius < 1.0  # wn dt = 0.252: inside
    with pytest.raises(LimbctlError) as info:
        MuscleLoop(elbow, LawParams(omega_n=128.0))  # wn dt = 0.256: outside
    msg = str(info.value)
    assert "\n" not in msg
    assert re.search(r"wn\*dt = 0\.256, but the discrete loop is stable only for wn\*dt < 0\.2536 here "
                     r"\(largest pole modulus 1\.0\d* >= 1\); use --dt < 0\.00198\d* s or --wn < 126\.8\d* rad/s",
                     msg), msg
    # explicit gains (a PD here, not critically damped): the bound is on dt alone
    with pytest.raises(LimbctlError, match=r"--ki 0: the discrete loop is unstable \(largest pole modulus "
                                           r"[\d.]+ >= 1\); these gains need --dt < [\d.e-]+ s"):
        MuscleLoop(elbow, LawParams(dt=0.02, pid=PIDGains(kp=3e4, kd=300.0, ki=0.0)))


def test_a_period_made_once_is_taken_not_derived_again(elbow):
    params = LawParams(dt=0.004)
    period = ControlPeriod.of(elbow, params)
    assert (period.dt, period.n_sub, period.timestep) == (0.004, 2, 0.002)
    loop = MuscleLoop(elbow, params, period)
    assert loop.period is period and (loop.dt, loop.n_sub) == (0.004, 2)
    with pytest.raises(LimbctlError, match=r"period must be ControlPeriod.of\(model, params\) for dt = 0.002 s"):
        MuscleLoop(elbow, LawParams(), period)  # made for another dt
    with pytest.raises(LimbctlError, match=r"dt must be a whole multiple \(>= 1\) of the model timestep 0.002 s"):
        ControlPeriod.of(elbow, LawParams(dt=0.003))


# --- model apart from state (issue 18, item 3) ------------------------------------------------------

def test_state_holds_no_dt_and_a_loop_of_another_period_refuses_it(elbow, move):
    """The state keeps the period index and the loop's ``ControlPeriod`` (not a ``dt`` of its own); a loop
    of another period refuses it in one line before stepping, one of the same period takes it."""
    import dataclasses

    from limbctl.loop.muscle_loop import LoopState

    assert "dt" not in {f.name for f in dataclasses.fields(LoopState)}
    loop = MuscleLoop(elbow, LawParams())
    state = loop.start(q0=[math.radians(97)])
    assert state.period is loop.period
    ref = loop.reference_table(move, 9)[:10]
    slow = MuscleLoop(elbow, LawParams(dt=0.004))
    with pytest.raises(LimbctlError, match=r"^state was started for a control period dt = 0.002 s \(1 timesteps\), "
                                           r"this loop's is dt = 0.004 s \(2\); start the state with this loop$"):
        slow.advance(state, ref)
    with pytest.raises(LimbctlError, match="control period dt = 0.002 s"):
        slow.control(state, ref[0])
    assert state.period_index == 0  # refused before any step
    other = MuscleLoop(elbow, LawParams(omega_n=15.0))  # another loop, the same period: taken
    other.advance(state, ref)
    assert state.period_index == 10 and state.time == pytest.approx(10 * loop.dt, rel=1e-12)  # s; rounding of k dt


def test_no_scratch_array_lives_on_the_loop_class():
    """Kernel scratch is the loop's or the state's: no ndarray shared by every loop as a class attribute."""
    shared = [k for k, v in vars(MuscleLoop).items() if isinstance(v, np.ndarray)]
    assert shared == []


def test_set_stiffness_validates_once_and_writes_in_place(elbow):
    loop = MuscleLoop(elbow, LawParams())
    state = loop.start(q0=[math.radians(97)])
    kt = state.stiffness
    loop.set_stiffness(state, 30.0)
    assert state.stiffness is kt and kt.tolist() == [30.0]  # in place: control's checked arrays stay valid
    name = elbow.controlled_names[0]
    loop.set_stiffness(state, [12.5], dofs=[name])
    assert kt.tolist() == [12.5]
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(LimbctlError, match=rf"^stiffness for joint {name} must be finite and within \[0, inf\) N m/rad, "
                                               rf"got {re.escape(repr(bad))}$"):
            loop.set_stiffness(state, bad)
        assert kt.tolist() == [12.5]  # nothing written
    with pytest.raises(LimbctlError, match="unknown controlled DOF 'nope'"):
        loop.set_stiffness(state, 1.0, dofs=["nope"])
    with pytest.raises(LimbctlError, match="one value per DOF"):
        loop.set_stiffness(state, [1.0, 2.0])
    with pytest.raises(LimbctlError, match="MuJoCo's muscles take a target stiffness instead"):
        loop.set_cocontraction(state, 0.1)


def test_holding_activation_status_is_an_enum(elbow):
    from limbctl.control.law import PeriodStatus

    loop = MuscleLoop(elbow, LawParams())
    _, status = loop.holding_activation(elbow.make_data([math.radians(97)]))
    assert status is PeriodStatus.EXACT


def test_two_states_on_one_loop_advance_as_each_alone(elbow, move):
    """The loop holds no state of a run: two states advanced in turn on one loop (one with a stiffness
    target) give, bit for bit, what each gives alone."""
    loop = MuscleLoop(elbow, LawParams())
    ref = loop.reference_table(move, 39)[:40]

    def alone(kt):
        lp = MuscleLoop(elbow, LawParams())
        st = lp.start(q0=ref[0, 0])
        lp.set_stiffness(st, kt)
        return LoopResult.concatenate([lp.advance(st, ref[:20]), lp.advance(st, ref[20:])])

    s1, s2 = loop.start(q0=ref[0, 0]), loop.start(q0=ref[0, 0])
    loop.set_stiffness(s2, 25.0)
    parts = {1: [], 2: []}
    for a, b in ((0, 20), (20, 40)):
        parts[1].append(loop.advance(s1, ref[a:b]))
        parts[2].append(loop.advance(s2, ref[a:b]))
    for i, kt in ((1, 0.0), (2, 25.0)):
        want, got = alone(kt), LoopResult.concatenate(parts[i])
        for f in ("position", "qd", "excitation", "activation", "force", "residual"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f"state {i}: {f}")
