# JTC PID (pid) gains tuned by `tune` on the simulated arm, 2026-12-20 00:04 UTC.
# For the 7-joint Franka Panda of config/simulator_panda.yaml (joints panda_joint1..7).
# Base (<pid base>): the pid spec table's defaults (p 100, i 50, d 5 on every joint), joint_names
# the model's, effort_limit and the integral clamps the URDF's (87 N m on joints 1-4, 12 N m on
# 5-7); the same budget, scenarios and pick rule as config/panda_aitsm.yaml.
# Command: tune --law pid,tdc --trials 100 --out OUT --sim-params config/simulator_panda.yaml --pid-params <pid base> --tdc-params <tdc base> --period 20,10 --workers 1 --pick tracking
# Study: tune-pid in OUT/tune.journal, 100 complete trials, sampler tpe, seed 0; trial 95.
# Scenarios: one T = 20 s, one T = 10 s. Arms: the simulated arm of config/models/panda/panda.urdf.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.2191 deg, mean MAXE 0.4137 deg, chattering index (mean) 0.1360 N m.
# Chosen: the most accurate point of the front (--pick tracking).
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --pid-params <this file>
# '/**/controller' = the node named controller in any namespace.
/**/controller:
  ros__parameters:
    antiwindup_strategy: none
    controller_type: pid
    d: [1.3474666562373614, 19.508938183710246, 7.1699511151321795, 2.692076964797305, 3.818436079343524, 0.7866722831402094, 0.6358106924876272]
    effort_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    ff_velocity_scale: [0.49114959030589744, 0.8533736968624345, 0.4291875425452996, 0.22357098508205045, 0.6515056683697467, 0.08625812848093557, 0.3604492003958458]
    i: [230.41445745350921, 416.08387533798765, 483.79235304562485, 85.94147471758659, 298.27613332226196, 16.83228637743552, 47.2727132056352]
    i_clamp_max: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    i_clamp_min: [-87.0, -87.0, -87.0, -87.0, -12.0, -12.0, -12.0]
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    p: [178.75603130075007, 129.82546400755632, 167.06635557272057, 116.26383242232856, 79.57360007705319, 320.69754698016123, 12.536364266896623]
    tracking_time_constant: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    velocity_cutoff_hz: 10.0
