"""Compiled closed loops: the whole 1-DOF controller and plant in one Numba loop.

These loops call the very kernels the reference (Python-stepped) path uses --
:func:`limbctl.plants.muscle.pair_terms`, :func:`limbctl.control.controller.allocate_pair`,
:func:`limbctl.plants.limb.step_limb` / :func:`limbctl.plants.limb.euler_update`,
:func:`limbctl.plants.activation.activation_step`, :func:`limbctl.reference.targets.reference_point`
-- so there is one source for every equation; only the time loop moves into
compiled code. Tests check both paths agree to rounding.

Two forms: :func:`run_single` records every control instant of one limb;
:func:`run_batch` advances ``n`` independent limbs (own parameters, gains and
targets) and returns their final states.

The avatar has no loop of its own here: :func:`simulate_skeleton` runs the pose FSM
in Python and each of its segments through the core loop
(:class:`limbctl.control.law.MuscleLoop` on :class:`limbctl.plants.hill_pairs.HillPairs`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import carray, njit, types
from numba.extending import intrinsic

from limbctl.plants.activation import activation_update
from limbctl.control.controller import Linearization, pair_excitations, pid_acceleration
from limbctl.plants.limb import (
    P_INERTIA,
    P_TAU_ACT,
    P_TAU_DEACT,
    euler_update,
    gravity_torque,
    step_limb,
)
from limbctl.plants.muscle import (
    PR_R1,
    PR_R2,
    PR_SRS_1,
    PR_SRS_2,
    anchor_update,
    fiber_lengths,
    pair_terms,
)
from limbctl.reference.targets import REF_MINJERK, reference_point


@njit(cache=True, inline="always")
def control_limb(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode):
    """One update of the feedback-linearizing PID for one elbow: the pair law
    (:func:`limbctl.control.controller.pid_acceleration`, the elbow's rigid-body torque ``I v - g(q)``,
    :func:`limbctl.control.controller.pair_excitations`), as :class:`~limbctl.control.controller.FeedbackLinearizingController`
    and the core's Hill-pair law call it.

    Returns ``(e1, e2, saturated, err, g1, g2, fp1, fp2, grav)``: the
    excitations, the saturation flag, the angle error [rad] for the
    integrator, and the muscle terms and gravity torque at this state (reused
    by the Euler step).
    """
    err = qr - q
    v = pid_acceleration(qr, qdr, qddr, q, qd, z, kp, kd, ki)
    grav = gravity_torque(q, p)
    tau = p[P_INERTIA] * v - grav
    g1, g2, fp1, fp2 = pair_terms(q, qd, p, la1, la2)
    e1, e2, sat, _, _ = pair_excitations(tau, p[PR_R1], p[PR_R2], g1, g2, fp1, fp2, a1, a2, ea, ed, ea, ed, mode)
    return e1, e2, sat, err, g1, g2, fp1, fp2, grav


@njit(cache=True, inline="always")
def _advance_to(q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, dt, n_sub, mode, integrator):
    """One control period toward the reference ``(qr, qdr, qddr)``: control, integral, plant.

    ``ea, ed = exp(-dt/tau_act), exp(-dt/tau_deact)``; ``la1, la2``: short-range
    reference lengths. Returns the next ``(q, qd, a1, a2, la1, la2, z)`` and this
    period's ``(e1, e2, saturated)``.
    """
    e1, e2, sat, err, g1, g2, fp1, fp2, grav = control_limb(
        q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, mode)
    if not sat:
        z += err * dt
    if integrator == 1:
        a1n = activation_update(a1, e1, ea, ed)
        a2n = activation_update(a2, e2, ea, ed)
        qn, qdn = euler_update(q, qd, a1n, a2n, g1, g2, fp1, fp2, grav, 0.0, dt, p)
    else:
        qn, qdn, a1n, a2n = step_limb(q, qd, a1, a2, e1, e2, la1, la2, 0.0, dt, n_sub, p)
    la1, la2 = anchor_update(q, p, la1, la2, dt)
    return qn, qdn, a1n, a2n, la1, la2, z, e1, e2, sat


@njit(cache=True)
def run_single(p, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode, integrator,
               q_out, qd_out, e_out, a_out, sat_out):
    """Closed loop of one limb for ``n_steps`` periods, recording every instant.

    Parameters
    ----------
    p : (N_PARAMS,) packed limb row (:func:`limbctl.plants.limb.pack`)
    q_start : float, initial angle [rad]; the limb starts at rest
    a_start : (2,) initial activations [-]
    kind, q0, q1, prm : reference (:func:`limbctl.reference.targets.reference_point`)
    gains : (3,) ``kp, kd, ki`` [1/s^2, 1/s, 1/s^3]
    dt : control period [s]; n_sub : RK4 substeps; mode : Allocation; integrator : Integrator
    q_out, qd_out : (n_steps+1,) out; e_out, a_out : (n_steps+1, 2) out; sat_out : (n_steps+1,) bool out
    """
    q, qd, a1, a2, z = q_start, 0.0, a_start[0], a_start[1], 0.0
    la1, la2 = fiber_lengths(q_start, p)
    kp, kd, ki = gains[0], gains[1], gains[2]
    ea, ed = math.exp(-dt / p[P_TAU_ACT]), math.exp(-dt / p[P_TAU_DEACT])
    for k in range(n_steps + 1):
        q_out[k], qd_out[k], a_out[k, 0], a_out[k, 1] = q, qd, a1, a2
        qr, qdr, qddr = reference_point(kind, q0, q1, prm, k * dt)
        qn, qdn, a1n, a2n, la1n, la2n, zn, e1, e2, sat = _advance_to(
            q, qd, a1, a2, la1, la2, z, qr, qdr, qddr, p, kp, kd, ki, ea, ed, dt, n_sub, mode, integrator)
        e_out[k, 0], e_out[k, 1], sat_out[k] = e1, e2, sat
        if k < n_steps:
            q, qd, a1, a2, la1, la2, z = qn, qdn, a1n, a2n, la1n, la2n, zn
            if not (math.isfinite(q) and math.isfinite(qd)):
                return k + 1  # diverged at this step
    return -1


@intrinsic
def _data_pointer(typingctx, arr):
    """The typed pointer to an array's data (what :func:`numba.carray` takes)."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return types.CPointer(arr.dtype)(arr), codegen


