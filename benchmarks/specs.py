"""
What a run is: its spec (:class:`RunSpec` and its kinds, :class:`HerRunSpec`, :class:`BehaviourRunSpec`,
:class:`OfflineRunSpec`, :class:`ComparisonRunSpec`: the learner, env or dataset, seed, budget, evaluation protocol and
constructor arguments, hashed into the run id), the envs it makes, and whether its rows show it finished.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from typing import Any

from benchmarks._common import append_csv, locked
from benchmarks.rows import (
    BEHAVIOUR,
    COMPARISON,
    COMPARISON_RUN,
    COMPARISON_RUN_FIELDS,
    HER,
    OFFLINE,
    ONLINE,
    drop_rows,
    read_rows,
    row_key,
)

LEARNERS = ("frpo", "sac", "td3", "dqn", "qrdqn")
OFFLINE_LEARNERS = ("frpo", "iql", "td3bc")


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
    :param env_kwargs: keyword arguments of ``gym.make(env, **env_kwargs)`` for the training and the evaluation env,
        as the RL Zoo's ``env_kwargs`` (e.g. ``{"include_cfrc_ext_in_observation": False}``); left empty, the run's id
        is what it was before runs had them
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
    env_kwargs: dict = dataclasses.field(default_factory=dict)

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

    def fields(self) -> dict:
        """The spec's fields, ``env_kwargs`` only where it has some (a run's id and JSON as before runs had them)."""
        fields = dataclasses.asdict(self)
        if not fields.get("env_kwargs", True):
            del fields["env_kwargs"]
        return fields

    @property
    def run_id(self) -> str:
        digest = hashlib.sha256(json.dumps(self.fields(), sort_keys=True).encode()).hexdigest()[:10]
        name = "-".join(p for p in (self.algo, self.divergence if self.algo == "frpo" else "", self.variant) if p)
        return f"{name}-{self.env}-s{self.seed}-{self.steps}-{digest}".replace("/", "_").replace(" ", "_")

    @property
    def budget(self) -> int:
        """The step of the run's final row (env steps)."""
        return self.steps

    rows = ONLINE  # a class attribute, not a field: the run id hashes the fields alone

    def to_json(self) -> str:
        return json.dumps(self.fields(), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> RunSpec:
        return cls(**json.loads(text))

    # --- what a kind of run makes and measures (HerRunSpec makes its own) ---

    @property
    def policy(self) -> str:
        return "CnnPolicy" if is_atari(self.env) else "MlpPolicy"

    def training_env(self, seed: int) -> Any:
        """The env of a new model (an id, or an env)."""
        return make_env(self.env, seed, env_kwargs=self.env_kwargs)

    def resumed_env(self, seed: int, wrapper_class: Any = None) -> Any:
        """The env of a model continued from its checkpoint, seeded from the run's seed and the step (``wrapper_class``:
        make_vec_env's, around each env; not for Atari, whose wrappers are its own)."""
        from stable_baselines3.common.env_util import make_vec_env

        if is_atari(self.env):
            if wrapper_class is not None:
                raise ValueError(f"wrapper_class is not taken for the Atari env {self.env!r}; got {wrapper_class!r}")
            return make_env(self.env, seed, env_kwargs=self.env_kwargs)
        return make_vec_env(self.env, n_envs=1, seed=seed, wrapper_class=wrapper_class, env_kwargs=self.env_kwargs or None)

    def evaluation_env(self) -> Any:
        return make_env(self.env, 10_000 + self.seed, training=False, env_kwargs=self.env_kwargs)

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


def is_atari(env_id: str) -> bool:
    return "NoFrameskip" in env_id or env_id.startswith("ALE/")


def make_env(env_id: str, seed: int, training: bool = True, env_kwargs: dict | None = None) -> Any:
    """
    The env of a run: the id itself for training (the env made with ``env_kwargs`` where there are some), a
    Monitor-wrapped env for evaluation; an ALE game as the RL Zoo makes one (AtariWrapper, 4 stacked frames, a VecEnv
    either way; the evaluation env's Monitor reports the unclipped rewards).
    """
    import gymnasium as gym

    if not is_atari(env_id):
        from stable_baselines3.common.monitor import Monitor

        if training:
            return gym.make(env_id, **env_kwargs) if env_kwargs else env_id
        return Monitor(gym.make(env_id, **(env_kwargs or {})))
    import ale_py
    from stable_baselines3.common.env_util import make_atari_env
    from stable_baselines3.common.vec_env import VecFrameStack

    gym.register_envs(ale_py)
    return VecFrameStack(make_atari_env(env_id, n_envs=1, seed=seed, env_kwargs=env_kwargs or None), n_stack=4)


def zoo_schedule(value: Any) -> Any:
    """``"lin_<x>"``: the RL Zoo's linear schedule from x to 0 (``progress_remaining * x``); anything else as it is."""
    if isinstance(value, str) and value.startswith("lin_"):
        initial = float(value[4:])
        return lambda progress_remaining: progress_remaining * initial
    return value


# --- one offline run ----------------------------------------------------------------------------------------------


def default_data_dir() -> str:
    """Where the offline datasets lie (benchmarks/offline_datasets.py's files): ``$SB3_FRPO_DATA`` or the cache."""
    return os.environ.get("SB3_FRPO_DATA") or os.path.join(os.path.expanduser("~"), ".cache", "sb3-frpo", "data", "d4rl")


def dataset_path(spec: OfflineRunSpec, data_dir: str | None = None) -> str:
    return os.path.join(data_dir or default_data_dir(), f"{spec.env}-{spec.dataset}.hdf5")
