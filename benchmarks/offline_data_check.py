"""
Checks of the offline protocol's data and evaluation, beside the learners' rows (``benchmarks/offline_protocol.py``):

- the behaviour checkpoints that made medium and expert, evaluated through the offline runner's own evaluation
  (``evaluate_normalized``, deterministic), so a low learner row is not the evaluation's doing;
- each dataset's transitions chain (``next_observations[t] == observations[t + 1]`` inside episodes), its episode
  lengths, and how close its actions are to the behaviour policy's deterministic action on the same observations
  (the data were collected with SAC's stochastic actions).

Writes a markdown table (``--out``)::

    python -m benchmarks.offline_data_check --data-dir ~/.cache/sb3-frpo/data/d4rl \
        --out docs/results/offline_protocol/data_check.md
"""

from __future__ import annotations

import argparse
import csv
import os

import numpy as np
import torch

from benchmarks._common import git_commit
from benchmarks.offline_datasets import pick_checkpoints
from sb3_frpo.datasets import evaluate_normalized, load_dataset, load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--data-dir", default=os.path.expanduser("~/.cache/sb3-frpo/data/d4rl"))
    parser.add_argument("--behaviour-dir", default=os.path.join("benchmarks", "behaviour_policies"))
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--sample", type=int, default=20000, help="transitions compared with the policy's action")
    parser.add_argument("--out", default=os.path.join("docs", "results", "offline_protocol", "data_check.md"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    with open(os.path.join(args.behaviour_dir, "behaviour.csv"), newline="") as f:  # the rows the datasets were picked by
        medium_step, expert_step = pick_checkpoints([r for r in csv.DictReader(f) if r["env"] == args.env])
    lines = [
        f"Written at commit {git_commit()} by `python -m benchmarks.offline_data_check --env {args.env}` "
        f"(the behaviour checkpoints D4RL's rule picks, `pick_checkpoints`; deterministic evaluation over "
        f"{args.episodes} episodes, seed 123; actions compared on the first {args.sample} transitions).",
        "",
        "| dataset | behaviour checkpoint | its evaluation: return (normalized) | episodes | mean length "
        "| transitions chain | mean abs(action − policy's deterministic action) | correlation |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for kind, step in (("medium", medium_step), ("expert", expert_step)):
        policy = load_policy(os.path.join(args.behaviour_dir, f"{args.env}-sac-seed0-{step}.zip"), "sac")
        result = evaluate_normalized(policy, args.env, n_episodes=args.episodes, seed=123)
        ds = load_dataset(os.path.join(args.data_dir, f"{args.env}-{kind}.hdf5"))
        ends = np.asarray(ds.terminals, bool) | np.asarray(ds.timeouts, bool)
        inside = ~ends[:-1]
        chains = bool(np.array_equal(ds.next_observations[:-1][inside], ds.observations[1:][inside]))
        n = min(args.sample, len(ds))
        acts = np.asarray(ds.actions[:n])
        det = policy.predict(np.asarray(ds.observations[:n]), deterministic=True)[0]
        lines.append(
            f"| {kind} | {step} | {result['return_mean']:.1f} ({result['normalized_mean']:.1f}) | {int(ends.sum())} | "
            f"{len(ds) / max(int(ends.sum()), 1):.0f} | {'yes' if chains else 'NO'} | "
            f"{np.abs(acts - det).mean():.3f} | {np.corrcoef(acts.ravel(), det.ravel())[0, 1]:.3f} |"
        )
        print(lines[-1], flush=True)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        f.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
