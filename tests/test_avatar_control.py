"""Whole-body control of the avatar: decoupling, and tracking of every shipped motion."""

import math

import numpy as np
import pytest

from limbctl.control.controller import FeedbackLinearizingController, PIDGains, holding_activation
from limbctl.experiments import avatar_motion as am
from limbctl.models import avatar
from limbctl.reference.motion import shipped_motions
from limbctl.simulation import simulate
from limbctl.plants.skeleton import IndependentJointsView, SkeletonPlant
from limbctl.reference.targets import MinimumJerk


def _single_joint_move(naive: bool, joint="shoulder_flex_r", to_deg=120.0):
    params = avatar.AvatarParams()
    plant = SkeletonPlant(avatar.build_model(params), am.muscle_pairs(params), timestep=1e-3)
    plant.set_activation(holding_activation(plant))
    view = IndependentJointsView(plant) if naive else plant
    ctl = FeedbackLinearizingController(view, PIDGains.critically_damped(20.0), 1e-3)
    i = plant.joint_names.index(joint)
    start = plant.q.copy()
    target = start.copy()
    target[i] = math.radians(to_deg)
    res = simulate(view, ctl, MinimumJerk(start, target, 0.6), 1.0, 1e-3)
    err = np.degrees(np.abs(res.position - res.q_ref))
    assert not res.saturated.any()
    return err[:, i].max(), np.delete(err, i, axis=1).max()


def test_whole_body_linearization_decouples_joints():
    """Raising the right arm 120 deg in 0.6 s must not drag the other 24 joints.

    Whole-body feedback linearization (M(q) v + c from MuJoCo) leaves the others within
    0.1 deg (the one-period delay of held excitations); a per-joint 1-DOF controller that
    uses only diag(M) lets the inertial coupling through and does at least 10x worse.
    """
    moved_whole, others_whole = _single_joint_move(naive=False)
    moved_naive, others_naive = _single_joint_move(naive=True)
    assert others_whole < 0.1
    assert moved_whole < 0.1
    assert others_naive > 10 * others_whole
    assert others_naive > 1.0  # the coupling the naive controller ignores is degrees, not noise


@pytest.mark.parametrize("name", shipped_motions())
def test_shipped_motion_tracks_within_spec(name):
    """Every shipped motion: per-joint RMS error <= 2 deg, max <= 5 deg, in range, finite."""
    cfg = am.config(motion=name)
    res, plant, _ = am.run(cfg)
    s = am.summarize(res, cfg)
    assert s["n_dof"] >= 25 and s["n_muscles"] == 2 * s["n_dof"]
    assert max(s["rms_error_deg"].values()) <= 2.0
    assert max(s["max_error_deg"].values()) <= 5.0
    assert np.isfinite(res.position).all() and np.isfinite(res.excitation).all()
    lo, hi = plant.joint_range[:, 0], plant.joint_range[:, 1]
    # the joint limits are never reached (1e-9 rad: rounding only)
    assert np.all(res.position >= lo - 1e-9) and np.all(res.position <= hi + 1e-9)


STIFF_MOTION = """
name = "stiff_hold"
[[pose]]
name = "up"
move = 0.8
hold = 0.5
joints = { shoulder_flex_r = 60, elbow_flex_r = 60 }
stiffness = { elbow_flex_r = 30.0 }
"""


def test_motion_file_sets_joint_stiffness(tmp_path):
    from limbctl.loop import skeleton as skeleton_loop

    path = tmp_path / "stiff.toml"
    path.write_text(STIFF_MOTION)
    cfg = am.config(motion=str(path), short_range_stiffness=23.4)
    plant, ctl, motion, ref = am.build(cfg)
    skeleton_loop.simulate_skeleton(plant, ctl, ref, 1.2, cfg.dt)
    i = plant.joint_names.index("elbow_flex_r")
    # the allocation solves the stiffness equation exactly each period; the pose is held still
    assert plant.joint_stiffness()[i] == pytest.approx(30.0, rel=1e-6)
    assert min(plant.activation[2 * i: 2 * i + 2]) > 0.01  # reached by co-contraction


def test_push_on_a_body_is_rejected_and_recovered():
    from limbctl.perturbations import parse

    for compiled in (True, False):
        cfg = am.config(motion="wave", compiled=compiled,
                        perturbations=parse("push:hand_r:1.2:0.1:0,30,0", 3.6))
        res, plant, _ = am.run(cfg)
        s = am.summarize(res, cfg)["perturbation"]
        # a 30 N push for 0.1 s on the raised hand: degrees of deviation, back within 0.5 deg in ~1 s
        assert 1.0 < s["max_deviation_deg"] < 10.0
        assert s["recovery_time_s"] < 1.5
        assert np.isfinite(res.position).all()


