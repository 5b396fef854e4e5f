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
  mass_scale: 1.02
  odometry_noise:
    angular_velocity: 0.002
    attitude: 0.002
    position: 0.002
    velocity: 0.002
  seed: 0
description: without_inertia_scale
name: without_inertia_scale
