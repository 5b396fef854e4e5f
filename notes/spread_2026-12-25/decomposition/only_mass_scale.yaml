astrobee:
  mass_scale: 1.02
  seed: 0
description: only_mass_scale
name: only_mass_scale
