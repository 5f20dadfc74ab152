"""Desired velocity, impedance by co-contraction, perturbations, motor noise and sweeps."""

import math

import numpy as np
import pytest

from limbctl.plants.activation import activation_step
from limbctl.control.controller import (Allocation, FeedbackLinearizingController, Linearization, PIDGains, allocate_pair,
                                holding_activation)
from limbctl.experiments import desired_velocity as dv
from limbctl.experiments import elbow_extension as ex
from limbctl.experiments import osu2004
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane
from limbctl.plants.muscle import MuscleParams, pair_terms
from limbctl.simulation import simulate
from limbctl.sweep import Backend
from limbctl.reference.targets import MinimumJerk, SmoothStep

SRS = MuscleParams(short_range_stiffness=23.4)


def _srs_limb(plane=GravityPlane.HORIZONTAL):
    return ElbowParams.table1(plane, flexor=SRS, extensor=SRS)


def _random_pairs(rng, n, spread):
    """``n`` random pair states ``(g1, g2, a1, a2, T)``: torque gains [N m], activations and a torque
    within ``spread`` [N m] of what the pair gives relaxing (tau 40 ms, dt 1 ms: E below)."""
    E = math.exp(-1e-3 / 0.04)
    for _ in range(n):
        g1, g2 = rng.uniform(5, 30), -rng.uniform(5, 30)
        a1, a2 = rng.uniform(0.05, 0.3, 2)
        yield g1, g2, a1, a2, g1 * a1 * E + g2 * a2 * E + rng.uniform(-spread, spread)


def test_cocontraction_leaves_net_torque_unchanged():
    rng = np.random.default_rng(5)
    dt, tau = 1e-3, 0.04
    E = math.exp(-dt / tau)
    for g1, g2, a1, a2, T in _random_pairs(rng, 1000, 0.2):
        base = allocate_pair(T, g1, g2, a1, a2, E, E, E, E, int(Allocation.SELECT))
        cc = allocate_pair(T, g1, g2, a1, a2, E, E, E, E, int(Allocation.SELECT), 0.35)
        if base[2] or cc[2]:
            continue
        torque = [g1 * activation_step(a1, r[0], dt, tau, tau) + g2 * activation_step(a2, r[1], dt, tau, tau)
                  for r in (base, cc)]
        # both excite (co-contraction), yet the torque is the same: algebra, rounding x 1/(1-E) ~ 40
        assert min(cc[0], cc[1]) > 0
        assert torque[1] == pytest.approx(torque[0], abs=1e-10)


def _hold(cfg_kw, seconds=1.0, q_deg=60.0):
    plant = ElbowPlant(_srs_limb(), math.radians(q_deg))
    plant.set_activation(holding_activation(plant))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3)
    for k, v in cfg_kw.items():
        getattr(ctl, k)[:] = v
    q = math.radians(q_deg)
    res = simulate(plant, ctl, SmoothStep(q, q, 20.0), seconds, 1e-3)
    return plant, res


def _measured_stiffness(plant, delta_deg=0.1):
    """Impose +-delta on the joint with activations and cross-bridge state frozen; K = -d tau / d q."""
    p, q = plant.pair_rows[0], plant.q[0]
    la1, la2 = plant._la[0]
    a = plant.activation

    def torque(qq):
        g1, g2, f1, f2 = pair_terms(qq, 0.0, p, la1, la2)
        return 0.03 * (f1 + a[0] * g1) - 0.03 * (f2 + a[1] * g2)

    d = math.radians(delta_deg)
    return -(torque(q + d) - torque(q - d)) / (2 * d)


@pytest.mark.parametrize("target", [20.0, 40.0])
def test_target_stiffness_is_met_and_measured(target):
    plant, res = _hold({"stiffness": target})
    assert not res.saturated[-100:].any() and not res.stiffness_unreachable[-100:].any()
    computed = plant.joint_stiffness()[0]
    measured = _measured_stiffness(plant)
    # the allocation solves for the target exactly (1e-6 relative); the imposed +-0.1 deg stays in the
    # cross-bridges' elastic range (0.04 % strain < 1 %), so the measurement matches the model to 5 %
    assert computed == pytest.approx(target, rel=1e-6)
    assert measured == pytest.approx(computed, rel=0.05)


