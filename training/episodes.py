"""Batched episodes for the metrics: a policy over a batch
(:class:`BatchPolicy`), the scene keywords of an evaluation
(:func:`eval_env_kwargs`) and the runner that records what the metrics and
plots need (:func:`run_episodes`, :class:`Episodes`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from softsnake.envs.base import REWARD_TERMS, make_batch
from softsnake.progress import progress

__all__ = ["BatchPolicy", "Episodes", "eval_env_kwargs", "run_episodes"]


class BatchPolicy(Protocol):
    """A policy over a batch: ``reset(n)`` before an episode, then
    ``policy(obs, t)`` with obs (B, D) float32 and ``t`` the time at the start of
    the control period; returns (B, A) uint8 valve states."""

    name: str

    def reset(self, n: int) -> None: ...

    def __call__(self, obs: np.ndarray, t: float) -> np.ndarray: ...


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


def run_episodes(
    policy: BatchPolicy,
    seeds: list[int],
    env_kwargs: dict[str, Any],
    seconds: float,
    num_threads: int | None = None,
    spin_wait: bool = False,
    show_progress: bool = False,
) -> Episodes:
    """Runs ``policy`` on the snakes of ``seeds`` (one episode each, stream
    ``seeds[i]``) for ``seconds`` and records the state every control step
    (``num_threads``, ``spin_wait``: the core's threads, as ``SoftSnakeVecEnv``);
    ``show_progress``: a progress bar of the control steps, on stderr."""
    n = len(seeds)
    batch, _, _ = make_batch(n, int(seeds[0]), None, num_threads, dict(env_kwargs))
    batch.spin_wait = spin_wait
    obs = batch.reset(seed=[int(s) for s in seeds])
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
    name = getattr(policy, "name", "policy")
    for k in progress(range(steps), desc=f"{name}, {n} snakes", unit="steps", enabled=show_progress):
        a = np.asarray(policy(obs, k * dt))
        obs, reward, terminated, truncated, _, step_terms, _ = batch.step(a)
        if terminated.any() or truncated.any():
            raise RuntimeError(f"an episode ended at step {k + 1} of {steps} (arena or numerical failure)")
        valves[k + 1] = a
        ret += reward
        terms += step_terms
        for i in np.flatnonzero(step_terms[:, 4] > 0):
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
