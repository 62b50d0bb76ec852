"""tianshou trains on the environments its documented way: PPO (an ``Algorithm``)
with a ``Collector`` over tianshou's own vector env classes (``DummyVectorEnv``
of ``gym.make("SoftSnake-v0")``) and the on-policy trainer, a few thousand steps,
then a test collection with the trained policy. tianshou is a test dependency
(``pip install -e .[test]``): without it this test fails."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import torch

import softsnake  # noqa: F401  (registers the ids)


def bernoulli_from_logits(logits: torch.Tensor) -> torch.distributions.Distribution:
    """One independent Bernoulli per valve: the distribution of ``MultiBinary`` actions."""
    return torch.distributions.Independent(torch.distributions.Bernoulli(logits=logits), 1)


def test_tianshou_ppo_trains_through_collector_and_trainer():
    import tianshou  # noqa: PLC0415  (a test dependency: missing, this test fails)
    from tianshou.algorithm import PPO  # noqa: PLC0415
    from tianshou.algorithm.modelfree.reinforce import ProbabilisticActorPolicy  # noqa: PLC0415
    from tianshou.algorithm.optim import AdamOptimizerFactory  # noqa: PLC0415
    from tianshou.data import Collector, CollectStats, VectorReplayBuffer  # noqa: PLC0415
    from tianshou.env import DummyVectorEnv  # noqa: PLC0415
    from tianshou.trainer import OnPolicyTrainerParams  # noqa: PLC0415
    from tianshou.utils.net.common import Net  # noqa: PLC0415
    from tianshou.utils.net.discrete import DiscreteActor, DiscreteCritic  # noqa: PLC0415

    assert tianshou.__version__ >= "2"
    torch.manual_seed(0)
    make = lambda: gym.make("SoftSnake-v0", episode_seconds=2.0)  # noqa: E731  (40-step episodes)
    env = make()
    assert isinstance(env.action_space, gym.spaces.MultiBinary)
    train_envs = DummyVectorEnv([make for _ in range(4)])
    test_envs = DummyVectorEnv([make for _ in range(2)])
    train_envs.seed(0)
    test_envs.seed(100)
    n_valves = env.action_space.n
    actor = DiscreteActor(
        preprocess_net=Net(state_shape=env.observation_space.shape, hidden_sizes=[32, 32]),
        action_shape=n_valves,
        softmax_output=False,  # logits, one per valve
    )
    critic = DiscreteCritic(preprocess_net=Net(state_shape=env.observation_space.shape, hidden_sizes=[32, 32]))
    policy = ProbabilisticActorPolicy(
        actor=actor,
        dist_fn=bernoulli_from_logits,
        action_space=env.action_space,
        action_scaling=False,
        action_bound_method=None,
    )
    algorithm = PPO(policy=policy, critic=critic, optim=AdamOptimizerFactory(lr=3e-4), gamma=0.99)
    train_collector = Collector[CollectStats](algorithm, train_envs, VectorReplayBuffer(2048, len(train_envs)))
    test_collector = Collector[CollectStats](algorithm, test_envs)
    result = algorithm.run_training(
        OnPolicyTrainerParams(
            training_collector=train_collector,
            test_collector=test_collector,
            max_epochs=2,
            epoch_num_steps=1024,
            collection_step_num_env_steps=512,
            update_step_num_repetitions=2,
            batch_size=128,
            test_step_num_episodes=2,
        )
    )
    assert result.train_step >= 2048 and result.train_episode >= 4 * (512 // 40)  # 4 envs, 40-step episodes
    assert result.test_episode >= 2 and math.isfinite(result.best_reward)
    # the trained policy acts: valve on/off decisions, one episode per test env
    stats = test_collector.collect(n_episode=2, reset_before_collect=True)
    assert stats.n_collected_episodes == 2 and stats.n_collected_steps == 80
    actions = test_collector.buffer.act[: stats.n_collected_steps]
    assert actions.shape[1:] == (n_valves,) and set(np.unique(actions)) <= {0.0, 1.0}
