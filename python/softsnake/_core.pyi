"""Type stubs of the compiled module softsnake._core (the pyo3 layer)."""

from collections.abc import Sequence
from typing import Any, Literal, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = [
    "SnakeModel",
    "Serpentine",
    "SquareWaveValves",
    "Trajectory",
    "ValveSchedule",
    "BatchEnv",
    "rollout",
    "rollout_many",
    "periodic_many",
    "body_outline",
    "rollout_models",
    "segment_curvatures",
    "InternalError",
    "_panic",
    "SimulationError",
    "__version__",
    "scene_presets",
    "scene_preset",
    "env_card",
]

_PerSegment = float | Sequence[float] | npt.NDArray[np.float64] | None

class SimulationError(RuntimeError):
    """The simulation failed numerically (a non-finite state or a step-size underflow)."""

class InternalError(RuntimeError):
    """A bug in softsnake: the core panicked. The message says where; please report it."""

def _panic(message: str, on_thread: bool = False) -> None:
    """Test hook: panics with `message` (in the core's own thread when
    `on_thread`), as a bug would; the call raises `InternalError`."""

@final
class SnakeModel:
    """The parameters of one snake (immutable; `replace` returns a changed copy)."""

    def __new__(cls, **kwargs: Any) -> SnakeModel: ...
    @staticmethod
    def paper_simulation() -> SnakeModel: ...
    @staticmethod
    def paper_robot() -> SnakeModel: ...
    @staticmethod
    def paper_robot_compliant() -> SnakeModel: ...
    def replace(self, **kwargs: Any) -> SnakeModel: ...
    @staticmethod
    def from_toml(s: str) -> SnakeModel: ...
    def to_toml(self) -> str: ...
    @staticmethod
    def from_json(s: str) -> SnakeModel: ...
    def to_json(self) -> str: ...
    def to_dict(self) -> dict[str, Any]: ...
    @property
    def n_links(self) -> int: ...
    @property
    def l1(self) -> float: ...
    @property
    def l2(self) -> float: ...
    @property
    def mass(self) -> float: ...
    @property
    def inertia(self) -> float: ...
    @property
    def gravity(self) -> float: ...
    @property
    def mu_t(self) -> float: ...
    @property
    def mu_n(self) -> float: ...
    @property
    def friction(self) -> Literal["tanh", "coulomb"]: ...
    @property
    def friction_eps(self) -> float: ...
    @property
    def actuator(self) -> Literal["kinematic", "compliant"]: ...
    @property
    def bending_stiffness(self) -> float: ...
    @property
    def body_length(self) -> float: ...
    def __eq__(self, value: object, /) -> bool: ...

@final
class Serpentine:
    """The prescribed-curvature serpentine gait (paper Eq. 21)."""

    def __new__(
        cls,
        amplitude: float = 21.0,
        omega: float = ...,
        *,
        delta: float | None = None,
        bias: _PerSegment = None,
        amplitude_scale: _PerSegment = None,
        phase: _PerSegment = None,
    ) -> Serpentine: ...
    @property
    def amplitude(self) -> float: ...
    @property
    def omega(self) -> float: ...
    @property
    def delta(self) -> float | None: ...
    @property
    def bias(self) -> float | list[float] | None: ...
    @property
    def amplitude_scale(self) -> float | list[float] | None: ...
    @property
    def phase(self) -> float | list[float] | None: ...

@final
class SquareWaveValves:
    """The square-wave valve gait (frequency in Hz, pressure in psi; per-segment phase, bias and duty)."""

    def __new__(
        cls,
        frequency: float = ...,
        pressure: float = 3.75,
        *,
        delta: float | None = None,
        phase: _PerSegment = None,
        bias: _PerSegment = None,
        duty: _PerSegment = None,
    ) -> SquareWaveValves: ...
    def valves_at(self, t: float, n_links: int) -> npt.NDArray[np.float64]: ...
    @property
    def frequency(self) -> float: ...
    @property
    def pressure(self) -> float: ...
    @property
    def delta(self) -> float | None: ...
    @property
    def phase(self) -> float | list[float] | None: ...
    @property
    def bias(self) -> float | list[float] | None: ...
    @property
    def duty(self) -> float | list[float] | None: ...

