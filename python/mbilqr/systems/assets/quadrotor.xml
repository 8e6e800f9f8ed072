<!--
  A planar quadrotor for hovering: a 1 kg body with pitch inertia 0.01 kg m^2 that slides in x
  and z (joints "x", "z") and pitches about y (hinge "pitch"); qpos = 0 is level at the origin.
  Two rotors at +-0.2 m along the body's x axis push along the body's z axis. Rotor r gives the
  thrust f_r = u_r + m g / 2 in [0, 8] N: the control u_r is the thrust above hover (each
  actuator's affine bias is the hover thrust 4.905 N), bounded by ctrlrange [-4.905, 3.095].
  Rotor 1 sits at +x, so f_1 - f_2 > 0 turns the pitch negative, which tilts the thrust
  towards -x. Euler integration with implicit damping, as for the pendulum.
-->
<mujoco model="quadrotor">
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="frame">
      <joint name="x" type="slide" axis="1 0 0" damping="0.05"/>
      <joint name="z" type="slide" axis="0 0 1" damping="0.05"/>
      <joint name="pitch" type="hinge" axis="0 1 0" damping="0.001"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <geom name="arm" type="capsule" fromto="-0.2 0 0 0.2 0 0" size="0.02" mass="0"
            contype="0" conaffinity="0"/>
      <site name="rotor1" pos="0.2 0 0"/>
      <site name="rotor2" pos="-0.2 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <general name="thrust1" site="rotor1" gear="0 0 1 0 0 0" ctrllimited="true"
             ctrlrange="-4.905 3.095" gainprm="1" biastype="affine" biasprm="4.905 0 0"/>
    <general name="thrust2" site="rotor2" gear="0 0 1 0 0 0" ctrllimited="true"
             ctrlrange="-4.905 3.095" gainprm="1" biastype="affine" biasprm="4.905 0 0"/>
  </actuator>
</mujoco>
