# Controller 2 (itsm) gains tuned by `tune` on the simulated arm, 2026-12-16 20:12 UTC.
# Command: tune --law aitsm,itsm --trials 200 --out /tmp/tuned_final
# Study: tune-itsm in /tmp/tuned_final/tune.journal, 200 complete trials, sampler tpe, seed 0; trial 33.
# Scenarios: one T = 40 s, one T = 30 s, one T = 20 s, two T = 40 s 0.5 kg. Arms: the simulated arm.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0235 deg, mean MAXE 0.0827 deg, chattering index (mean) 0.4997 N m.
# Chosen: the most accurate point of the front with a chattering index no higher than the paper-gain Controller 2's, 0.5865 N m, on the same scenarios and arms.
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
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
    alpha: [1.853444759631968, 8.10775722093136]
    beta: [0.7265802710513504, 1.090634930776843]
    gamma1: 0.7426375041768548
    k1: [1.2383839750974486, 1.0307110121166383]
    rho1: [0.9116218664279551, 0.9742743259995459]
    mu: [0.09580188400430652, 0.0842566052395616]
    delta: [0.007976451180912981, 0.11698568384315189]
    theta0: [13.162732881820446, 2.461375583209807]
    k3: [1.421131084947018, 1.1054803698016884]
    k4: [0.345512600626405, 0.19848767525725283]
    m_bar: [0.0283703172915684, 0.009352043256116568]
    eta: 0.002
    boundary: [0.4961434458231468, 0.06116441542055211]
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
    acceleration_cutoff_hz: 10.0
