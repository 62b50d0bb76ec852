"""The Stable-Baselines3 layer: SB3's env checker, the native VecEnv's same-step
autoreset (terminal_observation, TimeLimit.truncated), seeding, VecMonitor and
VecNormalize, the attribute/method plumbing, a tiny PPO run, and SB3's
SubprocVecEnv over the Gymnasium ids."""

from __future__ import annotations

import os
import subprocess
import sys
import warnings

import numpy as np
import pytest
import stable_baselines3  # noqa: F401  (a test dependency: missing, the suite fails)
from stable_baselines3 import PPO  # noqa: E402
from stable_baselines3.common.env_checker import check_env  # noqa: E402
from stable_baselines3.common.monitor import Monitor  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize  # noqa: E402

from softsnake.envs import SoftSnakeEnv, SquareWaveGaitPolicy  # noqa: E402
from softsnake.sb3 import SoftSnakeVecEnv  # noqa: E402

TERMS = ("progress", "lateral", "heading", "switching", "goal")


def valves(rng, n):
    return rng.integers(0, 2, (n, 8)).astype(np.uint8)


@pytest.mark.parametrize("mode", ["valves", "gait"])
def test_sb3_check_env_passes(mode):
    env = SoftSnakeEnv(action_mode=mode, episode_seconds=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 has no complaint about these spaces
        check_env(env, warn=True)


def test_vec_env_basics():
    venv = SoftSnakeVecEnv(num_envs=4, seed=0)
    assert isinstance(venv, VecEnv) and venv.num_envs == 4
    assert venv.observation_space.shape == (25,) and venv.action_space.n == 8
    obs = venv.reset()
    assert obs.shape == (4, 25) and obs.dtype == np.float32
    obs, rew, dones, infos = venv.step(valves(np.random.default_rng(0), 4))
    assert obs.shape == (4, 25) and rew.shape == (4,) and rew.dtype == np.float32 and dones.dtype == bool
    assert len(infos) == 4 and not dones.any()
    for r, info in zip(rew, infos):
        assert set(info) == {"reward_terms", "numerical_failure", "TimeLimit.truncated"}
        assert tuple(info["reward_terms"]) == TERMS
        assert sum(info["reward_terms"].values()) == pytest.approx(r, rel=1e-5, abs=1e-7)
        assert info["numerical_failure"] is False and info["TimeLimit.truncated"] is False
    # float 0/1 actions (what PPO's Bernoulli policy emits) are accepted; others are not
    venv.step(np.ones((4, 8), np.float32))
    with pytest.raises(ValueError, match=r"`actions\[0, 0\]`: 0.5"):
        venv.step(np.full((4, 8), 0.5, np.float32))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 8), np.uint8))
    with pytest.raises(TypeError, match="dtype"):
        venv.step(np.zeros((4, 8), complex))
    with pytest.raises(TypeError, match="colour"):
        SoftSnakeVecEnv(num_envs=2, colour=1)
    gait = SoftSnakeVecEnv(num_envs=2, seed=0, scene="straight_gait")
    assert gait.action_space.shape == (9,)
    gait.reset()
    gait.step(np.zeros((2, 9), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        gait.step(np.full((2, 9), np.nan, np.float32))


def test_terminal_observation_and_time_limit_truncated():
    venv = SoftSnakeVecEnv(num_envs=3, seed=40, episode_seconds=1.0)
    single = [SoftSnakeEnv(episode_seconds=1.0) for _ in range(3)]
    obs = venv.reset()
    for i, env in enumerate(single):
        np.testing.assert_array_equal(env.reset(seed=40 + i)[0], obs[i])
    rng = np.random.default_rng(4)
    for k in range(20):
        a = valves(rng, 3)
        obs, rew, dones, infos = venv.step(a)
        ref = [env.step(a[i]) for i, env in enumerate(single)]
        assert dones.all() == (k == 19) and dones.any() == (k == 19)
        for i in range(3):
            assert rew[i] == np.float32(ref[i][1])
            if k < 19:
                np.testing.assert_array_equal(obs[i], ref[i][0])
                assert "terminal_observation" not in infos[i]
    s = SoftSnakeEnv().observation_structure
    for i in range(3):
        assert infos[i]["TimeLimit.truncated"] is True
        term = infos[i]["terminal_observation"]
        np.testing.assert_array_equal(term, ref[i][0])  # the ended episode's last observation
        np.testing.assert_array_equal(obs[i], single[i].reset()[0])  # the next episode's first
        np.testing.assert_array_equal(obs[i][s["clock"]], [0.0, 1.0])
        assert not np.array_equal(term, obs[i])
    # a termination (numerical failure) is not a time limit
    venv.batch._poison(1)
    _, rew, dones, infos = venv.step(valves(rng, 3))
    assert list(dones) == [False, True, False] and rew[1] == 0.0
    assert infos[1]["numerical_failure"] is True and infos[1]["TimeLimit.truncated"] is False
    assert "terminal_observation" in infos[1] and "terminal_observation" not in infos[0]
    # leaving the arena terminates too
    arena = SoftSnakeVecEnv(num_envs=2, seed=0, overrides={"arena.radius": 0.002}, randomize=False)
    arena.reset()
    gait = SquareWaveGaitPolicy(5, 0.05)
    for _ in range(200):
        _, _, dones, infos = arena.step(np.tile(gait(), (2, 1)))
        if dones.any():
            break
    assert dones.any() and not any(info["TimeLimit.truncated"] for info in infos)


def test_seed_applies_to_the_next_reset_only():
    kw = dict(num_envs=3, overrides={"sensor_noise.kappa": 0.5})
    a = SoftSnakeVecEnv(seed=0, **kw)
    assert a.seed(7) == [7, 8, 9]
    obs7 = a.reset()
    models7 = a.env_method("env_model_toml")
    b = SoftSnakeVecEnv(seed=7, **kw)  # the constructor's seed serves the first reset
    np.testing.assert_array_equal(b.reset(), obs7)
    assert b.env_method("env_model_toml") == models7
    again = a.reset()  # the seeds were used once: the streams go on
    assert not np.array_equal(again, obs7) and a.env_method("env_model_toml") != models7
    a.seed(7)
    np.testing.assert_array_equal(a.reset(), obs7)
    a._seeds = [8, None, 20]  # per-environment seeds (as SB3 stores them)
    mixed = a.reset()
    c = SoftSnakeVecEnv(seed=0, **kw)
    c.seed(7)
    c.reset()
    np.testing.assert_array_equal(mixed[0], c.env_method("reset", seed=8, indices=0)[0])


def test_works_under_vec_monitor_and_vec_normalize():
    raw = SoftSnakeVecEnv(num_envs=4, seed=1, episode_seconds=1.0)
    venv = VecNormalize(VecMonitor(raw), gamma=0.99)
    obs = venv.reset()
    assert obs.shape == (4, 25)
    rng = np.random.default_rng(0)
    returns = np.zeros(4)
    for k in range(25):
        obs, rew, dones, infos = venv.step(valves(rng, 4))
        returns += venv.get_original_reward()
        if k == 19:
            assert dones.all()
            for i, info in enumerate(infos):
                assert info["episode"]["l"] == 20
                assert info["episode"]["r"] == pytest.approx(returns[i], rel=1e-5, abs=1e-6)
                assert info["TimeLimit.truncated"] is True
                assert info["terminal_observation"].shape == (25,)
                assert np.all(np.abs(info["terminal_observation"]) <= venv.clip_obs)
            returns[:] = 0
        else:
            assert not dones.any() and all("episode" not in info for info in infos)
    assert np.all(np.abs(obs) <= venv.clip_obs) and venv.obs_rms.count > 25 * 4
    assert venv.get_attr("episode_steps") == [20] * 4


def test_attribute_and_method_plumbing():
    venv = SoftSnakeVecEnv(num_envs=3, seed=0, render_mode="rgb_array", width=64, height=48)
    assert venv.get_attr("render_mode") == ["rgb_array"] * 3
    assert venv.get_attr("episode_steps", indices=[0, 2]) == [600, 600]
    assert venv.has_attr("obs_names") and not venv.has_attr("no_such_thing")
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_thing")
    assert venv.env_is_wrapped(Monitor) == [False] * 3
    toml = venv.env_method("env_model_toml", indices=[1])
    assert len(toml) == 1 and "n_links = 5" in toml[0]
    states = venv.env_method("render_state")
    assert len(states) == 3 and np.asarray(states[0]["links"]).shape == (5, 2)
    venv.set_attr("my_flag", 3)
    assert venv.get_attr("my_flag") == [3, 3, 3]
    with pytest.raises(ValueError, match="all environments"):
        venv.set_attr("my_flag", 4, indices=[0])
    with pytest.raises(IndexError):
        venv.get_attr("render_mode", indices=[5])
    venv.reset()
    venv.step(np.ones((3, 8), np.uint8))
    images = venv.get_images()
    assert len(images) == 3 and images[0].shape == (48, 64, 3) and images[0].dtype == np.uint8
    tiled = venv.render()
    assert tiled.ndim == 3 and tiled.shape[2] == 3 and tiled.shape[0] >= 48 * 2
    venv.close()
    venv.close()


def test_tiny_ppo_run_completes():
    venv = VecMonitor(SoftSnakeVecEnv(num_envs=8, seed=0, episode_seconds=1.0))
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=64, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=512)
    assert model.num_timesteps >= 512
    assert len(model.ep_info_buffer) > 0  # episodes of 20 steps were completed and logged
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (8, 8)
    gait = PPO("MlpPolicy", SoftSnakeVecEnv(num_envs=8, seed=0, scene="straight_gait"), n_steps=32,
               batch_size=64, n_epochs=1, seed=0, device="cpu")
    gait.learn(total_timesteps=256)
    assert gait.num_timesteps >= 256


def test_spin_wait_and_action_dtypes_change_no_result():
    # the spinning helpers split the batch differently; SB3 hands int64 actions,
    # other code uint8, bool or float arrays: all load the same valve states
    rng = np.random.default_rng(9)
    acts = [valves(rng, 12) for _ in range(45)]  # crosses an episode end (2 s = 40 steps)
    runs = []
    for spin, dtype in [(False, np.uint8), (True, np.int64), (True, bool), (False, np.float64)]:
        venv = SoftSnakeVecEnv(num_envs=12, seed=5, num_threads=2, spin_wait=spin, episode_seconds=2.0)
        assert venv.batch.spin_wait is spin
        venv.reset()
        out = []
        for a in acts:
            obs, rew, dones, infos = venv.step(a.astype(dtype))
            out.append((obs, rew, dones, [i.get("terminal_observation") for i in infos]))
        runs.append(out)
    for other in runs[1:]:
        for (o1, r1, d1, t1), (o2, r2, d2, t2) in zip(runs[0], other):
            np.testing.assert_array_equal(o1, o2)
            np.testing.assert_array_equal(r1, r2)
            np.testing.assert_array_equal(d1, d2)
            for a, b in zip(t1, t2):
                assert (a is None and b is None) or np.array_equal(a, b)
    assert any(d.any() for _, _, d, _ in runs[0])
    with pytest.raises(TypeError, match="spin_wait"):
        SoftSnakeVecEnv(num_envs=2, spin_wait=1)
    # the setting survives pickling
    import pickle  # noqa: PLC0415

    venv = pickle.loads(pickle.dumps(SoftSnakeVecEnv(num_envs=6, num_threads=2, spin_wait=True)))
    assert venv.batch.spin_wait
    venv.close()  # stops the helpers and closes the batch
    assert venv.batch.closed
    with pytest.raises(RuntimeError, match="closed"):
        _ = venv.batch.spin_wait


def test_bad_native_actions_name_the_entry():
    venv = SoftSnakeVecEnv(num_envs=2, seed=0)
    venv.reset()
    bad = np.zeros((2, 8), np.int64)
    bad[1, 3] = 2
    with pytest.raises(ValueError, match=r"`actions\[1, 3\]`: 2 \(allowed: a valve state: 0 \(closed\)"):
        venv.step(bad)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((2, 7), np.int64))
    with pytest.raises(ValueError, match=r"`actions\[0, 0\]`: -1"):
        venv.step(np.full((2, 8), -1, np.int32))
    # a failed step_async leaves nothing to step: the next good step works
    obs, *_ = venv.step(np.ones((2, 8), np.int64))
    assert np.isfinite(obs).all()


