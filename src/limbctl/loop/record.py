"""The record of :class:`limbctl.loop.muscle_loop.MuscleLoop`: :class:`LoopResult` (one row per control
period), the record arrays a chunk is written into (:func:`_record`, :func:`_rows`) and the per-period
applied forces (:func:`_period_rows`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from limbctl.errors import LimbctlError


@dataclass(frozen=True)
class LoopResult:
    """Records of :class:`MuscleLoop`: one row per instant ``t_k = k dt`` (the state at ``t_k`` and what
    the law chose there). :meth:`MuscleLoop.run` gives ``N + 1`` rows ``k = 0 .. N``;
    :meth:`MuscleLoop.advance` the ``n`` rows of the periods it stepped (the end state is the next
    chunk's first row); :meth:`concatenate` joins consecutive chunks.

    The saved records keep the symbols as keys (``joints.npz``, :meth:`arrays`: ``t``, ``q``, ``qd``,
    ``q_ref``, ...), the files users have.

    Attributes
    ----------
    time : ndarray ``(N+1,)`` [s]
        Time of each row.
    position, qd : ndarray ``(N+1, n_c)`` [rad, rad/s]
        The controlled DOFs' positions ``q`` (MuJoCo's ``qpos`` at their addresses; m for a slide) and
        velocities.
    q_ref, qd_ref, qdd_ref : ndarray ``(N+1, n_c)``
    excitation, activation, force : ndarray ``(N+1, nu)`` [-, -, N]
    status : ndarray of int8 ``(N+1,)``
        Allocation status per period (:data:`ST_EXACT`, :data:`ST_INFEASIBLE`, :data:`ST_ITERATIONS`).
    residual : ndarray ``(N+1, n_c)``
        Torque residual ``R (F_p + G a') - tau`` [N m] (0 when exact).
    joint_names, muscle_names : tuple of str
    wall : float
        Wall-clock seconds of the stepping.
    """

    time: np.ndarray
    position: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    excitation: np.ndarray
    activation: np.ndarray
    force: np.ndarray
    status: np.ndarray
    residual: np.ndarray
    joint_names: tuple[str, ...]
    muscle_names: tuple[str, ...]
    wall: float = 0.0
    meta: dict = field(default_factory=dict)
    torque: np.ndarray | None = None
    """Hill pairs: ``(N+1, n_c)`` the muscles' net joint torque at ``t_k`` [N m] (else None)."""
    saturated: np.ndarray | None = None
    """Hill pairs: ``(N+1, n_c)`` bool, an excitation of the joint's pair was clipped."""
    stiffness_unreachable: np.ndarray | None = None
    """``(N+1, n_c)`` bool: the joint's target stiffness (:attr:`LoopState.stiffness`) was out of reach."""
    root_q: np.ndarray | None = None
    """A body on the ground (:mod:`limbctl.control.ground`): ``(N+1, 7)`` the free root's ``qpos``
    (position [m], quaternion ``w x y z``) at ``t_k``."""
    root_q_ref: np.ndarray | None = None
    """``(N+1, 7)`` its reference."""
    contact_force: np.ndarray | None = None
    """``(N+1, 3)`` the total contact force the law planned for the period [N], world frame."""
    contact_force_applied: np.ndarray | None = None
    """``(N+1, 3)`` the total contact force MuJoCo applied on the same contact rows [N] (``efc_force``
    after the period's first ``mj_step2``; 0 on an end instant not stepped)."""
    contact_gap: np.ndarray | None = None
    """``(N+1,)`` ``|contact_force - contact_force_applied|`` [N]."""
    root_wrench: np.ndarray | None = None
    """``(N+1, 6)`` residuals ``ON``: the residual applied on the root's DOFs [N, N m]; ``OFF``: the root
    wrench the contacts could not give (not applied) [N, N m]. Rotational entries in the root's frame."""
    contact_rows: np.ndarray | None = None
    """``(N+1,)`` int: MuJoCo's contact rows (pyramid edges) at the period's start."""
    joint_give_max: np.ndarray | None = None
    """``(N+1,)`` with the contact constraint: the period's largest joint acceleration give ``|g|`` [rad/s^2]
    (``GroundArrays.joint_give``; 0 without it)."""
    stance_passes_out: np.ndarray | None = None
    """``(N+1,)`` with the contact constraint: 1 where the period's stance passes ran out
    (``ground.STANCE_PASSES``, an edge still leaving the stance), else 0."""
    reserve: np.ndarray | None = None
    """``(N+1, n_c)`` reserve torques on the controlled joints [N m] (``GroundParams.reserve_torque`` > 0)."""
    contact_point_force: np.ndarray | None = None
    """The law's contact points (``GroundParams.contacts`` ``POINTS``): ``(N+1, P, 3)`` each point's force
    [N], world frame, planned and applied."""
    contact_qfrc: np.ndarray | None = None
    """``(N+1, nv)`` their generalized force, added to ``qfrc_applied`` for the period [N, N m]."""
    fell: float | None = None
    """A body on the ground: the time it fell [s] (the record ends at the period before), or None."""

    _ROWS = ("time", "position", "qd", "q_ref", "qd_ref", "qdd_ref", "excitation", "activation", "force", "status",
             "residual", "torque", "saturated", "stiffness_unreachable", "root_q", "root_q_ref", "contact_force",
             "contact_force_applied", "contact_gap", "root_wrench", "contact_rows", "reserve", "contact_point_force",
             "contact_qfrc", "joint_give_max", "stance_passes_out")

    def arrays(self) -> dict:
        """The record as named arrays (what ``joints.npz`` holds)."""
        return {"t": self.time, "q": self.position, "qd": self.qd, "q_ref": self.q_ref, "qd_ref": self.qd_ref,
                "qdd_ref": self.qdd_ref, "excitation": self.excitation, "activation": self.activation,
                "force": self.force, "status": self.status, "residual": self.residual,
                "joint_names": np.array(self.joint_names), "muscle_names": np.array(self.muscle_names)}

    def __len__(self) -> int:
        return int(self.time.shape[0])

    def rows(self, start: int, stop: int) -> LoopResult:
        """Rows ``start .. stop-1`` (views)."""
        return LoopResult(**{k: (None if getattr(self, k) is None else getattr(self, k)[start:stop])
                             for k in self._ROWS},
                          joint_names=self.joint_names, muscle_names=self.muscle_names, wall=0.0, meta=self.meta)

    @classmethod
    def concatenate(cls, chunks) -> LoopResult:
        """Consecutive chunks of one run as one record (``wall`` summed; ``meta`` the first's)."""
        chunks = list(chunks)
        if not chunks:
            raise LimbctlError("chunks must hold at least one LoopResult, got none")
        c0 = chunks[0]
        fell = next((c.fell for c in chunks if c.fell is not None), None)
        return cls(**{k: (None if getattr(c0, k) is None else np.concatenate([getattr(c, k) for c in chunks]))
                      for k in cls._ROWS},
                   joint_names=c0.joint_names, muscle_names=c0.muscle_names,
                   wall=float(sum(c.wall for c in chunks)), meta=c0.meta, fell=fell)



def _period_rows(arr, n: int, shape: tuple, name: str, k0: int) -> np.ndarray:
    """``arr`` as ``(n,) + shape`` float rows for periods ``k0 .. k0+n-1`` (a callable is called per index)."""
    if arr is None:
        return np.zeros((0,) + shape)
    if callable(arr):
        arr = [arr(k) for k in range(k0, k0 + n)]
    out = np.ascontiguousarray(np.asarray(arr, dtype=float))
    if out.shape != (n,) + shape:
        raise LimbctlError(f"{name} must have shape {(n,) + shape} (one row per period), got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise LimbctlError(f"{name} must be finite, got non-finite entries")
    return out


_REC_FIELDS = (("t", "time"), ("q", "position"), ("qd", "qd"), ("qr", "q_ref"), ("qdr", "qd_ref"), ("qddr", "qdd_ref"),
               ("e", "excitation"), ("a", "activation"), ("f", "force"), ("status", "status"),
               ("resid", "residual"), ("tau", "torque"), ("sat", "saturated"), ("unreach", "stiffness_unreachable"),
               ("rq", "root_q"), ("rqr", "root_q_ref"), ("cf", "contact_force"), ("cfa", "contact_force_applied"),
               ("gap", "contact_gap"), ("rw", "root_wrench"), ("nk", "contact_rows"), ("res", "reserve"),
               ("pf", "contact_point_force"), ("qc", "contact_qfrc"), ("gm", "joint_give_max"),
               ("po", "stance_passes_out"))


_F8, _I1, _B1 = np.dtype(np.float64), np.dtype(np.int8), np.dtype(np.bool_)
_REC_KINDS = {"t": ("", _F8), "q": ("c", _F8), "qd": ("c", _F8), "qr": ("c", _F8), "qdr": ("c", _F8),
              "qddr": ("c", _F8), "e": ("u", _F8), "a": ("u", _F8), "f": ("u", _F8), "status": ("", _I1),
              "resid": ("c", _F8), "unreach": ("c", _B1)}
_REC_PAIRS = {"tau": ("c", _F8), "sat": ("c", _B1)}
"""Record arrays: row shape (``c``: one column per controlled DOF, ``u``: per muscle) and dtype."""


def _record(out, n: int, n_c: int, nu: int, pairs: bool, row: int = 0) -> dict:
    """Record arrays of a chunk of ``n`` rows: fresh (``row`` 0), or ``out``'s (checked: at least
    ``row + n`` rows) to write rows ``row .. row+n-1`` of."""
    kinds = {**_REC_KINDS, **_REC_PAIRS} if pairs else _REC_KINDS
    cols = {"": (), "c": (n_c,), "u": (nu,)}
    if out is None:
        if row != 0:
            raise LimbctlError(f"out_row must be 0 without a record to write into (out), got {row!r}")
        rec = {k: np.empty((n,) + cols[c], dt) for k, (c, dt) in kinds.items()}
        rec["status"][:] = 0
        return rec
    if not (isinstance(row, (int, np.integer)) and row >= 0):
        raise LimbctlError(f"out_row must be an integer >= 0, got {row!r}")
    names = dict(_REC_FIELDS)
    rec = {}
    for k, (c, dt) in kinds.items():
        a = getattr(out, names[k])
        if k == "resid" and pairs and a is None:  # Hill pairs: residuals not wanted, not recorded
            rec[k] = np.empty((0, n_c))
            continue
        if k == "unreach" and not pairs and a is None:  # stiffness flags not wanted: written, not kept
            rec[k] = np.zeros((row + n,) + cols[c], dt)
            continue
        if (a is None or a.ndim != 1 + len(cols[c]) or a.shape[0] < row + n or a.shape[1:] != cols[c]
                or a.dtype != dt or not a.flags.c_contiguous or not a.flags.writeable):
            raise LimbctlError(f"out: a record of {row + n} rows, {n_c} joints and {nu} muscles is needed to write "
                               f"over; its {names[k]!r} array does not fit")
        rec[k] = a
    rec["status"][row:row + n] = 0
    return rec


def _rows(rec: dict, row: int, n: int) -> dict:
    """Rows ``row .. row+n-1`` of the record arrays (views); an empty array stays empty."""
    return {k: (a[row:row + n] if a.shape[0] else a) for k, a in rec.items()}

