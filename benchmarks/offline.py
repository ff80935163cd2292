"""
OfflineFRPO with each divergence against d3rlpy's IQL on the same locally built Hopper-v5 datasets, in one run.

Datasets follow D4RL's recipes (Fu et al., 2020): a behaviour SAC agent is trained for ``--behaviour-steps``;
``medium-replay`` is its whole replay buffer, ``medium`` is ``--dataset-steps`` transitions of that agent acting
stochastically; with ``--expert MODEL.zip`` (for instance a model saved by ``benchmarks/learning.py --save-dir``),
``expert`` is ``--dataset-steps`` transitions of that model acting stochastically and ``medium-expert`` is medium
followed by expert. Every learner gets
the same data, the same gradient-step budget, batch 256 and 256x256 networks; d3rlpy's IQL is configured as IQL's
paper (expectile 0.7, β = 3, weight cap 100, reward scaling 1000/return range, cosine actor schedule). Prints D4RL
normalized scores (D4RL's hopper references) and gradient steps per second.

On this 2-core machine (about 15 minutes):

    python -m benchmarks.offline --behaviour-steps 20000 --dataset-steps 20000 --gradient-steps 3000

With the D4RL-strength datasets of ``benchmarks/offline_datasets.py`` (``--dataset-dir``), one learner and seed per
process (``--learners``: ``frpo:<divergence>``, ``iql`` for d3rlpy's IQL, ``td3bc`` for d3rlpy's TD3+BC), an evaluation
every ``--eval-every`` gradient steps into ``--curve-csv`` and the final one, with the run's wall time, into ``--csv``:

    python -m benchmarks.offline --dataset-dir benchmarks/data/d4rl --datasets medium medium-expert \
        --learners frpo:reverse_kl --seeds 0 --gradient-steps 100000 --eval-every 10000 --eval-episodes 10 \
        --csv docs/results/offline_d4rl.csv --curve-csv docs/results/offline_d4rl_curves.csv

The paper's protocol (Table 3: three seeds, an evaluation every 5k gradient steps, each run scored by the mean of
its last 10 evaluations, rliable's intervals; resumable runs) is benchmarks/offline_protocol.py, which
``python -m benchmarks.offline --protocol ...`` also runs:

    python -m benchmarks.offline --protocol --datasets medium medium-expert \
        --learners frpo:reverse_kl frpo:kl iql --seeds 1 2 3 --jobs 2

The full budget of the paper (a much bigger machine; D4RL's medium policy is ~1/3 of expert):

    python -m benchmarks.offline --behaviour-steps 300000 --dataset-steps 1000000 --gradient-steps 1000000 \\
        --eval-episodes 10 --seeds 1 2 3
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch as th
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback

from benchmarks._common import append_csv, d3rlpy_learner, git_commit, plot_bands
from sb3_frpo import OfflineFRPO
from sb3_frpo.datasets import (
    Dataset,
    collect,
    evaluate_normalized,
    load_dataset,
    load_policy,
    medium_expert,
    medium_replay,
    save_hdf5,
)

DIVERGENCES = ("kl", "reverse_kl", "pearson", "neyman", "hellinger")
CSV_FIELDS = [
    "commit",
    "env",
    "dataset",
    "learner",
    "seed",
    "gradient_steps",
    "normalized_score",
    "gradient_steps_per_s",
    "wall_s",
    "frpo_kwargs",
]
CURVE_FIELDS = [
    "commit",
    "env",
    "dataset",
    "learner",
    "seed",
    "gradient_steps",
    "normalized_score",
    "normalized_std",
    "wall_s",
    "frpo_kwargs",
]


def build_datasets(env_id: str, behaviour_steps: int, dataset_steps: int, out_dir: str, seed: int) -> dict[str, Dataset]:
    paths = {
        kind: os.path.join(out_dir, f"{env_id}-{kind}-{behaviour_steps}-{dataset_steps}.hdf5")
        for kind in ("medium", "medium-replay")
    }
    if all(os.path.exists(p) for p in paths.values()):
        return {kind: load_dataset(p) for kind, p in paths.items()}
    os.makedirs(out_dir, exist_ok=True)
    agent = SAC(
        "MlpPolicy", env_id, learning_starts=min(10_000, behaviour_steps // 10), buffer_size=behaviour_steps, seed=seed
    )
    agent.learn(behaviour_steps)
    datasets = {
        "medium": collect(env_id, agent, dataset_steps, deterministic=False, seed=seed, kind="medium"),
        "medium-replay": medium_replay(agent, env_id),
    }
    for kind, ds in datasets.items():
        save_hdf5(ds, paths[kind])
    return datasets


def add_expert(
    datasets: dict[str, Dataset], env_id: str, expert_path: str, dataset_steps: int, out_dir: str, seed: int
) -> None:
    """``expert`` from a saved model (its class read from the file name: sac-..., td3-..., else frpo) and ``medium-expert``."""
    name = os.path.basename(expert_path).removesuffix(".zip")
    path = os.path.join(out_dir, f"{env_id}-expert-{name}-{dataset_steps}.hdf5")
    if os.path.exists(path):
        expert = load_dataset(path)
    else:
        algo = name.split("-")[0] if name.split("-")[0] in ("sac", "td3") else "frpo"
        expert = collect(env_id, load_policy(expert_path, algo), dataset_steps, deterministic=False, seed=seed, kind="expert")
        save_hdf5(expert, path)
    datasets["expert"] = expert
    datasets["medium-expert"] = medium_expert(datasets["medium"], expert)


class Curve:
    """Evaluations every ``every`` gradient steps (deterministic, ``episodes`` episodes), as CSV rows."""

    def __init__(self, args, kind: str, learner: str, seed: int, commit: str, frpo_kwargs: str = ""):
        self.a, self.kind, self.learner, self.seed, self.commit, self.kwargs = args, kind, learner, seed, commit, frpo_kwargs
        self.start = time.perf_counter()

    def evaluate(self, policy, step: int) -> float:
        result = evaluate_normalized(policy, self.a.env, n_episodes=self.a.eval_episodes, seed=self.seed + 100)
        if self.a.curve_csv:
            append_csv(
                self.a.curve_csv,
                CURVE_FIELDS,
                dict(
                    commit=self.commit,
                    env=self.a.env,
                    dataset=self.kind,
                    learner=self.learner,
                    seed=self.seed,
                    gradient_steps=step,
                    normalized_score=round(result["normalized_mean"], 2),
                    normalized_std=round(result["normalized_std"], 2),
                    wall_s=round(time.perf_counter() - self.start, 1),
                    frpo_kwargs=self.kwargs,
                ),
            )
            print(f"{self.kind} {self.learner} seed {self.seed} step {step}: {result['normalized_mean']:.1f}", flush=True)
        return result["normalized_mean"]


class _EvalEvery(BaseCallback):
    def __init__(self, curve: Curve, every: int):
        super().__init__()
        self.curve, self.every = curve, every

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps % self.every == 0 and self.num_timesteps < self.locals["total_timesteps"]:
            self.curve.evaluate(self.model, self.num_timesteps)
        return True


def run_frpo(
    dataset: Dataset,
    divergence: str,
    steps: int,
    seed: int,
    episodes: int,
    env_id: str,
    curve: Curve | None = None,
    every: int = 0,
    extra: dict | None = None,
) -> tuple[float, float]:
    # OfflineFRPO's own temperature default follows the divergence (KL: 1/3, IQL's β = 3; others 1/15)
    model = OfflineFRPO("MlpPolicy", None, dataset=dataset, divergence=divergence, seed=seed, **(extra or {}))
    start = time.perf_counter()
    model.learn(steps, callback=_EvalEvery(curve, every) if curve else None)
    rate = steps / (time.perf_counter() - start)
    if curve is not None:
        return curve.evaluate(model, steps), rate
    return evaluate_normalized(model, env_id, n_episodes=episodes, seed=seed + 100)["normalized_mean"], rate


class _Greedy:
    def __init__(self, algo):
        self.algo = algo

    def predict(self, obs, deterministic=True):
        return self.algo.predict(np.asarray(obs, dtype=np.float32)[None])[0], None


def run_d3rlpy(
    name: str, dataset: Dataset, steps: int, seed: int, episodes: int, env_id: str, curve: Curve | None = None, every: int = 0
) -> tuple[float, float]:
    """d3rlpy's IQL (``iql``) or TD3+BC (``td3bc``), 256x256, batch 256."""
    import d3rlpy

    d3rlpy.seed(seed)
    algo, mdp = d3rlpy_learner(name, dataset, steps)
    callback = None
    if curve is not None and every:

        def callback(algo_, epoch, total_step):  # d3rlpy's epoch_callback
            if total_step < steps:
                curve.evaluate(_Greedy(algo_), total_step)

    start = time.perf_counter()
    algo.fit(
        mdp,
        n_steps=steps,
        n_steps_per_epoch=every or steps,
        show_progress=False,
        save_interval=10**9,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
        epoch_callback=callback,
    )
    rate = steps / (time.perf_counter() - start)
    if curve is not None:
        return curve.evaluate(_Greedy(algo), steps), rate
    return evaluate_normalized(_Greedy(algo), env_id, n_episodes=episodes, seed=seed + 100)["normalized_mean"], rate


