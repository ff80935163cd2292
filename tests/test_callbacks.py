"""SB3 callbacks work with FRPO as with SAC."""

import gymnasium as gym
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CallbackList,
    CheckpointCallback,
    EvalCallback,
    StopTrainingOnMaxEpisodes,
)

from sb3_frpo import FRPO

SMALL = dict(learning_starts=50, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[32, 32]))


def test_eval_and_checkpoint_callbacks(tmp_path):
    eval_cb = EvalCallback(
        gym.make("Pendulum-v1"),
        eval_freq=200,
        n_eval_episodes=2,
        best_model_save_path=str(tmp_path / "best"),
        log_path=str(tmp_path / "eval"),
    )
    ckpt_cb = CheckpointCallback(save_freq=200, save_path=str(tmp_path / "ckpt"), save_replay_buffer=True)
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL)
    model.learn(400, callback=CallbackList([eval_cb, ckpt_cb]))
    assert (tmp_path / "best" / "best_model.zip").exists()
    assert (tmp_path / "eval" / "evaluations.npz").exists()
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == [
        "rl_model_200_steps.zip",
        "rl_model_400_steps.zip",
        "rl_model_replay_buffer_200_steps.pkl",
        "rl_model_replay_buffer_400_steps.pkl",
    ]
    loaded = FRPO.load(tmp_path / "ckpt" / "rl_model_400_steps.zip")
    assert loaded.num_timesteps == 400


def test_callback_can_stop_training_and_read_lambda():
    seen = []

    class Watch(BaseCallback):
        def _on_step(self) -> bool:
            seen.append(self.model.lambda_)
            return True

    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL)
    model.learn(10_000, callback=[Watch(), StopTrainingOnMaxEpisodes(max_episodes=2)])
    assert model.num_timesteps == 400
    assert len(seen) == 400
