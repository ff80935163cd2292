"""
Learning curves: FRPO with each divergence against SB3's SAC and TD3 (and DQN, QR-DQN on discrete tasks) at equal
env-step budgets and seeds.

Each run is one process of the resumable runner (benchmarks/runner.py: a checkpoint every evaluation outside the
repository, rows written as they come, finished runs skipped, a killed run resumed by the same command). Every
``eval_freq`` steps each run is evaluated on an env of its own (deterministic, ``eval_episodes`` episodes, the env
reseeded from the run's seed and the step) and a row ``(commit, algo, divergence, variant, env, seed, step,
mean_return, std_return, wall_s)`` is appended to the line's CSV. For FRPO the same evaluations also record the
controller's state (the sanity CSV, runner.SANITY_FIELDS): λ, the clipping ratio C, the mean weight on a replay
batch, the f-divergence between the policy now and at the previous evaluation (a Monte-Carlo estimate on replay
states) and the policy's standard deviation. :func:`plot` draws the curves (mean and spread over seeds) to PNG files
next to the CSV. The earliest rows were written by an older loop, which evaluated on one env seeded once per run.

The rows name FRPO's step by the line's ``variant``: a variant starting with ``policy`` is the per-state step, any
other (``""`` included) Algorithm 1, the replay step, which a line trains unless its ``frpo_kwargs`` name
``policy_actions`` (FRPO's own default is the per-state step). DQN and QR-DQN take the RL Zoo's tuned
hyperparameters for the env (``learning_starts`` is not passed to them).

The lines whose rows are committed are data, :data:`EXPERIMENTS`; each is the experiment ``learning-<name>``. On this
2-core machine (one process per core at most, one torch thread each; a Hopper-v5 run of 100k steps took 35-51 min
for FRPO and 53 min for SAC with two runs side by side, see ``wall_s`` in docs/results/learning.csv):

    python -m benchmarks run learning-pendulum learning-idp --jobs 2
    python -m benchmarks run learning-exploration-floor-hopper
    python -m benchmarks summarize learning-pendulum          # the curves and learning_summary.md from the CSVs

A new comparison is a new line of :data:`EXPERIMENTS` (the paper's full scale, for instance: 1M steps, seeds 1-3,
five MuJoCo tasks, all five divergences, ``learning_starts`` 10k), then run by its name.
"""

from __future__ import annotations

import csv
import dataclasses
import os
from typing import Any

import numpy as np

from benchmarks._common import ZOO_ONLY_KEYS, plot_bands
from benchmarks.runner import RunSpec, is_atari

#: Baselines that take the RL Zoo's tuned hyperparameters for the env (rl_zoo3/hyperparams/<algo>.yml).
ZOO_BASELINES = ("dqn", "qrdqn")
DIVERGENCES = ("pearson", "kl", "neyman", "reverse_kl", "hellinger")
RESULTS = os.path.join("docs", "results")
#: the learning curves' rows and FRPO's sanity rows (the default --csv and --sanity-csv)
LEARNING = (os.path.join(RESULTS, "learning.csv"), os.path.join(RESULTS, "sanity.csv"))
#: the per-state step's exploration study (docs/results_online.md, "Exploration")
EXPLORATION = (os.path.join(RESULTS, "exploration", "learning.csv"), os.path.join(RESULTS, "exploration", "sanity.csv"))
PER_STATE = {"policy_actions": "policy"}
#: the σ floor the per-state step has by default since the exploration study chose it (min_std=0.1, policy_steps.py);
#: the rows before it ran without one, and their lines say so to train as they did
NO_FLOOR = {"policy_kwargs": {"min_std": None}}


@dataclasses.dataclass(frozen=True)
class Experiment:
    """
    A line of the learning study, as data: the arguments of its command (:meth:`argv`), the files its rows go to.
    Run today, a line trains the code of today on what it does not name; the rows' ``commit`` column names the code
    that wrote them, and ``note`` what differs.
    """

    envs: tuple[str, ...]
    algos: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int
    eval_freq: int
    divergences: tuple[str, ...] = ("pearson",)
    variant: str = ""
    frpo_kwargs: dict = dataclasses.field(default_factory=dict)
    baseline_kwargs: dict = dataclasses.field(default_factory=dict)
    learning_starts: int = 100
    eval_episodes: int = 5
    out: tuple[str, str] = LEARNING
    note: str = ""


