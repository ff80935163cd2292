"""Evaluation and checkpoint callbacks with tensorboard logging; every train/* key is written (see docs/metrics)."""

import gymnasium as gym
from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.monitor import Monitor

from sb3_frpo import FRPO

eval_callback = EvalCallback(
    Monitor(gym.make("Pendulum-v1")),
    eval_freq=2_000,
    n_eval_episodes=5,
    best_model_save_path="./runs/best",
    log_path="./runs/eval",
)
checkpoint_callback = CheckpointCallback(save_freq=5_000, save_path="./runs/checkpoints", save_replay_buffer=True)

model = FRPO("MlpPolicy", "Pendulum-v1", tensorboard_log="./runs/tensorboard", seed=0)
model.learn(20_000, callback=CallbackList([eval_callback, checkpoint_callback]), progress_bar=True, log_interval=1)
print("tensorboard --logdir ./runs/tensorboard")
