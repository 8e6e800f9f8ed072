<!--
  A cart-pole for swing-up: a 1 kg cart on a frictionless rail (slide joint "slider" along x,
  no limits: the cost keeps it near the middle) carrying a 0.1 kg pole of length 1 m, modelled as
  a point mass at its tip, on the hinge "pole" (damping 0.01). qpos = 0 is the cart at the
  origin and the pole hanging straight down. A motor pushes the cart with at most 10 N
  (ctrl in [-1, 1], gear 10). Euler integration with implicit damping, as for the pendulum.
-->
<mujoco model="cartpole">
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <geom name="rail" type="capsule" fromto="-3 0 0 3 0 0" size="0.01" contype="0" conaffinity="0"/>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0" damping="0.1"/>
      <inertial pos="0 0 0" mass="1.0" diaginertia="0.01 0.01 0.01"/>
      <geom name="cart" type="box" size="0.15 0.1 0.05" mass="0" contype="0" conaffinity="0"/>
      <body name="pole">
        <joint name="pole" type="hinge" axis="0 1 0" damping="0.01"/>
        <inertial pos="0 0 -1" mass="0.1" diaginertia="1e-6 1e-14 1e-6"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 -1" size="0.02" mass="0"
              contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="push" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