def test_planned_commands_let_the_arm_resist_a_push():
    # the same push with short-range stiffness in every muscle: inverted along the plan, the
    # muscles' impedance meets the deviation (measured 5.8 -> 3.2 deg on the elbow); inverted at
    # the measured state it is cancelled, and only the feedback resists
    from limbctl.control.controller import Linearization
    from limbctl.perturbations import parse

    dev = {}
    for lin in Linearization:
        cfg = am.config(motion="wave", duration=2.0, perturbations=parse("push:hand_r:1.0:0.1:0,40,0", 2.0),
                        short_range_stiffness=23.4, linearization=lin)
        dev[lin] = am.summarize(am.run(cfg)[0], cfg)["perturbation"]["max_deviation_deg"]
    assert dev[Linearization.PLANNED] < 0.7 * dev[Linearization.MEASURED], dev


def test_pushes_on_one_body_add_up():
    from limbctl.perturbations import parse

    def dev(spec):
        cfg = am.config(motion="wave", duration=1.5, perturbations=parse(spec, 1.5))
        return am.summarize(am.run(cfg)[0], cfg)["perturbation"]["max_deviation_deg"]

    alone = dev("push:hand_r:0.5:0.2:0,60,0")
    # a later, tiny push on the same body must not switch the first one off while it acts
    with_later = dev("push:hand_r:0.5:0.2:0,60,0;push:hand_r:1.2:0.1:0,0,0.001")
    assert alone > 1.0
    assert with_later == pytest.approx(alone, rel=1e-3)


def test_plant_leaves_the_callers_model_as_it_was():
    # The plant sets its own timestep and disables Euler damping; it must do so on a copy, or
    # a caller's second plant (or its own mj_step) silently runs with settings it did not choose.
    params = avatar.AvatarParams()
    model = avatar.build_model(params)
    timestep, flags = model.opt.timestep, model.opt.disableflags
    plant = SkeletonPlant(model, am.muscle_pairs(params), timestep=timestep / 2)
    assert (model.opt.timestep, model.opt.disableflags) == (timestep, flags)
    assert plant.model.opt.timestep == timestep / 2  # exact: a stored float
    assert plant.model.opt.disableflags != flags


def test_core_loop_equals_the_plant_protocol_path():
    """The avatar through the core loop (compiled, MuJoCo called by symbol) against the Plant-protocol
    path (:func:`limbctl.simulation.simulate`: the controller's update and the plant's step from Python),
    with a push and a joint pulse: the same law to rounding."""
    from limbctl.loop import skeleton as skeleton_loop
    from limbctl.reference.motion import MotionReference
    from limbctl.perturbations import Kind, joint_torque_fn, parse

    perts = parse("push:hand_r:0.5:0.2:0,60,0;pulse:0.7:0.05:elbow_flex_r=2", 1.2)
    cfg = am.config(motion="wave", duration=1.2, perturbations=perts)
    plant, ctl, motion, ref = am.build(cfg)
    core = skeleton_loop.simulate_skeleton(plant, ctl, ref, 1.2, cfg.dt, perturbations=perts)
    plant, ctl, motion, ref = am.build(cfg)
    plant.pushes = tuple(p for p in perts if p.kind is Kind.PUSH)
    legacy = simulate(plant, ctl, ref, 1.2, cfg.dt, external_torque=joint_torque_fn(perts, plant.joint_names, cfg.dt))
    # both evaluate eq. 1-5 with the same kernels; the core scales one minimum-jerk profile per segment
    # where the reference evaluates each joint, and the compiled loop's fast-math reassociates a few sums:
    # 1e-15 rad of rounding, lifted by the inversion's 1/(1-E) ~ 40 to ~1e-12 in the excitations
    for f, tol in (("position", 1e-10), ("qd", 1e-8), ("q_ref", 1e-12), ("excitation", 1e-9), ("activation", 1e-10),
                   ("torque", 1e-6), ("external_torque", 0.0), ("target", 0.0)):
        np.testing.assert_allclose(getattr(core, f), getattr(legacy, f), rtol=0, atol=tol, err_msg=f)
    np.testing.assert_array_equal(core.saturated, legacy.saturated)
    assert np.degrees(np.abs(core.position - legacy.position)).max() < 1e-8  # deg; and the push was felt (see below)
    assert np.degrees(np.abs(core.position - core.q_ref)).max() > 1.0


