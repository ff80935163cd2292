"""
Resumable learning runs: one process per run, checkpoints outside the repository, rows written as they come.

A run is a :class:`RunSpec` (learner, env, seed, budget, evaluation protocol, constructor arguments). Every
``eval_freq`` env steps the run is evaluated on its own env instance (``eval_episodes`` deterministic episodes, the
env reseeded from the run's seed and the step, so an evaluation depends on the model alone) and appends

- a row to ``csv`` in the columns of ``docs/results/learning.csv`` (the commit of the code that wrote it), and
- a row to ``diag_csv``: the process's resident memory and, for FRPO, λ, the clipping ratio C, σ and the advantage
  scale on a fresh replay batch (read without moving any of them).

Every ``checkpoint_freq`` env steps (a multiple of ``eval_freq``), after that step's rows, the model and its replay
buffer are written to ``<checkpoint_root>/<run id>/ckpt-<step>/``, each file atomically (``atomic_write``, as
``ResumableCheckpointCallback`` writes), and only then ``latest.json`` is pointed at it. SB3 stores a step's
transition after that step's callback and trains after it, so the checkpoint of step ``t`` is written at the
callback of step ``t + 1``: the model trained on and the buffer holding the first ``t`` transitions, as the run
continues from ``t`` (nothing of the stopped run is lost but the episode it cut, which the resumed one starts anew).
Run the same command again and each run

- whose final row is in ``csv`` is skipped (finished);
- with a checkpoint continues from it; its rows past the checkpoint's step, measured by the continuation that was
  lost, are removed first and measured again, so the CSV never holds two rows of one run and step, nor a row of a
  trajectory that no longer leads to the final one;
- without a checkpoint (never started, or the checkpoint was lost) starts from scratch; its rows, if any, are
  removed first. A lost checkpoint costs a restart, never a wrong row.

The run id names the learner, env, seed and budget, plus a hash of the whole spec: changing any argument makes a new
run. The checkpoint root is ``$SB3_FRPO_RUNS`` or ``~/.cache/sb3-frpo/runs``.

    python -m benchmarks.runner --spec '{"algo": "frpo", "env": "Pendulum-v1", "seed": 0, "steps": 2000, ...}' \
        --csv rows.csv --diag-csv diag.csv

runs one spec in this process; :func:`run_all` runs many, ``jobs`` processes at a time (the engine,
benchmarks/engine.py, runs each as a Ray task instead). The process running a run holds its claim (a lock on
``claim.lock`` in its directory, released when the process ends, however it ends); a run claimed by another process
is not started again but waited for, and continued from its checkpoint if that process stopped short. Two commands
given the same runs (two ``python -m benchmarks run`` commands) thus share them.

An :class:`OfflineRunSpec` is the same for a learner on a fixed dataset (OfflineFRPO, or d3rlpy's IQL and TD3+BC):
its budget, evaluations and checkpoints count gradient steps, its rows are D4RL normalized scores (``OFFLINE_FIELDS``),
its checkpoint is the model with its optimizers and learning-rate schedules (the dataset is read again from
``--data-dir``, ``$SB3_FRPO_DATA`` or ``~/.cache/sb3-frpo/data/d4rl``); ``offline_protocol.py`` runs them.

The kinds of run differ in what they make and write, each a spec class: :class:`HerRunSpec` (her.py, goal-conditioned
rows), :class:`BehaviourRunSpec` (behaviour.py, the offline datasets' SAC run: its models and buffer),
:class:`ComparisonRunSpec` (offline.py, that script's columns and one row per finished run).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import fcntl  # the claims
import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

from benchmarks._common import append_csv, git_commit, locked, package_env

#: The columns of docs/results/learning.csv.
FIELDS = ["commit", "algo", "divergence", "variant", "env", "seed", "step", "mean_return", "std_return", "wall_s"]
#: The diagnostics of each evaluation (empty cells where a learner has no such quantity).
DIAG_FIELDS = [
    "commit",
    "algo",
    "divergence",
    "variant",
    "env",
    "seed",
    "step",
    "rss_mb",
    "lambda",
    "clip_ratio",
    "weight_capped_ratio",
    "weight_mean",
    "policy_std",
    "advantage_scale",
    "temperature",
]
#: Names the run's last complete checkpoint (its step, the wall time so far, its directory, its files).
LATEST_FILE = "latest.json"
LEARNERS = ("frpo", "sac", "td3", "dqn", "qrdqn")
#: The offline rows (docs/results/offline_protocol/): D4RL normalized scores against gradient steps.
#: What identifies an offline row: the run and the gradient step it was measured at.
OFFLINE_IDS = ["commit", "learner", "divergence", "variant", "env", "dataset", "seed", "gradient_steps"]
OFFLINE_FIELDS = [*OFFLINE_IDS, "normalized_score", "normalized_std", "return_mean", "wall_s"]
OFFLINE_DIAG_FIELDS = [*OFFLINE_IDS, "rss_mb", "lambda", "clip_ratio", "weight_capped_ratio", "weight_mean", "temperature"]
OFFLINE_LEARNERS = ("frpo", "iql", "td3bc")


@dataclasses.dataclass(frozen=True)
class RowFormat:
    """How a kind of run writes its rows: the columns, the columns that identify a run, the column of its step."""

    fields: tuple[str, ...]
    diag_fields: tuple[str, ...]
    key_fields: tuple[str, ...]
    step_field: str

    def key_of(self, row: dict) -> tuple[str, ...]:
        return tuple(str(row.get(k) or "") for k in self.key_fields)


#: The replay step's readings of each evaluation (#45; sb3_frpo.common.diagnostics), in their own CSV beside
#: ``diag_csv`` (``step_diagnostics.csv``; the diagnostics' columns stay as their committed rows have them): the
#: correlation of the weights with G − V, the between-state share of the advantage's variance, the shares of
#: the policy's mean actions and of the replay actions at the bounds, and the correlation of the advantage's
#: within-state part ``A − b(s)`` with G − V (empty in the rows written before it was read).
STEP_DIAG_FIELDS = [
    *DIAG_FIELDS[:7],  # the row's identity: commit, algo, divergence, variant, env, seed, step
    "weight_return_corr",
    "between_state_share",
    "mean_action_at_bounds",
    "replay_action_at_bounds",
    "within_state_return_corr",
]
STEP_DIAG_FILE = "step_diagnostics.csv"


def step_diag_path(diag_csv_path: str) -> str:
    """Where the replay step's readings of the runs whose diagnostics go to ``diag_csv_path`` go."""
    return os.path.join(os.path.dirname(diag_csv_path), STEP_DIAG_FILE)


ONLINE = RowFormat(tuple(FIELDS), tuple(DIAG_FIELDS), ("algo", "divergence", "variant", "env", "seed"), "step")
OFFLINE = RowFormat(
    tuple(OFFLINE_FIELDS),
    tuple(OFFLINE_DIAG_FIELDS),
    ("learner", "divergence", "variant", "env", "dataset", "seed"),
    "gradient_steps",
)


#: The learning curves' diagnostics (benchmarks/learning.py's ``sanity.csv``; FRPO's runs only): λ, C, the capped
#: share and the mean weight on a fresh replay batch, the f-divergence between the policy at this evaluation and at
#: the previous one (:func:`policy_f_divergence`; NaN at a run's or a continuation's first), σ, and the per-state
#: step's effective sample size and τ.
SANITY_FIELDS = [
    *DIAG_FIELDS[:7],
    "lambda",
    "clip_ratio",
    "weight_capped_ratio",
    "weight_mean",
    "policy_divergence",
    "policy_std",
    "weight_ess",
    "temperature",
]
SANITY = RowFormat(tuple(FIELDS), tuple(SANITY_FIELDS), ONLINE.key_fields, "step")
#: The online runs' diagnostics by name (``run_all(..., diagnostics=NAME)``): the long runs' (``diag_csv`` in
#: :data:`DIAG_FIELDS`, and the replay step's readings beside it) and the learning curves' (:data:`SANITY_FIELDS`).
DIAGNOSTICS = {"runs": ONLINE, "sanity": SANITY}


