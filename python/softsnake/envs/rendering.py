"""Top-down drawing of one snake with Pillow (no matplotlib in the step loop).

The body's centre line comes from :func:`softsnake.body_outline` (links
straight, soft segments as arcs: the paper's Algorithm 2) and is drawn as a
thick line with the head marked; behind it the CoM trail, the task's target
line (straight task) or goal (goal task) and a metric grid. The camera follows
the CoM.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from .._core import SnakeModel, body_outline
from ..extras import require

__all__ = ["BODY_COLOUR", "HEAD_COLOUR", "HumanWindow", "SnakeRenderer", "caption"]

_BACKGROUND = (246, 244, 238)
_GRID = (222, 219, 210)
_GRID_AXIS = (200, 196, 185)
_TRAIL = (90, 140, 210)
_TARGET = (60, 160, 90)
_GOAL = (220, 120, 40)
#: the colours of the snake's body (its centre line drawn thick) and of its head
BODY_COLOUR = (60, 60, 70)
HEAD_COLOUR = (200, 50, 50)
_VALVE_ON = (220, 80, 60)
_VALVE_OFF = (200, 200, 200)
_TEXT = (40, 40, 40)


@functools.lru_cache(maxsize=8)
def _font(size: int) -> Any:
    """Pillow's default font at ``size`` pixels (its small bitmap font on Pillow
    without FreeType or before 10.1)."""
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ImportError, OSError):
        return ImageFont.load_default()


def _text_size(height: int) -> int:
    """Text height for an image ``height`` pixels high: 11 px at 200, 16 px at 480."""
    return max(11, int(round(height / 30)))


def caption(frame: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """``frame`` (H, W, 3) with ``lines`` written at its top right, a line each."""
    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img)
    size = _text_size(img.height)
    font = _font(size)
    for k, text in enumerate(lines):
        w = draw.textlength(text, font=font)
        draw.text((img.width - 8 - w, 6 + k * (size + 4)), text, fill=_TEXT, font=font)
    return np.array(img, dtype=np.uint8)


def _nice_spacing(target: float) -> float:
    """The 1-2-5 number closest to ``target`` from below."""
    exp = math.floor(math.log10(target))
    base = 10.0**exp
    for m in (5.0, 2.0, 1.0):
        if m * base <= target:
            return m * base
    return base


#: Render sizes in pixels: each side in [RENDER_MIN, RENDER_MAX].
RENDER_MIN, RENDER_MAX = 16, 8192


def render_size(width: Any, height: Any) -> tuple[int, int]:
    """``(width, height)`` checked: ints (not bools) in [RENDER_MIN, RENDER_MAX] pixels;
    ``TypeError`` or ``ValueError`` naming the argument."""
    out = []
    for name, v in (("width", width), ("height", height)):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
            raise TypeError(f"{name} must be an int (pixels), got {type(v).__name__}")
        if not RENDER_MIN <= v <= RENDER_MAX:
            raise ValueError(f"{name} must be in [{RENDER_MIN}, {RENDER_MAX}] pixels, got {v}")
        out.append(int(v))
    return out[0], out[1]


class SnakeRenderer:
    """Draws render states (``BatchEnv.render_state(i)`` dicts) as RGB images.

    Args:
        model: the snake's model (its geometry: ``n_links``, ``l1``, ``l2``).
        task: ``"straight"``, ``"goal"`` or ``"speed"``: which target to draw.
        goal_radius: radius of the goal disc in body lengths (goal task).
        width, height: image size in pixels.
        view_body_lengths: the width of the view in body lengths.
    """

    def __init__(
        self,
        model: SnakeModel,
        task: str,
        goal_radius: float = 0.5,
        width: int = 480,
        height: int = 480,
        view_body_lengths: float = 5.0,
    ) -> None:
        width, height = render_size(width, height)
        self.model = model
        self.task = task
        self.body_length = float(model.body_length)
        self.goal_radius = float(goal_radius)
        self.width = width
        self.height = height
        self.scale = self.width / (view_body_lengths * self.body_length)  # px per m
        self.grid = _nice_spacing(self.body_length)

    def frame(self, state: dict[str, Any], trail: Sequence[Sequence[float]] | np.ndarray = ()) -> np.ndarray:
        """One (height, width, 3) uint8 image of ``state`` with the CoM ``trail``."""
        w, h, s = self.width, self.height, self.scale
        cx, cy = state["com"]
        img = Image.new("RGB", (w, h), _BACKGROUND)
        draw = ImageDraw.Draw(img)

        def px(x: float, y: float) -> tuple[float, float]:
            return (w / 2 + (x - cx) * s, h / 2 - (y - cy) * s)

        # grid (world-fixed, so it scrolls as the camera follows the snake)
        half_w, half_h = w / (2 * s), h / (2 * s)
        g = self.grid
        for k in range(math.floor((cx - half_w) / g), math.ceil((cx + half_w) / g) + 1):
            x = px(k * g, cy)[0]
            draw.line([(x, 0), (x, h)], fill=_GRID_AXIS if k == 0 else _GRID, width=1)
        for k in range(math.floor((cy - half_h) / g), math.ceil((cy + half_h) / g) + 1):
            y = px(cx, k * g)[1]
            draw.line([(0, y), (w, y)], fill=_GRID_AXIS if k == 0 else _GRID, width=1)

        # task target
        ox, oy = state["origin"]
        if self.task == "straight":
            th = state["target_heading"]
            ux, uy = math.cos(th), math.sin(th)
            # the part of the line near the camera: project the CoM onto it
            t0 = (cx - ox) * ux + (cy - oy) * uy
            reach = 2.0 * math.hypot(half_w, half_h)
            draw.line(
                [
                    px(ox + (t0 - reach) * ux, oy + (t0 - reach) * uy),
                    px(ox + (t0 + reach) * ux, oy + (t0 + reach) * uy),
                ],
                fill=_TARGET,
                width=2,
            )
            draw.ellipse(self._disc(px(ox, oy), 4), fill=_TARGET)
        elif self.task == "goal":
            gx, gy = state["goal"]
            draw.line([px(ox, oy), px(gx, gy)], fill=_GOAL, width=1)
            r = max(3.0, self.goal_radius * self.body_length * s)
            draw.ellipse(self._disc(px(gx, gy), r), outline=_GOAL, width=2)
            draw.ellipse(self._disc(px(gx, gy), 3), fill=_GOAL)

        # CoM trail
        if len(trail) >= 2:
            pts = [px(float(x), float(y)) for x, y in trail]
            draw.line(pts, fill=_TRAIL, width=2)

        # body: centre line as a thick polyline, head marked
        outline = body_outline(self.model, state["theta"], state["links"], state["kappa"], 8)
        pts = [px(x, y) for x, y in outline]
        thick = max(3, int(round(0.12 * self.body_length * s)))
        draw.line(pts, fill=BODY_COLOUR, width=thick, joint="curve")
        for p in (pts[0], pts[-1]):
            draw.ellipse(self._disc(p, thick / 2), fill=BODY_COLOUR)
        draw.ellipse(self._disc(pts[0], 0.75 * thick), fill=HEAD_COLOUR)

        # valves (left / right chamber of each segment) and time
        valves = state.get("valves", [])
        for j, v in enumerate(valves):
            x0 = 8 + 10 * (j // 2) * 2 + 9 * (j % 2)
            draw.rectangle([x0, h - 16, x0 + 7, h - 8], fill=_VALVE_ON if v > 0.5 else _VALVE_OFF)
        size = _text_size(h)
        font = _font(size)
        draw.text((8, 6), f"t = {state['t']:.2f} s", fill=_TEXT, font=font)
        scale_px = self.grid * s
        draw.line([(w - 8 - scale_px, h - 10), (w - 8, h - 10)], fill=_TEXT, width=2)
        draw.text((w - 8 - scale_px, h - 14 - size), f"{self.grid * 100:g} cm", fill=_TEXT, font=font)
        return np.array(img, dtype=np.uint8)

    @staticmethod
    def _disc(c: tuple[float, float], r: float) -> list[float]:
        return [c[0] - r, c[1] - r, c[0] + r, c[1] + r]


def headless() -> bool:
    """Whether this is a Linux (or BSD) machine without a display to open windows on."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return False
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class HumanWindow:
    """A pygame window that shows frames at ``fps`` (``render_mode="human"``).

    Opened at the first :meth:`show`; needs pygame (the human extra). On a
    machine without a display (Linux: neither ``DISPLAY`` nor ``WAYLAND_DISPLAY``
    set) and without an ``SDL_VIDEODRIVER`` of the user's, SDL's dummy driver
    draws into memory: SDL's own choice there, its offscreen driver, loads EGL
    into the process, after which loading torch's triton crashes it (as
    Gymnasium's ``check_env``, which renders every mode, would do).
    """

    def __init__(self, fps: float, title: str = "softsnake") -> None:
        if not (fps > 0 and math.isfinite(fps)):
            raise ValueError(f"fps must be a finite number > 0, got {fps}")
        self.fps, self.title = float(fps), title
        self.pygame = require("pygame", "human", 'render_mode="human"')
        self.screen: Any = None
        self.clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Draws ``frame`` (H, W, 3 uint8), handles the window's events and waits
        so that frames come at most ``fps`` per second."""
        pg = self.pygame
        h, w = frame.shape[:2]
        if self.screen is None:
            if headless() and "SDL_VIDEODRIVER" not in os.environ:
                os.environ["SDL_VIDEODRIVER"] = "dummy"
            pg.display.init()
            pg.display.set_caption(self.title)
            self.screen = pg.display.set_mode((w, h))
            self.clock = pg.time.Clock()
        # pygame surfaces are (W, H): swap the image's axes
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
        self.screen.blit(surface, (0, 0))
        pg.event.pump()
        pg.display.flip()
        self.clock.tick(self.fps)

    def close(self) -> None:
        """Closes the window (safe to call twice)."""
        if self.screen is not None:
            self.pygame.display.quit()
            self.screen = None