def test_avatar_on_the_core_loop_in_chunks():
    """The avatar's Hill pairs as a model of the core loop, stepped in chunks with reference rows
    computed by the caller (the way a tracker or a server drives it): the whole-body move of
    the decoupling test tracks within 0.1 deg, and chunks equal one advance to the bit."""
    from limbctl.loop.muscle_loop import LawParams, MuscleLoop
    from limbctl.loop.record import LoopResult

    model, loop = am.build_core(am.config())
    i = model.joint_names.index("shoulder_flex_r")
    start = np.zeros(model.n_c)
    target = start.copy()
    target[i] = math.radians(120.0)
    table = loop.reference_table(MinimumJerk(start, target, 0.6), 999)
    whole = loop.advance(loop.start(q0=start), table)
    state = loop.start(q0=start)
    parts = LoopResult.concatenate([loop.advance(state, table[a:b]) for a, b in ((0, 1), (1, 300), (300, 1000))])
    for f in ("position", "qd", "excitation", "activation", "force", "torque", "residual"):
        np.testing.assert_array_equal(getattr(parts, f), getattr(whole, f), err_msg=f)  # same state carried
    err = np.degrees(np.abs(whole.position - whole.q_ref))
    assert err.max() < 0.1  # deg, as the Plant-protocol path in test_whole_body_linearization_decouples_joints
    assert not whole.saturated.any() and np.all(whole.status == 0)
    assert state.period_index == 1000 and isinstance(loop.params, LawParams) and isinstance(loop, MuscleLoop)


def test_static_optimization_picks_what_pair_select_picked():
    """On a pair the least sum of squared activations with the torque met is the pulling muscle, the
    other relaxed (e = 0): the core's static optimization over all 50 avatar muscles at once, given the
    torques the pair law asked for during the wave, returns the activations PairSelect reached."""
    from limbctl.control.allocation import activation_boxes, make_work, static_optimization
    from limbctl.plants.muscle import anchors_at, pair_terms_batch, pair_view

    cfg = am.config(motion="wave", duration=1.0)
    res, plant, _ = am.run(cfg)
    n = plant.n_dof
    EA = np.exp(-cfg.dt / plant.tau_act)
    ED = np.exp(-cfg.dt / plant.tau_deact)
    la = np.empty((n, 2))
    worst, checked = 0.0, 0
    for k in range(0, res.time.size - 1, 97):
        q, qd = np.ascontiguousarray(res.position[k]), np.ascontiguousarray(res.qd[k])
        anchors_at(q, plant.pair_rows, la)  # no short-range stiffness here: the reference lengths play no part
        g, fp = np.empty((n, 2)), np.empty((n, 2))
        pair_terms_batch(q, qd, plant.pair_rows, la, g, fp)
        A = np.zeros((n, 2 * n))
        A[np.arange(n), 2 * np.arange(n)] = pair_view(plant.pair_rows)["r1"] * g[:, 0]
        A[np.arange(n), 2 * np.arange(n) + 1] = pair_view(plant.pair_rows)["r2"] * g[:, 1]
        a_next = res.activation[k + 1]
        if np.any(res.saturated[k]):
            continue
        b = A @ a_next  # the active torque the law asked for (met exactly: nothing saturated)
        lo, hi = np.empty(2 * n), np.empty(2 * n)
        activation_boxes(res.activation[k], EA, ED, lo, hi)
        x, r = np.clip(res.activation[k], lo, hi), np.zeros(n)
        status = static_optimization(A, b, lo, hi, np.ones(2 * n), x, r, make_work(n, 2 * n))
        assert status == 0
        worst = max(worst, float(np.abs(x - a_next).max()))
        checked += 1
    assert checked >= 8
    # activations [-]: both are exact solutions of the same problem, equal to the solver's 1e-10 rounding
    assert worst < 1e-9, worst


