"""External perturbations: torque pulses and steps on joints, pushes on avatar bodies.

A spec string (CLI ``--perturb``) lists perturbations separated by ``;``:

- ``pulse:T0:DURATION:TORQUE`` -- joint torque ``TORQUE`` [N m] from ``T0`` for ``DURATION`` [s];
- ``step:T0:TORQUE`` -- joint torque ``TORQUE`` [N m] from ``T0`` [s] to the end;
- ``push:BODY:T0:DURATION:FX,FY,FZ`` -- a force [N] on an avatar body (MuJoCo
  ``xfrc_applied``, world frame, at the body's centre of mass).

Joint perturbations act on the elbow (1-DOF) or, on the avatar, add ``JOINT=``
before the torque: ``pulse:0.5:0.05:elbow_flex_r=5``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from limbctl.errors import LimbctlError, parse_enum


class Kind(enum.Enum):
    PULSE = "pulse"
    STEP = "step"
    PUSH = "push"


@dataclass(frozen=True)
class Perturbation:
    """One perturbation.

    Attributes
    ----------
    kind : Kind
    t0 : float
        Onset [s].
    duration : float
        [s]; ``inf`` for a step.
    torque : float
        Joint torque [N m] (PULSE, STEP).
    joint : str or None
        Joint name on a multi-joint plant (None: the elbow / joint 0).
    body : str or None
        Body name (PUSH).
    force : tuple of float
        Force [N] in the world frame (PUSH).
    """

    kind: Kind
    t0: float
    duration: float
    torque: float = 0.0
    joint: str | None = None
    body: str | None = None
    force: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def steps(self, dt: float) -> tuple[int, float]:
        """Control periods ``[k0, k1)`` during which the perturbation acts (``k1`` may be inf)."""
        k0 = int(round(self.t0 / dt))
        k1 = math.inf if math.isinf(self.duration) else int(round((self.t0 + self.duration) / dt))
        return k0, k1

    def active(self, t: float, dt: float) -> bool:
        """Whether it acts over the control period starting at ``t`` [s] (periods of ``dt`` [s]).

        Decided on the period index, so float time never adds or drops a period.
        """
        k0, k1 = self.steps(dt)
        return k0 <= int(round(t / dt)) < k1


def _num(text: str, what: str, spec: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise LimbctlError(f"--perturb {spec!r}: {what} must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise LimbctlError(f"--perturb {spec!r}: {what} must be finite, got {text!r}")
    return x


USAGE = "pulse:T0:DURATION:TORQUE, step:T0:TORQUE or push:BODY:T0:DURATION:FX,FY,FZ (s, N m, N)"


def parse(spec: str, run_duration: float) -> tuple[Perturbation, ...]:
    """Parse a ``;``-separated spec; every onset must lie inside the run ``[0, run_duration)`` [s]."""
    out = []
    for part in (p.strip() for p in spec.split(";")):
        if not part:
            continue
        f = part.split(":")
        try:
            kind = parse_enum(f"--perturb {part!r}: kind", f[0].strip().lower(), Kind)
        except LimbctlError as e:
            raise LimbctlError(f"{e} ({USAGE})") from None
        n_fields = {Kind.PULSE: 4, Kind.STEP: 3, Kind.PUSH: 5}[kind]
        if len(f) != n_fields:
            raise LimbctlError(f"--perturb {part!r}: expected {USAGE}")
        joint = None
        if kind is Kind.PUSH:
            body = f[1].strip()
            t0, dur = _num(f[2], "T0 [s]", part), _num(f[3], "DURATION [s]", part)
            comps = f[4].split(",")
            if len(comps) != 3:
                raise LimbctlError(f"--perturb {part!r}: force must be FX,FY,FZ [N]")
            force = tuple(_num(c, "force [N]", part) for c in comps)
            p = Perturbation(kind, t0, dur, body=body, force=force)
        else:
            t0 = _num(f[1], "T0 [s]", part)
            dur = _num(f[2], "DURATION [s]", part) if kind is Kind.PULSE else math.inf
            last = f[-1]
            if "=" in last:
                joint, last = (x.strip() for x in last.split("=", 1))
            p = Perturbation(kind, t0, dur, torque=_num(last, "TORQUE [N m]", part), joint=joint)
        if not 0.0 <= p.t0 < run_duration:
            raise LimbctlError(f"--perturb {part!r}: T0 must be within [0, {run_duration:g}) s (the run), got {p.t0:g}")
        if not p.duration > 0:
            raise LimbctlError(f"--perturb {part!r}: DURATION must be > 0 s, got {p.duration:g}")
        out.append(p)
    if not out:
        raise LimbctlError(f"--perturb: empty spec; expected {USAGE}")
    return tuple(out)


def push_bodies(m) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The bodies of MuJoCo model ``m`` a push can move, and those welded to the world, by name.

    A body is welded to the world when no joint lies between them (MuJoCo's ``body_weldid`` is 0;
    mocap bodies, which MuJoCo moves kinematically, too): a force on it goes into the weld and moves
    nothing, as on the avatar's pelvis (:mod:`limbctl.models.avatar`).
    """
    movable, welded = [], []
    for b in range(1, m.nbody):
        (welded if m.body_weldid[b] == 0 else movable).append(m.body(b).name)
    return tuple(movable), tuple(welded)


