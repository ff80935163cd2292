"""
Goal-conditioned learning with HER: FRPO (both policy steps) against SB3's SAC, all with SB3's HerReplayBuffer
("future" goals, 4 per transition), on SB3's BitFlippingEnv with continuous actions (a goal-conditioned task that
installs from PyPI without a display; gymnasium-robotics' FetchReach does not run on this machine's MuJoCo 4).

Each run is one process of the resumable runner (benchmarks/runner.py, ``HerRunSpec``: a checkpoint every
evaluation outside the repository, finished runs skipped, a killed run resumed by the same command). Every
``eval_freq`` steps each run is evaluated (deterministic, ``eval_episodes`` episodes on an env of its own, reseeded
from the run's seed and the step) and a row with the success rate and the mean return is appended to
docs/results/her.csv (its earliest rows were written by an older loop, one evaluation env seeded once per run).
The runs behind docs/results_discrete_her.md's HER table (``COMMITTED``):

    python -m benchmarks run her
"""

from __future__ import annotations

import os

from benchmarks.runner import HerRunSpec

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
