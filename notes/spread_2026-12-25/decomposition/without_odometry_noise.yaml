astrobee:
  actuator_gain:
  - 0.95
  - 1.05
  - 0.97
  - 1.05
  - 0.95
  - 1.03
  actuator_time_constant: 0.1
  com_offset:
  - 0.003
  - -0.002
  - 0.002
  command_delay: 1.0
  inertia_scale:
  - 1.05
  - 0.97
  - 1.03
  mass_scale: 1.02
  seed: 0
description: without_odometry_noise
name: without_odometry_noise