def _pendulum(
    variant: str, kwargs: dict, seeds: tuple[int, ...] = (0, 1), algos: tuple[str, ...] = ("frpo",), **more: Any
) -> Experiment:
    return Experiment(("Pendulum-v1",), algos, seeds, 10_000, 2_000, variant=variant, frpo_kwargs=kwargs, **more)


def _idp(
    variant: str, kwargs: dict, seeds: tuple[int, ...] = (0,), algos: tuple[str, ...] = ("frpo",), **more: Any
) -> Experiment:
    return Experiment(
        ("InvertedDoublePendulum-v5",), algos, seeds, 10_000, 2_000, variant=variant, frpo_kwargs=kwargs,
        learning_starts=1_000, **more,
    )  # fmt: skip


def _cartpole(variant: str, kwargs: dict, seeds: tuple[int, ...], **more: Any) -> Experiment:
    return Experiment(("CartPole-v1",), ("frpo",), seeds, 50_000, 5_000, variant=variant, frpo_kwargs=kwargs, **more)


def _hopper(algos: tuple[str, ...], seeds: tuple[int, ...], **more: Any) -> Experiment:
    return Experiment(("Hopper-v5",), algos, seeds, 100_000, 10_000, learning_starts=10_000, **more)


FLOOR = {**PER_STATE, "policy_kwargs": {"min_std": 0.1}}
TAU = {**PER_STATE, **NO_FLOOR, "target_divergence": 0.05}
#: Every line whose rows are committed, by name (the experiment ``learning-NAME``). The rows of Algorithm 1 (the
#: replay step) carry an empty variant or one not starting with ``policy``; the per-state step's, ``policy...``.
EXPERIMENTS: dict[str, Experiment] = {
    # learning.csv: every divergence against SAC and TD3 (the replay step)
    "pendulum": _pendulum("", {}, algos=("frpo", "sac", "td3"), divergences=DIVERGENCES),
    "pendulum-baselines-s2": _pendulum("", {}, seeds=(2,), algos=("sac", "td3")),
    "idp": _idp("", {}, seeds=(0, 1), algos=("frpo", "sac", "td3")),
    "hopper": _hopper(("frpo", "sac", "td3"), (0, 1)),
    "hopper-divergences": _hopper(("frpo",), (0,), divergences=("kl", "neyman")),
    # learning.csv: the per-state step beside them (the exploration study's first lines, drawn with the others)
    "per-state-pendulum": _pendulum("policy", {**PER_STATE, **NO_FLOOR}, seeds=(0, 1, 2)),
    "per-state-idp": _idp("policy", {**PER_STATE, **NO_FLOOR}, seeds=(0, 1)),
    "per-state-hopper": _hopper(("frpo",), (0, 1), variant="policy+floor", frpo_kwargs=FLOOR),
    # learning.csv: discrete actions against the zoo's DQN and QR-DQN (docs/results_discrete_her.md)
    "discrete": Experiment(
        ("CartPole-v1", "Acrobot-v1"),
        ("frpo", "dqn", "qrdqn"),
        (0, 1),
        50_000,
        5_000,
        variant="policy",
        frpo_kwargs=PER_STATE,
    ),
    "discrete-lin": _cartpole("policy+lin", {**PER_STATE, "learning_rate": "lin_3e-4", "compile_update": True}, (0,)),
    "discrete-lin1e-3": _cartpole(
        "policy+lin1e-3", {**PER_STATE, "learning_rate": "lin_1e-3", "compile_update": True}, (0, 1)
    ),
    "breakout-frpo": Experiment(
        ("BreakoutNoFrameskip-v4",),
        ("frpo",),
        (0,),
        30_000,
        10_000,
        variant="policy+atari",
        learning_starts=5_000,
        frpo_kwargs={
            **PER_STATE,
            "batch_size": 32,
            "buffer_size": 30_000,
            "train_freq": 4,
            "optimize_memory_usage": True,
            "policy_kwargs": {"share_features_extractor": True},
        },
    ),
    "breakout-dqn": Experiment(
        ("BreakoutNoFrameskip-v4",),
        ("dqn",),
        (0,),
        30_000,
        10_000,
        learning_starts=5_000,
        baseline_kwargs={"learning_starts": 5_000, "buffer_size": 30_000},
    ),
    # exploration/: what keeps σ from collapsing in the per-state step (docs/results_online.md, "Exploration")
    "exploration-policy": _pendulum(
        "policy", {**PER_STATE, **NO_FLOOR}, seeds=(0, 1, 2), divergences=DIVERGENCES, out=EXPLORATION
    ),
    "exploration-policy-idp": _idp("policy", {**PER_STATE, **NO_FLOOR}, seeds=(0, 1), out=EXPLORATION),
    "exploration-policy-hopper": _hopper(
        ("frpo",),
        (0,),
        variant="policy",
        frpo_kwargs={**PER_STATE, **NO_FLOOR},
        out=EXPLORATION,
        note="stopped at 40k (sigma 0.015 there)",
    ),
    "exploration-floor": _pendulum("policy+floor", FLOOR, out=EXPLORATION),
    "exploration-floor-idp": _idp("policy+floor", FLOOR, out=EXPLORATION),
    "exploration-floor-hopper": _hopper(("frpo",), (0, 1), variant="policy+floor", frpo_kwargs=FLOOR, out=EXPLORATION),
    "exploration-tau": _pendulum("policy+tau", TAU, out=EXPLORATION),
    "exploration-tau-idp": _idp("policy+tau", TAU, out=EXPLORATION),
    "exploration-floor+tau": _pendulum("policy+floor+tau", {**FLOOR, "target_divergence": 0.05}, out=EXPLORATION),
    "exploration-floor+tau-idp": _idp("policy+floor+tau", {**FLOOR, "target_divergence": 0.05}, out=EXPLORATION),
    "exploration-floor+tau-hopper": _hopper(
        ("frpo",),
        (0,),
        variant="policy+floor+tau",
        frpo_kwargs={**FLOOR, "target_divergence": 0.05},
        out=EXPLORATION,
        note="stopped at 50k by a machine restart",
    ),
    "exploration-trust": _pendulum(
        "policy+trust", {**PER_STATE, **NO_FLOOR, "std_trust_region": 0.01}, seeds=(0,), out=EXPLORATION
    ),
    "exploration-n32": _pendulum("policy+N32", {**PER_STATE, **NO_FLOOR, "n_policy_samples": 32}, seeds=(0,), out=EXPLORATION),
    "exploration-clip-auto": _pendulum(
        "clip-auto", {"clip_margin": "auto"}, divergences=("reverse_kl", "neyman", "hellinger"), out=EXPLORATION
    ),
    # exploration/ and performance: bfloat16 (these rows ran before the float32-output fix kept Q, V and log-probs in float32)
    "bf16": _pendulum("bf16", {"precision": "bf16"}, out=EXPLORATION, note="bf16 before the float32 outputs"),
    "per-state-bf16": _pendulum(
        "policy+bf16",
        {**PER_STATE, **NO_FLOOR, "precision": "bf16"},
        out=EXPLORATION,
        note="bf16 before the float32 outputs",
    ),
    "bf16-hopper": _hopper(
        ("frpo",),
        (0, 1),
        variant="bf16",
        frpo_kwargs={"precision": "bf16"},
        out=EXPLORATION,
        note="bf16 before the float32 outputs",
    ),
    "per-state-speed": _pendulum(
        "policy+bf16",
        {**PER_STATE, "precision": "bf16"},
        seeds=(0, 1, 2),
        out=(os.path.join(RESULTS, "per_state_speed", "learning.csv"), os.path.join(RESULTS, "per_state_speed", "sanity.csv")),
        note="run before and after the speed work (6fc42f8 and after); the runner skips a finished line",
    ),
    # ablation/: Pendulum's replay step with a small buffer and a low temperature
    "ablation-buffer2000": _pendulum(
        "",
        {"buffer_size": 2000},
        out=(
            os.path.join(RESULTS, "ablation", "pendulum_buffer2000.csv"),
            os.path.join(RESULTS, "ablation", "pendulum_buffer2000_sanity.csv"),
        ),
    ),
    "ablation-temperature0.2": _pendulum(
        "",
        {"temperature": 0.2},
        out=(
            os.path.join(RESULTS, "ablation", "pendulum_temperature0.2.csv"),
            os.path.join(RESULTS, "ablation", "pendulum_temperature0.2_sanity.csv"),
        ),
    ),
}


