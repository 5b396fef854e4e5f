name: only_quaddrag
quadrotor:
  description: realistic quadrotor, only quaddrag
  quadratic_drag: 0.01
  seed: 0