def test_infos_without_reward_terms_keep_the_rest_and_the_array_has_them():
    rng = np.random.default_rng(2)
    full = SoftSnakeVecEnv(num_envs=3, seed=8, episode_seconds=1.0)
    lean = SoftSnakeVecEnv(num_envs=3, seed=8, episode_seconds=1.0, info_reward_terms=False)
    full.reset(), lean.reset()
    for k in range(20):
        a = valves(rng, 3)
        o1, r1, d1, i1 = full.step(a)
        o2, r2, d2, i2 = lean.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        for i in range(3):
            assert "reward_terms" not in i2[i]
            assert {k: v for k, v in i1[i].items() if k not in ("reward_terms", "terminal_observation")} == {
                k: v for k, v in i2[i].items() if k != "terminal_observation"
            }
            row = lean.step_reward_terms[i]
            assert list(row) == pytest.approx([i1[i]["reward_terms"][t] for t in TERMS], rel=1e-6)
            assert float(row.sum()) == pytest.approx(float(r2[i]), rel=1e-5, abs=1e-7)
        if k == 19:
            assert d2.all() and all("terminal_observation" in x for x in i2)
    with pytest.raises(ValueError):
        lean.step_reward_terms[0, 0] = 1.0  # a read-only view


# a program that never imports softsnake: SubprocVecEnv's children find the id by the
# "softsnake:" prefix, which makes Gymnasium import softsnake (and so register the ids)
SUBPROC_MODULE_ID = """
import sys
import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

for method in sys.argv[1:]:
    env = make_vec_env("softsnake:SoftSnake-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": method}, env_kwargs={"episode_seconds": 2.0})
    obs, ended = env.reset(), 0
    for _ in range(45):
        obs, rewards, dones, infos = env.step(np.ones((2, 8), np.int8))
        ended += int(dones.sum())
    print(method, obs.shape, ended, env.get_attr("spec")[0].id)
    env.close()
print("softsnake" in sys.modules)
"""