def default_checkpoint_root() -> str:
    return os.environ.get("SB3_FRPO_RUNS") or os.path.join(os.path.expanduser("~"), ".cache", "sb3-frpo", "runs")


def check_schedule(spec: Any, budget: str) -> None:
    """A run's budget (the field ``budget``), evaluation and checkpoint periods: positive, the periods dividing it."""
    for name in (budget, "eval_freq", "eval_episodes", "checkpoint_freq"):
        if int(getattr(spec, name)) < 1:
            raise ValueError(f"{name} must be a positive integer, got {getattr(spec, name)!r}")
    if spec.checkpoint_freq % spec.eval_freq or getattr(spec, budget) % spec.eval_freq:
        raise ValueError(
            f"checkpoint_freq ({spec.checkpoint_freq}) and {budget} ({getattr(spec, budget)}) must be multiples of "
            f"eval_freq ({spec.eval_freq})"
        )


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """
    One learning run.

    :param algo: ``"frpo"``, ``"sac"``, ``"td3"``, ``"dqn"`` or ``"qrdqn"`` (sb3-contrib's)
    :param env: a gymnasium env id (an ALE game's is made as the RL Zoo makes it, :func:`make_env`)
    :param seed: the run's seed (training; the evaluation env's seeds derive from it)
    :param steps: env steps in all
    :param eval_freq: evaluate every this many env steps
    :param eval_episodes: deterministic episodes per evaluation
    :param checkpoint_freq: checkpoint every this many env steps, a multiple of ``eval_freq``
    :param divergence: FRPO's divergence (``"-"`` for the other learners)
    :param variant: the label of the FRPO setting in the CSVs
    :param kwargs: constructor arguments (JSON values; ``"lin_<x>"`` strings are the zoo's linear schedules)
    """

    algo: str
    env: str
    seed: int
    steps: int
    eval_freq: int
    eval_episodes: int = 10
    checkpoint_freq: int = 50_000
    divergence: str = "-"
    variant: str = ""
    kwargs: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in LEARNERS:
            raise ValueError(f"algo must be one of {LEARNERS}, got {self.algo!r}")
        check_schedule(self, "steps")
        if self.algo != "frpo" and (self.divergence != "-" or self.variant):
            raise ValueError(f"divergence and variant name FRPO settings; {self.algo} takes divergence='-', variant=''")

    @property
    def key(self) -> tuple[str, ...]:
        """What identifies the run's rows in a CSV: (algo, divergence, variant, env, seed)."""
        return self.algo, self.divergence, self.variant, self.env, str(self.seed)

    @property
    def run_id(self) -> str:
        digest = hashlib.sha256(json.dumps(dataclasses.asdict(self), sort_keys=True).encode()).hexdigest()[:10]
        name = "-".join(p for p in (self.algo, self.divergence if self.algo == "frpo" else "", self.variant) if p)
        return f"{name}-{self.env}-s{self.seed}-{self.steps}-{digest}".replace("/", "_").replace(" ", "_")

    @property
    def budget(self) -> int:
        """The step of the run's final row (env steps)."""
        return self.steps

    rows = ONLINE  # a class attribute, not a field: the run id hashes the fields alone

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> RunSpec:
        return cls(**json.loads(text))

    # --- what a kind of run makes and measures (HerRunSpec makes its own) ---

    @property
    def policy(self) -> str:
        return "CnnPolicy" if is_atari(self.env) else "MlpPolicy"

    def training_env(self, seed: int) -> Any:
        """The env of a new model (an id, or an env)."""
        return make_env(self.env, seed)

    def resumed_env(self, seed: int) -> Any:
        """The env of a model continued from its checkpoint, seeded from the run's seed and the step."""
        from stable_baselines3.common.env_util import make_vec_env

        return make_env(self.env, seed) if is_atari(self.env) else make_vec_env(self.env, n_envs=1, seed=seed)

    def evaluation_env(self) -> Any:
        return make_env(self.env, 10_000 + self.seed, training=False)

    def row_ids(self, commit: str, step: int) -> dict[str, Any]:
        algo, divergence, variant, env_id, seed = self.key
        return dict(commit=commit, algo=algo, divergence=divergence, variant=variant, env=env_id, seed=seed, step=step)

    def evaluate(self, model: Any, env: Any, seed: int) -> dict[str, Any]:
        """``eval_episodes`` deterministic episodes on ``env`` reseeded with ``seed``: the row's measured columns."""
        from stable_baselines3.common.evaluation import evaluate_policy
        from stable_baselines3.common.vec_env import VecEnv

        if isinstance(env, VecEnv):
            env.seed(seed)  # taken at the reset evaluate_policy makes
        else:
            env.reset(seed=seed)
        mean, std = evaluate_policy(model, env, n_eval_episodes=self.eval_episodes, deterministic=True)
        return {"mean_return": round(float(mean), 2), "std_return": round(float(std), 2)}

    def resumed(self, model: Any) -> None:
        """After a checkpoint's model and buffer are loaded, before training goes on (``BehaviourRunSpec`` ends
        the cut episode in SB3's buffer; FRPO's own buffer ends it itself)."""

    def evaluated(self, model: Any, step: int) -> None:
        """After the rows of the evaluation at ``step`` (``BehaviourRunSpec`` keeps the model of each)."""

    def finished(self, model: Any) -> None:
        """After the last env step, before the checkpoint is removed (``BehaviourRunSpec`` saves the buffer)."""


#: The goal-conditioned runs' columns (benchmarks/her.py, docs/results/her.csv).
HER_FIELDS = ["commit", "algo", "bits", "seed", "step", "success_rate", "mean_return", "wall_s"]
HER = RowFormat(tuple(HER_FIELDS), (), ("algo", "bits", "seed"), "step")


@dataclasses.dataclass(frozen=True)
class HerRunSpec(RunSpec):
    """
    A goal-conditioned run (benchmarks/her.py): SB3's ``BitFlippingEnv`` with ``n_bits`` bits, continuous actions and
    ``n_bits`` steps per episode, the learner on the replay buffer its ``kwargs`` name (``"HerReplayBuffer"``: SB3's),
    evaluated by the success rate and mean return of ``eval_episodes`` deterministic episodes. Its rows are
    :data:`HER_FIELDS`, named ``frpo-<variant>`` (FRPO's step: ``replay`` or ``policy``) or the learner's name.
    """

    n_bits: int = 10
    rows = HER

    @property
    def key(self) -> tuple[str, ...]:
        return (f"frpo-{self.variant}" if self.algo == "frpo" else self.algo), str(self.n_bits), str(self.seed)

    @property
    def policy(self) -> str:
        return "MultiInputPolicy"

    def _env(self) -> Any:
        from stable_baselines3.common.envs import BitFlippingEnv

        return BitFlippingEnv(n_bits=self.n_bits, continuous=True, max_steps=self.n_bits)

    def training_env(self, seed: int) -> Any:
        return self._env()

    def resumed_env(self, seed: int) -> Any:
        from stable_baselines3.common.env_util import make_vec_env

        return make_vec_env(self._env, n_envs=1, seed=seed)

    def evaluation_env(self) -> Any:
        return self._env()

    def row_ids(self, commit: str, step: int) -> dict[str, Any]:
        algo, bits, seed = self.key
        return dict(commit=commit, algo=algo, bits=bits, seed=seed, step=step)

    def evaluate(self, model: Any, env: Any, seed: int) -> dict[str, Any]:
        import numpy as np

        env.reset(seed=seed)
        successes, returns = [], []
        for _ in range(self.eval_episodes):
            obs, _ = env.reset()
            done, total, info, terminated = False, 0.0, {}, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                done = terminated or truncated
            successes.append(float(info.get("is_success", terminated)))
            returns.append(total)
        return {"success_rate": round(float(np.mean(successes)), 3), "mean_return": round(float(np.mean(returns)), 2)}


