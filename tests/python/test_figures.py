"""What users see: the pygame window of render_mode="human" (headless, SDL's
dummy driver), the GIFs (speed-up exact, labelled, big enough), the figures
(Fig. 6's legend clear of its axis label, the learning curve's ticks apart and
its final model marked, the sweep's units and colour map) and how reports name
policies."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import softsnake as ss
from softsnake import sweep
from softsnake.envs import record_episode
from softsnake.envs.recording import gif_timing
from softsnake.extras import COLORMAP

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `pytest` alone does not put the repository root on the path
    sys.path.insert(0, str(REPO))


# ---- render_mode="human" -------------------------------------------------------------------------


def test_human_mode_shows_every_step_in_a_window(monkeypatch):
    import pygame
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make("SoftSnake-v0", render_mode="human", randomize=False, width=160, height=120)
    ref = gym.make("SoftSnake-v0", render_mode="rgb_array", randomize=False, width=160, height=120)
    assert env.unwrapped.render_mode == "human"  # native: no HumanRendering wrapper
    assert env.metadata["render_fps"] == 20 and "human" in env.metadata["render_modes"]
    env.reset(seed=3)
    ref.reset(seed=3)
    valves = np.array([1, 0, 0, 1, 1, 0, 0, 1], np.uint8)
    for _ in range(4):
        env.step(valves)
        ref.step(valves)
        shown = pygame.surfarray.array3d(pygame.display.get_surface()).transpose(1, 0, 2)
        np.testing.assert_array_equal(shown, ref.render())  # reset and step draw, as Gymnasium's envs
    assert env.render() is None
    env.close()
    assert not pygame.display.get_init()
    ref.close()


def test_without_a_display_the_window_uses_the_dummy_driver(monkeypatch):
    import pygame

    from softsnake.envs.rendering import HumanWindow

    for name in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    window = HumanWindow(20)
    window.show(np.zeros((24, 32, 3), np.uint8))
    # SDL's own pick here, "offscreen", loads EGL: a later import of torch's triton crashes
    assert pygame.display.get_driver() == "dummy"
    window.close()


# ---- GIFs ------------------------------------------------------------------------------------------


def test_gif_timing_keeps_the_requested_speed():
    # GIF delays are whole hundredths of a second, at least 20 ms
    assert gif_timing(20) == (1, 50)
    assert gif_timing(40) == (2, 50)  # twice real time at 0.05 s per step: 25 ms is not a GIF delay
    assert gif_timing(60) == (3, 50)
    assert gif_timing(10) == (1, 100)


def _durations(path: Path) -> list[int]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(im.info["duration"])
    return out


def test_a_labelled_gif_plays_at_its_stated_speed(tmp_path):
    plain = record_episode("SoftSnake-v0", path=tmp_path / "a.gif", max_steps=20, fps=40, width=200, height=200)
    label = record_episode(
        "SoftSnake-v0", path=tmp_path / "b.gif", max_steps=20, fps=40, width=200, height=200, label="open loop"
    )
    d = _durations(label)
    assert len(d) == 11 and set(d) == {50}  # every 2nd of 21 frames, 50 ms each
    # 20 steps of 0.05 s in 10 x 50 ms of playback: twice real time
    assert 20 * 0.05 / (sum(d[1:]) / 1000) == pytest.approx(2.0)
    with Image.open(plain) as a, Image.open(label) as b:
        fa, fb = np.asarray(a.convert("RGB")), np.asarray(b.convert("RGB"))
    changed = np.any(fa != fb, axis=2)
    assert changed[:40, 100:].any()  # the label, top right
    assert not changed[60:].any()  # and nothing else


def test_evaluation_gifs_are_labelled_big_and_twice_real_time(tmp_path):
    from softsnake.envs.base import make_batch
    from training.baselines import make_baseline
    from training.episodes import eval_env_kwargs
    from training.plots import GIF_SIZE, GIF_SPEEDUP, write_gif

    kw = eval_env_kwargs("straight", 120.0)
    probe, _, _ = make_batch(1, 0, None, 1, kw)
    pol = make_baseline("open-loop", list(probe.obs_names))
    path = write_gif(tmp_path / "g.gif", pol, kw, "straight", 12345, 2.0)
    d = _durations(path)
    assert 2.0 / (sum(d[1:]) / 1000) == pytest.approx(GIF_SPEEDUP)
    with Image.open(path) as im:
        assert im.size == (GIF_SIZE, GIF_SIZE) and GIF_SIZE >= 400
        im.seek(len(d) - 1)
        frame = np.asarray(im.convert("RGB"))
    # the snake's body is dark: at 5 body lengths per view it covers many pixels
    assert (frame.sum(axis=2) < 250).sum() > 1500


# ---- figures --------------------------------------------------------------------------------------


def _overlap(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


def test_fig6_legend_does_not_cover_the_axis_label():
    from softsnake.demo import fig6_figure

    model = ss.SnakeModel.paper_simulation()
    traj = ss.rollout(
        model, ss.Serpentine(amplitude=21.0, omega=2 * math.pi / 3), duration=30.0, dt=1e-2, record_dt=0.5
    )
    fig = fig6_figure(model, traj)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    legend = fig.legends[0].get_window_extent(r)
    for item in (ax.xaxis.label, *ax.get_xticklabels(), ax.yaxis.label):
        assert not _overlap(legend, item.get_window_extent(r)), item.get_text()
    w, h = fig.canvas.get_width_height()
    assert legend.x0 >= 0 and legend.y0 >= 0 and legend.x1 <= w and legend.y1 <= h


def _fake_run(run: Path, steps: int) -> None:
    run.mkdir()
    with open(run / "monitor.csv", "w") as f:
        f.write('#{"t_start": 0}\nr,l,t\n')
        for k in range(steps // 600):
            f.write(f"{k / 10:.3f},600,{k}\n")
    with open(run / "validation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timesteps", "drift_deg_per_m", "speed_mm_s"])
        for t in range(60_000, steps, 60_000):
            w.writerow([t, 100.0 / t * 1e4, 40.0])
    (run / "run.json").write_text(json.dumps({"env_steps": steps, "config": {"n_envs": 1}}))


def test_learning_curve_ticks_stay_apart_and_the_final_model_is_marked(tmp_path):
    from training.plots import learning_curve_figure

    _fake_run(tmp_path / "run", 480_000)
    fig = learning_curve_figure(tmp_path / "run")
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for ax in fig.axes:
        boxes = [t.get_window_extent(r) for t in ax.get_xticklabels() if t.get_text()]
        assert len(boxes) >= 3
        width = np.mean([b.width for b in boxes])
        for a, b in zip(boxes, boxes[1:]):
            assert b.x0 - a.x1 > 0.5 * width, "tick labels run together"
        finals = [ln for ln in ax.get_lines() if ln.get_label().startswith("final model")]
        assert len(finals) == 1 and finals[0].get_xdata()[0] == 480_000
        assert "final model (480k steps)" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_the_sweep_plot_has_units_and_a_uniform_colour_map():
    pts = sweep.grid({"frequency": [0.3, 0.6, 0.9], "pressure": [3.5, 4.0, 4.5]})
    metrics = np.zeros((len(pts), len(sweep.METRICS)))
    metrics[:, 0] = np.arange(len(pts))
    fig = sweep.contour_figure(pts, metrics)
    ax, bar = fig.axes
    assert ax.get_xlabel() == "valve frequency (Hz)" and ax.get_ylabel() == "supply pressure (psi)"
    assert bar.get_ylabel() == "CoM path speed (mm/s)"
    assert COLORMAP in ("viridis", "cividis")
    assert ax.collections[0].get_cmap().name == COLORMAP


# ---- reports -----------------------------------------------------------------------------------------


def test_reports_name_policies_not_paths(tmp_path):
    from training.sb3_policy import COMMITTED_POLICY, policy_name

    run = {"config_path": "training/configs/straight_short.yaml", "env_steps": 480_000}
    assert policy_name(tmp_path / "train" / "model.zip", run) == "PPO, straight_short, 480k steps"
    committed = json.loads((COMMITTED_POLICY.parent / "run.json").read_text())
    assert policy_name(COMMITTED_POLICY, committed) == "committed policy (PPO, straight, 1M steps)"
    assert policy_name(tmp_path / "mine" / "model.zip", {}) == "policy mine"
