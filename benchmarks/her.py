"""
Goal-conditioned learning with HER: FRPO (both policy steps) against SB3's SAC, all with SB3's HerReplayBuffer
("future" goals, 4 per transition), on SB3's BitFlippingEnv with continuous actions (a goal-conditioned task that
installs from PyPI without a display; gymnasium-robotics' FetchReach does not run on this machine's MuJoCo 4).

Every ``--eval-freq`` steps each run is evaluated (deterministic, ``--eval-episodes`` episodes) and a row with the
success rate and the mean return is appended to ``--csv``. The command behind docs/results_discrete_her.md's HER table:

    python -m benchmarks.her --bits 10 --steps 20000 --eval-freq 2000 --seeds 0 1 --algos frpo-replay frpo-policy sac
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch as th
from stable_baselines3 import SAC, HerReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.envs import BitFlippingEnv

from benchmarks._common import append_csv, git_commit
from sb3_frpo import FRPO

FIELDS = ["commit", "algo", "bits", "seed", "step", "success_rate", "mean_return", "wall_s"]


def evaluate(model, bits: int, episodes: int, seed: int) -> tuple[float, float]:
    env = BitFlippingEnv(n_bits=bits, continuous=True, max_steps=bits)
    env.reset(seed=seed)
    successes, returns = [], []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, total, info = False, 0.0, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
        successes.append(float(info.get("is_success", terminated)))
        returns.append(total)
    return float(np.mean(successes)), float(np.mean(returns))


class Recorder(BaseCallback):
    def __init__(self, args, algo: str, seed: int, commit: str):
        super().__init__()
        self.a, self.algo, self.seed, self.commit = args, algo, seed, commit
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.a.eval_freq == 0:
            success, ret = evaluate(self.model, self.a.bits, self.a.eval_episodes, 10_000 + self.seed)
            row = dict(
                commit=self.commit,
                algo=self.algo,
                bits=self.a.bits,
                seed=self.seed,
                step=self.num_timesteps,
                success_rate=round(success, 3),
                mean_return=round(ret, 2),
                wall_s=round(time.perf_counter() - self.start, 1),
            )
            append_csv(self.a.csv, FIELDS, row, echo=True)
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bits", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument(
        "--algos", nargs="+", default=["frpo-replay", "frpo-policy", "sac"], choices=["frpo-replay", "frpo-policy", "sac"]
    )
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--csv", default=os.path.join("docs", "results", "her.csv"))
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    commit = git_commit()
    for seed in args.seeds:
        for algo in args.algos:
            env = BitFlippingEnv(n_bits=args.bits, continuous=True, max_steps=args.bits)
            common = dict(
                replay_buffer_class=HerReplayBuffer,
                replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
                learning_starts=args.learning_starts,
                seed=seed,
                verbose=0,
            )
            if algo == "sac":
                model = SAC("MultiInputPolicy", env, **common)
            else:
                model = FRPO("MultiInputPolicy", env, policy_actions=algo.split("-")[1], **common)
            model.learn(args.steps, callback=Recorder(args, algo, seed, commit))


if __name__ == "__main__":
    main()