#: The behaviour run's columns (benchmarks/behaviour.py, docs/results/behaviour.csv): one run per (env, seed).
BEHAVIOUR_FIELDS = [
    "commit", "env", "seed", "step", "deterministic_return", "stochastic_return", "normalized_stochastic", "wall_s",
]  # fmt: skip
BEHAVIOUR = RowFormat(tuple(BEHAVIOUR_FIELDS), (), ("env", "seed"), "step")


def behaviour_model_path(out_dir: str, env_id: str, seed: int, step: int) -> str:
    """The behaviour run's model at ``step`` (what ``offline_datasets.py --behaviour-dir`` picks from)."""
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-{step}.zip")


def behaviour_replay_path(out_dir: str, env_id: str, seed: int) -> str:
    """The behaviour run's whole replay buffer (medium-replay is its first ``t`` transitions)."""
    return os.path.join(out_dir, f"{env_id}-sac-seed{seed}-replay.pkl")


def mark_the_stop(buffer: Any) -> None:
    """
    A resumed run starts a new episode: the last stored transition of SB3's buffer ends the episode it was in, as SB3
    stores an episode cut short (``done`` and ``timeout``: a time-limit truncation, which SAC's TD target bootstraps),
    unless that episode had ended there anyway.
    """
    if not (buffer.full or buffer.pos > 0):
        return
    last = (buffer.pos - 1) % buffer.buffer_size
    if not buffer.dones[last].all():
        buffer.dones[last] = 1.0
        if getattr(buffer, "handle_timeout_termination", False):
            buffer.timeouts[last] = 1.0


@dataclasses.dataclass(frozen=True)
class BehaviourRunSpec(RunSpec):
    """
    The behaviour agent of the offline datasets (benchmarks/behaviour.py; D4RL's recipe, Fu et al., 2020, Sec. 5): one
    SAC run, its replay buffer never wrapped (``kwargs["buffer_size"]`` = ``steps``, so its first ``t`` transitions
    are the run up to step ``t``). Each evaluation (every ``eval_freq`` steps) is ``eval_episodes`` episodes acted
    deterministically and as many acted stochastically (D4RL's datasets act stochastically), a row of
    :data:`BEHAVIOUR_FIELDS`, and the model saved to ``out`` (:func:`behaviour_model_path`); the end saves the buffer
    (:func:`behaviour_replay_path`). A resumed run's buffer ends the episode the stop cut (:func:`mark_the_stop`).
    """

    out: str = os.path.join("benchmarks", "models")
    rows = BEHAVIOUR

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.algo != "sac" or self.kwargs.get("buffer_size") != self.steps:
            raise ValueError(
                f"a behaviour run is SAC with buffer_size = steps (never wrapped); got algo={self.algo!r}, "
                f"buffer_size={self.kwargs.get('buffer_size')!r}, steps={self.steps}"
            )

    @property
    def key(self) -> tuple[str, ...]:
        return self.env, str(self.seed)

    def row_ids(self, commit: str, step: int) -> dict[str, Any]:
        return dict(commit=commit, env=self.env, seed=self.seed, step=step)

    def evaluate(self, model: Any, env: Any, seed: int) -> dict[str, Any]:
        from stable_baselines3.common.evaluation import evaluate_policy

        from sb3_frpo.datasets import normalized_score

        env.reset(seed=seed)
        det, _ = evaluate_policy(model, env, n_eval_episodes=self.eval_episodes, deterministic=True)
        sto, _ = evaluate_policy(model, env, n_eval_episodes=self.eval_episodes, deterministic=False)
        return {
            "deterministic_return": round(float(det), 1),
            "stochastic_return": round(float(sto), 1),
            "normalized_stochastic": round(float(normalized_score(self.env, sto)), 1),
        }

    def resumed(self, model: Any) -> None:
        mark_the_stop(model.replay_buffer)

    def evaluated(self, model: Any, step: int) -> None:
        from sb3_frpo.common.checkpoints import atomic_write

        os.makedirs(self.out, exist_ok=True)
        atomic_write(behaviour_model_path(self.out, self.env, self.seed, step), model.save)

    def finished(self, model: Any) -> None:
        from sb3_frpo.common.checkpoints import atomic_write

        atomic_write(behaviour_replay_path(self.out, self.env, self.seed), model.save_replay_buffer)


@dataclasses.dataclass(frozen=True)
class OfflineRunSpec:
    """
    One offline run: a learner trained for ``gradient_steps`` on a fixed dataset, evaluated every ``eval_freq``
    gradient steps (``eval_episodes`` deterministic episodes, D4RL normalized), checkpointed every
    ``checkpoint_freq`` (the model and its optimizers; the dataset is read again on resume).

    :param learner: ``"frpo"`` (OfflineFRPO), ``"iql"`` or ``"td3bc"`` (d3rlpy's, as benchmarks/_common.py configures
        them)
    :param env: the gymnasium env id of the dataset (the evaluation env)
    :param dataset: the dataset's kind (``medium``, ``medium-expert``, ...): the file ``<data dir>/<env>-<kind>.hdf5``
    :param seed: the run's seed
    :param divergence: OfflineFRPO's divergence (``"-"`` for d3rlpy's learners)
    :param variant: the label of the OfflineFRPO setting in the CSVs (``kwargs``)
    :param kwargs: OfflineFRPO's constructor arguments (JSON values)
    """

    learner: str
    env: str
    dataset: str
    seed: int
    gradient_steps: int
    eval_freq: int = 5_000
    eval_episodes: int = 10
    checkpoint_freq: int = 10_000
    divergence: str = "-"
    variant: str = ""
    kwargs: dict = dataclasses.field(default_factory=dict)

    rows = OFFLINE

    def __post_init__(self) -> None:
        if self.learner not in OFFLINE_LEARNERS:
            raise ValueError(f"learner must be one of {OFFLINE_LEARNERS}, got {self.learner!r}")
        check_schedule(self, "gradient_steps")
        if self.learner != "frpo" and (self.divergence != "-" or self.variant or self.kwargs):
            raise ValueError(
                f"divergence, variant and kwargs name OfflineFRPO settings; {self.learner} takes divergence='-', "
                "variant='', kwargs={}"
            )
        if self.learner == "frpo" and self.divergence == "-":
            raise ValueError("OfflineFRPO needs a divergence (e.g. 'reverse_kl'), got '-'")

    @property
    def key(self) -> tuple[str, ...]:
        return self.learner, self.divergence, self.variant, self.env, self.dataset, str(self.seed)

    @property
    def budget(self) -> int:
        return self.gradient_steps

    @property
    def run_id(self) -> str:
        digest = hashlib.sha256(self.to_json().encode()).hexdigest()[:10]
        divergence = self.divergence if self.learner == "frpo" else ""
        name = "-".join(p for p in ("offline", self.learner, divergence, self.variant) if p)
        run = f"{name}-{self.env}-{self.dataset}-s{self.seed}-{self.gradient_steps}-{digest}"
        return run.replace("/", "_").replace(" ", "_")

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> OfflineRunSpec:
        return cls(**json.loads(text))

    # --- the rows of a kind of offline run (ComparisonRunSpec writes offline.py's) ---

    def row_ids(self, commit: str, step: int) -> dict[str, Any]:
        learner, divergence, variant, env_id, dataset, seed = self.key
        return dict(
            commit=commit, learner=learner, divergence=divergence, variant=variant, env=env_id, dataset=dataset,
            seed=seed, gradient_steps=step,
        )  # fmt: skip

    def measured(self, result: dict[str, float]) -> dict[str, Any]:
        """The row's columns from :func:`~sb3_frpo.datasets.evaluate_normalized`'s result."""
        return dict(
            normalized_score=round(result["normalized_mean"], 2),
            normalized_std=round(result["normalized_std"], 2),
            return_mean=round(result["return_mean"], 2),
        )

    def final_rows(self, row: dict[str, Any]) -> list[tuple[str, list[str], dict]]:
        """Rows written with the last evaluation's, before it (``ComparisonRunSpec``'s one row per run)."""
        return []


