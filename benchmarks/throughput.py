"""
Env steps per second of FRPO against SB3's SAC and TD3 with the same shapes, measured in one run.

Same environment, network sizes, batch size, train_freq, gradient_steps and learning_starts for all three; each
algorithm first fills ``--learning-starts`` steps (not timed), then ``--steps`` steps are timed, each with one
gradient step. Algorithms alternate over ``--repeats`` rounds so that machine noise hits all of them alike; the
median is reported.

    python benchmarks/throughput.py --env Hopper-v5 --steps 2000 --repeats 3
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import torch as th
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.callbacks import BaseCallback

from sb3_frpo import FRPO


class _Timer(BaseCallback):
    """Starts the clock when learning starts (after the warm-up steps)."""

    def __init__(self, learning_starts: int):
        super().__init__()
        self.learning_starts = learning_starts
        self.t0: float | None = None
        self.steps_at_t0 = 0

    def _on_step(self) -> bool:
        if self.t0 is None and self.num_timesteps >= self.learning_starts:
            self.t0 = time.perf_counter()
            self.steps_at_t0 = self.num_timesteps
        return True


def measure(algo: str, env_id: str, steps: int, learning_starts: int, batch_size: int, net: list[int], seed: int, device: str) -> float:
    common = dict(
        learning_starts=learning_starts,
        batch_size=batch_size,
        train_freq=1,
        gradient_steps=1,
        buffer_size=steps + learning_starts + 10,
        policy_kwargs=dict(net_arch=net),
        seed=seed,
        device=device,
        verbose=0,
    )
    cls = {"frpo": FRPO, "sac": SAC, "td3": TD3}[algo]
    model = cls("MlpPolicy", env_id, **common)
    timer = _Timer(learning_starts)
    model.learn(learning_starts + steps, callback=timer)
    if device.startswith("cuda"):
        th.cuda.synchronize()
    elapsed = time.perf_counter() - timer.t0
    return (model.num_timesteps - timer.steps_at_t0) / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=2000, help="timed env steps per algorithm and round")
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--net", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--algos", nargs="+", default=["frpo", "sac", "td3"])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    args = parser.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)

    print(
        f"# {args.env}, net {args.net}, batch {args.batch_size}, train_freq 1, gradient_steps 1, "
        f"{args.steps} timed steps after {args.learning_starts}, {args.repeats} rounds, device {args.device}, "
        f"torch {th.__version__} ({th.get_num_threads()} threads), {platform.processor() or platform.machine()}"
    )
    results: dict[str, list[float]] = {algo: [] for algo in args.algos}
    for round_ in range(args.repeats):
        for algo in args.algos:
            sps = measure(algo, args.env, args.steps, args.learning_starts, args.batch_size, args.net, round_, args.device)
            results[algo].append(sps)
            print(f"round {round_}: {algo:5s} {sps:7.1f} env steps/s", flush=True)

    med = {algo: statistics.median(v) for algo, v in results.items()}
    print("\n| algorithm | env steps/s (median) | rounds |")
    print("|---|---|---|")
    for algo, value in med.items():
        print(f"| {algo} | {value:.1f} | {', '.join(f'{v:.1f}' for v in results[algo])} |")
    if "frpo" in med:
        for other in ("sac", "td3"):
            if other in med:
                print(f"FRPO/{other.upper()} = {med['frpo'] / med[other]:.2f}")


if __name__ == "__main__":
    main()
