"""The general MuJoCo muscle plant and the compiled law, on MyoSuite's models (the myo-sim wheel)."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

pytest.importorskip("myo_sim")

from limbctl.loop.muscle_loop import LawParams, MuscleLoop, Weights, substeps  # noqa: E402
from limbctl.control.law import ST_EXACT  # noqa: E402
from limbctl.errors import LimbctlError  # noqa: E402
from limbctl.plants.mujoco_model import DofRole, MuJoCoModel, load_mjmodel  # noqa: E402
from limbctl.plants.mujoco_terms import Work, activation_after, activation_bounds, evaluate, excitation_for  # noqa: E402
from limbctl.reference.targets import ReferenceMode, make_reference  # noqa: E402


@pytest.fixture(scope="module")
def elbow_mj():
    return load_mjmodel("myo:elbow_1dof6muscles")


@pytest.fixture(scope="module")
def elbow(elbow_mj):
    return MuJoCoModel.from_mjmodel(elbow_mj)


def _predict(model, act, ctrl, n_sub):
    out = np.empty(model.nu)
    for j in range(model.nu):
        out[j] = activation_after(act[j], min(max(ctrl[j], model.e_lo[j]), model.e_hi[j]), model.timestep, n_sub,
                                  model.tau_act[j], model.tau_deact[j], model.smooth[j], model.act_limited[j],
                                  model.act_lo[j], model.act_hi[j])
    return out


@pytest.mark.parametrize("n_sub", [1, 4])
@pytest.mark.parametrize("variant", ["myosuite", "smoothed+limited"])
def test_activation_prediction_matches_mujoco(elbow_mj, n_sub, variant):
    """The predicted activation after a period equals MuJoCo's ``act`` after as many ``mj_step``s."""
    mj = elbow_mj
    if variant != "myosuite":
        mj = load_mjmodel("myo:elbow_1dof6muscles")
        mj.actuator_dynprm[:, 2] = 0.3  # MuJoCo's smooth switch between the time constants
        mj.actuator_actlimited[:] = True
        mj.actuator_actrange[:] = (0.0, 0.6)  # the clamp binds for the larger excitations
    model = MuJoCoModel.from_mjmodel(mj)
    rng = np.random.default_rng(11)
    for _ in range(20):
        d = model.make_data([rng.uniform(0.3, 2.0)])
        a0 = rng.uniform(0.0, 0.6, model.nu)
        d.act[:] = a0
        ctrl = rng.uniform(-0.2, 1.2, model.nu)  # outside [0, 1] too: MuJoCo clamps it to ctrlrange
        d.ctrl[:] = ctrl
        for _ in range(n_sub):
            mujoco.mj_step(model.mjmodel, d)
        # the same floating-point operations as MuJoCo's up to the order of a few terms
        np.testing.assert_allclose(_predict(model, a0, ctrl, n_sub), d.act, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n_sub", [1, 3])
@pytest.mark.parametrize("smooth", [0.0, 0.3])
def test_bounds_and_inverse_activation(elbow_mj, n_sub, smooth):
    """``lo``/``hi`` are what the excitation bounds reach, and the inverse map hits any ``a'`` in the box
    (closed form for one hard-switching step; regula falsi for several steps or MuJoCo's smooth switch)."""
    mj = copy.copy(elbow_mj)
    mj.actuator_dynprm[:, 2] = smooth
    m = MuJoCoModel.from_mjmodel(mj)
    rng = np.random.default_rng(5)
    h = m.timestep
    for _ in range(20):
        act = rng.uniform(0.01, 1.0, m.nu)  # above e_lo = 0.001, so it can fall too
        lo, hi, a_now, e = (np.empty(m.nu) for _ in range(4))
        activation_bounds(act, np.arange(m.nu), m.e_lo, m.e_hi, h, n_sub, m.tau_act, m.tau_deact, m.smooth,
                          m.act_limited, m.act_lo, m.act_hi, lo, hi, a_now)
        assert np.all(lo < act) and np.all(hi > act)  # activation can go either way in a period
        target = lo + rng.uniform(0.0, 1.0, m.nu) * (hi - lo)
        excitation_for(target, a_now, m.e_lo, m.e_hi, h, n_sub, m.tau_act, m.tau_deact, m.smooth, m.act_limited,
                       m.act_lo, m.act_hi, e)
        assert np.all((e >= m.e_lo) & (e <= m.e_hi))
        # closed form (n_sub = 1) is exact to rounding; the iteration stops at 1e-14 in a
        np.testing.assert_allclose(_predict(m, act, e, n_sub), target, rtol=0, atol=1e-12)


@pytest.mark.parametrize("actearly", [False, True])
def test_inverse_dynamics_moment_arms_and_forces(elbow_mj, actearly):
    """``tau(v) - R (F_p + G a)`` applied as ``qfrc_applied`` gives ``(qvel' - qvel)/h = v`` exactly.

    One check of the whole affine model: ``M``, bias and passive forces, the Euler integrator's
    implicit damping (the elbow has 0.5 N m s/rad), ``R = -dl/dq`` and MuJoCo's muscle gain/bias.
    """
    model = MuJoCoModel.from_mjmodel(elbow_mj, actearly=actearly)
    rng = np.random.default_rng(3)
    work = Work(model)
    h = model.timestep
    for _ in range(10):
        d = model.make_data([rng.uniform(0.2, 2.0)])
        d.qvel[:] = rng.uniform(-3, 3)
        a = rng.uniform(0.0, 0.8, model.nu)
        d.act[:] = a
        mujoco.mj_forward(model.mjmodel, d)
        v = rng.uniform(-50, 50, 1)
        T = evaluate(model, d, v, work)
        assert np.all(T.gain > 0) and np.all(T.passive >= 0)  # limbctl's convention: pulling forces are positive
        # the force a step applies: the activation now, or (actearly) after the step with ctrl = e
        e = rng.uniform(0.0, 1.0, model.nu)
        d.ctrl[:] = e
        a_force = _predict(model, a, e, 1) if actearly else a
        d.qfrc_applied[:] = T.tau - T.moment_arm @ (T.passive + T.gain * a_force)
        qv = d.qvel.copy()
        mujoco.mj_step(model.mjmodel, d)
        # relative to |v| ~ 50 rad/s^2; the remaining error is rounding in MuJoCo's factorization
        np.testing.assert_allclose((d.qvel - qv) / h, v, rtol=1e-9, atol=1e-9)


def test_eulerdamp_term_matters(elbow):
    """Without the implicit-damping term the prediction is off: the test above can fail."""
    d = elbow.make_data([1.0])
    d.qvel[:] = 0.0
    mujoco.mj_forward(elbow.mjmodel, d)
    v = np.array([40.0])
    T = evaluate(elbow, d, v)
    d.qfrc_applied[:] = T.tau - elbow.damp_h * elbow.damping * v - T.moment_arm @ T.passive
    mujoco.mj_step(elbow.mjmodel, d)
    assert abs(d.qvel[0] / elbow.timestep - v[0]) > 1e-3 * abs(v[0])


def test_named_access_and_roles(elbow):
    j = elbow.joint("r_elbow_flex")
    assert j.role is DofRole.CONTROLLED and j.index == 0
    assert elbow.controlled_names == ("r_elbow_flex",)
    assert elbow.muscle_names == ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")
    assert elbow.uncrossed == () and elbow.dependent == ()
    with pytest.raises(LimbctlError, match="joints: r_elbow_flex"):
        elbow.joint("knee")
    # flexion is +q: the triceps lengthen with q (r < 0), the flexors shorten (r > 0)
    T = evaluate(elbow, elbow.make_data([1.5]), [0.0])
    assert np.all(T.moment_arm[0, :3] < 0) and np.all(T.moment_arm[0, 3:] > 0)


def test_arm_coupled_joints_are_reported():
    arm = MuJoCoModel.from_mjmodel(load_mjmodel("myo:arm"))
    assert arm.nu == 63 and arm.mjmodel.nv == 38
    assert len(arm.dependent) == 11  # the 11 mjEQ_JOINT couplings of the shoulder girdle
    assert arm.n_c + len(arm.dependent) + len(arm.uncrossed) == 38
    assert arm.joint(arm.dependent[0]).role is DofRole.DEPENDENT
    for name in ("shoulder_elv_r", "elbow_flexion_r", "flexion_r"):
        assert arm.joint(name).role is DofRole.CONTROLLED


def test_bad_input_one_line(elbow):
    with pytest.raises(LimbctlError, match=r"allowed: myo:elbow_1dof6muscles, .*myo:arm"):
        load_mjmodel("myo:elbow_7dof")
    no_muscles = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><joint name='j'/><geom size='.1' mass='1'/></body></worldbody>"
        "<actuator><motor joint='j'/></actuator></mujoco>")
    with pytest.raises(LimbctlError, match="no muscle actuators"):
        MuJoCoModel.from_mjmodel(no_muscles)
    for dt in (0.003, 0.0, -0.002, float("nan")):
        with pytest.raises(LimbctlError, match=r"dt must be a whole multiple \(>= 1\) of the model timestep 0.002"):
            substeps(elbow, dt)
    with pytest.raises(LimbctlError, match=r"q0 for joint r_elbow_flex must be within \[0, 130"):
        elbow.make_data([math.radians(140)])
    loop = MuscleLoop(elbow, LawParams())
    ref = make_reference(ReferenceMode.SMOOTH, [math.radians(97)], [math.radians(135)], 20.0)
    with pytest.raises(LimbctlError, match="reference for joint r_elbow_flex must stay within"):
        loop.run(ref, 1.0)  # refused before any step: the table is checked whole
    with pytest.raises(LimbctlError) as info:
        load_mjmodel("myo:nope")
    assert "\n" not in str(info.value)


