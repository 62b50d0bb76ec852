"""softsnake: a fast, accurate simulator of the pressure-operated soft robotic snake
of Luo, Agheli & Onal (Soft Robotics, 2014).

>>> import softsnake as ss
>>> model = ss.SnakeModel.paper_simulation()
>>> traj = ss.rollout(model, ss.Serpentine(), duration=3.0, dt=1e-3, solver="rk4", record_dt=0.1)
>>> traj.com.shape
(31, 2)
"""

from ._core import (
    Serpentine,
    SimulationError,
    SnakeModel,
    SquareWaveValves,
    Trajectory,
    __version__,
    body_outline,
    rollout,
)

__all__ = [
    "Serpentine",
    "SimulationError",
    "SnakeModel",
    "SquareWaveValves",
    "Trajectory",
    "__version__",
    "body_outline",
    "rollout",
]
