# PPO for the quadrotor tracking MDP; used unchanged for both quadrotor variants.
total_steps: 8000000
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
lr_final_fraction: 0.1
adam_eps: 1.0e-5
actor_hidden: [64, 64, 64]
critic_hidden: [64, 64, 64]
activation: tanh
init_log_std: -1.5
obs_clip: 10.0
reward_scale: 0.1
return_threshold: 50.0
normalize_observations: true
bootstrap_truncation: true
clip_value: false