#: benchmarks/offline.py's columns: every evaluation (``--curve-csv``) and one row per finished run (``--csv``).
COMPARISON_FIELDS = [
    "commit", "env", "dataset", "learner", "seed", "gradient_steps", "normalized_score", "normalized_std", "wall_s",
    "frpo_kwargs",
]  # fmt: skip
COMPARISON_RUN_FIELDS = [
    "commit", "env", "dataset", "learner", "seed", "gradient_steps", "normalized_score", "gradient_steps_per_s",
    "wall_s", "frpo_kwargs",
]  # fmt: skip
COMPARISON = RowFormat(tuple(COMPARISON_FIELDS), (), ("env", "dataset", "learner", "seed", "frpo_kwargs"), "gradient_steps")
COMPARISON_RUN = RowFormat(tuple(COMPARISON_RUN_FIELDS), (), COMPARISON.key_fields, "gradient_steps")


@dataclasses.dataclass(frozen=True)
class ComparisonRunSpec(OfflineRunSpec):
    """
    A run of benchmarks/offline.py's comparison: an offline run whose rows are that script's (:data:`COMPARISON_FIELDS`
    at every evaluation, the learner named ``label``, OfflineFRPO's extra arguments as ``frpo_kwargs``, their JSON),
    and, with ``run_csv``, one row per finished run (:data:`COMPARISON_RUN_FIELDS`, with its gradient steps per
    second, evaluations included).
    """

    label: str = ""
    frpo_kwargs: str = ""
    run_csv: str = ""
    rows = COMPARISON

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.label:
            raise ValueError("a comparison run names its learner (label), got ''")

    @property
    def key(self) -> tuple[str, ...]:
        return self.env, self.dataset, self.label, str(self.seed), self.frpo_kwargs

    def row_ids(self, commit: str, step: int) -> dict[str, Any]:
        return dict(
            commit=commit, env=self.env, dataset=self.dataset, learner=self.label, seed=self.seed,
            gradient_steps=step, frpo_kwargs=self.frpo_kwargs,
        )  # fmt: skip

    def measured(self, result: dict[str, float]) -> dict[str, Any]:
        return dict(normalized_score=round(result["normalized_mean"], 2), normalized_std=round(result["normalized_std"], 2))

    def final_rows(self, row: dict[str, Any]) -> list[tuple[str, list[str], dict]]:
        if not self.run_csv:
            return []
        drop_rows(self.run_csv, COMPARISON_RUN_FIELDS, self.key, 0, COMPARISON_RUN)  # a run resumed past its row
        rate = round(self.gradient_steps / max(float(row["wall_s"]), 1e-9), 1)
        run_row = {k: row.get(k, "") for k in COMPARISON_RUN_FIELDS} | {"gradient_steps_per_s": rate}
        return [(self.run_csv, COMPARISON_RUN_FIELDS, run_row)]


def spec_from_json(text: str) -> RunSpec | OfflineRunSpec:
    """An online, goal-conditioned, behaviour, offline or comparison spec (an offline one names its dataset, a
    comparison one its learner's label too, a goal-conditioned one its bits, a behaviour run its models' folder)."""
    fields = json.loads(text)
    if "label" in fields:
        return ComparisonRunSpec.from_json(text)
    if "dataset" in fields:
        return OfflineRunSpec.from_json(text)
    if "out" in fields:
        return BehaviourRunSpec.from_json(text)
    return HerRunSpec.from_json(text) if "n_bits" in fields else RunSpec.from_json(text)


# --- the result CSVs, shared by runs that write at the same time ---------------------------------------------------


#: The exit code of a run that another process is running (its claim is held): ``run_all`` waits for that process.
CLAIMED = 75
CLAIM_FILE = "claim.lock"


def claim(run_dir: str) -> int | None:
    """
    Claim the run of ``run_dir`` for this process: an exclusive lock on its ``claim.lock``, held as long as the
    returned descriptor is open (the process's end releases it, a SIGKILL too); ``None`` when another process holds it.
    Two lanes (or two commands) given the same runs thus share them instead of running one twice.
    """
    os.makedirs(run_dir, exist_ok=True)
    fd = os.open(os.path.join(run_dir, CLAIM_FILE), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def is_claimed(run_dir: str) -> bool:
    """Whether another process holds the run's claim (:func:`claim`) at this moment."""
    fd = claim(run_dir)
    if fd is None:
        return True
    os.close(fd)
    return False


def read_rows(path: str) -> list[dict]:
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def row_key(row: dict) -> tuple[str, ...]:
    """The online run a row belongs to: (algo, divergence, variant, env, seed)."""
    return ONLINE.key_of(row)


def drop_rows(path: str, fields: list[str], key: tuple, after_step: int, fmt: RowFormat = ONLINE) -> int:
    """Remove the rows of run ``key`` with ``step > after_step`` (atomically, under the lock); how many went."""
    with locked(path):
        rows = read_rows(path)
        keep = [r for r in rows if not (fmt.key_of(r) == key and int(r[fmt.step_field]) > after_step)]
        if len(keep) == len(rows):
            return 0
        tmp = path + ".tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
            writer.writeheader()
            writer.writerows({k: r.get(k, "") for k in fields} for r in keep)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    return len(rows) - len(keep)


def restore_rows(path: str, fields: list[str], own_copy: str, key: tuple, up_to_step: int, fmt: RowFormat = ONLINE) -> int:
    """
    Append to ``path`` the rows of run ``key`` up to ``up_to_step`` that its own copy (``own_copy``, written beside
    the checkpoint) has and ``path`` lacks: rows written before a stop but not committed, when the repository's work
    tree is laid anew. How many were restored.
    """
    step = fmt.step_field
    have = {int(r[step]) for r in read_rows(path) if fmt.key_of(r) == key}
    missing = [
        r for r in read_rows(own_copy) if fmt.key_of(r) == key and int(r[step]) <= up_to_step and int(r[step]) not in have
    ]
    for r in sorted(missing, key=lambda r: int(r[step])):
        append_csv(path, fields, {k: r.get(k, "") for k in fields}, echo=False)
    return len(missing)


def is_finished(spec: RunSpec | OfflineRunSpec, csv_path: str) -> bool:
    """The run's final row is in ``csv_path`` (or, for a comparison run, its row in its ``run_csv``)."""
    done = [(spec.rows, csv_path)] + ([(COMPARISON_RUN, spec.run_csv)] if isinstance(spec, ComparisonRunSpec) else [])
    return any(
        fmt.key_of(r) == spec.key and int(r[fmt.step_field]) == spec.budget for fmt, path in done for r in read_rows(path)
    )


def adopt_rows(spec: RunSpec, pairs: list[tuple[str, str, list[str]]]) -> bool:
    """
    Copy a finished run's rows from another result set instead of running it again: ``pairs`` is
    ``[(from_csv, to_csv, fields), ...]`` (the learning rows first, then the diagnostics). Only a run whose final row
    is in the first ``from_csv`` is adopted, and only where ``to_csv`` has no row of it yet; the caller vouches that
    the two result sets name the same spec by the same key (the same label for the same arguments). Whether it was
    adopted.
    """
    source, target, _ = pairs[0]
    with locked(target + ".adopt"):  # two commands adopting at once: one adopts, the other finds the rows
        if not is_finished(spec, source) or any(row_key(r) == spec.key for r in read_rows(target)):
            return False
        for from_csv, to_csv, fields in pairs:
            rows = sorted((r for r in read_rows(from_csv) if row_key(r) == spec.key), key=lambda r: int(r["step"]))
            for r in rows:
                if int(r["step"]) <= spec.steps:
                    append_csv(to_csv, fields, {k: r.get(k, "") for k in fields}, echo=False)
    return True


# --- one run ------------------------------------------------------------------------------------------------------


def resident_memory_mb() -> float:
    """The process's resident set size (VmRSS) in MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return round(int(line.split()[1]) / 1024, 1)
    return float("nan")


def step_readings(model: Any, n: int = 1024) -> tuple[Any, dict[str, Any]] | None:
    """
    A fresh replay batch of up to ``n`` rows and what the policy step's ``diagnostics`` read on it (with AWR's
    advantage where the buffer holds it, ``ReplayStep(advantage="td_lambda")``), without moving λ, τ or the advantage
    scale; None while the buffer holds no more than a batch.
    """
    if model.replay_buffer.size() <= model.batch_size:
        return None
    data = model.replay_buffer.sample(min(n, model.replay_buffer.size()))
    td = getattr(data, "td_advantages", None)
    extra = {} if td is None else {"advantages": td}
    return data, model.policy_step.diagnostics(model, data.observations, data.actions, **extra)


def policy_std(model: Any) -> float | None:
    """The policy's mean σ (None for a policy without one: a categorical actor)."""
    return round(float(model.actor.get_std().detach().mean()), 4) if hasattr(model.actor, "get_std") else None


