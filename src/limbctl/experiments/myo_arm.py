"""MyoSuite's right arm (38 DOFs, 63 muscles, 11 equality-coupled shoulder-girdle joints): a reach.

The law (:mod:`limbctl.control.law`) controls the seven arm joints -- shoulder (elevation plane,
elevation, rotation), elbow, forearm rotation and wrist (deviation, flexion); the shoulder
girdle's eleven joints follow ``shoulder_elv_r``/``elv_angle_r`` through their ``mjEQ_JOINT``
couplings (their torque projected onto those two), and the twenty hand joints the muscles also
cross are left out of control (:attr:`~limbctl.plants.mujoco_model.DofRole.EXCLUDED`), starting
at a relaxed 20 deg flexion of the fingers. Controlling the hand as well works (every DOF
crossed, ``control=None``) but the hand has fewer independent muscles than DOFs: the thumb's
torque is infeasible in every period (least-squares residual, mN m) and the allocation's
least-squares stage costs about ten times the arm's bare step.

``config()``, ``run(cfg)``, ``summarize(result, cfg)``; the reach is a minimum-jerk move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import mujoco
import numpy as np

from limbctl.control.law import ST_EXACT
from limbctl.loop.muscle_loop import LawParams, MuscleLoop
from limbctl.loop.record import LoopResult
from limbctl.errors import LimbctlError, check_positive
from limbctl.plants.mujoco_model import MuJoCoModel, check_in_range, load_mjmodel
from limbctl.reference.targets import MinimumJerk

ARM_JOINTS = ("elv_angle_r", "shoulder_elv_r", "shoulder_rot_r", "elbow_flexion_r", "pro_sup_r", "deviation_r",
              "flexion_r")
"""The controlled joints of the reach."""


def _start():
    return {"elv_angle_r": 30.0, "shoulder_elv_r": 30.0, "elbow_flexion_r": 60.0}


def _target():
    return {"elv_angle_r": 50.0, "shoulder_elv_r": 60.0, "elbow_flexion_r": 95.0, "flexion_r": 20.0}


@dataclass(frozen=True)
class MyoArmConfig:
    """A reach of MyoSuite's arm.

    Attributes
    ----------
    start_deg, target_deg : dict of str to float
        Angles [deg] of the controlled joints (others: 0) at the start and the end of the reach.
    finger_flexion_deg : float
        Initial flexion of the (uncontrolled) fingers' joints [deg].
    move_duration : float
        Minimum-jerk move time [s].
    duration : float
        Simulated time [s].
    omega_n, dt : float
        Law parameters [rad/s, s] (:class:`limbctl.loop.muscle_loop.LawParams`).
    """

    start_deg: dict = field(default_factory=_start)
    target_deg: dict = field(default_factory=_target)
    finger_flexion_deg: float = 20.0
    move_duration: float = 0.8
    duration: float = 1.2
    omega_n: float = 20.0
    dt: float = 0.002

    def __post_init__(self) -> None:
        check_positive("duration", self.duration, "s")
        check_positive("move_duration", self.move_duration, "s")
        for name in list(self.start_deg) + list(self.target_deg):
            if name not in ARM_JOINTS:
                raise LimbctlError(f"start_deg/target_deg name joint {name!r}; allowed: {', '.join(ARM_JOINTS)}")


def config(**overrides) -> MyoArmConfig:
    """The default reach: shoulder 30 -> 60 deg elevation, elbow 60 -> 95 deg, wrist 0 -> 20 deg flexion."""
    return replace(MyoArmConfig(), **overrides)


def build(cfg: MyoArmConfig):
    """``(model, loop, reference, start state)`` of ``cfg``; the start holds still (holding activations)."""
    model = MuJoCoModel.from_mjmodel(load_mjmodel("myo:arm"), control=ARM_JOINTS)
    names = model.controlled_names
    q0 = np.array([math.radians(cfg.start_deg.get(n, 0.0)) for n in names])
    q1 = np.array([math.radians(cfg.target_deg.get(n, cfg.start_deg.get(n, 0.0))) for n in names])
    check_in_range(model, "start_deg", q0)
    check_in_range(model, "target_deg", q1)
    loop = MuscleLoop(model, LawParams(omega_n=cfg.omega_n, dt=cfg.dt))
    m = model.mjmodel
    d = model.make_data(q0)
    for j in model.excluded:  # the fingers' flexion joints, relaxed
        if j.startswith(("mcp", "pm", "md")) and "abduction" not in j:
            d.qpos[model.joint(j).qpos] = math.radians(cfg.finger_flexion_deg)
    mujoco.mj_forward(m, d)
    mujoco.mj_step1(m, d)
    d.act[model.act_adr] = loop.holding_activation(d)[0]
    return model, loop, MinimumJerk(q0, q1, cfg.move_duration), d


def run(cfg: MyoArmConfig) -> LoopResult:
    """Simulate the reach with the compiled loop."""
    _, loop, ref, d = build(cfg)
    return loop.run(ref, cfg.duration, d=d)


def summarize(result: LoopResult) -> dict:
    """Per-joint RMS and max tracking error [deg], allocation status and real-time factor."""
    err = np.degrees(result.position - result.q_ref)
    sim = float(result.time[-1])
    return {
        "joints": list(result.joint_names),
        "rms_error_deg": dict(zip(result.joint_names, np.sqrt(np.mean(err**2, axis=0)).round(6).tolist())),
        "max_error_deg": dict(zip(result.joint_names, np.abs(err).max(axis=0).round(6).tolist())),
        "infeasible_fraction": float(np.mean(result.status != ST_EXACT)),
        "finite": bool(np.all(np.isfinite(result.position))),
        "simulated_s": sim, "wall_s": result.wall, "real_time_factor": sim / result.wall if result.wall > 0 else None,
    }