@njit(cache=True, inline="always")
def borrowed(P):
    """``P`` (a C-contiguous array) as an array without a reference count, of the same dtype and shape.

    A hot loop takes a row view ``P[i]`` per limb or joint and step; each view of a
    reference-counted array costs an atomic increment and decrement (~13 % of a
    batch limb-step). Rows of the borrowed array cost nothing. Use it only on a
    kernel's argument (alive for the whole call), never on a temporary.
    """
    if not P.flags.c_contiguous:
        raise ValueError("the packed parameter rows must be a C-contiguous array")
    return carray(_data_pointer(P), P.shape)


BLOCK = 64
"""Limbs advanced together per time step in :func:`run_batch`: independent limbs
interleave in the CPU's pipelines, where one limb alone is a serial dependency chain."""


@njit(cache=True)
def run_batch(P, q_start, a_start, kind, q0, q1, prm, gains, dt, n_steps, n_sub, mode, integrator,
              q_out, qd_out, a_out, sat_count):
    """Closed loop of ``n`` independent limbs; final states only.

    Shapes: ``P`` ``(n, N_PARAMS)``; ``q_start, q0, q1`` ``(n,)``; ``a_start``
    ``(n, 2)``; ``gains`` ``(n, 3)``; outputs ``q_out, qd_out`` ``(n,)``,
    ``a_out`` ``(n, 2)``, ``sat_count`` ``(n,)`` (periods with a clipped
    excitation). All limbs share the reference shape ``kind, prm``: its
    normalized profile (a move from 0 to 1) is tabulated once, and each limb
    scales it to its own start and target. Limbs advance in blocks of
    :data:`BLOCK`, a whole block per time step. Returns the index of the
    first limb that diverged, or -1.
    """
    P = borrowed(P)
    n = P.shape[0]
    prof = np.empty((n_steps, 3))
    for k in range(n_steps):
        prof[k, 0], prof[k, 1], prof[k, 2] = reference_point(kind, 0.0, 1.0, prm, k * dt)
    q = q_start.copy()
    qd = np.zeros(n)
    a1 = a_start[:, 0].copy()
    a2 = a_start[:, 1].copy()
    la1 = np.empty(n)
    la2 = np.empty(n)
    for i in range(n):
        la1[i], la2[i] = fiber_lengths(q[i], P[i])
    z = np.zeros(n)
    srs = np.any(P[:, PR_SRS_1] != 0.0) or np.any(P[:, PR_SRS_2] != 0.0)
    ea = np.exp(-dt / P[:, P_TAU_ACT])
    ed = np.exp(-dt / P[:, P_TAU_DEACT])
    n_sat = np.zeros(n, dtype=np.int64)
    for b0 in range(0, n, BLOCK):
        b1 = min(b0 + BLOCK, n)
        for k in range(n_steps):
            y, yd, ydd = prof[k, 0], prof[k, 1], prof[k, 2]
            for i in range(b0, b1):
                D = q1[i] - q0[i]
                if srs:
                    q[i], qd[i], a1[i], a2[i], la1[i], la2[i], z[i], e1, e2, sat = _advance_to(
                        q[i], qd[i], a1[i], a2[i], la1[i], la2[i], z[i], q0[i] + D * y, D * yd, D * ydd, P[i],
                        gains[i, 0], gains[i, 1], gains[i, 2], ea[i], ed[i], dt, n_sub, mode, integrator)
                else:  # no short-range stiffness anywhere: the reference lengths play no part
                    q[i], qd[i], a1[i], a2[i], _, _, z[i], e1, e2, sat = _advance_to(
                        q[i], qd[i], a1[i], a2[i], 0.0, 0.0, z[i], q0[i] + D * y, D * yd, D * ydd, P[i],
                        gains[i, 0], gains[i, 1], gains[i, 2], ea[i], ed[i], dt, n_sub, mode, integrator)
                n_sat[i] += sat
    bad = -1
    for i in range(n):
        q_out[i], qd_out[i], a_out[i, 0], a_out[i, 1], sat_count[i] = q[i], qd[i], a1[i], a2[i], n_sat[i]
        if bad < 0 and not (math.isfinite(q[i]) and math.isfinite(qd[i])):
            bad = i
    return bad


