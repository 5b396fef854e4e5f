name: only_com
quadrotor:
  com_offset:
  - 0.002
  - -0.002
  - 0.0
  description: realistic quadrotor, only com
  seed: 0
