"""
Memory of a 1M-transition replay buffer for Humanoid-v5 (348-dim observations, 17-dim actions): FRPO's Monte-Carlo
buffer in SB3's memory-saving layout against SB3's own ``optimize_memory_usage=True`` buffer, each filled in a
fresh process (so every page is touched), reporting the arrays' bytes and the process's peak RSS.

    python -m benchmarks.memory --size 1000000
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys

import numpy as np

from benchmarks._common import package_env

OBS_DIM, ACT_DIM = 348, 17  # Humanoid-v5


def fill(kind: str, size: int) -> dict:
    from gymnasium import spaces
    from stable_baselines3.common.buffers import ReplayBuffer

    from sb3_frpo.common.buffers import MonteCarloReplayBuffer

    obs = spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float64)  # Humanoid's dtype; SB3 keeps it
    act = spaces.Box(-0.4, 0.4, (ACT_DIM,), np.float32)
    if kind == "sb3":
        buf = ReplayBuffer(size, obs, act, device="cpu", optimize_memory_usage=True, handle_timeout_termination=False)
        names = ["observations", "actions", "rewards", "dones", "timeouts"]
    else:
        buf = MonteCarloReplayBuffer(size, obs, act, device="cpu", optimize_memory_usage=True, gamma=0.99)
        names = ["observations", "actions", "rewards", "dones", "timeouts", "mc_returns", "episode_ends"]
    for name in names:  # touch every page, as a full buffer would
        getattr(buf, name)[...] = 1
    arrays = {name: int(getattr(buf, name).nbytes) for name in names}
    return {
        "kind": kind,
        "arrays": arrays,
        "total": sum(arrays.values()),
        "peak_rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=1_000_000)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(fill(args.child, args.size)))
        return
    results = {}
    for kind in ("sb3", "frpo"):
        out = subprocess.run(
            [sys.executable, "-m", "benchmarks.memory", "--size", str(args.size), "--child", kind],
            capture_output=True,
            text=True,
            check=True,
            env=package_env(),
        )
        results[kind] = json.loads(out.stdout.strip().splitlines()[-1])
    sb3, frpo = results["sb3"], results["frpo"]
    return_column = args.size * 4
    print(f"# {args.size} transitions, Humanoid-v5 shapes (obs {OBS_DIM}, float64 as the env; actions {ACT_DIM})")
    print("| buffer | array bytes | peak RSS |")
    print("|---|---|---|")
    print(
        "| SB3 ReplayBuffer(optimize_memory_usage=True) | "
        f"{sb3['total'] / 2**20:.1f} MiB | {sb3['peak_rss'] / 2**20:.1f} MiB |"
    )
    print(
        "| FRPO MonteCarloReplayBuffer(optimize_memory_usage=True) | "
        f"{frpo['total'] / 2**20:.1f} MiB | {frpo['peak_rss'] / 2**20:.1f} MiB |"
    )
    print(
        f"target: FRPO <= SB3 + return column ({return_column / 2**20:.1f} MiB) = "
        f"{(sb3['total'] + return_column) / 2**20:.1f} MiB "
        f"-> {'met' if frpo['total'] <= sb3['total'] + return_column else 'missed'}; "
        f"FRPO arrays {frpo['arrays']}"
    )


if __name__ == "__main__":
    main()
