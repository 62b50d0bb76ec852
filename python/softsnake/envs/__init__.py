"""Gymnasium environments of the soft robotic snake.

Importing ``softsnake`` registers four ids:

=====================  =================  ======================================
id                     scene preset       what
=====================  =================  ======================================
``SoftSnake-v0``       ``straight``       hold the start heading (valve actions)
``SoftSnakeGoal-v0``   ``goal``           reach random goals (valve actions)
``SoftSnakeSpeed-v0``  ``speed``          move forward fast (valve actions)
``SoftSnakeGait-v0``   ``straight_gait``  hold the heading by modulating a gait
=====================  =================  ======================================

>>> import gymnasium as gym
>>> import softsnake
>>> env = gym.make("SoftSnake-v0", episode_seconds=5.0)
>>> envs = gym.make_vec("SoftSnake-v0", num_envs=64, vectorization_mode="vector_entry_point")

Each id has an ``entry_point`` (:class:`SoftSnakeEnv`) and a
``vector_entry_point`` (:class:`SoftSnakeVectorEnv`, B snakes stepped in Rust).
The environments truncate themselves at the episode length, so the ids carry no
``max_episode_steps`` (no TimeLimit wrapper); ``env.unwrapped.episode_steps``
tells the length.

:mod:`softsnake.envs.base` holds what the environments, the SB3 ``VecEnv`` and
the training scripts share (scenes, the scene keywords, stepping a batch).
"""

from __future__ import annotations

import gymnasium as gym

from .base import available_presets, observation_structure
from .recording import SquareWaveGaitPolicy, default_policy, record_episode
from .soft_snake import SoftSnakeEnv, SoftSnakeVectorEnv

__all__ = [
    "ENV_IDS",
    "SoftSnakeEnv",
    "SoftSnakeVectorEnv",
    "SquareWaveGaitPolicy",
    "available_presets",
    "default_policy",
    "observation_structure",
    "record_episode",
    "register_envs",
]

#: The registered environment ids and their scene presets.
ENV_IDS: dict[str, str] = {
    "SoftSnake-v0": "straight",
    "SoftSnakeGoal-v0": "goal",
    "SoftSnakeSpeed-v0": "speed",
    "SoftSnakeGait-v0": "straight_gait",
}


def register_envs() -> None:
    """Registers the ids of :data:`ENV_IDS` with Gymnasium (once; idempotent)."""
    for env_id, preset in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point="softsnake.envs.soft_snake:SoftSnakeEnv",
            vector_entry_point="softsnake.envs.soft_snake:SoftSnakeVectorEnv",
            kwargs={"scene": preset},
            max_episode_steps=None,
            nondeterministic=False,
        )


register_envs()