def test_holding_activation_holds_still(elbow):
    """Static optimization at rest: the arm at 97 deg, gravity and the triceps' passive force held."""
    loop = MuscleLoop(elbow, LawParams())
    d = elbow.make_data([math.radians(97)])
    x, status = loop.holding_activation(d)
    assert status == ST_EXACT and np.all(x >= elbow.e_lo - 1e-15)
    d.act[:] = x
    T = evaluate(elbow, d, [0.0])
    # the muscles' torque equals what holding needs, to rounding of the allocation (N m)
    np.testing.assert_allclose(T.moment_arm @ (T.passive + T.gain * x), T.tau, rtol=0, atol=1e-9)
    # gravity pulls the hanging forearm toward extension and TRIlong is stretched: the flexors hold
    assert x[3:].max() > 0.01 and x[:3].max() < 0.002


def test_myo_elbow_experiment_writes_outputs(tmp_path):
    from limbctl.experiments import myo_elbow

    cfg = myo_elbow.config(duration=0.3)
    res = myo_elbow.run(cfg)
    summary = myo_elbow.summarize(res, cfg)
    myo_elbow.plot(res, tmp_path / "out", summary)
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["joints.npz", "myo_elbow.png", "summary.json"]
    with np.load(tmp_path / "out" / "joints.npz") as z:
        assert z["activation"].shape == (151, 6) and list(z["muscle_names"]) == list(elbow_muscles())
    with pytest.raises(LimbctlError, match=r"target_deg for joint r_elbow_flex must be within \[0, 130"):
        myo_elbow.build(myo_elbow.config(target_deg=150.0))


