"""RL clients run the environments their own documented way, a few thousand
steps each: torchrl (``GymEnv`` batched, ``GymWrapper`` over the native vector
environment), skrl (its Gymnasium wrapper and default trainer, on the
MultiDiscrete view) and a CleanRL-style PPO loop over ``gym.make_vec`` with
Gymnasium's vector wrappers. The clients are test dependencies: a missing one
fails these tests."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.vector import AutoresetMode
from torch import nn

import softsnake  # noqa: F401  (registers the ids)


@pytest.fixture(autouse=True)
def one_torch_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_torchrl_gym_env_batched_reads_the_flat_infos():
    from torchrl.envs import GymEnv  # noqa: PLC0415

    # AsyncVectorEnv children (spawned) import softsnake through the "module:id" form
    env = GymEnv("softsnake:SoftSnake-v0", num_envs=4, episode_seconds=1.0)
    assert env.batch_size == torch.Size([4])
    td = env.rollout(500, break_when_any_done=False)  # 2,000 steps, 100 episode ends
    assert td.batch_size == torch.Size([4, 500])
    nxt = td["next"]
    assert int(nxt["done"].sum()) == 4 * 25 and int(nxt["truncated"].sum()) == 100
    # the weighted terms sum to the reward (at the episode ends torchrl carries the
    # info of its own next-step reset of Gymnasium's AsyncVectorEnv instead)
    terms = sum(nxt[f"reward_{t}"] for t in ("progress", "lateral", "heading", "switching", "goal"))
    going = ~nxt["done"][..., 0]
    torch.testing.assert_close(terms.float()[going], nxt["reward"][..., 0][going], rtol=1e-5, atol=1e-6)
    assert float(terms[going].abs().sum()) > 0
    assert not nxt["numerical_failure"].any()
    env.close()


@pytest.mark.parametrize("mode", [AutoresetMode.DISABLED, AutoresetMode.SAME_STEP], ids=lambda m: m.value)
def test_torchrl_gym_wrapper_over_the_native_vector_env(mode):
    from torchrl.envs import GymWrapper  # noqa: PLC0415

    # torchrl takes a Gymnasium vector env in disabled (its preferred) or same-step autoreset
    envs = gym.make_vec("SoftSnake-v0", 4, autoreset_mode=mode, episode_seconds=1.0)
    env = GymWrapper(envs)
    assert env.batch_size == torch.Size([4])
    td = env.rollout(500, break_when_any_done=False)
    nxt = td["next"]
    assert int(nxt["done"].sum()) == 100
    # after each end the rollout goes on from the next episode's first observation
    # (the clock group restarts at phase 0: cos 0 = 1)
    ends = nxt["done"][..., 0]
    clock = envs.unwrapped.observation_structure["clock"]
    after = td["observation"][:, 1:][ends[:, :-1]]
    torch.testing.assert_close(after[:, clock], torch.tensor([[0.0, 1.0]]).expand(len(after), 2))
    env.close()


def test_skrl_default_trainer_on_the_multidiscrete_view(tmp_path):
    import skrl  # noqa: PLC0415
    from skrl.agents.torch.base import ExperimentCfg  # noqa: PLC0415
    from skrl.agents.torch.ppo import PPO, PPO_CFG  # noqa: PLC0415
    from skrl.envs.wrappers.torch import wrap_env  # noqa: PLC0415
    from skrl.memories.torch import RandomMemory  # noqa: PLC0415
    from skrl.models.torch import DeterministicMixin, Model, MultiCategoricalMixin  # noqa: PLC0415
    from skrl.trainers.torch import SequentialTrainer  # noqa: PLC0415

    class Policy(MultiCategoricalMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            MultiCategoricalMixin.__init__(self)
            self.net = nn.Sequential(nn.Linear(self.num_observations, 64), nn.Tanh(), nn.Linear(64, 16))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {}

    class Value(DeterministicMixin, Model):
        def __init__(self, observation_space, action_space, device):
            Model.__init__(self, observation_space=observation_space, action_space=action_space, device=device)
            DeterministicMixin.__init__(self)
            self.net = nn.Sequential(nn.Linear(self.num_observations, 64), nn.Tanh(), nn.Linear(64, 1))

        def compute(self, inputs, role=""):
            return self.net(inputs["observations"]), {}

    # skrl has no MultiBinary: the valve actions as MultiDiscrete([2] * 8), natively
    env = wrap_env(
        gym.make_vec("SoftSnake-v0", 4, action_space_type="multidiscrete", episode_seconds=1.0), wrapper="gymnasium"
    )
    assert env.num_envs == 4 and isinstance(env.action_space, gym.spaces.MultiDiscrete)
    memory = RandomMemory(memory_size=16, num_envs=env.num_envs, device=env.device)
    models = {
        "policy": Policy(env.observation_space, env.action_space, env.device),
        "value": Value(env.observation_space, env.action_space, env.device),
    }
    experiment = ExperimentCfg(directory=str(tmp_path), write_interval=0, checkpoint_interval=0)
    agent = PPO(
        models=models,
        memory=memory,
        cfg=PPO_CFG(rollouts=16, experiment=experiment),
        observation_space=env.observation_space,
        action_space=env.action_space,
        device=env.device,
    )
    before = [p.detach().clone() for p in models["policy"].parameters()]
    # the default trainer (not headless: it renders through call("render") every step)
    SequentialTrainer(cfg={"timesteps": 800, "disable_progressbar": True}, env=env, agents=agent).train()
    assert any(not torch.equal(a, b) for a, b in zip(before, models["policy"].parameters()))
    env.close()
    # the trainer's exit hook logs at info level after pytest has closed its streams
    skrl.logger.setLevel("WARNING")


def test_cleanrl_style_ppo_over_make_vec_with_vector_wrappers():
    """CleanRL's ppo_continuous_action.py, its loop as CleanRL writes it, over the
    native vector env (next-step autoreset) and Gymnasium's vector wrappers."""
    num_envs, num_steps, num_iterations = 4, 128, 4  # 2,048 steps
    gamma, gae_lambda, clip_coef, ent_coef, vf_coef, max_grad_norm = 0.99, 0.95, 0.2, 0.0, 0.5, 0.5
    update_epochs, num_minibatches = 4, 4
    batch_size = num_envs * num_steps
    minibatch_size = batch_size // num_minibatches

    envs = gym.make_vec("SoftSnakeGait-v0", num_envs, episode_seconds=2.0)
    envs = gym.wrappers.vector.FlattenObservation(envs)
    envs = gym.wrappers.vector.RecordEpisodeStatistics(envs)
    envs = gym.wrappers.vector.ClipAction(envs)
    envs = gym.wrappers.vector.NormalizeObservation(envs)
    envs = gym.wrappers.vector.TransformObservation(envs, lambda obs: np.clip(obs, -10, 10))
    envs = gym.wrappers.vector.NormalizeReward(envs, gamma=gamma)
    envs = gym.wrappers.vector.TransformReward(envs, lambda reward: np.clip(reward, -10, 10))
    assert isinstance(envs.single_action_space, gym.spaces.Box), "only continuous action space is supported"

    def layer_init(layer, std=np.sqrt(2), bias_const=0.0):  # noqa: B008  (as CleanRL writes it)
        torch.nn.init.orthogonal_(layer.weight, std)
        torch.nn.init.constant_(layer.bias, bias_const)
        return layer

    class Agent(nn.Module):
        def __init__(self, envs):
            super().__init__()
            obs_dim = int(np.array(envs.single_observation_space.shape).prod())
            act_dim = int(np.prod(envs.single_action_space.shape))
            self.critic = nn.Sequential(
                layer_init(nn.Linear(obs_dim, 64)), nn.Tanh(),
                layer_init(nn.Linear(64, 64)), nn.Tanh(),
                layer_init(nn.Linear(64, 1), std=1.0),
            )
            self.actor_mean = nn.Sequential(
                layer_init(nn.Linear(obs_dim, 64)), nn.Tanh(),
                layer_init(nn.Linear(64, 64)), nn.Tanh(),
                layer_init(nn.Linear(64, act_dim), std=0.01),
            )
            self.actor_logstd = nn.Parameter(torch.zeros(1, act_dim))

        def get_value(self, x):
            return self.critic(x)

        def get_action_and_value(self, x, action=None):
            action_mean = self.actor_mean(x)
            action_std = torch.exp(self.actor_logstd.expand_as(action_mean))
            probs = torch.distributions.Normal(action_mean, action_std)
            if action is None:
                action = probs.sample()
            return action, probs.log_prob(action).sum(1), probs.entropy().sum(1), self.critic(x)

    torch.manual_seed(1)
    agent = Agent(envs)
    optimizer = torch.optim.Adam(agent.parameters(), lr=3e-4, eps=1e-5)
    obs = torch.zeros((num_steps, num_envs) + envs.single_observation_space.shape)
    actions = torch.zeros((num_steps, num_envs) + envs.single_action_space.shape)
    logprobs = torch.zeros((num_steps, num_envs))
    rewards = torch.zeros((num_steps, num_envs))
    dones = torch.zeros((num_steps, num_envs))
    values = torch.zeros((num_steps, num_envs))

    episodic_returns = []
    next_obs, _ = envs.reset(seed=1)
    next_obs = torch.Tensor(next_obs)
    next_done = torch.zeros(num_envs)
    for iteration in range(1, num_iterations + 1):  # noqa: B007
        for step in range(num_steps):
            obs[step] = next_obs
            dones[step] = next_done
            with torch.no_grad():
                action, logprob, _, value = agent.get_action_and_value(next_obs)
                values[step] = value.flatten()
            actions[step] = action
            logprobs[step] = logprob
            next_obs, reward, terminations, truncations, infos = envs.step(action.cpu().numpy())
            next_done = np.logical_or(terminations, truncations)
            rewards[step] = torch.tensor(reward).view(-1)
            next_obs, next_done = torch.Tensor(next_obs), torch.Tensor(next_done)
            if "episode" in infos:
                episodic_returns += list(infos["episode"]["r"][infos["_episode"]])

        with torch.no_grad():
            next_value = agent.get_value(next_obs).reshape(1, -1)
            advantages = torch.zeros_like(rewards)
            lastgaelam = 0
            for t in reversed(range(num_steps)):
                if t == num_steps - 1:
                    nextnonterminal = 1.0 - next_done
                    nextvalues = next_value
                else:
                    nextnonterminal = 1.0 - dones[t + 1]
                    nextvalues = values[t + 1]
                delta = rewards[t] + gamma * nextvalues * nextnonterminal - values[t]
                advantages[t] = lastgaelam = delta + gamma * gae_lambda * nextnonterminal * lastgaelam
            returns = advantages + values

        b_obs = obs.reshape((-1,) + envs.single_observation_space.shape)
        b_logprobs = logprobs.reshape(-1)
        b_actions = actions.reshape((-1,) + envs.single_action_space.shape)
        b_advantages = advantages.reshape(-1)
        b_returns = returns.reshape(-1)
        b_values = values.reshape(-1)
        b_inds = np.arange(batch_size)
        for _epoch in range(update_epochs):
            np.random.shuffle(b_inds)  # noqa: NPY002
            for start in range(0, batch_size, minibatch_size):
                mb_inds = b_inds[start : start + minibatch_size]
                _, newlogprob, entropy, newvalue = agent.get_action_and_value(b_obs[mb_inds], b_actions[mb_inds])
                ratio = (newlogprob - b_logprobs[mb_inds]).exp()
                mb_advantages = b_advantages[mb_inds]
                mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)
                pg_loss = torch.max(
                    -mb_advantages * ratio, -mb_advantages * torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef)
                ).mean()
                v_loss = 0.5 * ((newvalue.view(-1) - b_returns[mb_inds]) ** 2).mean()
                loss = pg_loss - ent_coef * entropy.mean() + v_loss * vf_coef
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), max_grad_norm)
                optimizer.step()
        assert torch.isfinite(loss) and torch.isfinite(b_values).all()
    envs.close()
    # 40-step episodes plus next-step's reset step: 12 episodes per snake in 512 steps
    assert len(episodic_returns) == num_envs * (num_steps * num_iterations // 41)
    assert all(np.isfinite(r) for r in episodic_returns)