def check_push_body(body, bodies: tuple[str, ...], welded: tuple[str, ...] = ()) -> None:
    """Raise :class:`LimbctlError` (one line) unless a push may act on ``body``: one of ``bodies``
    (:func:`push_bodies`' first). A body of ``welded`` is refused with the reason, any other with
    the allowed ones. The one check of every push: ``--perturb``, the live page's, the loops'."""
    allowed = ", ".join(bodies) if bodies else "none (this plant takes no pushes)"
    if body in welded:
        raise LimbctlError(f"body {body!r} is welded to the world (no joint between them): a push on it moves "
                           f"nothing; allowed: {allowed}")
    if body not in bodies:
        raise LimbctlError(f"unknown body {body!r}; allowed: {allowed}")


def check_targets(perts, joint_names: tuple[str, ...], body_names: tuple[str, ...] = (),
                  joint_required: bool = False, welded: tuple[str, ...] = ()) -> None:
    """Raise :class:`LimbctlError` unless every perturbation names a joint or body of the plant.

    The message quotes the perturbation, echoes the unknown name and lists the
    allowed ones. ``joint_required``: a joint torque must name its joint (a
    multi-joint plant; on the elbow, joint 0 is the default). ``body_names``, ``welded``: the
    bodies a push may act on and those welded to the world (:func:`push_bodies`).
    """
    for p in perts:
        spec = _spec(p)
        if p.kind is Kind.PUSH:
            try:
                check_push_body(p.body, body_names, welded)
            except LimbctlError as exc:
                raise LimbctlError(f"--perturb {spec!r}: {exc}") from None
        elif p.joint is None:
            if joint_required:
                raise LimbctlError(f"--perturb {spec!r}: name the joint (JOINT=TORQUE); allowed: "
                                   f"{', '.join(joint_names)}")
        elif p.joint not in joint_names:
            raise LimbctlError(f"--perturb {spec!r}: unknown joint {p.joint!r}; allowed: {', '.join(joint_names)}")


def _spec(p: Perturbation) -> str:
    """The spec text of one perturbation (as :func:`parse` reads it)."""
    if p.kind is Kind.PUSH:
        return f"push:{p.body}:{p.t0:g}:{p.duration:g}:{','.join(f'{x:g}' for x in p.force)}"
    torque = f"{p.joint}={p.torque:g}" if p.joint is not None else f"{p.torque:g}"
    if p.kind is Kind.STEP:
        return f"step:{p.t0:g}:{torque}"
    return f"pulse:{p.t0:g}:{p.duration:g}:{torque}"


def joint_torque_fn(perts, joint_names: tuple[str, ...], dt: float):
    """``t -> tau_ext`` [N m] ``(n_dof,)`` for the joint perturbations (None if there are none),
    held over control periods of ``dt`` [s]."""
    jp = [p for p in perts if p.kind is not Kind.PUSH]
    if not jp:
        return None
    idx = []
    for p in jp:
        if p.joint is None:
            idx.append(0)
        elif p.joint in joint_names:
            idx.append(joint_names.index(p.joint))
        else:
            raise LimbctlError(f"--perturb: unknown joint {p.joint!r}; allowed: {', '.join(joint_names)}")
    n = len(joint_names)

    def tau(t: float) -> np.ndarray:
        out = np.zeros(n)
        for p, i in zip(jp, idx):
            if p.active(t, dt):
                out[i] += p.torque
        return out

    return tau


def onset(perts) -> float:
    """First onset [s]."""
    return min(p.t0 for p in perts)
