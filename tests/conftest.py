"""Shared fixtures: the paper's elbow in both planes."""

import math
import os

# MuJoCo picks its OpenGL backend when first imported: render offscreen (EGL) unless told otherwise.
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest

from limbctl.control.controller import FeedbackLinearizingController, PIDGains, holding_activation
from limbctl.plants.limb import ElbowParams, ElbowPlant, GravityPlane


def make_loop(plane: GravityPlane, q0_deg: float, wn: float = 20.0, dt: float = 1e-3, **ctl_kw):
    """A Table 1 elbow at rest (holding activations) at ``q0_deg`` and its controller."""
    plant = ElbowPlant(ElbowParams.table1(plane), math.radians(q0_deg))
    plant.set_activation(holding_activation(plant))
    ctl = FeedbackLinearizingController(plant, PIDGains.critically_damped(wn, **ctl_kw), dt)
    return plant, ctl


def slow_first_call(fn, seconds):
    """``fn``, whose first call sleeps ``seconds`` first, as a first call that compiles would."""
    import time

    calls = []

    def wrapped(*a, **k):
        if not calls:
            time.sleep(seconds)
        calls.append(1)
        return fn(*a, **k)
    return wrapped


@pytest.fixture(params=list(GravityPlane), ids=lambda p: p.value)
def plane(request):
    return request.param
