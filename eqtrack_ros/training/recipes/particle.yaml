# PPO for the particle tracking MDP; used unchanged for all four particle variants (the paper's
# controlled comparison).
#
# Deviations from the paper's public code (gamma 0.995, lr 3e-4, 4 minibatches x 5 epochs, 16-64 envs
# x 512 steps, 3x64 / 6x128 networks, 10 M - 1 B steps), chosen to get deployable policies from a few
# million steps on 2 CPU cores:
#   * 256 envs x 32 steps per update (8192 samples), 8 epochs x 8 minibatches of 1024: many more
#     gradient steps per sample;
#   * gamma 0.99 (a 2-5 s horizon is enough to track), lr 1e-3 decaying linearly to 0 (Astrobee and the
#     quadrotor: to 1e-4). The particle decayed to 1e-4 until 2026-12-25; to 0, the full reduction's
#     transient flies closer to its optimum (tr3xr3 seeds 0-3: 7.63 cm against 7.73; BENCHMARKS.md,
#     "2026-12-25 (night)");
#   * no value clipping (with returns of O(10-100) it stalled the critic), rewards x 0.1,
#     truncation bootstrapped from V(obs_final);
#   * raw observations (normalize_observations: false; 2026-12-25): the particle's are metres and m/s of
#     order 1 already, and with running mean/std normalisation the full reduction's transient stayed 1.13x
#     the optimal-control bound (tr3xr3 seeds 0-3: 8.15 cm normalised, 7.73 cm raw; BENCHMARKS.md,
#     "Particle: how low can the position RMS go?"). Astrobee and the quadrotor keep normalisation.
#   * 3x64 actor and critic for every system (the paper's 6x128 for rigid bodies is ~6x the compute
#     per step on CPU; bench/train_throughput.py times both).
# return_threshold: ~60 % of the converged full-reduction return (~335; a PD law scores ~340).
total_steps: 2000000
num_envs: 256
num_steps: 32
update_epochs: 8
num_minibatches: 8
gamma: 0.99
gae_lambda: 0.95
clip_eps: 0.2
ent_coef: 0.0
vf_coef: 0.5
max_grad_norm: 0.5
lr: 0.001
lr_final_fraction: 0.0
adam_eps: 1.0e-5
actor_hidden: [64, 64, 64]
critic_hidden: [64, 64, 64]
activation: tanh
init_log_std: -0.5
obs_clip: 10.0
reward_scale: 0.1
return_threshold: 200.0
normalize_observations: false
bootstrap_truncation: true
clip_value: false
