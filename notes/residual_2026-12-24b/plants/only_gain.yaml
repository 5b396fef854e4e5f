name: only_gain
quadrotor:
  actuator_gain:
  - 1.03
  - 0.97
  - 1.02
  - 0.98
  description: realistic quadrotor, only gain
  seed: 0
