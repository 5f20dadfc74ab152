"""Motions: key-pose sequences in TOML files, and the reference they generate.

A motion file lists key poses in degrees for named joints; joints a pose does
not name hold the previous value. Between poses, the target generator follows
a minimum-jerk trajectory (Flash & Hogan 1985) whose ``q_d, qd_d, qdd_d`` feed
the controllers; the :mod:`limbctl.reference.fsm` decides when to move on. Example::

    name = "wave"
    loop = true            # after the last pose go to `loop_to` (default: the first pose)
    loop_to = "out"

    [start]                # optional initial pose [deg]
    shoulder_abd_r = 10

    [[pose]]
    name = "raise"
    move = 0.8             # minimum-jerk movement time [s]
    hold = 0.2             # dwell [s]
    advance = "time"       # or "reached"
    tolerance_deg = 2.0    # for advance = "reached"
    next = "raise"         # optional branch to a named pose
    stiffness = { elbow_flex_r = 20.0 }   # optional joint stiffness [N m/rad]
    joints = { shoulder_abd_r = 150, elbow_flex_r = 60 }

A motion for a MuJoCo muscle model (``limbctl animate --model``, :func:`load_model_motion`) names
the model's own joints, in degrees for hinges (metres for slides), in the model's sign convention;
``limbctl model MODEL`` lists them with their roles and ranges. It may add::

    control = ["shoulder_elv_r", "elbow_flexion_r"]   # joints the law drives (default: those named)

A ball joint a muscle crosses takes its target as a rotation vector in degrees, ``shoulder = [x, y, z]``:
the turn of ``|(x, y, z)|`` deg about the axis ``(x, y, z)`` from the joint's identity (MuJoCo's ball
``qpos`` ``exp(r/2)``, its ``axisangle`` with the angle folded into the axis; MuJoCo's
``mju_quat2Vel``/``mju_axisAngle2Quat``), not Euler angles. Between poses it turns along the geodesic
``q(t) = q_a exp(s(t) log(q_a^-1 q_b))`` with the minimum-jerk profile ``s`` (:class:`TabulatedReference`).

Joints a muscle crosses that ``control`` leaves out move under whatever acts on them; ``[start]``
may still set their initial angle. A joint no muscle crosses, or one an equality drives from
another joint, is refused in one line: the law cannot move it.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from limbctl.errors import LimbctlError, check_not_directory, parse_enum
from limbctl.reference.fsm import END, Advance, Phase, next_phase
from limbctl.reference.targets import REF_MINJERK, evaluate_reference

MOTION_KEYS = {"name", "description", "loop", "loop_to", "start", "pose"}
MODEL_MOTION_KEYS = MOTION_KEYS | {"control"}
"""Fields of a motion for a MuJoCo muscle model (:func:`load_model_motion`)."""
POSE_KEYS = {"name", "move", "hold", "advance", "tolerance_deg", "timeout", "next", "joints", "stiffness"}


@dataclass(frozen=True)
class Motion:
    """A validated motion for a given set of joints (angles in rad)."""

    name: str
    joint_names: tuple[str, ...]
    start: np.ndarray
    phases: tuple[Phase, ...]
    stiffness: tuple[dict, ...]
    loop: bool
    source: str
    dt: float | None = None
    """Control period [s] the times were rounded to (None: as written)."""
    balls: tuple[int, ...] = ()
    """The first of each ball joint's three columns (its rotation vector [rad], :func:`load_model_motion`)."""

    def one_pass_duration(self) -> float:
        """Time [s] to play every phase once (by time); whole periods of :attr:`dt` when set."""
        total = float(sum(p.move + p.hold for p in self.phases))
        if self.dt is None:
            return total
        return round(total / self.dt) * self.dt


MODEL_MOTION_PREFIX = "myo_"
"""Shipped motions whose name starts with this are for MyoSuite's models (``animate --model``), not the avatar."""


def _shipped() -> list[str]:
    d = resources.files("limbctl") / "motions"
    return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".toml"))


