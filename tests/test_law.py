"""The law's period kernels (:mod:`limbctl.control.law`) on MuJoCo's muscles: tracking, the compiled
segment against the Python-stepped period, divergence, and the stiffness targets' allocation
(issue 11: stiffness targets in the torque's null space).

The stiffness oracle is MuJoCo itself: the muscles' joint torque ``qfrc_actuator`` at frozen activations,
differenced over a small pose change (``K = -d tau / d q``, Hogan 1985), and, for an out-of-reach
target, the largest stiffness any activations in the box give with the holding torque (SciPy's
``linprog``).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

pytest.importorskip("myo_sim")

from limbctl.loop.muscle_loop import LawParams, MuscleLoop, Weights  # noqa: E402
from limbctl.control.law import ST_EXACT  # noqa: E402
from limbctl.errors import LimbctlError, SimulationDiverged  # noqa: E402
from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel  # noqa: E402
from limbctl.plants.mujoco_terms import evaluate  # noqa: E402
from limbctl.reference.targets import ReferenceMode, make_reference  # noqa: E402

POSE = math.radians(100.0)
"""Held elbow angle: here MyoSuite's muscles stiffen the joint with co-activation (from ~15 to ~73
N m/rad with the holding torque); below ~75 deg most of them soften it (the descending limb and the
moment arms' change)."""


@pytest.fixture(scope="module")
def elbow():
    return MuJoCoModel.from_mjmodel(load_mjmodel("myo:elbow_1dof6muscles"))


def measured_stiffness(model: MuJoCoModel, d: mujoco.MjData, delta: float = 1e-4) -> float:
    """``-d tau/d q`` of MuJoCo's muscle torque on the elbow at the activations of ``d``, frozen
    (``actearly`` is off in this model: the force uses ``act`` as it is), central difference over
    ``+-delta`` rad (truncation ~1e-8 relative on this smooth stretch of the wrapping paths)."""
    m = model.mjmodel
    assert not m.actuator_actearly.any()
    d2 = mujoco.MjData(m)
    tau = []
    for s in (1.0, -1.0):
        mujoco.mj_copyData(d2, m, d)
        d2.qpos[model.controlled_qpos[0]] += s * delta
        mujoco.mj_forward(m, d2)
        tau.append(d2.qfrc_actuator[model.controlled[0]])
    return -(tau[0] - tau[1]) / (2 * delta)


def hold(loop: MuscleLoop, target: float, n: int = 150, compiled: bool = True):
    st = loop.start(q0=[POSE])
    st.stiffness[:] = target
    ref = loop.reference_rows(np.full((n, 1), POSE), np.zeros((n, 1)), np.zeros((n, 1)))
    return st, loop.advance(st, ref, compiled=compiled)


@pytest.mark.parametrize("target", [20.0, 40.0])
def test_held_elbow_has_the_target_stiffness(elbow, target):
    loop = MuscleLoop(elbow, LawParams())
    off, _ = hold(loop, 0.0)
    k_off = measured_stiffness(elbow, off.data)
    assert abs(k_off - target) > 3.0  # without the target the holding muscles give another stiffness
    st, res = hold(loop, target)
    # MuJoCo's own torque response at the reached activations: the target, to 1e-5 relative (the law
    # meets it to ~1e-5 N m/rad at the period's start pose; the pose moves by < 1e-9 rad)
    np.testing.assert_allclose(measured_stiffness(elbow, st.data), target, rtol=1e-5)
    assert not res.stiffness_unreachable[-100:].any()
    # the torque equality still holds every period, to the solver's tolerance (1e-10 of a ~100 N m scale)
    assert np.all(res.status == ST_EXACT)
    np.testing.assert_allclose(res.residual, 0.0, atol=1e-7)
    np.testing.assert_allclose(res.position, POSE, atol=1e-9)
    assert st.data.act.sum() > off.data.act.sum() + 0.1  # reached by co-activation


def test_out_of_reach_target_is_flagged_and_approached(elbow):
    """A target above the most the box allows ends at that most (linear program over the activations
    with the holding torque), flagged unreachable, the torque still met."""
    from scipy.optimize import linprog

    loop = MuscleLoop(elbow, LawParams())
    st, res = hold(loop, 100.0, n=250)
    assert res.stiffness_unreachable[-1].all()
    assert np.all(res.status == ST_EXACT)
    np.testing.assert_allclose(res.residual, 0.0, atol=1e-7)
    d = elbow.make_data([POSE])
    T = evaluate(elbow, d, [0.0])
    A, b = T.moment_arm * T.gain, T.tau - T.moment_arm @ T.passive
    # the stiffness per activation and the passive one, from MuJoCo's torques at unit activations
    k_a = np.empty(elbow.nu)
    for j in range(elbow.nu):
        d.act[:] = 0.0
        k_p = measured_stiffness(elbow, d)
        d.act[j] = 1.0
        k_a[j] = measured_stiffness(elbow, d) - k_p
    d.act[:] = 0.0
    best = linprog(-k_a, A_eq=A, b_eq=b, bounds=list(zip(elbow.e_lo, elbow.e_hi)), method="highs")
    assert best.status == 0
    k_max = k_p - best.fun
    # the law climbs to the box's edge in ~0.3 s (activation time constants); 1e-3: the edge is a vertex
    # where the last muscles approach their bounds geometrically
    np.testing.assert_allclose(measured_stiffness(elbow, st.data), k_max, rtol=1e-3)


def test_compiled_equals_python_with_stiffness(elbow):
    loop = MuscleLoop(elbow, LawParams())
    a = hold(loop, 30.0, n=40, compiled=True)[1]
    b = hold(loop, 30.0, n=40, compiled=False)[1]
    np.testing.assert_allclose(a.activation, b.activation, rtol=0, atol=1e-13)
    np.testing.assert_array_equal(a.stiffness_unreachable, b.stiffness_unreachable)


def test_bad_stiffness_is_refused(elbow):
    loop = MuscleLoop(elbow, LawParams())
    st = loop.start(q0=[POSE])
    st.stiffness[:] = -1.0
    ref = loop.reference_rows(np.full((2, 1), POSE), np.zeros((2, 1)), np.zeros((2, 1)))
    with pytest.raises(LimbctlError, match=r"stiffness for joint r_elbow_flex must be >= 0 N m/rad"):
        loop.advance(st, ref)


def test_arm_target_keeps_the_torque_and_the_tracking():
    """MyoSuite's arm (38 DOFs, 63 muscles) along the shipped reach with a 5 N m/rad target on the
    elbow alone: the torque keeps priority. Every period's torque equality holds (status exact,
    residual at the solver's tolerance, < 1e-6 N m) and every controlled DOF tracks as without the
    target (RMS within 0.05 deg of it, the issue's 2 deg bound far off). Here the elbow's stiffness
    is bought by the forearm's muscles, which also move the wrist: spent greedily (one problem, as
    before) they co-contracted the wrist until its torque left the box (445 of 601 periods
    infeasible over 1.2 s, the wrist 19-21 deg off; this test runs 0.6 s); they now stay at the torque's own allocation, and the
    target is met where the elbow's own muscles reach it, flagged where not. Targets on all seven
    DOFs likewise (before: 492 of 501 periods infeasible over 1 s, errors to 36 deg)."""
    from limbctl.experiments import myo_arm

    cfg = myo_arm.config(duration=0.6)
    runs = {}
    for target in (0.0, 5.0, "all"):
        model, loop, ref, d = myo_arm.build(cfg)
        table = loop.reference_table(ref, int(round(cfg.duration / cfg.dt)))
        st = loop.start(d=d)
        if target == "all":  # every controlled DOF targeted: the wrist's own muscles may co-contract
            st.stiffness[:] = 5.0
        else:
            st.stiffness[model.controlled_names.index("elbow_flexion_r")] = target
        runs[target] = loop.advance(st, table)
    assert np.all(runs["all"].status == ST_EXACT)
    assert np.abs(runs["all"].residual).max() < 1e-6
    res = runs[5.0]
    assert np.all(res.status == ST_EXACT)
    assert np.abs(res.residual).max() < 1e-6
    rms = {t: np.degrees(np.sqrt(np.mean((r.position - r.q_ref) ** 2, axis=0))) for t, r in runs.items()}
    assert np.all(rms[5.0] < rms[0.0] + 0.05), (rms[5.0], rms[0.0])
    assert np.all(rms["all"] < rms[0.0] + 0.05), (rms["all"], rms[0.0])
    assert np.all(rms[5.0] < 2.0)
    # the target acts: met (unflagged) over part of the reach, and only the elbow is ever flagged
    elbow = model.controlled_names.index("elbow_flexion_r")
    assert (~res.stiffness_unreachable[:, elbow]).sum() > 50
    assert not np.delete(res.stiffness_unreachable, elbow, axis=1).any()


# --- the law's period on MuJoCo's muscles: tracking, the compiled segment, divergence ---

def _elbow_run(elbow, compiled=True, duration=1.0):
    loop = MuscleLoop(elbow, LawParams(omega_n=20.0, dt=0.002, weights=Weights.UNIFORM))
    ref = make_reference(ReferenceMode.SMOOTH, [math.radians(97)], [math.radians(41)], 20.0)
    return loop.run(ref, duration, compiled=compiled)


def test_myosuite_elbow_extension_97_to_41(elbow):
    """Issue 11's task: 97 deg -> 41 deg on MyoSuite's elbow (flexion +), six muscles."""
    res = _elbow_run(elbow)
    q = np.degrees(res.position[:, 0])
    assert np.all(np.isfinite(res.position)) and np.all(np.isfinite(res.excitation))
    assert abs(q[-1] - 41.0) <= 0.5  # the bound
    assert 41.0 - q.min() <= 1.0  # overshoot below the target (an extension)
    assert res.excitation.shape == res.activation.shape == res.force.shape == (501, 6)
    assert np.all(res.status == ST_EXACT)  # every period's torque was met in the box
    assert np.all((res.excitation >= 0.001) & (res.excitation <= 1.0))  # MyoSuite's ctrlrange
    # tracking: the muscles follow the plan within 0.2 deg (one period of delay without actearly)
    assert np.degrees(np.abs(res.position - res.q_ref)).max() < 0.2
    # gravity extends the hanging forearm: the flexors brake and hold, the triceps stay near ctrlrange's floor
    assert res.activation[:, 3:].max() > 0.05 and res.activation[-1, :3].max() < 0.01


def test_compiled_equals_python_path(elbow):
    a = _elbow_run(elbow, compiled=True, duration=0.2)
    b = _elbow_run(elbow, compiled=False, duration=0.2)
    # the same kernel and the same MuJoCo C functions in the same order; the kernel is compiled once
    # inlined into the loop and once alone, and LLVM may round a few operations differently there
    # (1e-15 seen): equal to rounding, and a closed stable loop keeps it there
    for k in ("position", "qd", "excitation", "activation", "force"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.residual, b.residual, rtol=0, atol=1e-9)  # N m; both are ~1e-12 noise
    assert np.array_equal(a.status, b.status)


def test_divergence_raises_with_time_and_state(elbow):
    loop = MuscleLoop(elbow, LawParams())
    ref = make_reference(ReferenceMode.SMOOTH, [math.radians(97)], [math.radians(41)], 20.0)
    d = elbow.make_data([math.radians(97)])
    d.qvel[:] = np.nan
    mujoco.mj_step1(elbow.mjmodel, d)
    for compiled in (True, False):
        with pytest.raises(SimulationDiverged, match=r"t=0.002 s.*fastest: \w+ nan deg"):
            loop.run(ref, 0.1, d=d, compiled=compiled)


@pytest.mark.parametrize("name, start_deg, target_deg", [
    ("elbow_2dof6muscles", [-30.0, 60.0], [-10.0, 100.0]),  # BIClong, BICshort and TRIlong span both joints
    ("finger", [-5.0, 5.0, 10.0, 10.0], [5.0, 30.0, 40.0, 40.0]),  # 4 DOFs, 5 muscles
])
def test_other_myosuite_models_track(name, start_deg, target_deg):
    """The same law on MyoSuite's 2-DOF elbow (biarticular muscles) and finger: a minimum-jerk move
    tracked within 0.1 deg RMS per joint (far inside the issue's 2 deg), every torque met."""
    from limbctl.reference.targets import MinimumJerk

    model = MuJoCoModel.from_mjmodel(load_mjmodel(f"myo:{name}"))
    assert model.n_c == len(start_deg)
    loop = MuscleLoop(model, LawParams())
    q1 = np.radians(target_deg)
    res = loop.run(MinimumJerk(np.radians(start_deg), q1, 0.6), 1.0)
    err = np.degrees(res.position - res.q_ref)
    assert np.all(np.sqrt(np.mean(err**2, axis=0)) < 0.1)
    assert np.all(res.status == ST_EXACT)
    np.testing.assert_allclose(res.position[-1], q1, atol=math.radians(0.05))  # settled on the target [rad]
