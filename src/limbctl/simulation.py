"""The fixed-period control loop and the record it produces.

At each control instant ``t_k = k dt`` the controller reads the plant and
the reference and chooses excitations, which are held while the plant is
integrated to ``t_{k+1}`` (:meth:`limbctl.plants.plant.Plant.step`). Everything is
recorded in one :class:`SimResult`, which plotting and export only consume.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from limbctl.errors import LimbctlError, check_positive
from limbctl.io import OutputSet, csv_text
from limbctl.plants.divergence import (
    DIV_OK, NO_INDEX, NO_RANGE, NO_STATE, NO_WARNINGS, divergence_error, state_divergence)


MAX_RECORD_BYTES = 4 * 2**30
"""Largest record a run may allocate [B]: 4 GiB leaves room for the outputs written from it on
a common 8-16 GB machine. The elbow's 2e7-step cap (about 2.4 GB) lies within it; the 25-joint
avatar's record takes 2,858 B per step, so it allows 1.5 million steps (25 min at 1 kHz)."""


def record_bytes_per_step(n_dof: int, n_muscles: int) -> int:
    """Bytes one control instant adds to a :class:`SimResult`: 8 float rows per joint
    (q, qd, the three reference rows, target, torque, external torque), 3 per muscle
    (excitation, activation, force), 2 boolean rows per joint, and the time."""
    return 8 * (8 * n_dof + 3 * n_muscles + 1) + 2 * n_dof


def check_record_size(n_steps: int, dt: float, n_dof: int, n_muscles: int) -> None:
    """Refuse, before allocating, a run whose record would exceed :data:`MAX_RECORD_BYTES`."""
    per = record_bytes_per_step(n_dof, n_muscles)
    cap = MAX_RECORD_BYTES // per - 1
    if n_steps > cap:
        raise LimbctlError(
            f"duration/dt = {n_steps:.4g} control steps, but a record of {n_dof} joints and {n_muscles} muscles "
            f"({per} B per step) is capped at {cap:,} steps ({MAX_RECORD_BYTES / 2**30:g} GiB; {cap * dt:.4g} s at "
            f"dt {dt:g} s): shorten the duration or the motion, or raise dt")