# --- the articulated avatar (limbctl.plants.skeleton.SkeletonPlant) through the core loop -----------

def perturbation_tables(perturbations, plant, dt: float):
    """Joint torque pulses and body pushes as period tables (periods of ``dt`` [s]), names checked:
    ``(PJ, PT, PJ0, PJ1, PB, PF, PB0, PB1)``: joint index, torque [N m], first and end period of each
    pulse; body id, force ``(3,)`` [N], first and end period of each push."""
    import mujoco

    from limbctl.errors import LimbctlError
    from limbctl.perturbations import Kind

    joints = [p for p in perturbations if p.kind is not Kind.PUSH]
    pushes = [p for p in perturbations if p.kind is Kind.PUSH]
    names = plant.joint_names
    PJ = np.array([names.index(p.joint) if p.joint in names else -1 for p in joints], dtype=np.int64)
    if np.any(PJ < 0) or any(p.joint is None for p in joints):
        raise LimbctlError(f"perturbation: a joint torque on the avatar must name its joint (JOINT=TORQUE); "
                           f"allowed: {', '.join(names)}")
    PT = np.array([p.torque for p in joints], dtype=float)
    big = np.iinfo(np.int64).max
    PJ0 = np.array([p.steps(dt)[0] for p in joints], dtype=np.int64)
    PJ1 = np.array([min(p.steps(dt)[1], big) for p in joints], dtype=np.int64)
    PB = np.array([mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, p.body) for p in pushes], dtype=np.int64)
    if np.any(PB <= 0):
        bodies = [plant.model.body(i).name for i in range(1, plant.model.nbody)]
        raise LimbctlError(f"perturbation: unknown body in a push; allowed: {', '.join(bodies)}")
    PF = np.array([p.force for p in pushes], dtype=float).reshape(-1, 3)
    PB0 = np.array([p.steps(dt)[0] for p in pushes], dtype=np.int64)
    PB1 = np.array([min(p.steps(dt)[1], big) for p in pushes], dtype=np.int64)
    return PJ, PT, PJ0, PJ1, PB, PF, PB0, PB1


