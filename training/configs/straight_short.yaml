# The main job's short default training (scripts/main.sh): the straight task
# with the hyperparameters of straight.yaml but a constant learning rate, for
# 480k environment steps (60 rollouts, about a minute on 2 cores; the decaying
# rate of straight.yaml is too slow this short). straight.yaml (1e6 steps) is
# the config of the committed policy.
SoftSnake-v0:
  n_envs: 32
  n_timesteps: 480000
  policy: MlpPolicy
  n_steps: 250
  batch_size: 2000
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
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
  seed: 0
  checkpoint_freq: 100000
  eval_freq: 100000
  eval_episodes: 16
  eval_seconds: 40.0
  torch_threads: 1
  env_threads: 2
  env_spin_wait: true