def run_d3rlpy_iql(dataset: Dataset, steps: int, seed: int, episodes: int, env_id: str) -> tuple[float, float]:
    return run_d3rlpy("iql", dataset, steps, seed, episodes, env_id)


def summarize(csv_path: str, curve_csv: str | None = None) -> str:
    """
    A Markdown table from ``--csv`` rows: mean ± std over seeds per (env, dataset, learner, extra arguments), with
    the commits; with ``curve_csv``, also the mean over seeds of each run's last three evaluations.
    """
    import csv

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    curves: list[dict] = []
    if curve_csv:
        with open(curve_csv) as f:
            curves = list(csv.DictReader(f))
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for r in rows:
        groups.setdefault((r["env"], r["dataset"], learner_label(r)), []).append(r)
    last3 = " last 3 evaluations |" if curves else ""
    lines = [
        f"| env | dataset | learner | normalized score (mean ± std) |{last3} seeds | gradient steps | gradient steps/s | "
        "wall s per run | commit |",
        "|---|---|---|---|" + ("---|" if curves else "") + "---|---|---|---|---|",
    ]
    for (env, kind, learner), rs in groups.items():
        scores = np.array([float(r["normalized_score"]) for r in rs])
        rates = np.array([float(r["gradient_steps_per_s"]) for r in rs])
        walls = np.array([float(r.get("wall_s") or "nan") for r in rs])
        cell = ""
        if curves:
            tails = []
            for r in rs:
                run = sorted(
                    (int(c["gradient_steps"]), float(c["normalized_score"]))
                    for c in curves
                    if (c["env"], c["dataset"], learner_label(c), c["seed"], c["commit"])
                    == (env, kind, learner, r["seed"], r["commit"])
                    and int(c["gradient_steps"]) <= int(r["gradient_steps"])
                )
                if run:
                    tails.append(np.mean([score for _, score in run[-3:]]))
            cell = f" {np.mean(tails):.1f} ± {np.std(tails):.1f} |" if tails else " – |"
        lines.append(
            f"| {env} | {kind} | {learner} | {scores.mean():.1f} ± {scores.std():.1f} |{cell} "
            f"{', '.join(r['seed'] for r in rs)} | "
            f"{', '.join(sorted({r['gradient_steps'] for r in rs}))} | {rates.mean():.1f} | {np.nanmean(walls):.0f} | "
            f"{', '.join(sorted({r['commit'] for r in rs}))} |"
        )
    return "\n".join(lines) + "\n"