@final
class ValveSchedule:
    """A known valve schedule: row k (2 (N-1) valve states, 0/1) at pressure[k] psi from times[k] s."""

    def __new__(
        cls,
        times: Sequence[float] | npt.NDArray[np.float64],
        valves: Sequence[Sequence[float]] | npt.NDArray[np.float64],
        pressure: float | Sequence[float] | npt.NDArray[np.float64] | None = None,
    ) -> ValveSchedule: ...
    @property
    def times(self) -> npt.NDArray[np.float64]: ...
    @property
    def valves(self) -> npt.NDArray[np.float64]: ...
    @property
    def pressure(self) -> npt.NDArray[np.float64]: ...
    def __len__(self) -> int: ...

@final
class Trajectory:
    """A recorded rollout: numpy arrays of T records."""

    t: npt.NDArray[np.float64]
    com: npt.NDArray[np.float64]
    com_vel: npt.NDArray[np.float64]
    heading: npt.NDArray[np.float64]
    heading_rate: npt.NDArray[np.float64]
    theta: npt.NDArray[np.float64]
    kappa: npt.NDArray[np.float64]
    links: npt.NDArray[np.float64]
    kinetic_energy: npt.NDArray[np.float64]
    angular_momentum: npt.NDArray[np.float64]
    steps: int
    rhs_evals: int
    def __len__(self) -> int: ...

def rollout(
    model: SnakeModel,
    gait: Serpentine | SquareWaveValves | ValveSchedule,
    duration: float,
    dt: float = 1e-3,
    solver: Literal["euler", "rk4", "dopri5", "implicit"] = "implicit",
    record_dt: float | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
) -> Trajectory: ...

def body_outline(
    model: SnakeModel,
    theta: npt.ArrayLike,
    links: npt.ArrayLike,
    kappa: npt.ArrayLike,
    samples: int = 12,
) -> npt.NDArray[np.float64]: ...

@final
class BatchEnv:
    """B snakes stepped together in Rust (the core of `softsnake.envs` and `softsnake.sb3`).

    `scene` is a TOML document (None: the default scene); `overrides` maps dotted
    scene keys to values (`{"task.kind": "goal"}`). Environment i draws from the
    random stream `seed + i`; results are bit-identical for any thread count and
    any split of the batch. Threads may share a batch: calls take turns (the GIL
    released while a call waits and while the core steps) and each returns its
    own arrays. Bad scenes, seeds and actions raise ValueError/TypeError naming
    the argument or the entry. `autoreset_mode` is one of Gymnasium's
    `AutoresetMode` values ("SameStep", the default, "NextStep", "Disabled");
    `max_episode_steps` adds Gymnasium's TimeLimit (None: none).
    """

    def __new__(
        cls,
        num_envs: int,
        seed: int | None = None,
        scene: str | None = None,
        num_threads: int | None = None,
        overrides: dict[str, bool | int | float | str | Sequence[Any]] | None = None,
        autoreset_mode: Literal["SameStep", "NextStep", "Disabled"] | None = None,
        max_episode_steps: int | None = None,
    ) -> BatchEnv: ...
    @property
    def autoreset_mode(self) -> Literal["SameStep", "NextStep", "Disabled"]: ...
    @property
    def max_episode_steps(self) -> int | None: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def action_mode(self) -> Literal["valves", "gait"]: ...
    @property
    def task(self) -> Literal["straight", "goal", "speed"]: ...
    @property
    def n_links(self) -> int: ...
    @property
    def obs_names(self) -> list[str]: ...
    @property
    def obs_slices(self) -> list[tuple[str, int, int]]: ...
    @property
    def goal_radius(self) -> float: ...
    @staticmethod
    def obs_groups() -> list[str]: ...
    @staticmethod
    def reward_terms() -> list[str]: ...
    @property
    def episode_steps(self) -> int: ...
    @property
    def control_period(self) -> float: ...
    @property
    def body_length(self) -> float: ...
    @property
    def failures(self) -> int: ...
    @property
    def scene_toml(self) -> str: ...
    @property
    def seed(self) -> int: ...
    @property
    def num_threads(self) -> int | None: ...
    @property
    def threads(self) -> int: ...
    @property
    def arena_radius(self) -> float | None: ...
    @property
    def closed(self) -> bool: ...
    def reset(
        self, seed: int | Sequence[int | None] | None = None, mask: Sequence[bool] | npt.NDArray[np.bool_] | None = None
    ) -> npt.NDArray[np.float32]:
        """Resets the environments of `mask` (None: all); returns the observations (B x obs_dim).
        `seed`: None (streams go on), an int (environment i reseeds from seed + i) or one per environment."""
    def reset_one(self, index: int, seed: int | None = None) -> npt.NDArray[np.float32]:
        """Resets environment `index`; returns its observation. With `seed`, it reseeds from `seed`."""
    def step(
        self, actions: npt.ArrayLike, single: bool = False
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
    ]:
        """One control period for every environment (same-step autoreset); actions B x A
        (valves 0/1, gait [-1, 1]). Returns new arrays (obs, reward, terminated, truncated,
        final_obs, terms, failure)."""
    def step_sb3(
        self, actions: npt.ArrayLike, info_terms: bool = True
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
        list[dict[str, Any]],
        npt.NDArray[np.float32],
    ]:
        """One SB3 VecEnv step; returns (obs, rewards, dones, infos, terms): new arrays and one
        dict per environment (reward_terms unless info_terms is False, numerical_failure,
        TimeLimit.truncated, terminal_observation where it ended)."""
    @property
    def core_seconds(self) -> float:
        """Wall time spent in the Rust core's step so far, s."""
    @property
    def spin_wait(self) -> bool:
        """Helper threads spin for 2 ms after each step instead of sleeping (False with one thread)."""
    @spin_wait.setter
    def spin_wait(self, on: bool) -> None: ...
    def close(self) -> None:
        """Stops the helper threads; later calls that need the batch raise RuntimeError."""
    def render_state(self, index: int) -> dict[str, Any]:
        """t, l1, theta, links (N x 2), kappa, com, heading, origin, target_heading, goal, valves."""
    def final_render_state(self, index: int) -> dict[str, Any] | None:
        """The final state of the episode env `index` ended in the latest step, else None."""
    def env_model_toml(self, index: int) -> str:
        """The (randomised) model of environment `index` in its current episode, as TOML."""
    def _poison(self, index: int) -> None:
        """Test hook: the next step of environment `index` fails numerically."""

