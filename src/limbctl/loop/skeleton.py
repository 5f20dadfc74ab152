"""The articulated avatar's loop: the pose FSM in Python, each of its segments through the core loop.

:func:`simulate_skeleton` runs a :class:`limbctl.plants.skeleton.SkeletonPlant` under its pose FSM
(:class:`limbctl.reference.fsm.MotionReference`): the FSM decides each segment in Python, and the
segment's reference rows go to :class:`limbctl.loop.muscle_loop.MuscleLoop` on the avatar's Hill pairs
(:class:`limbctl.plants.hill_pairs.HillPairs`) in one compiled :meth:`~limbctl.loop.muscle_loop.MuscleLoop.advance`;
pushes go in as ``xfrc`` rows and joint pulses as ``qfrc`` rows (:func:`perturbation_tables`).
:func:`pair_loop` and :func:`advance_chunk` are the pieces ``limbctl track`` shares.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from limbctl import interrupts
from limbctl.control.controller import Linearization
from limbctl.reference.targets import REF_MINJERK, reference_point


def perturbation_tables(perturbations, plant, dt: float):
    """Joint torque pulses and body pushes as period tables (periods of ``dt`` [s]), names checked:
    ``(PJ, PT, PJ0, PJ1, PB, PF, PB0, PB1)``: joint index, torque [N m], first and end period of each
    pulse; body id, force ``(3,)`` [N], first and end period of each push."""
    import mujoco

    from limbctl.errors import LimbctlError
    from limbctl.perturbations import Kind, check_push_body, push_bodies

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
    bodies, welded = push_bodies(plant.model)
    for p in pushes:
        try:
            check_push_body(p.body, bodies, welded)
        except LimbctlError as exc:
            raise LimbctlError(f"perturbation: {exc}") from None
    PB = np.array([mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_BODY, p.body) for p in pushes], dtype=np.int64)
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


@njit(cache=True, fastmath=False)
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


def fsm_segment(reference, phases, k0: int, k_max: int, dt: float, out, end_pause: float | None = None):
    """The pose FSM's current segment from period ``k0``: its reference rows (:func:`segment_rows`) into
    ``out`` ``(>= k_end-k0, 3, n)``, up to the first period at which the FSM could change phase (it cannot
    move on before ``t_phase + move + hold``), at most ``k_max``. The last pose (``next`` is ``END``) is held
    to ``k_max``, or, with ``end_pause`` [s], until that much after its hold (the live page's loop).
    Returns ``(k_end, phase)``. The one segmenting of :func:`simulate_skeleton` and the live page
    (:class:`limbctl.serve.live.LiveAvatar`)."""
    from limbctl.reference.fsm import END

    p = phases[reference.phase]
    ready = reference.t_phase + p.move + p.hold  # next_phase cannot move on before this time
    if p.next == END:
        ready = math.inf if end_pause is None else ready + end_pause
    k_end = k_max if math.isinf(ready) else min(max(int(math.ceil(ready / dt - 1e-9)), k0 + 1), k_max)
    segment_rows(reference.seg_start, p.target, p.move, reference.t_phase, k0, k_end, dt, out)
    return k_end, p


def record_buffers(out, N: int, n: int, nm: int):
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
    rec = {"q": out.position, "qd": out.qd, "qr": out.q_ref, "qdr": out.qd_ref, "qddr": out.qdd_ref,
           "tau": out.torque, "target": out.target, "ext": out.external_torque, "e": out.excitation,
           "a": out.activation, "f": out.force, "sat": out.saturated, "unreach": out.stiffness_unreachable,
           "t": out.time}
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
                      compiled: bool = True, ground=None, offset=None, feedback=None):
    """:func:`limbctl.simulation.simulate` for a :class:`~limbctl.plants.skeleton.SkeletonPlant` and a
    :class:`~limbctl.reference.motion.MotionReference`, through the core loop (:class:`limbctl.loop.muscle_loop.MuscleLoop`
    on the plant's :class:`~limbctl.plants.hill_pairs.HillPairs`), compiled or Python-stepped.

    The plant's state (``data``, activations, short-range reference lengths) and the controller's
    (PID integrals, co-contraction and stiffness targets, planned reference lengths) are the loop
    state's arrays, advanced in place. The FSM stays in Python: each segment runs up to the first
    instant where :func:`limbctl.reference.fsm.next_phase` could change phase (``move + hold`` into the
    phase); from there the FSM is asked at every instant. A phase that moves on by time
    (:attr:`~limbctl.reference.fsm.Advance.TIME`) does so whatever the state, so the FSM is asked
    ahead and the segments that follow it go to the loop in the same
    :meth:`~limbctl.loop.muscle_loop.MuscleLoop.advance` (up to a phase that waits for the pose, a change
    of stiffness targets, or :data:`SEGMENT_CHUNK` periods): the same instants, poses and rows, fewer
    calls. A reference with a ``stiffness`` attribute (the motion's per-pose joint stiffness) sets
    the stiffness targets at each segment.

    ``perturbations``: :class:`limbctl.perturbations.Perturbation` (joint torques as external
    generalized forces, body pushes as MuJoCo ``xfrc_applied``), held over whole periods.

    ``out``: a :class:`~limbctl.simulation.SimResult` of an earlier run of the same length and model,
    whose arrays this run writes over (and the result returned shares). A host that runs the avatar
    again and again records into memory it already has: the first write to fresh memory costs a page
    fault per 4 KiB, which on a VM is a large part of a 25-DOF step (see ``limbctl bench``).

    ``ground``: a :class:`limbctl.control.ground.GroundParams` for a plant on a free root (the avatar's
    ``--root physics``): the core loop's ground law on the pairs, the root holding its start pose through
    the contacts. The result's ``ground`` then holds the root's pose and the contact record per instant
    (:data:`GROUND_FIELDS`); a fall ends the run there (the record cut after the last period run, the
    time in ``meta["fell_s"]``).

    ``offset``: ``(N + 1, 3, n)`` rows (angle [rad], velocity, acceleration) added to the FSM's reference rows
    period by period (a balance reference planned before the run, :func:`limbctl.reference.balance.plan_balance`).

    ``feedback``: with ``offset``, an object with ``every`` (periods, >= 1) and ``__call__(k, data, offset)``, called
    before each chunk of at most ``every`` periods from period ``k`` with the plant's ``MjData`` at that instant: it may
    rewrite ``offset``'s rows from ``k`` on (a reference correction from the measured state, outside the compiled
    period; :class:`limbctl.reference.balance.LeanCorrection`). None: the chunks as above.
    """
    from tqdm import tqdm

    from limbctl.errors import LimbctlError, check_positive
    from limbctl.plants.skeleton import mujoco_log_off
    from limbctl.reference.fsm import Advance
    from limbctl.simulation import check_record_size

    check_positive("duration", duration, "s")
    loop, state = pair_loop(plant, controller, dt, ground)  # the loop validates dt (whole timesteps, stable), owns it
    dt = loop.dt
    n, nm = plant.n_dof, plant.n_muscles
    N = int(round(duration / dt))
    if N < 1 or abs(N * dt - duration) > 1e-9 * duration:
        raise LimbctlError(f"duration ({duration:g} s) must be a whole number (>= 1) of control periods dt ({dt:g} s)")
    if out is None:
        check_record_size(N, dt, n, nm)
    tables = perturbation_tables(perturbations, plant, dt)
    perturbed = tables[0].shape[0] + tables[4].shape[0] > 0
    rec = record_buffers(out, N, n, nm)
    scratch = out.scratch if out is not None else {}
    if offset is not None and np.shape(offset) != (N + 1, 3, n):
        raise LimbctlError(f"offset must have shape ({N + 1}, 3, {n}) (a row per instant), got {np.shape(offset)}")
    if feedback is not None and offset is None:
        raise LimbctlError("feedback needs an offset to correct")
    chunk_max = SEGMENT_CHUNK if feedback is None else max(1, min(SEGMENT_CHUNK, int(feedback.every)))
    rows_max = min(N + 1, SEGMENT_CHUNK)
    if scratch.get("ref") is None or scratch["ref"].shape != (rows_max, 3, n):
        scratch.update(ref=np.empty((rows_max, 3, n)), status=np.zeros(N + 1, np.int8))
    ref_buf, status = scratch["ref"], scratch["status"]
    phases = reference.motion.phases
    bar = tqdm(total=N + 1, disable=not progress, unit="step", desc="simulate", leave=False)
    names = tuple(joint_names or plant.joint_names)
    whole = loop_record(rec, status, None, plant.joint_names)
    grec = ground_record(ground, N)
    n_rec = N + 1
    try:
        with mujoco_log_off():  # silenced once for the run, not per segment
            k, asked = 0, False
            while k <= N:
                if not asked:
                    reference.update(k * dt, plant.q)
                if feedback is not None:
                    feedback(k, plant.data, offset)
                stiff = getattr(reference, "stiffness", None)
                if stiff is not None:
                    loop.set_stiffness(state, stiff)
                k_end = k
                while True:  # the segments of this advance
                    # the last pose is held to the end; a long segment in chunks
                    seg_end, p = fsm_segment(reference, phases, k_end, min(N + 1, k + chunk_max), dt,
                                             ref_buf[k_end - k:])
                    rec["target"][k_end:seg_end] = p.target
                    if offset is not None:
                        ref_buf[k_end - k:seg_end - k] += offset[k_end:seg_end]
                    k_end, asked = seg_end, False
                    if k_end > N or k_end - k >= chunk_max or p.advance is not Advance.TIME:
                        break
                    reference.update(k_end * dt, plant.q)  # by time: the pose (not yet reached) is not read
                    asked = True
                    if stiff is not None and not np.array_equal(reference.stiffness, stiff):
                        break
                chunk = advance_chunk(loop, state, plant, ref_buf[:k_end - k], rec, whole,
                                      tables if perturbed else None, k, k_end, compiled,
                                      check=False)  # rows between poses load_motion checked
                if grec is not None and record_ground(grec, chunk, k, state):  # the run ends at the fall
                    n_rec = k + len(chunk)
                    bar.update(n_rec - k)
                    break
                bar.update(k_end - k)
                k = k_end
    finally:
        bar.close()
        pair_loop_end(state, plant, controller)
    return run_result(rec, grec, n_rec, state.fell, dict(meta or {}), "target", names, tuple(muscle_names or []),
                      scratch)


def ground_record(ground, N: int):
    """The ground record of a run of ``N`` periods on a free root (:data:`GROUND_FIELDS`, zeros), or None without
    ``ground`` (a :class:`~limbctl.control.ground.GroundParams`)."""
    return None if ground is None else {f: np.zeros((N + 1,) + shape) for f, shape in GROUND_FIELDS.items()}


def record_ground(grec, chunk, k: int, state) -> bool:
    """Rows ``k : k + len(chunk)`` of the ground record ``grec`` from the loop's ``chunk``
    (:class:`~limbctl.loop.record.LoopResult`); True if the run fell in it (``state.fell``: it ends there)."""
    for f, a in grec.items():
        a[k:k + len(chunk)] = getattr(chunk, f)
    return state.fell is not None


def run_result(rec, grec, n_rec: int, fell, meta: dict, target: str, joint_names, muscle_names, scratch=None):
    """A run's :class:`~limbctl.simulation.SimResult` from its record buffers ``rec`` (:func:`record_buffers`) and
    its ground record ``grec`` (None: a fixed root), both cut after ``n_rec`` instants (a fall, at ``fell`` [s]:
    ``meta["fell_s"]``, set with a ground record); ``target``: the key of ``rec`` that holds the pose targets
    (the FSM's ``"target"``, or the reference itself, ``"qr"``). The end of :func:`simulate_skeleton` and of
    :func:`limbctl.experiments.mocap_track.track`."""
    from limbctl.simulation import SimResult

    if grec is not None:
        meta["fell_s"] = fell
        if n_rec < rec["t"].shape[0]:  # a fall: the record up to it
            rec = {key: a[:n_rec] for key, a in rec.items()}
            grec = {f: a[:n_rec] for f, a in grec.items()}
    return SimResult(
        time=rec["t"], position=rec["q"], qd=rec["qd"], q_ref=rec["qr"], qd_ref=rec["qdr"], qdd_ref=rec["qddr"],
        target=rec[target], excitation=rec["e"], activation=rec["a"], force=rec["f"], torque=rec["tau"],
        external_torque=rec["ext"], saturated=rec["sat"], joint_names=tuple(joint_names),
        muscle_names=tuple(muscle_names), meta=meta, stiffness_unreachable=rec["unreach"],
        scratch={} if scratch is None else scratch, ground=grec)


GROUND_FIELDS = {"root_q": (7,), "root_q_ref": (7,), "contact_force": (3,), "contact_force_applied": (3,),
                 "contact_gap": (), "root_wrench": (6,), "contact_rows": (), "joint_give_max": (),
                 "stance_passes_out": ()}
"""The ground record of a run on a free root (:func:`simulate_skeleton`'s ``ground``), per instant: the root's
``qpos`` and its reference (position [m], quaternion ``w x y z``), the planned and the applied total contact
force [N, world], their gap [N], the root wrench the contacts could not give [N, N m], the contact rows, and with
the contact constraint the largest joint give [rad/s^2] and whether the stance passes ran out (1/0)."""


def pair_loop(plant, controller, dt: float, ground=None):
    """``(loop, state)``: the core loop (:class:`~limbctl.loop.muscle_loop.MuscleLoop`) over a
    :class:`~limbctl.plants.skeleton.SkeletonPlant`'s Hill pairs with ``controller``'s gains, allocation and
    linearization at control period ``dt`` [s], and a :class:`~limbctl.loop.muscle_loop.LoopState` of its
    own: the plant's MuJoCo data (advanced in place, as :meth:`MuscleLoop.start` does with a caller's
    ``MjData``) and copies, made here, of the plant's muscle state and the controller's integral and
    impedance targets. Nothing aliases the twins' arrays: :func:`pair_loop_end` hands the run's end state
    back to them."""
    from limbctl.loop.muscle_loop import LawParams, LoopState, MuscleLoop
    from limbctl.plants.hill_pairs import PairState

    loop = MuscleLoop(plant.pairs_model(), LawParams(dt=dt, pid=controller.gains,
                                                     pair_allocation=controller.allocation,
                                                     linearization=controller.linearization), ground=ground)
    planned = controller.linearization is Linearization.PLANNED
    la_planned = None
    if planned:
        la_planned = plant.anchors if controller.planned_anchors is None else controller.planned_anchors.copy()
    mus = plant.muscle_state
    state = LoopState(data=plant.data, integral=controller.integral.copy(), warm_start=np.zeros(0),
                      work=np.zeros(0), period_index=0, period=loop.period,
                      muscles=PairState(activation=mus.activation.copy(), la=mus.la.copy(), la_planned=la_planned),
                      cocontraction=np.zeros(plant.n_dof), stiffness=np.zeros(plant.n_dof))
    loop.set_cocontraction(state, controller.cocontraction)
    loop.set_stiffness(state, controller.stiffness)
    if ground is not None:
        loop.start_ground(state)
    return loop, state


def pair_loop_end(state, plant, controller) -> None:
    """Hand ``state``'s end (after :func:`pair_loop` and its chunks) back to the stateful twins: the plant's
    activations and reference lengths, the controller's integral, targets and planned reference lengths
    (copied: the twins and the state keep arrays of their own)."""
    mus = plant.muscle_state
    mus.activation[:] = state.muscles.activation
    mus.la[:] = state.muscles.la
    controller.integral[:] = state.integral
    controller.cocontraction[:] = state.cocontraction
    controller.stiffness[:] = state.stiffness
    if state.muscles.la_planned is not None:
        controller.planned_anchors = state.muscles.la_planned.copy()


def loop_record(rec, status, resid, joint_names):
    """The record buffers ``rec`` (:func:`record_buffers`) with ``status`` and ``resid`` (``None``: not
    recorded) as the core loop's :class:`~limbctl.loop.record.LoopResult` of the whole run (views), the
    ``out`` of :func:`advance_chunk`. Made once per run: the loop checks a record it has not seen before."""
    from limbctl.loop.record import LoopResult

    return LoopResult(time=rec["t"], position=rec["q"], qd=rec["qd"], q_ref=rec["qr"], qd_ref=rec["qdr"],
                      qdd_ref=rec["qddr"], excitation=rec["e"], activation=rec["a"], force=rec["f"], status=status,
                      residual=resid, joint_names=tuple(joint_names), muscle_names=(), torque=rec["tau"],
                      saturated=rec["sat"], stiffness_unreachable=rec["unreach"])


def advance_chunk(loop, state, plant, rows, rec, out, tables, k, k_end, compiled, check=True):
    """Periods ``k .. k_end-1`` of a :class:`~limbctl.plants.skeleton.SkeletonPlant` on the core loop, recorded
    into rows ``k:k_end`` of the record buffers ``rec`` (:func:`record_buffers`) through ``out``
    (:func:`loop_record` of them); the last chunk (``k_end`` one past the record) records its last
    instant without stepping it. ``rows`` ``(k_end - k, 3, n)``: the reference of those periods.
    ``tables`` (:func:`perturbation_tables`, or ``None`` when nothing is applied): joint pulses go to the
    loop as ``qfrc`` on the joints' DOFs, body pushes as ``xfrc``, and both into ``rec["ext"]``. Returns the
    loop's chunk (:class:`~limbctl.loop.record.LoopResult`)."""
    from limbctl.errors import LimbctlError

    interrupts.check()  # a safe point: a Ctrl-C a library swallowed stops the run here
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
    if state.period_index != k:  # the loop alone moves the period index: chunks follow one another
        raise LimbctlError(f"state is at period {state.period_index}, the chunk starts at period {k}")
    return loop.advance(state, rows, xfrc=xfrc, qfrc=qfrc, compiled=compiled, final=final, out=out, out_row=k,
                        check=check)
