# Simulated Franka Emika Panda (7 joints) from its URDF (config/models/panda/, sources and
# licence in its README.md), run by MuJoCo. Read by aitsm_control.plant.make_plant and by the
# simulator node. The inertials, joint limits, joint damping and effort limits (87 N*m on
# joints 1-4, 12 N*m on joints 5-7) come from the URDF; the keys below are what the simulator
# adds (docs/simulator.md, "An arm from a model file").
/**/simulator:
  ros__parameters:
    # --- the arm ---
    # the model, relative to this file [-]
    model_file: models/panda/panda.urdf
    # control / simulation rate [Hz]
    rate_hz: 1000.0
    # MuJoCo integration step; the URDF gives none (MuJoCo's default, 2 ms, does not divide
    # the 1 ms period) [s]
    timestep: 0.001
    # encoder quantization on the joint side, 0 = off [deg]
    encoder_resolution_deg: 0.045
    # std of Gaussian position noise added before quantization, 0 = off [rad]
    position_noise_std: 0.0
    # command-to-application delay [ticks]
    actuation_delay_ticks: 0
    # disturbance tau_d = d_0 + A sin(2 pi f t), one number for every joint or 7 [N*m, Hz]
    disturbance_torque: 0.0
    disturbance_amplitude: 0.0
    disturbance_frequency_hz: 0.0
    # link Coulomb friction f_c tanh(dq / v_s) of eq. 2 added by the simulator, 0 = off
    # (the URDF has no friction) [N*m], and its tanh velocity v_s [rad/s]
    coulomb_friction: 0.0
    friction_velocity_scale: 0.01
    # initial joint positions: the Panda's "ready" pose [rad]
    initial_positions: [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
    # seed of the measurement-noise generator [-]
    seed: 0
    # point payload at the centre of mass of link 7 (the hand; the URDF has no site) [kg], live
    payload_kg: 0.0
    # rigid joints: the torque acts on the joint (no cable model) [-]
    elastic_transmission: false
