name: mass07
description: mass 0.7
quadrotor:
  mass_scale: 0.7
