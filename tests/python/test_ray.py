"""Ray: the distributed sweep equals the same sweep in one process bit for bit, a
2-trial Tune search of the PPO training writes its tables and a checkpoint that
the evaluation loads, and RLlib's PPO trains on SoftSnake-v0. The tests start a
local Ray instance of 2 CPUs themselves and shut it down. Ray is part of the test
dependencies (``pip install -e .[test,ray]``): without it these tests fail."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import ray

import softsnake as ss
from softsnake import ray_util, rllib
from softsnake import sweep as sw

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `pytest` alone does not put the repository root on the path
    sys.path.insert(0, str(REPO))

from training import sb3_policy, tune  # noqa: E402

TINY = """
SoftSnake-v0:
  n_envs: 4
  n_timesteps: 2048
  policy: MlpPolicy
  n_steps: 128
  batch_size: 256
  n_epochs: 2
  learning_rate: !!float 3e-4
  normalize: true
  env_kwargs:
    episode_seconds: 5.0
    overrides: {clock_frequency: 0.675}
  eval_episodes: 2
  eval_seconds: 4.0
"""


@pytest.fixture(scope="module")
def local_ray():
    if ray.is_initialized():
        ray.shutdown()
    where = ray_util.init(num_cpus=2, runtime_env=tune.runtime_env())
    yield where
    ray.shutdown()


# ---------------------------------------------------------------------------------------------
# the sweep

SETTINGS = sw.Settings(duration=8.0, dt=1e-2, record_dt=0.25, transient=2.0)


def small_grid():
    return sw.grid({"n_links": [3, 5], "pressure": [3.5, 4.5], "frequency": [0.3, 0.6, 0.9]})


def test_ray_sweep_equals_one_process_bit_for_bit(local_ray, tmp_path):
    assert local_ray["local"] and local_ray["cpus"] == 2
    points = small_grid()
    one = sw.sweep(points, settings=SETTINGS, chunk_size=len(points), num_threads=1)
    dist = sw.sweep(points, settings=SETTINGS, chunk_size=5, use_ray=True)
    assert one.shape == dist.shape == (12, len(sw.METRICS))
    assert one.view(np.uint64).tolist() == dist.view(np.uint64).tolist()
    # the tasks really ran on Ray workers, not in this process
    pids = ray.get([ray.remote(num_cpus=1)(lambda: __import__("os").getpid()).remote() for _ in range(2)])
    assert __import__("os").getpid() not in pids
    # the metrics are those of one plain rollout per point
    model = ss.SnakeModel.paper_simulation().replace(n_links=3)
    tr = ss.rollout(
        model,
        ss.SquareWaveValves(frequency=0.6, pressure=4.5),
        duration=8.0,
        dt=1e-2,
        solver="implicit",
        record_dt=0.25,
    )
    i0 = int(np.searchsorted(tr.t, 2.0))
    path = np.sum(np.linalg.norm(np.diff(tr.com[i0:], axis=0), axis=1)) / (tr.t[-1] - tr.t[i0]) * 1e3
    k = points.index({"n_links": 3, "pressure": 4.5, "frequency": 0.6})
    assert dist[k, 0] == path and dist[k, -1] == 0.0
    # the design parameter matters, and the speeds are physical (mm/s)
    assert not np.array_equal(dist[:6, 0], dist[6:, 0])
    assert np.all((dist[:, 0] > 1.0) & (dist[:, 0] < 200.0))
    # the table round-trips exactly
    sw.write_csv(tmp_path / "sweep.csv", points, dist)
    back_points, back = sw.read_csv(tmp_path / "sweep.csv")
    assert back_points == points and back.view(np.uint64).tolist() == dist.view(np.uint64).tolist()
    assert sw.plot_contour(tmp_path / "sweep.png", points, dist).stat().st_size > 1000


def test_sweep_cli_on_ray_address_writes_table(local_ray, tmp_path):
    # the command line in another process, sent to this Ray instance by RAY_ADDRESS
    # as to a cluster
    out = tmp_path / "cli"
    cmd = [sys.executable, "-m", "softsnake.sweep", "--axis", "frequency=0.4:0.8:3", "--axis", "pressure=3.5,4.5"]
    cmd += ["--duration", "6", "--transient", "2", "--chunk-size", "2", "--ray", "--out", str(out)]
    env = {**os.environ, "RAY_ADDRESS": ray.get_runtime_context().gcs_address}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6 and set(sw.METRICS) <= set(rows[0])
    info = json.loads((out / "sweep.json").read_text())
    assert info["points"] == 6 and info["ray"]["cpus"] == 2 and not info["ray"]["local"] and info["failed"] == 0
    assert (out / "sweep.png").stat().st_size > 1000
    points, metrics = sw.read_csv(out / "sweep.csv")
    again = sw.sweep(points, settings=sw.Settings(duration=6.0, transient=2.0), chunk_size=6)
    assert again.view(np.uint64).tolist() == metrics.view(np.uint64).tolist()


def test_sweep_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown sweep parameter 'wheel_radius'"):
        sw.grid({"wheel_radius": [1.0]})
    with pytest.raises(ValueError, match="chunk size"):
        sw.chunk([{}], 0)
    with pytest.raises(ValueError, match="transient"):
        sw.Settings(duration=5.0, transient=6.0)
    with pytest.raises(ValueError, match="scale"):
        sw.fig17_axes(0)
    axes = sw.fig17_axes(10)
    assert len(axes["frequency"]) == 551 and len(axes["pressure"]) == 301
    assert np.allclose(axes["frequency"][::10], np.linspace(0.16, 1.5, 56))
    with pytest.raises(ValueError, match="num_cpus"):
        ray_util.init(num_cpus=0)


# ---------------------------------------------------------------------------------------------
# Tune


def test_tune_two_trials_table_and_best_checkpoint(local_ray, tmp_path):
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(TINY)
    out = tmp_path / "tune"
    s = tune.run_tune(cfg, out, seeds=2, space={"net": [16]}, timesteps=2048, validations=2, verbose=0)
    assert s["trials"] == 2 and s["seeds"] == [0, 4] and s["ray"]["cpus"] == 2
    with open(out / "trials.csv") as f:
        trials = list(csv.DictReader(f))
    assert sorted(int(t["seed"]) for t in trials) == [0, 4]
    scores = [float(t["best_score"]) for t in trials]
    assert all(math.isfinite(x) for x in scores) and scores[0] != scores[1]  # two seeds, two results
    assert float(s["best_trial"]["best_score"]) == min(scores)
    table = (out / "results.md").read_text()
    assert "| 1 | net=16 | 2 |" in table
    for f in ("configs.csv", "learning_curves.png", "seeds.png", "tune.json"):
        assert (out / f).is_file(), f
    # the best trial's checkpoint, where training.evaluate loads it
    best = out / "best"
    for f in ("model.zip", "vecnormalize.pkl", "run.json"):
        assert (best / f).is_file(), f
    run = json.loads((best / "run.json").read_text())
    assert run["config"]["seed"] == int(s["best_trial"]["seed"])
    assert run["config"]["env_threads"] == 1 and run["config"]["torch_threads"] == 1  # the trial's 1 CPU
    assert run["config"]["policy_kwargs"]["net_arch"] == {"pi": [16, 16], "vf": [16, 16]}
    assert run["env_steps"] >= 2048
    policy = sb3_policy.SB3Policy(best / "model.zip")
    assert policy.vecnormalize is not None and policy.env_kwargs["overrides"] == {"clock_frequency": 0.675}
    a = policy(np.zeros((3, 25), np.float32), 0.0)
    assert a.shape == (3, 8) and set(np.unique(a)) <= {0, 1}


def test_tune_rejects_bad_search_keys():
    with pytest.raises(ValueError, match="unknown search key 'gamma'"):
        tune.param_space([0], {"gamma": [0.99]}, 0)
    over = tune.trial_overrides(
        {"seed": 3, "n_steps": 125, "net": 32}, {"n_envs": 32, "n_steps": 250, "batch_size": 2000}
    )
    assert over["batch_size"] == 1000 and over["seed"] == 3  # 4 minibatches per rollout, as the base config
    # 4 validations of 240k steps in rollouts of 8000: every 8 rollouts, 256k steps in all
    assert tune.validation_schedule(240_000, 8000, 4) == (64_000, 256_000)
    with pytest.raises(ValueError, match="validations"):
        tune.validation_schedule(1000, 100, 0)


# ---------------------------------------------------------------------------------------------
# RLlib


def test_rllib_env_creator():
    env = rllib.env_creator({"env_id": "SoftSnake-v0", "episode_seconds": 2.0})
    assert isinstance(env.action_space, gym.spaces.MultiDiscrete) and env.action_space.nvec.tolist() == [2] * 8
    obs, _ = env.reset(seed=0)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert obs.shape == (25,) and math.isfinite(r) and "reward_progress" in info
    gait = rllib.env_creator({"env_id": "SoftSnakeGait-v0"})
    assert isinstance(gait.action_space, gym.spaces.Box)  # not wrapped
    with pytest.raises(ValueError, match="env_id must be one of"):
        rllib.env_creator({"env_id": "Snake-v9"})
    with pytest.raises(ValueError, match="is 'SoftSnakeGoal-v0', but this RLlib env name is 'SoftSnake-v0'"):
        rllib.env_creator({"env_id": "SoftSnakeGoal-v0"}, env_id="SoftSnake-v0")
    # a seed in env_config reaches every sub-env of a runner alike: RLlib's seed is the way
    with pytest.raises(ValueError, match=r"env_config takes no 'seed'.*config.debugging\(seed=...\)"):
        rllib.env_creator({"seed": 0})
    with pytest.raises(ValueError, match="seed must be a non-negative int"):
        env.reset(seed=-1)
    # the Gymnasium class handed an env_config (RLlib's class convention) names the class to use
    with pytest.raises(TypeError, match=r"task must be a str or None, got dict.*softsnake.rllib.SoftSnakeEnv"):
        ss.envs.SoftSnakeEnv({"episode_seconds": 2.0})


def _rllib_config(mode="sync", seed=7, env="SoftSnake-v0", num_envs=2):
    from ray.rllib.algorithms.ppo import PPOConfig

    config = (
        PPOConfig()
        .environment(env, env_config={"episode_seconds": 2.0})
        .env_runners(
            num_env_runners=2, num_envs_per_env_runner=num_envs, rollout_fragment_length=16, gym_env_vectorize_mode=mode
        )
        .training(train_batch_size_per_learner=64, minibatch_size=32, num_epochs=1, lr=3e-4)
        .rl_module(model_config={"fcnet_hiddens": [16, 16]})
    )
    return config.debugging(seed=seed) if seed is not None else config


def _runner_snakes(config, worker_index):
    """The snakes (randomised models as TOML) of the sub-envs of env runner ``worker_index``
    of ``config``, built in this process by RLlib's own SingleAgentEnvRunner, after its
    first (seeded) reset."""
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    runner = SingleAgentEnvRunner(config=config, worker_index=worker_index, num_workers=config.num_env_runners)
    try:
        runner.sample(num_timesteps=4, random_actions=True)  # episodes are 40 steps: still the first snakes
        return _snakes(runner.env.unwrapped)
    finally:
        runner.stop()


def _snakes(env):
    """The current randomised model of each sub-env of an env runner's vector env, as TOML."""
    if hasattr(env, "envs"):  # Gymnasium's SyncVectorEnv of single envs
        return [e.unwrapped.batch.env_model_toml(0) for e in env.envs]
    return [env.batch.env_model_toml(i) for i in range(env.num_envs)]  # one SoftSnakeVectorEnv


