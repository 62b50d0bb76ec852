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
>>> envs = gym.make_vec("SoftSnake-v0", num_envs=64)  # the vector entry point, in Rust

Each id has an ``entry_point`` (:class:`SoftSnakeEnv`) and a
``vector_entry_point`` (:class:`SoftSnakeVectorEnv`, B snakes stepped in Rust).
Each id has a card, the page that documents it (action and observation
spaces, rewards, start state, episode end, arguments, version history):
``print(softsnake.envs.card("SoftSnake-v0"))``; the cards are the files
``envs/<preset>/card.md`` of the repository, compiled into the core.

The environments truncate themselves at the episode length (``episode_seconds``
of the scene, 30 s = 600 steps). Each id's ``max_episode_steps`` is that length,
so the TimeLimit that ``gym.make`` adds truncates at the same step as the
environment (both flags name one truncation), and ``gym.make_vec`` passes it to
the vector entry point, which truncates there too. Gymnasium's TimeLimit only
shortens: an ``episode_seconds`` beyond the registered length needs
``max_episode_steps`` raised with it (``gym.make(..., max_episode_steps=N)``).
The ids carry no ``reward_threshold``: the return is a sum of weighted terms
whose scale follows the scene keywords (weights, episode length, randomisation),
and no return marks a solved task; the training report measures policies by
drift and speed instead.

The vector entry point autoresets in the next step, as Gymnasium's vector
environments do by default (``autoreset_mode`` picks same-step or disabled).

:mod:`softsnake.envs.base` holds what the environments, the SB3 ``VecEnv`` and
the training scripts share (scenes, the scene keywords, stepping a batch).
"""

from __future__ import annotations

import gymnasium as gym

from .._core import BatchEnv, env_card, scene_preset
from .base import available_presets, observation_structure
from .recording import SquareWaveGaitPolicy, default_policy, record_episode
from .soft_snake import SoftSnakeEnv, SoftSnakeVectorEnv

__all__ = [
    "ENV_IDS",
    "SoftSnakeEnv",
    "SoftSnakeVectorEnv",
    "SquareWaveGaitPolicy",
    "available_presets",
    "card",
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


def card(env_id_or_preset: str) -> str:
    """The card of an environment: the Markdown page that documents it (its
    action and observation spaces entry by entry, reward terms, start state and
    randomisation, episode end, constructor arguments and version history).

    ``env_id_or_preset`` is a registered id (a key of :data:`ENV_IDS`, e.g.
    ``"SoftSnakeGait-v0"``) or a scene preset (``"straight_gait"``); anything
    else raises ``ValueError`` listing both.
    """
    if not isinstance(env_id_or_preset, str):
        raise TypeError(f"env_id_or_preset must be a str, got {type(env_id_or_preset).__name__}")
    preset = ENV_IDS.get(env_id_or_preset, env_id_or_preset)
    if preset not in available_presets():
        raise ValueError(
            f"no card for {env_id_or_preset!r}: an id among {list(ENV_IDS)} or a preset among {available_presets()}"
        )
    return env_card(preset)


def register_envs() -> None:
    """Registers the ids of :data:`ENV_IDS` with Gymnasium (once; idempotent),
    each with its scene's episode length as ``max_episode_steps``."""
    for env_id, preset in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        batch = BatchEnv(1, scene=scene_preset(preset), num_threads=1)
        gym.register(
            id=env_id,
            entry_point="softsnake.envs.soft_snake:SoftSnakeEnv",
            vector_entry_point="softsnake.envs.soft_snake:SoftSnakeVectorEnv",
            kwargs={"scene": preset},
            max_episode_steps=batch.episode_steps,
            reward_threshold=None,
            nondeterministic=False,
        )
        batch.close()


register_envs()
