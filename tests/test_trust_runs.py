"""Runs that blow up or cannot mean anything never pass as results (issue 10, section 1).

Each test here failed on the code before it: an avatar whose MuJoCo state blew up and was reset
went on and exited 0; a CSV reference with NaN derivatives drove the limb anywhere; control
periods the discrete loop cannot be stable at ran to a wrong end with "saturated 0.000"; Numba's
first compile was read as the simulation's speed; a long avatar run died in a MemoryError.
"""

import json

import numpy as np
import pytest

from limbctl.cli import main
from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.experiments import avatar_motion as am
from limbctl.perturbations import parse


# --- avatar divergence ---------------------------------------------------------------------

@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_avatar_push_that_blows_up_is_refused(compiled):
    # 1e6 N on the hand (0.4 kg) for 50 ms: thousands of rad/s within a period. The old loops
    # only checked finiteness, and MuJoCo had reset the data to the start pose, so the run
    # went on and reported a recovery.
    cfg = am.config(motion="wave", duration=0.2, compiled=compiled,
                    perturbations=parse("push:hand_r:0.05:0.05:0,1e6,0", 0.2))
    with pytest.raises(SimulationDiverged, match=r"state diverged at t=0\.0[5-9]\d* s \(.*\); state at t="):
        am.run(cfg)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_avatar_mujoco_reset_is_seen(compiled):
    # 1e13 N gives an acceleration above MuJoCo's 1e10 limit at once: MuJoCo warns, resets its
    # data to a sound-looking state, and only its warning counter shows it.
    cfg = am.config(motion="wave", duration=0.1, compiled=compiled,
                    perturbations=parse("push:hand_r:0.05:0.01:0,1e13,0", 0.1))
    with pytest.raises(SimulationDiverged, match=r"MuJoCo: NaN, inf or huge value in qacc"):
        am.run(cfg)


def test_animate_that_diverges_writes_nothing_and_no_mujoco_log(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # MuJoCo's log file would land in the working directory
    code = main(["animate", "--no-video", "--duration", "0.2", "--perturb", "pulse:0.05:0.05:elbow_flex_r=1e6",
                 "--out", "o"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "state diverged at t=" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # neither the output set nor MUJOCO_LOG.TXT