def test_unreachable_stiffness_is_reported_not_clipped():
    # without short-range stiffness the antagonists' force-length slopes cancel: co-contraction cannot stiffen
    res = ex.run(ex.config(stiffness=30.0))
    s = ex.summarize(res)
    assert res.stiffness_unreachable[-300:].all()  # flagged throughout the hold
    assert s["stiffness_unreachable_fraction"] > 0.5
    assert s["saturated_fraction"] == 0.0  # and nothing was forced: no excitation clipped
    assert s["stiffness_at_hold_N_m_rad"] < 10.0


def test_stiffness_capped_at_full_excitation_is_not_saturation():
    # an unreachable target lifts the pair until one muscle is fully excited: e = 1 in exact
    # arithmetic. That is reported as unreachable; it must not be flagged saturated on the last
    # bit (before SAT_TOL it often was), which would freeze the integral at random
    rng = np.random.default_rng(3)
    E = math.exp(-1e-3 / 0.04)
    for g1, g2, a1, a2, T in _random_pairs(rng, 2000, 0.01):  # torques the pulling muscle can give
        dk1, dk2 = rng.uniform(50, 150, 2)
        e1, e2, sat, unreachable = allocate_pair(T, g1, g2, a1, a2, E, E, E, E, int(Allocation.SELECT), 0.0,
                                                 1e6, dk1, dk2, 1.0)
        assert unreachable and not sat
        assert max(e1, e2) == pytest.approx(1.0, abs=1e-12) and 0.0 <= min(e1, e2) <= 1.0


def test_higher_stiffness_reduces_deviation_under_a_pulse():
    devs = []
    for cc in (0.0, 0.1, 0.3):
        plant = ElbowPlant(_srs_limb(), math.radians(41))
        plant.set_activation(holding_activation(plant, cc))
        ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3)
        ctl.cocontraction[:] = cc
        q = math.radians(41)
        res = simulate(plant, ctl, SmoothStep(q, q, 20.0), 0.6, 1e-3,
                       external_torque=lambda t: [0.5 if 0.2 <= t < 0.22 else 0.0])
        devs.append(np.degrees(np.abs(res.position - res.q_ref)).max())
    # monotone, and 5 % less at the highest level: the feedback linearization cancels most of the
    # muscles' intrinsic impedance (it inverts them), so the gain is modest (measured 0.51 -> 0.46 deg)
    assert devs[0] > devs[1] > devs[2]
    assert devs[2] < 0.95 * devs[0]


def test_planned_linearization_equals_measured_on_the_plan():
    # with the limb exactly on its reference the two inversions see the same muscle state, so
    # they give the same excitations (identical arithmetic); off the plan they differ
    q = math.radians(70.0)
    out = {}
    for lin in Linearization:
        plant = ElbowPlant(_srs_limb(), q)
        plant.set_activation(holding_activation(plant, 0.1))
        ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3, linearization=lin)
        ctl.cocontraction[:] = 0.1
        res = [ctl.update(plant, [q + dq], [0.0], [0.0]) for dq in (0.0, 0.002)]
        assert not any(r.saturated.any() for r in res)
        out[lin] = [r.excitation for r in res]
    np.testing.assert_array_equal(out[Linearization.PLANNED][0], out[Linearization.MEASURED][0])
    assert np.max(np.abs(out[Linearization.PLANNED][1] - out[Linearization.MEASURED][1])) > 1e-3


def test_planned_commands_let_cocontraction_reject_a_pulse():
    # inverted along the plan, the muscles' own impedance meets the deviation: co-contraction 0.3
    # cuts the deviation under a 0.5 N m, 20 ms pulse by more than half (measured 0.41 -> 0.12 deg);
    # the paper's inversion at the measured state cancels that impedance (0.51 -> 0.46 deg, above)
    devs = {}
    for lin in Linearization:
        for cc in (0.0, 0.3):
            plant = ElbowPlant(_srs_limb(), math.radians(41))
            plant.set_activation(holding_activation(plant, cc))
            ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3, linearization=lin)
            ctl.cocontraction[:] = cc
            q = math.radians(41)
            res = simulate(plant, ctl, SmoothStep(q, q, 20.0), 0.6, 1e-3,
                           external_torque=lambda t: [0.5 if 0.2 <= t < 0.22 else 0.0])
            devs[lin, cc] = np.degrees(np.abs(res.position - res.q_ref)).max()
    planned = devs[Linearization.PLANNED, 0.3] / devs[Linearization.PLANNED, 0.0]
    measured = devs[Linearization.MEASURED, 0.3] / devs[Linearization.MEASURED, 0.0]
    assert planned < 0.5 and measured > 0.85, devs


