"""The avatar on the ground (``--root physics``): its pelvis on a free joint, standing on its feet's contacts,
the Hill pairs' columns in the ground law's one allocation (issue 19 item 4)."""

import mujoco
import numpy as np
import pytest

from limbctl.control.ground import GroundParams, ResidualMode
from limbctl.errors import LimbctlError
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.models import avatar

DT = 1e-3


@pytest.fixture(scope="module")
def standing():
    """The avatar at q = 0 stood on the floor (SkeletonPlant.reset: lowered to where the feet's soft contacts
    carry m g at rest), its loop on the ground with residuals off (animation)."""
    plant = avatar.muscled_plant(pelvis=avatar.PelvisJoint.FREE, timestep=DT)
    return plant


def _run(plant, n, xfrc=None):
    plant.reset(np.zeros(plant.n_dof))
    mdl = plant.pairs_model()
    loop = MuscleLoop(mdl, LawParams(dt=DT), ground=GroundParams(residuals=ResidualMode.OFF))
    state = loop.start(d=plant.data)
    ref = np.zeros((n, 3, mdl.n_c))
    return loop, state, loop.advance(state, ref, xfrc=xfrc)


def test_standing_avatar_carries_its_weight_on_its_feet(standing):
    """0.5 s standing at q = 0, holding the start pose: no fall; the contacts MuJoCo applied carry m g on
    average (the root's mean vertical acceleration is ~0; 1 %: the soft contacts' settling, measured 1e-6
    over 2 s); the first period's plan is the stance the muscles start from (pair_law.standing_contacts:
    the root balanced, so nothing gives way); every joint within 0.5 deg (measured 0.15 deg over 2 s) and
    the pelvis within 1 mm of its start (measured 0.16 mm, the settling into the soft contacts)."""
    m = standing.model
    loop, state, res = _run(standing, 500)
    bw = mujoco.mj_getTotalmass(m) * 9.81
    assert state.fell is None and len(res) == 500
    assert res.contact_rows[0] == 32  # 4 corners of each foot's box, 4 pyramid edges each
    assert abs(res.contact_force_applied[:-1, 2].mean() - bw) < 0.01 * bw
    np.testing.assert_allclose(res.contact_force[0, 2], bw, rtol=1e-4)  # the solver's tolerance on the root rows
    assert np.abs(res.root_wrench).max() < 1.0  # N, N m: the root never gives way standing (measured ~1e-9)
    # the plan is m (g + a_z), a_z the root's PID lifting it back from the 0.16 mm of settling (kp 1200/s^2 and
    # its integral): within 5 % of m g (measured 3.0 %, 21 N); the applied force is MuJoCo's, m g
    assert np.all(np.abs(res.contact_force[:, 2] - bw) < 0.05 * bw)
    assert np.degrees(np.abs(res.position - res.q_ref)).max() < 0.5
    assert np.linalg.norm(res.root_q[:, :3] - res.root_q[0, :3], axis=1).max() < 0.001
    assert not res.saturated.any()


def test_a_push_is_recovered_and_a_harder_one_is_reported_as_a_fall(standing):
    """A 150 N push forward on the pelvis for 0.1 s (15 N s on 73 kg) at 0.2 s: no fall within 1 s (measured
    2.2 deg at most, back within 0.5 deg 1.5 s after; the pelvis 1.3 cm at most).
    600 N on the torso for 0.2 s (120 N s, 1.6 m/s): the body topples, the fall (the pelvis 45 deg from its
    start pose, GroundParams.fall_turn_deg) ends the run at its time (measured 0.47 s after the push's onset),
    with the rows up to it; the fallen state cannot go on."""
    m = standing.model
    n = 1000
    xf = np.zeros((n, m.nbody, 6))
    xf[200:300, m.body("pelvis").id, 0] = 150.0
    _, state, res = _run(standing, n, xf)
    assert state.fell is None and len(res) == n
    assert np.abs(res.root_wrench[200:300, :3]).max() > 10.0  # N: the push's root wrench is reported unmet
    xf[:] = 0.0
    xf[200:400, m.body("torso").id, 0] = 600.0
    loop, state, res = _run(standing, n, xf)
    assert state.fell is not None and 0.2 < state.fell < 1.0
    assert res.fell == state.fell and len(res) == round(state.fell / DT)
    with pytest.raises(LimbctlError, match="fallen"):
        loop.advance(state, np.zeros((1, 3, standing.n_dof)))


