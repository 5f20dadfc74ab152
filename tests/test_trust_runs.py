"""Runs that blow up or cannot mean anything never pass as results (issue 10, section 1).

Each test here failed on the code before it: an avatar whose MuJoCo state blew up and was reset
went on and exited 0; a CSV reference with NaN derivatives drove the limb anywhere; control
periods the discrete loop cannot be stable at ran to a wrong end with "saturated 0.000"; Numba's
first compile was read as the simulation's speed; a long avatar run died in a MemoryError.
"""

import json

import numpy as np
import pytest
from conftest import slow_first_call

from limbctl.cli import main
from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.experiments import avatar_motion as am
from limbctl.perturbations import parse


# --- avatar divergence ---------------------------------------------------------------------

@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_avatar_push_that_blows_up_is_refused(compiled):
    # 1e6 N on the hand (0.4 kg) for 50 ms: thousands of rad/s within a period. The old loops
    # only checked finiteness, and MuJoCo had reset the data to the start pose, so the run
    # went on and reported a recovery.
    cfg = am.config(motion="wave", duration=0.2, compiled=compiled,
                    perturbations=parse("push:hand_r:0.05:0.05:0,1e6,0", 0.2))
    with pytest.raises(SimulationDiverged, match=r"state diverged at t=0\.0[5-9]\d* s \(.*\); state at t="):
        am.run(cfg)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_avatar_mujoco_reset_is_seen(compiled):
    # 1e13 N gives an acceleration above MuJoCo's 1e10 limit at once: MuJoCo warns, resets its
    # data to a sound-looking state, and only its warning counter shows it.
    cfg = am.config(motion="wave", duration=0.1, compiled=compiled,
                    perturbations=parse("push:hand_r:0.05:0.01:0,1e13,0", 0.1))
    with pytest.raises(SimulationDiverged, match=r"MuJoCo: NaN, inf or huge value in qacc"):
        am.run(cfg)