def frpo_diagnostics(model: Any, n: int = 1024) -> dict[str, Any]:
    """
    λ, C, the capped share, the mean weight, τ (:func:`step_readings`), σ and the advantage scale that FRPO's current
    state gives on a fresh replay batch, read without moving any state.
    """
    import torch as th

    readings = step_readings(model, n)
    if readings is None:
        return {}
    _, read = readings
    out: dict[str, Any] = {k: round(float(read[k]), 4) for k in DIAG_FIELDS if k in read}
    if policy_std(model) is not None:
        out["policy_std"] = policy_std(model)
    if model.advantage_normalization == "running_std":
        out["advantage_scale"] = round(float(th.sqrt(model.adv_running_var)), 4)
    return out


def replay_step_diagnostics(model: Any, n: int = 1024, n_actions: int = 8) -> dict[str, Any]:
    """
    The replay step's readings (#45, :data:`STEP_DIAG_FIELDS`) on a fresh replay batch, read without moving any
    state: the correlation of the step's weights with ``G − V`` (rows whose episode has ended; a truncated one
    bootstraps from V, as the buffer's Eq. (33) does), the between-state share of its advantage (Eq. (32)'s
    ``min Q̂ − V``, or AWR's ``R^λ − V``; ``b(s) = E_{a~π}[min Q̂(s, a)] − V(s)`` over ``n_actions`` actions of the
    policy, as it acts), the share of the policy's mean actions and of the replay actions at the bounds. Empty for a
    step without V (the per-state step) or a buffer without returns.
    """
    import torch as th

    from sb3_frpo.common.diagnostics import between_state_share, correlation, share_at_bounds

    if getattr(model, "value_net", None) is None or model.replay_buffer.size() <= model.batch_size:
        return {}
    data = model.replay_buffer.sample(min(n, model.replay_buffer.size()))
    if getattr(data, "returns", None) is None:
        return {}
    obs, actions = data.observations, data.actions
    with th.no_grad():
        values = model.value_net(obs)
        q_targets = model.critic_target.q_values(obs, actions)
        td = getattr(data, "td_advantages", None)
        state = model.policy_step.get_state(model)
        baseline_for = getattr(model.policy_step, "baseline_for", None)  # the controls' b(s), where the step has them
        baseline = None if baseline_for is None else baseline_for(model, obs, values)
        _, weights, _ = model.policy_step.weights(model, q_targets, values, state, update=False, given=td, baseline=baseline)
        returns = data.returns.clone()
        if len(data.bootstrap_rows):
            rows = data.bootstrap_rows.long()
            returns[rows] += data.bootstrap_discounts * model.value_net(data.bootstrap_observations)
        known = data.returns_mask.flatten() > 0
        raw = (q_targets.min(dim=1, keepdim=True).values if td is None else data.td_returns) - values
        policy_q = th.stack(
            [model.critic_target.q_values(obs, model.actor(obs)).min(dim=1, keepdim=True).values for _ in range(n_actions)]
        ).mean(dim=0)
        mean_actions, _ = model.actor.mean_log_std(obs)
    out = {
        "weight_return_corr": correlation(weights.weights.flatten()[known], (returns - values).flatten()[known]),
        "between_state_share": between_state_share(raw, policy_q - values),
        "mean_action_at_bounds": share_at_bounds(mean_actions),
        "replay_action_at_bounds": share_at_bounds(actions),
        "within_state_return_corr": correlation(
            (raw - (policy_q - values)).flatten()[known], (returns - values).flatten()[known]
        ),
    }
    return {k: round(v, 4) for k, v in out.items()}


def policy_f_divergence(model: Any, old_actor: Any, obs: Any, n_samples: int = 16, seed: int = 0) -> float:
    """
    ``E_s E_{a~π_old}[f(π_new(a|s)/π_old(a|s))]``, the paper's D_f(π_new || π_old) (Eq. 9), by sampling ``n_samples``
    actions of the old policy per state (from a generator of its own, ``seed``: the run's generators do not move);
    for a categorical policy the exact sum over actions.
    """
    import torch as th

    with th.no_grad():
        if not hasattr(old_actor, "mean_log_std"):  # categorical: the exact sum over actions
            p_old = th.softmax(old_actor.logits(obs), dim=-1)
            ratio = th.softmax(model.actor.logits(obs), dim=-1) / p_old.clamp(min=1e-12)
            return float((p_old * model.divergence.f(ratio.clamp(1e-6, 1e6))).sum(-1).mean())  # Eq. (9)
        mean_old, log_std_old = old_actor.mean_log_std(obs)
        noise = th.randn((n_samples, *mean_old.shape), generator=th.Generator().manual_seed(seed)).to(mean_old)
        actions = mean_old.unsqueeze(0) + th.exp(log_std_old) * noise
        flat_obs = obs.repeat(n_samples, 1)
        flat_actions = actions.reshape(-1, actions.shape[-1])
        ratio = th.exp(model.actor.log_prob(flat_obs, flat_actions) - old_actor.log_prob(flat_obs, flat_actions))
        return float(model.divergence.f(ratio.clamp(1e-6, 1e6)).mean())  # Eq. (9)


class SanityReadings:
    """
    The learning curves' diagnostics (:data:`SANITY_FIELDS`) of an FRPO run at each evaluation: FRPO's state on a
    fresh replay batch (the policy step's ``diagnostics``: neither λ, τ nor the advantage scale moves) and the
    policy's f-divergence from its copy at the previous evaluation of this process.
    """

    def __init__(self) -> None:
        self.old_actor: Any = None

    def __call__(self, model: Any, step: int) -> dict[str, Any]:
        import copy

        readings = step_readings(model)
        if readings is None:
            return {}
        data, read = readings
        per_state = "weight_ess" in read  # the per-state step's effective sample size and τ (its dual variable)
        out: dict[str, Any] = {k: round(float(read[k]), 4) if per_state else "" for k in ("weight_ess", "temperature")}
        for k in ("lambda", "clip_ratio", "weight_capped_ratio", "weight_mean"):
            out[k] = round(float(read[k]), 4)
        old = self.old_actor
        out["policy_divergence"] = (
            round(policy_f_divergence(model, old, data.observations, seed=step), 6) if old is not None else float("nan")
        )
        self.old_actor = copy.deepcopy(model.actor)
        std = policy_std(model)
        out["policy_std"] = "" if std is None else std
        return out


def is_atari(env_id: str) -> bool:
    return "NoFrameskip" in env_id or env_id.startswith("ALE/")