def test_rllib_every_sub_env_of_every_runner_draws_its_own_snakes(local_ray):
    assert "SoftSnake-v0" in rllib.register()
    config = _rllib_config()
    algo = config.build_algo()
    try:
        result = algo.train()  # 2 remote runners x 2 sub-envs x 16 steps
        assert result["env_runners"]["num_env_steps_sampled_lifetime"] >= 64

        def snakes(runner):  # nested: pickled by value to the runner actors
            env = runner.env.unwrapped
            return runner.worker_index, [e.unwrapped.batch.env_model_toml(0) for e in env.envs]

        remote = dict(algo.env_runner_group.foreach_env_runner(snakes, local_env_runner=False))
    finally:
        algo.stop()
    assert sorted(remote) == [1, 2] and all(len(m) == 2 for m in remote.values())
    every = remote[1] + remote[2]
    assert len(set(every)) == 4  # RLlib's seeds S + w + i alone repeat across runners
    # the same seed gives the same snakes again, runner by runner, sub-env by sub-env
    for w in (1, 2):
        assert _runner_snakes(config, w) == remote[w]
    # another seed, other snakes (RLlib's seed + w and Gymnasium's + i make seeds 7 and 8 share
    # snakes shifted by one sub-env); no seed: distinct snakes from entropy
    assert set(_runner_snakes(_rllib_config(seed=1007), 1)).isdisjoint(every)
    unseeded = _runner_snakes(_rllib_config(seed=None, num_envs=3), 1)
    assert len(set(unseeded)) == 3 and set(unseeded).isdisjoint(every)


