"""
Train the behaviour agent of the offline datasets (D4RL's recipe, Fu et al., 2020, Sec. 5): one SAC run whose
checkpoints give the "medium" policy (about a third of the expert's return), whose final model is the "expert", and
whose replay buffer up to the medium checkpoint is "medium-replay".

Every ``--checkpoint-freq`` steps the model is saved (``{out}/{env}-sac-seed{seed}-{step}.zip``) and evaluated over
``--eval-episodes`` episodes, deterministically and stochastically (D4RL's datasets act stochastically); a row per
checkpoint is appended to ``--csv``. At the end the replay buffer is saved (``...-replay.pkl``); it is never wrapped
(``buffer_size`` = the budget), so its first ``t`` transitions are the training run up to step ``t``.
``benchmarks/offline.py --behaviour-dir`` then picks the checkpoints and builds the datasets.

The run behind docs/results/offline_datasets.md (one torch thread; about 80 minutes with a second run beside it):

    python benchmarks/behaviour.py --env Hopper-v5 --steps 300000 --checkpoint-freq 20000 --seed 0
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium as gym
import numpy as np
import torch as th
from _common import append_csv, git_commit
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

FIELDS = ["commit", "env", "seed", "step", "deterministic_return", "stochastic_return", "normalized_stochastic", "wall_s"]


def checkpoint_path(out_dir: str, env_id: str, seed: int, step: int) -> str:
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-{step}.zip")


def replay_path(out_dir: str, env_id: str, seed: int) -> str:
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-replay.pkl")


class Checkpoints(BaseCallback):
    def __init__(self, args: argparse.Namespace, commit: str):
        super().__init__()
        self.a, self.commit = args, commit
        self.eval_env = Monitor(gym.make(args.env))
        self.eval_env.reset(seed=20_000 + args.seed)
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        if self.num_timesteps % self.a.checkpoint_freq != 0:
            return True
        from sb3_frpo.datasets import normalized_score

        self.model.save(checkpoint_path(self.a.out, self.a.env, self.a.seed, self.num_timesteps))
        det, _ = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.a.eval_episodes, deterministic=True)
        sto, _ = evaluate_policy(self.model, self.eval_env, n_eval_episodes=self.a.eval_episodes, deterministic=False)
        row = dict(
            commit=self.commit,
            env=self.a.env,
            seed=self.a.seed,
            step=self.num_timesteps,
            deterministic_return=round(float(det), 1),
            stochastic_return=round(float(sto), 1),
            normalized_stochastic=round(float(normalized_score(self.a.env, sto)), 1),
            wall_s=round(time.perf_counter() - self.start, 1),
        )
        append_csv(self.a.csv, FIELDS, row, echo=True)
        return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--checkpoint-freq", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-starts", type=int, default=10_000, help="the RL Zoo's SAC MuJoCo setting")
    parser.add_argument("--out", default=os.path.join("benchmarks", "models"))
    parser.add_argument("--csv", default=os.path.join("docs", "results", "behaviour.csv"))
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    os.makedirs(args.out, exist_ok=True)
    np.random.seed(args.seed)
    agent = SAC("MlpPolicy", args.env, learning_starts=args.learning_starts, buffer_size=args.steps, seed=args.seed)
    agent.learn(args.steps, callback=Checkpoints(args, git_commit()))
    agent.save_replay_buffer(replay_path(args.out, args.env, args.seed))


if __name__ == "__main__":
    main()
