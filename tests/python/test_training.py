"""The training package: a tiny PPO run (with a resume) and the evaluation end
to end, the committed policy against the open-loop gait on held-out snakes,
the baselines, the configs and the evaluation's command-line contract."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import stable_baselines3  # noqa: F401  (a test dependency: missing, the suite fails)
import yaml  # noqa: F401  (a test dependency: missing, the suite fails)

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `pytest` alone does not put the repository root on the path
    sys.path.insert(0, str(REPO))

from training import baselines, config, evaluate, sb3_policy, seeds, train  # noqa: E402

CONTRACT_KEYS = ("heading_drift_deg_per_m", "lateral_deviation_m", "speed_mm_s", "valve_switches_per_s")

TINY = """
SoftSnake-v0:
  n_envs: 4
  n_timesteps: 1024
  policy: MlpPolicy
  n_steps: 128
  batch_size: 256
  n_epochs: 2
  learning_rate: lin_3e-4
  policy_kwargs: "dict(net_arch=[16, 16], activation_fn=nn.Tanh)"
  normalize: true
  env_kwargs:
    episode_seconds: 5.0
    overrides: {clock_frequency: 0.675}
  seed: 7
  checkpoint_freq: 512
  eval_freq: 512
  eval_episodes: 2
  eval_seconds: 4.0
