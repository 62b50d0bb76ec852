"""PPO training of gait policies for the soft snake, the baselines they are
measured against, and the evaluation (``python -m training.train``,
``python -m training.baselines``, ``python -m training.evaluate``)."""
