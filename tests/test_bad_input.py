"""Bad input gets an error that names the value and what is allowed."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer

from sb3_frpo import FRPO
from sb3_frpo.common.lambda_controllers import FixedLambda


@pytest.mark.parametrize(
    "kwargs,error,match",
    [
        (dict(divergence="wasserstein"), ValueError, r"unknown divergence 'wasserstein'; choose one of \['hellinger'"),
        (dict(temperature=0.0), ValueError, r"temperature must lie in \(0, inf\), got 0.0"),
        (dict(temperature=-1), ValueError, "temperature"),
        (dict(temperature=float("nan")), ValueError, "temperature must be a finite number"),
        (dict(target_clip_ratio=0.0), ValueError, r"target_clip_ratio must lie in \(0, 1\)"),
        (dict(target_clip_ratio=1.5), ValueError, "target_clip_ratio"),
        (dict(lambda_lr=0.0), ValueError, "lambda_lr"),
        (dict(clip_margin=-0.1), ValueError, "clip_margin"),
        (dict(max_weight=0), ValueError, "max_weight"),
        (dict(advantage_normalization="zscore"), ValueError, r"unknown advantage_normalization 'zscore'; choose one of"),
        (dict(lambda_controller=0.5), TypeError, "lambda_controller must be a sb3_frpo.LambdaController"),
        (dict(target_update_interval=0), ValueError, "target_update_interval"),
        (dict(policy_actions="replay", replay_buffer_class=ReplayBuffer), TypeError, "MonteCarloReplayBuffer"),
    ],
)
def test_bad_hyperparameters(kwargs, error, match):
    with pytest.raises(error, match=match):
        FRPO("MlpPolicy", "Pendulum-v1", **kwargs)


def test_divergence_missing_a_member():
    class NoConjugate:
        def f(self, x):
            return x

        def f_prime(self, x):
            return x

        @property
        def domain(self):
            return (-1.0, float("inf"))

    with pytest.raises(TypeError, match="lacks conjugate, conjugate_prime"):
        FRPO("MlpPolicy", "Pendulum-v1", divergence=NoConjugate())


def test_unsupported_action_space():
    # Discrete actions are supported through the categorical policy; MultiDiscrete ones are not
    from stable_baselines3.common.envs import IdentityEnvMultiDiscrete

    with pytest.raises(
        TypeError,
        match=r"FRPO supports only gymnasium.spaces.Box and gymnasium.spaces.Discrete action spaces, got MultiDiscrete",
    ):
        FRPO("MlpPolicy", IdentityEnvMultiDiscrete(dim=2))


class UnboundedActions(gym.Env):
    observation_space = spaces.Box(-1, 1, (2,), np.float32)
    action_space = spaces.Box(-np.inf, np.inf, (1,), np.float32)

    def reset(self, seed=None, options=None):
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}


def test_unbounded_action_space():
    with pytest.raises(ValueError, match="bounded action space"):
        FRPO("MlpPolicy", UnboundedActions())


def test_bad_policy_kwargs():
    with pytest.raises(ValueError, match="fixed_std"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(fixed_std=-1.0))
    with pytest.raises(ValueError, match="net_arch dict takes the keys"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=dict(actor=[8])))


@pytest.mark.parametrize(
    "kwargs", [dict(target_clip_ratio=0.2), dict(lambda_lr=0.05, lambda_init=1.0), dict(lambda_controller=FixedLambda(0.0))]
)
def test_lambda_arguments_warn_with_the_per_state_step(kwargs):
    with pytest.warns(UserWarning, match=f"{next(iter(kwargs))}.*not used by PerStateStep"):
        FRPO("MlpPolicy", "Pendulum-v1", **kwargs)
    with warnings.catch_warnings():  # the replay step reads them: given to it, nothing to warn about
        warnings.simplefilter("error")
        model = FRPO("MlpPolicy", "Pendulum-v1", policy_step="replay", policy_step_kwargs=kwargs)
    with pytest.warns(DeprecationWarning, match=r"write FRPO\(policy_step='replay', policy_step_kwargs=dict\("):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step="replay", **kwargs)  # flat, as earlier versions took them
    if "target_clip_ratio" in kwargs:
        assert model.target_clip_ratio == 0.2


def test_no_lambda_warning_by_default_nor_on_load(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model = FRPO("MlpPolicy", "Pendulum-v1")
        model.save(tmp_path / "model")
        FRPO.load(tmp_path / "model")
        replay = FRPO("MlpPolicy", "Pendulum-v1", policy_step="replay")
    assert (replay.target_clip_ratio, replay.lambda_lr, replay.lambda_init) == (0.15, 0.1, 0.0)  # the paper's
