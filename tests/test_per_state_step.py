"""
``policy_actions="policy"`` on Box actions, as a user calls it: its arguments are validated, its exploration controls
move what they say they move (τ by the dual step of ``target_divergence``, σ by ``std_trust_region`` and the floor),
it logs the per-state statistics, and it saves and loads.
"""

import math

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import KVWriter, Logger

from sb3_frpo import FRPO
from sb3_frpo.frpo.frpo import PER_STATE_MIN_STD

SMALL = dict(batch_size=32, learning_starts=50, seed=0, policy_kwargs=dict(net_arch=[32, 32]))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(policy_actions="on-policy"), "unknown policy_actions 'on-policy'; choose one of"),
        (dict(policy_actions="policy", n_policy_samples=1), "n_policy_samples must be an integer of at least 2, got 1"),
        (dict(policy_actions="policy", n_policy_samples=4.0), "n_policy_samples must be an integer of at least 2"),
        (dict(policy_actions="policy", target_divergence=-0.1), "target_divergence"),
        (dict(policy_actions="policy", std_trust_region=0.0), "std_trust_region"),
        (dict(policy_actions="replay", target_divergence=0.05), "target_divergence controls the per-state policy step"),
        (dict(policy_actions="policy", max_weight=0.5), "max_weight must be at least 1 in the per-state step"),
    ],
)
def test_bad_arguments_are_refused_by_name(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FRPO("MlpPolicy", "Pendulum-v1", **kwargs)


def test_sigma_floor_is_the_modes_default_and_can_be_lifted():
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy")
    assert model.policy_kwargs["min_std"] == PER_STATE_MIN_STD
    assert model.actor.log_std_min == pytest.approx(math.log(PER_STATE_MIN_STD))
    lifted = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", policy_kwargs=dict(min_std=None))
    assert lifted.actor.log_std_min == pytest.approx(-5.0)
    replay = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay")
    assert "min_std" not in replay.policy_kwargs and replay.actor.log_std_min == pytest.approx(-5.0)
    user = dict(min_std=0.3)
    FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", policy_kwargs=user)
    assert user == dict(min_std=0.3)  # the user's dict is left alone
    # the floor holds while training pulls σ down
    floored = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", **{**SMALL, "learning_rate": 0.05})
    floored.learn(300)
    assert float(floored.actor.get_std().min()) >= PER_STATE_MIN_STD * (1 - 1e-6)


class Capture(KVWriter):
    """An SB3 logger output that keeps every key it is given."""

    def __init__(self):
        self.seen = {}

    def write(self, key_values, key_excluded, step=0):
        self.seen.update(key_values)


def test_logs_the_per_state_statistics():
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", target_divergence=0.05, **SMALL)
    capture = Capture()
    model.set_logger(Logger(folder=None, output_formats=[capture]))
    model.learn(400, log_interval=1)  # a log dump at each episode end (200 steps)
    for key in (
        "train/state_lambda_mean",
        "train/candidate_clip_share",
        "train/policy_divergence",
        "train/weight_ess",
        "train/std",
        "train/temperature",
        "train/n_updates",
    ):
        assert key in capture.seen, key
    assert 0 < capture.seen["train/weight_ess"] <= 1 and capture.seen["train/std"] > 0
    assert "train/lambda" not in capture.seen and "train/clip_ratio" not in capture.seen  # the replay step's readings


def test_temperature_follows_its_dual_step():
    """A tiny target divergence makes the weights too sharp at τ = 1: τ must grow; a huge one lets τ shrink."""
    tight = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", target_divergence=1e-6, **SMALL)
    tight.learn(150)
    loose = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", target_divergence=1e6, **SMALL)
    loose.learn(150)
    assert float(tight.log_temperature.exp()) > 1.0 > float(loose.log_temperature.exp())


def test_std_trust_region_holds_sigma_near_its_lagged_average():
    common = dict(
        policy_actions="policy",
        policy_kwargs=dict(net_arch=[32, 32], min_std=None),
        batch_size=32,
        learning_starts=50,
        seed=0,
        learning_rate=0.02,
    )
    free = FRPO("MlpPolicy", "Pendulum-v1", **common)
    free.learn(400)
    held = FRPO("MlpPolicy", "Pendulum-v1", std_trust_region=1e-4, **common)
    held.learn(400)
    # σ starts at 1: with a large learning rate the free fit moves it far; the trust region keeps it nearer 1
    assert abs(math.log(float(held.actor.get_std().mean()))) < abs(math.log(float(free.actor.get_std().mean())))


def test_saves_and_loads_with_its_state(tmp_path):
    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        policy_actions="policy",
        target_divergence=0.05,
        std_trust_region=0.01,
        n_policy_samples=4,
        **SMALL,
    )
    model.learn(120)
    model.save(tmp_path / "m")
    loaded = FRPO.load(tmp_path / "m")
    assert loaded.policy_actions == "policy" and loaded.n_policy_samples == 4
    assert loaded.policy_kwargs["min_std"] == PER_STATE_MIN_STD
    assert th.equal(loaded.log_temperature, model.log_temperature)
    assert th.equal(loaded.log_std_reference, model.log_std_reference)
    obs = np.zeros((3, 3), dtype=np.float32)
    assert np.allclose(loaded.predict(obs, deterministic=True)[0], model.predict(obs, deterministic=True)[0])
    loaded.set_env(model.get_env())
    loaded.learn(20, reset_num_timesteps=False)  # training goes on
