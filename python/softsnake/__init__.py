"""softsnake: a fast, accurate simulator of the pressure-operated soft robotic snake
of Luo, Agheli & Onal (Soft Robotics, 2014).

>>> import softsnake as ss
>>> model = ss.SnakeModel.paper_simulation()
>>> traj = ss.rollout(model, ss.Serpentine(), duration=3.0, dt=1e-3, solver="implicit", record_dt=0.1)
>>> traj.com.shape
(31, 2)

Reinforcement learning: ``import softsnake`` registers the Gymnasium ids
``SoftSnake-v0``, ``SoftSnakeGoal-v0``, ``SoftSnakeSpeed-v0`` and ``SoftSnakeGait-v0``
(see :mod:`softsnake.envs`); :mod:`softsnake.sb3` has a native Stable-Baselines3
``VecEnv`` (needs the rl extra, ``pip install '.[rl]'``). :mod:`softsnake.tools` reads
marker recordings, measures them as the paper does and fits a model to them
(needs the tools extra, ``pip install '.[tools]'``; :mod:`softsnake.extras` lists the extras).
"""

from . import envs  # registers the Gymnasium ids SoftSnake-v0, ...
from ._core import (
    InternalError,
    Serpentine,
    SimulationError,
    SnakeModel,
    SquareWaveValves,
    Trajectory,
    ValveSchedule,
    __version__,
    body_outline,
    periodic_many,
    rollout,
    rollout_many,
    rollout_models,
    segment_curvatures,
)

__all__ = [
    "InternalError",
    "Serpentine",
    "SimulationError",
    "SnakeModel",
    "SquareWaveValves",
    "Trajectory",
    "ValveSchedule",
    "__version__",
    "body_outline",
    "envs",
    "periodic_many",
    "rollout",
    "rollout_many",
    "rollout_models",
    "segment_curvatures",
]
