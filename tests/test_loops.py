"""Compiled loops equal the Python-stepped reference loops (one source of equations)."""

import math
import re
import shutil
import subprocess

import numpy as np
import pytest
from numba import njit

from limbctl import numba_util
from limbctl.loop import elbow as elbow_loop
from limbctl.loop import skeleton as skeleton_loop
from limbctl.control.controller import Allocation, FeedbackLinearizingController, Linearization, PIDGains, holding_activation
from limbctl.experiments import avatar_motion as am
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane, Integrator, pack
from limbctl.plants.muscle import CurveSet, MuscleParams
from limbctl.perturbations import parse as parse_perturbations
from limbctl.simulation import simulate
from limbctl.reference.targets import REF_SMOOTH, SmoothStep

WN, DT, N = 20.0, 1e-3, 1000
# The two paths call the same compiled kernels; they differ only in numpy's vs libm's exp for
# exp(-dt/tau) (<= 1 ulp) and in the order of a few additions. Amplified by 1/(1-E) ~ 40 in the
# inversion and by the loop, that stays far below 1e-9 rad over 1000 steps.
TOL = 1e-9


def _python_path(plane, integrator, q0=97.0, q1=41.0):
    plant = ElbowPlant(ElbowParams.table1(plane), math.radians(q0), integrator=integrator)
    plant.set_activation(holding_activation(plant))
    a0 = plant.activation.copy()
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(WN), DT)
    res = simulate(plant, ctl, SmoothStep(math.radians(q0), math.radians(q1), WN), N * DT, DT)
    return res, a0


def _compiled(plane, integrator, a0, q0=97.0, q1=41.0):
    g = PIDGains.critically_damped(WN)
    q = np.empty(N + 1)
    qd = np.empty(N + 1)
    e = np.empty((N + 1, 2))
    a = np.empty((N + 1, 2))
    s = np.empty(N + 1, dtype=np.bool_)
    bad = elbow_loop.run_single(pack(ElbowParams.table1(plane)), math.radians(q0), a0, REF_SMOOTH, math.radians(q0),
                             math.radians(q1), WN, np.array([g.kp, g.kd, g.ki]), DT, N, 2, int(Allocation.SELECT),
                             int(integrator), q, qd, e, a, s)
    assert bad == -1
    return q, qd, e, a, s


@pytest.mark.parametrize("integrator", list(Integrator), ids=lambda i: i.name.lower())
def test_single_limb_kernel_equals_reference_path(plane, integrator):
    res, a0 = _python_path(plane, integrator)
    q, qd, e, a, s = _compiled(plane, integrator, a0)
    np.testing.assert_allclose(q, res.position[:, 0], rtol=0, atol=TOL)
    np.testing.assert_allclose(qd, res.qd[:, 0], rtol=0, atol=1e3 * TOL)  # velocities ~ 1e3 x angles / s
    np.testing.assert_allclose(e, res.excitation, rtol=0, atol=1e-7)      # 1/(1-E) amplifies by ~40
    np.testing.assert_allclose(a, res.activation, rtol=0, atol=TOL)
    np.testing.assert_array_equal(s, res.saturated[:, 0])


def test_batch_kernel_equals_single_kernel():
    # three limbs with different planes, inertias, targets and gains, in one batch call
    params = [ElbowParams.table1(GravityPlane.HORIZONTAL), ElbowParams.table1(GravityPlane.VERTICAL),
              ElbowParams.table1(GravityPlane.VERTICAL, inertia=0.03)]
    starts, targets = np.radians([97.0, 60.0, 20.0]), np.radians([41.0, 100.0, 35.0])
    gains = np.array([[1200.0, 60.0, 8000.0], [300.0, 30.0, 1000.0], [1200.0, 60.0, 8000.0]])
    P = np.stack([pack(p) for p in params])
    a0 = np.zeros((3, 2))
    for integ in Integrator:
        qo, qdo, ao, sc = np.empty(3), np.empty(3), np.empty((3, 2)), np.empty(3, dtype=np.int64)
        assert elbow_loop.run_batch(P, starts, a0, REF_SMOOTH, starts, targets, WN, gains, DT, N, 2,
                                 int(Allocation.SELECT), int(integ), qo, qdo, ao, sc) == -1
        for i in range(3):
            q, qd, e, a, s = (np.empty(N + 1), np.empty(N + 1), np.empty((N + 1, 2)), np.empty((N + 1, 2)),
                              np.empty(N + 1, dtype=np.bool_))
            elbow_loop.run_single(P[i], starts[i], a0[i], REF_SMOOTH, starts[i], targets[i], WN, gains[i], DT, N, 2,
                               int(Allocation.SELECT), int(integ), q, qd, e, a, s)
            # same kernels; the batch scales one tabulated profile (q0 + D y) -> rounding only
            assert qo[i] == pytest.approx(q[-1], abs=1e-12)
            assert sc[i] == s[:-1].sum()
    # the loop reads the parameter rows without reference counts (numba_util.borrowed): only C order
    with pytest.raises(ValueError, match="C-contiguous"):
        elbow_loop.run_batch(np.asfortranarray(P), starts, a0, REF_SMOOTH, starts, targets, WN, gains, DT, N, 2,
                          int(Allocation.SELECT), 1, qo, qdo, ao, sc)


