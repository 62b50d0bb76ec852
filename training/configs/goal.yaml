# PPO for SoftSnakeGoal-v0: reach random goals 3-8 body lengths away, up to
# 1 rad off the start heading (valve actions). Same hyperparameters as
# straight.yaml; the goal bonus (10) and the progress towards the goal drive it.
SoftSnakeGoal-v0:
  n_envs: 32
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  n_steps: 250
  batch_size: 2000
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: lin_3e-4
  ent_coef: 0.0
  vf_coef: 0.5
  clip_range: 0.2
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)"
  normalize: true
  env_kwargs:
    progress_weight: 1.0
    lateral_weight: 0.0
    heading_weight: 0.5
    switch_weight: 0.002
    goal_bonus: 10.0
    overrides: {clock_frequency: 0.675}
  seed: 0
  checkpoint_freq: 200000
  eval_freq: 100000
  eval_episodes: 16
  eval_seconds: 60.0
  torch_threads: 1
  env_threads: 2
  env_spin_wait: true