def test_rllib_vector_entry_point_steps_one_batch_per_runner(local_ray):
    from ray.rllib.algorithms.ppo import PPOConfig

    rllib.register()
    config = _rllib_config(mode="vector_entry_point", num_envs=3)
    per_runner = {w: _runner_snakes(config, w) for w in (1, 2)}
    every = [m for models in per_runner.values() for m in models]
    assert len(every) == 6 and len(set(every)) == 6
    assert _runner_snakes(config, 1) == per_runner[1]  # the same seed, the same snakes
    unseeded = _runner_snakes(_rllib_config(mode="vector_entry_point", seed=None, num_envs=3), 1)
    assert len(set(unseeded)) == 3 and set(unseeded).isdisjoint(every)
    # RLlib's class convention in this mode: RLlib calls the class with num_envs
    vector = rllib.SoftSnakeEnv({"num_envs": 3, "episode_seconds": 2.0})
    assert isinstance(vector.unwrapped, ss.envs.SoftSnakeVectorEnv) and vector.num_envs == 3
    vector.reset(seed=7 + 1)
    assert _snakes(vector.unwrapped) == per_runner[1]  # RLlib resets runner 1 with seed 7 + 1
    vector.close()
    with pytest.raises(ValueError, match="RLlib's env runners need next-step autoreset.*autoresets SameStep"):
        rllib.env_creator({"num_envs": 2, "autoreset_mode": gym.vector.AutoresetMode.SAME_STEP})
    # PPO trains on it: one SoftSnakeVectorEnv per runner (here the local one), MultiDiscrete actions
    local = (
        PPOConfig()
        .environment("SoftSnake-v0", env_config={"episode_seconds": 2.0})
        .env_runners(
            num_env_runners=0,
            num_envs_per_env_runner=4,
            rollout_fragment_length=32,
            gym_env_vectorize_mode="vector_entry_point",
        )
        .training(train_batch_size_per_learner=128, minibatch_size=64, num_epochs=1)
        .rl_module(model_config={"fcnet_hiddens": [16, 16]})
        .debugging(seed=0)
    )
    algo = local.build_algo()
    try:
        env = algo.env_runner.env.unwrapped
        assert isinstance(env, ss.envs.SoftSnakeVectorEnv) and env.num_envs == 4
        assert algo.env_runner.env.single_action_space == gym.spaces.MultiDiscrete([2] * 8)
        for _ in range(2):
            result = algo.train()
            assert math.isfinite(result["learners"]["default_policy"]["total_loss"])
        assert result["env_runners"]["num_env_steps_sampled_lifetime"] >= 256
        assert result["env_runners"]["num_episodes_lifetime"] >= 4  # 40-step episodes ended and restarted
        assert len(set(_snakes(env))) == 4
    finally:
        algo.stop()