def make_env(env_id: str, seed: int, training: bool = True) -> Any:
    """
    The env of a run: the id itself for training, a Monitor-wrapped env for evaluation; an ALE game as the RL Zoo
    makes one (AtariWrapper, 4 stacked frames, a VecEnv either way; the evaluation env's Monitor reports the unclipped
    rewards).
    """
    import gymnasium as gym

    if not is_atari(env_id):
        from stable_baselines3.common.monitor import Monitor

        return env_id if training else Monitor(gym.make(env_id))
    import ale_py
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    gym.register_envs(ale_py)
    return VecFrameStack(make_atari_env(env_id, n_envs=1, seed=seed), n_stack=4)


def zoo_schedule(value: Any) -> Any:
    """``"lin_<x>"``: the RL Zoo's linear schedule from x to 0 (``progress_remaining * x``); anything else as it is."""
    if isinstance(value, str) and value.startswith("lin_"):
        initial = float(value[4:])
        return lambda progress_remaining: progress_remaining * initial
    return value


def make_model(spec: RunSpec) -> Any:
    """
    The learner of ``spec``, new (the zoo's ``lin_`` schedules read as the zoo reads them; ``action_noise_std``:
    Gaussian action noise of that std, the zoo's ``noise_type: normal``).
    """
    import copy

    import numpy as np

    from sb3_frpo import FRPO
    from sb3_frpo.common.migration import upgrade_arguments

    # a copy: SB3 writes into the dicts it is given (policy_kwargs["use_sde"]), and the spec's run id hashes them
    kwargs = {k: zoo_schedule(v) for k, v in copy.deepcopy(spec.kwargs).items()}
    noise_std = kwargs.pop("action_noise_std", None)
    if noise_std is not None:  # the zoo's noise_type 'normal' with noise_std, as a JSON-able argument
        import gymnasium as gym
        from stable_baselines3.common.noise import NormalActionNoise

        n_actions = gym.make(spec.env).action_space.shape[-1]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), noise_std * np.ones(n_actions))
    if isinstance(kwargs.get("replay_buffer_class"), str):  # a JSON-able spec names SB3's buffer ("HerReplayBuffer")
        import stable_baselines3

        kwargs["replay_buffer_class"] = getattr(stable_baselines3, kwargs["replay_buffer_class"])
    optimizer = (kwargs.get("policy_kwargs") or {}).get("optimizer_class")
    if isinstance(optimizer, str):  # a JSON-able spec names its optimizer (AWR's recipe: "SGD")
        import torch as th

        kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], "optimizer_class": getattr(th.optim, optimizer)}
    common = dict(seed=spec.seed, verbose=0)
    policy, env = spec.policy, spec.training_env(spec.seed)
    if spec.algo == "frpo":  # a spec may keep the flat step arguments of earlier versions: its run id hashes them
        kwargs = upgrade_arguments("FRPO", kwargs, default="per_state", warn=False)
        return FRPO(policy, env, divergence=spec.divergence, **common, **kwargs)
    return algo_class(spec.algo)(policy, env, **common, **kwargs)


def algo_class(algo: str) -> Any:
    from stable_baselines3 import DQN, SAC, TD3

    from sb3_frpo import FRPO

    if algo == "qrdqn":
        from sb3_contrib import QRDQN

        return QRDQN
    return {"frpo": FRPO, "sac": SAC, "td3": TD3, "dqn": DQN}[algo]


#: The files of an online checkpoint (a latest.json without a "files" list names these).
ONLINE_FILES = ("model.zip", "replay_buffer.pkl")


def save_checkpoint(
    run_dir: str, model: Any, step: int, wall_s: float, writers: dict[str, Callable[[Any], Any]] | None = None
) -> None:
    """
    The run's files in ``ckpt-<step>/`` (each written atomically), then ``latest.json`` naming them (atomically
    too), then the older checkpoints removed: a kill at any point leaves one complete checkpoint that ``latest.json``
    names. ``writers``: file name -> a function writing it to a binary file; by default the model and its replay
    buffer (an online run).
    """
    import pickle
    import shutil

    from sb3_frpo.common.checkpoints import atomic_write

    if writers is None:
        writers = {
            "model.zip": model.save,
            "replay_buffer.pkl": lambda f: pickle.dump(model.replay_buffer, f, protocol=pickle.HIGHEST_PROTOCOL),
        }
    ckpt = os.path.join(run_dir, f"ckpt-{step}")
    os.makedirs(ckpt, exist_ok=True)
    for name, write in writers.items():
        atomic_write(os.path.join(ckpt, name), write)
    latest = {"num_timesteps": step, "wall_s": wall_s, "dir": ckpt}
    if tuple(writers) != ONLINE_FILES:
        latest["files"] = list(writers)
    atomic_write(os.path.join(run_dir, LATEST_FILE), lambda f: f.write(json.dumps(latest).encode()))
    for name in os.listdir(run_dir):
        if name.startswith("ckpt-") and os.path.join(run_dir, name) != ckpt:
            shutil.rmtree(os.path.join(run_dir, name), ignore_errors=True)


def load_checkpoint(run_dir: str) -> dict | None:
    """``{"num_timesteps", "wall_s", "dir"}`` of the run's last complete checkpoint, or ``None``."""
    path = os.path.join(run_dir, LATEST_FILE)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        latest = json.load(f)
    files = [os.path.join(latest["dir"], name) for name in latest.get("files", ONLINE_FILES)]
    return latest if all(os.path.exists(p) for p in files) else None


def prepare_run(
    spec: RunSpec | OfflineRunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None,
    fmt: RowFormat | None = None,
) -> tuple:
    """
    The run's directory (with its spec), its last checkpoint (or ``None``), the step and wall time it continues
    from, with the rows past that step removed from the CSVs and the run's own copies, and the rows up to it that the
    CSVs lack restored from the copies. ``fmt``: the rows' format (default the spec's).
    """
    fmt = fmt or spec.rows
    run_dir = os.path.join(checkpoint_root or default_checkpoint_root(), spec.run_id)
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "spec.json"), "w") as f:
        f.write(spec.to_json())
    checkpoint = load_checkpoint(run_dir)
    start_step = 0 if checkpoint is None else int(checkpoint["num_timesteps"])
    wall_before = 0.0 if checkpoint is None else float(checkpoint["wall_s"])
    csvs = [(csv_path, list(fmt.fields))] + ([(diag_csv_path, list(fmt.diag_fields))] if fmt.diag_fields else [])
    if fmt is ONLINE:  # the replay step's readings (#45), where a run writes them
        csvs.append((step_diag_path(diag_csv_path), STEP_DIAG_FIELDS))
    for path, fields in csvs:
        own = os.path.join(run_dir, os.path.basename(path))
        for target in (path, own):
            dropped = drop_rows(target, fields, spec.key, start_step, fmt)
            if dropped:
                print(
                    f"{spec.run_id}: removed {dropped} rows of {target} past step {start_step} (the lost continuation)",
                    flush=True,
                )
        restored = restore_rows(path, fields, own, spec.key, start_step, fmt)
        if restored:
            print(f"{spec.run_id}: restored {restored} rows of {path} from the run's own copy", flush=True)
    return run_dir, checkpoint, start_step, wall_before


def write_rows(run_dir: str, pairs: list[tuple[str, list[str], dict]]) -> None:
    """Append each ``(csv, fields, row)`` to its CSV and to the run's own copy beside its checkpoint."""
    for path, fields, values in pairs:
        append_csv(path, fields, values, echo=True)
        # the run's own copy: a work tree laid anew (rows not committed) loses none
        append_csv(os.path.join(run_dir, os.path.basename(path)), fields, values, echo=False)


def finish_run(run_dir: str) -> None:
    """The final row is written: the checkpoint's large files are no longer needed."""
    import shutil

    if os.path.exists(os.path.join(run_dir, LATEST_FILE)):
        os.remove(os.path.join(run_dir, LATEST_FILE))
    for name in os.listdir(run_dir):
        if name.startswith("ckpt-"):
            shutil.rmtree(os.path.join(run_dir, name), ignore_errors=True)


