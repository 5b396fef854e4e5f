astrobee:
  inertia_scale:
  - 1.05
  - 0.97
  - 1.03
  seed: 0
description: only_inertia_scale
name: only_inertia_scale
