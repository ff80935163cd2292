"""OfflineFRPO: every dataset form, each divergence, save/load, callbacks, the IQL special case, bad input."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from pendulum_expert import swing_up
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.datasets import DatasetError, collect, save_hdf5, save_minari, to_replay_buffer
from sb3_frpo.offline.offline_frpo import iql_reward_scale

SMALL = dict(batch_size=32, policy_kwargs=dict(net_arch=[32, 32]))


@pytest.fixture(autouse=True)
def minari_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.fixture(scope="module")
def data():
    return collect("Pendulum-v1", swing_up, 600, noise_std=0.3, seed=0, kind="medium")


def test_each_divergence_trains_and_saves(tmp_path, data, divergence_name):
    model = OfflineFRPO("MlpPolicy", None, dataset=data, divergence=divergence_name, seed=0, **SMALL)
    model.learn(200)
    assert model.num_timesteps == 200 and model._n_updates == 200
    obs = data.observations[:5]
    actions, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "offline")
    loaded = OfflineFRPO.load(tmp_path / "offline", dataset=data)
    assert np.allclose(loaded.predict(obs, deterministic=True)[0], actions)
    assert loaded.lambda_ == pytest.approx(model.lambda_)
    assert loaded.divergence.name == divergence_name
    loaded.learn(50, reset_num_timesteps=False)
    assert loaded.num_timesteps == 250


def test_three_lines_from_each_source(tmp_path, data):
    path = save_hdf5(data, tmp_path / "d.hdf5")
    save_minari(data, "frpo-test/pendulum-medium-v0")
    for source in (path, "frpo-test/pendulum-medium-v0", data.as_dict(), to_replay_buffer(data)):
        env = None if not isinstance(source, dict) else gym.make("Pendulum-v1")
        model = OfflineFRPO("MlpPolicy", env, dataset=source, seed=0, **SMALL)
        model.learn(20)
        assert model.observation_space.shape == (3,)


def test_env_must_match_the_dataset(data):
    with pytest.raises(DatasetError, match="observation space"):
        OfflineFRPO("MlpPolicy", gym.make("MountainCarContinuous-v0"), dataset=data)


def test_dict_without_spaces_needs_an_env(data):
    with pytest.raises(DatasetError, match="pass env="):
        OfflineFRPO("MlpPolicy", None, dataset=data.as_dict())


def test_no_dataset_and_no_env():
    with pytest.raises(ValueError, match="needs a dataset"):
        OfflineFRPO("MlpPolicy", None)
    model = OfflineFRPO("MlpPolicy", gym.make("Pendulum-v1"))
    with pytest.raises(RuntimeError, match="no dataset"):
        model.learn(10)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(expectile=1.0), "expectile"),
        (dict(reward_scaling="minmax"), "unknown reward_scaling 'minmax'"),
        (dict(actor_lr_schedule="linear"), "unknown actor_lr_schedule 'linear'"),
        (dict(temperature=0), "temperature"),
        (dict(divergence="jensen"), "unknown divergence 'jensen'"),
    ],
)
def test_bad_hyperparameters(data, kwargs, match):
    with pytest.raises(ValueError, match=match):
        OfflineFRPO("MlpPolicy", None, dataset=data, **kwargs)


def test_iql_special_case_weights(data):
    """divergence='kl', temperature=1/3: the weights are IQL's exp(3·A), capped at 100; λ stays 0."""
    model = OfflineFRPO("MlpPolicy", None, dataset=data, divergence="kl", temperature=1 / 3, seed=0, **SMALL)
    model.learn(30)
    batch = model._sampler.sample(64)
    values = model.value_net(batch.observations)
    q = model._target_q_values(batch.observations, batch.actions)
    adv, weights, _ = model.policy_step.weights(model, q, values, model._get_step_state())
    assert th.allclose(weights.weights, th.clamp(th.exp(3 * adv), max=100.0), rtol=1e-5)
    assert model.lambda_ == 0.0


def test_reward_scaling_and_action_clip(data):
    model = OfflineFRPO("MlpPolicy", None, dataset=data, seed=0, **SMALL)
    returns = data.episode_returns()
    assert model.reward_scale == pytest.approx(1000.0 / (returns.max() - returns.min()))
    assert model.reward_scale == iql_reward_scale(data)
    assert th.allclose(model._sampler.rewards[:5, 0], th.as_tensor(data.rewards[:5]) * model.reward_scale)
    assert model._sampler.actions.abs().max() <= 1 - 1e-5
    plain = OfflineFRPO("MlpPolicy", None, dataset=data, reward_scaling="none", **SMALL)
    assert plain.reward_scale == 1.0


def test_cosine_actor_learning_rate(data):
    model = OfflineFRPO("MlpPolicy", None, dataset=data, seed=0, **SMALL)
    model.learn(100)
    groups = {g["name"]: g for g in model.policy.optimizer.param_groups}
    assert groups["actor"]["lr"] < 1e-6
    assert groups["critic"]["lr"] == pytest.approx(3e-4) and groups["value"]["lr"] == pytest.approx(3e-4)


def test_callbacks_count_gradient_steps(tmp_path, data):
    eval_cb = EvalCallback(gym.make("Pendulum-v1"), eval_freq=50, n_eval_episodes=1, log_path=str(tmp_path / "eval"))
    ckpt = CheckpointCallback(save_freq=60, save_path=str(tmp_path / "ckpt"))
    model = OfflineFRPO("MlpPolicy", None, dataset=data, tensorboard_log=str(tmp_path / "tb"), seed=0, **SMALL)
    model.learn(120, callback=[eval_cb, ckpt], progress_bar=True, log_interval=40)
    evaluations = np.load(tmp_path / "eval" / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [50, 100]
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == ["rl_model_120_steps.zip", "rl_model_60_steps.zip"]
    assert list((tmp_path / "tb").glob("OfflineFRPO_*"))


def test_same_seed_same_parameters(data):
    def run():
        model = OfflineFRPO("MlpPolicy", None, dataset=data, seed=5, **SMALL)
        model.learn(50)
        return th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone()

    assert th.equal(run(), run())


def test_online_model_buffer_as_dataset(tmp_path):
    online = FRPO("MlpPolicy", "Pendulum-v1", buffer_size=1000, learning_starts=250, seed=0, **SMALL)
    online.learn(300)
    online.save_replay_buffer(tmp_path / "buffer.pkl")
    model = OfflineFRPO("MlpPolicy", None, dataset=str(tmp_path / "buffer.pkl"), **SMALL)
    assert len(model.dataset) == 300
    model.learn(10)


def test_temperature_defaults_follow_the_paper():
    data = collect("Pendulum-v1", "random", 300, seed=0)
    assert OfflineFRPO("MlpPolicy", None, dataset=data, divergence="kl").temperature == pytest.approx(1 / 3)
    assert OfflineFRPO("MlpPolicy", None, dataset=data, divergence="reverse_kl").temperature == pytest.approx(1 / 15)
    assert OfflineFRPO("MlpPolicy", None, dataset=data, divergence="kl", temperature=0.5).temperature == 0.5