@dataclass(frozen=True)
class SimResult:
    """One closed-loop run, sampled at every control instant (``N + 1`` rows).

    Row ``k`` holds the state at ``t_k`` and the excitation chosen there
    (applied over ``[t_k, t_{k+1}]``; the last row's is not applied).

    Attributes
    ----------
    time : (N+1,) time [s]
    position, qd : (N+1, n_dof) angle q [rad], velocity [rad/s]
    q_ref, qd_ref, qdd_ref : (N+1, n_dof) reference [rad, rad/s, rad/s^2]
    target : (N+1, n_dof) commanded pose [rad]
    excitation, activation : (N+1, n_muscles) [-]
    force : (N+1, n_muscles) muscle force [N]
    torque : (N+1, n_dof) net muscle torque [N m]
    external_torque : (N+1, n_dof) applied perturbation [N m]
    saturated : (N+1, n_dof) bool, an excitation was clipped at that instant
    joint_names, muscle_names : names for export
    meta : JSON-able description of the run (parameters, gains, plane)

    The saved files keep the symbols as keys (``t``, ``q``, ``qd``, ... in ``.npz``; ``t_s``, ``q_deg``
    columns in ``.csv``).
    """

    time: np.ndarray
    position: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    target: np.ndarray
    excitation: np.ndarray
    activation: np.ndarray
    force: np.ndarray
    torque: np.ndarray
    external_torque: np.ndarray
    saturated: np.ndarray
    joint_names: tuple[str, ...]
    muscle_names: tuple[str, ...]
    meta: dict = field(default_factory=dict)
    stiffness_unreachable: np.ndarray | None = None
    """(N+1, n_dof) bool: a target stiffness could not be reached at that instant."""
    ground: dict | None = None
    """A body on a free root (the avatar's ``--root physics``): ``root_q``, ``root_q_ref`` (N+1, 7) [m, quaternion],
    ``contact_force``, ``contact_force_applied`` (N+1, 3) [N], ``contact_gap`` (N+1,) [N], ``root_wrench`` (N+1, 6)
    [N, N m] (unmet), ``contact_rows`` (N+1,) (:data:`limbctl.loop.skeleton.GROUND_FIELDS`); None otherwise."""
    scratch: dict = field(default_factory=dict, repr=False, compare=False)
    """Working buffers of the run (reference rows, allocation status and residuals), never written out:
    a later run recording over this result (``out=``) reuses them instead of touching fresh memory."""

    @property
    def dt(self) -> float:
        return float(self.time[1] - self.time[0])

    def columns(self) -> dict[str, np.ndarray]:
        """Named 1-D columns in export units (degrees, newtons)."""
        single = len(self.joint_names) == 1
        cols: dict[str, np.ndarray] = {"t_s": self.time}
        for i, j in enumerate(self.joint_names):
            sfx = "" if single else f"_{j}"
            cols[f"q_deg{sfx}"] = np.degrees(self.position[:, i])
            cols[f"qdot_deg_s{sfx}"] = np.degrees(self.qd[:, i])
            cols[f"target_deg{sfx}"] = np.degrees(self.target[:, i])
        for kind, arr in (("excitation", self.excitation), ("activation", self.activation)):
            for m, name in enumerate(self.muscle_names):
                cols[f"{kind}_{name}"] = arr[:, m]
        for m, name in enumerate(self.muscle_names):
            cols[f"force_{name}_N"] = self.force[:, m]
        cols["saturated"] = np.any(self.saturated, axis=1).astype(float)
        return cols

    def save(self, path: str | Path) -> Path:
        """Write the record to ``path`` (``.csv`` or ``.npz``), atomically."""
        p = Path(path)
        with OutputSet(p.parent) as out:
            self.write_to(out, p.name)
        return p

    def write_to(self, out: OutputSet, name: str) -> None:
        """Write into an :class:`~limbctl.io.OutputSet` as ``name`` (``.csv`` or ``.npz``)."""
        if name.endswith(".csv"):
            out.write_text(name, csv_text(self.columns()))
        elif name.endswith(".npz"):
            arrays = {k: getattr(self, k) for k in (
                "qd", "q_ref", "qd_ref", "qdd_ref", "target", "excitation",
                "activation", "force", "torque", "external_torque", "saturated")}
            arrays.update(self.ground or {})
            with open(out.path(name), "wb") as fh:
                np.savez_compressed(
                    fh, t=self.time, q=self.position, **arrays,
                    joint_names=np.array(self.joint_names), muscle_names=np.array(self.muscle_names),
                )
        else:
            raise LimbctlError(f"output file must end in .csv or .npz, got {name!r}")


