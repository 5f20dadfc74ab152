"""A sampled clip played as an endless reference: blended in from any pose, looped smoothly.

``limbctl serve --bvh`` tracks a retargeted motion-capture clip live
(:mod:`limbctl.reference.retarget`, sampled at the control period by
:meth:`~limbctl.reference.retarget.Retargeted.sample`). A live avatar is wherever
the user left it, so the clip cannot simply start: :class:`ClipPlayback` enters
it by a quintic blend from the current pose at rest to the clip's first state
(angle, rate and acceleration), plays the samples, and at the end blends from
the clip's last state back to its first, so the reference stays C2 (its
acceleration, fed forward, is continuous) around the loop.

The blend is the quintic that meets position, velocity and acceleration at both
ends (:func:`quintic_rows`); with zero end rates it is Flash & Hogan's (1985)
minimum-jerk profile, the shape of the pose FSM's moves
(:func:`limbctl.reference.targets.reference_point`).
"""

from __future__ import annotations

import numpy as np

from limbctl.errors import LimbctlError

BLEND_S = 1.0
"""Duration of the blend into the clip and of the blend from its end back to its start [s]: the pose
FSM's moves take 0.4-1.2 s; a 150 deg move in 1 s peaks at 5.8 x 2.6 = 15 rad/s^2, within the avatar's
strength (:func:`limbctl.experiments.mocap_track.synthetic_clip`)."""


def quintic_rows(p0, v0, a0, p1, v1, a1, T: float, tau: np.ndarray) -> np.ndarray:
    """Rows ``(m, 3, n)`` of ``(q, qd, qdd)`` at times ``tau`` ``(m,)`` [s] of the quintic from
    ``(p0, v0, a0)`` at 0 to ``(p1, v1, a1)`` at ``T`` [s], per joint ``(n,)`` [rad, rad/s, rad/s^2].

    ``q = c0 + c1 t + ... + c5 t^5`` with ``c0 = p0``, ``c1 = v0``, ``c2 = a0 / 2`` and
    ``c3 = (20 D - (8 v1 + 12 v0) T - (3 a0 - a1) T^2) / (2 T^3)``,
    ``c4 = (-30 D + (14 v1 + 16 v0) T + (3 a0 - 2 a1) T^2) / (2 T^4)``,
    ``c5 = (12 D - 6 (v1 + v0) T - (a0 - a1) T^2) / (2 T^5)``, ``D = p1 - p0``: the six end
    conditions solved for the six coefficients (with ``v = a = 0``: ``10, -15, 6`` times
    ``D / T^3, D / T^4, D / T^5``, the minimum-jerk profile).
    """
    p0, v0, a0, p1, v1, a1 = (np.asarray(x, float) for x in (p0, v0, a0, p1, v1, a1))
    D = p1 - p0
    c3 = (20 * D - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T ** 2) / (2 * T ** 3)
    c4 = (-30 * D + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T ** 2) / (2 * T ** 4)
    c5 = (12 * D - 6 * (v1 + v0) * T - (a0 - a1) * T ** 2) / (2 * T ** 5)
    t = np.asarray(tau, float)[:, None]
    out = np.empty((t.shape[0], 3, D.shape[0]))
    out[:, 0] = p0 + t * (v0 + t * (0.5 * a0 + t * (c3 + t * (c4 + t * c5))))
    out[:, 1] = v0 + t * (a0 + t * (3 * c3 + t * (4 * c4 + t * 5 * c5)))
    out[:, 2] = a0 + t * (6 * c3 + t * (12 * c4 + t * 20 * c5))
    return out