def test_core_loop_records_chunks_into_one_record_at_their_rows():
    """``advance(out=..., out_row=k)``: chunks written into rows ``k..`` of one longer record (as
    ``simulate_skeleton`` records a motion) equal one advance to the bit; a record too short is refused."""
    from limbctl.loop.record import LoopResult
    from limbctl.errors import LimbctlError

    model, loop = am.build_core(am.config())
    start = np.zeros(model.n_c)
    target = start.copy()
    target[model.joint_names.index("elbow_flex_r")] = math.radians(90.0)
    table = loop.reference_table(MinimumJerk(start, target, 0.3), 399)
    fields = ("time", "position", "qd", "q_ref", "qd_ref", "qdd_ref", "excitation", "activation", "force", "status",
              "torque",
              "saturated", "stiffness_unreachable", "residual")
    for compiled in (True, False):
        whole = loop.advance(loop.start(q0=start), table, compiled=compiled)
        rec = LoopResult(**{f: np.full_like(getattr(whole, f), -7) for f in fields}, joint_names=whole.joint_names,
                         muscle_names=())
        state = loop.start(q0=start)
        for a, b in ((0, 1), (1, 150), (150, 400)):
            chunk = loop.advance(state, table[a:b], out=rec, out_row=a, compiled=compiled)
            # the chunk is a view of the record's rows (not a fresh array), at the right instants
            assert chunk.position.base is rec.position and chunk.time[0] == a * loop.dt
        for f in fields:
            np.testing.assert_array_equal(getattr(rec, f), getattr(whole, f), err_msg=f)
    with pytest.raises(LimbctlError, match="out: a record of 401 rows"):
        loop.advance(loop.start(q0=start), table[:2], out=rec, out_row=399)


def test_pair_loop_state_owns_its_arrays_and_hands_the_end_back():
    """``pair_loop``'s state aliases none of the plant's or the controller's arrays (issue 18, item 3): the
    loop advances the state's own copies, and ``simulate_skeleton`` hands the end state back to the twins."""
    from limbctl.errors import LimbctlError
    from limbctl.loop import skeleton as skeleton_loop

    cfg = am.config(motion="wave")
    plant, ctl, motion, ref = am.build(cfg)
    loop, state = skeleton_loop.pair_loop(plant, ctl, cfg.dt)
    mus = plant.muscle_state
    twins = (mus.activation, mus.la, ctl.integral, ctl.cocontraction, ctl.stiffness)
    mine = (state.muscles.activation, state.muscles.la, state.integral, state.cocontraction, state.stiffness)
    assert not any(np.shares_memory(a, b) for a in mine for b in twins)
    with pytest.raises(LimbctlError, match=r"^co-contraction for joint \w+ must be finite and within \[0, 1\], got 1.5$"):
        loop.set_cocontraction(state, 1.5)
    res = skeleton_loop.simulate_skeleton(plant, ctl, ref, 0.1, cfg.dt)
    # the end instant is recorded, not stepped: the plant's activations are the record's last row, bit for bit
    np.testing.assert_array_equal(plant.activation, res.activation[-1])
    assert np.any(ctl.integral != 0.0)  # the integral the run accumulated, handed back


def test_two_states_on_one_pair_loop_advance_as_each_alone():
    """Hill pairs: the loop holds no state of a run; two states in turn (one co-contracted) equal each alone."""
    from limbctl.loop.record import LoopResult

    model, loop = am.build_core(am.config())
    start = np.zeros(model.n_c)
    target = start.copy()
    target[model.joint_names.index("shoulder_flex_r")] = math.radians(60.0)
    table = loop.reference_table(MinimumJerk(start, target, 0.2), 99)[:100]

    def run(lp, st):
        return [lp.advance(st, table[a:b]) for a, b in ((0, 50), (50, 100))]

    _, lone = am.build_core(am.config())
    s0 = lone.start(q0=start)
    want1 = LoopResult.concatenate(run(lone, s0))
    s0 = lone.start(q0=start)
    lone.set_cocontraction(s0, 0.1)
    want2 = LoopResult.concatenate(run(lone, s0))
    s1, s2 = loop.start(q0=start), loop.start(q0=start)
    loop.set_cocontraction(s2, 0.1)
    p1, p2 = [], []
    for a, b in ((0, 50), (50, 100)):
        p1.append(loop.advance(s1, table[a:b]))
        p2.append(loop.advance(s2, table[a:b]))
    for want, got in ((want1, LoopResult.concatenate(p1)), (want2, LoopResult.concatenate(p2))):
        for f in ("position", "excitation", "activation", "force", "torque"):
            np.testing.assert_array_equal(getattr(got, f), getattr(want, f), err_msg=f)
    assert not np.array_equal(want1.activation, want2.activation)  # the co-contraction is the state's