# The lane loop (run_batch with Euler and the pulling-muscle allocation) differs from the scalar kernels
# of run_single only in the muscles' exp: numba_util.exp_poly, within EXP_POLY_ULP = 2 ulp (a relative
# 4.4e-16) of libm's; the rest is the same arithmetic. With Euler the same muscle terms invert the muscles
# and drive the plant, so a relative error in them cancels in the angle to first order and shows in the
# activations as that relative error (a = a ed + dT/g). Per period that is ~1e-15 with the rounding; the
# closed loop contracts (poles at -20 rad/s), so over the task's 1000 periods it adds up at most linearly:
# 1e-12, relative to the move for angles and to the peak for velocities, absolute for activations [0, 1].
LANE_RTOL = 1e-12


@pytest.mark.parametrize("plane, curves, srs", [
    (GravityPlane.HORIZONTAL, CurveSet.THELEN, 0.0), (GravityPlane.VERTICAL, CurveSet.THELEN, 0.0),
    (GravityPlane.HORIZONTAL, CurveSet.DEGROOTE, 0.0), (GravityPlane.VERTICAL, CurveSet.THELEN, 23.4),
], ids=["horizontal", "vertical", "degroote", "short-range"])
def test_lane_batch_follows_single_limb_over_the_task(plane, curves, srs):
    """Each limb of the lane loop follows run_single's trajectory over the paper's 97 -> 41 deg task (and
    two other moves), within LANE_RTOL, read at several horizons (the batch returns final states)."""
    muscle = MuscleParams(short_range_stiffness=srs)
    params = [ElbowParams.table1(plane, curves=curves, flexor=muscle, extensor=muscle, inertia=i) for i in
              (0.054, 0.03, 0.08)]
    P = np.stack([pack(p) for p in params])
    starts, targets = np.radians([97.0, 60.0, 20.0]), np.radians([41.0, 100.0, 35.0])
    g = PIDGains.critically_damped(WN)
    gains = np.tile([g.kp, g.kd, g.ki], (3, 1))
    a0 = np.array([[0.05, 0.02], [0.0, 0.1], [0.03, 0.03]])
    traj = []
    for i in range(3):
        q, qd, e, a, s = (np.empty(N + 1), np.empty(N + 1), np.empty((N + 1, 2)), np.empty((N + 1, 2)),
                          np.empty(N + 1, dtype=np.bool_))
        assert elbow_loop.run_single(P[i], starts[i], a0[i], REF_SMOOTH, starts[i], targets[i], WN, gains[i], DT, N,
                                     2, int(Allocation.SELECT), int(Integrator.EULER), q, qd, e, a, s) == -1
        traj.append((q, qd, a, s))
    for k in (1, 100, 300, N):
        qo, qdo, ao, sc = np.empty(3), np.empty(3), np.empty((3, 2)), np.empty(3, dtype=np.int64)
        assert elbow_loop.run_batch(P, starts, a0, REF_SMOOTH, starts, targets, WN, gains, DT, k, 2,
                                    int(Allocation.SELECT), int(Integrator.EULER), qo, qdo, ao, sc) == -1
        for i, (q, qd, a, s) in enumerate(traj):
            assert abs(qo[i] - q[k]) <= LANE_RTOL * abs(targets[i] - starts[i]), (k, i)
            assert abs(qdo[i] - qd[k]) <= LANE_RTOL * np.abs(qd).max(), (k, i)
            np.testing.assert_allclose(ao[i], a[k], rtol=0, atol=LANE_RTOL)
            assert sc[i] == s[:k].sum()
    assert abs(math.degrees(qo[0]) - 41.0) < 1.0  # the task is done, not just agreed on


def _cached_object_code(fn, args):
    """The machine code (an ELF object) Numba's cache holds for the njit function ``fn`` called on
    ``args`` (compiled, or loaded from the cache, by that call), or None."""
    fn(*args)
    sig = tuple(fn.typeof_pyval(a) for a in args)
    cache = fn._cache
    data = cache._cache_file.load(cache._index_key(sig, fn.targetctx.codegen()))
    if data is None:
        return None
    _, kind, payload = data[0]  # CompileResult._reduce: the library as (name, "object", (ELF, bitcode))
    return payload[0] if kind == "object" else None


