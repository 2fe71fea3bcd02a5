<!-- A 1-joint pendulum for the tests: a 1 kg mass 0.5 m from a hinge, in the vertical x-y
     plane (gravity along -y), q from the horizontal (+x), positive counter-clockwise (about
     +z). No damping, no friction: the small-angle period about the hanging rest q = -pi/2 is
     2 pi sqrt(I_pivot / (m g l)), I_pivot = m l^2 + izz = 0.2502 kg m^2. -->
<mujoco model="pendulum">
  <option timestep="0.001" gravity="0 -9.81 0"/>
  <worldbody>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 0 1"/>
      <inertial pos="0.5 0 0" mass="1.0" diaginertia="0.0002 0.0002 0.0002"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor1" joint="joint1" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
