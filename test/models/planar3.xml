<!-- A 3-joint planar arm for the tests: links of 0.30, 0.25 and 0.20 m in the vertical x-y
     plane (gravity along -y), hinges about +z, q1 from the horizontal, q2 and q3 relative to
     the link before; centres of mass mid-link, inertias m l^2 / 12 about them. Joint
     damping, armature and friction loss as a geared drive would have them. -->
<mujoco model="planar3">
  <option timestep="0.0005" gravity="0 -9.81 0"/>
  <default>
    <joint type="hinge" axis="0 0 1" damping="0.05" armature="0.01" frictionloss="0.02"/>
  </default>
  <worldbody>
    <body name="link1">
      <joint name="joint1"/>
      <inertial pos="0.15 0 0" mass="2.0" diaginertia="0.0001 0.015 0.015"/>
      <body name="link2" pos="0.30 0 0">
        <joint name="joint2"/>
        <inertial pos="0.125 0 0" mass="1.5" diaginertia="0.0001 0.0078125 0.0078125"/>
        <body name="link3" pos="0.25 0 0">
          <joint name="joint3"/>
          <inertial pos="0.10 0 0" mass="1.0" diaginertia="0.0001 0.0033333 0.0033333"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor1" joint="joint1" ctrlrange="-30 30"/>
    <motor name="motor2" joint="joint2" ctrlrange="-20 20"/>
    <motor name="motor3" joint="joint3" ctrlrange="-10 10"/>
  </actuator>
</mujoco>
