"""Train FRPO online, save it, load it back and evaluate it (the SB3 workflow, unchanged)."""

import gymnasium as gym
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_frpo import FRPO

env = gym.make("Pendulum-v1")
model = FRPO("MlpPolicy", env, divergence="pearson", verbose=1, seed=0)
model.learn(total_timesteps=20_000, log_interval=10)
model.save("frpo_pendulum")
del model

model = FRPO.load("frpo_pendulum", env=env)
mean_reward, std_reward = evaluate_policy(model, env, n_eval_episodes=10, deterministic=True)
print(f"mean return {mean_reward:.1f} +/- {std_reward:.1f}")

obs, _ = env.reset(seed=1)
for _ in range(200):
    action, _states = model.predict(obs, deterministic=True)
    obs, reward, terminated, truncated, info = env.step(action)
    if terminated or truncated:
        obs, _ = env.reset()