def perturbation_rows(tables, k0: int, k1: int, n: int, nbody: int):
    """Periods ``k0 .. k1-1`` of :func:`perturbation_tables`: joint torques ``(k1-k0, n)`` [N m] (in the
    joints' order; summed where pulses overlap) and body wrenches ``(k1-k0, nbody, 6)`` (MuJoCo's
    ``xfrc_applied``), or ``None`` for the latter when there are no pushes."""
    PJ, PT, PJ0, PJ1, PB, PF, PB0, PB1 = tables
    ks = np.arange(k0, k1)
    ext = np.zeros((ks.size, n))
    for i in range(PJ.shape[0]):
        ext[(ks >= PJ0[i]) & (ks < PJ1[i]), PJ[i]] += PT[i]
    xfrc = None
    if PB.shape[0]:
        xfrc = np.zeros((ks.size, nbody, 6))
        for i in range(PB.shape[0]):
            xfrc[(ks >= PB0[i]) & (ks < PB1[i]), PB[i], :3] += PF[i]
    return ext, xfrc


@njit(cache=True)
def segment_rows(seg_start, seg_target, move, t_phase, k0, k1, dt, out):
    """Reference rows ``(q*, qd*, qdd*)`` of one FSM segment for periods ``k0 .. k1-1`` into ``out``
    ``(k1-k0, 3, n)``: every joint scales the segment's normalized minimum-jerk profile (0 -> 1,
    :func:`limbctl.reference.targets.reference_point`) from ``seg_start`` to ``seg_target`` [rad] over ``move`` [s]."""
    n = seg_start.shape[0]
    for k in range(k0, k1):
        y, yd, ydd = reference_point(REF_MINJERK, 0.0, 1.0, move, k * dt - t_phase)
        for j in range(n):
            D = seg_target[j] - seg_start[j]
            out[k - k0, 0, j] = seg_start[j] + D * y
            out[k - k0, 1, j] = D * yd
            out[k - k0, 2, j] = D * ydd


def _record_buffers(out, N: int, n: int, nm: int):
    """Record arrays of a run of ``N`` periods: fresh ones, or those of ``out`` (a :class:`SimResult`
    of the same shape) to write over."""
    from limbctl.errors import LimbctlError

    if out is None:
        rec = {k: np.empty((N + 1, n)) for k in ("q", "qd", "qr", "qdr", "qddr", "tau", "target", "ext")}
        rec.update({k: np.empty((N + 1, nm)) for k in ("e", "a", "f")})
        rec["sat"] = np.empty((N + 1, n), dtype=np.bool_)
        rec["unreach"] = np.empty((N + 1, n), dtype=np.bool_)
        rec["t"] = np.empty(N + 1)
        return rec
    rec = {"q": out.q, "qd": out.qd, "qr": out.q_ref, "qdr": out.qd_ref, "qddr": out.qdd_ref, "tau": out.torque,
           "target": out.target, "ext": out.external_torque, "e": out.excitation, "a": out.activation,
           "f": out.force, "sat": out.saturated, "unreach": out.stiffness_unreachable, "t": out.t}
    for k, a in rec.items():
        want = (N + 1,) if k == "t" else (N + 1, nm if k in ("e", "a", "f") else n)
        kind = np.bool_ if k in ("sat", "unreach") else np.float64
        if a is None or a.shape != want or a.dtype != kind or not a.flags.c_contiguous or not a.flags.writeable:
            raise LimbctlError(f"out: a result of {N + 1} instants, {n} joints and {nm} muscles is needed "
                               f"to record into; its {k!r} array does not fit")
    return rec


