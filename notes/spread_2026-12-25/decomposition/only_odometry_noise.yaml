astrobee:
  odometry_noise:
    angular_velocity: 0.002
    attitude: 0.002
    position: 0.002
    velocity: 0.002
  seed: 0
description: only_odometry_noise
name: only_odometry_noise
