"""The balance reference of a motion on the ground (``limbctl.reference.balance``): the throw lifts its left
foot; the planned CoM is over the right foot by then and while it is up (issue 19 item 4)."""

import numpy as np
import pytest

from limbctl.errors import LimbctlError
from limbctl.experiments import avatar_motion as am
from limbctl.models import avatar
from limbctl.reference.balance import BalanceMode, BalanceParams, plan_balance
from limbctl.reference.motion import TabulatedReference, load_motion
from limbctl.reference.retarget import RootMode

DT = 1e-3


@pytest.fixture(scope="module")
def filtered():
    """The throw's balance plan with the dynamics filter (``slowdown`` 3, ``reach``)."""
    plant = avatar.muscled_plant(pelvis=avatar.PelvisJoint.FREE, timestep=DT)
    motion = load_motion("throw", plant.joint_names, plant.joint_range, DT)
    plant.reset(motion.start)
    p = BalanceParams(slowdown=3.0, reach=True)
    plan, motion2, _ = plan_balance(plant.model, plant.data.qpos.copy(), plant.qadr, plant.dadr, plant.joint_names,
                                    plant.joint_range, motion, DT, motion.one_pass_duration(), p)
    return plant, motion, plan, motion2, p


@pytest.fixture(scope="module")
def throw():
    """The avatar stood on the floor at the throw's start, the throw and its balance plan (defaults)."""
    plant = avatar.muscled_plant(pelvis=avatar.PelvisJoint.FREE, timestep=DT)
    motion = load_motion("throw", plant.joint_names, plant.joint_range, DT)
    plant.reset(motion.start)
    plan, motion2, dur = plan_balance(plant.model, plant.data.qpos.copy(), plant.qadr, plant.dadr, plant.joint_names,
                                      plant.joint_range, motion, DT, motion.one_pass_duration())
    return plant, motion, plan, motion2, dur


def test_throw_plan_keeps_the_com_over_the_stance_foot(throw):
    """Every period of the planned throw: the CoM (kinematics at the root's start pose) inside the support
    polygon's bounds, both soles or the right one while the left is up, by the margin less the shortfall where
    the lean is at its range's end, and 1 mm (the Newton solve's tolerance is 1e-6 m). The left
    foot is lifted for ~2.3 s (measured 2.49 s), the right never. The motion's own CoM is outside the right
    sole there (on the lifted foot's side: the failure this plan fixes), and the plan moves only the lean
    joint, within its range; the motion starts later by the transfer less the time to the first lift."""
    plant, motion, plan, motion2, dur = throw
    p = BalanceParams()
    assert plan.lifted[:, 1].sum() * DT > 2.0 and not plan.lifted[:, 0].any()
    # where the lean reaches its range's end (the release) the CoM falls short of its reference: by 1.0 cm
    assert plan.shortfall < 0.015
    assert plan.margin_m().min() >= p.margin - plan.shortfall - 1e-3
    up = plan.lifted[:, 1]
    assert np.all(plan.com[up, 1] <= plan.support_y[up, 1] - p.margin + plan.shortfall + 1e-3)  # over the right sole
    assert np.any(plan.com_motion[up, 1] > plan.support_y[up, 1])  # the motion alone: beside it
    jl = plant.joint_names.index(p.joint)
    moved = np.flatnonzero(np.abs(plan.offset).max(axis=(0, 1)) > 0)
    assert moved.tolist() == [jl]
    lo, hi = plant.joint_range[jl]
    ang = TabulatedReference(motion2, DT, plan.offset.shape[0] - 1).table[:, 0, jl] + plan.offset[:, 0, jl]
    assert np.all((ang >= lo) & (ang <= hi))  # the planner keeps it a degree inside
    assert 0.0 < plan.delay <= p.transfer
    assert motion2.phases[0].name == "balance_transfer" and len(motion2.phases) == len(motion.phases) + 1
    assert dur >= motion.one_pass_duration() + plan.delay - 1e-12
    # the transfer ends by the lift: the CoM at its reference over the right sole when the left foot lets go
    first = int(np.flatnonzero(up)[0])
    assert plan.com[first, 1] <= plan.support_y[first, 1] - p.margin + plan.shortfall + 1e-5