def test_planned_commands_track_a_minimum_jerk_move():
    # off the plan only through the first-order terms the feedback then corrects: the paper's
    # move in 0.5 s is tracked within 0.1 deg RMS without noise (measured 0.02 deg)
    q0, q1 = math.radians(97.0), math.radians(41.0)
    plant = ElbowPlant(_srs_limb(), q0)
    plant.set_activation(holding_activation(plant))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0), 1e-3,
                                        linearization=Linearization.PLANNED)
    res = simulate(plant, ctl, MinimumJerk(q0, q1, 0.5), 0.8, 1e-3)
    assert np.degrees(np.sqrt(np.mean((res.position - res.q_ref) ** 2))) < 0.1
    assert not res.saturated.any()


def test_osu_endpoint_variability_under_both_inversions():
    # what the study finds (README), on fewer trials: co-contraction 0.05 -> 0.2 raises the endpoint
    # SD under both inversions (the noise grows ~3x, as the stiffness does, 21 -> 66 N m/rad), far
    # less when the muscles' impedance acts (planned) than when the controller cancels it. With these
    # seeds (the same noise draws at both levels): planned 0.0227 -> 0.0319 deg (1.40x, paired 95 % CI
    # 1.28-1.57x), measured 0.095 -> 0.293 deg (3.10x)
    r = osu2004.run(osu2004.config(levels=(0.05, 0.2), trials=40), Backend.PROCESSES, progress=False)
    p, m = r["planned"], r["measured"]
    grow_p = p["endpoint_sd_deg"][1] / p["endpoint_sd_deg"][0]
    grow_m = m["endpoint_sd_deg"][1] / m["endpoint_sd_deg"][0]
    assert grow_m > 2.0 and 1.0 < grow_p < 0.6 * grow_m, (grow_p, grow_m)
    assert np.all(p["endpoint_sd_deg"] < m["endpoint_sd_deg"])  # the impedance does reduce the scatter
    assert p["cost_sum_sq_activation"][1] > 5 * p["cost_sum_sq_activation"][0]
    # the rise is significant on paired trials: the bootstrap CI of the ratio lies above 1
    assert p["endpoint_sd_ratio_ci95"][1, 0] > 1.0, p["endpoint_sd_ratio_ci95"]


def test_osu_levels_share_their_noise_draws():
    # common random numbers: trial i draws the same noise at every level, so two equal levels give
    # the same endpoints bit for bit, and their SD ratio is exactly 1 in every bootstrap resample
    r = osu2004.run(osu2004.config(levels=(0.1, 0.1), trials=3, linearizations=(Linearization.PLANNED,)),
                    Backend.SERIAL, progress=False)["planned"]
    np.testing.assert_array_equal(r["endpoints_deg"][0], r["endpoints_deg"][1])
    assert np.all(r["endpoint_sd_ratio_ci95"][1] == 1.0)


@pytest.mark.parametrize("ki_on", [True, False], ids=["pid", "pd"])
def test_integral_action_removes_steady_error_under_load(ki_on):
    plant = ElbowPlant(ElbowParams.table1(GravityPlane.VERTICAL), math.radians(60))
    plant.set_activation(holding_activation(plant))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(20.0, integral=ki_on), 1e-3)
    q = math.radians(60)
    res = simulate(plant, ctl, SmoothStep(q, q, 20.0), 2.0, 1e-3, external_torque=lambda t: [1.0 if t >= 0.2 else 0.0])
    err = abs(math.degrees(res.position[-1, 0] - q))
    if ki_on:
        assert err < 0.01  # the integral cancels the unknown load (triple pole at -20: settled by 2 s)
    else:
        # a PD loop keeps tau / (I kp) = 1 / (0.013 * 400) rad = 11 deg (less the muscles' own stiffness)
        assert err > 1.0


