# JTC PID (pid) gains tuned by `tune` on the simulated arm, 2026-12-19 22:50 UTC.
# Command: tune --law pid,tdc --trials 200 --workers 2 --out tuned --pid-params START --tdc-params START,
#   START = each law's spec-table defaults for 2 joints (docs/tuning.md, "The four laws"): the same
#   budget, scenarios, objectives and pick rule as config/aitsm_tuned.yaml and config/itsm_tuned.yaml.
# Study: tune-pid, 200 complete trials, sampler tpe, seed 0; trial 24.
# Scenarios: one T = 40 s, one T = 30 s, one T = 20 s, two T = 40 s 0.5 kg. Arms: the simulated arm.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0893 deg, mean MAXE 0.1795 deg, chattering index (mean) 0.1261 N m.
# Chosen: the most accurate point of the front with a chattering index no higher than the paper-gain Controller 2's, 0.5865 N m, on the same scenarios and arms.
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --pid-params <this file>
# '/**/controller' = the node named controller in any namespace.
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
    p: [535.7907749751118, 222.14849895615285]
    i: [58.80217541434069, 46.105028270318975]
    d: [1.2822895437745256, 5.144105349742413]
    i_clamp_max: [40.0, 40.0]
    i_clamp_min: [-40.0, -40.0]
    antiwindup_strategy: none
    tracking_time_constant: [0.0, 0.0]
    ff_velocity_scale: [0.05703518207177043, 0.3318130517717853]
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