def learner_label(row: dict) -> str:
    """The learner of a CSV row, with its extra OfflineFRPO arguments but ``compile_update`` (the same arithmetic)."""
    kwargs = json.loads(row["frpo_kwargs"]) if row.get("frpo_kwargs") else {}
    kwargs.pop("compile_update", None)
    return row["learner"] + (f" {json.dumps(kwargs)}" if kwargs else "")


def plot_curves(curve_csv: str) -> list[str]:
    """
    One PNG per (env, dataset) beside ``curve_csv``: the normalized score against gradient steps for each learner,
    the mean over seeds with a min..max band; learners as :func:`learner_label` names them.
    """
    import csv

    with open(curve_csv) as f:
        rows = list(csv.DictReader(f))
    written = []
    for env_id, kind in sorted({(r["env"], r["dataset"]) for r in rows}):
        curves: dict[str, list[tuple[int, float]]] = {}
        for r in rows:
            if r["env"] == env_id and r["dataset"] == kind:
                curves.setdefault(learner_label(r), []).append((int(r["gradient_steps"]), float(r["normalized_score"])))
        path = os.path.join(os.path.dirname(curve_csv) or ".", f"offline_{env_id}-{kind}.png")
        title = f"{env_id} {kind}: mean over seeds, band = min..max"
        written.append(plot_bands(path, curves, "gradient steps", "D4RL normalized score", title, 7, marker="o", ms=3))
    return written


