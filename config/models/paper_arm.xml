<!-- The paper's 2-link cable-driven arm (Wang et al. 2018, Sec. IV) as MJCF: the links of
     config/simulator.yaml, for aitsm_control.plant.MujocoArm. The cable transmission of
     eqs. (1) and (3) (motor inertia, motor damping, cable stiffness and damping) is not
     part of the MJCF: the simulator adds it, from config/simulator_paper_mjcf.yaml.

     Vertical x-y plane, gravity along -y, hinges about +z: q1 from the horizontal (+x),
     q2 relative to link 1, both counter-clockwise, as in the 2-joint model. Link i has its
     centre of mass lc_i from its joint, mass m_i and inertia I_i about its centre of mass
     (the z entry of diaginertia; the two others only have to be valid, nothing turns about
     them in the plane).

     Link friction f(dq) = f_c tanh(dq / v_s) + f_v dq of eq. (2): f_v is the joint damping;
     the smooth Coulomb term f_c tanh(dq / v_s) is not MuJoCo's (its frictionloss is a soft
     constraint with stiction): the simulator adds it, from config/simulator_paper_mjcf.yaml
     (coulomb_friction, friction_velocity_scale). The timestep resolves its slope
     f_c / v_s: h times the largest eigenvalue of M(q)^-1 diag(f_c / v_s) is at most 0.7
     here, below the 2 of the explicit step (see docs/simulator.md). -->
<mujoco model="paper_arm">
  <option timestep="0.0005" gravity="0 -9.81 0"/>
  <worldbody>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 0 1" damping="0.1"/>
      <inertial pos="0.175 0 0" mass="2.5" diaginertia="0.00001 0.0255 0.0255"/>
      <body name="link2" pos="0.35 0 0">
        <joint name="joint2" type="hinge" axis="0 0 1" damping="0.05"/>
        <inertial pos="0.15 0 0" mass="1.2" diaginertia="0.00001 0.009 0.009"/>
        <site name="payload" pos="0.30 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor1" joint="joint1" ctrlrange="-40 40"/>
    <motor name="motor2" joint="joint2" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