def test_motion_that_lifts_no_foot_is_unchanged():
    """The wave lifts no foot: no plan, the motion and duration as given (the run is the one before the plan,
    bit for bit); a welded pelvis or balance off: none either."""
    for root, mode, slow in ((RootMode.PHYSICS, BalanceMode.COM_OVER_SUPPORT, 1.0), (RootMode.FIXED, BalanceMode.COM_OVER_SUPPORT, 1.0),
                             (RootMode.PHYSICS, BalanceMode.OFF, 1.0), (RootMode.PHYSICS, BalanceMode.COM_OVER_SUPPORT, 3.0),
                             (RootMode.PHYSICS, BalanceMode.TOE_TOUCH, 3.0)):
        cfg = am.config(motion="wave", root=root, balance=BalanceParams(mode=mode, slowdown=slow))
        plant, _, motion, _ = am.build(cfg)
        plan, motion2, dur = am.balance_plan(cfg, plant, motion, 1.0)
        assert plan is None and motion2 is motion and dur == 1.0


def test_balance_params_refused():
    """Out-of-range parameters: one line naming the parameter."""
    with pytest.raises(LimbctlError, match="margin"):
        BalanceParams(margin=0.2)
    with pytest.raises(LimbctlError, match="transfer"):
        BalanceParams(transfer=0.0)
    with pytest.raises(LimbctlError, match="zmp_iterations"):
        BalanceParams(zmp_iterations=-1)
    with pytest.raises(LimbctlError, match="slowdown"):
        BalanceParams(slowdown=0.5)
    with pytest.raises(LimbctlError, match="torsion"):
        BalanceParams(torsion=0.0)
    with pytest.raises(LimbctlError, match="reach_margin"):
        BalanceParams(reach_margin=-0.001)


def test_plan_of_a_given_duration_fits_the_run():
    """A given duration shorter than the motion (the left foot still up at its end): the plan spans the run's
    periods, the duration lengthened by the delay only (the run's offset rows are the plan's first N + 1)."""
    cfg = am.config(motion="throw", root=RootMode.PHYSICS, duration=1.0)
    plant, _, motion, _ = am.build(cfg)
    plan, motion2, dur = am.balance_plan(cfg, plant, motion, 1.0)
    assert plan is not None and dur == pytest.approx(1.0 + plan.delay)
    assert plan.offset.shape[0] >= int(round(dur / DT)) + 1