def provenance_lines(args: argparse.Namespace, datasets: dict) -> list[str]:
    """
    What the table below was measured on, as Markdown that is no heading (the output is included in the docs: a
    ``# `` line there would become a page section): a sentence, then one list item per dataset.
    """
    from sb3_frpo.datasets import normalized_score

    lines = [
        f"Measured on {args.env}: behaviour SAC {args.behaviour_steps} steps; {args.gradient_steps} gradient steps per "
        f"run; seeds {args.seeds}; torch {th.__version__}, {th.get_num_threads()} threads.",
        "",
    ]
    for kind in args.datasets:
        ret = datasets[kind].episode_returns()
        score = float(normalized_score(args.env, ret.mean()))
        lines.append(f"- {kind}: {len(datasets[kind])} transitions, {len(ret)} episodes, data normalized return {score:.1f}")
    return lines


def main() -> None:
    if "--protocol" in sys.argv[1:]:  # the paper's protocol: benchmarks/offline_protocol.py's arguments
        from benchmarks import offline_protocol

        sys.argv.remove("--protocol")
        offline_protocol.main()
    else:
        run_comparison()


def run_comparison() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--protocol", action="store_true", help="run benchmarks/offline_protocol.py (its arguments)")
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--behaviour-steps", type=int, default=20_000)
    parser.add_argument("--dataset-steps", type=int, default=20_000)
    parser.add_argument("--gradient-steps", type=int, default=3_000)
    parser.add_argument("--eval-episodes", type=int, default=5)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--divergences", nargs="+", default=list(DIVERGENCES))
    parser.add_argument("--datasets", nargs="+", default=["medium", "medium-replay"])
    parser.add_argument("--no-d3rlpy", action="store_true")
    parser.add_argument("--data-dir", default=os.path.join("benchmarks", "data"))
    parser.add_argument("--expert", default=None, help="a saved SB3/FRPO model (.zip): adds expert and medium-expert")
    parser.add_argument("--csv", default=None, help="append one row per (dataset, learner, seed) to this CSV")
    parser.add_argument("--table-only", action="store_true", help="print the Markdown table of --csv and exit")
    parser.add_argument(
        "--dataset-dir",
        default=None,
        help="use the datasets of benchmarks/offline_datasets.py ({env}-{kind}.hdf5) instead of building small ones",
    )
    parser.add_argument(
        "--learners",
        nargs="+",
        default=None,
        help="frpo:<divergence>, iql or td3bc (default: every --divergences and d3rlpy's IQL)",
    )
    parser.add_argument("--eval-every", type=int, default=0, help="evaluate every this many gradient steps (--curve-csv)")
    parser.add_argument("--curve-csv", default=None, help="append the evaluations of --eval-every to this CSV")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--frpo-kwargs", default="{}", help="JSON dict of extra OfflineFRPO arguments (ablations)")
    parser.add_argument(
        "--plot-only",
        action="store_true",
        help="draw --curve-csv as one PNG per dataset (offline_<env>-<dataset>.png beside it) and exit",
    )
    args = parser.parse_args()
    if args.plot_only:
        if not args.curve_csv:
            parser.error("--plot-only needs --curve-csv FILE (the evaluations to draw)")
        print("\n".join(plot_curves(args.curve_csv)))
        return
    if args.table_only:
        if not args.csv:
            parser.error("--table-only needs --csv FILE (the rows to summarize)")
        print(summarize(args.csv, args.curve_csv), end="")
        return
    commit = git_commit()
    th.set_num_threads(args.threads)
    needs_expert = [kind for kind in args.datasets if kind in ("expert", "medium-expert")]
    if args.dataset_dir:
        datasets = {kind: load_dataset(os.path.join(args.dataset_dir, f"{args.env}-{kind}.hdf5")) for kind in args.datasets}
    else:
        if needs_expert and not args.expert:
            parser.error(f"--datasets {needs_expert}: expert and medium-expert need --expert MODEL.zip")
        datasets = build_datasets(args.env, args.behaviour_steps, args.dataset_steps, args.data_dir, seed=0)
        if args.expert:
            add_expert(datasets, args.env, args.expert, args.dataset_steps, args.data_dir, seed=0)
    missing = [kind for kind in args.datasets if kind not in datasets]
    if missing:
        parser.error(f"--datasets {missing} not available; built: {sorted(datasets)} (choose among them)")
    print("\n".join(provenance_lines(args, datasets)))
    print("\n| dataset | learner | normalized score (mean ± std over seeds) | gradient steps/s |")
    print("|---|---|---|---|")
    learner_ids = args.learners or [f"frpo:{d}" for d in args.divergences] + ([] if args.no_d3rlpy else ["iql"])
    names = {"iql": "d3rlpy IQL", "td3bc": "d3rlpy TD3+BC"}
    extra = json.loads(args.frpo_kwargs)
    for kind in args.datasets:
        for learner_id in learner_ids:
            name = f"OfflineFRPO {learner_id.split(':', 1)[1]}" if learner_id.startswith("frpo:") else names[learner_id]
            scores, rates = [], []
            for seed in args.seeds:
                start = time.perf_counter()
                kwargs_label = args.frpo_kwargs if learner_id.startswith("frpo:") and extra else ""
                curve = Curve(args, kind, name, seed, commit, kwargs_label) if args.curve_csv else None
                if learner_id.startswith("frpo:"):
                    score, rate = run_frpo(
                        datasets[kind],
                        learner_id.split(":", 1)[1],
                        args.gradient_steps,
                        seed,
                        args.eval_episodes,
                        args.env,
                        curve,
                        args.eval_every,
                        extra,
                    )
                elif learner_id in names:
                    score, rate = run_d3rlpy(
                        learner_id,
                        datasets[kind],
                        args.gradient_steps,
                        seed,
                        args.eval_episodes,
                        args.env,
                        curve,
                        args.eval_every,
                    )
                else:
                    parser.error(f"unknown learner {learner_id!r}; choose frpo:<divergence>, iql or td3bc")
                scores.append(score)
                rates.append(rate)
                if args.csv:
                    append_csv(
                        args.csv,
                        CSV_FIELDS,
                        dict(
                            commit=commit,
                            env=args.env,
                            dataset=kind,
                            learner=name,
                            seed=seed,
                            gradient_steps=args.gradient_steps,
                            normalized_score=round(score, 2),
                            gradient_steps_per_s=round(rate, 1),
                            wall_s=round(time.perf_counter() - start, 1),
                            frpo_kwargs=kwargs_label,
                        ),
                    )
            print(f"| {kind} | {name} | {np.mean(scores):.1f} ± {np.std(scores):.1f} | {np.mean(rates):.1f} |", flush=True)


if __name__ == "__main__":
    main()
