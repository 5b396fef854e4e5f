astrobee:
  actuator_time_constant: 0.1
  seed: 0
description: only_actuator_time_constant
name: only_actuator_time_constant
