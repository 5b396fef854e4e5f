name: only_lagdelay
quadrotor:
  actuator_time_constant: 0.025
  command_delay: 1.0
  description: realistic quadrotor, only lagdelay
  seed: 0