def scene_presets() -> list[str]:
    """The names of the scene presets (the registered environments' scenes)."""

def scene_preset(name: str) -> str:
    """The TOML text of scene preset `name`."""

def env_card(name: str) -> str:
    """The card of scene preset `name`: the Markdown page documenting its
    environment (actions, observations, rewards, start state, episode end,
    arguments, version history)."""

def rollout_many(
    model: SnakeModel,
    gaits: Sequence[Serpentine | SquareWaveValves | ValveSchedule],
    duration: float,
    dt: float = 1e-3,
    solver: Literal["euler", "rk4", "dopri5", "implicit"] = "implicit",
    record_dt: float | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    num_threads: int | None = None,
) -> list[Trajectory]: ...

def periodic_many(
    model: SnakeModel,
    gaits: Sequence[Serpentine | SquareWaveValves],
    dt: float = 5e-3,
    solver: Literal["euler", "rk4", "dopri5", "implicit"] = "implicit",
    tol: float = 1e-7,
    max_duration: float = 60.0,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    num_threads: int | None = None,
) -> dict[str, npt.NDArray[Any]]:
    """Periodic steady state of each gait: speed (m/s), period, displacement (B x 2),
    displacement_body, rotation, duration, converged, residual, steps."""

def rollout_models(
    models: Sequence[SnakeModel],
    gait: Serpentine | SquareWaveValves | ValveSchedule,
    duration: float,
    dt: float = 1e-3,
    solver: Literal["euler", "rk4", "dopri5", "implicit"] = "implicit",
    record_dt: float | None = None,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    num_threads: int | None = None,
    errors: Literal["raise", "none"] = "raise",
) -> list[Trajectory | None]:
    """One gait, many models (same n_links), in parallel, bit-identical to one at a time;
    errors="none" puts None where a rollout failed numerically."""

def segment_curvatures(markers: npt.NDArray[np.float64], l: float) -> npt.NDArray[np.float64]:
    """Algorithm 1 per frame: markers (T, 2N, 2) or (2N, 2), head link first, head-side marker
    first; returns (T, N-1) or (N-1,) curvatures, 1/m."""
