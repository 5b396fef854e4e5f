astrobee:
  actuator_gain:
  - 0.95
  - 1.05
  - 0.97
  - 1.05
  - 0.95
  - 1.03
  seed: 0
description: only_actuator_gain
name: only_actuator_gain