SEGMENT_CHUNK = 4096
"""Most control periods :func:`simulate_skeleton` hands the core loop at once: a longer FSM segment
goes in chunks, so its reference rows take a bounded buffer (4096 x 3 x 25 x 8 B = 2.5 MB for the
avatar), which a run recording over an earlier result reuses."""


def simulate_skeleton(plant, controller, reference, duration: float, dt: float, joint_names=None,
                      muscle_names=None, perturbations=(), progress: bool = False, meta=None, out=None,
                      compiled: bool = True):
    """:func:`limbctl.simulation.simulate` for a :class:`~limbctl.plants.skeleton.SkeletonPlant` and a
    :class:`~limbctl.reference.motion.MotionReference`, through the core loop (:class:`limbctl.control.law.MuscleLoop`
    on the plant's :class:`~limbctl.plants.hill_pairs.HillPairs`), compiled or Python-stepped.

    The plant's state (``data``, activations, short-range reference lengths) and the controller's
    (PID integrals, co-contraction and stiffness targets, planned reference lengths) are the loop
    state's arrays, advanced in place. The FSM stays in Python: each segment runs up to the first
    instant where :func:`limbctl.reference.fsm.next_phase` could change phase (``move + hold`` into the
    phase); from there the FSM is asked at every instant. A phase that moves on by time
    (:attr:`~limbctl.reference.fsm.Advance.TIME`) does so whatever the state, so the FSM is asked
    ahead and the segments that follow it go to the loop in the same
    :meth:`~limbctl.control.law.MuscleLoop.advance` (up to a phase that waits for the pose, a change
    of stiffness targets, or :data:`SEGMENT_CHUNK` periods): the same instants, poses and rows, fewer
    calls. A reference with a ``stiffness`` attribute (the motion's per-pose joint stiffness) sets
    the stiffness targets at each segment.

    ``perturbations``: :class:`limbctl.perturbations.Perturbation` (joint torques as external
    generalized forces, body pushes as MuJoCo ``xfrc_applied``), held over whole periods.

    ``out``: a :class:`~limbctl.simulation.SimResult` of an earlier run of the same length and model,
    whose arrays this run writes over (and the result returned shares). A host that runs the avatar
    again and again records into memory it already has: the first write to fresh memory costs a page
    fault per 4 KiB, which on a VM is a large part of a 25-DOF step (see ``limbctl bench``).
    """
    from tqdm import tqdm

    from limbctl.errors import LimbctlError, check_positive
    from limbctl.plants.skeleton import mujoco_log_off
    from limbctl.reference.fsm import END, Advance
    from limbctl.simulation import SimResult, check_record_size

    check_positive("duration", duration, "s")
    check_positive("dt", dt, "s")
    m = plant.model
    n_sub = int(round(dt / m.opt.timestep))
    if n_sub < 1 or abs(n_sub * m.opt.timestep - dt) > 1e-9 * dt:
        raise LimbctlError(f"dt ({dt:g} s) must be a multiple of the model timestep ({m.opt.timestep:g} s)")
    n, nm = plant.n_dof, plant.n_muscles
    N = int(round(duration / dt))
    if N < 1 or abs(N * dt - duration) > 1e-9 * duration:
        raise LimbctlError(f"duration ({duration:g} s) must be a whole number (>= 1) of control periods dt ({dt:g} s)")
    if out is None:
        check_record_size(N, dt, n, nm)
    tables = perturbation_tables(perturbations, plant, dt)
    perturbed = tables[0].shape[0] + tables[4].shape[0] > 0
    rec = _record_buffers(out, N, n, nm)
    loop, state = pair_loop(plant, controller, dt)
    scratch = out.scratch if out is not None else {}
    rows_max = min(N + 1, SEGMENT_CHUNK)
    if scratch.get("ref") is None or scratch["ref"].shape != (rows_max, 3, n):
        scratch.update(ref=np.empty((rows_max, 3, n)), status=np.zeros(N + 1, np.int8))
    ref_buf, status = scratch["ref"], scratch["status"]
    phases = reference.motion.phases
    bar = tqdm(total=N + 1, disable=not progress, unit="step", desc="simulate", leave=False)
    names = tuple(joint_names or plant.joint_names)
    whole = loop_record(rec, status, None, plant.joint_names)
    try:
        with mujoco_log_off():  # silenced once for the run, not per segment
            k, asked = 0, False
            while k <= N:
                if not asked:
                    reference.update(k * dt, plant.q)
                stiff = getattr(reference, "stiffness", None)
                if stiff is not None:
                    controller.stiffness[:] = stiff
                k_end = k
                while True:  # the segments of this advance
                    p = phases[reference.phase]
                    ready = reference.t_phase + p.move + p.hold  # next_phase cannot move on before this time
                    k_ready = int(np.ceil(ready / dt - 1e-9))
                    if p.next == END:
                        k_ready = N + 1  # the last pose is held to the end: no transition to wait for
                    seg_end = min(max(k_ready, k_end + 1), N + 1, k + SEGMENT_CHUNK)  # a long segment in chunks
                    rec["target"][k_end:seg_end] = p.target
                    segment_rows(reference.seg_start, p.target, p.move, reference.t_phase, k_end, seg_end, dt,
                                 ref_buf[k_end - k:seg_end - k])
                    k_end, asked = seg_end, False
                    if k_end > N or k_end - k >= SEGMENT_CHUNK or p.advance is not Advance.TIME:
                        break
                    reference.update(k_end * dt, plant.q)  # by time: the pose (not yet reached) is not read
                    asked = True
                    if stiff is not None and not np.array_equal(reference.stiffness, stiff):
                        break
                advance_chunk(loop, state, plant, ref_buf[:k_end - k], rec, whole, tables if perturbed else None,
                              k, k_end, compiled, check=False)  # rows between poses load_motion checked
                bar.update(k_end - k)
                k = k_end
    finally:
        bar.close()
    return SimResult(
        t=rec["t"], q=rec["q"], qd=rec["qd"], q_ref=rec["qr"], qd_ref=rec["qdr"], qdd_ref=rec["qddr"],
        target=rec["target"], excitation=rec["e"], activation=rec["a"], force=rec["f"], torque=rec["tau"],
        external_torque=rec["ext"], saturated=rec["sat"],
        joint_names=names, muscle_names=tuple(muscle_names or []),
        meta=dict(meta or {}), stiffness_unreachable=rec["unreach"], scratch=scratch)