def test_animate_that_diverges_writes_nothing_and_no_mujoco_log(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # MuJoCo's log file would land in the working directory
    code = main(["animate", "--no-video", "--duration", "0.2", "--perturb", "pulse:0.05:0.05:elbow_flex_r=1e6",
                 "--out", "o"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "state diverged at t=" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # neither the output set nor MUJOCO_LOG.TXT


# --- the reference CSV -------------------------------------------------------------------------

ELBOW_RANGE = (0.0, np.radians(150.0))
GOOD_ROWS = "0,97,0\n0.5,69,-100\n1.0,41,0\n"


def _csv(tmp_path, text: str | bytes, name="ref.csv"):
    p = tmp_path / name
    (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return p


@pytest.mark.parametrize("body, message", [
    ("t_s,q_deg,qdot_deg_s\n0,97,0\n0.5,69,nan\n1.0,41,0\n", r"qdot_deg_s on line 3 must be finite, got 'nan'"),
    ("t_s,q_deg,qddot_deg_s2\n0,97,0\n0.5,69,inf\n1.0,41,0\n", r"qddot_deg_s2 on line 3 must be finite"),
    ("t_s,q_deg,qdot_deg_s\n0,97,0\n0.5,69,\n1.0,41,0\n", r"qdot_deg_s on line 3 must be a number, got ''"),
    ("t_s,q_deg\n0,97\n0.5,69\n0.4,41\n", r"t_s must be strictly increasing; line 4 has 0.4 s after 0.5 s"),
    ("t_s,q_deg\n0,97\n", r"needs at least 2 data rows, got 1"),
    ("time,angle\n0,97\n1,41\n", r"no column t_s, q_deg .*the header has 'time', 'angle'"),
    # issue 17: a row with more values than the header was read, its extra value dropped silently
    ("t_s,q_deg\n0,97,5\n1,41\n", r"line 2 has 3 cells, more than the header's 2 \(t_s, q_deg\)"),
    # issue 17: a spline through rows 1e300 s apart overflowed inside scipy (a traceback)
    ("t_s,q_deg\n0,40\n1e300,41\n", r"t_s steps from 1e\+300 to 1e\+300 s .* overflow the cubic spline"),
    ("t_s,q_deg\n0,40\n1e-300,41\n", r"t_s steps from 1e-300 to 1e-300 s .* overflow the cubic spline"),
])
def test_reference_csv_checks_every_column_it_reads(tmp_path, body, message):
    from limbctl.reference.targets import CsvReference

    # the old reader checked only t_s and q_deg: NaN derivatives were interpolated into the
    # feedforward, zeroing every excitation (the limb drifted to 93 deg)
    with pytest.raises(LimbctlError, match=message):
        CsvReference(_csv(tmp_path, body), ELBOW_RANGE)


def test_reference_csv_that_is_not_text_is_one_line(tmp_path):
    from pathlib import Path

    from limbctl.reference.targets import CsvReference

    png = (Path(__file__).parents[1] / "docs" / "figures" / "fig1_position_horizontal.png").read_bytes()
    with pytest.raises(LimbctlError, match=r"not UTF-8 text") as exc:
        CsvReference(_csv(tmp_path, png, "fig.png"), ELBOW_RANGE)
    assert "\n" not in str(exc.value)


def test_reference_csv_with_bom_and_spaced_headers_is_read(tmp_path):
    from limbctl.reference.targets import CsvReference

    # a spreadsheet's export: UTF-8 byte-order mark, spaces after the commas of the header
    path = _csv(tmp_path, "\ufeff t_s , q_deg , qdot_deg_s\n" + GOOD_ROWS.replace(",", ", "))
    ref = CsvReference(path, ELBOW_RANGE)
    q, qd, _ = ref(0.5)
    assert np.degrees(q[0]) == pytest.approx(69.0, abs=1e-9)  # the sample itself, to rounding
    assert np.degrees(qd[0]) == pytest.approx(-100.0, abs=1e-9)  # read from qdot_deg_s, not the spline


# --- runs that cannot reach their target ------------------------------------------------------

def test_loop_matrix_is_the_sampled_loop():
    # the one-period map of limbctl.stability against a fine integration of the same loop: the
    # acceleration blends the last command into the new one along the activation's exponential
    from limbctl.stability import loop_matrix

    kp, kd, ki, dt, tau = 1200.0, 60.0, 8000.0, 0.02, 0.04
    x = np.array([0.3, -2.0, 0.01, 5.0])  # q, qd, z, v_{k-1}
    v = -kp * x[0] - kd * x[1] + ki * x[2]
    n = 20000
    h = dt / n
    q, qd = x[0], x[1]
    E = np.exp(-dt / tau)
    for i in range(n):
        s = (i + 0.5) * h
        w = x[3] + (v - x[3]) * (1 - np.exp(-s / tau)) / (1 - E)
        q += h * qd + 0.5 * h * h * w
        qd += h * w
    want = np.array([q, qd, x[2] - dt * x[0], v])
    # midpoint rule on 20000 substeps: error ~ (dt/n)^2, far below 1e-9 of the state
    np.testing.assert_allclose(loop_matrix(kp, kd, ki, dt, tau) @ x, want, rtol=1e-9, atol=1e-12)



def test_loop_matrix_with_actearly_uses_the_force_at_the_step_end():
    """MuJoCo's ``actearly``: a step's force uses the activation the step reaches. With one Euler step
    per period the law's ``a'`` acts at once, so the period is ``qd' = qd + dt v_k``, ``q' = q + dt qd'``
    (no term in the last command ``v_{k-1}``); without it, ``qd' = qd + dt v_{k-1}``."""
    from limbctl.stability import loop_matrix, spectral_radius

    kp, kd, ki, dt, tau = 1200.0, 60.0, 8000.0, 0.002, 0.01
    v = np.array([-kp, -kd, ki, 0.0])
    A = loop_matrix(kp, kd, ki, dt, tau, n_sub=1, early=True)
    qd = np.array([0.0, 1.0, 0.0, 0.0]) + dt * v
    np.testing.assert_allclose(A[1], qd, rtol=1e-15, atol=0)  # one rounding of the same sums
    np.testing.assert_allclose(A[0], np.array([1.0, 0.0, 0.0, 0.0]) + dt * qd, rtol=1e-15, atol=1e-18)
    late = loop_matrix(kp, kd, ki, dt, tau, n_sub=1)
    np.testing.assert_array_equal(late[1], [0.0, 1.0, 0.0, dt])  # the last command alone
    # less delay, a wider bound: at wn dt = 0.3 the late loop is unstable, the early one is not
    g = (3 * 150.0**2, 3 * 150.0, 150.0**3)
    assert spectral_radius(*g, dt, {tau}, n_sub=1) > 1.0 > spectral_radius(*g, dt, {tau}, n_sub=1, early=True)

def test_stability_bound_matches_the_plants():
    from conftest import make_loop

    from limbctl.plants.limb import GravityPlane
    from limbctl.simulation import simulate
    from limbctl.stability import check_control_period
    from limbctl.reference.targets import SmoothStep

    taus = {0.04}
    g = lambda w: (3 * w * w, 3 * w, w ** 3)  # noqa: E731 - critically damped gains
    # the bounds quoted in the README: wn dt < 0.4918 (elbow, Table 1 tau at 20 rad/s), 0.2536 (avatar)
    with pytest.raises(LimbctlError, match=r"wn\*dt < 0\.4918 .* use --dt < 0\.02459 s"):
        check_control_period(*g(20.0), 0.025, taus, wn=20.0)
    assert check_control_period(*g(20.0), 0.0245, taus, wn=20.0) < 1.0
    with pytest.raises(LimbctlError, match=r"wn\*dt < 0\.2536 .* use --dt < 0\.01268 s"):
        check_control_period(*g(20.0), 0.0127, taus, n_sub=1, wn=20.0)

    # and the elbow itself: a 1 deg step decays at 20 ms, keeps oscillating at 30 ms
    def tail_error(dt):
        plant, ctl = make_loop(GravityPlane.HORIZONTAL, 61.0, dt=dt)
        res = simulate(plant, ctl, SmoothStep(np.radians(61.0), np.radians(60.0), 20.0), 240 * dt, dt)
        e = np.abs(np.degrees(res.position[:, 0]) - 60.0)
        return e[-len(e) // 4:].max()
    assert tail_error(0.02) < 1e-3  # measured 1e-8 deg after 5 s
    assert tail_error(0.03) > 0.1  # measured 0.8 deg: the loop the check refuses does not settle


@pytest.mark.parametrize("argv", [["reproduce", "--dt", "1"], ["reproduce", "--dt", "0.05"],
                                  ["animate", "--dt", "0.015", "--no-video"]])
def test_unstable_control_period_is_refused(tmp_path, capsys, argv):
    # the old code ran them: --dt 1 never moved, --dt 0.05 ended 6 deg short, the avatar at 15 ms
    # saturated with 44 deg errors, each with exit 0
    out = tmp_path / "o"
    assert main(argv + ["--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--dt" in err and "--wn" in err and "stable only for wn*dt <" in err
    assert not out.exists()


def test_pd_controller_runs_and_settles_and_an_unstable_pd_is_refused(tmp_path, capsys):
    # issue 17 item 1: with --ki 0 the integral's pole at 1 (unobservable in q) was counted, and
    # every PD was refused ("largest pole modulus 1 >= 1; these gains need --dt < 1e-07 s")
    from limbctl.stability import spectral_radius

    out = tmp_path / "pd"
    pd = ["simulate", "--start-deg", "70", "--target-deg", "73", "--kp", "144", "--kd", "24", "--ki", "0",
          "--gravity", "vertical"]
    assert main(pd + ["--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["reached_target"] and s["final_error_deg"] < 1e-3  # measured 3e-7 deg: it settles
    assert s["settling_time_s"] < 0.5  # measured 0.376 s (poles at -12 rad/s, a double pole)
    # the joint's own modes are judged: inside at 1 ms, outside at 0.1 s (measured 0.989 and 1.135)
    assert spectral_radius(144.0, 24.0, 0.0, 1e-3, {0.04}) < 1.0
    assert spectral_radius(144.0, 24.0, 0.0, 0.1, {0.04}) > 1.0
    bad = tmp_path / "bad"
    assert main(pd + ["--dt", "0.1", "--out", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--ki 0: the discrete loop is unstable" in err
    assert "these gains need --dt < 0.0776" in err, err  # the PD's own bound, measured 0.07765 s
    assert not bad.exists()


def test_absurd_control_period_is_one_line_with_the_true_bound():
    # issue 17 item 13: track --dt 1e300 overflowed the loop map (LinAlgError in spectral_radius); and
    # a dt more than 1e4 times the bound was told a bound 1e4 times too large
    from limbctl.stability import check_control_period

    g = (1200.0, 60.0, 8000.0)  # critically damped at 20 rad/s
    for dt in (1e300, 1e3):
        with pytest.raises(LimbctlError, match=r"use --dt < 0\.01268 s") as exc:
            check_control_period(*g, dt, {0.04}, n_sub=1, wn=20.0)
        assert "\n" not in str(exc.value)


def test_run_short_of_its_target_or_out_of_range_is_flagged(tmp_path, capsys):
    # 0.1 s is too short for 97 -> 140 deg: the old summary said nothing
    out = tmp_path / "short"
    assert main(["simulate", "--start-deg", "97", "--target-deg", "140", "--duration", "0.1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    assert s["reached_target"] is False and s["final_error_deg"] > 20.0  # measured 29.1 deg short
    assert "warning: the run ends at" in text and "did not reach the target" in text
    assert s["left_range"] is None
    # a 100 N m step drives the elbow through its stop at 150 deg (to 171.8 deg at the end)
    out = tmp_path / "step"
    assert main(["simulate", "--start-deg", "97", "--target-deg", "140", "--perturb", "step:0.3:100",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    lr = json.loads((out / "summary.json").read_text())["left_range"]
    assert lr["range_deg"] == [0.0, 150.0] and lr["angle_deg"] > 170.0  # measured 180.0 deg at 0.327 s
    assert 0.3 < lr["t_s"] < 0.35  # it leaves soon after the step at 0.3 s (measured 0.308 s)
    assert "warning: the elbow left its range [0, 150] deg" in text


def test_avatar_run_cut_short_of_its_pose_is_flagged():
    cfg = am.config(motion="wave", duration=0.5)  # mid-way through the first 1 s move
    s = am.summarize(am.run(cfg)[0], cfg)
    assert s["reached_target"] is False and s["final_error_deg"] > 10.0
    assert s["left_range"] is None and "did not reach the pose" in s["warnings"][0]
    cfg = am.config(motion="wave")
    s = am.summarize(am.run(cfg)[0], cfg)
    assert s["reached_target"] is True and s["warnings"] == []  # one pass ends on the last pose (0.002 deg)


def test_looping_motion_that_ends_on_its_pose_is_not_flagged(tmp_path):
    # issue 17: at the end of a pass a `loop = true` motion moves on to its first pose at the final
    # instant, and that pose (50 deg away, played by no period of the run) was judged: "did not reach"
    path = tmp_path / "swing.toml"
    path.write_text('name = "swing"\nloop = true\n[[pose]]\nmove = 0.5\nhold = 0.1\njoints = { elbow_flex_r = 60 }\n'
                    '[[pose]]\nmove = 0.5\nhold = 0.1\njoints = { elbow_flex_r = 10 }\n')
    cfg = am.config(motion=str(path))  # one pass: 1.2 s, ending as the FSM loops back
    s = am.summarize(am.run(cfg)[0], cfg)
    assert s["reached_target"] is True and s["warnings"] == [], s["warnings"]
    assert s["final_error_deg"] < 0.1  # measured 0.032 deg from the last pose (10 deg)
    cfg = am.config(motion=str(path), duration=1.45)  # mid-way back to 60 deg on the second pass
    s = am.summarize(am.run(cfg)[0], cfg)
    assert s["reached_target"] is False and "did not reach the pose" in s["warnings"][0]


# --- memory -------------------------------------------------------------------------------------

@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_avatar_run_too_long_to_record_is_refused_before_allocating(compiled):
    # 1e5 s at 1 kHz would be a 286 GB record: the old loops died in a MemoryError traceback
    from limbctl.simulation import MAX_RECORD_BYTES, record_bytes_per_step

    cap = MAX_RECORD_BYTES // record_bytes_per_step(25, 50) - 1
    with pytest.raises(LimbctlError, match=rf"duration/dt = 1e\+08 control steps, .* capped at {cap:,} steps"):
        am.run(am.config(motion="wave", duration=1e5, compiled=compiled))


def test_motion_too_slow_to_record_is_one_line(tmp_path, capsys):
    motion = tmp_path / "slow.toml"
    motion.write_text('name = "slow"\n[[pose]]\nname = "up"\nmove = 1e9\njoints = { elbow_flex_r = 20 }\n')
    assert main(["animate", "--motion", str(motion), "--no-video", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "capped at 1,502,786 steps" in err  # 4 GiB / 2858 B
    assert not (tmp_path / "o").exists()


# --- first run: compile time apart from the simulation's speed -------------------------------

def test_first_call_cost_is_reported_apart_from_the_simulation(monkeypatch):
    from limbctl.experiments import elbow_extension as ex
    from limbctl.loop import skeleton as skeleton_loop

    # the old runs timed the first call with the simulation: a fresh install's Numba compile
    # made the throw "1x real time"
    monkeypatch.setattr(ex, "simulate", slow_first_call(ex.simulate, 0.5))
    s = ex.summarize(ex.run(ex.config(duration=0.2)))
    assert s["compile_load_s"] >= 0.5 and s["wall_s"] < 0.4  # the 0.2 s run steps in ~15 ms
    assert s["real_time_factor"] == pytest.approx(s["simulated_s"] / s["wall_s"], rel=1e-12)  # same numbers
    assert "Numba compile / cache load" in ex.summary_table(s)

    monkeypatch.setattr(skeleton_loop, "simulate_skeleton", slow_first_call(skeleton_loop.simulate_skeleton, 0.5))
    cfg = am.config(motion="wave", duration=0.5)
    s = am.summarize(am.run(cfg)[0], cfg)
    assert s["compile_load_s"] >= 0.5 and s["wall_s"] < 0.4  # 0.5 s of avatar steps in ~5 ms
    assert "Numba compile / cache load" in am.summary_table(s)

