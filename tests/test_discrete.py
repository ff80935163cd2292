"""
Discrete actions: a categorical actor, twin Q networks with one output per action, both policy steps (replayed
actions with scalar λ; every action with λ(s) exact), offline, the dataset tools, and the SB3 workflow.
"""

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnvMultiBinary, IdentityEnvMultiDiscrete

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.datasets import Dataset, DatasetError, collect, load_dataset, save_hdf5
from sb3_frpo.frpo.policies import CategoricalActor, FusedDiscreteCritic

SMALL = dict(learning_starts=50, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[32, 32]))
REWARDS = np.array([1.0, 0.6, 0.0, 0.3], dtype=np.float32)


class Bandit(gym.Env):
    """One state, four arms with fixed rewards; every episode is one step."""

    observation_space = spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = spaces.Discrete(len(REWARDS))

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(1, np.float32), {}

    def step(self, action):
        return np.ones(1, np.float32), float(REWARDS[int(action)]), True, False, {}


@pytest.mark.parametrize("policy_actions", ["replay", "policy"])
def test_cartpole_trains_saves_loads_and_predicts(policy_actions, tmp_path):
    model = FRPO("MlpPolicy", "CartPole-v1", policy_actions=policy_actions, seed=0, **SMALL)
    assert isinstance(model.actor, CategoricalActor) and isinstance(model.critic, FusedDiscreteCritic)
    model.learn(300)
    obs = model.get_env().reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1,) and action.dtype.kind == "i" and 0 <= action[0] < 2
    single, _ = model.predict(np.zeros(4, np.float32), deterministic=True)
    assert single.shape == () and int(single) in (0, 1)
    batch = np.random.default_rng(0).normal(size=(7, 4)).astype(np.float32)
    before, _ = model.predict(batch, deterministic=True)
    model.save(tmp_path / "frpo_cartpole")
    loaded = FRPO.load(tmp_path / "frpo_cartpole")
    after, _ = loaded.predict(batch, deterministic=True)
    assert after.shape == (7,) and np.array_equal(before, after)
    assert loaded.policy_actions == policy_actions


def test_several_envs():
    env = make_vec_env("CartPole-v1", n_envs=4, seed=0)
    model = FRPO("MlpPolicy", env, policy_actions="policy", seed=0, **SMALL)
    model.learn(400)
    actions, _ = model.predict(env.reset())
    assert actions.shape == (4,)
    # 4 envs: 100 vector steps of 4 transitions, a gradient step after each from the 13th on (past 50 learning starts)
    assert model._n_updates == 88 and model.logger.name_to_value["train/n_updates"] == 88


def test_cnn_policy_on_images():
    env = FakeImageEnv(action_dim=3, screen_height=36, screen_width=36, n_channels=1, discrete=True)
    model = FRPO("CnnPolicy", env, policy_actions="policy", learning_starts=20, batch_size=8, buffer_size=200, seed=0)
    model.learn(60)
    action, _ = model.predict(env.reset()[0])
    assert 0 <= int(action) < 3


@pytest.mark.parametrize("env", [IdentityEnvMultiDiscrete(dim=2), IdentityEnvMultiBinary(dim=2)])
def test_multi_spaces_are_refused_naming_what_works(env):
    with pytest.raises(TypeError, match=r"supports only gymnasium\.spaces\.Box and gymnasium\.spaces\.Discrete"):
        FRPO("MlpPolicy", env)


def test_gaussian_arguments_are_refused_for_discrete_actions():
    with pytest.raises(ValueError, match="do not apply to Discrete"):
        FRPO("MlpPolicy", "CartPole-v1", policy_kwargs=dict(min_std=0.1))
    with pytest.raises(ValueError, match="does not apply to Discrete"):
        FRPO("MlpPolicy", "CartPole-v1", policy_actions="policy", std_trust_region=1e-3)


def test_normalization_over_all_actions_for_every_divergence(divergence_name):
    model = FRPO("MlpPolicy", "CartPole-v1", divergence=divergence_name, policy_actions="policy", seed=0, **SMALL)
    model.learn(200)
    obs = model.replay_buffer.sample(64).observations
    candidates, _, weights, _ = model.policy_step.candidate_weights(model, obs, model._get_step_state(), update=False)
    probs = candidates.probs
    assert th.allclose((probs * weights.weights).sum(-1), th.ones(64), atol=1e-5)
    assert (weights.weights >= 0).all()


def closed_form_target(probs: th.Tensor, adv: th.Tensor, tau: float, divergence: str) -> th.Tensor:
    """π* of Eq. (22) over a finite action set, with λ exact: KL by softmax, Pearson by its sparse threshold."""
    if divergence == "kl":
        return th.softmax(th.log(probs) + adv / tau, dim=-1)
    order = th.argsort(adv, dim=-1, descending=True)
    a, p = adv.gather(-1, order).double(), probs.gather(-1, order).double()
    cp, cpa = th.cumsum(p, -1), th.cumsum(p * a, -1)
    lam_k = (cp * tau + cpa - tau) / cp
    k = (1 + (a - lam_k) / tau > 0).long().cumprod(-1).sum(-1, keepdim=True) - 1
    lam = lam_k.gather(-1, k)
    return (probs.double() * th.clamp(1 + (adv.double() - lam) / tau, min=0.0)).float()


