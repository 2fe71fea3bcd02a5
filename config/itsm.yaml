# Controller 2: the ITSM law of [52] with TDE added (paper Remark 1, Section IV-A), in the
# reading documented in the README. Same gains as the proposed law except mu, delta, theta0.
# Use: ros2 run aitsm_control controller --ros-args --params-file config/itsm.yaml
# Every value below is the paper's unless marked "not in the paper".
# '/**/controller' = the node named controller in any namespace (e.g. namespace:=arm1);
# a plain 'controller:' key would match /controller only and be ignored in a namespace.
/**/controller:
  ros__parameters:
    controller_type: itsm           # read-only: aitsm | itsm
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
    # ITSM manifold (18), constant gain k1
    alpha: [2.0, 2.0]
    beta: [1.0, 2.0]
    gamma1: 0.8
    k1: [0.2, 0.4]
    rho1: [1.8, 1.2]
    # Monotone adaptive switching gain (17) with a dead zone: A_hat = k3 (1 + k4 theta)
    mu: [0.02, 0.1]
    delta: [0.035, 0.04]            # 0.01 x (3.5, 4)
    theta0: [4.0, 3.0]
    k3: [0.5, 0.5]
    k4: [1.0, 1.0]
    # Time-delay estimation (14)
    m_bar: [0.012, 0.012]
    eta: 0.002                      # read-only [s]
    boundary: [0.06, 0.06]
    # Not in the paper
    effort_limit: [40.0, 40.0]      # [N m]
    velocity_cutoff_hz: 10.0        # [Hz] not in the paper: see README "Filters"; 0 = off
    acceleration_cutoff_hz: 10.0    # [Hz] not in the paper: see README "Filters"; 0 = off
