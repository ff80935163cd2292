"""
Build D4RL-style Hopper datasets from the behaviour run of ``benchmarks/behaviour.py`` (D4RL's recipes, Fu et al.,
2020, Sec. 5), with the repository's own tools (``sb3_frpo.datasets``), and write their summary statistics:

- **medium**: ``--steps`` transitions of the checkpoint ``--medium-step`` (about a third of the expert's return)
  acting stochastically;
- **medium-replay**: the behaviour run's replay buffer up to ``--medium-step`` (the first transitions of the unwrapped
  buffer ``benchmarks/behaviour.py`` saves);
- **expert**: ``--steps`` transitions of the checkpoint ``--expert-step`` acting stochastically;
- **medium-expert**: medium followed by expert.

medium-replay is left out (said in the output) where ``--behaviour-dir`` has no replay buffer: the two checkpoints
behind docs/results/offline_datasets.md are committed in ``benchmarks/behaviour_policies/`` (the behaviour run's
buffer, hundreds of MB, is not), so medium, expert and medium-expert are rebuilt from them without the behaviour run:

    python benchmarks/offline_datasets.py --env Hopper-v5 --seed 0 --medium-step 260000 --expert-step 300000 \\
        --steps 1000000 --behaviour-dir benchmarks/behaviour_policies

The HDF5 files (``{out}/{env}-{kind}.hdf5``) are not committed; the summary (``--summary``: transitions, episodes,
returns, normalized returns, a SHA-256 of the arrays) is, so a rebuilt dataset can be checked against it. The command
behind docs/results/offline_datasets.md:

    python benchmarks/behaviour.py --env Hopper-v5 --steps 300000 --checkpoint-freq 20000 --seed 0
    python benchmarks/offline_datasets.py --env Hopper-v5 --seed 0 --medium-step 260000 --expert-step 300000 \\
        --steps 1000000
"""

from __future__ import annotations

import argparse
import hashlib
import os
import pickle

import numpy as np
from _common import git_commit

from sb3_frpo.datasets import collect, from_replay_buffer, load_policy, medium_expert, normalized_score, save_hdf5
from sb3_frpo.datasets.core import Dataset

KINDS = ("medium", "medium-replay", "expert", "medium-expert")


def array_checksum(dataset: Dataset) -> str:
    """SHA-256 of the dataset's arrays (observations, actions, rewards, terminals, timeouts, next observations)."""
    digest = hashlib.sha256()
    for key, arr in dataset.as_dict().items():
        digest.update(key.encode())
        digest.update(np.ascontiguousarray(arr).tobytes())
    return digest.hexdigest()


def replay_prefix(path: str, steps: int, env_id: str) -> Dataset:
    """The first ``steps`` transitions of a saved, unwrapped SB3 replay buffer (the training run up to ``steps``)."""
    with open(path, "rb") as f:
        buffer = pickle.load(f)
    stored = buffer.buffer_size if buffer.full else buffer.pos
    if buffer.full and buffer.pos != 0:
        raise SystemExit(f"{path}: the buffer wrapped around, so its first transitions are not the run's first steps")
    buffer.full, buffer.pos = False, min(stored, steps)  # what from_replay_buffer reads: transitions [0, pos)
    dataset = from_replay_buffer(buffer, source=f"{path}[:{steps}]")
    dataset.env_id = env_id
    dataset.metadata["kind"] = "medium-replay"
    return dataset


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--behaviour-dir", default=os.path.join("benchmarks", "models"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the behaviour run")
    parser.add_argument("--medium-step", type=int, required=True)
    parser.add_argument("--expert-step", type=int, required=True)
    parser.add_argument("--steps", type=int, default=1_000_000, help="transitions of medium and of expert")
    parser.add_argument("--out", default=os.path.join("benchmarks", "data", "d4rl"))
    parser.add_argument("--summary", default=os.path.join("docs", "results", "offline_datasets.md"))
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    commit = git_commit()  # the code that runs (read now: the build takes a while)
    checkpoint = lambda step: os.path.join(args.behaviour_dir, f"{args.env}-sac-seed{args.seed}-{step}.zip")  # noqa: E731
    medium = collect(args.env, load_policy(checkpoint(args.medium_step), "sac"), args.steps, seed=1, kind="medium")
    expert = collect(args.env, load_policy(checkpoint(args.expert_step), "sac"), args.steps, seed=2, kind="expert")
    datasets = {"medium": medium, "expert": expert, "medium-expert": medium_expert(medium, expert)}
    replay = os.path.join(args.behaviour_dir, f"{args.env}-sac-seed{args.seed}-replay.pkl")
    if os.path.exists(replay):
        datasets["medium-replay"] = replay_prefix(replay, args.medium_step, args.env)
    else:
        print(f"medium-replay left out: no replay buffer {replay} (benchmarks/behaviour.py saves it)", flush=True)
    lines = [
        f"Built at commit {commit} by `python benchmarks/offline_datasets.py --env {args.env} --seed {args.seed} "
        f"--medium-step {args.medium_step} --expert-step {args.expert_step} --steps {args.steps}` from the behaviour "
        f"run of `benchmarks/behaviour.py` (SAC, seed {args.seed}); normalized with D4RL's hopper references.",
        "",
        "| dataset | transitions | episodes | return mean | min | max | normalized mean | SHA-256 of the arrays |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind in (k for k in KINDS if k in datasets):
        ds = datasets[kind]
        save_hdf5(ds, os.path.join(args.out, f"{args.env}-{kind}.hdf5"))
        ret = ds.episode_returns()
        lines.append(
            f"| {kind} | {len(ds)} | {len(ret)} | {ret.mean():.1f} | {ret.min():.1f} | {ret.max():.1f} | "
            f"{float(normalized_score(args.env, ret.mean())):.1f} | `{array_checksum(ds)[:16]}` |"
        )
        print(lines[-1], flush=True)
    with open(args.summary, "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
