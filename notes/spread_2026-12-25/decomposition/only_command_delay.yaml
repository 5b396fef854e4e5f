astrobee:
  command_delay: 1.0
  seed: 0
description: only_command_delay
name: only_command_delay
