"""
Ports of the relevant patterns of SB3's own tests (test_predict.py, test_save_load.py, test_callbacks.py,
test_run.py), run against FRPO and OfflineFRPO.
"""

import io
import pathlib

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    EvalCallback,
    EveryNTimesteps,
    StopTrainingOnNoModelImprovement,
    StopTrainingOnRewardThreshold,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.datasets import collect

SMALL = dict(batch_size=32, policy_kwargs=dict(net_arch=[16, 16]))


@pytest.fixture(scope="module")
def dataset():
    return collect("Pendulum-v1", "random", 400, seed=0)


def make_model(algo, dataset):
    if algo == "frpo":
        return FRPO("MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=1000, seed=0, **SMALL)
    return OfflineFRPO("MlpPolicy", None, dataset=dataset, seed=0, **SMALL)


ALGOS = ["frpo", "offline_frpo"]


# ---------------------------------------------------------------- test_predict.py


@pytest.mark.parametrize("algo", ALGOS)
def test_predict_shapes(algo, dataset):
    """As SB3's test_predict: one observation -> one action, a batch -> a batch, actions inside the space."""
    model = make_model(algo, dataset)
    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=0)
    action, state = model.predict(obs)
    assert action.shape == env.action_space.shape and state is None
    assert env.action_space.contains(action)
    vec_env = DummyVecEnv([lambda: gym.make("Pendulum-v1")] * 3)
    actions, _ = model.predict(vec_env.reset())
    assert actions.shape == (3, *env.action_space.shape)
    assert np.all(actions >= env.action_space.low) and np.all(actions <= env.action_space.high)
    with pytest.raises(ValueError):
        model.predict(np.zeros(5, dtype=np.float32))  # wrong observation shape


@pytest.mark.parametrize("algo", ALGOS)
def test_predict_deterministic_repeats(algo, dataset):
    model = make_model(algo, dataset)
    obs = np.array([[1.0, 0.0, 0.1]], dtype=np.float32)
    assert np.array_equal(model.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])


# ---------------------------------------------------------------- test_save_load.py


@pytest.mark.parametrize("algo", ALGOS)
def test_save_load_file_like_and_pathlib(algo, dataset, tmp_path):
    model = make_model(algo, dataset)
    model.learn(60)
    obs = np.zeros((2, 3), dtype=np.float32)
    expected = model.predict(obs, deterministic=True)[0]
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    cls = type(model)
    assert np.allclose(cls.load(buffer).predict(obs, deterministic=True)[0], expected)
    model.save(pathlib.Path(tmp_path) / "model")  # no suffix: SB3 adds .zip
    assert np.allclose(cls.load(str(tmp_path / "model.zip")).predict(obs, deterministic=True)[0], expected)


@pytest.mark.parametrize("algo", ALGOS)
def test_get_set_parameters(algo, dataset):
    model = make_model(algo, dataset)
    params = model.get_parameters()
    assert {"policy", "policy.optimizer"} <= set(params)
    zeroed = {k: {n: th.zeros_like(t) for n, t in v.items()} if k == "policy" else v for k, v in params.items()}
    model.set_parameters(zeroed, exact_match=True)
    assert all(float(p.abs().sum()) == 0 for p in model.policy.parameters())
    with pytest.raises(ValueError):
        model.set_parameters({"policy": params["policy"]}, exact_match=True)  # the optimizer is missing


def test_exclude_and_include_saved_params(tmp_path):
    model = make_model("frpo", None)
    model.target_update_interval = 3
    model.save(tmp_path / "m", exclude=["target_update_interval"])
    loaded = FRPO.load(tmp_path / "m")
    assert loaded.target_update_interval == 1  # the constructor default came back, not the saved value
    model.save(tmp_path / "m2", exclude=["target_update_interval"], include=["target_update_interval"])
    assert FRPO.load(tmp_path / "m2").target_update_interval == 3


def test_load_with_another_env_and_set_env(tmp_path):
    model = make_model("frpo", None)
    model.save(tmp_path / "m")
    env = make_vec_env("Pendulum-v1", n_envs=2, seed=1)
    loaded = FRPO.load(tmp_path / "m", env=env)
    assert loaded.n_envs == 2
    loaded.learn(100)
    with pytest.raises(ValueError):
        loaded.set_env(make_vec_env("MountainCarContinuous-v0", n_envs=2))  # observation space mismatch