def elbow_muscles():
    return ("TRIlong", "TRIlat", "TRImed", "BIClong", "BICshort", "BRA")


def test_myosuite_arm_reach_tracks_within_2_deg():
    """Issue 11: MyoSuite's arm (38 DOFs, 63 muscles, 11 couplings) reaches with shoulder, elbow and
    wrist tracking within 2 deg RMS; the girdle follows through the equalities (no residual)."""
    from limbctl.experiments import myo_arm

    cfg = myo_arm.config()
    model, loop, ref, d = myo_arm.build(cfg)
    assert model.controlled_names == myo_arm.ARM_JOINTS
    assert len(model.dependent) == 11 and len(model.excluded) == 20
    assert model.joint("mcp2_flexion_r").role is DofRole.EXCLUDED
    res = loop.run(ref, cfg.duration, d=d)
    s = myo_arm.summarize(res)
    assert s["finite"] and s["infeasible_fraction"] == 0.0
    assert max(s["rms_error_deg"].values()) < 2.0  # the bound
    # the move happened: the elbow went from 60 to 95 deg (within 0.5 deg at the end)
    assert abs(math.degrees(res.position[-1, 3]) - 95.0) < 0.5


def test_control_names_checked(elbow_mj):
    with pytest.raises(LimbctlError, match="control names joint 'knee', not in the model"):
        MuJoCoModel.from_mjmodel(elbow_mj, control=["knee"])


