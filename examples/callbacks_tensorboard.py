"""Evaluation and checkpoint callbacks with tensorboard logging; every train/* key is written (see docs/metrics)."""

import os

import gymnasium as gym
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.monitor import Monitor

from sb3_frpo import FRPO


def budget(full: int, tiny: int) -> int:
    """The full budget; the tiny one when the test suite runs this example (SB3_FRPO_EXAMPLE_TINY=1)."""
    return tiny if os.environ.get("SB3_FRPO_EXAMPLE_TINY") == "1" else full


eval_callback = EvalCallback(
    Monitor(gym.make("Pendulum-v1")),
    eval_freq=budget(2_000, 100),
    n_eval_episodes=budget(5, 1),
    best_model_save_path="./runs/best",
    log_path="./runs/eval",
)
checkpoint_callback = CheckpointCallback(save_freq=budget(5_000, 200), save_path="./runs/checkpoints", save_replay_buffer=True)

model = FRPO("MlpPolicy", "Pendulum-v1", tensorboard_log="./runs/tensorboard", seed=0)
model.learn(
    budget(20_000, 300), callback=CallbackList([eval_callback, checkpoint_callback]), progress_bar=True, log_interval=1
)
print("tensorboard --logdir ./runs/tensorboard")
