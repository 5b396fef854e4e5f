name: only_mass
quadrotor:
  description: realistic quadrotor, only mass
  inertia_scale:
  - 1.05
  - 1.05
  - 1.03
  mass_scale: 1.03
  seed: 0
