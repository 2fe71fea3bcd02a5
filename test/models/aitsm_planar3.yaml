# Proposed (aitsm) gains tuned by `tune` on the simulated arm, 2026-12-19 22:46 UTC.
# Base (<base>, <itsm base>): config/aitsm.yaml and config/itsm.yaml with joint_names the
# model's, every per-joint gain at its joint-1 value and effort_limit the model's (30/20/10 N m).
# Command: tune --law aitsm --trials 40 --out OUT --sim-params test/models/simulator_planar3.yaml --aitsm-params <base> --itsm-params <itsm base> --period 10 --workers 1 --no-plots --pick tracking
# Study: tune-aitsm in OUT/tune.journal, 40 complete trials, sampler tpe, seed 0; trial 34.
# Scenarios: one T = 10 s. Arms: the simulated arm of test/models/planar3.xml.
# Objectives over them: tracking (mean RMSE over runs and joints) 0.1059 deg, mean MAXE 0.2409 deg, chattering index (mean) 0.7052 N m.
# Chosen: the most accurate point of the front (--pick tracking).
# Reference, the paper-gain Controller 2 on the same runs: tracking 0.3534 deg, chattering index 1.4405 N m.
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --aitsm-params <this file>
# '/**/controller' = the node named controller in any namespace.
/**/controller:
  ros__parameters:
    acceleration_cutoff_hz: 10.0
    alpha: [0.40574145381720006, 4.985341213902781, 14.014000597936533]
    beta: [1.749541867843933, 2.794443265181099, 5.1603397502052]
    boundary: [0.3498621330537218, 0.012010249656002215, 0.05140294387876139]
    command_format: joint_state
    controller_type: aitsm
    delta: [0.0033155755388196246, 0.030533463744356375, 0.00920671534417781]
    effort_limit: [30.0, 20.0, 10.0]
    eta: 0.002
    gamma1: 0.6310612353946007
    joint_names: [joint1, joint2, joint3]
    k1: [0.4901387428364903, 0.7108505978403392, 0.06422284682131901]
    k2: [12.594050250414641, 3.1454910867031813, 2.2252631992472818]
    k3: [3.2005919651906303, 0.09472226859681665, 0.6217324289729677]
    k4: [2.9209144237628855, 1.7468055992775697, 2.637155784199978]
    lambda: 0.1284308714519679
    m_bar: [0.04254368953089794, 0.005095114003225625, 0.006621813755447289]
    mu1: [6.16292654665537, 4.5045597446108125, 0.6667366678118627]
    mu2: [42.290927387384244, 43.09504179235848, 48.429054251907765]
    rate_hz: 1000.0
    reference: hold
    reference_amplitude: [0.5235987755982988, 0.5235987755982988, 0.5235987755982988]
    reference_offset: [0.0, 0.0, 0.0]
    reference_period: [40.0, 40.0, 40.0]
    rho1: [3.999797971057611, 0.6825459420188513, 0.4474251170900139]
    rho2: [0.4589035424520775, 0.27238160427380753, 0.16988147804731157]
    theta0: [0.015160710764063345, 0.06873658606513182, 0.06322255983385866]
    theta_max: [0.024522715516454213, 0.22438545720926553, 0.41757225437133877]
    trigger: timer
    velocity_cutoff_hz: 10.0