def test_replay_buffer_truncate_last_traj(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", learning_starts=50, buffer_size=1000, seed=0, **SMALL)
    model.learn(250)  # an episode is left open at step 200..250
    model.save_replay_buffer(tmp_path / "rb")
    other = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", learning_starts=50, buffer_size=1000, seed=0, **SMALL)
    other.load_replay_buffer(tmp_path / "rb", truncate_last_traj=True)
    other.learn(50)
    assert other.replay_buffer.episode_ends[249, 0] == 249  # closed as a truncation when the new env was reset


# ---------------------------------------------------------------- test_callbacks.py


def test_stop_on_reward_threshold_and_every_n_timesteps(tmp_path):
    calls = []
    stop = StopTrainingOnRewardThreshold(reward_threshold=-1e9)  # any evaluation stops training
    eval_cb = EvalCallback(gym.make("Pendulum-v1"), eval_freq=100, n_eval_episodes=1, callback_on_new_best=stop)
    model = FRPO("MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=1000, seed=0, **SMALL)
    model.learn(1000, callback=CallbackList([eval_cb, EveryNTimesteps(n_steps=50, callback=_Record(calls))]))
    assert model.num_timesteps == 100
    assert calls == [50, 100]


def test_stop_on_no_model_improvement(dataset):
    stop = StopTrainingOnNoModelImprovement(max_no_improvement_evals=1, min_evals=1)
    eval_cb = EvalCallback(gym.make("Pendulum-v1"), eval_freq=10, n_eval_episodes=1, callback_after_eval=stop)
    model = OfflineFRPO("MlpPolicy", None, dataset=dataset, seed=0, **SMALL)
    model.learn(10_000, callback=eval_cb)
    assert model.num_timesteps < 10_000


class _Record(BaseCallback):
    def __init__(self, calls):
        super().__init__()
        self.calls = calls

    def _on_step(self) -> bool:
        self.calls.append(self.num_timesteps)
        return True


# ---------------------------------------------------------------- test_run.py


@pytest.mark.parametrize(
    "train_freq,gradient_steps,updates",
    [
        ((1, "episode"), 1, 2),  # two 200-step Pendulum episodes, one gradient step after each
        (4, -1, 352),  # 88 rollouts of 4 steps past the 50 learning starts (52..400), 4 gradient steps each
        (2, 3, 525),  # 175 rollouts of 2 steps (52..400), 3 gradient steps each
    ],
)
def test_train_freq_and_gradient_steps(train_freq, gradient_steps, updates):
    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        learning_starts=50,
        buffer_size=1000,
        train_freq=train_freq,
        gradient_steps=gradient_steps,
        seed=0,
        **SMALL,
    )
    model.learn(400)
    assert model._n_updates == updates


def test_action_noise_moves_the_stored_actions_and_the_schedule_sets_the_rate():
    """SB3's action noise is added to the policy's (scaled) action before it is stored and played: an offset of 0.5
    with no spread moves the first stored action by exactly that (clipped to the bounds); a callable learning rate
    is read at each train() with the progress remaining."""

    def first_action(noise):
        model = FRPO("MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=1000, seed=0, action_noise=noise, **SMALL)
        model.learn(10)
        return model.replay_buffer.actions[0, 0].copy()

    plain = first_action(None)
    shifted = first_action(NormalActionNoise(0.5 * np.ones(1), np.zeros(1)))
    np.testing.assert_allclose(shifted, np.clip(plain + 0.5, -1, 1), atol=1e-6)
    model = FRPO(
        "MlpPolicy", "Pendulum-v1", learning_starts=50, buffer_size=1000, seed=0,
        learning_rate=lambda progress: 1e-3 * progress, **SMALL,
    )  # fmt: skip
    model.learn(200)
    expected = 1e-3 * model._current_progress_remaining
    assert all(g["lr"] == pytest.approx(expected) and g["lr"] < 1e-3 for g in model.policy.optimizer.param_groups)


class _ModeRecorder(th.nn.Module):
    """A module that overrides train(), as some users' extractors do: FRPO must call it."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def train(self, mode=True):
        self.calls.append(mode)
        return super().train(mode)


def test_set_training_mode_reaches_every_module():
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    policy = model.policy
    nets = (policy.actor, policy.critic, policy.value_net)
    for mode in (False, True, False):
        policy.set_training_mode(mode)
        assert policy.training is mode
        assert all(m.training is mode for net in nets for m in net.modules())
    # the targets stay in eval mode, as SB3's SAC keeps them
    assert not policy.critic_target.training and not policy.value_target.training

    # a module replaced after construction follows the mode too (nothing is cached)
    model.policy.actor.mu = th.nn.Linear(model.policy.actor.mu.in_features, model.policy.actor.mu.out_features)
    for mode in (True, False):
        policy.set_training_mode(mode)
        assert model.policy.actor.mu.training is mode

    # ... also when the mode does not change: a module put in while the policy is in evaluation mode (a fresh module
    # is in training mode) is switched by the next set_training_mode(False), as SB3's walk would
    policy.set_training_mode(False)
    model.policy.actor.mu = th.nn.Linear(model.policy.actor.mu.in_features, model.policy.actor.mu.out_features)
    assert model.policy.actor.mu.training
    policy.set_training_mode(False)
    assert not model.policy.actor.mu.training

    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    recorder = _ModeRecorder()
    model.policy.actor.add_module("recorder", recorder)
    model.policy.set_training_mode(True)
    model.policy.set_training_mode(False)
    assert recorder.calls[-2:] == [True, False] and not recorder.training
