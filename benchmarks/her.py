"""
Goal-conditioned learning with HER: FRPO (both policy steps) against SB3's SAC, all with SB3's HerReplayBuffer
("future" goals, 4 per transition), on SB3's BitFlippingEnv with continuous actions (a goal-conditioned task that
installs from PyPI without a display; gymnasium-robotics' FetchReach does not run on this machine's MuJoCo 4).

Each run is one process of the resumable runner (benchmarks/runner.py, ``HerRunSpec``: a checkpoint every
evaluation outside the repository, finished runs skipped, a killed run resumed by the same command). Every
``--eval-freq`` steps each run is evaluated (deterministic, ``--eval-episodes`` episodes on an env of its own,
reseeded from the run's seed and the step) and a row with the success rate and the mean return is appended to
``--csv``. The rows before issue #46 were written by this script's own loop (one evaluation env seeded once per run).
The command behind docs/results_discrete_her.md's HER table:

    python -m benchmarks.her --bits 10 --steps 20000 --eval-freq 2000 --seeds 0 1 --algos frpo-replay frpo-policy sac
"""

from __future__ import annotations

import argparse
import os

from benchmarks.runner import HerRunSpec, run_all

LEARNERS = ("frpo-replay", "frpo-policy", "sac")
#: The rows of docs/results_discrete_her.md's HER table: the experiment ``her`` (``python -m benchmarks run her``).
CSV = os.path.join("docs", "results", "her.csv")
COMMITTED = dict(bits=10, steps=20_000, eval_freq=2_000, seeds=(0, 1), algos=LEARNERS)


def her_specs(
    bits: int = 10,
    steps: int = 20_000,
    eval_freq: int = 2_000,
    eval_episodes: int = 20,
    seeds: list[int] | tuple[int, ...] = (0,),
    algos: list[str] | tuple[str, ...] = LEARNERS,
    learning_starts: int = 1000,
    checkpoint_freq: int | None = None,
) -> list[HerRunSpec]:
    """The runs, seed by seed, learner by learner (``frpo-<step>``: FRPO with that policy step); checkpoints every
    ``checkpoint_freq`` env steps (default: every evaluation)."""
    common = {
        "replay_buffer_class": "HerReplayBuffer",
        "replay_buffer_kwargs": {"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        "learning_starts": learning_starts,
    }
    base = dict(env="BitFlipping", steps=steps, eval_freq=eval_freq, eval_episodes=eval_episodes)
    every = checkpoint_freq or eval_freq
    specs = []
    for seed in seeds:
        for learner in algos:
            if learner == "sac":
                specs.append(HerRunSpec(algo="sac", seed=seed, n_bits=bits, checkpoint_freq=every, kwargs=common, **base))
            else:
                step = learner.split("-")[1]
                kwargs = {**common, "policy_actions": step}
                specs.append(
                    HerRunSpec(
                        algo="frpo",
                        seed=seed,
                        n_bits=bits,
                        checkpoint_freq=every,
                        divergence="pearson",
                        variant=step,
                        kwargs=kwargs,
                        **base,
                    )
                )
    return specs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bits", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=list(LEARNERS), choices=LEARNERS)
    parser.add_argument("--learning-starts", type=int, default=1000)
    parser.add_argument("--csv", default=CSV)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time, one process each")
    parser.add_argument(
        "--checkpoint-freq", type=int, default=None, help="env steps between checkpoints (default: every evaluation)"
    )
    args = parser.parse_args()
    os.makedirs(os.path.dirname(args.csv) or ".", exist_ok=True)
    specs = her_specs(
        args.bits, args.steps, args.eval_freq, args.eval_episodes, args.seeds, args.algos, args.learning_starts,
        args.checkpoint_freq,
    )  # fmt: skip
    codes = run_all(specs, args.csv, args.csv, jobs=args.jobs, threads=args.threads)
    if any(codes.values()):
        raise SystemExit(f"runs failed: {codes}")


if __name__ == "__main__":
    main()