def resume_seed(seed: int, start_step: int, eval_freq: int) -> int:
    """The seed of a continuation from ``start_step``: fresh generators, reproducible from the run's seed and step."""
    return seed + 1_000_003 * (start_step // eval_freq)


def run_one(
    spec: RunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None = None,
    diagnostics: str = "runs",
    save_dir: str | None = None,
) -> str:
    """
    Run ``spec`` to its end, from its checkpoint if there is one; ``"finished"`` (already done), ``"resumed"`` or
    ``"started"``. ``diagnostics``: which diagnostics go to ``diag_csv_path`` (:data:`DIAGNOSTICS`); ``save_dir``:
    where the final model is saved as ``<algo>-<divergence>-<env>-seed<seed>-<steps>.zip`` (offline.py takes one as
    its expert).
    """
    from stable_baselines3.common.callbacks import BaseCallback

    if diagnostics not in DIAGNOSTICS:
        raise ValueError(f"diagnostics must be one of {list(DIAGNOSTICS)}, got {diagnostics!r}")
    fmt = DIAGNOSTICS[diagnostics] if spec.rows is ONLINE else spec.rows  # a goal-conditioned run: its own rows
    if is_finished(spec, csv_path):
        return "finished"
    run_dir, checkpoint, start_step, wall_before = prepare_run(spec, csv_path, diag_csv_path, checkpoint_root, fmt)

    if checkpoint is None:
        model = make_model(spec)
        status = "started"
    else:
        # A fresh env and generators seeded from the run's seed and the step: the continuation is reproducible.
        seed = resume_seed(spec.seed, start_step, spec.eval_freq)
        env = spec.resumed_env(seed)
        model = algo_class(spec.algo).load(os.path.join(checkpoint["dir"], "model.zip"), env=env, device="cpu")
        model.set_random_seed(seed)
        model.load_replay_buffer(os.path.join(checkpoint["dir"], "replay_buffer.pkl"))
        spec.resumed(model)
        status = "resumed"
        print(f"{spec.run_id}: resumed at step {start_step} from {checkpoint['dir']}", flush=True)

    eval_env = spec.evaluation_env()
    sanity = SanityReadings() if fmt is SANITY else None
    commit = git_commit()
    start = time.perf_counter()

    pending: list[tuple[int, float]] = []  # the checkpoint of step t and its wall time, written at step t + 1

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            step = self.num_timesteps
            if pending and step == pending[0][0] + 1:
                # step t's transition is stored and trained on now (SB3 stores it after step t's callback): the
                # model and buffer as the run continues from t, saved under t
                at, wall_at = pending.pop()
                self.model.num_timesteps = at
                try:
                    save_checkpoint(run_dir, self.model, at, wall_at)
                finally:
                    self.model.num_timesteps = step
            if step % spec.eval_freq:
                return True
            eval_seed = int(10_000 + spec.seed * 100_003 + step)  # the evaluation depends on the model alone
            measured = spec.evaluate(self.model, eval_env, eval_seed)
            wall = round(wall_before + time.perf_counter() - start, 1)
            ids = spec.row_ids(commit, step)
            pairs = [(csv_path, list(fmt.fields), {**ids, **measured, "wall_s": wall})]
            if fmt is ONLINE:  # the long runs' diagnostics: every learner's memory, FRPO's state, the step's readings
                diag = frpo_diagnostics(self.model) if spec.algo == "frpo" else {}
                diag_row = {**{k: "" for k in DIAG_FIELDS}, **ids, "rss_mb": resident_memory_mb(), **diag}
                pairs.append((diag_csv_path, DIAG_FIELDS, diag_row))
                step_diag = replay_step_diagnostics(self.model) if spec.algo == "frpo" else {}
                if step_diag:
                    pairs.append((step_diag_path(diag_csv_path), STEP_DIAG_FIELDS, {**ids, **step_diag}))
            elif sanity is not None and spec.algo == "frpo":  # the learning curves': once the buffer holds a batch
                read = sanity(self.model, step)
                if read:
                    pairs.append((diag_csv_path, SANITY_FIELDS, {**{k: "" for k in SANITY_FIELDS}, **ids, **read}))
            write_rows(run_dir, pairs)
            spec.evaluated(self.model, step)
            if step % spec.checkpoint_freq == 0 and step < spec.steps:
                pending.append((step, wall))
            return True

    model.learn(spec.steps - start_step, callback=Evaluate(), reset_num_timesteps=checkpoint is None)
    spec.finished(model)
    if save_dir:
        os.makedirs(save_dir, exist_ok=True)
        model.save(os.path.join(save_dir, f"{spec.algo}-{spec.divergence}-{spec.env}-seed{spec.seed}-{spec.steps}"))
    finish_run(run_dir)
    return status


# --- one offline run ----------------------------------------------------------------------------------------------


def default_data_dir() -> str:
    """Where the offline datasets lie (benchmarks/offline_datasets.py's files): ``$SB3_FRPO_DATA`` or the cache."""
    return os.environ.get("SB3_FRPO_DATA") or os.path.join(os.path.expanduser("~"), ".cache", "sb3-frpo", "data", "d4rl")


def dataset_path(spec: OfflineRunSpec, data_dir: str | None = None) -> str:
    return os.path.join(data_dir or default_data_dir(), f"{spec.env}-{spec.dataset}.hdf5")


class _Greedy:
    """A d3rlpy learner with SB3's ``predict``, for the evaluations."""

    def __init__(self, algo: Any):
        self.algo = algo

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[Any, None]:
        import numpy as np

        return self.algo.predict(np.asarray(obs, dtype=np.float32)[None])[0], None


def offline_frpo_diagnostics(model: Any, n: int = 1024) -> dict[str, Any]:
    """λ, C, the capped share, the mean weight and τ on a fresh batch of the dataset, read without moving any state."""
    data = model.replay_buffer.sample(min(n, model.replay_buffer.size))
    td = getattr(data, "td_advantages", None)  # AWR's advantage (ReplayStep(advantage="td_lambda")): its weights
    extra = {} if td is None else {"advantages": td}
    read = model.policy_step.diagnostics(model, data.observations, data.actions, **extra)
    return {k: round(float(read[k]), 4) for k in OFFLINE_DIAG_FIELDS if k in read}


def run_one_offline(
    spec: OfflineRunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None = None,
    data_dir: str | None = None,
) -> str:
    """
    Run the offline ``spec`` to its end, from its checkpoint if there is one (``"finished"``, ``"resumed"`` or
    ``"started"``). The evaluation env is reseeded from the run's seed and the step, so an evaluation depends on the
    model alone; a continuation reseeds every generator from the run's seed and its step.
    """
    from sb3_frpo.datasets import evaluate_normalized, load_dataset

    if is_finished(spec, csv_path):
        return "finished"
    path = dataset_path(spec, data_dir)
    if not os.path.exists(path):
        raise SystemExit(
            f"{spec.run_id}: no dataset at {path}; build it with benchmarks/offline_datasets.py (--out "
            f"{os.path.dirname(path)}) or point $SB3_FRPO_DATA / --data-dir at it"
        )
    run_dir, checkpoint, start_step, wall_before = prepare_run(spec, csv_path, diag_csv_path, checkpoint_root)
    dataset = load_dataset(path)
    seed = spec.seed if checkpoint is None else resume_seed(spec.seed, start_step, spec.eval_freq)
    commit, start, fmt = git_commit(), time.perf_counter(), spec.rows

    def evaluate(policy: Any, step: int, diag: dict, writers: dict[str, Callable[[Any], Any]]) -> None:
        result = evaluate_normalized(policy, spec.env, n_episodes=spec.eval_episodes, seed=10_000 + spec.seed * 100_003 + step)
        wall = round(wall_before + time.perf_counter() - start, 1)
        ids = spec.row_ids(commit, step)
        row = {**ids, **spec.measured(result), "wall_s": wall}
        pairs = [(csv_path, list(fmt.fields), row)]
        if fmt.diag_fields:
            diag_row = {**{k: "" for k in fmt.diag_fields}, **ids, "rss_mb": resident_memory_mb(), **diag}
            pairs.append((diag_csv_path, list(fmt.diag_fields), diag_row))
        if step == spec.gradient_steps:
            pairs = spec.final_rows(row) + pairs  # before the row that finishes the run: a kill between re-writes them
        write_rows(run_dir, pairs)
        if step % spec.checkpoint_freq == 0 and step < spec.gradient_steps:
            save_checkpoint(run_dir, None, step, wall, writers)

    if spec.learner == "frpo":
        from stable_baselines3.common.callbacks import BaseCallback

        from sb3_frpo import OfflineFRPO

        if checkpoint is None:
            model = OfflineFRPO("MlpPolicy", None, dataset=dataset, divergence=spec.divergence, seed=seed, **spec.kwargs)
        else:
            model = OfflineFRPO.load(os.path.join(checkpoint["dir"], "model.zip"), dataset=dataset, device="cpu")
            model.set_random_seed(seed)

        class Evaluate(BaseCallback):
            def _on_step(self) -> bool:
                if self.num_timesteps % spec.eval_freq == 0:
                    evaluate(self.model, self.num_timesteps, offline_frpo_diagnostics(self.model), {"model.zip": model.save})
                return True

        model.learn(spec.gradient_steps - start_step, callback=Evaluate(), reset_num_timesteps=checkpoint is None)
    else:
        import d3rlpy
        from d3rlpy.algos.utility import build_scalers_with_transition_picker

        from benchmarks._common import d3rlpy_learner

        d3rlpy.seed(seed)
        algo, mdp = d3rlpy_learner(spec.learner, dataset, spec.gradient_steps)
        if checkpoint is not None:  # the networks, optimizers and learning-rate schedules; the scalers from the data
            build_scalers_with_transition_picker(algo, mdp)
            algo.build_with_dataset(mdp)
            algo.load_model(os.path.join(checkpoint["dir"], "model.pt"))
            algo.set_grad_step(start_step)

        def on_epoch(algo_: Any, epoch: int, total_step: int) -> None:
            evaluate(_Greedy(algo_), start_step + total_step, {}, {"model.pt": algo_._impl.save_model})

        algo.fit(
            mdp,
            n_steps=spec.gradient_steps - start_step,
            n_steps_per_epoch=spec.eval_freq,
            show_progress=False,
            save_interval=10**9,
            logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
            epoch_callback=on_epoch,
        )
    finish_run(run_dir)
    return "started" if checkpoint is None else "resumed"


# --- many runs, a few processes at a time --------------------------------------------------------------------------


def run_all(
    specs: list[RunSpec] | list[OfflineRunSpec],
    csv_path: str,
    diag_csv_path: str,
    jobs: int = 2,
    checkpoint_root: str | None = None,
    threads: int = 1,
    data_dir: str | None = None,
    diagnostics: str = "runs",
    save_dir: str | None = None,
) -> dict[str, int]:
    """
    Run every unfinished spec, each in its own process (its log in ``<checkpoint_root>/<run id>/log.txt``), at most
    ``jobs`` at a time; returns each run's exit code (0 for the finished ones skipped). ``diagnostics`` and
    ``save_dir``: online runs, as :func:`run_one` takes them.
    """
    if diagnostics not in DIAGNOSTICS:
        raise ValueError(f"diagnostics must be one of {list(DIAGNOSTICS)}, got {diagnostics!r}")
    if jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    root = checkpoint_root or default_checkpoint_root()
    todo = [s for s in specs if not is_finished(s, csv_path)]
    codes = {s.run_id: 0 for s in specs if s not in todo}
    for s in specs:
        if s not in todo:
            print(f"{s.run_id}: finished (its step-{s.budget} row is in {csv_path})", flush=True)
    running: list[tuple[RunSpec, subprocess.Popen, Any]] = []
    elsewhere: list[RunSpec] = []  # runs another process holds (claim): waited for, taken over if it stops short
    while todo or running or elsewhere:
        while todo and len(running) < jobs:
            spec = todo.pop(0)
            if is_claimed(os.path.join(root, spec.run_id)):
                print(f"{spec.run_id}: running in another process; waiting for it", flush=True)
                elsewhere.append(spec)
                continue
            if is_finished(spec, csv_path):  # finished by another process since the list was made
                codes[spec.run_id] = 0
                continue
            os.makedirs(os.path.join(root, spec.run_id), exist_ok=True)
            log = open(os.path.join(root, spec.run_id, "log.txt"), "a")
            cmd = [sys.executable, "-m", "benchmarks.runner", "--spec", spec.to_json(), "--csv", csv_path]
            cmd += ["--diag-csv", diag_csv_path, "--checkpoint-root", root, "--threads", str(threads)]
            options = {"--data-dir": data_dir, "--diagnostics": diagnostics if diagnostics != "runs" else None}
            cmd += [x for flag, value in {**options, "--save-dir": save_dir}.items() if value for x in (flag, value)]
            print(f"{spec.run_id}: running (log {log.name})", flush=True)
            env = {**package_env(), "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
            running.append((spec, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log))
        time.sleep(1.0)
        for item in list(running):
            spec, proc, log = item
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                if proc.returncode == CLAIMED:  # another process claimed it between the look and the start
                    print(f"{spec.run_id}: running in another process; waiting for it", flush=True)
                    elsewhere.append(spec)
                    continue
                codes[spec.run_id] = proc.returncode
                print(f"{spec.run_id}: exit code {proc.returncode}", flush=True)
        for spec in list(elsewhere):
            if not is_claimed(os.path.join(root, spec.run_id)):
                elsewhere.remove(spec)
                if is_finished(spec, csv_path):
                    codes[spec.run_id] = 0
                    print(f"{spec.run_id}: finished in another process", flush=True)
                else:  # that process stopped before the end: this one continues the run from its checkpoint
                    todo.insert(0, spec)
    return codes


def run_spec(
    spec: RunSpec | OfflineRunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None = None,
    diagnostics: str = "runs",
    data_dir: str | None = None,
    save_dir: str | None = None,
) -> str:
    """Run ``spec`` in this process (the caller holds its claim): :func:`run_one_offline` or :func:`run_one`."""
    if isinstance(spec, OfflineRunSpec):
        return run_one_offline(spec, csv_path, diag_csv_path, checkpoint_root, data_dir)
    return run_one(spec, csv_path, diag_csv_path, checkpoint_root, diagnostics, save_dir)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--spec", required=True, help="the run, as RunSpec's JSON")
    parser.add_argument("--csv", required=True)
    parser.add_argument("--diag-csv", required=True)
    parser.add_argument("--checkpoint-root", default=None)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--data-dir", default=None, help="offline runs: where <env>-<dataset>.hdf5 lie")
    parser.add_argument("--diagnostics", default="runs", help=f"online runs: one of {list(DIAGNOSTICS)}")
    parser.add_argument("--save-dir", default=None, help="online runs: save the final model here")
    args = parser.parse_args()
    spec = spec_from_json(args.spec)
    import torch as th

    th.set_num_threads(args.threads)
    held = claim(os.path.join(args.checkpoint_root or default_checkpoint_root(), spec.run_id))
    if held is None:
        print(f"{spec.run_id}: running in another process (its {CLAIM_FILE} is held); not started", flush=True)
        sys.exit(CLAIMED)
    status = run_spec(spec, args.csv, args.diag_csv, args.checkpoint_root, args.diagnostics, args.data_dir, args.save_dir)
    print(f"{spec.run_id}: {status}", flush=True)


if __name__ == "__main__":
    main()