def test_replay_of_bare_step_reaches_the_same_state(elbow):
    """The overhead figure compares like with like: bare mj_step replaying the excitations ends where the loop did."""
    from limbctl.loop.muscle_loop import measure_overhead

    loop = MuscleLoop(elbow, LawParams())
    ref = make_reference(ReferenceMode.SMOOTH, [math.radians(97)], [math.radians(41)], 20.0)
    out = measure_overhead(loop, ref, 0.2, repeats=1)  # raises if the replay's final state differs by > 1e-9
    assert set(out) == {"law_us_per_sim_s", "bare_us_per_sim_s", "law_us_per_step", "bare_us_per_step", "overhead"}


@pytest.mark.parametrize("weights", [Weights.UNIFORM, Weights.VOLUME])
def test_holding_synergists_share_by_optimality(elbow, weights):
    """Static optimization's classic check at a held pose: the synergists strictly inside their box
    satisfy KKT, ``w_j a_j / A_j`` equal (one multiplier), so they share the load in proportion to
    their strength ``A_j = r_j G_j`` over their weight."""
    loop = MuscleLoop(elbow, LawParams(weights=weights))
    d = elbow.make_data([math.radians(90)])
    x, status = loop.holding_activation(d)
    assert status == ST_EXACT
    T = evaluate(elbow, d, [0.0])
    A = T.moment_arm[0] * T.gain
    free = (x > elbow.e_lo + 1e-9) & (x < elbow.e_hi - 1e-9)
    assert free.sum() >= 2  # at least two flexors share the hold
    lam = loop.weights[free] * x[free] / A[free]
    np.testing.assert_allclose(lam, lam[0], rtol=1e-8)  # the solver's tolerance on the equality, relative
    # the muscles at their floor are the ones that would push the wrong way (A_j < 0: the triceps)
    assert np.all(A[~free] < 0)


TWO_PLUS_ONE = """
<mujoco>
  <option timestep="0.002"/>
  <worldbody>
    <body name="a"><joint name="driven" type="hinge" axis="0 1 0" range="-90 90"/><geom size=".05 .2" type="capsule" mass="1"/>
      <site name="s1" pos="0.02 0 0.05"/>
      <body name="b" pos="0 0 -.4"><joint name="follower" type="hinge" axis="0 1 0" range="-90 90"/>
        <geom size=".05 .2" type="capsule" mass="1"/>
        <body name="c" pos="0 0 -.4"><joint name="free_hinge" type="hinge" axis="1 0 0" range="-90 90"/>
          <geom size=".05 .1" type="capsule" mass=".5"/></body></body></body>
    <site name="s0" pos="0.05 0 0.3"/>
  </worldbody>
  <tendon><spatial name="t"><site site="s0"/><site site="s1"/></spatial></tendon>
  <equality><joint joint1="follower" joint2="driven" polycoef="0 0.5 0 0 0"/></equality>
  <actuator><muscle name="m" tendon="t" lengthrange="0.2 0.4"/></actuator>
</mujoco>
"""


def test_roles_of_coupled_and_uncrossed_joints():
    """A muscle crossing ``driven`` only; ``follower`` coupled to it by an equality; ``free_hinge``
    crossed by nothing: controlled, dependent and uncrossed, each reported."""
    model = MuJoCoModel.from_mjmodel(mujoco.MjModel.from_xml_string(TWO_PLUS_ONE))
    assert model.controlled_names == ("driven",)
    assert model.dependent == ("follower",)
    assert model.uncrossed == ("free_hinge",)
    assert model.joint("free_hinge").role is DofRole.UNCROSSED
    d = model.make_data([0.4])
    assert d.qpos[model.joint("follower").qpos] == pytest.approx(0.2, abs=1e-15)  # the coupling q_f = q_d / 2
    # the dependent joint's inertia and gravity are projected onto the driven one by the coupling's slope
    mujoco.mj_forward(model.mjmodel, d)
    T = evaluate(model, d, [3.0])
    M = np.zeros((3, 3))
    mujoco.mj_fullM(model.mjmodel, d, M)
    v = np.array([3.0, 1.5, 0.0])
    f = M @ v + model.damp_h * model.damping * v + d.qfrc_bias - d.qfrc_passive
    np.testing.assert_allclose(T.tau, [f[0] + 0.5 * f[1]], rtol=1e-12)  # rounding of the same sums
