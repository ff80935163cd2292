"""Short runs of FRPO: each divergence, vectorized envs, Dict observations, VecNormalize, tensorboard, seeding."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from sb3_frpo import FRPO, AlphaDivergence, Divergence, FixedLambda

SMALL = dict(learning_starts=50, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[32, 32]))


def test_each_divergence_runs(divergence_name):
    model = FRPO("MlpPolicy", "Pendulum-v1", divergence=divergence_name, seed=0, **SMALL)
    model.learn(300)
    assert model._n_updates == 300 - 50  # one gradient step per env step after the 50 learning starts
    fresh = FRPO("MlpPolicy", "Pendulum-v1", divergence=divergence_name, seed=0, **SMALL)  # the same initialization
    for name, trained in model.policy.state_dict().items():
        assert not th.equal(trained, fresh.policy.state_dict()[name]), f"{name} did not move in 250 gradient steps"
    obs = model.get_env().reset()
    action, _ = model.predict(obs, deterministic=True)
    assert model.action_space.contains(action[0])


def test_alpha_divergence_and_user_subclass():
    class Chi2Scaled(Divergence):
        """2·Pearson: f(x) = (x - 1)², f'(x) = 2(x - 1), (f*)'(y) = 1 + y/2, f*(y) = y + y²/4 on y > -2."""

        def f(self, x):
            return (x - 1) ** 2

        def f_prime(self, x):
            return 2 * (x - 1)

        def conjugate(self, y):
            return y + y**2 / 4

        def conjugate_prime(self, y):
            return 1 + y / 2

        @property
        def domain(self):
            return (-2.0, float("inf"))

    for div in (AlphaDivergence(1.5), Chi2Scaled()):
        model = FRPO("MlpPolicy", "Pendulum-v1", divergence=div, seed=0, policy_step="replay", **SMALL)
        model.learn(200)
        assert model.lambda_controller.sign == -1
        assert model._n_updates == 200 - 50


def test_lambda_moves_by_eq31_during_training():
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", divergence="neyman", seed=0, **SMALL)
    model.learn(300)
    assert model.lambda_ != 0.0
    fixed = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        policy_actions="replay",
        divergence="neyman",
        lambda_controller=FixedLambda(0.25),
        seed=0,
        **SMALL,
    )
    fixed.learn(300)
    assert fixed.lambda_ == pytest.approx(0.25)
    kl = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", divergence="kl", lambda_init=0.5, seed=0, **SMALL)
    kl.learn(300)
    assert kl.lambda_ == pytest.approx(0.5)


def test_logged_keys(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", seed=0, **SMALL)
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(600, log_interval=1)
    import csv

    with open(tmp_path / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    keys = set(rows[-1])
    for key in [
        "train/actor_loss",
        "train/critic_loss",
        "train/value_loss",
        "train/lambda",
        "train/clip_ratio",
        "train/weight_mean",
        "train/weight_max",
        "train/advantage_mean",
    ]:
        assert key in keys, key
        assert np.isfinite(float(rows[-1][key]))
    # Eq. (31) holds the clipping ratio near C_target = 0.15 (measured: 0.17, 0.11, 0.14 at the three dumps)
    assert abs(float(rows[-1]["train/clip_ratio"]) - 0.15) < 0.1


@pytest.mark.parametrize("vec_cls", ["dummy", "subproc"])
def test_multiple_envs(vec_cls):
    from stable_baselines3.common.vec_env import SubprocVecEnv

    env = make_vec_env("Pendulum-v1", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv if vec_cls == "subproc" else DummyVecEnv)
    model = FRPO("MlpPolicy", env, policy_actions="replay", seed=0, **SMALL)
    model.learn(400)
    assert model.replay_buffer.n_envs == 2
    # every finished episode has its returns in both columns
    assert model.replay_buffer.episode_ends[:, 0].max() >= 0 and model.replay_buffer.episode_ends[:, 1].max() >= 0
    env.close()


def test_vec_normalize():
    env = VecNormalize(make_vec_env("Pendulum-v1", n_envs=1, seed=0), gamma=0.99)
    model = FRPO("MlpPolicy", env, seed=0, **SMALL)
    model.learn(300)
    assert model._n_updates == 300 - 50
    assert env.obs_rms.count == pytest.approx(300, abs=2)  # the statistics saw every step (SB3 starts the count at 1e-4)


class DictObsEnv(gym.Env):
    """Pendulum with its observation split into a Dict."""

    def __init__(self):
        self.inner = gym.make("Pendulum-v1")
        self.observation_space = spaces.Dict(
            {"angle": spaces.Box(-1, 1, (2,), np.float32), "velocity": spaces.Box(-8, 8, (1,), np.float32)}
        )
        self.action_space = self.inner.action_space

    def _split(self, obs):
        return {"angle": obs[:2].astype(np.float32), "velocity": obs[2:].astype(np.float32)}

    def reset(self, seed=None, options=None):
        obs, info = self.inner.reset(seed=seed)
        return self._split(obs), info

    def step(self, action):
        obs, r, term, trunc, info = self.inner.step(action)
        return self._split(obs), r, term, trunc, info


def test_multi_input_policy():
    model = FRPO("MultiInputPolicy", DictObsEnv(), policy_actions="replay", seed=0, **SMALL)
    model.learn(300)
    assert type(model.replay_buffer).__name__ == "DictMonteCarloReplayBuffer"
    action, _ = model.predict(DictObsEnv().reset(seed=0)[0], deterministic=True)
    assert action.shape == (1,)


def test_tensorboard_and_progress_bar(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", tensorboard_log=str(tmp_path), seed=0, **SMALL)
    model.learn(450, progress_bar=True, log_interval=1)
    runs = list(tmp_path.glob("FRPO_*"))
    assert runs and any(p.name.startswith("events.out.tfevents") for p in runs[0].iterdir())
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(runs[0]))
    acc.Reload()
    assert {"train/state_lambda_mean", "train/candidate_clip_share", "train/actor_loss"} <= set(acc.Tags()["scalars"])


def test_learn_in_two_calls_equals_one():
    """``learn(100)`` then ``learn(100, reset_num_timesteps=False)`` continues every state FRPO keeps between calls
    (the step's, the normalizer's, the buffer's open episodes, the optimizers'): the same parameters as ``learn(200)``."""

    def trained(chunks):
        model = FRPO("MlpPolicy", "Pendulum-v1", seed=4, **SMALL)
        for i, steps in enumerate(chunks):
            model.learn(steps, reset_num_timesteps=i == 0)
        return model

    once, twice = trained([200]), trained([100, 100])
    assert once.num_timesteps == twice.num_timesteps == 200 and once._n_updates == twice._n_updates > 0
    for (name, a), b in zip(once.policy.state_dict().items(), twice.policy.state_dict().values(), strict=True):
        assert th.equal(a, b), name


def test_same_seed_same_parameters():
    def run():
        model = FRPO("MlpPolicy", "Pendulum-v1", seed=3, **SMALL)
        model.learn(200)
        return th.nn.utils.parameters_to_vector(model.policy.parameters()).detach().clone(), model.policy_step.get_state(model)

    (p1, s1), (p2, s2) = run(), run()
    assert th.equal(p1, p2) and all(th.equal(s1[name], s2[name]) for name in s1)


def test_deterministic_predict_is_the_mean():
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL)
    obs = model.get_env().reset()
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(a1, a2)
    mean, _ = model.actor.mean_log_std(model.policy.obs_to_tensor(obs)[0])
    assert np.allclose(a1, model.policy.unscale_action(mean.detach().numpy()), atol=1e-6)
    samples = np.stack([model.predict(obs, deterministic=False)[0] for _ in range(20)])
    assert samples.std() > 0


def test_fixed_std_policy():
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **dict(SMALL, policy_kwargs=dict(net_arch=[16], fixed_std=0.4)))
    model.learn(200)
    assert th.allclose(model.actor.get_std(), th.tensor(0.4))


def test_memory_saving_buffer_trains_and_resumes(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", optimize_memory_usage=True, seed=0, **SMALL)
    model.learn(450)
    buf = model.replay_buffer
    assert buf.optimize_memory_usage and buf.timeouts.size == 0
    # Pendulum truncates at 200: the two ends are kept aside and are time-limit ends (code 2)
    assert sorted(buf.terminal_observations) == [(199, 0), (399, 0)]
    assert buf.dones[199, 0] == 2.0 and buf.dones[399, 0] == 2.0
    model.save(tmp_path / "m")
    model.save_replay_buffer(tmp_path / "b")
    loaded = FRPO.load(tmp_path / "m", env=gym.make("Pendulum-v1"))
    loaded.load_replay_buffer(tmp_path / "b")
    loaded.learn(100, reset_num_timesteps=False)  # the open episode is closed as a truncation, its s_{T+1} kept
    assert (449, 0) in loaded.replay_buffer.terminal_observations
    assert loaded.replay_buffer.dones[449, 0] == 2.0
