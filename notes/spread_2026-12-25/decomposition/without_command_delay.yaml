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
  inertia_scale:
  - 1.05
  - 0.97
  - 1.03
  mass_scale: 1.02
  odometry_noise:
    angular_velocity: 0.002
    attitude: 0.002
    position: 0.002
    velocity: 0.002
  seed: 0
description: without_command_delay
name: without_command_delay
