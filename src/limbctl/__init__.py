"""limbctl: muscle-driven limb control for real-time avatar animation.

The design follows Cruz Ruiz, Pontonnier & Dumont (2014), "A bio-inspired limb
controller for avatar animation", Comput. Methods Biomech. Biomed. Eng. 17(sup1):
174-175: Hill-type antagonist muscles, first-order activation dynamics, a
feedback linearization of the musculoskeletal dynamics (their eq. 3-5) and a PID
on the joint angle.

Modules, one per concept:

- :mod:`limbctl.plants.muscle` -- Hill-type muscle curves, forces and stiffness (eq. 1).
- :mod:`limbctl.plants.activation` -- first-order activation dynamics (under eq. 3).
- :mod:`limbctl.plants.plant` -- the plant interface every body implements.
- :mod:`limbctl.plants.limb` -- the analytic 1-DOF elbow (eq. 2), batched.
- :mod:`limbctl.plants.skeleton` -- MuJoCo bodies driven by limbctl's muscle pairs (the avatar plant).
- :mod:`limbctl.plants.mujoco_model` -- any MuJoCo model with ``<muscle>`` actuators (its kernels:
  :mod:`limbctl.plants.mujoco_terms`; its per-joint view for the paper's controller:
  :class:`~limbctl.plants.joint_plant.JointPlant`).
- :mod:`limbctl.control.controller` -- feedback linearization (eq. 4-5) + PID, co-contraction, stiffness.
- :mod:`limbctl.reference.targets` -- reference trajectories (step shaping, minimum jerk, CSV).
- :mod:`limbctl.reference.fsm`, :mod:`limbctl.reference.motion` -- the pose state machine and motion files.
- :mod:`limbctl.perturbations` -- external torques and pushes.
- :mod:`limbctl.simulation` -- the fixed-period control loop, its record, motor noise.
- :mod:`limbctl.plants` -- the general core's plants: any MuJoCo muscle model (``mujoco_model``) and
  limbctl's Hill pairs on a MuJoCo body (``hill_pairs``), each a static description apart from its state.
- :mod:`limbctl.control` -- the one control law (``law``: its compiled period kernels) and the
  allocations (``allocation``, ``qp``: pair select, eq. 5 pseudo-inverse, static optimization).
- :mod:`limbctl.reference` -- BVH reading, skeleton maps and retargeting onto the avatar.
- :mod:`limbctl.serve` -- the live avatar in the browser (``limbctl serve``).
- :mod:`limbctl.stability` -- the control period the sampled loop can be stable at.
- :mod:`limbctl.loop` -- the loops: the core loop (``muscle_loop``: ``MuscleLoop``, ``LawParams``,
  ``LoopState``; ``record``: ``LoopResult``), the paper's elbow compiled (``elbow``), the avatar's pose FSM over the
  core loop (``skeleton``), ahead-of-time compilation (``precompile``).
- :mod:`limbctl.mjlib`, :mod:`limbctl.numba_util` -- MuJoCo's C functions for Numba, arrays without reference counts.
- :mod:`limbctl.sweep` -- parallel sweeps on processes or Dask.
- :mod:`limbctl.experiments` -- one module per paper figure or study.
- :mod:`limbctl.models` -- the shipped avatar (MJCF beside its Python).
- :mod:`limbctl.peers`, :mod:`limbctl.bench` -- MuJoCo and OpenSim peers, and ``limbctl bench``.
- :mod:`limbctl.io` -- atomic file output, BVH, video.
- :mod:`limbctl.plotting` -- figures; plotting never simulates.
- :mod:`limbctl.cli` -- the ``limbctl`` command.
"""

__all__ = ["HillPairs", "LawParams", "LimbctlError", "LoopState", "MuJoCoModel", "MuscleLoop", "SimulationDiverged",
           "__version__"]
__version__ = "0.1.0"

_PUBLIC = {"LimbctlError": "limbctl.errors", "SimulationDiverged": "limbctl.errors",
           "MuscleLoop": "limbctl.loop.muscle_loop", "LawParams": "limbctl.loop.muscle_loop",
           "LoopState": "limbctl.loop.muscle_loop",
           "MuJoCoModel": "limbctl.plants.mujoco_model", "HillPairs": "limbctl.plants.hill_pairs"}
"""The public API (README, *Embedding the law*) by name -> its module, imported on first use: the law's
module brings Numba and MuJoCo (seconds), the errors' numpy (tenths), which ``import limbctl`` alone does not
pay (the ``limbctl`` command's Ctrl-C guard, :mod:`limbctl.__main__`, runs before them)."""


def __getattr__(name: str):
    if name in _PUBLIC:
        import importlib

        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'limbctl' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
