<!--
  A fully actuated two-link arm for swing-up: the acrobot's links (two 1 m links of 1 kg each,
  as uniform rods: centre of mass at 0.5 m, inertia m l^2 / 12 about it; both hinges damped with
  0.05), with a motor on each hinge: at most 10 N m at the shoulder and 5 N m at the elbow, too
  little to lift the arm straight up (holding it horizontal takes 19.6 N m at the shoulder), so
  that a swing-up pumps energy with saturated torques. qpos = 0 hangs both links straight down;
  the elbow angle is relative to the upper link, so upright is shoulder = pi, elbow = 0.
-->
<mujoco model="arm">
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.05"/>
      <inertial pos="0 0 -0.5" mass="1" diaginertia="0.083333 0.083333 1e-6"/>
      <geom name="upper" type="capsule" fromto="0 0 0 0 0 -1" size="0.04" mass="0"
            contype="0" conaffinity="0"/>
      <body name="lower" pos="0 0 -1">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 -0.5" mass="1" diaginertia="0.083333 0.083333 1e-6"/>
        <geom name="lower" type="capsule" fromto="0 0 0 0 0 -1" size="0.035" mass="0"
              contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
    <motor name="elbow" joint="elbow" gear="1" ctrllimited="true" ctrlrange="-5 5"/>
  </actuator>
</mujoco>
