<!--
  The torque-limited pendulum (TLP) of Nikovski, Zhong & Yerazunis (CoDIT 2024), Table I:
  a point mass m = 0.15 kg on a massless rod of length L = 0.61 m, viscous joint damping
  b = 0.05 N m s/rad, a motor limited to +-0.4 N m. qpos = 0 hangs straight down.

  The inertial is the bob: I = m L^2 = 0.0558 kg m^2 about the hinge. Its own diaginertia is
  as small as MuJoCo accepts (1e-14 about the hinge axis y, so it adds 2e-13 relative to I);
  the other two axes only satisfy the triangle inequality and never enter the dynamics.
  The Euler integrator treats the damping implicitly, as mbilqr.AnalyticPendulum does.
  The model has neither contacts nor constraints, so both stages are switched off.
-->
<mujoco model="pendulum">
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="pole">
      <joint name="hinge" type="hinge" axis="0 1 0" damping="0.05"/>
      <inertial pos="0 0 -0.61" mass="0.15" diaginertia="1e-6 1e-14 1e-6"/>
      <geom name="rod" type="capsule" fromto="0 0 0 0 0 -0.61" size="0.01" mass="0"
            contype="0" conaffinity="0"/>
      <geom name="bob" type="sphere" pos="0 0 -0.61" size="0.04" mass="0"
            contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="1" ctrllimited="true" ctrlrange="-0.4 0.4"/>
  </actuator>
</mujoco>