def pair_loop(plant, controller, dt: float):
    """``(loop, state)``: the core loop (:class:`~limbctl.control.law.MuscleLoop`) over a
    :class:`~limbctl.plants.skeleton.SkeletonPlant`'s Hill pairs with ``controller``'s gains, allocation and
    linearization at control period ``dt`` [s], and a :class:`~limbctl.control.law.LoopState` that
    shares the plant's MuJoCo data and muscle state and the controller's integral and impedance
    targets (so the plant and controller read the run's end state)."""
    from limbctl.control.law import LawParams, LoopState, MuscleLoop
    from limbctl.plants.hill_pairs import PairState

    loop = MuscleLoop(plant.pairs_model(), LawParams(dt=dt, pid=controller.gains,
                                                     pair_allocation=controller.allocation,
                                                     linearization=controller.linearization))
    planned = controller.linearization is Linearization.PLANNED
    if planned and controller.planned_anchors is None:
        controller.planned_anchors = plant.anchors
    mus = plant.muscle_state
    state = LoopState(d=plant.data, z=controller.integral, x=np.zeros(0), work=np.zeros(0), k=0, dt=dt,
                      muscles=PairState(a=mus.a, la=mus.la, la_planned=controller.planned_anchors if planned else None),
                      cocontraction=controller.cocontraction, stiffness=controller.stiffness)
    return loop, state


