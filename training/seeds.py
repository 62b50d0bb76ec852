"""The seed ranges of training, tuning, validation and evaluation, and their checks.

Seed ranges (a batch seeded with ``s`` draws snake ``i`` from the random stream
``s + i``; an episode's randomised snake is drawn from its stream at the reset):

=====================  =====================  ===========================================
range                  what                   who
=====================  =====================  ===========================================
``[0, 9000)``          training streams       ``train.py`` (``seed + i`` for ``i < n_envs``,
                                              one block of ``n_envs`` per resume)
``[9000, 9500)``       baseline tuning        ``baselines.py`` (heading controller search)
``[9500, 10000)``      validation             ``train.py`` (the learning curve's drift and speed)
``>= 10000``           held-out evaluation    ``evaluate.py`` (default 12345 ... 12394)
=====================  =====================  ===========================================

No stream is shared between two ranges, so the evaluation snakes are never seen
in training, tuning or validation. ``evaluate.py`` refuses seeds below 10000.
"""

from __future__ import annotations

__all__ = [
    "DEFAULT_EVAL_SEED",
    "HELD_OUT_MIN",
    "TRAIN_SEEDS",
    "TUNING_SEEDS",
    "VALIDATION_SEEDS",
    "check_held_out",
    "check_training_seeds",
]

TRAIN_SEEDS = (0, 9000)
TUNING_SEEDS = (9000, 9500)
VALIDATION_SEEDS = (9500, 10000)
HELD_OUT_MIN = 10_000
DEFAULT_EVAL_SEED = 12345


def check_training_seeds(seed: int, n_envs: int, blocks: int = 1) -> None:
    """Training streams must stay in :data:`TRAIN_SEEDS`."""
    lo, hi = TRAIN_SEEDS
    if seed < lo or seed + n_envs * blocks > hi:
        raise ValueError(
            f"training streams seed .. seed + n_envs * blocks = {seed} .. {seed + n_envs * blocks} "
            f"must lie in [{lo}, {hi}) (the held-out evaluation seeds start at {HELD_OUT_MIN})"
        )


def check_held_out(seed: int, episodes: int) -> None:
    if seed < HELD_OUT_MIN:
        raise ValueError(
            f"evaluation seeds {seed} .. {seed + episodes - 1} overlap the training/tuning/validation "
            f"range [0, {HELD_OUT_MIN}); use --seed >= {HELD_OUT_MIN}"
        )
