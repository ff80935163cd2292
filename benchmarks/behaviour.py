"""
Train the behaviour agent of the offline datasets (D4RL's recipe, Fu et al., 2020, Sec. 5): one SAC run whose
checkpoints give the "medium" policy (about a third of the expert's return), whose final model is the "expert", and
whose replay buffer up to the medium checkpoint is "medium-replay".

The run is one process of the resumable runner (benchmarks/runner.py, ``BehaviourRunSpec``). Every
``checkpoint_freq`` steps the model is saved (``{out}/{env}-sac-seed{seed}-{step}.zip``) and evaluated over
``eval_episodes`` episodes, deterministically and stochastically (D4RL's datasets act stochastically, reseeded from
the run's seed and the step); a row per checkpoint is appended to docs/results/behaviour.csv. At the end the replay
buffer is saved (``...-replay.pkl``); it is never wrapped (``buffer_size`` = the budget), so its first ``t``
transitions are the training run up to step ``t``. ``benchmarks/offline_datasets.py --behaviour-dir`` then picks the
checkpoints and builds the datasets.

A stopped run resumes from its last checkpoint (the runner's, outside the repository: ``$SB3_FRPO_RUNS`` or
``~/.cache/sb3-frpo/runs``), its rows past it dropped and measured again. The run from then on takes other random
numbers than an unstopped one would, and starts a new episode, the stored one being ended as SB3 ends an episode cut
short: a resumed run is one SAC run with a stop in it, not the same run. A run whose final row is in the CSV is
finished and not run again. The rows of docs/results/behaviour.csv were written by an older loop (one evaluation env
seeded once per run); the columns are the same.

The run behind docs/results/offline_datasets.md (``COMMITTED``; one torch thread, about 80 minutes with a second run
beside it):

    python -m benchmarks run behaviour
"""

from __future__ import annotations

import os

from benchmarks.runner import BehaviourRunSpec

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
