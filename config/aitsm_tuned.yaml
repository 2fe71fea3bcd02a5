# Proposed (aitsm) gains tuned by `tune` on the simulated arm, 2026-12-16 19:54 UTC.
# Command: tune --law aitsm,itsm --trials 200 --out /tmp/tuned_final
# Study: tune-aitsm in /tmp/tuned_final/tune.journal, 200 complete trials, sampler tpe, seed 0; trial 133.
# Scenarios: one T = 40 s, one T = 30 s, one T = 20 s, two T = 40 s 0.5 kg. Arms: the simulated arm.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0154 deg, mean MAXE 0.0685 deg, chattering index (mean) 0.4902 N m.
# Chosen: the most accurate point of the front with a chattering index no higher than the paper-gain Controller 2's, 0.5865 N m, on the same scenarios and arms.
# Reference, the paper-gain Controller 2 on the same runs: tracking 0.0257 deg, chattering index 0.5865 N m.
# Gains rounded to 10 significant digits; everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --aitsm-params <this file>
# '/**/controller' = the node named controller in any namespace.
/**/controller:
  ros__parameters:
    controller_type: aitsm
    rate_hz: 1000.0
    joint_names: [joint1, joint2]
    command_format: joint_state
    trigger: timer
    reference_amplitude: [0.5235987755982988, 0.5235987755982988]
    reference_period: [40.0, 40.0]
    reference_offset: [0.0, 0.0]
    alpha: [1.2060581, 0.2739331176]
    beta: [1.573972302, 3.216144838]
    gamma1: 0.8479519276
    rho1: [13.22800394, 0.8906637533]
    rho2: [0.955059484, 0.4158340434]
    lambda: 0.4508930453
    mu1: [12.68562391, 16.25702046]
    mu2: [16.82303192, 63.50133996]
    theta_max: [0.03669696554, 0.4289327004]
    delta: [0.01115366449, 0.008577664615]
    theta0: [0.008978176178, 0.3706172014]
    k1: [1.762658128, 0.6552358289]
    k2: [3.148382607, 15.01380442]
    k3: [0.1445306321, 4.42973729]
    k4: [0.1880231463, 0.3340776417]
    m_bar: [0.01870930687, 0.01888363049]
    eta: 0.002
    boundary: [0.00697316024, 0.3327118501]
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
    acceleration_cutoff_hz: 10.0
