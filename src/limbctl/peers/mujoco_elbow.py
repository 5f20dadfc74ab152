"""The paper's elbow with MuJoCo's native muscles: the MuJoCo peer of ``limbctl bench``.

An MJCF elbow (one hinge, forearm from Table 1) with two ``<muscle>``
actuators on ``<fixed>`` tendons (coefficient -+0.03 m: constant moment
arms). The muscle curves' shape parameters are a least-squares fit of
MuJoCo's piecewise-quadratic curves to Thelen 2003 (``f_l`` within 0.0025 on
0.75-1.25 l_opt, ``f_p`` within 0.0017 on 1-1.25, eccentric plateau 1.4).
``lengthrange`` is explicit (MuJoCo 4 cannot compute it for an unlimited
hinge) and ``range`` puts the optimal length at the rest angle. MuJoCo's
inertia is about the centre of mass, so the joint inertia is the
parallel-axis one (0.054 kg m^2): compare with limbctl's
``InertiaModel.PARALLEL_AXIS``.
"""

from __future__ import annotations

import math

import mujoco

from limbctl.plants.limb import ElbowParams
from limbctl.plants.joint_plant import JointPlant
from limbctl.plants.mujoco_model import MuJoCoModel

THELEN_FIT = {"lmin": 0.0275, "lmax": 1.9725, "fpmax": 0.3533, "fvmax": 1.4}
"""MuJoCo muscle shape parameters fitted to Thelen 2003's curves (see module docstring)."""


def elbow_mjcf(params: ElbowParams, timestep: float = 1e-3) -> str:
    """MJCF text of the elbow with two native muscles (gravity in the x-y plane as ``params``)."""
    r1, r2 = params.moment_arms
    f, e = params.flexor, params.extensor
    k1 = r1 / f.optimal_fiber_length
    k2 = r2 / e.optimal_fiber_length
    qa, qb = params.joint_range
    # tendon length = -r q; normalized fiber length 1 - k (q - q_rest) at the lengthrange ends
    lr1 = (-r1 * qb, -r1 * qa)
    lr2 = (-r2 * qa, -r2 * qb)
    rg1 = (1 - k1 * (qb - params.rest_angle), 1 - k1 * (qa - params.rest_angle))
    rg2 = (1 - k2 * (qa - params.rest_angle), 1 - k2 * (qb - params.rest_angle))
    # limbctl's upper-arm frame: x along the upper arm, y the flexion direction. MuJoCo world:
    # forearm along world -y at q = 0 (hanging), flexing toward +x about +z.
    gx, gy, _ = params.gravity
    g_world = (gy, -gx, 0.0)
    ta, td = params.activation.tau_act, params.activation.tau_deact
    fit = " ".join(f'{k}="{v}"' for k, v in THELEN_FIT.items())
    i_com = params.inertia
    return f"""
<mujoco model="elbow_native_muscles">
  <compiler angle="radian"/>
  <option timestep="{timestep}" integrator="Euler" gravity="{g_world[0]} {g_world[1]} {g_world[2]}"/>
  <worldbody>
    <body name="forearm">
      <joint name="elbow" type="hinge" axis="0 0 1" range="{qa} {qb}" limited="true"/>
      <inertial pos="0 {-params.com_distance} 0" mass="{params.forearm_mass}" diaginertia="{i_com} 0.001 {i_com}"/>
      <geom type="capsule" fromto="0 0 0 0 {-params.forearm_length} 0" size="0.02" mass="0"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="flexor_t"><joint joint="elbow" coef="{-r1}"/></fixed>
    <fixed name="extensor_t"><joint joint="elbow" coef="{-r2}"/></fixed>
  </tendon>
  <actuator>
    <muscle name="flexor" tendon="flexor_t" force="{f.max_isometric_force}" timeconst="{ta} {td}"
            vmax="{f.max_contraction_velocity}" {fit}
            lengthrange="{lr1[0]:.12f} {lr1[1]:.12f}" range="{rg1[0]:.12f} {rg1[1]:.12f}"/>
    <muscle name="extensor" tendon="extensor_t" force="{e.max_isometric_force}" timeconst="{ta} {td}"
            vmax="{e.max_contraction_velocity}" {fit}
            lengthrange="{lr2[0]:.12f} {lr2[1]:.12f}" range="{rg2[0]:.12f} {rg2[1]:.12f}"/>
  </actuator>
</mujoco>"""


def elbow_mjmodel(params: ElbowParams | None = None, timestep: float = 1e-3) -> mujoco.MjModel:
    """The MJCF elbow compiled: what the peers (:mod:`limbctl.peers.mujoco_loops`) drive with MuJoCo alone."""
    return mujoco.MjModel.from_xml_string(elbow_mjcf(params or ElbowParams.table1(), timestep))


def elbow_plant(params: ElbowParams | None = None, q0: float = math.radians(97.0),
                timestep: float = 1e-3) -> JointPlant:
    """The native-muscle elbow on limbctl's side: its :class:`~limbctl.plants.mujoco_model.MuJoCoModel`
    behind the per-joint plant interface (:class:`~limbctl.plants.joint_plant.JointPlant`)."""
    return JointPlant(MuJoCoModel.from_mjmodel(elbow_mjmodel(params, timestep)), [q0])