def test_rllib_class_convention(local_ray):
    from ray.rllib.algorithms.ppo import PPOConfig

    config = (
        PPOConfig()
        .environment(rllib.SoftSnakeEnv, env_config={"env_id": "SoftSnakeGoal-v0", "episode_seconds": 2.0})
        .env_runners(num_env_runners=0, num_envs_per_env_runner=2, rollout_fragment_length=32)
        .training(train_batch_size_per_learner=64, minibatch_size=32, num_epochs=1)
        .rl_module(model_config={"fcnet_hiddens": [16, 16]})
        .debugging(seed=3)
    )
    algo = config.build_algo()
    try:
        result = algo.train()
        assert math.isfinite(result["learners"]["default_policy"]["total_loss"])
        env = algo.env_runner.env.unwrapped
        assert [e.unwrapped.task for e in env.envs] == ["goal", "goal"]
        assert len(set(_snakes(env))) == 2
    finally:
        algo.stop()


def test_rllib_ppo_takes_training_iterations(local_ray):
    from ray.rllib.algorithms.ppo import PPOConfig

    assert "SoftSnake-v0" in rllib.register()
    config = (
        PPOConfig()
        .environment("SoftSnake-v0", env_config={"episode_seconds": 2.0})
        .env_runners(num_env_runners=0, rollout_fragment_length=64)
        .training(train_batch_size_per_learner=128, minibatch_size=64, num_epochs=1, lr=3e-4)
        .rl_module(model_config={"fcnet_hiddens": [16, 16]})
        .debugging(seed=0)
    )
    algo = config.build_algo()
    try:
        steps = []
        for _ in range(2):
            result = algo.train()
            steps.append(result["env_runners"]["num_env_steps_sampled_lifetime"])
            learner = result["learners"]["default_policy"]
            assert math.isfinite(learner["total_loss"])
        assert steps[0] >= 128 and steps[1] >= steps[0] + 128
        assert result["env_runners"]["num_episodes_lifetime"] >= 1  # 2 s episodes of 40 steps ended
    finally:
        algo.stop()
