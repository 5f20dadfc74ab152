"""The control loop's record and its refusal to carry NaN."""

import math

import numpy as np
import pytest

from conftest import make_loop
from limbctl.errors import SimulationDiverged
from limbctl.plants.limb import GravityPlane
from limbctl.simulation import simulate
from limbctl.reference.targets import MinimumJerk, SmoothStep


def test_divergence_raises_with_time_and_state():
    plant, ctl = make_loop(GravityPlane.HORIZONTAL, 90.0)
    ref = SmoothStep(math.radians(90), math.radians(60), 20.0)
    with pytest.raises(SimulationDiverged,
                       match=r"state diverged at t=0\.101 s \(the state is not finite: q = nan\); state at t=0\.1 s"):
        simulate(plant, ctl, ref, 0.5, 1e-3, external_torque=lambda t: [np.nan if t >= 0.1 else 0.0])


def test_record_shapes_and_save_roundtrip(tmp_path):
    plant, ctl = make_loop(GravityPlane.VERTICAL, 90.0)
    res = simulate(plant, ctl, MinimumJerk(math.radians(90), math.radians(60), 0.4), 0.5, 1e-3,
                   joint_names=("elbow",), muscle_names=("flexor", "extensor"))
    assert res.position.shape == (501, 1) and res.excitation.shape == (501, 2)
    res.save(tmp_path / "run.npz")
    back = np.load(tmp_path / "run.npz")
    np.testing.assert_array_equal(back["q"], res.position)  # NPZ is lossless
    assert list(back["muscle_names"]) == ["flexor", "extensor"]
    # the recorded torque is R F: flexor and extensor moment arms +-0.03 m
    np.testing.assert_allclose(res.torque[:, 0], 0.03 * (res.force[:, 0] - res.force[:, 1]), rtol=1e-12)
    assert not list(tmp_path.glob(".*"))  # no temporary file left