def shipped_motions(model_motions: bool = False) -> list[str]:
    """Names of the avatar's motions that ship with the package, or (``model_motions``) of those for
    MyoSuite's models (:data:`MODEL_MOTION_PREFIX`)."""
    return [n for n in _shipped() if n.startswith(MODEL_MOTION_PREFIX) == model_motions]


def is_motion_file(name_or_file: str) -> bool:
    """Whether ``--motion`` names a file: it contains a path separator or ends in ``.toml``.

    Anything else is a shipped motion's name, whatever the working directory holds.
    """
    text = str(name_or_file)
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return text.endswith(".toml") or any(c in text for c in seps)


def motion_path(name_or_file: str) -> Path:
    """Path of a shipped motion by name, or of a user's file (see :func:`is_motion_file`).

    A shipped name wins: ``wave`` is the shipped wave even beside a folder or
    file called ``wave``; ``./wave`` or ``wave.toml`` is a file.
    """
    text = str(name_or_file)
    if is_motion_file(text):
        p = Path(text)
        check_not_directory("--motion", text)
        if not p.is_file():
            raise LimbctlError(f"--motion: no such file {text!r}")
        return p
    if text not in _shipped():
        raise LimbctlError(f"--motion must be a file or one of {', '.join(_shipped())}; got {text!r} "
                           "(a file is given as a path: it contains '/' or ends in .toml)")
    return Path(str(resources.files("limbctl") / "motions" / f"{text}.toml"))


def load_motion(name_or_file: str, joint_names, joint_ranges, dt: float | None = None) -> Motion:
    """Read and validate a motion file against the plant's joints and ranges [rad].

    ``dt``: the control period [s]; when given, every time of the motion
    (``move``, ``hold``, ``timeout``) is rounded to whole periods (``move`` to at
    least one), so that a pass through the motion is a whole number of periods.

    Every problem raises :class:`LimbctlError` naming the file, the field and
    the allowed values.
    """
    path = motion_path(name_or_file)
    src = path.name
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise LimbctlError(f"{src}: malformed TOML: {exc}") from None
    except UnicodeDecodeError:
        raise LimbctlError(f"{src}: not a UTF-8 text file") from None
    return parse_motion(doc, src, tuple(joint_names), np.asarray(joint_ranges, float), dt)


def _num(src, field, value, lo, hi=None, unit="", strict=False):
    """A finite number in [lo, hi] (or > lo when ``strict``), else a one-line error."""
    u = f" {unit}" if unit else ""
    allowed = f"within [{lo:g}, {hi:g}]{u}" if hi is not None else f"{'>' if strict else '>='} {lo:g}{u}"
    ok = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    if not ok or value < lo or (strict and value <= lo) or (hi is not None and value > hi):
        raise LimbctlError(f"{src}: {field} must be a number {allowed}, got {value!r}")
    return float(value)


def _joint_value(src, field, value, lo, hi, unit="deg"):
    """A joint coordinate given in ``unit`` (``deg`` for a hinge, range ``[lo, hi]`` in rad; ``m`` for a
    slide, range in m) within its range, in the model's unit, else a one-line error.

    The range is checked as it is printed, here and by ``limbctl model`` (to 6 significant digits),
    so that a printed endpoint is accepted; the value is then clipped into the range the model holds,
    which a radian-degree round trip or a model's rounded radians put a few 1e-7 deg off the printed
    value (the avatar's 180 deg is 179.99999979).
    """
    deg = unit == "deg"
    shown_lo, shown_hi = (float(f"{math.degrees(x) if deg else x:g}") for x in (lo, hi))
    v = _num(src, field, value, shown_lo, shown_hi, unit)
    return min(max(math.radians(v) if deg else v, lo), hi)