@dataclass(frozen=True)
class SignalDependentNoise:
    """Excitation noise whose standard deviation is proportional to the excitation.

    ``e_applied = clip(e (1 + c xi), 0, 1)``, ``xi ~ N(0, 1)`` drawn per muscle and
    control period (Harris & Wolpert 1998, Nature 394:780; the motor noise of
    Osu et al. 2004).

    Attributes
    ----------
    coefficient : float
        ``c`` [-]: standard deviation per unit excitation.
    """

    coefficient: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.coefficient) and self.coefficient >= 0):
            raise LimbctlError(f"noise coefficient must be a finite number >= 0, got {self.coefficient!r}")

    def apply(self, e: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.clip(e * (1.0 + self.coefficient * rng.standard_normal(e.shape)), 0.0, 1.0)


def simulate(
    plant,
    controller,
    reference: Callable,
    duration: float,
    dt: float,
    target=None,
    external_torque: Callable[[float], np.ndarray] | None = None,
    joint_names: tuple[str, ...] | None = None,
    muscle_names: tuple[str, ...] | None = None,
    progress: bool = False,
    meta: dict | None = None,
    noise: SignalDependentNoise | None = None,
    rng: np.random.Generator | None = None,
) -> SimResult:
    """Run the closed loop for ``duration`` [s] at control period ``dt`` [s].

    Parameters
    ----------
    plant : limbctl.plants.plant.Plant
    controller : limbctl.control.controller.FeedbackLinearizingController
    reference : callable
        ``t -> (q_r, qd_r, qdd_r)``, each ``(n_dof,)``. If it has
        ``update(t, q)``, that is called first with the plant's pose.
    target : array_like, optional
        The commanded pose [rad] recorded as ``target`` (default: the
        reference's ``target`` attribute at each instant, else the reference angle).
    external_torque : callable, optional
        ``t -> tau_ext`` [N m] ``(n_dof,)``, held over each period.
    progress : bool
        Show a progress bar.
    noise, rng : SignalDependentNoise, numpy.random.Generator
        Motor noise on the excitations (recorded as applied), drawn from ``rng``.

    Raises
    ------
    SimulationDiverged
        If the state stops being finite; the message gives the time and state.
    """
    check_positive("duration", duration, "s")
    check_positive("dt", dt, "s")
    if noise is not None and rng is None:
        raise LimbctlError("noise needs a numpy.random.Generator (rng)")
    if dt > duration:
        raise LimbctlError(f"dt must be <= duration ({duration:g} s), got {dt:g}")
    if not math.isclose(controller.dt, dt, rel_tol=1e-12):
        raise LimbctlError(f"dt ({dt:g} s) must equal the controller's period ({controller.dt:g} s)")
    n_steps = int(round(duration / dt))
    if abs(n_steps * dt - duration) > 1e-9 * duration:
        raise LimbctlError(f"duration ({duration:g} s) must be a whole number of control periods dt ({dt:g} s)")
    nd, nm = plant.n_dof, plant.n_muscles
    check_record_size(n_steps, dt, nd, nm)
    t = np.arange(n_steps + 1) * dt
    rec = {k: np.empty((n_steps + 1, nd)) for k in ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "torque", "ext")}
    rec_m = {k: np.empty((n_steps + 1, nm)) for k in ("excitation", "activation", "force")}
    sat = np.zeros((n_steps + 1, nd), dtype=bool)
    unreach = np.zeros((n_steps + 1, nd), dtype=bool)
    fixed_target = None if target is None else np.broadcast_to(np.asarray(target, float), (nd,))
    rec["target"] = np.empty((n_steps + 1, nd))
    R = plant.moment_arm_matrix()
    zero = np.zeros(nd)
    bar = tqdm(total=n_steps, disable=not progress, unit="step", desc="simulate", leave=False)
    for k in range(n_steps + 1):
        tk = t[k]
        if hasattr(reference, "update"):
            reference.update(tk, plant.q)  # a state machine may advance on the pose reached
        if getattr(reference, "stiffness", None) is not None:
            controller.stiffness[:] = reference.stiffness  # the pose's joint stiffness
        q_r, qd_r, qdd_r = reference(tk)
        out = controller.update(plant, q_r, qd_r, qdd_r)
        if noise is not None:
            out.excitation = noise.apply(out.excitation, rng)
        tau_ext = zero if external_torque is None else np.asarray(external_torque(tk), float)
        force = plant.muscle_forces()
        rec["q"][k], rec["qd"][k] = plant.q, plant.qd
        rec["q_ref"][k], rec["qd_ref"][k], rec["qdd_ref"][k] = q_r, qd_r, qdd_r
        # the commanded pose: given, else the reference's current key pose, else the reference
        rec["target"][k] = fixed_target if fixed_target is not None else getattr(reference, "target", q_r)
        rec["torque"][k] = R @ force
        rec["ext"][k] = tau_ext
        rec_m["excitation"][k] = out.excitation
        rec_m["activation"][k] = plant.activation
        rec_m["force"][k] = force
        sat[k] = out.saturated
        if out.stiffness_unreachable is not None:
            unreach[k] = out.stiffness_unreachable
        if k == n_steps:
            break
        plant.step(out.excitation, dt, tau_ext)
        values = tuple(np.ascontiguousarray(v, float) for v in (plant.q, plant.qd, plant.activation))
        cause, index = state_divergence(values, math.inf, NO_STATE, NO_STATE, NO_INDEX, NO_INDEX, 0.0, NO_RANGE, 0.0,
                                        NO_WARNINGS, NO_WARNINGS, NO_WARNINGS)
        if cause != DIV_OK:
            bar.close()
            raise divergence_error(cause, index, tk + dt, tk, joint_names or [f"joint{i}" for i in range(nd)],
                                   np.degrees(rec["q"][k]), np.degrees(rec["qd"][k]), values=values,
                                   labels=("q", "qd", "activation"), activation=values[2])
        bar.update()
    bar.close()
    return SimResult(
        time=t, position=rec["q"], qd=rec["qd"], q_ref=rec["q_ref"], qd_ref=rec["qd_ref"], qdd_ref=rec["qdd_ref"],
        target=rec["target"], excitation=rec_m["excitation"], activation=rec_m["activation"], force=rec_m["force"],
        torque=rec["torque"], external_torque=rec["ext"], saturated=sat,
        joint_names=tuple(joint_names or [f"joint{i}" for i in range(nd)]),
        muscle_names=tuple(muscle_names or [f"muscle{j}" for j in range(nm)]),
        meta=dict(meta or {}), stiffness_unreachable=unreach,
    )
