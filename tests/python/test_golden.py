"""Golden hashes of what the package returns, bit for bit: the Fig. 17 sweep's
speeds, 200 steps of every registered environment (single, vector and SB3
VecEnv) at a fixed seed with fixed actions (observations, rewards,
terminations, truncations, infos and final observations), and the committed
policy's evaluation summary.

A refactoring leaves every entry unchanged. A change meant to change results
rewrites the file on purpose (``SOFTSNAKE_BLESS=1 python -m pytest
tests/python/test_golden.py``) in a commit that says why. The core's own outputs
(every solver and friction law) are held by ``tests/golden.rs``.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import softsnake  # noqa: F401  (registers the ids)
from softsnake import fig17
from softsnake.envs import ENV_IDS

REPO = Path(__file__).resolve().parents[2]
GOLDEN = REPO / "tests" / "data" / "golden_python.json"
BLESS = bool(os.environ.get("SOFTSNAKE_BLESS"))
STEPS = 200


def _feed(h: Any, x: Any) -> None:
    """Feeds a canonical byte form of ``x`` (dicts by sorted key, arrays with dtype and shape)."""
    if isinstance(x, dict):
        h.update(b"{")
        for k in sorted(x):
            h.update(str(k).encode() + b":")
            _feed(h, x[k])
        h.update(b"}")
    elif isinstance(x, (list, tuple)):
        h.update(b"[")
        for e in x:
            _feed(h, e)
        h.update(b"]")
    elif x is None or isinstance(x, str):
        h.update(repr(x).encode())
    else:
        a = np.asarray(x)
        if a.dtype == object:
            _feed(h, list(a.ravel()))
            return
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())


TERMS = ("progress", "lateral", "heading", "switching", "goal")


def _blessed_layout(info: dict[str, Any]) -> dict[str, Any]:
    """An info in the layout its hashes were blessed in, value for value: the
    flat weighted reward terms (``reward_<term>``, with their ``_reward_<term>``
    masks in a vector info) as one ``reward_terms`` dict (masked by
    ``_reward_terms``), in ``final_info`` too. The values are hashed bit for bit
    as before; only the keys moved."""
    out = dict(info)
    if "final_info" in out:
        out["final_info"] = _blessed_layout(out["final_info"])
    if f"reward_{TERMS[0]}" not in out:
        return out
    terms: dict[str, Any] = {}
    for t in TERMS:
        terms[t] = out.pop(f"reward_{t}")
        if f"_reward_{t}" in out:
            terms[f"_{t}"] = out.pop(f"_reward_{t}")
    out["reward_terms"] = terms
    if f"_{TERMS[0]}" in terms:
        out["_reward_terms"] = terms[f"_{TERMS[0]}"].copy()
    return out


class _Hashes:
    def __init__(self) -> None:
        self.h = {k: hashlib.sha256() for k in ("obs", "reward", "done", "info")}

    def hexdigests(self) -> dict[str, str]:
        return {k: v.hexdigest()[:24] for k, v in self.h.items()}


def _actions(space: gym.Space, rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    if isinstance(space, gym.spaces.MultiBinary):
        return rng.integers(0, 2, size=shape + tuple(space.shape)).astype(np.int8)
    return rng.uniform(-1.0, 1.0, size=shape + tuple(space.shape)).astype(np.float32)


def _single_env(env_id: str) -> dict[str, str]:
    env = gym.make(env_id, episode_seconds=3.0)
    rng = np.random.default_rng(11)
    hs = _Hashes()
    obs, info = env.reset(seed=5)
    _feed(hs.h["obs"], obs)
    _feed(hs.h["info"], info)
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = env.step(_actions(env.action_space, rng, ()))
        _feed(hs.h["obs"], obs)
        _feed(hs.h["reward"], float(reward))
        _feed(hs.h["done"], (bool(terminated), bool(truncated)))
        _feed(hs.h["info"], _blessed_layout(info))
        if terminated or truncated:
            obs, info = env.reset()
            _feed(hs.h["obs"], obs)
            _feed(hs.h["info"], info)
    env.close()
    return hs.hexdigests()


def _vector_env(env_id: str) -> dict[str, str]:
    # same-step autoreset, as these hashes were blessed with (the vector entry
    # point's default is Gymnasium's next-step; the core's is still same-step)
    envs = gym.make_vec(
        env_id,
        num_envs=5,
        vectorization_mode="vector_entry_point",
        episode_seconds=3.0,
        autoreset_mode=AutoresetMode.SAME_STEP,
    )
    rng = np.random.default_rng(12)
    hs = _Hashes()
    obs, info = envs.reset(seed=9)
    _feed(hs.h["obs"], obs)
    _feed(hs.h["info"], info)
    for _ in range(STEPS):
        obs, reward, terminated, truncated, info = envs.step(_actions(envs.single_action_space, rng, (5,)))
        _feed(hs.h["obs"], obs)
        _feed(hs.h["reward"], reward)
        _feed(hs.h["done"], (terminated, truncated))
        _feed(hs.h["info"], _blessed_layout(info))
    envs.close()
    return hs.hexdigests()


def _sb3_env(scene: str) -> dict[str, str]:
    from softsnake.sb3 import SoftSnakeVecEnv

    venv = SoftSnakeVecEnv(num_envs=5, seed=13, scene=scene, episode_seconds=3.0)
    space = venv.action_space
    rng = np.random.default_rng(14)
    hs = _Hashes()
    _feed(hs.h["obs"], venv.reset())
    for _ in range(STEPS):
        obs, reward, dones, infos = venv.step(_actions(space, rng, (5,)))
        _feed(hs.h["obs"], obs)
        _feed(hs.h["reward"], reward)
        _feed(hs.h["done"], dones)
        _feed(hs.h["info"], infos)
    venv.close()
    return hs.hexdigests()


def _fig17() -> dict[str, str]:
    speeds, _, per_gait = fig17.periodic_sweep(num_threads=2)
    out = {"speeds": hashlib.sha256(np.ascontiguousarray(speeds).tobytes()).hexdigest()[:24]}
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in per_gait.items()})
    out["per_gait"] = h.hexdigest()[:24]
    return out


def _policy_summary(tmp: Path) -> dict[str, Any]:
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from training import evaluate, sb3_policy, seeds

    summary = evaluate.evaluate(
        [str(sb3_policy.COMMITTED_POLICY)],
        episodes=3,
        seed=seeds.DEFAULT_EVAL_SEED,
        out=tmp,
        episode_seconds=20.0,
        gif=False,
        plots=False,
    )
    (result,) = summary["policies"].values()
    # the metrics' statistics as exact values (repr of the floats), not hashes: a
    # change shows what moved (wall times and the training run's record are no outputs)
    return {
        k: {s: repr(v) for s, v in sorted(r.items())}
        for k, r in sorted(result.items())
        if isinstance(r, dict) and "mean" in r
    } | {"failures": result["failures"], "episodes": result["episodes"]}


def _golden() -> dict[str, Any]:
    return json.loads(GOLDEN.read_text()) if GOLDEN.is_file() else {}


_NEW: dict[str, Any] = {}


def _check(key: str, got: Any) -> None:
    if BLESS:
        _NEW[key] = got
        data = _golden()
        data[key] = got
        GOLDEN.write_text(json.dumps(dict(sorted(data.items())), indent=1) + "\n")
        return
    want = _golden()
    assert key in want, f"{key} missing from {GOLDEN.name}"
    assert got == want[key], f"{key} changed:\n got  {got}\n want {want[key]}"


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_single_env_steps_are_golden(env_id):
    _check(f"env/{env_id}", _single_env(env_id))


@pytest.mark.parametrize("env_id", sorted(ENV_IDS))
def test_vector_env_steps_are_golden(env_id):
    _check(f"vector/{env_id}", _vector_env(env_id))


@pytest.mark.parametrize("scene", sorted(set(ENV_IDS.values())))
def test_sb3_vecenv_steps_are_golden(scene):
    _check(f"sb3/{scene}", _sb3_env(scene))


def test_fig17_sweep_is_golden():
    _check("fig17/periodic", _fig17())


def test_committed_policy_evaluation_is_golden(tmp_path):
    _check("policy/committed", _policy_summary(tmp_path))
