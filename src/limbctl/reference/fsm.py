"""The pose finite-state machine of the paper's conclusion.

"A finite state machine and a target generator would then produce desired
poses which the controllers would use for muscle excitation regulation."
(Cruz Ruiz et al. 2014, Sec. 4.) Each state is a :class:`Phase`: move to a
key pose in a minimum-jerk time, hold it, then advance on time or once the
pose is reached. :func:`next_phase` is the whole transition rule, a pure
function of (phases, phase, time in phase, pose error).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

END = -1
"""``Phase.next`` value: the motion ends here and the last pose is held."""


class Advance(enum.Enum):
    """When a phase hands over to the next."""

    TIME = "time"
    """After ``move + hold`` seconds."""
    REACHED = "reached"
    """After ``move + hold`` seconds once the pose error is within tolerance (or at ``timeout``)."""


@dataclass(frozen=True)
class Phase:
    """One key pose of a motion.

    Attributes
    ----------
    name : str
    target : ndarray
        Joint targets [rad], one per plant joint (joints the pose does not
        name keep the previous pose's value).
    move : float
        Minimum-jerk movement time to the pose [s].
    hold : float
        Dwell at the pose before advancing [s].
    advance : Advance
    tolerance : float
        Max joint error [rad] for ``Advance.REACHED``.
    timeout : float
        For ``Advance.REACHED``: advance anyway this long after the move ends [s].
    next : int
        Index of the following phase, or :data:`END`.
    """

    name: str
    target: np.ndarray
    move: float
    hold: float = 0.0
    advance: Advance = Advance.TIME
    tolerance: float = 0.035
    timeout: float = 1.0
    next: int = END


def next_phase(phases: tuple[Phase, ...], k: int, t_in_phase: float, pose_error: float) -> int:
    """The phase to be in, given phase ``k`` entered ``t_in_phase`` [s] ago.

    ``pose_error`` is the largest joint error to phase ``k``'s target [rad].
    Returns ``k`` to stay; the last phase with ``next == END`` stays forever.
    """
    p = phases[k]
    done = t_in_phase >= p.move + p.hold
    if p.advance is Advance.REACHED:
        go = (done and pose_error <= p.tolerance) or t_in_phase >= p.move + max(p.hold, p.timeout)
    else:
        go = done
    if not go or p.next == END:
        return k
    return p.next
