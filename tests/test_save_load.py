"""save/load keeps predictions, λ, the controller, the divergence and optimizer state; replay buffers round-trip."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from sb3_frpo import FRPO, ClipRatioController, FixedLambda, MonteCarloReplayBuffer, Neyman

SMALL = dict(learning_starts=50, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[32, 32]))


@pytest.mark.parametrize("divergence", ["neyman", "pearson", "kl"])
def test_save_load_keeps_predictions_and_lambda(tmp_path, divergence):
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", divergence=divergence, seed=0, **SMALL)
    model.learn(300)
    obs = np.random.default_rng(0).uniform(-1, 1, size=(5, 3)).astype(np.float32)
    actions, _ = model.predict(obs, deterministic=True)
    lam = model.lambda_
    model.save(tmp_path / "frpo")
    del model

    loaded = FRPO.load(tmp_path / "frpo", env=gym.make("Pendulum-v1"))
    assert np.allclose(loaded.predict(obs, deterministic=True)[0], actions)
    assert loaded.lambda_ == pytest.approx(lam)
    assert loaded.divergence.name == divergence
    assert isinstance(loaded.lambda_controller, ClipRatioController)
    assert loaded.lambda_controller.target_clip_ratio == 0.15
    # optimizer state came back (Adam's step count)
    assert len(loaded.policy.optimizer.state) > 0
    assert [g["name"] for g in loaded.policy.optimizer.param_groups] == ["actor", "critic", "value"]
    # and training goes on
    loaded.learn(100, reset_num_timesteps=False)


def test_custom_controller_and_divergence_saved(tmp_path):
    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        divergence=Neyman(),
        policy_step="replay",
        policy_step_kwargs=dict(lambda_controller=FixedLambda(0.4), temperature=0.5),
        seed=0,
        **SMALL,
    )
    model.learn(100)
    model.save(tmp_path / "m.zip")
    loaded = FRPO.load(tmp_path / "m.zip")
    assert isinstance(loaded.lambda_controller, FixedLambda)
    assert loaded.lambda_ == pytest.approx(0.4)
    assert isinstance(loaded.divergence, Neyman)
    assert loaded.temperature == 0.5


def test_advantage_scale_is_saved(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL)
    model.learn(300)
    var = float(model.adv_running_var)
    assert var != 1.0
    model.save(tmp_path / "m")
    loaded = FRPO.load(tmp_path / "m")
    assert float(loaded.adv_running_var) == pytest.approx(var)
    assert float(loaded.adv_update_count) == float(model.adv_update_count)


def test_replay_buffer_roundtrip(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", seed=0, **SMALL)
    model.learn(450)
    model.save_replay_buffer(tmp_path / "buffer")
    buf = model.replay_buffer
    other = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", seed=1, **SMALL)
    other.load_replay_buffer(tmp_path / "buffer")
    assert isinstance(other.replay_buffer, MonteCarloReplayBuffer)
    assert other.replay_buffer.pos == buf.pos
    assert np.array_equal(other.replay_buffer.mc_returns, buf.mc_returns)
    assert np.array_equal(other.replay_buffer.episode_ends, buf.episode_ends)


def test_resume_mid_training_continues_same_run(tmp_path):
    """A model saved mid-training (with its buffer) resumes with the same step state, counters and buffer."""
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL)
    model.learn(300)
    model.save(tmp_path / "ckpt")
    model.save_replay_buffer(tmp_path / "ckpt_buffer")
    n_updates, steps = model._n_updates, model.num_timesteps
    scale = model.policy_step.adv_running_var.clone()  # the per-state step's state: its advantage scale
    assert float(scale) != 1.0  # moved from its initial value

    resumed = FRPO.load(tmp_path / "ckpt", env=gym.make("Pendulum-v1"))
    resumed.load_replay_buffer(tmp_path / "ckpt_buffer")
    assert resumed._n_updates == n_updates and resumed.num_timesteps == steps
    assert th.equal(resumed.policy_step.adv_running_var, scale)
    # the episode left open at the checkpoint is closed as a truncation when the new env is reset
    resumed.learn(100, reset_num_timesteps=False)
    assert resumed.num_timesteps == steps + 100
    assert resumed._n_updates == n_updates + 100


def test_load_rejects_a_foreign_buffer(tmp_path):
    from stable_baselines3 import SAC

    sac = SAC("MlpPolicy", "Pendulum-v1", buffer_size=500, learning_starts=10, policy_kwargs=dict(net_arch=[8]))
    sac.learn(20)
    sac.save_replay_buffer(tmp_path / "sac_buffer")
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL)
    with pytest.raises(TypeError, match="MonteCarloReplayBuffer"):
        model.load_replay_buffer(tmp_path / "sac_buffer")


def test_policy_save_load(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL)
    model.learn(100)
    model.policy.save(tmp_path / "policy.pth")
    policy = type(model.policy).load(tmp_path / "policy.pth")
    obs = th.zeros(1, 3)
    assert th.allclose(policy.actor(obs, deterministic=True), model.actor(obs, deterministic=True))