def test_the_ground_without_contacts_is_refused_in_one_line():
    """A free pelvis whose feet cannot touch the floor (their contype and conaffinity cleared): one line,
    naming why (plants.floor.ground_note)."""
    plant = avatar.muscled_plant(pelvis=avatar.PelvisJoint.FREE, timestep=DT)
    m = plant.model
    for g in avatar.FOOT_GEOMS:
        m.geom_contype[m.geom(g).id] = m.geom_conaffinity[m.geom(g).id] = 0
    with pytest.raises(LimbctlError, match="no contacts") as e:
        MuscleLoop(plant.pairs_model(), LawParams(dt=DT), ground=GroundParams(residuals=ResidualMode.OFF))
    assert "\n" not in str(e.value)


def test_root_mode_is_checked():
    from limbctl.experiments import avatar_motion as am
    from limbctl.reference.retarget import RootMode

    with pytest.raises(LimbctlError, match="root must be fixed or physics"):
        am.config(root=RootMode.FOLLOW)
    with pytest.raises(LimbctlError, match="root must be one of"):
        am.config(root="physics")
    with pytest.raises(LimbctlError, match="pelvis must be one of"):
        avatar.build_model(pelvis="free")


def test_animate_root_physics_writes_the_root_and_refuses_it_on_a_model(tmp_path, capsys):
    """``animate --root physics``: the run's summary gives the root's record (0.2 s of the wave, no fall), its
    BVH's root channels follow the free pelvis; ``--root`` with ``--model`` is refused in one line, exit 2,
    nothing written."""
    import json

    from limbctl.cli import main

    out = tmp_path / "wave"
    assert main(["animate", "--motion", "wave", "--duration", "0.2", "--root", "physics", "--no-video", "--quiet",
                 "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["root"] == "physics" and s["fell_s"] is None
    # which law ran, and no contact-constraint records without the constraint
    assert (s["contact_constraint"], s["balance_task"]) == ("none", "none") and "joint_give_max_rad_s2" not in s
    assert abs(s["contact_vertical_bw"] - 1.0) < 0.01  # the applied contacts carry m g (as standing, above)
    assert max(s["max_error_deg"].values()) < 0.5
    frames = [ln.split() for ln in (out / "motion.bvh").read_text().split("MOTION")[1].splitlines()[3:]]
    assert abs(float(frames[0][1]) - 0.9157) < 1e-3  # m: the pelvis at its standing height (0.8 mm sunk)
    bad = tmp_path / "bad"
    assert main(["animate", "--model", "myo:elbow", "--motion", "myo_elbow", "--root", "physics",
                 "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--root" in err[0] and not bad.exists()


def test_what_the_ground_does_not_take_is_refused_not_dropped(standing, tmp_path, capsys):
    """On the ground the pairs' allocation has no stiffness or co-contraction rows: a nonzero target is refused in
    one line (it was silently dropped), 0 goes on; the Python-stepped loop is refused by the config, before any
    clip is read; the MuJoCo-model ground flags are refused on the avatar's track; a push on the free pelvis
    (welded, it is refused) is taken."""
    from limbctl.cli import main
    from limbctl.experiments import avatar_motion as am, mocap_track
    from limbctl.reference.retarget import RootMode

    plant = standing
    plant.reset(np.zeros(plant.n_dof))
    loop = MuscleLoop(plant.pairs_model(), LawParams(dt=DT), ground=GroundParams(residuals=ResidualMode.OFF))
    state = loop.start(d=plant.data)
    for set_target, what in ((loop.set_stiffness, "stiffness"), (loop.set_cocontraction, "co-contraction")):
        with pytest.raises(LimbctlError, match=f"{what}: Hill pairs on the ground") as e:
            set_target(state, 0.2)
        assert "\n" not in str(e.value)
        set_target(state, 0.0)  # off: nothing to drop
    for make in (am.config, mocap_track.config):
        with pytest.raises(LimbctlError, match="root physics runs compiled only"):
            make(root=RootMode.PHYSICS, compiled=False)
    clip = tmp_path / "clip.bvh"
    clip.write_text(mocap_track.synthetic_clip(0.2, 30.0))
    for flag in (["--contacts", "points"], ["--lookahead", "0.01"], ["--residual-bound", "0.05"],
                 ["--foot-lock", "on"]):
        out = tmp_path / "refused"
        assert main(["track", "--bvh", str(clip), "--root", "physics", *flag, "--out", str(out), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and flag[0] in err and "not the avatar" in err and not out.exists()
    out = tmp_path / "pushed"
    assert main(["track", "--bvh", str(clip), "--root", "physics", "--perturb", "push:pelvis:0.05:0.05:0,50,0",
                 "--no-video", "--quiet", "--out", str(out)]) == 0, capsys.readouterr().err


def test_contact_constraint_plans_the_forces_mujoco_applies(standing):
    """ContactConstraint.SOFT (the stance edges' force MuJoCo's soft contact's at the planned acceleration,
    f_k = D_k (aref_k - J_k qdd), ground.constraint_columns): standing 0.3 s at q = 0, the total contact force
    the allocation plans is the one MuJoCo applies after the step. Without the constraint the plan is
    m (g + a_z) with the root's PID in a_z, 21 N off MuJoCo's on average (README); with it the gap is the
    substep's drift of the state, measured 0.1 N mean / 13.6 N max (the first periods, from the balanced
    start's forces) over 2 s: bounded here at 2 N mean (the old plan's 21 N fails it) and 50 N at most. The
    joints still track within 0.05 deg (measured 0.026 deg over 2 s), every edge of both feet is in the
    stance (32), and the joints' acceleration give stays small (their rows dominate the cost)."""
    from limbctl.control.ground import ContactConstraint

    standing.reset(np.zeros(standing.n_dof))
    mdl = standing.pairs_model()
    n = 300
    ground = GroundParams(residuals=ResidualMode.OFF, contact_constraint=ContactConstraint.SOFT)
    loop = MuscleLoop(mdl, LawParams(dt=DT), ground=ground)
    state = loop.start(d=standing.data)
    res = loop.advance(state, np.zeros((n, 3, mdl.n_c)))
    assert state.fell is None and len(res) == n
    gap = np.linalg.norm(res.contact_force[:-1] - res.contact_force_applied[:-1], axis=1)
    assert gap.mean() < 2.0 and gap.max() < 50.0
    assert np.degrees(np.abs(res.position - res.q_ref)).max() < 0.05
    gw = state.ground_work
    assert int(gw.stance[:32].sum()) == 32 and res.contact_rows[-1] == 32
    assert np.abs(gw.joint_give).max() < 1.0  # rad/s^2 (measured ~1e-3 after the first periods)
    assert not res.saturated.any()


def test_contact_constraint_is_the_animation_modes():
    """SOFT needs residuals off and MuJoCo's contacts (one line, naming the parameter)."""
    from limbctl.control.ground import ContactConstraint

    with pytest.raises(LimbctlError, match="contact_constraint=soft"):
        GroundParams(residuals=ResidualMode.ON, contact_constraint=ContactConstraint.SOFT)
    with pytest.raises(LimbctlError, match="contact_constraint must be one of"):
        GroundParams(residuals=ResidualMode.OFF, contact_constraint="soft")
    with pytest.raises(LimbctlError, match="joint_give_weight"):
        GroundParams(residuals=ResidualMode.OFF, joint_give_weight=0.0)
