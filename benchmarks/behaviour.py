"""
Train the behaviour agent of the offline datasets (D4RL's recipe, Fu et al., 2020, Sec. 5): one SAC run whose
checkpoints give the "medium" policy (about a third of the expert's return), whose final model is the "expert", and
whose replay buffer up to the medium checkpoint is "medium-replay".

The run is one process of the resumable runner (benchmarks/runner.py, ``BehaviourRunSpec``). Every
``--checkpoint-freq`` steps the model is saved (``{out}/{env}-sac-seed{seed}-{step}.zip``) and evaluated over
``--eval-episodes`` episodes, deterministically and stochastically (D4RL's datasets act stochastically, reseeded from
the run's seed and the step); a row per checkpoint is appended to ``--csv``. At the end the replay buffer is saved
(``...-replay.pkl``); it is never wrapped (``buffer_size`` = the budget), so its first ``t`` transitions are the
training run up to step ``t``. ``benchmarks/offline_datasets.py --behaviour-dir`` then picks the checkpoints and builds
the datasets.

A stopped run resumes from its last checkpoint (the runner's, outside the repository: ``$SB3_FRPO_RUNS`` or
``~/.cache/sb3-frpo/runs``), its rows past it dropped and measured again. The run from then on takes other random
numbers than an unstopped one would, and starts a new episode, the stored one being ended as SB3 ends an episode cut
short: a resumed run is one SAC run with a stop in it, not the same run. A run whose final row is in ``--csv`` is
finished and not run again. The rows of docs/results/behaviour.csv were written by this script's own loop before
issue #46 (one evaluation env seeded once per run); the columns are the same.

The run behind docs/results/offline_datasets.md (one torch thread; about 80 minutes with a second run beside it):

    python -m benchmarks.behaviour --env Hopper-v5 --steps 300000 --checkpoint-freq 20000 --seed 0
"""

from __future__ import annotations

import argparse
import os

from benchmarks.runner import BehaviourRunSpec, run_all

#: The run behind docs/results/offline_datasets.md: the experiment ``behaviour`` (``python -m benchmarks run behaviour``).
CSV = os.path.join("docs", "results", "behaviour.csv")
MODELS = os.path.join("benchmarks", "models")
COMMITTED = dict(env="Hopper-v5", steps=300_000, checkpoint_freq=20_000, seed=0)


def behaviour_spec(
    env: str = "Hopper-v5",
    steps: int = 300_000,
    checkpoint_freq: int = 20_000,
    seed: int = 0,
    eval_episodes: int = 10,
    learning_starts: int = 10_000,
    out: str = MODELS,
) -> BehaviourRunSpec:
    """The run: SAC on SB3's defaults with the zoo's ``learning_starts``, the buffer never wrapped."""
    return BehaviourRunSpec(
        algo="sac",
        env=env,
        seed=seed,
        steps=steps,
        eval_freq=checkpoint_freq,
        eval_episodes=eval_episodes,
        checkpoint_freq=checkpoint_freq,
        kwargs={"learning_starts": learning_starts, "buffer_size": steps},
        out=out,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--checkpoint-freq", type=int, default=20_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learning-starts", type=int, default=10_000, help="the RL Zoo's SAC MuJoCo setting")
    parser.add_argument("--out", default=MODELS)
    parser.add_argument("--csv", default=CSV)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    os.makedirs(os.path.dirname(args.csv) or ".", exist_ok=True)
    spec = behaviour_spec(
        args.env, args.steps, args.checkpoint_freq, args.seed, args.eval_episodes, args.learning_starts, args.out
    )
    codes = run_all([spec], args.csv, args.csv, jobs=1, threads=args.threads)
    if any(codes.values()):
        raise SystemExit(f"the behaviour run failed: {codes}")


if __name__ == "__main__":
    main()
