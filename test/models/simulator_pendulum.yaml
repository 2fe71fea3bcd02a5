# Simulator params of the 1-joint test pendulum (test/models/pendulum.xml).
/**/simulator:
  ros__parameters:
    model_file: pendulum.xml
    rate_hz: 1000.0
    encoder_resolution_deg: 0.045
    initial_positions: [-1.0]