def loop_record(rec, status, resid, joint_names):
    """The record buffers ``rec`` (:func:`_record_buffers`) with ``status`` and ``resid`` (``None``: not
    recorded) as the core loop's :class:`~limbctl.control.law.LoopResult` of the whole run (views), the
    ``out`` of :func:`advance_chunk`. Made once per run: the loop checks a record it has not seen before."""
    from limbctl.control.law import LoopResult

    return LoopResult(t=rec["t"], q=rec["q"], qd=rec["qd"], q_ref=rec["qr"], qd_ref=rec["qdr"], qdd_ref=rec["qddr"],
                      excitation=rec["e"], activation=rec["a"], force=rec["f"], status=status, residual=resid,
                      joint_names=tuple(joint_names), muscle_names=(), torque=rec["tau"], saturated=rec["sat"],
                      stiffness_unreachable=rec["unreach"])


def advance_chunk(loop, state, plant, rows, rec, out, tables, k, k_end, compiled, check=True) -> None:
    """Periods ``k .. k_end-1`` of a :class:`~limbctl.plants.skeleton.SkeletonPlant` on the core loop, recorded
    into rows ``k:k_end`` of the record buffers ``rec`` (:func:`_record_buffers`) through ``out``
    (:func:`loop_record` of them); the last chunk (``k_end`` one past the record) records its last
    instant without stepping it. ``rows`` ``(k_end - k, 3, n)``: the reference of those periods.
    ``tables`` (:func:`perturbation_tables`, or ``None`` when nothing is applied): joint pulses go to the
    loop as ``qfrc`` on the joints' DOFs, body pushes as ``xfrc``, and both into ``rec["ext"]``."""
    m = plant.model
    n = plant.n_dof
    final = k_end == rec["q"].shape[0]
    n_step = k_end - k - (1 if final else 0)
    qfrc = xfrc = None
    if tables is not None:
        ext, xfrc = perturbation_rows(tables, k, k_end, n, m.nbody)
        rec["ext"][k:k_end] = ext
        xfrc = None if xfrc is None else xfrc[:n_step]
        if tables[0].shape[0]:
            qfrc = np.zeros((n_step, m.nv))
            qfrc[:, plant.dadr] = ext[:n_step]
    else:
        rec["ext"][k:k_end] = 0.0
    state.k = k
    loop.advance(state, rows, xfrc=xfrc, qfrc=qfrc, compiled=compiled, final=final, out=out, out_row=k,
                 check=check)


def precompile(log=print) -> float:
    """Compile every Numba kernel the demo's runs use, ahead, and return the seconds it took.

    Numba compiles each kernel on its first call and caches it under ``__pycache__``; on a
    fresh install that first call costs seconds, which a first run would otherwise spend
    inside its own timing. This runs each demo task for two control periods (the elbow's
    Python-stepped loop and stiffness kernels, the minimum-jerk reference, the avatar's
    compiled loop) with a progress line per step, so later runs only load the cache.
    """
    import time

    from limbctl.experiments import avatar_motion as am
    from limbctl.experiments import elbow_extension as ex
    from limbctl.reference.targets import ReferenceMode

    steps = [
        ("the elbow (reproduce, simulate)", lambda: ex.run(ex.config(duration=0.002), warm_up=False)),
        ("the minimum-jerk reference (experiment velocity)",
         lambda: ex.run(ex.config(duration=0.002, reference=ReferenceMode.MINJERK, move_duration=0.5), warm_up=False)),
        ("the avatar's compiled loop (animate)", lambda: am.run(am.config(motion="throw", duration=0.002),
                                                               warm_up=False)),
    ]
    t_all = time.perf_counter()
    for i, (what, fn) in enumerate(steps, 1):
        t0 = time.perf_counter()
        log(f"precompile {i}/{len(steps)}: {what} ...")
        fn()
        log(f"precompile {i}/{len(steps)}: done in {time.perf_counter() - t0:.1f} s")
    total = time.perf_counter() - t_all
    log(f"precompile: kernels compiled (or already cached) in {total:.1f} s; later runs load them from the cache")
    return total