def _pose(src, field, table, joint_names, ranges, base, linear=frozenset(), balls=()):
    """``base`` [rad] with the joints ``table`` names set: degrees, or metres for those in ``linear``; a ball
    joint (its first column in ``balls``) a rotation vector ``[x, y, z]`` in degrees."""
    if not isinstance(table, dict):
        raise LimbctlError(f"{src}: {field} must be a table of joint = degrees")
    q = base.copy()
    for jn, deg in table.items():
        if jn not in joint_names:
            raise LimbctlError(f"{src}: {field}.{jn}: unknown joint; allowed: {', '.join(dict.fromkeys(joint_names))}")
        i = joint_names.index(jn)
        if i in balls:
            if not (isinstance(deg, list) and len(deg) == 3):
                raise LimbctlError(f"{src}: {field}.{jn}: a ball joint's target must be a rotation vector [x, y, z] "
                                   f"in deg (the turn |r| about the axis r), got {deg!r}")
            for k in range(3):
                q[i + k] = math.radians(_num(src, f"{field}.{jn}[{k}]", deg[k], -360.0, 360.0, "deg"))
            continue
        q[i] = _joint_value(src, f"{field}.{jn}", deg, ranges[i, 0], ranges[i, 1], "m" if jn in linear else "deg")
    return q


def _whole_periods(x: float, dt: float | None, at_least: int = 0) -> float:
    """``x`` [s] rounded to whole control periods of ``dt`` [s] (unchanged when ``dt`` is None)."""
    if dt is None:
        return x
    return max(at_least, round(x / dt)) * dt


def parse_motion(doc: dict, src: str, joint_names: tuple[str, ...], ranges: np.ndarray,
                 dt: float | None = None, start_default=None, linear=frozenset(), balls=()) -> Motion:
    """Validate a parsed motion document (see the module docstring for the format).

    ``dt`` [s]: round the motion's times to whole control periods (see :func:`load_motion`).
    ``start_default`` [rad]: the start of joints ``[start]`` does not name (default 0).
    ``linear``: names of the joints whose values (and ``ranges``) are in metres (slides), not degrees.
    ``balls``: the first column of each ball joint's three (``joint_names`` repeats its name), given as
    rotation vectors in degrees.
    """
    if dt is not None and not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise LimbctlError(f"dt must be a finite number > 0 s, got {dt!r}")
    unknown = set(doc) - MOTION_KEYS
    if unknown:
        raise LimbctlError(f"{src}: unknown field {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(MOTION_KEYS))}")
    poses = doc.get("pose")
    if not isinstance(poses, list) or not poses:
        raise LimbctlError(f"{src}: pose must be a non-empty array of tables ([[pose]])")
    for field in ("name", "description"):
        if not isinstance(doc.get(field, ""), str):
            raise LimbctlError(f"{src}: {field} must be a string, got {doc[field]!r}")
    base = np.zeros(len(joint_names)) if start_default is None else np.array(start_default, dtype=float)
    start = _pose(src, "start", doc.get("start", {}), joint_names, ranges, base, linear, balls)
    names = []
    for k, p in enumerate(poses):
        if not isinstance(p, dict):
            raise LimbctlError(f"{src}: pose[{k}] must be a table")
        if not isinstance(p.get("name", ""), str):
            raise LimbctlError(f"{src}: pose[{k}].name must be a string, got {p['name']!r}")
        names.append(p.get("name", f"pose{k}"))
    if len(set(names)) != len(names):
        raise LimbctlError(f"{src}: pose names must be unique, got {names}")
    loop = doc.get("loop", False)
    if not isinstance(loop, bool):
        raise LimbctlError(f"{src}: loop must be true or false, got {loop!r}")
    loop_to = doc.get("loop_to", names[0])
    if loop_to not in names:
        raise LimbctlError(f"{src}: loop_to must name a pose ({', '.join(names)}), got {loop_to!r}")
    phases, stiff = [], []
    prev = start
    for k, p in enumerate(poses):
        f = f"pose[{k}]"
        bad = set(p) - POSE_KEYS
        if bad:
            raise LimbctlError(f"{src}: {f}: unknown field {sorted(bad)[0]!r}; allowed: {', '.join(sorted(POSE_KEYS))}")
        if "move" not in p:
            raise LimbctlError(f"{src}: {f}.move is required (> 0 s)")
        move = _whole_periods(_num(src, f"{f}.move", p["move"], 0, None, "s", strict=True), dt, 1)
        hold = _whole_periods(_num(src, f"{f}.hold", p.get("hold", 0.0), 0, None, "s"), dt)
        advance = parse_enum(f"{src}: {f}.advance", p.get("advance", "time"), Advance)
        tol = math.radians(_num(src, f"{f}.tolerance_deg", p.get("tolerance_deg", 2.0), 0, 90, "deg"))
        timeout = _whole_periods(_num(src, f"{f}.timeout", p.get("timeout", 1.0), 0, None, "s"), dt)
        nxt = p.get("next")
        if nxt is None:
            nxt_i = k + 1 if k + 1 < len(poses) else (names.index(loop_to) if loop else END)
        elif nxt not in names:
            raise LimbctlError(f"{src}: {f}.next must name a pose ({', '.join(names)}), got {nxt!r}")
        else:
            nxt_i = names.index(nxt)
        q = _pose(src, f"{f}.joints", p.get("joints", {}), joint_names, ranges, prev, linear, balls)
        st = p.get("stiffness", {})
        if not isinstance(st, dict):
            raise LimbctlError(f"{src}: {f}.stiffness must be a table of joint = N m/rad")
        for jn, kv in st.items():
            if jn not in joint_names:
                raise LimbctlError(f"{src}: {f}.stiffness.{jn}: unknown joint; allowed: {', '.join(joint_names)}")
            _num(src, f"{f}.stiffness.{jn}", kv, 0, None, "N m/rad")
        stiff.append(dict(st))
        phases.append(Phase(names[k], q, move, hold, advance, tol, timeout, nxt_i))
        prev = q
    return Motion(doc.get("name", src), joint_names, start, tuple(phases), tuple(stiff), loop, src,
                  None if dt is None else float(dt), tuple(balls))


