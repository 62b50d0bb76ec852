"""What training, the baselines and the evaluation share: the seed ranges, the
environment keywords of a task, a batched episode runner that records what the
metrics and plots need, the metrics themselves, and the loading of a trained
policy with its ``VecNormalize`` statistics.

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

import json
import math
import pickle
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from softsnake.envs.base import REWARD_TERMS, StepBuffers, make_batch, observation_structure

TRAIN_SEEDS = (0, 9000)
TUNING_SEEDS = (9000, 9500)
VALIDATION_SEEDS = (9500, 10000)
HELD_OUT_MIN = 10_000
DEFAULT_EVAL_SEED = 12345
#: Physics step of evaluations, s: ten times finer than the environments' default
#: 50 ms (training runs fast; results are measured on the accurate simulator).
EVAL_PHYSICS_DT = 0.005

#: Gymnasium ids of the tasks (the names the configs are keyed by).
ENV_IDS = {"straight": "SoftSnake-v0", "goal": "SoftSnakeGoal-v0", "speed": "SoftSnakeSpeed-v0"}

#: Length of the Hann window that removes the gait's own oscillation from the CoM
#: and the heading before the metrics are taken, s (its side lobes pass less
#: than 3 % of any oscillation faster than 0.5 Hz).
SMOOTH_SECONDS = 4.0
#: Distance over which drift and lateral deviation are measured, m.
TRAVEL_M = 1.0

REPO = Path(__file__).resolve().parent.parent
COMMITTED_POLICY = REPO / "training" / "policies" / "straight" / "model.zip"


class BatchPolicy(Protocol):
    """A policy over a batch: ``reset(n)`` before an episode, then
    ``policy(obs, t)`` with obs (B, D) float32 and ``t`` the time at the start of
    the control period; returns (B, A) uint8 valve states."""

    name: str

    def reset(self, n: int) -> None: ...

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray: ...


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


# ---------------------------------------------------------------------------------------------
# episodes


@dataclass
class Episodes:
    """What a batch of episodes did, recorded once per control step (T records:
    the reset state and the state after each step)."""

    t: np.ndarray  # (T,)
    com: np.ndarray  # (T, B, 2)
    heading: np.ndarray  # (T, B), unwrapped
    kappa: np.ndarray  # (T, B, N-1)
    valves: np.ndarray  # (T, B, 2(N-1)); the valves held during the step that ended at record k
    target_heading: np.ndarray  # (B,) of the first goal or the target line
    origin: np.ndarray  # (B, 2)
    reward: np.ndarray  # (B,) return
    terms: np.ndarray  # (B, 5) summed weighted reward terms
    goal_times: list[list[float]]  # times at which a goal was reached (goal task)
    first_goal: np.ndarray  # (B, 2)
    seeds: list[int]
    models: list[str]  # the randomised model TOML of each snake
    body_length: float
    control_period: float
    task: str
    failures: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


def eval_env_kwargs(
    task: str,
    episode_seconds: float,
    policy_env_kwargs: dict[str, Any] | None = None,
    scene_overrides: dict[str, Any] | None = None,
) -> dict:
    """The scene keywords of an evaluation run: the task's preset with
    randomisation, ``episode_seconds`` plus one control period (so that the
    recorded episode is never cut by the core's autoreset), the
    observation-shaping keywords of a trained policy (its ``overrides``, such as
    the gait clock frequency, and its ``control_period``), and then
    ``scene_overrides`` (dotted scene keys, e.g. ``{"physics_dt": 0.001}`` to
    evaluate on a finer solver step than the policy was trained on)."""
    kw: dict[str, Any] = {"task": task, "randomize": True}
    if policy_env_kwargs:
        for k, v in policy_env_kwargs.items():
            if k in ("episode_seconds", "task", "randomize"):
                continue
            kw[k] = v
    if scene_overrides:
        kw["overrides"] = {**kw.get("overrides", {}), **scene_overrides}
    kw["episode_seconds"] = float(episode_seconds) + 1.0
    return kw


def parse_override(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` of a command line into a dotted scene key and a value (JSON
    if it parses: numbers, booleans, lists; a string otherwise)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ValueError(f"--override must be KEY=VALUE (a dotted scene key), got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    return key.strip(), parsed


def run_episodes(
    policy: BatchPolicy,
    seeds: list[int],
    env_kwargs: dict[str, Any],
    seconds: float,
    num_threads: int | None = None,
    spin_wait: bool = False,
) -> Episodes:
    """Runs ``policy`` on the snakes of ``seeds`` (one episode each, stream
    ``seeds[i]``) for ``seconds`` and records the state every control step
    (``num_threads``, ``spin_wait``: the core's threads, as ``SoftSnakeVecEnv``)."""
    n = len(seeds)
    batch, _, _ = make_batch(n, int(seeds[0]), None, num_threads, dict(env_kwargs))
    batch.spin_wait = spin_wait
    buf = StepBuffers(batch)
    row = np.zeros(batch.obs_dim, np.float32)
    contiguous = all(int(s) == int(seeds[0]) + i for i, s in enumerate(seeds))
    if contiguous:
        batch.reset(buf.obs, seed=int(seeds[0]))
    else:
        for i, s in enumerate(seeds):
            batch.reset_one(i, row, seed=int(s))
            buf.obs[i] = row
    dt = batch.control_period
    steps = int(round(seconds / dt))
    if steps + 1 > batch.episode_steps + 1:
        raise ValueError(f"episode of {batch.episode_steps} steps is shorter than {steps} steps")
    n_seg = batch.n_links - 1
    com = np.zeros((steps + 1, n, 2))
    heading = np.zeros((steps + 1, n))
    kappa = np.zeros((steps + 1, n, n_seg))
    valves = np.zeros((steps + 1, n, 2 * n_seg), np.uint8)
    origin = np.zeros((n, 2))
    target = np.zeros(n)
    first_goal = np.zeros((n, 2))

    def record(k: int) -> None:
        for i in range(n):
            st = batch.render_state(i)
            com[k, i] = st["com"]
            heading[k, i] = st["heading"]
            kappa[k, i] = st["kappa"]
            if k == 0:
                origin[i] = st["origin"]
                target[i] = st["target_heading"]
                first_goal[i] = st["goal"]

    record(0)
    models = [batch.env_model_toml(i) for i in range(n)]
    policy.reset(n)
    ret = np.zeros(n)
    terms = np.zeros((n, len(REWARD_TERMS)))
    goal_times: list[list[float]] = [[] for _ in range(n)]
    failures0 = batch.failures
    for k in range(steps):
        a = np.asarray(policy(buf.obs.copy(), k * dt))
        buf.actions[:] = a
        buf.step(batch)
        if buf.terminated.any() or buf.truncated.any():
            raise RuntimeError(f"an episode ended at step {k + 1} of {steps} (arena or numerical failure)")
        valves[k + 1] = buf.actions
        ret += buf.reward
        terms += buf.terms
        for i in np.flatnonzero(buf.terms[:, 4] > 0):
            goal_times[i].append((k + 1) * dt)
        record(k + 1)
    return Episodes(
        t=np.arange(steps + 1) * dt,
        com=com,
        heading=heading,
        kappa=kappa,
        valves=valves,
        target_heading=target,
        origin=origin,
        reward=ret,
        terms=terms,
        goal_times=goal_times,
        first_goal=first_goal,
        seeds=[int(s) for s in seeds],
        models=models,
        body_length=batch.body_length,
        control_period=dt,
        task=batch.task,
        failures=batch.failures - failures0,
    )


# ---------------------------------------------------------------------------------------------
# metrics


def _smooth(x: np.ndarray, w: int) -> np.ndarray:
    """Centred Hann-window average along axis 0 over ``w`` samples (renormalised,
    so shorter, at the ends)."""
    if w <= 2:
        return x.astype(float)
    ker = np.hanning(w + 2)[1:-1]
    flat = x.reshape(x.shape[0], -1)
    out = np.empty_like(flat, dtype=float)
    cnt = np.convolve(np.ones(x.shape[0]), ker, mode="same")  # the weights inside the record
    for j in range(flat.shape[1]):
        out[:, j] = np.convolve(flat[:, j], ker, mode="same") / cnt
    return out.reshape(x.shape)


def episode_metrics(ep: Episodes, travel: float = TRAVEL_M) -> list[dict[str, Any]]:
    """Per-snake metrics.

    The CoM and the heading are first smoothed over :data:`SMOOTH_SECONDS`
    (the gait's own oscillation is not drift). ``s(t)`` is the path length of
    the smoothed CoM, ``t1`` the time at which ``s`` reaches ``travel`` (1 m; the
    episode's end if it never does).

    - ``heading_drift_deg_per_m``: ``|heading(t1) - target| / s(t1)``, degrees per
      metre travelled (an open-loop snake circling with radius R drifts 57.3 / R).
    - ``lateral_deviation_m``: ``|offset from the target line|`` when the CoM
      has advanced ``travel`` along the line (or at ``t1`` if it never does).
    - ``speed_mm_s`` / ``speed_bl_s``: ``s(t1) / t1`` (path speed).
    - ``progress_speed_mm_s``: advance along the target line by ``t1``, over ``t1``.
    - ``valve_switches_per_s``: valve toggles (all valves, from the closed
      start) per second of the whole episode.
    - ``mean_abs_heading_error_deg``: mean ``|heading - target|`` up to ``t1``.
    - goal task: ``success`` (a goal reached), ``time_to_goal_s``.
    """
    dt = ep.control_period
    w = max(1, int(round(SMOOTH_SECONDS / dt)))
    com = _smooth(ep.com, w)
    head = _smooth(ep.heading, w)
    rel = com - ep.origin[None]
    u = np.stack([np.cos(ep.target_heading), np.sin(ep.target_heading)], -1)  # (B, 2)
    along = np.einsum("tbc,bc->tb", rel, u)
    lateral = rel[..., 1] * u[None, :, 0] - rel[..., 0] * u[None, :, 1]
    stride = max(1, int(round(0.25 / dt)))
    idx = np.arange(0, len(ep.t), stride)
    if idx[-1] != len(ep.t) - 1:
        idx = np.append(idx, len(ep.t) - 1)
    seg = np.linalg.norm(np.diff(com[idx], axis=0), axis=-1)  # (K-1, B)
    s_coarse = np.concatenate([np.zeros((1, seg.shape[1])), np.cumsum(seg, axis=0)])
    duration = ep.t[-1]
    toggles = np.abs(np.diff(ep.valves.astype(np.int16), axis=0)).sum(axis=(0, 2))
    out = []
    for i in range(com.shape[1]):
        s = np.interp(ep.t, ep.t[idx], s_coarse[:, i])
        reached = s[-1] >= travel
        k1 = int(np.argmax(s >= travel)) if reached else len(s) - 1
        k1 = max(k1, 1)
        err = head[: k1 + 1, i] - ep.target_heading[i]
        path = max(s[k1], 1e-9)
        drift = abs(math.degrees(err[-1])) / path
        line_hit = np.flatnonzero(along[:, i] >= travel)
        k_lat = int(line_hit[0]) if len(line_hit) else k1
        m: dict[str, Any] = {
            "seed": ep.seeds[i],
            "heading_drift_deg_per_m": drift,
            "lateral_deviation_m": abs(float(lateral[k_lat, i])),
            "speed_mm_s": 1e3 * path / ep.t[k1],
            "speed_bl_s": path / ep.t[k1] / ep.body_length,
            "progress_speed_mm_s": 1e3 * float(along[k1, i]) / ep.t[k1],
            "valve_switches_per_s": float(toggles[i]) / duration,
            "mean_abs_heading_error_deg": float(np.degrees(np.mean(np.abs(err)))),
            "time_to_1m_s": float(ep.t[k1]) if reached else float("nan"),
            "travelled_1m": bool(reached),
            "reached_1m_along_line": bool(len(line_hit) > 0),
            "return": float(ep.reward[i]),
        }
        if ep.task == "goal":
            times = ep.goal_times[i]
            m["success"] = bool(times)
            m["time_to_goal_s"] = float(times[0]) if times else float("nan")
            m["goals_reached"] = len(times)
        out.append(m)
    return out


SUMMARY_KEYS = (
    "heading_drift_deg_per_m",
    "lateral_deviation_m",
    "speed_mm_s",
    "speed_bl_s",
    "progress_speed_mm_s",
    "valve_switches_per_s",
    "mean_abs_heading_error_deg",
    "time_to_1m_s",
    "return",
)


def summarise(rows: list[dict[str, Any]], task: str = "straight") -> dict[str, Any]:
    """Mean, spread (standard deviation), median, min and max of each metric over
    the snakes (NaNs, such as the time to 1 m of a snake that never got there,
    are left out and counted)."""
    out: dict[str, Any] = {"episodes": len(rows)}
    for key in SUMMARY_KEYS:
        x = np.array([r[key] for r in rows], float)
        ok = x[np.isfinite(x)]
        out[key] = {
            "mean": float(ok.mean()) if len(ok) else float("nan"),
            "std": float(ok.std()) if len(ok) else float("nan"),
            "median": float(np.median(ok)) if len(ok) else float("nan"),
            "min": float(ok.min()) if len(ok) else float("nan"),
            "max": float(ok.max()) if len(ok) else float("nan"),
            "n": int(len(ok)),
        }
    out["travelled_1m_fraction"] = float(np.mean([r["travelled_1m"] for r in rows]))
    if task == "goal":
        succ = np.array([r["success"] for r in rows], float)
        out["success_rate"] = {"mean": float(succ.mean()), "std": float(succ.std()), "n": len(rows)}
        times = np.array([r["time_to_goal_s"] for r in rows], float)
        ok = times[np.isfinite(times)]
        out["time_to_goal_s"] = {
            "mean": float(ok.mean()) if len(ok) else float("nan"),
            "std": float(ok.std()) if len(ok) else float("nan"),
            "n": int(len(ok)),
        }
    return out


# ---------------------------------------------------------------------------------------------
# trained policies


class SB3Policy:
    """A trained SB3 model (``model.zip``) with its ``vecnormalize.pkl`` (beside
    it) and the environment keywords it was trained with (``run.json`` beside it),
    as a deterministic :class:`BatchPolicy`."""

    def __init__(self, path: str | Path, name: str | None = None) -> None:
        import torch  # noqa: PLC0415
        from stable_baselines3 import PPO  # noqa: PLC0415

        # a small MLP evaluates fastest on one thread (two contend with the core's threads)
        torch.set_num_threads(1)
        path = Path(path)
        if path.is_dir():
            path = path / "model.zip"
        if not path.is_file():
            raise FileNotFoundError(f"no policy at {path}")
        self.path = path
        self.model = PPO.load(path, device="cpu")
        vn = path.parent / (path.stem.replace("model", "vecnormalize") + ".pkl")
        if not vn.is_file():
            vn = path.parent / "vecnormalize.pkl"
        self.vecnormalize = None
        if vn.is_file():
            with open(vn, "rb") as f:
                self.vecnormalize = pickle.load(f)
            self.vecnormalize.training = False
        run = path.parent / "run.json"
        self.run: dict[str, Any] = json.loads(run.read_text()) if run.is_file() else {}
        self.env_kwargs: dict[str, Any] = dict(self.run.get("env_kwargs", {}))
        self.name = name or ("committed policy" if path.resolve() == COMMITTED_POLICY.resolve() else str(path))

    def reset(self, n: int) -> None:
        pass

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray:
        if self.vecnormalize is not None:
            obs = self.vecnormalize.normalize_obs(obs)
        a, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(a, np.uint8)


def obs_index(obs_names: list[str]) -> dict[str, int]:
    return {n: i for i, n in enumerate(obs_names)}


def group_slices(obs_names: list[str]) -> dict[str, slice]:
    return observation_structure(obs_names)


Fn = Callable[..., Any]
