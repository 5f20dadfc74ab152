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
    for root, mode in ((RootMode.PHYSICS, BalanceMode.COM_OVER_SUPPORT), (RootMode.FIXED, BalanceMode.COM_OVER_SUPPORT),
                       (RootMode.PHYSICS, BalanceMode.OFF)):
        cfg = am.config(motion="wave", root=root, balance=BalanceParams(mode=mode))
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