class MotionReference:
    """The target generator: minimum-jerk segments between the FSM's key poses.

    Call :meth:`update` with the plant's pose at each control instant (the FSM
    may advance), then call the object for ``(q_d, qd_d, qdd_d)``.
    """

    def __init__(self, motion: Motion):
        self.motion = motion
        self.phase = 0
        self.t_phase = 0.0
        self.seg_start = motion.start.copy()
        self.history: list[tuple[float, int]] = [(0.0, 0)]
        if any(motion.stiffness):
            names = motion.joint_names
            self._stiffness = [np.array([st.get(j, 0.0) for j in names], dtype=float) for st in motion.stiffness]
        else:
            self._stiffness = None

    @property
    def target(self) -> np.ndarray:
        """The current phase's key pose [rad]."""
        return self.motion.phases[self.phase].target

    @property
    def stiffness(self) -> np.ndarray | None:
        """Target joint stiffness of the current pose [N m/rad] (0: none), or None if the motion sets none."""
        return self._stiffness[self.phase] if self._stiffness is not None else None

    def update(self, t: float, q: np.ndarray) -> None:
        p = self.motion.phases[self.phase]
        err = float(np.max(np.abs(q - p.target)))
        k = next_phase(self.motion.phases, self.phase, t - self.t_phase, err)
        if k != self.phase:
            self.seg_start = p.target.copy()
            self.phase, self.t_phase = k, t
            self.history.append((t, k))

    def __call__(self, t: float):
        p = self.motion.phases[self.phase]
        return evaluate_reference(REF_MINJERK, self.seg_start, p.target, p.move, self.t_phase, t)


@dataclass(frozen=True)
class ModelMotion:
    """A motion validated against a MuJoCo muscle model (:func:`load_model_motion`).

    Attributes
    ----------
    motion : Motion
        Over the controlled joints (:attr:`control`, in the model's order).
    control : tuple of str
        The joints the law drives.
    initial : dict of str to float
        ``[start]`` angles [rad] of crossed joints left out of control (they start there and move freely).
    """

    motion: Motion
    control: tuple[str, ...]
    initial: dict


def _motion_doc(name_or_file: str) -> tuple[dict, str]:
    path = motion_path(name_or_file)
    try:
        return tomllib.loads(path.read_text()), path.name
    except tomllib.TOMLDecodeError as exc:
        raise LimbctlError(f"{path.name}: malformed TOML: {exc}") from None
    except UnicodeDecodeError:
        raise LimbctlError(f"{path.name}: not a UTF-8 text file") from None


