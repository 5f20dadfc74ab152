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
