"""
Draw the FRPO training metrics of a tensorboard run (train/lambda, train/clip_ratio, train/weight_mean,
rollout/ep_rew_mean) into one PNG, as tensorboard's scalar dashboard shows them.

    sb3-frpo train --timesteps 20000 --log-dir runs
    python -m benchmarks.plot_tensorboard runs/tensorboard/Pendulum-v1_pearson_seed0_1 docs/_static/metrics_pendulum.png
"""

import argparse
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

KEYS = ["train/lambda", "train/clip_ratio", "train/weight_mean", "rollout/ep_rew_mean"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("out")
    args = parser.parse_args()
    acc = EventAccumulator(args.run_dir)
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    fig, axes = plt.subplots(1, len(KEYS), figsize=(16, 3.4))
    for key, ax in zip(KEYS, axes, strict=False):
        if key in tags:
            events = acc.Scalars(key)
            ax.plot([e.step for e in events], [e.value for e in events], color="#f57c00")
        ax.set_title(key, fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    if "train/clip_ratio" in tags:
        axes[1].axhline(0.15, color="k", ls="--", lw=0.8, label="C_target")
        axes[1].legend(fontsize=8)
    fig.suptitle(f"tensorboard scalars of run {os.path.basename(os.path.normpath(args.run_dir))}", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)


if __name__ == "__main__":
    main()