def load_model_motion(name_or_file: str, model, dt: float | None = None) -> ModelMotion:
    """Read a motion for the MuJoCo muscle model ``model`` (a :class:`limbctl.plants.mujoco_model.MuJoCoModel`
    built with every crossed joint controlled, so that its roles say what each joint is).

    Every joint the file names is checked against the model: unknown joints, joints no muscle
    crosses (:attr:`~limbctl.plants.mujoco_model.DofRole.UNCROSSED`) and joints an equality drives
    (``DEPENDENT``) are refused in one line naming the file and the field; angles are checked
    against the joint's range, in degrees for a hinge and metres for a slide. The start of a controlled
    joint ``[start]`` does not name is the model's ``qpos0`` (clipped to the range).
    """
    from limbctl.plants.mujoco_model import DofRole

    doc, src = _motion_doc(name_or_file)
    if not isinstance(doc, dict):
        raise LimbctlError(f"{src}: not a motion table")
    unknown = set(doc) - MODEL_MOTION_KEYS
    if unknown:
        raise LimbctlError(f"{src}: unknown field {sorted(unknown)[0]!r}; allowed: {', '.join(sorted(MODEL_MOTION_KEYS))}")
    movable = [n for n in model.joint_names if model.joint(n).role in (DofRole.CONTROLLED, DofRole.EXCLUDED)]

    def check_name(field: str, jn: str) -> None:
        if jn not in model.joint_names:
            raise LimbctlError(f"{src}: {field}.{jn}: unknown joint; allowed: {', '.join(movable)}")
        role = model.joint(jn).role
        if role is DofRole.UNCROSSED:
            raise LimbctlError(f"{src}: {field}.{jn}: no muscle crosses joint {jn!r}, so the law cannot move it "
                               "(it is held by the model's passive forces and limits); remove it from the motion")
        if role is DofRole.DEPENDENT:
            raise LimbctlError(f"{src}: {field}.{jn}: joint {jn!r} is driven by an equality from another joint; "
                               "name that joint instead")

    named: list[str] = []
    tables = [("start", doc.get("start", {}))]
    poses = doc.get("pose")
    if isinstance(poses, list):
        tables += [(f"pose[{k}].joints", p.get("joints", {})) for k, p in enumerate(poses) if isinstance(p, dict)]
        tables += [(f"pose[{k}].stiffness", p.get("stiffness", {})) for k, p in enumerate(poses) if isinstance(p, dict)]
    for field, table in tables:
        if not isinstance(table, dict):
            raise LimbctlError(f"{src}: {field} must be a table of joint = degrees")
        for jn in table:
            check_name(field, jn)
            if field != "start" and jn not in named:
                named.append(jn)
    ctl = doc.get("control")
    if ctl is None:
        control = [n for n in model.joint_names if n in named or n in doc.get("start", {})]
    else:
        if not isinstance(ctl, list) or not ctl or not all(isinstance(x, str) for x in ctl):
            raise LimbctlError(f"{src}: control must be a non-empty array of joint names, got {ctl!r}")
        for jn in ctl:
            check_name("control", jn)
        for jn in named:
            if jn not in ctl:
                raise LimbctlError(f"{src}: a pose names joint {jn!r}, which control leaves out; add it to control")
        control = [n for n in model.joint_names if n in ctl]
    if not control:
        raise LimbctlError(f"{src}: the motion names no joint; allowed: {', '.join(movable)}")
    ball = [model.joint(n).kind == mujoco.mjtJoint.mjJNT_BALL for n in control]
    columns = tuple(n for n, b in zip(control, ball) for _ in range(3 if b else 1))  # a ball: three
    infos = [model.joint(n) for n in columns]
    balls = tuple(i for i in range(len(columns)) if ball[control.index(columns[i])] and (i == 0 or columns[i - 1] != columns[i]))
    ranges = np.array([(-math.inf, math.inf) if b else i.range for i, b in
                       zip(infos, (ball[control.index(c)] for c in columns))], dtype=float)
    q0 = np.array([min(max(float(model.mjmodel.qpos0[i.qpos]), r[0]), r[1]) for i, r in zip(infos, ranges)])
    for c in balls:  # a ball starts at its qpos0's rotation vector
        r = np.zeros(3)
        mujoco.mju_quat2Vel(r, np.array(model.mjmodel.qpos0[infos[c].qpos:infos[c].qpos + 4]), 1.0)
        q0[c:c + 3] = r
    start_tab = doc.get("start", {})
    initial = {}
    for jn, deg in start_tab.items():
        if jn not in control:
            info = model.joint(jn)
            initial[jn] = _joint_value(src, f"start.{jn}", deg, *info.range, info.unit)
    body = {k: v for k, v in doc.items() if k != "control"}
    body["start"] = {k: v for k, v in start_tab.items() if k in control}
    linear = frozenset(i.name for i in infos if i.unit == "m")
    motion = parse_motion(body, src, columns, ranges, dt, start_default=q0, linear=linear, balls=balls)
    return ModelMotion(motion, tuple(control), initial)


