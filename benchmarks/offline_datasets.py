"""
Build D4RL-style Hopper datasets from the behaviour run of ``benchmarks/behaviour.py`` (D4RL's recipes, Fu et al.,
2020, Sec. 5), with the repository's own tools (``sb3_frpo.datasets``), and write their summary statistics:

- **medium**: ``--steps`` transitions of the checkpoint ``--medium-step`` (about a third of the expert's return)
  acting stochastically;
- **medium-replay**: the behaviour run's replay buffer up to ``--medium-step`` (the first transitions of the unwrapped
  buffer ``benchmarks/behaviour.py`` saves);
- **expert**: ``--steps`` transitions of the checkpoint ``--expert-step`` acting stochastically;
- **medium-expert**: medium followed by expert.

``--medium-step auto --expert-step auto`` pick the checkpoints by D4RL's rule from the behaviour run's rows
(:func:`pick_checkpoints`). medium-replay is left out (said in the output) where ``--behaviour-dir`` has no replay
buffer. The two checkpoints of the offline protocol's datasets and the behaviour run's rows are committed in
``benchmarks/behaviour_policies/`` (the run's buffer, hundreds of MB, is not), so medium, expert and medium-expert are
rebuilt from them without a new behaviour run:

    python -m benchmarks.offline_datasets --env Hopper-v5 --seed 0 --medium-step auto --expert-step auto \\
        --steps 1000000 --behaviour-dir benchmarks/behaviour_policies \\
        --behaviour-csv benchmarks/behaviour_policies/behaviour.csv

The HDF5 files (``{out}/{env}-{kind}.hdf5``) are not committed; the summary (``--summary``: transitions, episodes,
returns, normalized returns, a SHA-256 of the arrays) is, so a rebuilt dataset can be checked against it. The command
behind docs/results/offline_datasets.md:

    python -m benchmarks run behaviour
    python -m benchmarks.offline_datasets --env Hopper-v5 --seed 0 --medium-step 260000 --expert-step 300000 \\
        --steps 1000000
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import os
import pickle
import shutil

import numpy as np

from benchmarks._common import git_commit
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


def pick_checkpoints(rows: list[dict]) -> tuple[int, int]:
    """
    D4RL's picks from the behaviour run's checkpoint rows (``benchmarks/behaviour.py``'s CSV, one row per checkpoint
    with its ``stochastic_return``; D4RL's datasets act stochastically): the **expert** is the checkpoint with the
    highest return (the latest of equals), the **medium** the earlier checkpoint whose return is closest to a third of
    the expert's ("trained to approximately 1/3 the performance of the expert", Fu et al., 2020, Sec. 5). Returns
    ``(medium_step, expert_step)``.
    """
    points = sorted((int(r["step"]), float(r["stochastic_return"])) for r in rows)
    if len(points) < 2:
        raise ValueError(f"pick_checkpoints needs at least two checkpoint rows, got {len(points)}")
    expert_step, expert_return = max(points, key=lambda p: (p[1], p[0]))
    earlier = [p for p in points if p[0] < expert_step]
    if not earlier:
        raise ValueError(f"the best checkpoint is the first one (step {expert_step}): no earlier checkpoint for medium")
    medium_step = min(earlier, key=lambda p: (abs(p[1] - expert_return / 3), -p[0]))[0]
    return medium_step, expert_step


def step_arg(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a checkpoint step must be an integer or 'auto', got {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--behaviour-dir", default=os.path.join("benchmarks", "models"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the behaviour run")
    parser.add_argument("--medium-step", type=step_arg, required=True, help="a checkpoint's step, or 'auto'")
    parser.add_argument("--expert-step", type=step_arg, required=True, help="a checkpoint's step, or 'auto'")
    parser.add_argument(
        "--behaviour-csv",
        default=os.path.join("docs", "results", "behaviour.csv"),
        help="the behaviour run's checkpoint rows, read by the 'auto' picks (pick_checkpoints)",
    )
    parser.add_argument(
        "--keep-checkpoints",
        default=None,
        help="a folder to copy the two picked checkpoints and --behaviour-csv to before the build (the folder a later "
        "build reads with --behaviour-dir and --behaviour-csv instead of a new behaviour run)",
    )
    parser.add_argument("--steps", type=int, default=1_000_000, help="transitions of medium and of expert")
    parser.add_argument("--out", default=os.path.join("benchmarks", "data", "d4rl"))
    parser.add_argument("--summary", default=os.path.join("docs", "results", "offline_datasets.md"))
    args = parser.parse_args()
    if "auto" in (args.medium_step, args.expert_step):
        with open(args.behaviour_csv, newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["env"] == args.env and int(r["seed"]) == args.seed]
        medium_auto, expert_auto = pick_checkpoints(rows)
        args.medium_step = medium_auto if args.medium_step == "auto" else args.medium_step
        args.expert_step = expert_auto if args.expert_step == "auto" else args.expert_step
        print(f"checkpoints picked from {args.behaviour_csv}: medium {args.medium_step}, expert {args.expert_step}")
    os.makedirs(args.out, exist_ok=True)
    commit = git_commit()  # the code that runs (read now: the build takes a while)
    checkpoint = lambda step: os.path.join(args.behaviour_dir, f"{args.env}-sac-seed{args.seed}-{step}.zip")  # noqa: E731
    if args.keep_checkpoints:
        os.makedirs(args.keep_checkpoints, exist_ok=True)
        for path in (checkpoint(args.medium_step), checkpoint(args.expert_step), args.behaviour_csv):
            shutil.copy2(path, os.path.join(args.keep_checkpoints, os.path.basename(path)))
        print(f"kept the checkpoints {args.medium_step} and {args.expert_step} in {args.keep_checkpoints}", flush=True)
    medium = collect(args.env, load_policy(checkpoint(args.medium_step), "sac"), args.steps, seed=1, kind="medium")
    expert = collect(args.env, load_policy(checkpoint(args.expert_step), "sac"), args.steps, seed=2, kind="expert")
    datasets = {"medium": medium, "expert": expert, "medium-expert": medium_expert(medium, expert)}
    replay = os.path.join(args.behaviour_dir, f"{args.env}-sac-seed{args.seed}-replay.pkl")
    if os.path.exists(replay):
        datasets["medium-replay"] = replay_prefix(replay, args.medium_step, args.env)
    else:
        print(f"medium-replay left out: no replay buffer {replay} (benchmarks/behaviour.py saves it)", flush=True)
    lines = [
        f"Built at commit {commit} by `python -m benchmarks.offline_datasets --env {args.env} --seed {args.seed} "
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