def test_a_push_late_in_the_balanced_throw_is_checked_against_the_runs_length(monkeypatch, tmp_path, capsys):
    """``animate --root physics --motion throw --duration 1``: the balance plan delays the throw by 1.225 s, so the
    run lasts 2.225 s (times are the run's, ``AvatarTaskConfig.balance``); a push at 1.5 s is inside it and reaches
    the run (checked before against the unshifted 1 s, and refused), one at 2.3 s is past it and refused in one line.
    The run itself is not simulated here (``am.run`` stubbed: the check is the CLI's, before it)."""
    from limbctl.cli import main

    class Ran(Exception):
        pass

    def ran(cfg, progress=False):
        raise Ran(cfg.perturbations)

    monkeypatch.setattr(am, "run", ran)
    argv = ["animate", "--motion", "throw", "--root", "physics", "--duration", "1", "--no-video", "--quiet",
            "--out", str(tmp_path / "out"), "--perturb"]
    with pytest.raises(Ran) as e:
        main([*argv, "push:torso:1.5:0.1:0,20,0"])
    (p,) = e.value.args[0]
    assert (p.body, p.t0) == ("torso", 1.5)
    assert main([*argv, "push:torso:2.3:0.1:0,20,0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "T0 must be within [0, 2.225) s" in err, err


def test_support_scale_is_the_slowdown_the_zmp_needs():
    """An analytic oracle for the dynamics filter's bound (:func:`support_scale`): a body of weight 700 N over the sole's centre (static ZMP
    at 0) whose motion adds a horizontal force F_x = 70 N (ZMP shift -h F_x / F_z = -10 cm at h = 1 m) in a sole
    +-5 cm with a 1 cm margin: the ZMP may shift 4 cm, so s^2 = 10 / 4 (s = 1.58); within the grid's step
    (3 / 255) of it. A shift already inside needs 1; a static ZMP outside the sole, or a yaw moment past the
    torsion bound at every s, get ``scale_max``."""
    from limbctl.reference.balance import support_scale

    r = np.zeros(3)
    r[2] = 1.0
    Ws = np.zeros((4, 6))
    Ws[:, 2] = 700.0
    W = Ws.copy()
    W[0, 0] = 70.0
    W[1, 0] = 14.0  # a 2 cm shift: inside
    Ws[2, 4] = -0.1 * 700.0  # static ZMP at x = 0.1: outside the sole
    W[2] = Ws[2]
    W[3, 5] = 1e3  # a yaw moment (about the ZMP at the origin)
    sx = np.tile([-0.05, 0.05], (4, 1))
    sy = np.tile([-0.05, 0.05], (4, 1))
    rho = np.full(4, 0.1)
    s = support_scale(Ws, W, r, 1.0, sx, sy, rho, mu=1.0, torsion=0.5, margin=0.01, scale_max=4.0, grid=256)
    assert s[0] == pytest.approx(np.sqrt(10 / 4), abs=3 / 255)
    assert s[1] == 1.0
    assert s[2] == 4.0
    # the yaw moment 1e3 / s^2 against 0.5 * 700 * 0.1 = 35 N m: s = sqrt(1e3 / 35) = 5.3 > 4
    assert s[3] == 4.0


def test_filtered_throw_is_carried_by_the_stance_sole(filtered):
    """The dynamics filter on the throw (``slowdown``, ``reach``: the defaults of the throw on the ground): every
    period of the filtered reference has its ZMP (``mj_inverse`` at the root's start pose) inside the support
    polygon's bounds by ``zmp_margin`` (to 1 mm: the grid's step in the time scale) and needs no more slowing
    (``scale_needed`` 1); the release is slowed (the trunk's twist and the arm: measured 2.5x), no phase past
    ``slowdown``. The joints' reference is the shipped motion on the filter's time warp: every joint but the lean
    equals the shipped motion's at the warped instants (to 1e-9 rad), the phases' poses and holds as written."""
    plant, motion, plan, motion2, p = filtered
    z = plan.zmp
    mz = p.zmp_margin - 1e-3
    assert np.all(z[:, 0] >= plan.support_x[:, 0] + mz) and np.all(z[:, 0] <= plan.support_x[:, 1] - mz)
    assert np.all(z[:, 1] >= plan.support_y[:, 0] + mz) and np.all(z[:, 1] <= plan.support_y[:, 1] - mz)
    assert plan.scale_needed.max() == 1.0
    scale = dict(plan.time_scale)
    assert 1.5 < scale["release"] <= p.slowdown and max(scale.values()) <= p.slowdown
    ph = motion2.phases[1:]
    assert [(q.name, q.hold) for q in ph] == [(q.name, q.hold) for q in motion.phases]
    assert all(np.array_equal(a.target, b.target) for a, b in zip(ph, motion.phases))
    # each move: the shipped phase's minimum-jerk path at the same fraction of its (shorter) move time
    from limbctl.reference.targets import REF_MINJERK, evaluate_reference

    tab = TabulatedReference(motion2, DT, plan.offset.shape[0] - 1).table[:, 0]
    others = np.arange(len(plant.joint_names)) != plant.joint_names.index(p.joint)
    t0 = motion2.phases[0].move
    for a, b in zip(ph, motion.phases):
        errs = []
        for k0 in (int(round(t0 / DT)), int(round(t0 / DT)) + 1):  # the FSM advances on its summed times' period
            k = np.arange(k0, k0 + int(round(a.move / DT)) + 1, 7)
            y = evaluate_reference(REF_MINJERK, tab[k0], b.target, b.move, 0.0, (k - k0) * DT * b.move / a.move)[0]
            errs.append(np.abs(tab[k][:, others] - y[:, others]).max())
        assert min(errs) < 1e-9, (a.name, errs)
        t0 += a.move + a.hold


def test_toe_touch_keeps_the_lifted_foot_on_its_toe():
    """``BalanceMode.TOE_TOUCH`` on the throw: the left foot's toe edge stays where it starts (fore-aft and height,
    to 1e-6 m: the Newton solve's tolerance is 1e-7 m) every period, its heel rises (by ~4 cm at the follow-through's
    knee 30 deg; more than 1 cm) and never goes below the floor; only the left hip's and ankle's flexion move (their
    rows), the knee and every other joint as written, bit for bit; the motion not delayed."""
    from limbctl.reference.balance import _Kinematics, _toe

    plant = avatar.muscled_plant(pelvis=avatar.PelvisJoint.FREE, timestep=DT)
    motion = load_motion("throw", plant.joint_names, plant.joint_range, DT)
    plant.reset(motion.start)
    q0 = plant.data.qpos.copy()
    plan, motion2, dur = plan_balance(plant.model, q0, plant.qadr, plant.dadr, plant.joint_names, plant.joint_range,
                                      motion, DT, motion.one_pass_duration(), BalanceParams(mode=BalanceMode.TOE_TOUCH))
    assert motion2 is motion and plan.delay == 0.0 and plan.lifted[:, 1].any()
    names = list(plant.joint_names)
    moved = np.flatnonzero(np.abs(plan.offset).max(axis=(0, 1)) > 0)
    assert sorted(moved.tolist()) == sorted([names.index("hip_flex_l"), names.index("ankle_flex_l")])
    tab = TabulatedReference(motion, DT, plan.offset.shape[0] - 1).table + plan.offset
    kin = _Kinematics(plant.model, q0, plant.qadr)
    kin.at(tab[0, 0])
    toe0, z0 = _toe(kin, 1), kin.soles()[1][:, 2].min()
    heel = 0.0
    for k in range(0, tab.shape[0], 10):
        kin.at(tab[k, 0])
        np.testing.assert_allclose(_toe(kin, 1)[[0, 2]], toe0[[0, 2]], atol=1e-6)
        c = kin.soles()[1][:, 2]
        assert c.min() >= z0 - 1e-6
        heel = max(heel, c.max() - z0)
    assert heel > 0.01


def test_lean_correction_moves_the_com_back_toward_the_plan(throw):
    """The lift law's in-loop correction (:class:`LeanCorrection`, SIMBICON's feedback on the lean): with the body's
    CoM 1 cm past its planned place toward the stance side (the right, ``-y``; the root shifted so, at rest), the
    lean's angle over the next chunk is the plan's plus ``kp`` times the error, with the sign that moves the CoM back:
    the kinematics at the corrected lean put the CoM nearer the plan than the plan's own lean does (the lean moves the
    CoM ~1 cm per 5 deg, so a 1.7 deg correction must win more than 1 mm). The rows past the chunk are the plan's.
    The first call has no velocity yet (a finite difference over the chunks), so the correction is the ``kp`` term's
    alone, to rounding."""
    import mujoco

    from limbctl.reference.balance import LeanCorrection, LeanFeedback

    plant, motion, plan, motion2, dur = throw
    p = LeanFeedback()
    j = plant.joint_names.index(BalanceParams().joint)
    corr = LeanCorrection(plant.model, plan, j, p, DT)
    k = int(np.flatnonzero(plan.lifted.any(axis=1))[0])
    table = TabulatedReference(motion2, DT, plan.offset.shape[0] - 1).table + plan.offset
    d = mujoco.MjData(plant.model)
    d.qpos[:] = plant.data.qpos
    d.qpos[plant.qadr] = table[k, 0]
    mujoco.mj_kinematics(plant.model, d)
    mujoco.mj_comPos(plant.model, d)
    d.qpos[plant.root[0] + 1] += plan.com[k, 1] - 0.01 - d.subtree_com[1, 1]  # the CoM 1 cm right of the plan
    offset = plan.offset.copy()
    corr(k, d, offset)
    dq = offset[k, 0, j] - plan.offset[k, 0, j]
    assert dq == pytest.approx(corr.sign * p.kp * -0.01, rel=1e-6)  # the CoM at rest: the velocity term 0
    assert np.array_equal(offset[k:k + corr.every, 0, j], plan.offset[k:k + corr.every, 0, j] + dq)  # the chunk's rows
    assert np.array_equal(offset[k + corr.every:], plan.offset[k + corr.every:])  # the rest: the plan's
    # the sign is the kinematics': -sign(dc_y/dq) by MuJoCo's subtree-CoM Jacobian at this pose (an oracle independent
    # of the plan, whose finite move the correction reads; the same for either stance foot)
    jac = np.zeros((3, plant.model.nv))
    mujoco.mj_jacSubtreeCom(plant.model, d, jac, 1)
    assert corr.sign == -np.sign(jac[1, plant.dadr[j]])
    d.qpos[plant.qadr[j]] += dq
    mujoco.mj_kinematics(plant.model, d)
    mujoco.mj_comPos(plant.model, d)
    assert d.subtree_com[1, 1] - (plan.com[k, 1] - 0.01) > 1e-3  # moved back toward the plan (+y)


def test_lift_law_is_off_by_default_and_takes_only_a_motion_that_lifts_a_foot():
    """:class:`LiftLaw`: off by default (the throw keeps the law as given, its plan without ``reach``); ``AUTO`` takes the
    lift law's ground (the contact constraint, the balance task, the angular rows at 3e8) and ``reach`` for a run whose
    plan lifts a foot, never with a law given (``contact_constraint`` set), and the wave, which lifts no foot, has no
    plan under it (its run as given: the stand's, the wave's and the pushes' arrays were compared bit for bit)."""
    from limbctl.control.ground import BalanceTask, ContactConstraint

    cfg = am.config(motion="throw", root=RootMode.PHYSICS)
    assert cfg.lift_law is am.LiftLaw.OFF and not am.lift_law_applies(cfg)
    assert am.balance_params(cfg) == cfg.balance and am.ground_params(cfg, True) is am.GROUND
    auto = am.config(motion="throw", root=RootMode.PHYSICS, lift_law=am.LiftLaw.AUTO)
    assert am.lift_law_applies(auto) and am.balance_params(auto).reach
    g = am.ground_params(auto, True)
    assert g is am.LIFT_GROUND and (g.contact_constraint, g.balance_task, g.angmom_weight) == (
        ContactConstraint.SOFT, BalanceTask.COM, 3e8)
    assert am.ground_params(auto, False) is am.GROUND
    given = am.config(motion="throw", root=RootMode.PHYSICS, lift_law=am.LiftLaw.AUTO,
                      contact_constraint=ContactConstraint.SOFT)
    assert not am.lift_law_applies(given)
    wave = am.config(motion="wave", root=RootMode.PHYSICS, lift_law=am.LiftLaw.AUTO)
    plant, _, motion, _ = am.build(wave)
    assert am.balance_plan(wave, plant, motion, motion.one_pass_duration())[0] is None
    with pytest.raises(LimbctlError, match="lift_law"):
        am.config(lift_law="auto")
    with pytest.raises(LimbctlError, match="lift_law=auto .* needs root=physics"):  # welded: no ground law to take
        am.config(motion="throw", lift_law=am.LiftLaw.AUTO)


def test_a_feedback_that_writes_nothing_leaves_the_run_as_without_it():
    """``simulate_skeleton``'s ``feedback`` hook (the lift law's lean correction runs through it): a feedback that
    writes no offset row, but reads the state as :class:`LeanCorrection` does (``mj_kinematics``, ``mj_comPos`` on the
    plant's data before each chunk), leaves every recorded array the same to the bit as the run without it, though the
    loop then runs in chunks of 3 periods: what the correction changes is the correction's alone. The wave on the
    ground, 30 periods (the avatar's ground kernel, compiled by ``limbctl precompile``)."""
    import mujoco

    from limbctl.loop import skeleton as skeleton_loop

    cfg = am.config(motion="wave", root=RootMode.PHYSICS, duration=0.03)

    class ReadsOnly:
        every = 3

        def __init__(self, model):
            self.model, self.calls = model, []

        def __call__(self, k, d, offset):
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_comPos(self.model, d)
            self.calls.append(k)

    def once(with_feedback):
        plant, controller, motion, reference = am.build(cfg)
        fb = ReadsOnly(plant.model) if with_feedback else None
        offset = np.zeros((int(round(cfg.duration / cfg.dt)) + 1, 3, len(plant.joint_names)))
        res = skeleton_loop.simulate_skeleton(plant, controller, reference, cfg.duration, cfg.dt,
                                              joint_names=plant.joint_names, ground=am.ground_params(cfg),
                                              offset=offset, feedback=fb)
        return res, fb

    plain, _ = once(False)
    read, fb = once(True)
    assert fb.calls == list(range(0, 31, 3))  # before each chunk of 3 periods, and the end instant (row 30)
    for name in ("position", "qd", "activation", "q_ref"):
        assert np.array_equal(getattr(plain, name), getattr(read, name)), name
    for name in ("root_q", "contact_force_applied"):
        assert np.array_equal(plain.ground[name], read.ground[name]), name
