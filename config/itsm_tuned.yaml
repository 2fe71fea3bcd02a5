# Controller 2 (itsm) gains tuned by `tune` on the simulated arm, 2026-12-16 19:54 UTC.
# Command: tune --law aitsm,itsm --trials 200 --out /tmp/tuned_final
# Study: tune-itsm in /tmp/tuned_final/tune.journal, 200 complete trials, sampler tpe, seed 0; trial 33.
# Scenarios: one T = 40 s, one T = 30 s, one T = 20 s, two T = 40 s 0.5 kg. Arms: the simulated arm.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0235 deg, mean MAXE 0.0827 deg, chattering index (mean) 0.4997 N m.
# Chosen: the most accurate point of the front with a chattering index no higher than the paper-gain Controller 2's, 0.5865 N m, on the same scenarios and arms.
# Gains rounded to 10 significant digits; everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --itsm-params <this file>
# '/**/controller' = the node named controller in any namespace.
/**/controller:
  ros__parameters:
    controller_type: itsm
    rate_hz: 1000.0
    joint_names: [joint1, joint2]
    command_format: joint_state
    trigger: timer
    reference_amplitude: [0.5235987755982988, 0.5235987755982988]
    reference_period: [40.0, 40.0]
    reference_offset: [0.0, 0.0]
    alpha: [1.85344476, 8.107757221]
    beta: [0.7265802711, 1.090634931]
    gamma1: 0.7426375042
    k1: [1.238383975, 1.030711012]
    rho1: [0.9116218664, 0.974274326]
    mu: [0.095801884, 0.08425660524]
    delta: [0.007976451181, 0.1169856838]
    theta0: [13.16273288, 2.461375583]
    k3: [1.421131085, 1.10548037]
    k4: [0.3455126006, 0.1984876753]
    m_bar: [0.02837031729, 0.009352043256]
    eta: 0.002
    boundary: [0.4961434458, 0.06116441542]
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
    acceleration_cutoff_hz: 10.0
