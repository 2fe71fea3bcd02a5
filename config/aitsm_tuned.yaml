# Proposed (aitsm) gains tuned by `tune` on the simulated arm, 2026-12-16 20:12 UTC.
# Command: tune --law aitsm,itsm --trials 200 --out /tmp/tuned_final
# Study: tune-aitsm in /tmp/tuned_final/tune.journal, 200 complete trials, sampler tpe, seed 0; trial 133.
# Scenarios: one T = 40 s, one T = 30 s, one T = 20 s, two T = 40 s 0.5 kg. Arms: the simulated arm.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0154 deg, mean MAXE 0.0685 deg, chattering index (mean) 0.4902 N m.
# Chosen: the most accurate point of the front with a chattering index no higher than the paper-gain Controller 2's, 0.5865 N m, on the same scenarios and arms.
# Reference, the paper-gain Controller 2 on the same runs: tracking 0.0257 deg, chattering index 0.5865 N m.
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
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
    alpha: [1.206058100154562, 0.2739331176262669]
    beta: [1.5739723024197951, 3.2161448376041486]
    gamma1: 0.847951927617242
    rho1: [13.228003943144367, 0.8906637533145807]
    rho2: [0.9550594840116116, 0.4158340434457401]
    lambda: 0.4508930452675582
    mu1: [12.685623910908145, 16.25702045673327]
    mu2: [16.8230319224056, 63.50133995883698]
    theta_max: [0.03669696554163062, 0.4289327003751011]
    delta: [0.011153664488208944, 0.00857766461476215]
    theta0: [0.008978176178366857, 0.3706172014477277]
    k1: [1.7626581280187024, 0.6552358288546565]
    k2: [3.1483826069451664, 15.013804417833098]
    k3: [0.14453063210439396, 4.429737290494298]
    k4: [0.18802314628573358, 0.33407764172966814]
    m_bar: [0.018709306872511863, 0.01888363049443169]
    eta: 0.002
    boundary: [0.006973160240363945, 0.3327118500541171]
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
    acceleration_cutoff_hz: 10.0
