"""
Learning curves: FRPO with each divergence against SB3's SAC and TD3 (and DQN, QR-DQN on discrete tasks) at equal
env-step budgets and seeds.

Each run is one process of the resumable runner (benchmarks/runner.py: a checkpoint every evaluation outside the
repository, rows written as they come, finished runs skipped, a killed run resumed by the same command). Every
``--eval-freq`` steps each run is evaluated on an env of its own (deterministic, ``--eval-episodes`` episodes, the
env reseeded from the run's seed and the step) and a row ``(commit, algo, divergence, variant, env, seed, step,
mean_return, std_return, wall_s)`` is appended to ``--csv``. For FRPO the same evaluations also record the
controller's state (``--sanity-csv``, runner.SANITY_FIELDS): λ, the clipping ratio C, the mean weight on a replay
batch, the f-divergence between the policy now and at the previous evaluation (a Monte-Carlo estimate on replay
states) and the policy's standard deviation. ``--plot`` draws the curves (mean and spread over seeds) to PNG files
next to the CSV; ``--save-dir`` keeps the final models (the offline benchmark takes one as its expert). The rows
before issue #46 were written by this script's own loop, which evaluated on one env seeded once per run.

The rows name FRPO's step by ``--variant``: a variant starting with ``policy`` is the per-state step, any other
(``""`` included) Algorithm 1, the replay step, which the script trains unless ``--frpo-kwargs`` names
``policy_actions`` (FRPO's own default is the per-state step since issue #46).

On this 2-core machine (one process per core at most, one torch thread each; a Hopper-v5 run of 100k steps took
35-51 min for FRPO and 53 min for SAC with two runs side by side, see ``wall_s`` in docs/results/learning.csv):

    python -m benchmarks.learning --envs Pendulum-v1 --steps 10000 --eval-freq 2000 --seeds 0 1 --plot
    python -m benchmarks.learning --envs InvertedDoublePendulum-v5 --steps 10000 --eval-freq 2000 --seeds 0 \\
        --divergences pearson --learning-starts 1000 --plot
    python -m benchmarks.learning --envs Hopper-v5 --steps 100000 --eval-freq 10000 --seeds 0 --algos frpo sac \\
        --divergences pearson --learning-starts 10000 --save-dir benchmarks/models --plot
    python -m benchmarks.learning --envs CartPole-v1 Acrobot-v1 --steps 50000 --eval-freq 5000 --seeds 0 1 \\
        --algos frpo dqn qrdqn --divergences pearson --variant policy --frpo-kwargs '{"policy_actions": "policy"}'

DQN and QR-DQN take the RL Zoo's tuned hyperparameters for the env (``--learning-starts`` is not passed to them).

The paper's full scale (a bigger machine; 1M steps, seeds 1-3, five MuJoCo tasks, all five divergences):

    python -m benchmarks.learning --envs Hopper-v5 HalfCheetah-v5 Walker2d-v5 Ant-v5 Humanoid-v5 \\
        --steps 1000000 --eval-freq 10000 --seeds 1 2 3 --learning-starts 10000 --jobs 2 --plot
"""

from __future__ import annotations

import argparse
import csv
import json
import os

import numpy as np

from benchmarks._common import ZOO_ONLY_KEYS, plot_bands
from benchmarks.runner import RunSpec, is_atari, run_all

#: Baselines that take the RL Zoo's tuned hyperparameters for the env (rl_zoo3/hyperparams/<algo>.yml).
ZOO_BASELINES = ("dqn", "qrdqn")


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


def frpo_arguments(frpo_kwargs: str, variant: str) -> dict:
    """
    FRPO's arguments of ``--frpo-kwargs``, with the step its rows' label names: the rows' convention (older than the
    per-state step) is that a variant starting with ``policy`` is the per-state step and any other (``""`` included)
    Algorithm 1, the replay step, so ``policy_actions`` is ``"replay"`` unless given, and a label that names the other
    step is an error (FRPO's default is the per-state step since issue #46: the commands of the committed rows keep
    training the step their rows name).
    """
    kwargs = json.loads(frpo_kwargs)
    kwargs.setdefault("policy_actions", "replay")
    if (kwargs["policy_actions"] == "policy") != variant.startswith("policy"):
        raise SystemExit(
            f"--variant {variant!r} with policy_actions={kwargs['policy_actions']!r}: the rows name the per-state step "
            "by a variant starting with 'policy' and the replay step by any other; label the rows by the step they train"
        )
    return kwargs


