# PPO for SoftSnake-v0 (the straight task: hold the start heading on randomised
# snakes that circle under the open-loop gait), valve actions (MultiBinary(8)).
# The training budget: 1e6 environment steps (32 x 250 x 125 rollouts) and
# 20 minutes on 2 cores; this config takes about 2 minutes there. The committed
# policy (training/policies/straight/) is this config with seed 0.
# Tried (docs/training.md): heading/lateral weights 5/2 never learned to move
# in 1e6 steps, 0.5/5 learned to spin in place; 2/2 held the heading as well but switched
# valves more and froze on one held-out snake with another seed; gamma 0.995
# and a linearly decaying learning rate gave the lowest drift on two seeds.
# Style of rl-baselines3-zoo (hyperparams/ppo.yml); the keys after env_kwargs are
# softsnake's own (see training/train.py).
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
    # the scene's default weights (straight.toml: 30 s episodes, 3.75 psi,
    # randomised snakes)
    progress_weight: 1.0
    lateral_weight: 0.5
    heading_weight: 0.5
    switch_weight: 0.002
    # the gait clock of the observation ticks at the best open-loop frequency
    # at 3.75 psi (training/baselines.json), so that the square-wave gait is a
    # simple function of the clock
    overrides: {clock_frequency: 0.675}
  seed: 0
  checkpoint_freq: 200000
  eval_freq: 100000
  eval_episodes: 16
  eval_seconds: 40.0
  torch_threads: 1
  env_threads: 2
  env_spin_wait: true
