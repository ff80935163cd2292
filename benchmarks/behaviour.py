"""
Train the behaviour agent of the offline datasets (D4RL's recipe, Fu et al., 2020, Sec. 5): one SAC run whose
checkpoints give the "medium" policy (about a third of the expert's return), whose final model is the "expert", and
whose replay buffer up to the medium checkpoint is "medium-replay".

Every ``--checkpoint-freq`` steps the model is saved (``{out}/{env}-sac-seed{seed}-{step}.zip``) and evaluated over
``--eval-episodes`` episodes, deterministically and stochastically (D4RL's datasets act stochastically); a row per
checkpoint is appended to ``--csv``. At the end the replay buffer is saved (``...-replay.pkl``); it is never wrapped
(``buffer_size`` = the budget), so its first ``t`` transitions are the training run up to step ``t``.
``benchmarks/offline.py --behaviour-dir`` then picks the checkpoints and builds the datasets.

A stopped run resumes: at each checkpoint the replay buffer is saved beside the model (atomically, then a marker
``{out}/{env}-sac-seed{seed}-resume.json`` naming the step), and the same command, run again, loads the last marked
checkpoint and its buffer, drops the rows past it from ``--csv`` and trains on from there. The run from then on takes
other random numbers than an unstopped one would, and starts a new episode, the stored one being ended as SB3 ends an
episode cut short: a resumed run is one SAC run with a stop in it, not the same run. A finished run (its replay buffer
saved) is not run again.

The run behind docs/results/offline_datasets.md (one torch thread; about 80 minutes with a second run beside it):

    python -m benchmarks.behaviour --env Hopper-v5 --steps 300000 --checkpoint-freq 20000 --seed 0
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from benchmarks._common import append_csv, git_commit
from benchmarks.runner import RowFormat, drop_rows
from sb3_frpo.common.checkpoints import atomic_write

FIELDS = ["commit", "env", "seed", "step", "deterministic_return", "stochastic_return", "normalized_stochastic", "wall_s"]


def checkpoint_path(out_dir: str, env_id: str, seed: int, step: int) -> str:
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-{step}.zip")


def replay_path(out_dir: str, env_id: str, seed: int) -> str:
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-replay.pkl")


def resume_path(out_dir: str, env_id: str, seed: int) -> str:
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-resume.json")


def partial_replay_path(out_dir: str, env_id: str, seed: int, step: int) -> str:
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-replay-{step}.pkl")


def mark_the_stop(buffer: Any) -> None:
    """
    A resumed run starts a new episode: its last stored transition ends the episode it was in, as SB3 stores an
    episode cut short (``done`` and ``timeout``), unless that episode had ended there anyway.
    """
    last = (buffer.pos - 1) % buffer.buffer_size
    if not buffer.dones[last].all():
        buffer.dones[last] = 1.0
        if getattr(buffer, "handle_timeout_termination", False):
            buffer.timeouts[last] = 1.0


#: How the behaviour rows are keyed for runner.drop_rows: one run per (env, seed), its checkpoints by step.
ROWS = RowFormat(tuple(FIELDS), (), ("env", "seed"), "step")


def drop_rows_after(path: str, env_id: str, seed: int, step: int) -> int:
    """
    Remove the rows of the run (``env_id``, ``seed``) past ``step`` from ``path``: what a stopped run wrote after its
    last marked checkpoint (``step`` 0: all of a run that left no checkpoint to resume from).
    """
    return drop_rows(path, FIELDS, (env_id, str(seed)), step, ROWS)


def read_marker(path: str) -> dict | None:
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


class Checkpoints(BaseCallback):
    def __init__(self, args: argparse.Namespace, commit: str, wall_before: float = 0.0, eval_seed: int | None = None):
        super().__init__()
        self.a, self.commit = args, commit
        self.eval_env = Monitor(gym.make(args.env))
        self.eval_env.reset(seed=20_000 + args.seed if eval_seed is None else eval_seed)
        self.start = time.perf_counter() - wall_before
        self.pending: dict | None = None  # the checkpoint whose buffer is saved one step later

    def save_resume_point(self) -> None:
        """
        The buffer of the checkpoint at step ``t`` (``t`` transitions: SB3 stores step t's transition after the
        callback of step t, so it is saved at step t + 1), then the marker naming ``t``, then the older buffer removed:
        the marker always names a checkpoint whose model and buffer are both on disk.
        """
        assert self.pending is not None
        a, step = self.a, self.pending["step"]
        atomic_write(partial_replay_path(a.out, a.env, a.seed, step), self.model.save_replay_buffer)
        previous = read_marker(resume_path(a.out, a.env, a.seed))
        marker = json.dumps(self.pending).encode()
        atomic_write(resume_path(a.out, a.env, a.seed), lambda f: f.write(marker))
        if previous is not None and os.path.exists(partial_replay_path(a.out, a.env, a.seed, previous["step"])):
            os.remove(partial_replay_path(a.out, a.env, a.seed, previous["step"]))
        self.pending = None

    def _on_step(self) -> bool:
        if self.pending is not None and self.num_timesteps == self.pending["step"] + 1:
            self.save_resume_point()
        if self.num_timesteps % self.a.checkpoint_freq != 0:
            return True
        from sb3_frpo.datasets import normalized_score

        atomic_write(checkpoint_path(self.a.out, self.a.env, self.a.seed, self.num_timesteps), self.model.save)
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
        if self.num_timesteps < self.a.steps:  # the end saves the whole buffer itself
            self.pending = {"step": self.num_timesteps, "wall_s": row["wall_s"]}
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
    if os.path.exists(replay_path(args.out, args.env, args.seed)):
        print(f"{replay_path(args.out, args.env, args.seed)} exists: the behaviour run is finished", flush=True)
        return
    np.random.seed(args.seed)
    marker = resume_path(args.out, args.env, args.seed)
    state = read_marker(marker)
    if state is not None:
        step = int(state["step"])
        dropped = drop_rows_after(args.csv, args.env, args.seed, step)
        print(f"resuming the behaviour run from step {step} (dropped {dropped} rows of {args.csv} past it)", flush=True)
        agent = SAC.load(checkpoint_path(args.out, args.env, args.seed, step), env=gym.make(args.env))
        agent.set_random_seed(args.seed + step)  # new random numbers from here on, the same for the same stop
        agent.load_replay_buffer(partial_replay_path(args.out, args.env, args.seed, step))
        mark_the_stop(agent.replay_buffer)
        callback = Checkpoints(args, git_commit(), float(state["wall_s"]), eval_seed=20_000 + args.seed + step)
        agent.learn(args.steps - step, callback=callback, reset_num_timesteps=False)
    else:
        dropped = drop_rows_after(args.csv, args.env, args.seed, 0)
        if dropped:
            print(f"a new behaviour run: dropped {dropped} rows of {args.csv} of a run that left no checkpoint", flush=True)
        agent = SAC("MlpPolicy", args.env, learning_starts=args.learning_starts, buffer_size=args.steps, seed=args.seed)
        agent.learn(args.steps, callback=Checkpoints(args, git_commit()))
    agent.save_replay_buffer(replay_path(args.out, args.env, args.seed))
    state = read_marker(marker)
    if state is not None:
        os.remove(marker)
        if os.path.exists(partial_replay_path(args.out, args.env, args.seed, state["step"])):
            os.remove(partial_replay_path(args.out, args.env, args.seed, state["step"]))


if __name__ == "__main__":
    main()
