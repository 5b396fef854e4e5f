name: only_rotordrag
quadrotor:
  description: realistic quadrotor, only rotordrag
  rotor_drag:
  - 0.45
  - 0.45
  seed: 0