def run_specs(args: argparse.Namespace) -> list[RunSpec]:
    """
    The runs of the command, env by env, seed by seed, learner by learner: FRPO with each divergence (its arguments:
    ``--learning-starts``, then ``--frpo-kwargs``), SAC and TD3 (``--learning-starts``), DQN and QR-DQN (the RL Zoo's
    hyperparameters for the env, then ``--baseline-kwargs``). Checkpoints every ``--checkpoint-freq`` env steps
    (default: every evaluation; an ALE game's replay buffer is too large, so its runs keep none by default).
    """
    specs = []
    for env_id in args.envs:
        every = args.checkpoint_freq or (args.steps if is_atari(env_id) else args.eval_freq)
        base = dict(env=env_id, steps=args.steps, eval_freq=args.eval_freq, eval_episodes=args.eval_episodes)
        for seed in args.seeds:
            for algo in args.algos:
                if algo == "frpo":
                    kwargs = {"learning_starts": args.learning_starts, **frpo_arguments(args.frpo_kwargs, args.variant)}
                    for divergence in args.divergences:
                        specs.append(
                            RunSpec(
                                algo="frpo",
                                seed=seed,
                                checkpoint_freq=every,
                                divergence=divergence,
                                variant=args.variant,
                                kwargs=kwargs,
                                **base,
                            )
                        )
                elif algo in ZOO_BASELINES:
                    kwargs = {**zoo_hyperparameters(algo, env_id), **json.loads(args.baseline_kwargs)}
                    specs.append(RunSpec(algo=algo, seed=seed, checkpoint_freq=every, kwargs=kwargs, **base))
                elif algo in ("sac", "td3"):
                    kwargs = {"learning_starts": args.learning_starts}
                    specs.append(RunSpec(algo=algo, seed=seed, checkpoint_freq=every, kwargs=kwargs, **base))
                else:
                    raise SystemExit(f"--algos: {algo!r} is none of frpo, sac, td3, {', '.join(ZOO_BASELINES)}")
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
        # 2 rows of 3: a strip of 6 in the page's column was ~120 px high, unreadable (#47)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", nargs="+", default=["Pendulum-v1"])
    parser.add_argument("--algos", nargs="+", default=["frpo", "sac", "td3"])
    parser.add_argument("--divergences", nargs="+", default=["pearson", "kl", "neyman", "reverse_kl", "hellinger"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--learning-starts", type=int, default=100)
    parser.add_argument("--csv", default=os.path.join("docs", "results", "learning.csv"))
    parser.add_argument("--sanity-csv", default=os.path.join("docs", "results", "sanity.csv"))
    parser.add_argument("--plot", action="store_true", help="draw the PNGs after the runs")
    parser.add_argument("--plot-only", action="store_true")
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time, one process each")
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=None,
        help="env steps between checkpoints, a multiple of --eval-freq (default: every evaluation; ALE games: none)",
    )
    parser.add_argument("--save-dir", default=None, help="save each final model here (zip)")
    parser.add_argument(
        "--baseline-kwargs",
        default="{}",
        help="JSON dict of arguments that replace the zoo's for DQN/QR-DQN (say why on the results page)",
    )
    parser.add_argument("--variant", default="", help="label of the FRPO variant in the CSVs (e.g. 'policy')")
    parser.add_argument(
        "--frpo-kwargs",
        default="{}",
        help="JSON dict of extra FRPO arguments, for ablations (write those to their own --csv), "
        "e.g. '{\"buffer_size\": 2000}'",
    )
    args = parser.parse_args()
    if "frpo" in args.algos:
        frpo_arguments(args.frpo_kwargs, args.variant)  # a label that names the other step fails before any run
    os.makedirs(os.path.dirname(args.csv) or ".", exist_ok=True)
    if not args.plot_only:
        codes = run_all(
            run_specs(args),
            args.csv,
            args.sanity_csv,
            jobs=args.jobs,
            threads=args.threads,
            diagnostics="sanity",
            save_dir=args.save_dir,
        )
        if any(codes.values()):
            raise SystemExit(f"runs failed: {codes}")
    if args.plot or args.plot_only:
        plot(args.csv, args.sanity_csv)


if __name__ == "__main__":
    main()
