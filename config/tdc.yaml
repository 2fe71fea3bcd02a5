# TDC (tdc) gains tuned by `tune` on the simulated arm, 2026-12-19 22:50 UTC.
# Command: tune --law pid,tdc --trials 200 --workers 2 --out tuned --pid-params START --tdc-params START,
#   START = each law's spec-table defaults for 2 joints (docs/tuning.md, "The four laws"): the same
#   budget, scenarios, objectives and pick rule as config/aitsm_tuned.yaml and config/itsm_tuned.yaml.
# Study: tune-tdc, 200 complete trials, sampler tpe, seed 0; trial 190.
# Scenarios: one T = 40 s, one T = 30 s, one T = 20 s, two T = 40 s 0.5 kg. Arms: the simulated arm.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.0153 deg, mean MAXE 0.0556 deg, chattering index (mean) 0.4147 N m.
# Chosen: the most accurate point of the front with a chattering index no higher than the paper-gain Controller 2's, 0.5865 N m, on the same scenarios and arms.
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --tdc-params <this file>
# '/**/controller' = the node named controller in any namespace.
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
    kp: [163.14038317877154, 413.70068746889234]
    kd: [4.657990447898765, 16.00004754265392]
    m_bar: [0.0389994596015943, 0.011558808955269577]
    eta: 0.002
    effort_limit: [40.0, 40.0]
    velocity_cutoff_hz: 10.0
    acceleration_cutoff_hz: 10.0