# a script that imports softsnake at module level: the children run the main module's
# imports (spawn) or are forked from a server that did (forkserver), so the bare id works
SUBPROC_SCRIPT = """
import sys
import softsnake  # registers the ids, in this process and in SubprocVecEnv's children
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

if __name__ == "__main__":
    env = make_vec_env("SoftSnake-v0", n_envs=2, vec_env_cls=SubprocVecEnv,
                       vec_env_kwargs={"start_method": sys.argv[1]})
    print(env.reset().shape, env.get_attr("spec")[0].id)
    env.close()
"""


def test_subproc_vec_env_children_find_the_ids(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(
        [sys.executable, "-c", SUBPROC_MODULE_ID, "spawn"],  # spawn: the children inherit nothing
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    # 2 envs x 40-step episodes in 45 steps; the parent never imported softsnake
    assert res.stdout.splitlines() == ["spawn (2, 25) 2 SoftSnake-v0", "False"]
    script = tmp_path / "train.py"
    script.write_text(SUBPROC_SCRIPT)
    # forkserver: SB3's default start method where the platform has it
    res = subprocess.run(
        [sys.executable, str(script), "forkserver"], capture_output=True, text=True, timeout=300, env=env
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.splitlines() == ["(2, 25) SoftSnake-v0"]


def test_the_vecenv_warns_once_when_torch_threads_compete_with_its_own(monkeypatch):
    import torch

    from softsnake.envs import base

    before = torch.get_num_threads()
    try:
        for torch_threads, expect in ((1, False), (4, True), (4, False)):
            torch.set_num_threads(torch_threads)
            if torch_threads == 4 and expect:
                monkeypatch.setattr(base, "_TORCH_WARNED", False)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                env = SoftSnakeVecEnv(num_envs=2, seed=0, num_threads=1)
                env.reset()
                env.close()
            hits = [w for w in caught if "torch.set_num_threads(1)" in str(w.message)]
            # 4 torch threads and 1 core thread are more than any CPU count under 5;
            # the second time, the warning has been given already
            assert len(hits) == (1 if expect and (os.cpu_count() or 1) < 5 else 0), (torch_threads, hits)
    finally:
        torch.set_num_threads(before)
