# The paper's 2-link cable-driven arm from its MJCF (config/models/paper_arm.xml), run by
# MuJoCo, with the cable transmission of eqs. (1) and (3) added by the simulator: the same
# arm as config/simulator.yaml (docs/simulator.md, "An arm from a model file"). Read by
# aitsm_control.plant.make_plant and by the simulator node.
/**/simulator:
  ros__parameters:
    # --- the arm ---
    # the model, relative to this file: links, viscous friction, effort limit, timestep [-]
    model_file: models/paper_arm.xml
    # control / simulation rate, paper (1 ms sampling) [Hz]
    rate_hz: 1000.0
    # encoder quantization on the joint side, 0 = off [deg], paper (2000 P/R)
    encoder_resolution_deg: 0.045
    # std of Gaussian position noise added before quantization, 0 = off [rad], assumed
    position_noise_std: 0.0
    # command-to-application delay [ticks], assumed
    actuation_delay_ticks: 0
    # disturbance tau_d = d_0 + A sin(2 pi f t), per joint [N*m, N*m, Hz], assumed
    disturbance_torque: [0.0, 0.0]
    disturbance_amplitude: [0.0, 0.0]
    disturbance_frequency_hz: [0.0, 0.0]
    # link Coulomb friction f_c of eq. 2, smoothed as f_c tanh(dq / v_s) [N*m], assumed
    # (config/simulator.yaml's); the viscous part is the model's joint damping
    coulomb_friction: [0.3, 0.15]
    # tanh smoothing velocity v_s of the Coulomb friction [rad/s], assumed
    friction_velocity_scale: 0.01
    # initial link angles q0, (5 deg, -5 deg) [rad], paper ("non-zero initial position")
    initial_positions: [0.0872665, -0.0872665]
    # seed of the measurement-noise generator [-]
    seed: 0
    # point payload at the tip of link 2 (the model's site 'payload') [kg], live;
    # paper: 0.5 in scenario two
    payload_kg: 0.0
    # the cable transmission of eqs. (1) and (3), values of config/simulator.yaml [-]
    elastic_transmission: true
    # reflected motor inertia I of eq. 1, joint coordinates [kg*m^2], assumed
    motor_inertia: [0.033, 0.033]
    # motor viscous damping d_m of eq. 1 [N*m*s/rad], assumed
    motor_damping: [0.3, 0.3]
    # cable stiffness k_p of eq. 3 [N*m/rad], assumed
    cable_stiffness: [1500.0, 800.0]
    # cable damping k_d of eq. 3 [N*m*s/rad], assumed
    cable_damping: [0.7, 0.4]
