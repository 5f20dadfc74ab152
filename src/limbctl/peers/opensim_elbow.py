"""The paper's elbow rebuilt in OpenSim 4.6, behind limbctl's :class:`~limbctl.plants.plant.Plant`.

:class:`OpenSimElbowPlant` is the Table 1 elbow (:class:`~limbctl.plants.limb.ElbowParams`)
as an OpenSim model: a forearm body on a pin joint, two ``Thelen2003Muscle``
(flexor, extensor), a ``CoordinateLimitForce`` for the joint range and a
``CoordinateActuator`` for external torques, all driven through a
``PrescribedController`` whose ``Constant`` functions are reset at every control
period. limbctl's own :class:`~limbctl.control.controller.FeedbackLinearizingController`
then runs on it unchanged (:func:`run_task`), so the two bodies can be compared.

Frames. Ground is limbctl's upper-arm frame (:func:`limbctl.plants.limb.gravity_vector`):
``x`` along the upper arm pointing distally (the forearm's direction at
``q = 0``), ``y`` anterior (the forearm at ``q = 90 deg``), ``z`` the flexion
axis. So ``params.gravity`` is given to OpenSim as it is, and the horizontal
plane (gravity along ``z``) has no gravity torque.

Moment arms. Each muscle wraps its own ``WrapCylinder`` of radius ``|r_j|``
centred on the joint axis: a pulley, so ``r = -dl/dq`` is exactly ``+-|r_j|``
while the path stays wrapped. Both path ends next to the cylinder sit at
``D = |r| / cos(5 deg)`` from the axis; the separations are chosen so that each
wrap stays engaged, and shorter than half a turn, over ``joint_range`` widened
by ``(180 - 10 - range) / 2`` degrees on each side (10 deg for 0-150 deg).
:meth:`OpenSimElbowPlant.moment_arms` still asks OpenSim (``computeMomentArm``),
so it is pose-dependent in principle. At ``rest_angle`` the muscle-tendon
length is ``l_opt + l_slack``, as limbctl's rigid-tendon geometry has it.

Inertia. limbctl's eq. 2 uses Table 1's 0.013 kg m^2 as the *joint* inertia
(:attr:`~limbctl.plants.limb.InertiaModel.TABLE`), while an OpenSim body's inertia is
about its centre of mass. With the centre of mass at ``l_c = 0.16 m`` the
Table 1 value is smaller than ``m l_c^2 = 0.041 kg m^2``, so no body inertia
reproduces it. The model therefore keeps the centre of mass at ``l_c`` (the
gravity torque stays limbctl's) and:

- if ``params.inertia > m l_c^2``, takes it as the joint inertia (COM inertia
  ``params.inertia - m l_c^2``; :attr:`OpenSimElbowPlant.inertia_model` is
  ``TABLE``), e.g. ``ElbowParams.table1(inertia_model=InertiaModel.PARALLEL_AXIS)``;
- otherwise (Table 1 itself) takes it about the centre of mass, so the joint
  inertia is the parallel-axis ``params.inertia + m l_c^2`` (0.05396 kg m^2 for
  Table 1; ``inertia_model`` is ``PARALLEL_AXIS``).

Either way the analytic plant to compare with is
``ElbowPlant(plant.limbctl_params, ...)``, i.e. for Table 1
``ElbowParams.table1(plane, InertiaModel.PARALLEL_AXIS)``.

What differs from limbctl's elbow (by OpenSim's design, not tunable here):

- the tendon is compliant (``Thelen2003Muscle`` refuses
  ``ignore_tendon_compliance``): OpenSim's Thelen tendon, 4 % strain at ``F0``,
  so on a 0.02 m tendon the fiber is up to 0.8 mm (0.6 % of ``l_opt``) shorter
  than limbctl's rigid-tendon fiber, and the fiber length is a state;
- activation has a floor of 0.01 (``minimum_activation``): a relaxed muscle
  still pulls with 1 % of its active force;
- the activation time constant depends on activation (Thelen 2003):
  ``tau_act (0.5 + 1.5 a)`` rising, ``tau_deact / (0.5 + 1.5 a)`` falling;
  :attr:`OpenSimElbowPlant.tau_act` / ``tau_deact`` report these effective
  values at the current activation so that the controller's ``exp(-dt/tau)``
  inverts approximately the right dynamics;
- Thelen's force-velocity curve scales ``v_max`` by ``0.25 + 0.75 a`` (limbctl
  leaves that out to keep force linear in activation) and is extrapolated
  linearly beyond ``0.95 Flen``: :meth:`OpenSimElbowPlant.muscle_gains` is the
  muscle's own ``f_v`` at the current activation, so force is only locally
  linear in activation;
- the fiber shortens against the tendon while force builds, so ``f_v`` (and
  the gains) dip at the start of a contraction even with the joint still;
  limbctl's controller, which assumes a rigid tendon, then alternates its
  excitation over the first ~20 ms of the paper's task (it still tracks);
- the joint-limit spring is OpenSim's ``CoordinateLimitForce`` (limbctl's
  stiffness and damping, but ramped in over a 0.1 deg transition).

OpenSim is optional (``pip install -e '.[bench]'``): it is imported when a plant
is built, and a missing install raises :class:`~limbctl.errors.LimbctlError`.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from limbctl.control.controller import Allocation, FeedbackLinearizingController, PIDGains, holding_activation
from limbctl.errors import LimbctlError, SimulationDiverged, check_finite, check_positive, check_range_deg
from limbctl.plants.limb import ElbowParams, GravityPlane, InertiaModel
from limbctl.plants.muscle import (
    THELEN_AF,
    THELEN_E0,
    THELEN_FLEN,
    THELEN_GAMMA,
    THELEN_KPE,
    CurveSet,
)
from limbctl.plants.plant import dense_moment_arms
from limbctl.simulation import SimResult, simulate
from limbctl.reference.targets import SmoothStep

MUSCLES = ("flexor", "extensor")
"""Muscle order of the plant (limbctl's: flexor, then extensor)."""

MIN_ACTIVATION = 0.01
"""Activation floor of OpenSim's ``Thelen2003Muscle`` [-]; :meth:`OpenSimElbowPlant.set_activation` clamps to it."""

TANGENT_ANGLE = math.radians(5.0)
"""Angle at the axis between a path end point next to a cylinder and its tangent point [rad];
the end points sit at ``|r| / cos`` of it from the axis, and a wrap stays engaged while the
two ends are more than twice this angle apart."""

MIN_WRAP_MARGIN = math.radians(2.0)
"""Least angle by which the pulleys' constant-arm range must exceed ``joint_range`` on each side [rad]."""

LIMIT_TRANSITION_DEG = 0.1
"""Width over which ``CoordinateLimitForce`` ramps its stiffness in [deg] (OpenSim's default)."""

_INSTALL_HINT = "OpenSim is not installed: pip install -e '.[bench]'"


def _import_opensim():
    try:
        import opensim
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise LimbctlError(_INSTALL_HINT) from exc
    opensim.Logger.setLevelString("warn")  # Manager.integrate logs statistics at info level on every call
    opensim.Logger.removeFileSink()  # otherwise opensim.log is written into the working directory
    return opensim


def _wrapped_length(r: float, sep: float) -> float:
    """Length of a path between two points at ``r / cos(A)`` from the axis, ``sep`` apart, wrapped on radius ``r``."""
    A = TANGENT_ANGLE
    return 2.0 * r * math.tan(A) + r * (sep - 2.0 * A)


class OpenSimElbowPlant:
    """The Table 1 elbow simulated by OpenSim 4.6, implementing :class:`limbctl.plants.plant.Plant`.

    One joint (``n_dof = 1``), two muscles in limbctl's order (flexor, extensor).
    The state is OpenSim's; every property reads the state reached by the last
    :meth:`step` (or :meth:`set_activation`), realized to the dynamics stage.

    Parameters
    ----------
    params : ElbowParams
        Table 1 by default. Used: mass, centre of mass, inertia (see the module
        docstring for how it becomes the joint inertia), gravity, moment arms,
        ``F0``, ``l_opt``, tendon slack length, ``v_max``, activation time
        constants, rest angle, joint range and limit stiffness/damping.
        ``curves`` must be :attr:`CurveSet.THELEN` (OpenSim's muscle is Thelen's).
    q0 : float
        Initial angle [rad], inside ``joint_range``; the joint starts at rest
        with every activation at the 0.01 floor and the fibers in equilibrium.
    accuracy : float
        Relative accuracy of OpenSim's error-controlled integrator
        (Runge-Kutta-Merson).

    Attributes
    ----------
    params : ElbowParams
    joint_inertia : float
        Inertia about the elbow [kg m^2] (from the model's mass matrix).
    inertia_model : InertiaModel
        How ``params.inertia`` was read: ``TABLE`` (as the joint inertia) or
        ``PARALLEL_AXIS`` (about the centre of mass).
    limbctl_params : ElbowParams
        ``params`` with the inertia this model really has: the analytic
        :class:`~limbctl.plants.limb.ElbowPlant` to compare with.
    model, muscles, coordinate, forearm :
        The OpenSim objects (model, the two ``Thelen2003Muscle``, the ``flexion``
        coordinate, the forearm body), for inspection.
    """

    def __init__(self, params: ElbowParams = ElbowParams.table1(), q0: float = math.radians(97.0),
                 accuracy: float = 1e-5):
        if not isinstance(params, ElbowParams):
            raise LimbctlError(f"params must be an ElbowParams, got {type(params).__name__}")
        if params.curves is not CurveSet.THELEN:
            raise LimbctlError(
                "OpenSimElbowPlant uses OpenSim's Thelen2003Muscle: params.curves must be "
                f"CurveSet.THELEN, got {params.curves.name.lower()}"
            )
        check_positive("accuracy", accuracy)
        check_range_deg("start angle", q0, *params.joint_range)
        osim = _import_opensim()
        self._osim = osim
        self.params = params
        self.accuracy = float(accuracy)
        self._build(params, float(q0))

        s = self.model.initSystem()
        self.coordinate.setValue(s, float(q0))
        self.coordinate.setSpeedValue(s, 0.0)
        for m in self.muscles:
            m.setActivation(s, MIN_ACTIVATION)
        self.model.equilibrateMuscles(s)
        self._map_controls(s)

        # the joint inertia, from OpenSim's mass matrix (constant for a pin joint)
        self.model.realizePosition(s)
        M = osim.Matrix()
        self.model.getMatterSubsystem().calcM(s, M)
        self.joint_inertia = float(M.get(0, 0))
        self.limbctl_params = replace(params, inertia=self.joint_inertia)

        self._manager = None
        self._restart(s)

    # --- model building -------------------------------------------------------
    def _build(self, p: ElbowParams, q0: float) -> None:
        osim = self._osim
        m, lc = p.forearm_mass, p.com_distance
        if p.inertia > m * lc**2:
            i_com = p.inertia - m * lc**2
            self.inertia_model = InertiaModel.TABLE
        else:
            i_com = p.inertia
            self.inertia_model = InertiaModel.PARALLEL_AXIS

        model = osim.Model()
        model.setName("limbctl_elbow")
        model.setGravity(osim.Vec3(*p.gravity))
        ground = model.getGround()
        # forearm along the body's x axis; a slender rod: small inertia about its own axis
        forearm = osim.Body("forearm", m, osim.Vec3(lc, 0.0, 0.0), osim.Inertia(0.01 * i_com, i_com, i_com))
        model.addBody(forearm)
        joint = osim.PinJoint("elbow", ground, osim.Vec3(0), osim.Vec3(0), forearm, osim.Vec3(0), osim.Vec3(0))
        coord = joint.updCoordinate()
        coord.setName("flexion")
        lo, hi = p.joint_range
        coord.setRangeMin(lo)
        coord.setRangeMax(hi)
        coord.set_clamped(False)  # the limit force holds the range, as in limbctl
        coord.setDefaultValue(q0)
        model.addJoint(joint)

        # pulleys: separations of the path ends, sep_f = s0f - q (flexor), sep_e = s0e + q (extensor),
        # centred on the range so that 2A < sep < pi with equal margins at both ends
        A = TANGENT_ANGLE
        margin = 0.5 * (math.pi - 2.0 * A - (hi - lo))
        if margin < MIN_WRAP_MARGIN:
            raise LimbctlError(
                f"joint_range spans {math.degrees(hi - lo):.1f} deg; the constant-moment-arm pulleys "
                f"cover at most {math.degrees(math.pi - 2 * A - 2 * MIN_WRAP_MARGIN):.1f} deg"
            )
        mid = 0.5 * (lo + hi)
        s0 = {"flexor": mid + 0.5 * math.pi + A, "extensor": 0.5 * math.pi + A - mid}
        sep_rest = {"flexor": s0["flexor"] - p.rest_angle, "extensor": s0["extensor"] + p.rest_angle}
        # insertion angle in the forearm frame: ground angle pi - sep (flexor) or pi + sep (extensor)
        ins_angle = {"flexor": math.pi - s0["flexor"], "extensor": math.pi + s0["extensor"]}
        quadrant = {"flexor": "+y", "extensor": "-y"}  # anterior / posterior side of the elbow
        arms = {"flexor": p.moment_arms[0], "extensor": -p.moment_arms[1]}
        specs = {"flexor": p.flexor, "extensor": p.extensor}
        tau = p.activation

        muscles = []
        for name in MUSCLES:
            r, mp = arms[name], specs[name]
            D = r / math.cos(A)
            l_rest = mp.optimal_fiber_length + mp.tendon_slack_length  # fiber at l_opt, tendon at slack
            l_out = l_rest - _wrapped_length(r, sep_rest[name])  # straight part along the upper arm
            if l_out <= 0.0:
                raise LimbctlError(
                    f"{name}: moment arm {r:g} m too large for its muscle-tendon length {l_rest:g} m "
                    "(the wrapped path alone is longer)"
                )
            cyl = osim.WrapCylinder()
            cyl.setName(f"{name}_pulley")
            cyl.set_radius(r)
            cyl.set_length(0.1)
            cyl.set_quadrant(quadrant[name])
            ground.addWrapObject(cyl)  # axis = ground z = the joint axis, centred on the joint

            mus = osim.Thelen2003Muscle(name, mp.max_isometric_force, mp.optimal_fiber_length,
                                        mp.tendon_slack_length, 0.0)
            mus.set_ignore_tendon_compliance(False)  # True is not implemented for Thelen2003Muscle
            mus.set_ignore_activation_dynamics(False)
            mus.set_max_contraction_velocity(mp.max_contraction_velocity)
            mus.set_activation_time_constant(tau.tau_act)
            mus.set_deactivation_time_constant(tau.tau_deact)
            mus.set_minimum_activation(MIN_ACTIVATION)
            mus.set_default_activation(MIN_ACTIVATION)
            # limbctl's Thelen constants (OpenSim's defaults, set explicitly)
            mus.set_KshapeActive(THELEN_GAMMA)
            mus.set_KshapePassive(THELEN_KPE)
            mus.set_FmaxMuscleStrain(THELEN_E0)
            mus.set_Af(THELEN_AF)
            mus.set_Flen(THELEN_FLEN)
            mus.addNewPathPoint(f"{name}_origin", ground, osim.Vec3(-(D + l_out), 0.0, 0.0))
            mus.addNewPathPoint(f"{name}_via", ground, osim.Vec3(-D, 0.0, 0.0))
            th = ins_angle[name]
            mus.addNewPathPoint(f"{name}_insertion", forearm,
                                osim.Vec3(D * math.cos(th), D * math.sin(th), 0.0))
            mus.updGeometryPath().addPathWrap(cyl)
            model.addForce(mus)
            muscles.append(mus)

        # joint range: limbctl's one-sided spring-damper (OpenSim wants degrees)
        k_deg = p.limit_stiffness * math.pi / 180.0
        d_deg = p.limit_damping * math.pi / 180.0
        limit = osim.CoordinateLimitForce("flexion", math.degrees(hi), k_deg, math.degrees(lo), k_deg,
                                          d_deg, LIMIT_TRANSITION_DEG)
        limit.setName("joint_limit")
        model.addForce(limit)

        ext = osim.CoordinateActuator("flexion")
        ext.setName("external_torque")
        ext.setOptimalForce(1.0)  # control = torque [N m]
        ext.setMinControl(-math.inf)
        ext.setMaxControl(math.inf)
        model.addForce(ext)

        brain = osim.PrescribedController()
        brain.setName("excitations")
        for act in (*muscles, ext):
            brain.addActuator(act)
            brain.prescribeControlForActuator(act.getName(), osim.Constant(0.0))
        model.addController(brain)

        self.model = model
        self.forearm = forearm
        self.coordinate = coord
        self.muscles = tuple(muscles)
        self._ext = ext
        self._brain = brain
        self._com = osim.Vec3(lc, 0.0, 0.0)
        self._mass = m
        self._gravity = np.asarray(p.gravity, dtype=float)

    def _map_controls(self, s) -> None:
        """Find the ``Constant`` driving each actuator (checked, not assumed from the order)."""
        osim = self._osim
        fset = self._brain.get_ControlFunctions()
        funcs = [osim.Constant.safeDownCast(fset.get(i)) for i in range(fset.getSize())]
        if len(funcs) != 3 or any(f is None for f in funcs):
            raise LimbctlError("the OpenSim controller does not hold three Constant functions")
        probe = [0.25, 0.5, 0.75]
        for f, v in zip(funcs, probe):
            f.setValue(v)
        w = osim.State(s)
        self.model.realizeVelocity(w)
        seen = [m.getExcitation(w) for m in self.muscles] + [self._ext.getControl(w)]
        order = []
        for v in seen:
            hits = [i for i, pv in enumerate(probe) if abs(pv - v) < 1e-12]
            if len(hits) != 1:
                raise LimbctlError("could not match the OpenSim control functions to the actuators")
            order.append(hits[0])
        self._f_muscle = (funcs[order[0]], funcs[order[1]])
        self._f_ext = funcs[order[2]]
        for f in funcs:
            f.setValue(0.0)

    def _restart(self, s) -> None:
        """(Re)start the integrator from state ``s`` and read it."""
        osim = self._osim
        if self._manager is None:
            mgr = osim.Manager(self.model)
            mgr.setIntegratorAccuracy(self.accuracy)
            mgr.setWriteToStorage(False)  # no per-step Storage, analyses or trajectory
            mgr.setPerformAnalyses(False)
            mgr.setRecordStatesTrajectory(False)
            self._manager = mgr
        self._manager.initialize(s)
        self._read()

    def _read(self) -> None:
        """Cache everything the protocol exposes at the integrator's current state."""
        s = self._manager.getState()
        self._s = s
        self.model.realizeDynamics(s)  # multipliers and forces live at the dynamics stage
        c = self.coordinate
        self._t = float(s.getTime())
        self._q = np.array([c.getValue(s)])
        self._qd = np.array([c.getSpeedValue(s)])
        n = len(self.muscles)
        self._a = np.empty(n)
        self._r = np.empty(n)
        self._gain = np.empty(n)
        self._passive = np.empty(n)
        self._force = np.empty(n)
        for j, m in enumerate(self.muscles):
            cphi = m.getCosPennationAngle(s)
            f0 = m.getMaxIsometricForce()
            self._a[j] = m.getActivation(s)
            self._r[j] = m.computeMomentArm(s, c)
            self._gain[j] = f0 * m.getActiveForceLengthMultiplier(s) * m.getForceVelocityMultiplier(s) * cphi
            self._passive[j] = f0 * m.getPassiveForceMultiplier(s) * cphi
            self._force[j] = m.getTendonForce(s)
        com = self.forearm.findStationLocationInGround(s, self._com)
        g = self._gravity
        # z-component of c x (m g): the gravity torque about the flexion axis
        self._grav = self._mass * (com.get(0) * g[1] - com.get(1) * g[0])

    # --- Plant protocol -------------------------------------------------------
    @property
    def n_dof(self) -> int:
        return 1

    @property
    def n_muscles(self) -> int:
        return 2

    @property
    def muscle_dof(self) -> np.ndarray:
        return np.zeros(2, dtype=np.int64)

    @property
    def time(self) -> float:
        return self._t

    @property
    def q(self) -> np.ndarray:
        return self._q.copy()

    @property
    def qd(self) -> np.ndarray:
        return self._qd.copy()

    @property
    def activation(self) -> np.ndarray:
        return self._a.copy()

    @property
    def joint_range(self) -> np.ndarray:
        return np.array([self.params.joint_range], dtype=float)

    @property
    def tau_act(self) -> np.ndarray:
        """Effective activation time constants at the current activation [s]: ``tau_act (0.5 + 1.5 a)``."""
        return self.params.activation.tau_act * (0.5 + 1.5 * self._a)

    @property
    def tau_deact(self) -> np.ndarray:
        """Effective deactivation time constants at the current activation [s]: ``tau_deact / (0.5 + 1.5 a)``."""
        return self.params.activation.tau_deact / (0.5 + 1.5 * self._a)

    def moment_arms(self) -> np.ndarray:
        """OpenSim's ``computeMomentArm`` of each muscle about the elbow [m] (``+-r`` while wrapped)."""
        return self._r.copy()

    def moment_arm_matrix(self) -> np.ndarray:
        return dense_moment_arms(1, self.muscle_dof, self._r)

    def muscle_gains(self, q=None, qd=None, anchors=None) -> tuple[np.ndarray, np.ndarray]:
        """``(F0 f_l f_v cos(phi), F0 f_p cos(phi))`` [N] from the muscles' own multipliers.

        ``f_v`` is the Thelen curve at the current activation (its ``v_max``
        scales with activation), so the first term is force per unit activation
        only near the current activation. At the simulated state only.
        """
        if q is not None or qd is not None or anchors is not None:
            raise LimbctlError("OpenSim's muscles are evaluated at the simulated state only; "
                               "linearization 'planned' needs limbctl's own muscles")
        return self._gain.copy(), self._passive.copy()

    def muscle_forces(self) -> np.ndarray:
        """Tendon forces [N]: by the fiber-tendon equilibrium, ``passive + a * gain``."""
        return self._force.copy()

    def inverse_dynamics(self, qdd) -> np.ndarray:
        """``I qdd - G(q)`` [N m], ``I`` from OpenSim's mass matrix, ``G`` of the forearm's weight."""
        qdd = np.asarray(qdd, dtype=float).reshape(1)
        return self.joint_inertia * qdd - self._grav

    def gravity(self) -> np.ndarray:
        """Gravity torque on the elbow [N m]."""
        return np.array([self._grav])

    def set_activation(self, activation) -> None:
        """Set the activations [-], ``(2,)`` within [0, 1]; values below the 0.01 floor become 0.01.

        The fibers are re-equilibrated at the new activations (the tendon
        stretches) and the integrator restarts from the new state.
        """
        a = np.asarray(activation, dtype=float).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 1):
            raise LimbctlError(f"activation must be 2 finite values within [0, 1], got {activation!r}")
        s = self._osim.State(self._s)
        for m, aj in zip(self.muscles, np.maximum(a, MIN_ACTIVATION)):
            m.setActivation(s, float(aj))
        self.model.equilibrateMuscles(s)
        self._restart(s)

    def step(self, excitation, dt: float, external_torque=None) -> None:
        """Hold ``excitation`` ``(2,)`` (and ``external_torque`` ``(1,)`` [N m]) and integrate to ``t + dt``.

        The integrator restarts at every period: the excitations live in
        ``Constant`` functions outside the state, and a continuing integrator
        starts the period from derivatives cached with the old ones. (Measured
        at ``accuracy = 1e-5`` with random excitations held 1 ms: restarting
        gives activations within 4e-9 of a 1e-9 run at 0.5 ms per step,
        continuing 1.5e-4 at 1.5 ms per step.)
        """
        e = np.asarray(excitation, dtype=float).reshape(-1)
        if e.shape != (2,):
            raise LimbctlError(f"excitation must have 2 values (flexor, extensor), got shape {e.shape}")
        check_finite("excitation", e)
        check_positive("dt", dt, "s")
        tau = 0.0
        if external_torque is not None:
            tx = np.asarray(external_torque, dtype=float).reshape(-1)
            if tx.shape != (1,):
                raise LimbctlError(f"external_torque must have 1 value [N m], got shape {tx.shape}")
            check_finite("external_torque", tx)
            tau = float(tx[0])
        for f, v in zip(self._f_muscle, e):
            f.setValue(float(v))
        self._f_ext.setValue(tau)
        t1 = self._t + float(dt)
        self._manager.initialize(self._osim.State(self._s))
        try:
            self._manager.integrate(t1)
        except RuntimeError as exc:
            raise SimulationDiverged(f"OpenSim failed to integrate from t={self._t:.6g} s: {exc}") from exc
        self._read()
        if not self._t >= t1 - 1e-9 * max(1.0, t1):
            raise SimulationDiverged(
                f"OpenSim stopped at t={self._t:.6g} s before t={t1:.6g} s: q={np.degrees(self._q).tolist()} deg"
            )


