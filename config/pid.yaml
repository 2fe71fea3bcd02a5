# Start gains of the pid law (its spec table defaults); replaced by tuned gains below.
/**/controller:
  ros__parameters:
    controller_type: pid
    rate_hz: 1000.0
    joint_names: [joint1, joint2]
    command_format: joint_state
    trigger: timer
    reference: hold
    reference_amplitude: [0.5235987755982988, 0.5235987755982988]
    reference_period: [40.0, 40.0]
    reference_offset: [0.0, 0.0]
    p: [100.0, 100.0]
    i: [50.0, 50.0]
    d: [5.0, 5.0]
    i_clamp_max: [40.0, 40.0]
    i_clamp_min: [-40.0, -40.0]
    antiwindup_strategy: none
    tracking_time_constant: [0.0, 0.0]
    ff_velocity_scale: [0.0, 0.0]
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
