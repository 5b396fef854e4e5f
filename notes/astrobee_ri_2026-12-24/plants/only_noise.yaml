name: only_noise
astrobee:
  description: realistic astrobee, only odometry noise
  odometry_noise: {position: 0.002, velocity: 0.002, attitude: 0.002, angular_velocity: 0.002}
  seed: 0
