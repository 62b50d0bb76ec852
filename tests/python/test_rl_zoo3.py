"""rl-baselines3-zoo runs the environments its documented way: ``python -m
rl_zoo3.train`` with ``--gym-packages softsnake`` and the project's hyperparameter
file (``training/configs/rl_zoo3/ppo.yml``, the zoo's ``hyperparams/ppo.yml``
format), a few thousand steps into a temporary folder, then ``python -m
rl_zoo3.enjoy`` on the saved model. rl-zoo3 is a test dependency (``pip install
-e .[test]``): without it these tests fail."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
if str(REPO) not in sys.path:  # `pytest` alone does not put the repository root on the path
    sys.path.insert(0, str(REPO))

from training import config as train_config  # noqa: E402

ZOO_PPO = REPO / "training" / "configs" / "rl_zoo3" / "ppo.yml"

#: The keys that only training.train reads (the zoo takes the seed and the threads on
#: its command line, and validates with its own --eval-freq).
TRAIN_ONLY = {
    "seed",
    "checkpoint_freq",
    "eval_freq",
    "eval_episodes",
    "eval_seconds",
    "torch_threads",
    "env_threads",
    "env_spin_wait",
}


def test_zoo_hyperparameters_are_the_training_configs():
    zoo = yaml.safe_load(ZOO_PPO.read_text())
    assert set(zoo) == {"SoftSnake-v0", "SoftSnakeGoal-v0", "SoftSnakeSpeed-v0"}
    assert TRAIN_ONLY <= set(train_config.OWN_KEYS)
    for task in ("straight", "goal", "speed"):
        env_id, hp = train_config.load_config(REPO / "training" / "configs" / f"{task}.yaml")
        assert zoo[env_id] == {k: v for k, v in hp.items() if k not in TRAIN_ONLY}, env_id


def _run(module: str, *args: str, cwd: Path) -> str:
    cmd = [sys.executable, "-m", module, "--algo", "ppo", "--env", "SoftSnake-v0", "--gym-packages", "softsnake"]
    res = subprocess.run(
        [*cmd, *args], cwd=cwd, capture_output=True, text=True, timeout=600, env={**os.environ, "MPLBACKEND": "Agg"}
    )
    assert res.returncode == 0, f"{module} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}"
    return res.stdout


def test_rl_zoo3_train_then_enjoy(tmp_path):
    # a test dependency: missing, this test fails. Not imported here: importing
    # rl_zoo3 replaces Gymnasium's TimeLimit for the whole process (its
    # gym_patches add "TimeLimit.truncated" to infos), which later tests would see
    assert importlib.util.find_spec("rl_zoo3") is not None, "rl_zoo3 is not installed"

    logs = tmp_path / "logs"
    # the file's hyperparameters, made small: 4 envs x 256 steps x 2 rollouts, 5 s episodes
    out = _run(
        "rl_zoo3.train",
        "--conf-file",
        str(ZOO_PPO),
        "-f",
        str(logs),
        "-n",
        "2048",
        "--seed",
        "0",
        "--num-threads",
        "1",
        "--eval-freq",
        "-1",
        "-params",
        "n_envs:4",
        "n_steps:256",
        "batch_size:256",
        "n_epochs:2",
        "--env-kwargs",
        "episode_seconds:5.0",
        cwd=tmp_path,
    )
    assert re.search(r"total_timesteps\s*\|\s*2048", out), out[-2000:]
    run = logs / "ppo" / "SoftSnake-v0_1"
    for f in ("SoftSnake-v0.zip", "SoftSnake-v0/vecnormalize.pkl", "SoftSnake-v0/config.yml", "0.monitor.csv"):
        assert (run / f).is_file(), f
    # the zoo trained with the file's hyperparameters and the command line's changes
    saved = dict(yaml.load((run / "SoftSnake-v0" / "config.yml").read_text(), Loader=yaml.UnsafeLoader))
    assert saved["gamma"] == 0.995 and saved["learning_rate"] == "lin_3e-4" and saved["normalize"] is True
    assert saved["n_envs"] == 4 and saved["n_steps"] == 256 and saved["env_kwargs"] == {"episode_seconds": 5.0}
    episodes = (run / "0.monitor.csv").read_text().splitlines()[2:]  # after the header lines
    assert len(episodes) == 512 // 100 and all(line.split(",")[1] == "100" for line in episodes)
    # enjoy loads the model, its VecNormalize statistics and the saved env_kwargs
    enjoy = ("-f", str(logs), "--exp-id", "1", "--no-render", "-n", "300", "--num-threads", "1")
    out = _run("rl_zoo3.enjoy", *enjoy, cwd=tmp_path)
    assert "Loading running average" in out
    assert re.findall(r"Episode Length (\d+)", out) == ["100", "100", "100"]
    assert re.search(r"3 Episodes\nMean reward: -?\d", out), out[-2000:]