def _ball_segment(r_a: np.ndarray, r_b: np.ndarray, move: float, t0: float, t: float) -> np.ndarray:
    """``(3, 3)``: the rows ``(r*, omega*, alpha*)`` at ``t`` [s] of the turn from ``exp(r_a)`` to ``exp(r_b)``
    (rotation vectors [rad]) along the geodesic ``q_a exp(s u)``, ``u = log(q_a^-1 q_b)``, with Flash & Hogan's
    minimum-jerk ``s`` over ``move`` [s] from ``t0``: ``r* = log(q*)``, ``omega* = s' u``, ``alpha* = s'' u`` (in
    ``q*``'s frame: ``u`` is the axis of the relative turn, the same in every frame along it)."""
    from limbctl.control.so3 import quat_exp, quat_log, quat_sub

    qa, qb, u, qs, rs, out = np.zeros(4), np.zeros(4), np.zeros(3), np.zeros(4), np.zeros(4), np.zeros((3, 3))
    quat_exp(np.asarray(r_a, float), qa)
    quat_exp(np.asarray(r_b, float), qb)
    quat_sub(qb, qa, u)
    s, sd, sdd = (float(x[0]) for x in evaluate_reference(REF_MINJERK, np.zeros(1), np.ones(1), move, t0, t))
    quat_exp(s * u, rs)
    mujoco.mju_mulQuat(qs, qa, rs)
    quat_log(qs, out[0])
    out[1], out[2] = sd * u, sdd * u
    return out


class TabulatedReference:
    """A motion's reference sampled at ``t_k = k dt`` (the FSM advanced on the reference itself), as the
    ``reference(t) -> (q, qd, qdd)`` callable :class:`limbctl.loop.muscle_loop.MuscleLoop` takes.

    With ``advance = "reached"`` a pose ends when the *reference* is within tolerance, i.e. at the end of
    its move: a planned schedule, not a closed-loop one (the loop runs the whole table compiled).
    """

    def __init__(self, motion: Motion, dt: float, n_periods: int):
        mr = MotionReference(motion)
        n = len(motion.joint_names)
        self.dt = float(dt)
        self.table = np.empty((n_periods + 1, 3, n))
        q = motion.start.copy()
        for k in range(n_periods + 1):
            t = k * self.dt
            mr.update(t, q)
            q, qd, qdd = (np.asarray(a, float).reshape(n) for a in mr(t))
            self.table[k] = q, qd, qdd
            for c in motion.balls:  # a ball joint: the geodesic from the segment's start, minimum jerk
                self.table[k, :, c:c + 3] = _ball_segment(mr.seg_start[c:c + 3], mr.target[c:c + 3],
                                                          motion.phases[mr.phase].move, mr.t_phase, t)
        self.history = list(mr.history)

    def __call__(self, t):
        t = np.asarray(t, float)
        k = np.rint(t / self.dt).astype(int)
        if np.any(np.abs(k * self.dt - t) > 1e-9 * max(1.0, float(np.max(np.abs(t))))) or np.any(k < 0) \
                or np.any(k >= self.table.shape[0]):
            raise LimbctlError(f"the tabulated reference is defined at whole periods 0..{self.table.shape[0] - 1} "
                               f"of {self.dt:g} s only")
        rows = self.table[k]
        return rows[..., 0, :], rows[..., 1, :], rows[..., 2, :]
