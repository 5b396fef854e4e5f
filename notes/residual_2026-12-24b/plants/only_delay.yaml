name: only_delay
quadrotor:
  command_delay: 1.0
  description: realistic quadrotor, only delay
  seed: 0