@pytest.mark.parametrize("divergence", ["kl", "pearson"])
def test_bandit_step_fits_the_closed_form_target_and_training_reaches_the_best_arm(divergence):
    model = FRPO(
        "MlpPolicy",
        Bandit(),
        divergence=divergence,
        policy_actions="policy",
        temperature=0.2,
        max_weight=None,
        advantage_normalization="none",
        learning_starts=100,
        batch_size=64,
        gamma=0.0,
        seed=0,
        policy_kwargs=dict(net_arch=[32]),
    )
    model.learn(800)
    q = model.critic_target.q_all(th.ones(1, 1)).min(dim=1).values
    assert int(q.argmax()) == 0 and th.allclose(q, th.as_tensor(REWARDS)[None], atol=0.2)  # the critics learned the arms
    # One step's actor gradient on the (single) state: d loss / d logits = π_k - π*, with π* in closed form
    obs = th.ones(64, 1)
    model.actor.zero_grad()
    loss, _, _ = model.policy_step.actor_losses(model, SimpleNamespace(observations=obs), model._get_step_state())
    loss.backward()
    probs = th.softmax(model.actor.logits(obs[:1]), dim=-1).detach()
    q = model.critic_target.q_all(obs[:1]).min(dim=1).values.detach()
    target = closed_form_target(probs, q - (probs * q).sum(-1, keepdim=True), 0.2, divergence)
    assert th.allclose(model.actor.action_logits.bias.grad, (probs - target)[0], atol=1e-5)
    # Iterated, the step converges to the best arm (the fixed point of π ← π·w)
    model.learn(1500, reset_num_timesteps=False)
    assert float(th.softmax(model.actor.logits(th.ones(1, 1)), dim=-1)[0, 0]) > 0.9


def test_replay_mode_uses_the_replayed_action():
    model = FRPO("MlpPolicy", Bandit(), seed=0, **SMALL)
    model.learn(200)
    data = model.replay_buffer.sample(16)
    log_prob = model.actor.log_prob(data.observations, data.actions)
    expected = th.log_softmax(model.actor.logits(data.observations), -1).gather(1, data.actions.long())
    assert log_prob.shape == (16, 1) and th.allclose(log_prob, expected)
    q = model._target_q_values(data.observations, data.actions)
    full = model.critic_target.q_all(data.observations)
    assert th.allclose(q, full.gather(2, data.actions.long()[:, None].expand(-1, 2, 1)).squeeze(-1))


def test_offline_on_discrete_data_and_the_dataset_tools(tmp_path):
    data = collect("CartPole-v1", "random", 1500, seed=0)
    assert isinstance(data.action_space, spaces.Discrete) and data.actions.shape == (1500, 1)
    save_hdf5(data, tmp_path / "cartpole.hdf5")
    back = load_dataset(str(tmp_path / "cartpole.hdf5"))
    assert back.action_space == spaces.Discrete(2) and np.array_equal(back.actions, data.actions)
    model = OfflineFRPO("MlpPolicy", None, dataset=back, seed=0, batch_size=64, policy_kwargs=dict(net_arch=[32]))
    assert isinstance(model.actor, CategoricalActor)
    model.learn(100)
    actions, _ = model.predict(data.observations[:5], deterministic=True)
    assert actions.shape == (5,)
    arrays = data.as_dict()
    arrays["actions"] = arrays["actions"].copy()
    arrays["actions"][123] = 5
    with pytest.raises(DatasetError, match=r"row 123 = 5 is not an action of Discrete\(2\)"):
        Dataset.from_arrays(arrays, action_space=spaces.Discrete(2))
    arrays["actions"][123] = 0.5
    with pytest.raises(DatasetError, match=r"row 123 = 0.5 is not an action"):
        Dataset.from_arrays(arrays, action_space=spaces.Discrete(2))


@pytest.mark.parametrize("policy_actions", ["replay", "policy"])
def test_multi_input_policy_with_discrete_actions(policy_actions, tmp_path):
    from stable_baselines3.common.envs import BitFlippingEnv

    env = BitFlippingEnv(n_bits=4, max_steps=4)  # Dict observations, Discrete(4) actions
    model = FRPO("MultiInputPolicy", env, policy_actions=policy_actions, seed=0, **SMALL)
    model.learn(150)
    obs = env.reset()[0]
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == () and 0 <= int(action) < 4
    # the deterministic action is the most probable one under the trained logits, and survives save/load
    logits = model.actor.logits(model.policy.obs_to_tensor(obs)[0])
    assert int(action) == int(logits.argmax())
    model.save(tmp_path / "bitflip")
    loaded = FRPO.load(tmp_path / "bitflip", device="cpu")
    assert th.equal(loaded.actor.logits(loaded.policy.obs_to_tensor(obs)[0]), logits)
