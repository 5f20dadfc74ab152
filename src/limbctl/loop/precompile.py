"""The law on MuJoCo's muscles run on the smallest model, so that its kernels compile (or load
from Numba's cache): a step of ``limbctl precompile`` (:mod:`limbctl.cli.precompile`) and of
``animate --model``'s warm-up."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

MUSCLE_PAIR_XML = Path(str(resources.files("limbctl.models") / "muscle_pair.xml"))
"""The smallest MuJoCo muscle model (one hinge, an antagonist pair), on which :func:`warm_mujoco_law`
runs the general law: the kernels' types do not depend on a model's size."""


def warm_mujoco_law() -> None:
    """Run the law on MuJoCo's muscles (:class:`limbctl.loop.muscle_loop.MuscleLoop` on
    :data:`MUSCLE_PAIR_XML`) for two control periods, from the activations that hold its start: every
    kernel of ``animate --model`` and ``serve --model`` compiles, or loads from Numba's cache.

    That is the inverse dynamics and muscle terms and the static optimization called from Python
    (the holding activation), the reference check, and the compiled segment ``run_periods`` with
    the allocation, the stiffness targets' two-stage allocation and the activation inversion
    inlined (one compile whatever the targets).
    """
    import numpy as np

    from limbctl.loop.muscle_loop import LawParams, MuscleLoop
    from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

    model = MuJoCoModel.from_mjmodel(load_mjmodel(str(MUSCLE_PAIR_XML)))
    loop = MuscleLoop(model, LawParams(dt=model.timestep))
    zero = np.zeros(model.n_c)

    def still(t):
        """At rest at the joint's zero [rad, rad/s, rad/s^2]."""
        n = np.size(t)
        return np.tile(zero, (n, 1)), np.zeros((n, model.n_c)), np.zeros((n, model.n_c))

    loop.run(still, 2 * loop.dt)


def warm_elbow_batch() -> None:
    """Run ``limbctl bench``'s elbow kernels on a few limbs for two control periods: the single limb
    (:func:`limbctl.loop.elbow.run_single`, both integrators) and the batch, as lanes on the bench's
    limbs (:func:`limbctl.loop.elbow.run_lanes`, Thelen's curves in the horizontal plane and in a
    vertical one) and limb by limb (:func:`limbctl.loop.elbow.run_batch_limbwise`), so that they
    compile, or load from Numba's cache. Also De Groote's curves as lanes in the horizontal plane: no
    command runs them, but the tests do (``test_loops``' lane case: 321 s of wall inside the tests, the
    machine loaded; here ~20 s more CPU, 140 s for the step against 121), and this step runs in the first
    process of ``limbctl precompile``, which waits for the second one (the law's compile: 452 s of CPU
    against the first process's 338, loaded) anyway; De Groote's lanes under gravity are left to their
    first use."""
    import numpy as np

    from limbctl.control.controller import Allocation, PIDGains
    from limbctl.loop import elbow
    from limbctl.plants.limb import ElbowParams, GravityPlane, Integrator, InertiaModel, pack
    from limbctl.plants.muscle import CurveSet
    from limbctl.reference.targets import REF_SMOOTH

    n, dt, wn = 3, 1e-3, 20.0
    g = PIDGains.critically_damped(wn)
    gains = np.tile([g.kp, g.kd, g.ki], (n, 1))
    q0, q1 = np.full(n, 1.7), np.full(n, 0.7)
    for plane in GravityPlane:
        P = np.tile(pack(ElbowParams.table1(plane, InertiaModel.PARALLEL_AXIS)), (n, 1))
        qo, qdo, ao, sc = np.empty(n), np.empty(n), np.empty((n, 2)), np.empty(n, dtype=np.int64)
        for integrator in Integrator:
            elbow.run_batch(P, q0, np.zeros((n, 2)), REF_SMOOTH, q0, q1, wn, gains, dt, 2, 2, int(Allocation.SELECT),
                            int(integrator), qo, qdo, ao, sc)
        elbow.run_batch_limbwise(P, q0, np.zeros((n, 2)), REF_SMOOTH, q0, q1, wn, gains, dt, 2, 2,
                                 int(Allocation.SELECT), int(Integrator.EULER), qo, qdo, ao, sc)
    Pd = np.tile(pack(ElbowParams.table1(GravityPlane.HORIZONTAL, curves=CurveSet.DEGROOTE)), (n, 1))
    elbow.run_batch(Pd, q0, np.zeros((n, 2)), REF_SMOOTH, q0, q1, wn, gains, dt, 2, 2, int(Allocation.SELECT),
                    int(Integrator.EULER), qo, qdo, ao, sc)
    q, qd, s = np.empty(3), np.empty(3), np.empty(3, dtype=np.bool_)
    e, a = np.empty((3, 2)), np.empty((3, 2))
    for integrator in Integrator:
        elbow.run_single(P[0], q0[0], np.zeros(2), REF_SMOOTH, q0[0], q1[0], wn, gains[0], dt, 2, 2,
                         int(Allocation.SELECT), int(integrator), q, qd, e, a, s)


def warm_ground_law() -> None:
    """Run the law on the ground (:class:`limbctl.loop.muscle_loop.MuscleLoop` with
    :class:`limbctl.control.ground.GroundParams`) on MyoSuite's legs standing
    (:func:`limbctl.plants.floor.rest_on_floor`) for two control periods, with residuals on and off: the
    compiled segment of ``track --model --mot``/``--bvh`` and ``serve --model --mot`` compiles, or loads
    from Numba's cache. Nothing when myo-sim is not installed (those commands refuse then)."""
    import mujoco
    import numpy as np

    from limbctl.control.ground import GroundParams, ResidualMode
    from limbctl.errors import LimbctlError
    from limbctl.loop.muscle_loop import LawParams, MuscleLoop
    from limbctl.plants.floor import rest_on_floor
    from limbctl.plants.mujoco_model import MuJoCoModel, load_mjmodel

    try:
        m = load_mjmodel("myo:legs")
    except LimbctlError:
        return
    start = rest_on_floor(m)
    mdl = MuJoCoModel.from_mjmodel(m)
    q0 = mdl.controlled_positions(start.qpos)

    def hold(t):
        """The standing pose held [rad, rad/s, rad/s^2]."""
        z = np.zeros((np.size(t), q0.size))
        return q0 + z, z, z

    for residuals in ResidualMode:
        loop = MuscleLoop(mdl, LawParams(), ground=GroundParams(residuals=residuals))
        d = mujoco.MjData(m)
        mujoco.mj_copyData(d, m, start)
        loop.run(hold, 2 * loop.dt, d=d)
