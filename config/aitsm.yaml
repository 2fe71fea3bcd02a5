# TDE-AITSM (the proposed law, Wang et al. 2018), gains of Section IV-A for Polaris-I.
# Use: ros2 run aitsm_control controller --ros-args --params-file config/aitsm.yaml
# Every value below is the paper's unless marked "not in the paper".
# '/**/controller' = the node named controller in any namespace (e.g. namespace:=arm1);
# a plain 'controller:' key would match /controller only and be ignored in a namespace.
/**/controller:
  ros__parameters:
    controller_type: aitsm          # read-only: aitsm | itsm
    rate_hz: 1000.0                 # read-only: control rate [Hz] (paper: 1 ms sampling)
    joint_names: [joint1, joint2]   # read-only
    command_format: joint_state     # read-only: joint_state = JointState on joint_commands,
                                    # float64_multi_array = controller/commands (ros2_control)
    trigger: timer                  # read-only: timer = the law steps on a rate_hz timer,
                                    # state = once per JointState (lockstep, docs/trials.md)
    reference: hold                 # read-only: hold = hold the first measured position
                                    # until a JointTrajectory comes on
                                    # controller/joint_trajectory; sinusoid = the paper's
                                    # reference below (what `trial` uses)
    # The paper's reference qd = offset + amplitude sin(2 pi t / period), Section IV-B,
    # followed with reference: sinusoid
    reference_amplitude: [0.5235987755982988, 0.5235987755982988]  # [rad] 30 deg, assumed
    reference_period: [40.0, 40.0]  # [s] paper: 40, 30 and 20 s
    reference_offset: [0.0, 0.0]    # [rad]
    # Sliding manifold (6)
    alpha: [2.0, 2.0]
    beta: [1.0, 2.0]
    gamma1: 0.8                     # gamma2 = gamma1 / (2 - gamma1)
    # Combined reaching law (8)
    rho1: [1.8, 1.2]
    rho2: [0.35, 0.25]
    lambda: 0.8
    # Adaptive law (9), (10)
    mu1: [4.5, 9.0]
    mu2: [9.0, 12.0]
    theta_max: [0.2, 0.2]
    delta: [0.025, 0.03]
    theta0: [0.0, 0.0]
    k1: [0.2, 0.4]
    k2: [5.0, 2.5]
    k3: [0.5, 0.5]
    k4: [1.0, 1.0]
    # Time-delay estimation (14)
    m_bar: [0.012, 0.012]
    eta: 0.002                      # read-only [s]: d = eta / dt = 2 samples
    boundary: [0.06, 0.06]          # sat(s / boundary) replaces sgn(s), as in the paper
    # Not in the paper
    effort_limit: [40.0, 40.0]      # [N m] 1.27 N m motor x 33 reduction, less losses
    velocity_cutoff_hz: 10.0        # [Hz] not in the paper: see README "Filters"; 0 = off
    acceleration_cutoff_hz: 10.0    # [Hz] not in the paper: see README "Filters"; 0 = off
