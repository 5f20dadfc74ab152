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


# --- the reference CSV -------------------------------------------------------------------------

ELBOW_RANGE = (0.0, np.radians(150.0))
GOOD_ROWS = "0,97,0\n0.5,69,-100\n1.0,41,0\n"


def _csv(tmp_path, text: str | bytes, name="ref.csv"):
    p = tmp_path / name
    (p.write_bytes if isinstance(text, bytes) else p.write_text)(text)
    return p


@pytest.mark.parametrize("body, message", [
    ("t_s,q_deg,qdot_deg_s\n0,97,0\n0.5,69,nan\n1.0,41,0\n", r"qdot_deg_s on line 3 must be finite, got 'nan'"),
    ("t_s,q_deg,qddot_deg_s2\n0,97,0\n0.5,69,inf\n1.0,41,0\n", r"qddot_deg_s2 on line 3 must be finite"),
    ("t_s,q_deg,qdot_deg_s\n0,97,0\n0.5,69,\n1.0,41,0\n", r"qdot_deg_s on line 3 must be a number, got ''"),
    ("t_s,q_deg\n0,97\n0.5,69\n0.4,41\n", r"t_s must be strictly increasing; line 4 has 0.4 s after 0.5 s"),
    ("t_s,q_deg\n0,97\n", r"needs at least 2 data rows, got 1"),
    ("time,angle\n0,97\n1,41\n", r"no column t_s, q_deg .*the header has 'time', 'angle'"),
])
def test_reference_csv_checks_every_column_it_reads(tmp_path, body, message):
    from limbctl.targets import CsvReference

    # the old reader checked only t_s and q_deg: NaN derivatives were interpolated into the
    # feedforward, zeroing every excitation (the limb drifted to 93 deg)
    with pytest.raises(LimbctlError, match=message):
        CsvReference(_csv(tmp_path, body), ELBOW_RANGE)


def test_reference_csv_that_is_not_text_is_one_line(tmp_path):
    from pathlib import Path

    from limbctl.targets import CsvReference

    png = (Path(__file__).parents[1] / "docs" / "figures" / "fig1_position_horizontal.png").read_bytes()
    with pytest.raises(LimbctlError, match=r"not UTF-8 text") as exc:
        CsvReference(_csv(tmp_path, png, "fig.png"), ELBOW_RANGE)
    assert "\n" not in str(exc.value)


def test_reference_csv_with_bom_and_spaced_headers_is_read(tmp_path):
    from limbctl.targets import CsvReference

    # a spreadsheet's export: UTF-8 byte-order mark, spaces after the commas of the header
    path = _csv(tmp_path, "\ufeff t_s , q_deg , qdot_deg_s\n" + GOOD_ROWS.replace(",", ", "))
    ref = CsvReference(path, ELBOW_RANGE)
    q, qd, _ = ref(0.5)
    assert np.degrees(q[0]) == pytest.approx(69.0, abs=1e-9)  # the sample itself, to rounding
    assert np.degrees(qd[0]) == pytest.approx(-100.0, abs=1e-9)  # read from qdot_deg_s, not the spline
