# Astrobee: NASA's free-flying ISS robot, modelled as a fully actuated rigid body in SE(3).
name: astrobee
description: Free-flying rigid body with a body-wrench input u = (mu, f).
sources:
  mass: "A Brief Guide to Astrobee (NASA, Smith et al. 2016): 9.58 kg"
  inertia: "A Brief Guide to Astrobee: diag(0.153, 0.143, 0.162) kg m^2"
  limits: "Envelope of Astrobee planning work: |a| <= 0.1 m/s^2 (1.0 N / 9.58 kg), |alpha| <= 50 deg/s^2 (~0.15 N m)"
physical:
  mass: 9.58                   # kg
  inertia: [0.153, 0.143, 0.162]   # kg m^2
limits:                        # (mu [N m] x3, f [N] x3)
  lower: [-0.15, -0.15, -0.15, -1.0, -1.0, -1.0]
  upper: [0.15, 0.15, 0.15, 1.0, 1.0, 1.0]
action:
  center: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  scale: [0.15, 0.15, 0.15, 1.0, 1.0, 1.0]
dt: 0.05                       # s
substeps: 4
costs:
  c_r: 0.5
  a_r: 5.0
  c_R: 0.5                     # per rad
  c_xi: 0.2
  c_u: 0.05
rho:
  mean: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  std: [0.03, 0.03, 0.03, 0.3, 0.3, 0.3]
initial:
  reference_position: [1.0, 1.0, 1.0]
  full_rotation: true          # R_d uniform on SO(3): no preferred attitude in free fall
  yaw_range: 3.14159265
  tilt_std: 0.0
  reference_angular_velocity: 0.1
  reference_velocity: 0.1
  position_offset_std: 0.2
  attitude_offset_std: 0.2
  angular_velocity_offset_std: 0.05
  velocity_offset_std: 0.05
termination:
  max_position_error: 3.0
  max_velocity_error: 2.0
  max_angular_speed: 3.0
  penalty: 200.0
  episode_steps: 400           # 20 s
reference:
  position_amplitude: [1.0, 1.0, 1.0]
  frequency: [0.01, 0.04]
  angular_rate_amplitude: 0.2  # rad/s
robust:                        # robust training (docs/robust_training.md); not part of the profile hash
  randomisation:               # per episode, uniform [low, high]; names as the plant model (plants/)
    mass_scale: [0.9, 1.1]
    inertia_scale: [0.85, 1.15]        # per axis, independently
    actuator_gain: [0.9, 1.1]          # per wrench channel
    actuator_time_constant: [0.0, 0.15] # s
    command_delay: [0.0, 1.5]          # control periods (the realistic plant has 1 period and 0.1 s of lag)
    wind_force:                # N, world: isotropic (SE(3) rotates every direction)
      mean: [0.0, 0.0, 0.0]
      std: [0.05, 0.05, 0.05]
  variants:                    # changes to this section for one variant (robust.for_variant)
    se3_robust_ra:             # the small-authority residual: initial offsets 1.5x the profile's in training, so
      initial:                 # the large ones of the evaluation protocol are not the tail of what it saw
        position_offset_std: 0.3
  memory:
    integral_leak: 0.1         # 1/s
    integral_limit: 2.0        # m s
    previous_action: true
    action_history: 4          # the last 4 commands: with the delay, what is still pending (notes/delay_2026-12-22)
  envelope:
    max_speed: 0.4             # m/s
    max_angular_rate: 0.4      # rad/s
    frequency: [0.01, 0.06]    # Hz
  initial:
    reference_velocity: 0.3
    reference_angular_velocity: 0.25
