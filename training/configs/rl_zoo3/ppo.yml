# rl-baselines3-zoo hyperparameters (the format of the zoo's hyperparams/ppo.yml)
# for softsnake's valve-action ids: the PPO settings of training/configs/straight.yaml,
# goal.yaml and speed.yaml without the keys that only training.train reads (seed,
# checkpoints, validation, threads). tests/python/test_clients.py holds them equal.
#
#   python -m rl_zoo3.train --algo ppo --env SoftSnake-v0 --gym-packages softsnake \
#       --conf-file training/configs/rl_zoo3/ppo.yml --seed 0 --num-threads 1 -f logs
#   python -m rl_zoo3.enjoy --algo ppo --env SoftSnake-v0 --gym-packages softsnake \
#       -f logs --exp-id 1 --no-render -n 1000
#
# The zoo steps each snake in its own Gymnasium environment (DummyVecEnv);
# training.train steps all 32 in one Rust batch (softsnake.sb3.SoftSnakeVecEnv).
SoftSnake-v0:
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
    lateral_weight: 0.5
    heading_weight: 0.5
    switch_weight: 0.002
    overrides: {clock_frequency: 0.675}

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

SoftSnakeSpeed-v0:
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
    switch_weight: 0.002
    overrides: {clock_frequency: 0.675}