def run_task(duration: float = 1.0, dt: float = 1e-3, wn: float = 20.0,
             plane: GravityPlane = GravityPlane.HORIZONTAL, *, start_deg: float = 97.0,
             target_deg: float = 41.0, accuracy: float = 1e-5) -> tuple[SimResult, float]:
    """The paper's task on the OpenSim elbow with limbctl's own controller.

    Table 1 in ``plane``, 97 -> 41 deg along a :class:`~limbctl.reference.targets.SmoothStep`
    of bandwidth ``wn``, :class:`~limbctl.control.controller.FeedbackLinearizingController`
    with ``PIDGains.critically_damped(wn)`` and ``Allocation.SELECT``, control
    period ``dt``. The plant starts at rest: limbctl's
    :func:`~limbctl.control.controller.holding_activation`, then one correction of the
    pulling muscle for the antagonist's 0.01 activation floor.

    Returns ``(result, wall_seconds)``, the wall time of the stepped loop
    (:func:`limbctl.simulation.simulate`) only, without building the model.
    """
    params = ElbowParams.table1(plane)
    plant = OpenSimElbowPlant(params, math.radians(start_deg), accuracy=accuracy)
    plant.set_activation(holding_activation(plant))
    plant.set_activation(_floor_corrected_hold(plant))
    gains = PIDGains.critically_damped(wn)
    controller = FeedbackLinearizingController(plant, gains, dt, Allocation.SELECT)
    reference = SmoothStep(math.radians(start_deg), math.radians(target_deg), wn)
    meta = {
        "body": "opensim",
        "plane": plane.value,
        "allocation": "select",
        "curves": "thelen",
        "inertia_kg_m2": plant.joint_inertia,
        "inertia_model": plant.inertia_model.value,
        "gains": {"kp": gains.kp, "kd": gains.kd, "ki": gains.ki},
        "reference": "smooth",
        "dt_s": dt,
        "duration_s": duration,
        "accuracy": accuracy,
    }
    t0 = time.perf_counter()
    result = simulate(plant, controller, reference, duration, dt, target=math.radians(target_deg),
                      joint_names=("elbow",), muscle_names=MUSCLES, meta=meta)
    return result, time.perf_counter() - t0


def _floor_corrected_hold(plant: OpenSimElbowPlant) -> np.ndarray:
    """Activations holding the current pose with the relaxed muscle at its floor, not at 0."""
    gain, passive = plant.muscle_gains()
    r = plant.moment_arms()
    a = plant.activation
    T = float(plant.inverse_dynamics(np.zeros(1))[0] - np.dot(r, passive))
    j = 0 if T > 0 else 1  # the pulling muscle, as in holding_activation
    o = 1 - j
    out = a.copy()
    out[j] = (T - r[o] * gain[o] * a[o]) / (r[j] * gain[j])
    if not 0.0 <= out[j] <= 1.0:
        raise LimbctlError("the OpenSim elbow cannot be held in this pose with activations in [0, 1]")
    return np.maximum(out, MIN_ACTIVATION)


__all__ = ["OpenSimElbowPlant", "run_task", "MUSCLES", "MIN_ACTIVATION"]
