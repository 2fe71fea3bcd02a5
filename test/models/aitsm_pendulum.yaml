# Proposed (aitsm) gains tuned by `tune` on the simulated arm, 2026-12-19 22:46 UTC.
# Base (<base>, <itsm base>): config/aitsm.yaml and config/itsm.yaml with joint_names the
# model's, every per-joint gain at its joint-1 value and effort_limit the model's (20 N m).
# Command: tune --law aitsm --trials 40 --out OUT --sim-params test/models/simulator_pendulum.yaml --aitsm-params <base> --itsm-params <itsm base> --period 10 --workers 1 --no-plots --pick tracking
# Study: tune-aitsm in OUT/tune.journal, 40 complete trials, sampler tpe, seed 0; trial 39.
# Scenarios: one T = 10 s. Arms: the simulated arm of test/models/pendulum.xml.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0134 deg, mean MAXE 0.0408 deg, chattering index (mean) 0.2228 N m.
# Chosen: the most accurate point of the front (--pick tracking).
# Reference, the paper-gain Controller 2 on the same runs: tracking 0.0721 deg, chattering index 0.5846 N m.
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --aitsm-params <this file>
# '/**/controller' = the node named controller in any namespace.
/**/controller:
  ros__parameters:
    acceleration_cutoff_hz: 10.0
    alpha: [0.21234173686716454]
    beta: [4.930462087381025]
    boundary: [0.038617002471904735]
    command_format: joint_state
    controller_type: aitsm
    delta: [0.012146240086156668]
    effort_limit: [20.0]
    eta: 0.002
    gamma1: 0.7363462495859693
    joint_names: [joint1]
    k1: [0.7036282912983784]
    k2: [1.4157029828487866]
    k3: [0.05964056208730886]
    k4: [6.015020595294845]
    lambda: 0.9087146965646427
    m_bar: [0.02919455728951146]
    mu1: [1.972333543935547]
    mu2: [12.81629897071243]
    rate_hz: 1000.0
    reference: hold
    reference_amplitude: [0.5235987755982988]
    reference_offset: [0.0]
    reference_period: [40.0]
    rho1: [1.6914919151142238]
    rho2: [0.33572358853647405]
    theta0: [0.5607780378382512]
    theta_max: [0.8049026531136413]
    trigger: timer
    velocity_cutoff_hz: 10.0
