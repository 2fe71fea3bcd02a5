# Simulated 2-DOF cable-driven arm (flexible-joint / Spong model, Wang et al. 2018 eqs. 1-3).
# Read by aitsm_control.plant.load_simulator_params and by the simulator node.
# Per-joint values are [joint1, joint2]. "paper" = stated in Wang et al. 2018 (Sec. IV),
# "assumed" = a plausible stand-in for the unpublished Polaris-I values (docs/simulator.md,
# "Where the assumed values come from").
# '/**/simulator' = the node named simulator in any namespace (e.g. namespace:=arm1);
# a plain 'simulator:' key would match /simulator only and be ignored in a namespace.
/**/simulator:
  ros__parameters:
    # --- node settings (read-only) ---
    # hold the arm at its static equilibrium with the drive's holding torque until the
    # first valid command (false: zero torque from the start, the arm falls) [-], node
    hold_until_first_command: true
    # sensor_msgs/JointState effort command topic [-], node
    command_topic: joint_commands
    # std_msgs/Float64MultiArray effort command topic (ros2_control form) [-], node
    commands_array_topic: controller/commands
    # executor main() spins the node with: events = rclpy EventsExecutor, single =
    # SingleThreadedExecutor (docs/performance.md) [-], node
    executor: events
    # lockstep (docs/trials.md): publish /clock and step only on the command stamped with the
    # current step, instead of a wall timer (deterministic simulation time) [-], node
    lockstep: false
    # lockstep: wall time to wait for a step's command before stepping with the held one,
    # counted as missed [s], node
    lockstep_timeout_s: 0.5
    # lockstep: stop after this many steps and go idle, 0 = never [-], node
    lockstep_steps: 0
    # hold the first tick until joint_states has this many subscriptions, 0 = no wait [-], node
    start_subscribers: 0
    # ... and until this topic has a subscription (a recorder's), '' = no wait [-], node
    start_topic: ''
    # real-time settings of the thread that spins the node (docs/performance.md):
    # SCHED_FIFO priority, 0 = leave the scheduler as it is [-], node
    thread_priority: 0
    # mlockall(MCL_CURRENT | MCL_FUTURE) before spinning [-], node
    lock_memory: false
    # cores to pin the spinning thread to, [] = leave them as they are [-], node
    cpu_affinity: []
    # --- the arm ---
    # names of the two joints in JointState messages [-], assumed
    joint_names: ['joint1', 'joint2']
    # link lengths l1, l2 (joint to next joint / joint 2 to tip) [m], assumed
    link_lengths: [0.35, 0.30]
    # distance from each joint to its link's centre of mass [m], assumed (mid-link)
    link_com: [0.175, 0.15]
    # link masses [kg], paper
    link_masses: [2.5, 1.2]
    # link inertias about their centres of mass [kg*m^2], assumed (m*l^2/12)
    link_inertias: [0.0255, 0.009]
    # reflected motor inertia I of eq. 1, joint coordinates [kg*m^2], assumed (rotor x 33^2)
    motor_inertia: [0.033, 0.033]
    # motor viscous damping d_m of eq. 1 [N*m*s/rad], assumed
    motor_damping: [0.3, 0.3]
    # cable (joint) stiffness k_p of eq. 3 [N*m/rad], assumed
    cable_stiffness: [1500.0, 800.0]
    # cable (joint) damping k_d of eq. 3 [N*m*s/rad], assumed
    cable_damping: [0.7, 0.4]
    # link Coulomb friction f_c, smoothed as f_c*tanh(dq/v_s) [N*m], assumed
    coulomb_friction: [0.3, 0.15]
    # link viscous friction f_v [N*m*s/rad], assumed
    viscous_friction: [0.1, 0.05]
    # tanh smoothing velocity v_s of the Coulomb friction [rad/s], assumed
    friction_velocity_scale: 0.01
    # gravitational acceleration along -y, vertical plane [m/s^2], assumed
    gravity: 9.81
    # point payload at the tip of link 2 [kg], paper (0.5 in scenario two; 0 here)
    payload_kg: 0.0
    # clamp of the applied motor torque, joint side [N*m], assumed (1.27 N*m x 33 less losses)
    effort_limit: [40.0, 40.0]
    # RK4 integration step, must divide 1/rate_hz [s], assumed
    integration_dt: 0.0001
    # encoder quantization on the joint side, 0 = off [deg], paper (2000 P/R)
    encoder_resolution_deg: 0.045
    # std of Gaussian position noise added before quantization, 0 = off [rad], assumed
    position_noise_std: 0.0
    # command-to-application delay, 1 = a servo drive's one-sample delay [ticks], assumed
    actuation_delay_ticks: 0
    # constant disturbance torque tau_d of eq. 2 (subtracted on the link side) [N*m], assumed
    disturbance_torque: [0.0, 0.0]
    # amplitude of the sinusoidal part of tau_d [N*m], assumed
    disturbance_amplitude: [0.0, 0.0]
    # frequency of the sinusoidal part of tau_d [Hz], assumed
    disturbance_frequency_hz: [0.0, 0.0]
    # initial link angles q0, (5 deg, -5 deg) [rad], paper ("non-zero initial position")
    initial_positions: [0.0872665, -0.0872665]
    # seed of the measurement-noise generator [-], assumed
    seed: 0
    # control / simulation rate, paper (1 ms sampling) [Hz]
    rate_hz: 1000.0