"""


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    cfg = d / "tiny.yaml"
    cfg.write_text(TINY)
    out = d / "run"
    run = train.train(cfg, out, progress_bar=False)
    return cfg, out, run


def test_tiny_training_writes_model_stats_and_run_json(tiny_run):
    cfg, out, run = tiny_run
    for f in ("model.zip", "vecnormalize.pkl", "run.json", "monitor.csv", "validation.csv", "learning_curve.png"):
        assert (out / f).is_file(), f
    assert any((out / "tb").iterdir())
    assert sorted(p.name for p in (out / "checkpoints").glob("*.zip"))
    saved = json.loads((out / "run.json").read_text())
    assert saved["env_steps"] == run["env_steps"] >= 1024
    assert saved["seeds"]["seed"] == 7 and saved["seeds"]["training_streams"] == [[7, 10]]
    assert saved["seeds"]["held_out_from"] == seeds.HELD_OUT_MIN
    assert 0.0 < saved["env_time_fraction"] < 1.0 and saved["wall_time_s"] > 0
    assert saved["env_core_time_fraction"] <= saved["env_time_fraction"]
    assert {"python", "stable_baselines3", "torch", "softsnake"} <= set(saved["versions"])
    assert saved["env_kwargs"]["overrides"] == {"clock_frequency": 0.675}
    assert len(saved["validation"]) >= 1


def test_resume_continues_from_the_checkpoint(tiny_run):
    cfg, out, run = tiny_run
    again = train.train(cfg, out, timesteps=1536, resume=True, progress_bar=False)
    assert again["env_steps"] >= 1536
    assert len(again["segments"]) == 2 and again["segments"][1]["start_steps"] == run["env_steps"]
    # a resumed block draws new snake streams, still in the training range
    assert again["seeds"]["training_streams"] == [[7, 10], [11, 14]]


def test_evaluation_end_to_end(tiny_run, tmp_path):
    _, out, _ = tiny_run
    summary = evaluate.evaluate(
        [str(out / "model.zip"), "open-loop", "heading-controller"],
        episodes=3,
        seed=20000,
        out=tmp_path,
        episode_seconds=8.0,
        gif=True,
        gif_seconds=1.0,
    )
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["seeds"] == [20000, 20002] and saved["task"] == "straight"
    assert len(saved["policies"]) == 3 and set(saved["policies"]) == set(summary["policies"])
    for r in saved["policies"].values():
        for k in CONTRACT_KEYS:
            assert np.isfinite(r[k]["mean"]) and np.isfinite(r[k]["std"]), k
    assert str(out / "model.zip") in saved["targets"]
    for f in (
        "summary.md",
        "summary.csv",
        "per_snake.csv",
        "trajectories.png",
        "heading.png",
        "curvatures.png",
        "learning_curve.png",
        "gait_open-loop.gif",
        "gait_heading-controller.gif",
        "gait_run.gif",
    ):
        assert (tmp_path / f).is_file(), f
    assert (tmp_path / "per_snake.csv").read_text().count("\n") == 1 + 3 * 3


def test_committed_policy_meets_the_drift_target_on_held_out_snakes(tmp_path):
    # the target: at most 3 deg/m of heading drift, on 20 held-out snakes for the
    # task's 120 s episodes (the README's table: 0.71 +- 0.56 on 50)
    assert sb3_policy.COMMITTED_POLICY.is_file()
    assert (sb3_policy.COMMITTED_POLICY.parent / "vecnormalize.pkl").is_file()
    summary = evaluate.evaluate(
        [str(sb3_policy.COMMITTED_POLICY), "open-loop"],
        episodes=20,
        seed=seeds.DEFAULT_EVAL_SEED,
        out=tmp_path,
        episode_seconds=120.0,
        gif=False,
        plots=False,
    )
    pol = summary["policies"][str(sb3_policy.COMMITTED_POLICY)]
    ol = summary["policies"]["open-loop"]
    drift, ol_drift = pol["heading_drift_deg_per_m"]["mean"], ol["heading_drift_deg_per_m"]["mean"]
    print(f"committed policy: {drift:.2f} deg/m, {pol['speed_mm_s']['mean']:.1f} mm/s; open loop {ol_drift:.1f} deg/m")
    assert drift <= 3.0
    assert drift < ol_drift
    assert pol["speed_mm_s"]["mean"] > ol["speed_mm_s"]["mean"]


def test_square_wave_matches_the_package_gait_and_the_controller_steers():
    from softsnake.envs import SquareWaveGaitPolicy

    ref = SquareWaveGaitPolicy(5, 0.05, 0.675)
    ol = baselines.OpenLoopPolicy(0.675)
    ol.reset(2)
    for k in range(60):
        a = ol(np.zeros((2, 25), np.float32), k * 0.05)
        np.testing.assert_array_equal(a[0], ref())
    # a positive duty shift opens the right chambers longer (kappa > 0: turns left)
    v = baselines.square_wave_valves(0.3, np.array([0.675, 0.675]), np.array([0.0, 0.5]))
    assert v[1, 1::2].sum() >= v[0, 1::2].sum() and v[1, 0::2].sum() <= v[0, 0::2].sum()
    names = [f"x{i}" for i in range(25)]
    names[11], names[12], names[13] = "sin_heading_error", "cos_heading_error", "lateral_offset"
    hc = baselines.HeadingController(names, frequency=0.675, kp=1.0, filter_tau=0.0)
    obs = np.zeros((2, 25), np.float32)
    obs[:, 12] = np.cos(0.2)
    obs[:, 11] = [np.sin(0.2), -np.sin(0.2)]  # target left of the heading, then right
    hc(obs, 0.0)
    assert hc.bias_history[-1][0] > 0 > hc.bias_history[-1][1]


def test_committed_baselines_and_configs_load():
    params = baselines.load_baselines()
    assert 0.4 <= params["open_loop"]["frequency_hz"] <= 1.0
    assert {"kp", "kd", "los_delta", "filter_tau", "frequency"} <= set(params["heading_controller"])
    for cfg in sorted((REPO / "training" / "configs").glob("*.yaml")):
        env_id, hp = config.load_config(cfg)
        assert env_id in config.TASK_OF_ID, cfg
        kw = config.ppo_kwargs(config.TrainConfig.from_hyperparameters(env_id, hp))
        assert kw["n_steps"] * hp["n_envs"] % kw["batch_size"] == 0, cfg
        seeds.check_training_seeds(int(hp.get("seed", 0)), int(hp["n_envs"]))
    names = {p.stem for p in (REPO / "training" / "configs").glob("*.yaml")}
    assert {"straight", "goal", "speed", "straight_short"} <= names


def test_seed_ranges_do_not_overlap():
    assert seeds.TRAIN_SEEDS[1] <= seeds.TUNING_SEEDS[0] < seeds.TUNING_SEEDS[1] <= seeds.VALIDATION_SEEDS[0]
    assert seeds.VALIDATION_SEEDS[1] <= seeds.HELD_OUT_MIN <= seeds.DEFAULT_EVAL_SEED
    with pytest.raises(ValueError, match="overlap"):
        seeds.check_held_out(9999, 5)
    with pytest.raises(ValueError, match="training streams"):
        seeds.check_training_seeds(8990, 32)


def test_evaluate_command_line_contract(tmp_path):
    out = tmp_path / "cli"
    cmd = [
        sys.executable,
        "-m",
        "training.evaluate",
        "--policy",
        "open-loop",
        "--policy",
        "heading-controller",
        "--task",
        "straight",
        "--episodes",
        "2",
        "--seed",
        "12345",
        "--out",
        str(out),
        "--episode-seconds",
        "6",
        "--no-gif",
    ]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    saved = json.loads((out / "summary.json").read_text())
    assert list(saved["policies"]) == ["open-loop", "heading-controller"]
    assert saved["episodes"] == 2 and saved["seed"] == 12345
    for r in saved["policies"].values():
        assert set(CONTRACT_KEYS) <= set(r)
    for f in ("summary.md", "summary.csv", "trajectories.png", "heading.png", "curvatures.png"):
        assert (out / f).is_file(), f
    bad = subprocess.run(
        cmd[:-7] + ["--seed", "5", "--out", str(tmp_path / "bad")],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and "10000" in bad.stderr
    helptext = subprocess.run(
        [sys.executable, "-m", "training.evaluate", "--help"], cwd=REPO, capture_output=True, text=True, timeout=60
    ).stdout
    for arg in ("--policy", "--task", "--episodes", "--seed", "--out"):
        assert arg in helptext


def test_ppo_learns_to_hold_the_heading_from_scratch(tmp_path):
    """Learning, shown: the main job's training (training/configs/straight_short.yaml,
    480k steps from scratch; about 30 s on an idle 2-core machine) against the
    same network untrained (its initial weights, the trained observation
    normalisation) and the open-loop gait, on the same held-out snakes."""
    from stable_baselines3 import PPO

    from softsnake.sb3 import SoftSnakeVecEnv

    cfg_path = REPO / "training" / "configs" / "straight_short.yaml"
    out = tmp_path / "run"
    train.train(cfg_path, out, progress_bar=False, overrides={"checkpoint_freq": 0, "eval_freq": 0})
    env_id, hp = config.load_config(cfg_path)
    cfg = config.TrainConfig.from_hyperparameters(env_id, hp)
    untrained = tmp_path / "untrained"
    untrained.mkdir()
    env = SoftSnakeVecEnv(num_envs=1, seed=0)
    PPO(cfg.policy, env, seed=cfg.seed, device="cpu", **config.ppo_kwargs(cfg)).save(untrained / "model.zip")
    env.close()
    for f in ("vecnormalize.pkl", "run.json"):
        (untrained / f).write_bytes((out / f).read_bytes())
    trained_name, untrained_name = str(out / "model.zip"), str(untrained / "model.zip")
    summary = evaluate.evaluate(
        [trained_name, untrained_name, "open-loop"],
        episodes=10,
        seed=seeds.DEFAULT_EVAL_SEED,
        out=tmp_path / "eval",
        episode_seconds=40.0,
        gif=False,
        plots=False,
    )
    drift = {k: summary["policies"][k]["heading_drift_deg_per_m"]["mean"] for k in (trained_name, untrained_name)}
    ol = summary["policies"]["open-loop"]["heading_drift_deg_per_m"]["mean"]
    print(f"drift: trained {drift[trained_name]:.2f}, untrained {drift[untrained_name]:.1f}, open loop {ol:.1f} deg/m")
    assert drift[trained_name] <= drift[untrained_name] / 5
    assert drift[trained_name] < ol
