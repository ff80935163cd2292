"""SB3 parity: share_features_extractor as SAC's (SB3's test_cnn.py pattern), train/* keys recorded in train()."""

import copy

import pytest
import torch as th
from stable_baselines3.common.envs import FakeImageEnv

from sb3_frpo import FRPO


def params_should_match(params, other_params):
    for param, other_param in zip(params, other_params, strict=False):
        assert th.allclose(param, other_param)


def params_should_differ(params, other_params):
    for param, other_param in zip(params, other_params, strict=False):
        assert not th.allclose(param, other_param)


@pytest.mark.parametrize("discrete", [False, True])
@pytest.mark.parametrize("fused_critic", [True, False])
@pytest.mark.parametrize("share_features_extractor", [True, False])
def test_features_extractor_target_net(share_features_extractor, fused_critic, discrete):
    """SB3's tests/test_cnn.py::test_features_extractor_target_net, with FRPO's value network as well."""
    if discrete and not fused_critic:
        pytest.skip("Discrete critics are always batched")
    env = FakeImageEnv(screen_height=40, screen_width=40, n_channels=1, discrete=discrete)
    policy_kwargs = dict(
        features_extractor_kwargs=dict(features_dim=32),
        share_features_extractor=share_features_extractor,
        fused_critic=fused_critic,
    )
    kwargs = dict(buffer_size=250, learning_starts=100, batch_size=32, policy_kwargs=policy_kwargs)
    model = FRPO("CnnPolicy", env, policy_actions="replay", seed=0, **kwargs)
    policy = model.policy
    if share_features_extractor:
        assert id(policy.actor.features_extractor) == id(policy.critic.features_extractor)
        assert id(policy.actor.features_extractor) == id(policy.value_net.features_extractor)
        names = {id(p) for g in policy.optimizer.param_groups if g["name"] != "actor" for p in g["params"]}
        assert not names & {id(p) for p in policy.actor.features_extractor.parameters()}  # the actor's to train
    else:
        assert id(policy.actor.features_extractor) != id(policy.critic.features_extractor)
        assert id(policy.value_net.features_extractor) != id(policy.critic.features_extractor)
    for online, target in ((policy.critic, policy.critic_target), (policy.value_net, policy.value_target)):
        assert id(online.features_extractor) != id(target.features_extractor)  # the targets keep their own copy
        params_should_match(online.parameters(), target.parameters())

    model.learn(200)
    params_should_differ(model.critic.parameters(), model.critic_target.parameters())

    # Re-initialize and collect some random data (no gradient step: 10 < learning_starts)
    model = FRPO("CnnPolicy", env, policy_actions="replay", seed=0, **copy.deepcopy(kwargs)).learn(10)
    original_param = copy.deepcopy(list(model.critic.parameters()))
    original_target_param = copy.deepcopy(list(model.critic_target.parameters()))
    model.tau = 0.0  # no copy to the targets
    model.train(gradient_steps=1, batch_size=32)
    params_should_match(original_target_param, model.critic_target.parameters())
    # the critic moved (with a shared extractor, the extractor is moved by the actor's loss)
    params_should_differ(original_param, model.critic.parameters())
    original_param = copy.deepcopy(list(model.critic.parameters()))
    model.lr_schedule = lambda _: 0.0
    model.tau = 0.01
    model.train(gradient_steps=1, batch_size=32)
    params_should_differ(original_target_param, model.critic_target.parameters())
    params_should_match(original_param, model.critic.parameters())


def test_shared_extractor_is_trained_by_the_actor_only():
    env = FakeImageEnv(screen_height=40, screen_width=40, n_channels=1, discrete=False)
    model = FRPO(
        "CnnPolicy",
        env,
        policy_actions="replay",
        seed=0,
        buffer_size=250,
        learning_starts=50,
        batch_size=16,
        policy_kwargs=dict(share_features_extractor=True, features_extractor_kwargs=dict(features_dim=32)),
    )
    model.learn(60)
    data = model.replay_buffer.sample(16)
    model.policy.optimizer.zero_grad(set_to_none=True)
    (model.critic(data.observations, data.actions)[0].sum() + model.value_net(data.observations).sum()).backward()
    assert all(p.grad is None for p in model.actor.features_extractor.parameters())  # no gradient from Q or V
    model.policy.optimizer.zero_grad()
    before = copy.deepcopy(list(model.actor.features_extractor.parameters()))
    model.train(gradient_steps=1, batch_size=16)
    params_should_differ(before, model.actor.features_extractor.parameters())  # the actor's loss moves it


@pytest.mark.parametrize("policy_actions", ["replay", "policy"])
def test_train_records_n_updates_without_an_episode_end(policy_actions):
    """SB3's test_run.py::test_offpolicy_multi_env reads train/n_updates after learn(): train() records it."""
    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        policy_actions=policy_actions,
        learning_starts=100,
        seed=0,
        policy_kwargs=dict(net_arch=[32]),
    )
    model.learn(150)  # Pendulum's episodes last 200 steps: no episode ended, so no log dump happened
    values = model.logger.name_to_value
    assert values["train/n_updates"] == model._n_updates > 0
    assert "train/learning_rate" in values