def zoo_hyperparameters(algo: str, env_id: str) -> dict:
    """The RL Zoo's hyperparameters of ``algo`` for ``env_id`` (its ``atari`` entry for ALE games), as constructor
    arguments in JSON (``policy_kwargs`` evaluated; ``lin_`` schedules kept as the strings the runner reads)."""
    import rl_zoo3
    import yaml

    with open(os.path.join(os.path.dirname(rl_zoo3.__file__), "hyperparams", f"{algo}.yml")) as f:
        entries = yaml.safe_load(f)
    entry = entries.get(env_id) or (entries["atari"] if is_atari(env_id) else None)
    if entry is None:
        raise SystemExit(f"the RL Zoo has no {algo} hyperparameters for {env_id}")
    kwargs = {k: v for k, v in entry.items() if k not in ZOO_ONLY_KEYS}
    if isinstance(kwargs.get("policy_kwargs"), str):
        kwargs["policy_kwargs"] = eval(kwargs["policy_kwargs"])
    return kwargs


def frpo_arguments(frpo_kwargs: dict, variant: str) -> dict:
    """
    FRPO's arguments of a line's ``frpo_kwargs``, with the step its rows' label names: the rows' convention (older
    than the per-state step) is that a variant starting with ``policy`` is the per-state step and any other (``""``
    included) Algorithm 1, the replay step, so ``policy_actions`` is ``"replay"`` unless given, and a label that
    names the other step is an error (FRPO's default is the per-state step: the committed rows' lines keep training
    the step their rows name).
    """
    kwargs = dict(frpo_kwargs)
    kwargs.setdefault("policy_actions", "replay")
    if (kwargs["policy_actions"] == "policy") != variant.startswith("policy"):
        raise SystemExit(
            f"variant {variant!r} with policy_actions={kwargs['policy_actions']!r}: the rows name the per-state step "
            "by a variant starting with 'policy' and the replay step by any other; label the rows by the step they train"
        )
    return kwargs


