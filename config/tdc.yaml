# Start gains of the tdc law (its spec table defaults); replaced by tuned gains below.
/**/controller:
  ros__parameters:
    controller_type: tdc
    rate_hz: 1000.0
    joint_names: [joint1, joint2]
    command_format: joint_state
    trigger: timer
    reference: hold
    reference_amplitude: [0.5235987755982988, 0.5235987755982988]
    reference_period: [40.0, 40.0]
    reference_offset: [0.0, 0.0]
    kp: [100.0, 100.0]
    kd: [20.0, 20.0]
    m_bar: [0.012, 0.012]
    eta: 0.002
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
    acceleration_cutoff_hz: 10.0