def test_minimum_jerk_tracked_and_triphasic():
    results = dv.run(dv.config())
    for T, res, s in results:
        assert s["rms_tracking_error_deg"] < 1.0
        assert s["saturated_fraction"] == 0.0
        assert s["bursts"]["triphasic"], T
        ag = s["bursts"]["agonist_bursts"]
        an = s["bursts"]["antagonist_bursts"]
        # the braking burst sits between the two agonist bursts, inside the move
        assert ag[0]["onset_s"] < an[0]["onset_s"] < ag[-1]["onset_s"] <= T


def test_csv_reference_is_tracked(tmp_path):
    t = np.linspace(0, 0.8, 81)
    q = 97 - 56 * (10 * (t / 0.8) ** 3 - 15 * (t / 0.8) ** 4 + 6 * (t / 0.8) ** 5)
    path = tmp_path / "ref.csv"
    path.write_text("t_s,q_deg\n" + "\n".join(f"{a},{b}" for a, b in zip(t, q)) + "\n")
    # a start and target unlike the CSV's: the CSV decides both
    res = ex.run(ex.config(reference_csv=str(path), duration=1.0, start_deg=60.0, target_deg=120.0))
    mid = int(0.4 / res.dt)
    qcsv = np.interp(0.4, t, q)
    # tracked mid-move within 0.1 deg (the same bound as the minimum-jerk moves), and it ends at 41 deg
    assert abs(np.degrees(res.position[mid, 0]) - qcsv) < 0.1
    assert abs(np.degrees(res.position[0, 0]) - 97.0) < 1e-9 and abs(np.degrees(res.position[-1, 0]) - 41.0) < 0.05
    assert res.meta["reference"] == "csv" and res.meta["target_deg"] == pytest.approx(41.0)


def test_sweep_identical_across_backends():
    cfg = osu2004.config(levels=(0.0, 0.1), trials=3)
    serial = osu2004.run(cfg, Backend.SERIAL, progress=False)
    procs = osu2004.run(cfg, Backend.PROCESSES, progress=False)
    for lin in ("planned", "measured"):  # seed for seed, bit for bit
        np.testing.assert_array_equal(serial[lin]["endpoints_deg"], procs[lin]["endpoints_deg"])
    # with 3 trials a ninth of the bootstrap resamples repeat one trial: they are left out, not NaN
    assert np.isfinite(serial["planned"]["endpoint_sd_ratio_ci95"]).all()
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        dask = osu2004.run(cfg, Backend.DASK, lc.scheduler_address, progress=False)
    for lin in ("planned", "measured"):
        np.testing.assert_array_equal(serial[lin]["endpoints_deg"], dask[lin]["endpoints_deg"])


def test_planned_linearization_needs_muscles_it_can_evaluate_off_state():
    from limbctl.errors import LimbctlError

    plant = ElbowPlant(_srs_limb(), 1.0)
    with pytest.raises(LimbctlError, match="give q, qd and anchors, or none"):
        plant.muscle_gains(q=[1.0], qd=[0.0])
    with pytest.raises(LimbctlError, match="qd must be finite"):
        plant.muscle_gains([1.0], [np.nan], plant.anchors)
    with pytest.raises(LimbctlError, match=r"anchors must have shape \(1, 2\)"):
        plant.muscle_gains([1.0], [0.0], np.zeros(2))
    # MuJoCo's own muscles cannot be evaluated away from the simulated state
    from limbctl.peers.mujoco_elbow import elbow_plant

    native = elbow_plant(ElbowParams.table1(GravityPlane.HORIZONTAL), 1.0, 1e-3)
    with pytest.raises(LimbctlError, match="native muscles are evaluated at the simulated state only"):
        FeedbackLinearizingController(native, PIDGains.critically_damped(20.0), 1e-3,
                                      linearization=Linearization.PLANNED).update(native, [1.0], [0.0], [0.0])
