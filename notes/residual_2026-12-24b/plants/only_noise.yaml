name: only_noise
quadrotor:
  description: realistic quadrotor, only noise
  odometry_noise:
    angular_velocity: 0.01
    attitude: 0.002
    position: 0.0005
    velocity: 0.005
  seed: 0
