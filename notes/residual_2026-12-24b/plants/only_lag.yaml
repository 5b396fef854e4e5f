name: only_lag
quadrotor:
  actuator_time_constant: 0.025
  description: realistic quadrotor, only lag
  seed: 0