def run_specs(line: Experiment, envs: list[str] | None = None, seeds: list[int] | None = None) -> list[RunSpec]:
    """
    The line's runs (on ``envs`` and ``seeds`` where given), env by env, seed by seed, learner by learner: FRPO with
    each divergence (its arguments: ``learning_starts``, then ``frpo_kwargs``), SAC and TD3 (``learning_starts``),
    DQN and QR-DQN (the RL Zoo's hyperparameters for the env, then ``baseline_kwargs``). Checkpoints at every
    evaluation (an ALE game's replay buffer is too large: its runs keep none).
    """
    specs = []
    for env_id in envs or line.envs:
        every = line.steps if is_atari(env_id) else line.eval_freq
        base = dict(env=env_id, steps=line.steps, eval_freq=line.eval_freq, eval_episodes=line.eval_episodes)
        for seed in seeds or line.seeds:
            for algo in line.algos:
                if algo == "frpo":
                    kwargs = {"learning_starts": line.learning_starts, **frpo_arguments(line.frpo_kwargs, line.variant)}
                    for divergence in line.divergences:
                        specs.append(
                            RunSpec(
                                algo="frpo",
                                seed=seed,
                                checkpoint_freq=every,
                                divergence=divergence,
                                variant=line.variant,
                                kwargs=kwargs,
                                **base,
                            )
                        )
                elif algo in ZOO_BASELINES:
                    kwargs = {**zoo_hyperparameters(algo, env_id), **line.baseline_kwargs}
                    specs.append(RunSpec(algo=algo, seed=seed, checkpoint_freq=every, kwargs=kwargs, **base))
                elif algo in ("sac", "td3"):
                    kwargs = {"learning_starts": line.learning_starts}
                    specs.append(RunSpec(algo=algo, seed=seed, checkpoint_freq=every, kwargs=kwargs, **base))
                else:
                    raise SystemExit(f"algos: {algo!r} is none of frpo, sac, td3, {', '.join(ZOO_BASELINES)}")
    return specs