class ClipPlayback:
    """A clip sampled at ``dt`` played from any pose, looped (or held at its end).

    Parameters
    ----------
    q, qd, qdd : ndarray ``(N+1, n)``
        The clip at ``t_k = k dt``, ``k = 0 .. N`` [rad, rad/s, rad/s^2]
        (:class:`~limbctl.reference.retarget.ReferenceSamples` in the model's joint order).
    dt : float
        Control period [s].
    joint_range : ndarray ``(n, 2)``
        Joint ranges [rad]: a blend that would overshoot one is clipped to it (its rate and
        acceleration there set to 0, as :meth:`~limbctl.reference.retarget.Retargeted.sample` does).
    loop : bool
        After the clip's last sample, blend back to its first and play it again; else hold the last pose.
    blend_s : float
        :data:`BLEND_S`.

    The schedule counts periods from :meth:`restart`'s ``k0``: ``nb = round(blend_s / dt)`` periods
    of the blend in, then the clip's ``N`` periods, then (looping) ``nb`` of the blend from its end
    to its start, then the clip again, and so on.
    """

    PHASES = ("to the clip", "clip", "back to the clip's start", "clip's end, held")
    """Names of the schedule's parts (:meth:`phase`)."""

    def __init__(self, q, qd, qdd, dt: float, joint_range, loop: bool = True, blend_s: float = BLEND_S):
        q, qd, qdd = (np.asarray(a, float) for a in (q, qd, qdd))
        if q.ndim != 2 or q.shape[0] < 2 or qd.shape != q.shape or qdd.shape != q.shape:
            raise LimbctlError(f"clip: q, qd, qdd must be (N+1, n) with N >= 1, got {q.shape}, {qd.shape}, {qdd.shape}")
        self.dt = float(dt)
        self.n_clip = q.shape[0] - 1
        self.nb = max(1, int(round(blend_s / dt)))
        self.loop = bool(loop)
        self.range = np.asarray(joint_range, float)
        n = q.shape[1]
        N, nb = self.n_clip, self.nb
        # the table: [blend in (nb)] [clip (N)] [blend end -> start (nb)] [the end held (1)]
        self.table = np.empty((nb + N + nb + 1, 3, n))
        self.table[nb:nb + N, 0], self.table[nb:nb + N, 1], self.table[nb:nb + N, 2] = q[:N], qd[:N], qdd[:N]
        tau = np.arange(nb) * self.dt
        T = nb * self.dt
        self.table[nb + N:nb + N + nb] = self._clipped(quintic_rows(q[N], qd[N], qdd[N], q[0], qd[0], qdd[0], T, tau))
        self.table[-1, 0], self.table[-1, 1:] = q[N], 0.0
        self._first = (q[0].copy(), qd[0].copy(), qdd[0].copy())
        self.k0 = 0
        self.restart(0, q[0])

    @property
    def duration(self) -> float:
        """The clip's own length [s]."""
        return self.n_clip * self.dt

    def restart(self, k0: int, pose, rate=None) -> None:
        """Start again at period ``k0`` from ``pose`` [rad] moving at ``rate`` [rad/s] (default at rest),
        with no acceleration: the blend in, then the clip."""
        p1, v1, a1 = self._first
        tau = np.arange(self.nb) * self.dt
        pose = np.clip(np.asarray(pose, float), self.range[:, 0], self.range[:, 1])
        z = np.zeros_like(pose)
        v0 = z if rate is None else np.asarray(rate, float)
        self.table[:self.nb] = self._clipped(quintic_rows(pose, v0, z, p1, v1, a1, self.nb * self.dt, tau))
        self.k0 = int(k0)

    def _clipped(self, rows: np.ndarray) -> np.ndarray:
        lo, hi = self.range[:, 0], self.range[:, 1]
        out = (rows[:, 0] < lo) | (rows[:, 0] > hi)
        rows[:, 0] = np.clip(rows[:, 0], lo, hi)
        rows[:, 1][out] = 0.0
        rows[:, 2][out] = 0.0
        return rows

    def index(self, k) -> np.ndarray:
        """Rows of :attr:`table` for periods ``k`` (int array)."""
        i = np.asarray(k, np.int64) - self.k0
        nb, N = self.nb, self.n_clip
        j = i - nb
        if self.loop:
            c = np.mod(j, N + nb)
        else:
            c = np.where(j < N, j, N + nb)
        return np.where(i < nb, np.maximum(i, 0), nb + c)

    def rows(self, k: int, n: int, out: np.ndarray) -> np.ndarray:
        """Reference rows of periods ``k .. k+n-1`` into ``out[:n]`` ``(n, 3, n_joints)``; returns that view."""
        v = out[:n]
        np.take(self.table, self.index(np.arange(k, k + n)), axis=0, out=v)
        return v

    def at(self, k: int) -> np.ndarray:
        """The reference angles [rad] at period ``k``."""
        return self.table[int(self.index(k))][0].copy()

    def phase(self, k: int) -> str:
        """Which part of the schedule period ``k`` is in (:attr:`PHASES`)."""
        i = int(self.index(k))
        nb, N = self.nb, self.n_clip
        if i < nb:
            return self.PHASES[0]
        if i < nb + N:
            return self.PHASES[1]
        return self.PHASES[2] if i < nb + N + nb else self.PHASES[3]

    def clip_row(self, k: int) -> int:
        """The clip's sample index played at period ``k``, or -1 in a blend or hold."""
        i = int(self.index(k))
        return i - self.nb if self.nb <= i < self.nb + self.n_clip else -1
