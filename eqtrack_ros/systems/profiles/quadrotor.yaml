# Quadrotor: the AscTec Hummingbird of Mellinger & Kumar (2011), which the paper cites.
name: quadrotor
description: Quadrotor with four rotor-thrust inputs; gravity leaves an SE(2) x R symmetry.
sources:
  mass: "Mellinger & Kumar 2011 (AscTec Hummingbird): 0.5 kg"
  inertia: "Mellinger & Kumar 2011: diag(3.65e-3, 3.68e-3, 7.03e-3) kg m^2"
  arm_length: "Mellinger & Kumar 2011: 0.17 m"
  yaw_moment_coefficient: "k_m / k_f = 1.36e-7 / 5.57e-6 = 0.0244 m (Mellinger & Kumar 2011)"
  limits: "0 <= u_i <= 3.0 N per rotor"
physical:
  mass: 0.5
  inertia: [0.00365, 0.00368, 0.00703]
  arm_length: 0.17
  yaw_moment_coefficient: 0.0244
  gravity: 9.81
rotors:                        # geometry (docs/rotor_geometry.md); the mixer and its inverse are derived from it
  # The paper's + layout at arm_length: rotor i at positions[i] (body frame, m; thrust along body +z),
  # spin[i] = +1 counter-clockwise / -1 clockwise seen from above; drag torque -spin[i] c u_i about body z.
  # mu = (l (u1 - u3), l (u2 - u4), c (u1 - u2 + u3 - u4)). This section may be left out (the same layout);
  # the profile hash leaves it out when it is this layout, so the shipped policies keep their hash.
  positions: [[0.0, 0.17, 0.0], [-0.17, 0.0, 0.0], [0.0, -0.17, 0.0], [0.17, 0.0, 0.0]]
  spin: [-1, 1, -1, 1]
limits:                        # rotor thrusts, N
  lower: [0.0, 0.0, 0.0, 0.0]
  upper: [3.0, 3.0, 3.0, 3.0]
action:                        # a = 0 is hover (m g / 4 = 1.22625 N); a = 1 is full thrust
  center: [1.22625, 1.22625, 1.22625, 1.22625]
  scale: [1.77375, 1.77375, 1.77375, 1.77375]
dt: 0.02                       # s
substeps: 4
costs:
  c_r: 5.0                     # 1/m; 0.5 (as particle/Astrobee) left the cost nearly flat beyond the tanh's ~0.4 m
  a_r: 5.0
  c_R: 0.3
  c_xi: 0.05                   # 0.1 before: it charged the fast recovery from the initial offset
  c_u: 0.05
rho:                           # hover (m g) plus wrench noise, through the inverse mixer (QuadrotorRho)
  # Roll/pitch torque noise integrates twice into tilt and then into falling, so it is kept tiny;
  # collective thrust and yaw torque (harmless to the reference) are broad enough to cover the thrust
  # changes and yaw rates of the planned evaluation references (~0.2 N, ~0.5 rad/s).
  thrust_std: 0.1              # N
  torque_std: [0.0003, 0.0003, 0.003]   # N m
initial:
  reference_position: [2.0, 2.0, 1.0]
  full_rotation: false
  yaw_range: 3.14159265        # any heading
  tilt_std: 0.08               # rad (planned references tilt up to ~0.08 rad; see rho)
  reference_angular_velocity: 0.02   # rad/s, roll/pitch rates (an initial spin never stops)
  reference_velocity: 1.5      # m/s (planned references reach 2 pi 0.1 Hz x 2 m = 1.26 m/s)
  position_offset_std: 0.3
  attitude_offset_std: 0.1
  angular_velocity_offset_std: 0.1
  velocity_offset_std: 0.2
  reference_yaw_rate: 0.6      # rad/s (planned references yaw at up to 0.49 rad/s)
termination:
  max_position_error: 4.0
  max_velocity_error: 10.0
  max_angular_speed: 15.0
  penalty: 200.0
  episode_steps: 250           # 5 s (longer, the open-loop reference itself drifts out of bounds)
reference:
  position_amplitude: [2.0, 2.0, 1.0]
  frequency: [0.02, 0.1]
  yaw_amplitude: 0.785         # rad
robust:                        # robust training (docs/robust_training.md); not part of the profile hash
  randomisation:               # per episode, uniform [low, high]; names as the plant model (plants/)
    mass_scale: [0.9, 1.1]
    inertia_scale: [0.85, 1.15]        # per axis, independently
    actuator_gain: [0.93, 1.07]        # per rotor
    actuator_time_constant: [0.0, 0.04] # s
    rotor_drag: [0.0, 0.6]             # 1/s at hover thrust, both body axes (published 0.4-0.55: plants' realistic)
    wind_force:                # N, world: SE(2) x R rotates about e3 only: zero mean, equal x/y std
      mean: [0.0, 0.0, 0.0]    # std 0.5 N = 1 m/s^2 on 0.5 kg (was 0.15: the policy diverged in the
      std: [0.5, 0.5, 0.15]    # constant-wind sweep beyond 1-2 m/s^2, the geometric controller not at 4)
  memory:
    integral_leak: 0.2         # 1/s
    integral_limit: 1.0        # m s
    previous_action: true
  envelope:                    # heading rates up to 2 rad/s (issue 15 §3); 0.15 Hz x 2 m Lissajous: 1.9 m/s
    max_speed: 2.0             # m/s
    max_angular_rate: 2.2      # rad/s
    frequency: [0.02, 0.15]    # Hz
  rho:
    thrust_std: 0.1
    torque_std: [0.0003, 0.0003, 0.006]  # N m: twice the yaw-torque noise (yaw rates drift further)
  initial:
    reference_yaw_rate: 2.2    # rad/s (nominal 0.6)
    reference_velocity: 2.0    # m/s (nominal 1.5)
  variants:                    # changes to this section for one variant (robust.for_variant)
    se2xr_robust_rm: &delayed  # the residual: trained with the realistic plant's kind of command delay (without
      randomisation:           # it, a motor lag + one period of delay held an attitude limit cycle; 2026-12-24)
        command_delay: [0.0, 1.5]      # control periods (the realistic plant: 1 period, 25 ms of motor lag)
      memory:
        action_history: 4      # the last 4 commands: with the delay, what is still pending (as Astrobee's)
    se2xr_robust_ri: *delayed  # the same for the residual whose integral acts at zero error
    se2xr_robust_ra: *delayed  # and for the trials with a quarter, half, three quarters of the range
    se2xr_robust_rh: *delayed
    se2xr_robust_r3q: *delayed
