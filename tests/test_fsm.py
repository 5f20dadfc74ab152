"""The pose FSM's transition rule, as a table."""

import numpy as np
import pytest

from limbctl.reference.fsm import END, Advance, Phase, next_phase

Z = np.zeros(1)
PHASES = (
    Phase("a", Z, move=1.0, hold=0.5, advance=Advance.TIME, next=1),
    Phase("b", Z, move=0.5, hold=0.0, advance=Advance.REACHED, tolerance=0.01, timeout=2.0, next=2),
    Phase("c", Z, move=0.5, hold=0.2, advance=Advance.TIME, next=0),      # loops back to a
    Phase("d", Z, move=0.5, hold=0.0, advance=Advance.TIME, next=END),    # terminal
    Phase("e", Z, move=0.5, hold=0.0, advance=Advance.TIME, next=3),      # a branch to d
)

TABLE = [
    # phase, t_in_phase [s], pose error [rad], expected phase
    (0, 0.0, 0.0, 0),      # just entered
    (0, 1.49, 0.0, 0),     # still holding (move 1.0 + hold 0.5)
    (0, 1.5, 1.0, 1),      # time's up: advances whatever the error
    (1, 0.49, 0.0, 1),     # reached early, but the move is not over
    (1, 0.5, 0.02, 1),     # move over, not within tolerance
    (1, 0.5, 0.01, 2),     # move over and within tolerance
    (1, 2.49, 0.5, 1),     # waiting for the pose, before the timeout (move 0.5 + timeout 2.0)
    (1, 2.5, 0.5, 2),      # timeout: advance anyway
    (2, 0.7, 0.0, 0),      # loop back
    (3, 0.5, 0.0, 3),      # terminal: stays forever
    (3, 99.0, 0.0, 3),
    (4, 0.5, 0.0, 3),      # branch
]


@pytest.mark.parametrize("k,t,err,expected", TABLE)
def test_transition_table(k, t, err, expected):
    assert next_phase(PHASES, k, t, err) == expected