def test_lane_loop_is_vectorized(tmp_path):
    """The lane loop compiles to packed double arithmetic on vector registers (AVX2 ymm or AVX-512 zmm):
    what makes it the fast path. Read from the shipped kernel's machine code as Numba cached it (what
    ``limbctl precompile`` compiled; binutils' objdump disassembles it), or, without objdump, from a
    compile afresh (Numba shows no assembly of cached code; ~30 s)."""
    n = 16
    P = np.tile(pack(ElbowParams.table1(GravityPlane.HORIZONTAL)), (n, 1))
    qo, qdo, ao, sc = np.empty(n), np.empty(n), np.empty((n, 2)), np.empty(n, dtype=np.int64)
    g = PIDGains.critically_damped(WN)
    args = (P, np.full(n, 1.7), np.zeros((n, 2)), REF_SMOOTH, np.full(n, 1.7), np.full(n, 0.7), WN,
            np.tile([g.kp, g.kd, g.ki], (n, 1)), DT, 2, qo, qdo, ao, sc)
    objdump = shutil.which("objdump")
    elf = _cached_object_code(elbow_loop._lanes_thelen, args) if objdump else None
    if elf is not None:
        (tmp_path / "lanes.o").write_bytes(elf)
        asm = subprocess.run([objdump, "-d", "--no-show-raw-insn", str(tmp_path / "lanes.o")], capture_output=True,
                             text=True, check=True).stdout
    else:
        fn = njit(error_model="numpy")(elbow_loop._lanes_thelen.py_func)
        fn(*args)
        asm = fn.inspect_asm(fn.signatures[0])
    packed = re.findall(r"\bv(?:fn?m(?:add|sub)\d+|mul|add|sub|div)pd\s+[^\n]*%[yz]mm", asm)
    assert len(packed) > 100  # the period's ~150 float operations, most of them on 4 or 8 limbs at once


def test_euler_path_tracks_like_rk4():
    # the fast integrator is first order: same task, final angles within 0.01 deg, peaks within 5 %
    r_rk4, _ = _python_path(GravityPlane.HORIZONTAL, Integrator.RK4)
    r_eul, _ = _python_path(GravityPlane.HORIZONTAL, Integrator.EULER)
    assert abs(math.degrees(r_rk4.position[-1, 0] - r_eul.position[-1, 0])) < 0.01
    assert r_eul.excitation.max() == pytest.approx(r_rk4.excitation.max(), rel=0.05)


@pytest.mark.parametrize("perturb, lin", [
    (None, Linearization.MEASURED),
    ("push:hand_r:0.5:0.2:0,60,0;push:hand_r:1.2:0.1:0,0,5;pulse:0.7:0.05:elbow_flex_r=2", Linearization.MEASURED),
    ("push:hand_r:0.5:0.2:0,60,0", Linearization.PLANNED)], ids=["free", "pushed", "planned-pushed"])
def test_compiled_avatar_loop_equals_python_loop(perturb, lin):
    from limbctl.perturbations import parse

    perts = parse(perturb, 1.5) if perturb else ()
    kw = dict(motion="wave", duration=1.5, perturbations=perts, linearization=lin, short_range_stiffness=23.4 * (
        lin is Linearization.PLANNED))
    r_py, _, _ = am.run(am.config(compiled=False, **kw))
    r_c, _, _ = am.run(am.config(compiled=True, **kw))
    # identical kernels and MuJoCo calls in the same order; the compiled loop scales one shared
    # minimum-jerk profile (q0 + D y) where the Python reference evaluates each joint, so they
    # differ by rounding (1e-16 rad), which the 1/(1-E) ~ 40 of the inversion lifts to ~1e-12 in
    # the excitations. Angles to 1e-10 rad, excitations to 1e-9.
    for f, tol in (("position", 1e-10), ("qd", 1e-8), ("q_ref", 1e-12), ("excitation", 1e-9), ("activation", 1e-10),
                   ("force", 1e-6), ("target", 0.0)):
        np.testing.assert_allclose(getattr(r_c, f), getattr(r_py, f), rtol=0, atol=tol, err_msg=f)
    np.testing.assert_array_equal(r_c.saturated, r_py.saturated)


