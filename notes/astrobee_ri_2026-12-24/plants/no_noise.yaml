name: no_noise
astrobee:
  description: realistic astrobee without odometry noise
  mass_scale: 1.02
  inertia_scale: [1.05, 0.97, 1.03]
  com_offset: [0.003, -0.002, 0.002]
  actuator_time_constant: 0.1
  actuator_gain: [0.95, 1.05, 0.97, 1.05, 0.95, 1.03]
  command_delay: 1.0
  seed: 0
