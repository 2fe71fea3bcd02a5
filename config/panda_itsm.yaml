# Controller 2 (itsm) gains tuned by `tune` on the simulated arm, 2026-12-19 22:53 UTC.
# For the 7-joint Franka Panda of config/simulator_panda.yaml (joints panda_joint1..7).
# Base (<aitsm base>, <itsm base>): config/aitsm.yaml and config/itsm.yaml with joint_names
# the model's, every per-joint gain at its joint-1 value, effort_limit the URDF's
# (87 N m on joints 1-4, 12 N m on 5-7) and m_bar [0.1 x 4, 0.01 x 3] kg m^2.
# Command: tune --law aitsm,itsm --trials 100 --out OUT --sim-params config/simulator_panda.yaml --aitsm-params <aitsm base> --itsm-params <itsm base> --period 20,10 --workers 2 --pick tracking
# Study: tune-itsm in OUT/tune.journal, 100 complete trials, sampler tpe, seed 0; trial 99.
# Scenarios: one T = 20 s, one T = 10 s. Arms: the simulated arm of config/models/panda/panda.urdf.
# Objectives over them: tracking (mean RMSE over runs and joints) 1.2448 deg, mean MAXE 2.6177 deg, chattering index (mean) 1.8516 N m.
# Chosen: the most accurate point of the front (--pick tracking).
# Gains exactly as the study scored them (their last digits matter); everything else is the base params file.
# Use: controller --ros-args --params-file <this file>; trial --itsm-params <this file>
# '/**/controller' = the node named controller in any namespace.
/**/controller:
  ros__parameters:
    acceleration_cutoff_hz: 10.0
    alpha: [8.508455700995334, 5.4709932639673795, 7.3579383187506435, 3.0826363203638634, 3.155258431012908, 1.0866240393506854, 0.9721304970056598]
    beta: [8.751417912458464, 1.6400018463433694, 6.64518977128717, 1.05067691804634, 3.716959869322054, 0.19424797144434225, 6.491716325175958]
    boundary: [0.008289790469426449, 0.007125171665227598, 0.4427421004464971, 0.07074479309934106, 0.017339922722570587, 0.00683090629619107, 0.5244229407855331]
    command_format: joint_state
    controller_type: itsm
    delta: [0.2545011387615174, 0.0388979243824566, 0.32550407875971665, 0.08793819578131218, 0.01361205833112207, 0.07803860180429507, 0.08001022375685692]
    effort_limit: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    eta: 0.002
    gamma1: 0.5634032128610837
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    k1: [0.0255304926892373, 0.05033568845650742, 0.06054241465706318, 0.1982457116410073, 0.05593220333548762, 0.25957061170403584, 0.2179188102320404]
    k3: [0.11930639028708293, 0.12964303305897315, 0.5666414021410942, 3.9072240439144967, 0.4470452306048575, 0.07970412334871928, 1.9187003531466627]
    k4: [0.13372295686875588, 7.563994225990341, 1.136080162351066, 0.8809639470845453, 7.311574700449384, 1.5424830668467515, 0.48789121325273144]
    m_bar: [0.01301922956139319, 0.017563399087053143, 0.012773574582722963, 0.010921117607423684, 0.003440994218944826, 0.014791129897468938, 0.006746313982523583]
    mu: [0.01981177974125692, 0.012628054168324973, 0.06963376462499601, 0.00472335592630038, 0.12951494200701746, 0.015888749828785555, 0.0047377075881387025]
    rate_hz: 1000.0
    reference: hold
    reference_amplitude: [0.5235987755982988, 0.5235987755982988, 0.5235987755982988, 0.5235987755982988, 0.5235987755982988, 0.5235987755982988, 0.5235987755982988]
    reference_offset: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    reference_period: [40.0, 40.0, 40.0, 40.0, 40.0, 40.0, 40.0]
    rho1: [1.761599835497449, 1.0285747516117751, 0.2307644290578152, 8.538319844340862, 1.9485181836615013, 0.1935162078090428, 5.951584608362001]
    theta0: [0.45311658717294667, 13.381283694462764, 30.844603227793396, 11.219306307030202, 3.7170891418664023, 1.5565206884665115, 0.8230736925856548]
    trigger: timer
    velocity_cutoff_hz: 10.0
