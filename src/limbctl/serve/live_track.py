"""A whole body on the ground live: ``limbctl serve --model myo:legs --mot FILE`` (issue 19, item 3).

The motion is prepared exactly as ``limbctl track --model MODEL --mot FILE`` prepares it
(:func:`limbctl.experiments.model_track.prepare`: the mapping, Y up to Z up, the root scaled to the model, the
6 Hz zero-phase low-pass, the reference sampled at the control period), and the law is the same: the
ground loop (:func:`limbctl.experiments.model_track.make_loop`, ``MuscleLoop(..., ground=GroundParams(...))``)
advanced one chunk of reference rows per :meth:`LiveTrack.step` with ``root_ref`` its free root's rows
(:meth:`~limbctl.loop.muscle_loop.MuscleLoop.root_reference_rows`), from the start ``track`` settles
(:func:`limbctl.experiments.track_setup.settle_activations`). A live run with no pushes is ``track --mot``'s
run period for period. A BVH clip (``--bvh`` with ``--model``) comes in the same way
(:mod:`limbctl.reference.bvh_coordinates`).

What differs from :class:`limbctl.serve.live_model.LiveModel` (whose page, frames, pushes and stiffness
slider it keeps): the ghost is the reference's whole pose, its root included (the walk's path, not the
start's); at the motion's end it starts again from its first frame (the time keeps counting); a fall (the
law's :attr:`~limbctl.loop.muscle_loop.LoopState.fell`: the root too far below or turned from its
reference) raises :class:`RootFell`, which the server answers by resetting to the start with the reason in
the page's log; the one motion is the file (the page's motion picker shows it alone).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np

from limbctl.control.law import ST_EXACT
from limbctl.errors import LimbctlError, SimulationDiverged
from limbctl.experiments import model_track as mt
from limbctl.experiments.track_setup import settle_activations, start_law, start_state
from limbctl.mjlib import copy_data
from limbctl.serve.live_model import LiveModel, moving_bodies


CAMERA_BODY = 2.6
"""The page's camera at least this many body heights from its target [-] (:func:`~limbctl.serve.live_model.
describe_muscle_model` frames a model at 2.6 radii of its moving bodies; a standing body fills the view's
height at about 2 heights with the page's 40 deg field of view)."""
CAMERA_PATH = 1.6
"""And at least this many lengths of the root's horizontal path [-]: a walk stays in the 40 deg view."""


def walk_camera(m: mujoco.MjModel, d: mujoco.MjData, root_path: np.ndarray) -> dict:
    """The page's camera for a body walking along ``root_path`` ``(n, 3)`` [m, world] from the state ``d``
    (the body walks through the view; the page's camera does not follow): its target the middle of the path
    at the moving bodies' mid-height, its distance :data:`CAMERA_BODY` body heights or :data:`CAMERA_PATH`
    path lengths, whichever is more."""
    mujoco.mj_kinematics(m, d)
    z = d.xpos[1 + moving_bodies(m), 2]
    lo, hi = root_path.min(axis=0), root_path.max(axis=0)
    target = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, float(z.min() + z.max()) / 2]
    dist = max(CAMERA_BODY * float(z.max() - z.min()), CAMERA_PATH * float(np.linalg.norm(hi[:2] - lo[:2])))
    return {"target": np.round(target, 4).tolist(), "dist": round(dist, 3)}


class RootFell(SimulationDiverged):
    """The body fell during a live run (the law's fall test): the server resets it, with this message."""


class LiveTrack(LiveModel):
    """An OpenSim motion (or a BVH clip) tracked live on a MuJoCo model with a free root; the interface
    :class:`limbctl.serve.server.Runner` uses (:class:`LiveModel`'s).

    Parameters
    ----------
    cfg : limbctl.experiments.model_track.ModelTrackConfig
        The task, as ``track --model MODEL --mot FILE`` (or ``--bvh``) takes it (residuals, mapping, scale,
        low-pass, window, control period, poles).
    """

    def __init__(self, cfg: mt.ModelTrackConfig):
        self.cfg = cfg
        self.spec = cfg.model
        p = mt.prepare(cfg)  # every bad input raises here, in one line, before anything is served
        self.prepared = p
        self._mj = p.mj
        self._full = p.model
        self.omega_n = cfg.omega_n
        self.period = p.period
        self.loop = True
        self.model = p.model
        self.mloop = mt.make_loop(cfg, p)
        self._root_rows = self.mloop.root_reference_rows(p.root_pos, p.root_quat, p.root_vel, p.root_acc)
        self._table_rows = p.table
        self._start = start_state(p, self.mloop)
        self._history = None  # the law's points' planned edge forces the settled start leaves (track's)
        self.motion_id = Path(cfg.mot if cfg.mot is not None else cfg.bvh).name
        self.motions = (self.motion_id,)
        self.joint_names = p.model.dof_names
        self.muscle_names = p.model.muscle_names
        self._n_pass = p.n
        self._take_model(p.mj)
        self._t_passes = 0.0
        self._warm_up()
        self._start, self._history = settle_activations(self.mloop, self._start, p.table[:1], self._root_rows[:1],
                                                        cfg.start_settle_periods)  # as track --mot settles it
        self.reset()
        self._scene = None

    def _warm_up(self) -> None:
        """The ground law's kernels compiled, or loaded from Numba's cache, before anything is served (as
        ``track --mot`` warms up): two throwaway periods from a copy of the start, one stepped, one final."""
        from limbctl.loop.precompile import warm_mujoco_law

        warm_mujoco_law()
        warm = self.mloop.start(d=self._start_data(), hold_start=False)
        self.mloop.advance(warm, self._table_rows[:1], check=False, root_ref=self._root_rows[:1])
        self.mloop.advance(warm, self._table_rows[1:2], final=True, check=False, root_ref=self._root_rows[1:2])

    # --- reading -----------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time [s] since the server started or was reset (passes of the motion add up)."""
        return self._t_passes + self.state.period_index * self.dt

    @property
    def motion_time(self) -> float:
        """The motion file's time of the current period [s]."""
        return self.prepared.t0 + self.state.period_index * self.dt

    @property
    def q_ref(self) -> np.ndarray:
        return self._table_rows[min(self.state.period_index, self._n_pass), 0].copy()

    def frame(self):
        f = super().frame()
        g = self._ghost
        g.qpos[:] = self.prepared.qpos_ref[min(self.state.period_index, self._n_pass)]
        m = self.model.mjmodel
        mujoco.mj_kinematics(m, g)
        b = 1 + self.moving
        return replace(f, ghost_pose=np.hstack([g.xpos[b], g.xquat[b]]))

    def describe(self) -> dict:
        """:meth:`LiveModel.describe`, the camera framing the body and its root's whole path
        (:func:`walk_camera`), and the motion file with its window [s]."""
        out = super().describe()
        p = self.prepared
        return {**out, "camera": walk_camera(self._mj, self._start_data(), p.root_pos),
                "motion_file": str(self.cfg.mot or self.cfg.bvh), "motion_window_s": [p.t0, p.t0 + p.n * p.dt]}

    # --- stepping ------------------------------------------------------------------------
    def step(self, n_periods: int = 1) -> None:
        """Advance ``n_periods`` control periods on the ground (compiled); past the motion's end, from its
        start again. Raises :class:`RootFell` on a fall, :class:`SimulationDiverged` on divergence."""
        n = int(n_periods)
        self._trace = []
        while n > 0:
            k = self.state.period_index
            if k >= self._n_pass:
                self._t_passes += k * self.dt
                self._restart()
                k = 0
            c = min(n, self._n_pass - k)
            chunk = self.mloop.advance(self.state, self._table_rows[k:k + c], xfrc=self._push_rows(c),
                                       compiled=True, check=False, root_ref=self._root_rows[k:k + c])
            if len(chunk):
                self._excitation = chunk.excitation[-1].copy()
                self._status = int(chunk.status[-1])
                self._unreach = np.asarray(chunk.stiffness_unreachable[-1], bool).copy()
                self._trace.append((self._t_passes + chunk.time,
                                    np.max(np.abs(self.model.joint_errors(chunk.position, chunk.q_ref)), axis=1)))
            if self.state.fell is not None:
                t = self.prepared.t0 + float(self.state.fell)
                raise RootFell(f"the body fell at motion time t={t:.4g} s (its root {100 * self.cfg.fall_drop_m:g} "
                               f"cm below or {self.cfg.fall_turn_deg:g} deg from its reference); restarted from the "
                               "motion's start")
            n -= c

    def _restart(self) -> None:
        self.state = start_law(self.mloop, copy_data(self._mj, self._start), self._history)
        self._push = (-1, -1)
        self._apply_stiffness()

    def set_motion(self, name: str) -> None:
        """The one motion (:attr:`motions`): from its start."""
        if name not in self.motions:
            raise LimbctlError(f"motion must be one of {', '.join(self.motions)}; got {name!r}")
        self.reset()

    def reset(self) -> None:
        """The motion's first frame, moving at its speed, its activations settled as ``track`` settles them
        (:attr:`~limbctl.experiments.model_track.ModelTrackConfig.start_settle_periods`, with the points' planned
        forces it leaves); time 0; pushes, PID integrals and warm start cleared (the stiffness targets kept)."""
        self._t_passes = 0.0
        self._restart()
        self._kp = 0
        self._push_body, self._push_force = 0, np.zeros(3)
        self._excitation = self.state.data.act[self.model.act_adr].copy()
        self._status = int(ST_EXACT)
        self._unreach = np.zeros(self.model.n_c, bool)
        self._trace = []

    def _start_data(self) -> mujoco.MjData:
        """A copy of the settled start (:meth:`LiveModel.reset` and :meth:`LiveModel.describe` start from it)."""
        return copy_data(self._mj, self._start)
