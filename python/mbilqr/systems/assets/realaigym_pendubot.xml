<!--
  The RealAIGym double pendulum, design C.1 / model 1.1, as the pendubot: the shoulder driven by a
  motor of at most 6 N m, the elbow passive (no actuator, no damping, friction or armature).
  m1 = 0.5234602302310271 kg, m2 = 0.6255677234174437 kg, l1 = 0.2 m, l2 = 0.3 m, centres of
  mass at r1 = 0.2 m and r2 = 0.25569305436052964 m. The benchmark's inertias about the joint
  axes, I1 = 0.031887199591513114 and I2 = 0.05086984812807257 kg m^2, enter here as the
  inertias about the centres of mass, I - m r^2: 0.010948790382272026 and 0.009970894693799519.
  qpos is the benchmark's q: 0 hangs both links straight down, the elbow angle is relative to
  link 1, upright is shoulder = pi, elbow = 0. The hinge axis is -y, so that the end effector
  lies at x = l1 sin q1 + l2 sin(q1 + q2), z = -l1 cos q1 - l2 cos(q1 + q2), as in the
  benchmark. The benchmark integrates with RK4 at 0.002 s, as this file does.
-->
<mujoco model="realaigym_pendubot">
  <option timestep="0.002" integrator="RK4" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable"/>
  </option>
  <worldbody>
    <body name="link1">
      <joint name="shoulder" type="hinge" axis="0 -1 0"/>
      <inertial pos="0 0 -0.2" mass="0.5234602302310271"
                diaginertia="0.010948790382272026 0.010948790382272026 0.010948790382272026"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0 0 -0.2" size="0.02" mass="0"
            contype="0" conaffinity="0"/>
      <body name="link2" pos="0 0 -0.2">
        <joint name="elbow" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 -0.25569305436052964" mass="0.6255677234174437"
                  diaginertia="0.009970894693799519 0.009970894693799519 0.009970894693799519"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0 0 -0.3" size="0.018" mass="0"
              contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="1" ctrllimited="true" ctrlrange="-6 6"/>
  </actuator>
</mujoco>