def test_avatar_loop_records_over_an_earlier_result():
    # `out=`: a second run writes into the first run's arrays and gives the very same numbers
    # (the same deterministic loop: exact equality), and a result of another length is refused
    from limbctl.errors import LimbctlError

    perts = parse_perturbations("pulse:0.7:0.05:elbow_flex_r=2", 1.2)
    cfg = am.config(motion="wave", duration=1.2, perturbations=perts)
    first, _, _ = am.run(cfg)
    fields = ("position", "qd", "q_ref", "qd_ref", "qdd_ref", "target", "excitation", "activation", "force", "torque",
              "external_torque", "saturated", "stiffness_unreachable")
    keep = {f: getattr(first, f).copy() for f in fields}
    for f in fields:  # stale contents must not leak into the next run: every row must be written again
        a = getattr(first, f)
        a[:] = True if a.dtype == np.bool_ else np.nan
    again, _, _ = am.run(cfg, out=first)
    assert again.position is first.position
    for f, want in keep.items():
        np.testing.assert_array_equal(getattr(again, f), want, err_msg=f)
    with pytest.raises(LimbctlError, match="out: a result of 1001 instants"):
        am.run(am.config(motion="wave", duration=1.0), out=again)
    with pytest.raises(LimbctlError, match="needs the compiled loop"):
        am.run(am.config(motion="wave", duration=1.2, compiled=False), out=again)


def test_borrowed_rows_read_the_array_of_any_dtype():
    # numba_util.borrowed aliases the argument's data without reference counts: its rows must read the
    # very numbers of the array, whatever its dtype (exact: integers and small sums)
    from numba import njit

    @njit
    def row_sums(P):
        B = numba_util.borrowed(P)
        out = np.zeros(B.shape[0])
        for i in range(B.shape[0]):
            r = B[i]
            for j in range(r.shape[0]):
                out[i] += r[j]
        return out

    for dtype in (np.float64, np.float32, np.int64):
        P = np.arange(40).reshape(8, 5).astype(dtype)
        np.testing.assert_array_equal(row_sums(P), P.sum(axis=1))
    with pytest.raises(ValueError, match="C-contiguous"):
        row_sums(np.arange(40.0).reshape(8, 5)[:, ::2])


def test_long_segments_go_in_chunks_with_the_same_result(monkeypatch):
    # simulate_skeleton hands the core loop at most SEGMENT_CHUNK periods at once (a bounded buffer of
    # reference rows); the state carried between chunks makes the cut invisible: exactly the same run

    cfg = am.config(motion="wave", duration=1.0)
    whole, _, _ = am.run(cfg, warm_up=False)
    monkeypatch.setattr(skeleton_loop, "SEGMENT_CHUNK", 37)
    cut, _, _ = am.run(cfg, warm_up=False)
    assert cut.scratch["ref"].shape[0] == 37
    for f in ("position", "qd", "q_ref", "excitation", "activation", "force", "torque", "saturated", "target"):
        np.testing.assert_array_equal(getattr(cut, f), getattr(whole, f), err_msg=f)


def test_time_advanced_poses_go_to_the_loop_in_one_advance(monkeypatch):
    # simulate_skeleton asks the FSM ahead where a pose moves on by time alone (whatever the state),
    # so wave's five timed poses after "raise" are one advance of the core loop, not five. The same
    # motion with those poses as "reached" with an infinite tolerance moves on at the very same
    # instants but must wait for the state at each: the two runs must agree to the bit, with fewer
    # advances when the FSM can be asked ahead.
    import dataclasses

    from limbctl.loop.muscle_loop import MuscleLoop
    from limbctl.reference.fsm import Advance
    from limbctl.reference.motion import MotionReference

    calls = []
    advance = MuscleLoop.advance

    def counted(self, *a, **kw):
        calls.append(1)
        return advance(self, *a, **kw)

    monkeypatch.setattr(MuscleLoop, "advance", counted)
    cfg = am.config(motion="wave", duration=3.0, perturbations=parse_perturbations("pulse:1.3:0.05:elbow_flex_r=2", 3.0))
    runs = {}
    for ahead in (True, False):
        plant, ctl, motion, ref = am.build(cfg)
        if not ahead:
            waits = tuple(p if p.advance is Advance.REACHED else
                          dataclasses.replace(p, advance=Advance.REACHED, tolerance=math.inf) for p in motion.phases)
            ref = MotionReference(dataclasses.replace(motion, phases=waits))
        calls.clear()
        runs[ahead] = (skeleton_loop.simulate_skeleton(plant, ctl, ref, cfg.duration, cfg.dt, perturbations=cfg.perturbations),
                       len(calls), list(ref.history))
    (fast, n_fast, hist_fast), (slow, n_slow, hist_slow) = runs[True], runs[False]
    assert hist_fast == hist_slow and len(hist_fast) == 6  # raise, out, in, out2, in2, lower: same instants
    assert n_fast == 2 and n_slow >= 6  # "raise" waits for the pose, the rest move on by time
    for f in ("time", "position", "qd", "q_ref", "qd_ref", "qdd_ref", "target", "excitation", "activation", "force",
              "torque", "external_torque", "saturated", "stiffness_unreachable"):
        np.testing.assert_array_equal(getattr(fast, f), getattr(slow, f), err_msg=f)
