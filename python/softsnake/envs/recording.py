"""Recording an episode as a GIF (Pillow) or an MP4 (imageio-ffmpeg), and the
open-loop square-wave valve gait of the paper as a default policy."""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from PIL import Image

from .._core import SquareWaveValves
from .rendering import caption

__all__ = ["SquareWaveGaitPolicy", "default_policy", "gif_timing", "record_episode"]


class SquareWaveGaitPolicy:
    """The paper's open-loop square-wave valve gait as a policy (obs -> action).

    The valves of each step are those of the core's gait,
    ``softsnake.SquareWaveValves(frequency).valves_at(t, N)`` (no bias, full
    duty), at ``t`` the middle of the current control period: segment j's right
    chamber is open while ``sin(2 pi f t - j 2 pi / N) > 0`` and its left chamber
    while it is ``< 0``. The policy counts its calls, so use a fresh one (or call
    :meth:`reset`) per episode.

    Args:
        n_links: number of links N.
        control_period: seconds per step.
        frequency: switching frequency, Hz (the paper's gait: 1/3 Hz).
    """

    def __init__(self, n_links: int, control_period: float, frequency: float = 1.0 / 3.0) -> None:
        if not (frequency > 0 and math.isfinite(frequency)):
            raise ValueError(f"frequency must be a finite number > 0, got {frequency}")
        self.n_links = int(n_links)
        self.control_period = float(control_period)
        self.frequency = float(frequency)
        self.steps = 0
        self._gait = SquareWaveValves(frequency=self.frequency)

    def reset(self) -> None:
        """Back to t = 0."""
        self.steps = 0

    def __call__(self, obs: Any = None) -> np.ndarray:
        """The valve states (uint8, 2 (N-1)) of the next control period."""
        t = (self.steps + 0.5) * self.control_period
        self.steps += 1
        return self._gait.valves_at(t, self.n_links).astype(np.uint8)


def default_policy(env: gym.Env) -> Callable[[Any], np.ndarray]:
    """The square-wave gait at 1/3 Hz in valve mode, zeros (the gait's nominal
    frequency, no bias, half duty) in gait mode."""
    base = env.unwrapped
    if base.action_mode == "valves":
        return SquareWaveGaitPolicy(base.batch.n_links, base.control_period)
    zeros = np.zeros(env.action_space.shape, np.float32)
    return lambda obs: zeros.copy()


def gif_timing(fps: float) -> tuple[int, int]:
    """``(stride, delay_ms)``: a GIF keeps every ``stride``-th frame and shows each
    for ``delay_ms``, so that it plays at ``fps`` source frames per second. GIF
    delays are whole hundredths of a second, and viewers slow delays under 20 ms
    down, so 40 fps (25 ms) becomes every second frame for 50 ms. When no
    stride up to 10 fits within 0.5 %, every frame is kept at the nearest delay."""
    delay = 1000.0 / fps
    for stride in range(1, 11):
        d = stride * delay
        if d >= 20.0 and abs(d - 10.0 * round(d / 10.0)) <= 0.005 * d:
            return stride, int(10 * round(d / 10.0))
    return 1, max(20, int(10 * round(delay / 10.0)))


def _write_gif(frames: list[np.ndarray], path: Path, fps: float) -> None:
    """``frames``: every ``gif_timing(fps)[0]``-th frame of the episode."""
    images = [Image.fromarray(f) for f in frames]
    delay = gif_timing(fps)[1]
    images[0].save(
        path,
        save_all=True,
        append_images=images[1:],
        duration=delay,
        loop=0,
        optimize=False,
    )


def _write_mp4(frames: list[np.ndarray], path: Path, fps: float) -> None:
    import imageio_ffmpeg  # noqa: PLC0415

    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, macro_block_size=1, quality=7)
    writer.send(None)
    try:
        for f in frames:
            writer.send(np.ascontiguousarray(f))
    finally:
        writer.close()


def record_episode(
    env_or_id: gym.Env | str,
    policy: Callable[[Any], Any] | None = None,
    path: str | os.PathLike[str] = "episode.gif",
    seed: int | None = 0,
    fps: float = 20,
    max_steps: int | None = None,
    label: str | None = None,
    **make_kwargs: Any,
) -> Path:
    """Runs one episode and writes it as an animation; returns the path written.

    Args:
        env_or_id: an environment id (``"SoftSnake-v0"``; made with
            ``render_mode="rgb_array"`` and ``make_kwargs``, closed afterwards) or a
            :class:`SoftSnakeEnv` (possibly wrapped) made with ``render_mode="rgb_array"``.
        policy: a callable obs -> action. Default: the paper's open-loop
            square-wave valve gait at 1/3 Hz (valve mode) or zeros (gait mode).
        path: ``*.gif`` (Pillow) or ``*.mp4`` (needs ``imageio-ffmpeg``; without
            it a GIF is written beside, with a warning).
        seed: the reset seed.
        fps: frames per second of the animation (20 at the default 0.05 s control
            period is real time). A GIF shows whole hundredths of a second per
            frame: it keeps every k-th frame where that makes ``fps`` exact
            (:func:`gif_timing`).
        max_steps: stop after this many steps (None: at the episode end).
        label: written at the top of every frame (say, the policy's name), with
            the speed-up over real time the animation plays at.

    The frames are the reset state and the state after every step (every k-th
    for a GIF, as above) but the one that ends the episode (the core has already
    reset that snake).
    """
    own = isinstance(env_or_id, str)
    if not own and make_kwargs:
        raise TypeError(f"make_kwargs {sorted(make_kwargs)} are only used with an environment id")
    env = gym.make(env_or_id, render_mode="rgb_array", **make_kwargs) if own else env_or_id
    if env.render_mode != "rgb_array":
        raise ValueError(f"record_episode needs an environment with render_mode='rgb_array', got {env.render_mode!r}")
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be a finite number > 0, got {fps}")
    path = Path(path)
    try:
        if policy is None:
            policy = default_policy(env)
        mp4 = path.suffix.lower() == ".mp4"
        stride = 1 if mp4 else gif_timing(fps)[0]  # frames a GIF drops are not drawn
        obs, _ = env.reset(seed=seed)
        frames = [env.render()]
        steps = 0
        while max_steps is None or steps < max_steps:
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            steps += 1
            if terminated or truncated:
                # the core resets a snake in the step that ends its episode, so the
                # final state cannot be drawn: the animation ends one frame earlier
                break
            if steps % stride == 0:
                frames.append(env.render())
        if label is not None:
            period = float(env.unwrapped.control_period)
            speed = fps * period if mp4 else stride * period / (gif_timing(fps)[1] / 1000.0)
            frames = [caption(f, [label, f"{speed:.3g}x real time"]) for f in frames]
    finally:
        if own:
            env.close()
    if path.suffix.lower() == ".mp4":
        try:
            _write_mp4(frames, path, fps)
            return path
        except ImportError:
            path = path.with_suffix(".gif")
            warnings.warn(f"imageio-ffmpeg is not installed: writing a GIF to {path} instead", stacklevel=2)
    _write_gif(frames, path, fps)
    return path
