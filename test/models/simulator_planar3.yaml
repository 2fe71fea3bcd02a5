# Simulator params of the 3-joint planar test arm (test/models/planar3.xml).
/**/simulator:
  ros__parameters:
    model_file: planar3.xml
    rate_hz: 1000.0
    encoder_resolution_deg: 0.045
    initial_positions: [0.2, -0.3, 0.1]
