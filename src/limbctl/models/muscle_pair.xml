<!-- The smallest MuJoCo muscle model: one hinge crossed by an antagonist pair of MuJoCo muscles.
     `limbctl precompile` runs the general law on it (`limbctl.loop.precompile`): the kernels' types
     do not depend on a model's size, so what compiles here serves every MuJoCo muscle model. -->
<mujoco model="muscle_pair">
  <compiler angle="degree"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="forearm" pos="0 0 1">
      <joint name="elbow" type="hinge" axis="0 1 0" range="-90 90" limited="true" damping="0.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.5"/>
    </body>
  </worldbody>
  <actuator>
    <muscle name="flexor" joint="elbow" gear="0.04" force="600"/>
    <muscle name="extensor" joint="elbow" gear="-0.04" force="600"/>
  </actuator>
</mujoco>