def learner(row: dict) -> tuple[str, str, str]:
    """(algo, divergence, variant) of a CSV row (rows written before the variant column are the replay mode)."""
    return row["algo"], row["divergence"], row.get("variant") or ""


def learner_name(key: tuple[str, str, str]) -> str:
    algo, divergence, variant = key
    if algo != "frpo":
        return algo.upper()
    return f"FRPO {divergence}" + (f" [{variant}]" if variant else "")


def write_summary(rows: list[dict], path: str) -> None:
    """A Markdown table: for each env and learner, the mean return at each evaluated step (mean over seeds)."""
    lines = []
    for env_id in sorted({r["env"] for r in rows}):
        learners = sorted({learner(r) for r in rows if r["env"] == env_id})
        steps = sorted({int(r["step"]) for r in rows if r["env"] == env_id})
        names = [learner_name(key) for key in learners]
        lines += [
            f"**{env_id}** (mean evaluation return; commits {sorted({r['commit'] for r in rows if r['env'] == env_id})})",
            "",
        ]
        lines += ["| steps | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for step in steps:
            cells = []
            for key in learners:
                vals = [
                    float(r["mean_return"])
                    for r in rows
                    if r["env"] == env_id and learner(r) == key and int(r["step"]) == step
                ]
                cells.append(f"{np.mean(vals):.0f} (n={len(vals)})" if vals else "")
            lines.append(f"| {step} | " + " | ".join(cells) + " |")
        lines.append("")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def plot(csv_path: str, sanity_path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    write_summary(rows, os.path.join(os.path.dirname(csv_path) or ".", "learning_summary.md"))
    for env_id in sorted({r["env"] for r in rows}):
        curves: dict[str, list[tuple[int, float]]] = {}
        for r in rows:
            if r["env"] == env_id:
                curves.setdefault(learner_name(learner(r)), []).append((int(r["step"]), float(r["mean_return"])))
        path = os.path.join(os.path.dirname(csv_path) or ".", f"learning_{env_id}.png")
        plot_bands(path, curves, "env steps", "mean evaluation return", f"{env_id}: mean over seeds, band = min..max")
    if not os.path.exists(sanity_path):
        return
    with open(sanity_path) as f:
        rows = list(csv.DictReader(f))
    for env_id in sorted({r["env"] for r in rows}):
        # 2 rows of 3: a strip of 6 in the page's column was ~120 px high, unreadable
        fig, grid = plt.subplots(2, 3, figsize=(14, 7.4))
        axes = grid.flatten()
        for key, ax in zip(
            ["lambda", "clip_ratio", "weight_capped_ratio", "weight_mean", "policy_divergence", "policy_std"],
            axes,
            strict=False,
        ):
            for div, variant in sorted({(r["divergence"], r.get("variant") or "") for r in rows if r["env"] == env_id}):
                sel = [
                    r for r in rows if r["env"] == env_id and r["divergence"] == div and (r.get("variant") or "") == variant
                ]
                for seed in sorted({r["seed"] for r in sel}):
                    pts = [(int(r["step"]), float(r[key])) for r in sel if r["seed"] == seed and r.get(key)]
                    xs, ys = zip(*pts, strict=False) if pts else ((), ())  # plot even when empty, to keep one colour per run
                    ax.plot(xs, ys, label=f"{div}{' [' + variant + ']' if variant else ''} s{seed}", alpha=0.8)
            ax.set_title(key)
            ax.set_xlabel("env steps")
        axes[1].axhline(0.15, color="k", ls="--", lw=0.8)
        axes[0].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(os.path.join(os.path.dirname(sanity_path) or ".", f"sanity_{env_id}.png"), dpi=110)
        plt.close(fig)
