"""
OfflineFRPO with each divergence against d3rlpy's IQL on the same locally built Hopper-v5 datasets, in one run.

Datasets follow D4RL's recipes (Fu et al., 2020): a behaviour SAC agent is trained for ``--behaviour-steps``;
``medium-replay`` is its whole replay buffer, ``medium`` is ``--dataset-steps`` transitions of that agent acting
stochastically; with ``--expert MODEL.zip`` (for instance a model saved by ``benchmarks/learning.py --save-dir``),
``expert`` is ``--dataset-steps`` transitions of that model acting stochastically and ``medium-expert`` is medium
followed by expert. Every learner gets
the same data, the same gradient-step budget, batch 256 and 256x256 networks; d3rlpy's IQL is configured as IQL's
paper (expectile 0.7, β = 3, weight cap 100, reward scaling 1000/return range, cosine actor schedule). Prints D4RL
normalized scores (D4RL's hopper references) and gradient steps per second (evaluations included).

Each (dataset, learner, seed) is one process of the resumable runner (benchmarks/runner.py, ``ComparisonRunSpec``:
``--jobs`` at a time, checkpoints outside the repository at every evaluation, a killed run resumed by the same
command, a finished run, its row in ``--csv`` or its last evaluation in ``--curve-csv``, skipped). Every evaluation is
a row of ``--curve-csv`` (default ``offline_curves.csv`` in ``--data-dir``), each finished run a row of ``--csv``:
the columns of the committed files, whose rows before issue #46 were written by this script's own loop (the
evaluation env seeded with the run's seed + 100; now reseeded from the run's seed and the step).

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
import dataclasses
import hashlib
import json
import os
import sys

import numpy as np
import torch as th
from stable_baselines3 import SAC

from benchmarks._common import plot_bands
from benchmarks.runner import COMPARISON, COMPARISON_FIELDS, COMPARISON_RUN_FIELDS, ComparisonRunSpec, read_rows, run_all
from sb3_frpo.datasets import collect, load_dataset, load_policy, medium_expert, medium_replay, save_hdf5

DIVERGENCES = ("kl", "reverse_kl", "pearson", "neyman", "hellinger")
#: the columns of ``--csv`` (a row per finished run) and ``--curve-csv`` (a row per evaluation): the runner's
#: ComparisonRunSpec writes them
CSV_FIELDS = COMPARISON_RUN_FIELDS
CURVE_FIELDS = COMPARISON_FIELDS
D3RLPY_NAMES = {"iql": "d3rlpy IQL", "td3bc": "d3rlpy TD3+BC"}
RESULTS = os.path.join("docs", "results")
#: where benchmarks/offline_datasets.py writes the D4RL-strength datasets that the committed tables ran on
D4RL_DIR = os.path.join("benchmarks", "data", "d4rl")
COMPILED = json.dumps({"compile_update": True})


def build_datasets(env_id: str, behaviour_steps: int, dataset_steps: int, out_dir: str, seed: int) -> dict[str, str]:
    """``medium`` and ``medium-replay`` of a short behaviour SAC run, built once into ``out_dir``: their files."""
    paths = {
        kind: os.path.join(out_dir, f"{env_id}-{kind}-{behaviour_steps}-{dataset_steps}.hdf5")
        for kind in ("medium", "medium-replay")
    }
    if all(os.path.exists(p) for p in paths.values()):
        return paths
    os.makedirs(out_dir, exist_ok=True)
    agent = SAC(
        "MlpPolicy", env_id, learning_starts=min(10_000, behaviour_steps // 10), buffer_size=behaviour_steps, seed=seed
    )
    agent.learn(behaviour_steps)
    save_hdf5(collect(env_id, agent, dataset_steps, deterministic=False, seed=seed, kind="medium"), paths["medium"])
    save_hdf5(medium_replay(agent, env_id), paths["medium-replay"])
    return paths


def add_expert(paths: dict[str, str], env_id: str, expert_path: str, dataset_steps: int, out_dir: str, seed: int) -> None:
    """``expert`` from a saved model (its class read from the file name: sac-..., td3-..., else frpo) and
    ``medium-expert`` (medium followed by expert), built once into ``out_dir``: their files added to ``paths``."""
    name = os.path.basename(expert_path).removesuffix(".zip")
    path = os.path.join(out_dir, f"{env_id}-expert-{name}-{dataset_steps}.hdf5")
    if os.path.exists(path):
        expert = load_dataset(path)
    else:
        algo = name.split("-")[0] if name.split("-")[0] in ("sac", "td3") else "frpo"
        expert = collect(env_id, load_policy(expert_path, algo), dataset_steps, deterministic=False, seed=seed, kind="expert")
        save_hdf5(expert, path)
    mixed = os.path.join(out_dir, f"{env_id}-medium-expert-{name}-{os.path.basename(paths['medium'])}")
    if not os.path.exists(mixed):
        save_hdf5(medium_expert(load_dataset(paths["medium"]), expert), mixed)
    paths["expert"], paths["medium-expert"] = path, mixed


def runner_data_dir(env_id: str, paths: dict[str, str], out_dir: str) -> str:
    """A folder of ``<env>-<kind>.hdf5`` links to ``paths`` (the names the runner reads), one per set of files."""
    digest = hashlib.sha256(json.dumps(paths, sort_keys=True).encode()).hexdigest()[:10]
    folder = os.path.join(out_dir, f"runs-{env_id}-{digest}")
    os.makedirs(folder, exist_ok=True)
    for kind, path in paths.items():
        link = os.path.join(folder, f"{env_id}-{kind}.hdf5")
        if not os.path.lexists(link):
            os.symlink(os.path.abspath(path), link)
    return folder


@dataclasses.dataclass(frozen=True)
class Comparison:
    """
    A table of the comparison as data: its runs ``(dataset, learner, seeds)`` (learners ``frpo:<divergence>``,
    ``iql``, ``td3bc``), the budget and evaluations, OfflineFRPO's extra arguments (their JSON, as the rows keep
    them), where the datasets lie and where the rows go.
    """

    runs: tuple[tuple[str, str, tuple[int, ...]], ...]
    gradient_steps: int
    eval_every: int = 0  # 0: the final evaluation alone
    eval_episodes: int = 10
    frpo_kwargs: str = "{}"
    env: str = "Hopper-v5"
    csv: str = ""  # a row per finished run ("": none)
    curve_csv: str = ""  # a row per evaluation
    dataset_dir: str = D4RL_DIR


def comparison_specs(line: Comparison) -> list[ComparisonRunSpec]:
    """The runs of ``line``, dataset by dataset, learner by learner, seed by seed."""
    extra = json.loads(line.frpo_kwargs)
    every = line.eval_every or line.gradient_steps  # 0: the final evaluation alone
    specs = []
    for kind, learner, seeds in line.runs:
        if learner.startswith("frpo:") and learner[5:]:
            divergence = learner[5:]
            setting = dict(learner="frpo", divergence=divergence, kwargs=extra, label=f"OfflineFRPO {divergence}")
            setting["frpo_kwargs"] = line.frpo_kwargs if extra else ""
        elif learner in D3RLPY_NAMES:
            setting = dict(learner=learner, label=D3RLPY_NAMES[learner])
        else:
            raise SystemExit(f"unknown learner {learner!r}; choose frpo:<divergence>, iql or td3bc")
        for seed in seeds:
            specs.append(
                ComparisonRunSpec(
                    env=line.env,
                    dataset=kind,
                    seed=seed,
                    gradient_steps=line.gradient_steps,
                    eval_freq=every,
                    eval_episodes=line.eval_episodes,
                    checkpoint_freq=every,
                    run_csv=line.csv,
                    **setting,
                )
            )
    return specs


def _d4rl(folder: str, runs: tuple, gradient_steps: int, frpo_kwargs: str = COMPILED) -> Comparison:
    """A table of the D4RL-strength datasets (benchmarks/offline_datasets.py), evaluated every 10k gradient steps."""
    csv, curves = (os.path.join(RESULTS, f"{folder}.csv"), os.path.join(RESULTS, f"{folder}_curves.csv"))
    if folder != "offline_d4rl":
        csv, curves = os.path.join(RESULTS, folder, "offline.csv"), os.path.join(RESULTS, folder, "curves.csv")
    return Comparison(runs, gradient_steps, 10_000, 10, frpo_kwargs, csv=csv, curve_csv=curves)


BOTH = ("medium", "medium-expert")
#: The committed tables of docs/results_offline.md, by experiment name (``python -m benchmarks run NAME``).
D4RL_SEED0 = tuple((d, x, (0,)) for d in BOTH for x in ("iql", "frpo:reverse_kl"))
HELLINGER = (("medium-expert", "frpo:hellinger", (0,)),)
KL = (("medium-expert", "frpo:kl", (0,)),)
AUTO_MARGIN = json.dumps({"compile_update": True, "clip_margin": "auto"})
KL_TAU = json.dumps({"compile_update": True, "temperature": 1 / 15})
EXPERIMENTS: dict[str, Comparison] = {
    "offline-d4rl": _d4rl("offline_d4rl", (*D4RL_SEED0, ("medium", "frpo:reverse_kl", (1,))), 40_000),
    "offline-100k": _d4rl("offline_100k", tuple((d, x, (0, 1)) for d in BOTH for x in ("frpo:reverse_kl", "iql")), 100_000),
    "offline-100k-pearson": _d4rl("offline_100k", tuple((d, "frpo:pearson", (0,)) for d in BOTH), 100_000),
    "offline-100k-hellinger": _d4rl("offline_100k", HELLINGER, 100_000),
    "offline-100k-hellinger-auto": _d4rl("offline_100k", HELLINGER, 100_000, AUTO_MARGIN),
    "offline-kl-temperature": _d4rl("offline_kl_temperature", KL, 50_000),
    "offline-kl-temperature-1-15": _d4rl("offline_kl_temperature", KL, 50_000, KL_TAU),
}  # fmt: skip


def run_table(specs: list[ComparisonRunSpec], curve_csv: str) -> list[str]:
    """The command's Markdown table: each (dataset, learner)'s final scores over seeds and gradient steps per second
    (evaluations included), from the runs' rows."""
    final: dict[tuple, dict] = {}
    for row in read_rows(curve_csv):
        final[(*COMPARISON.key_of(row), row["gradient_steps"])] = row
    groups: dict[tuple[str, str], list[tuple[float, float]]] = {}
    for spec in specs:
        row = final.get((*spec.key, str(spec.gradient_steps)))
        if row is not None:
            rate = spec.gradient_steps / max(float(row["wall_s"]), 1e-9)
            groups.setdefault((spec.dataset, spec.label), []).append((float(row["normalized_score"]), rate))
    lines = ["| dataset | learner | normalized score (mean ± std over seeds) | gradient steps/s |", "|---|---|---|---|"]
    for (kind, label), runs in groups.items():
        scores, rates = np.array(runs).T
        lines.append(f"| {kind} | {label} | {scores.mean():.1f} ± {scores.std():.1f} | {rates.mean():.1f} |")
    return lines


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
    parser.add_argument("--csv", default=None, help="append one row per finished (dataset, learner, seed) to this CSV")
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
    parser.add_argument(
        "--curve-csv",
        default=None,
        help="append every evaluation to this CSV (default: offline_curves.csv in --data-dir)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time, one process each")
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
    th.set_num_threads(args.threads)
    needs_expert = [kind for kind in args.datasets if kind in ("expert", "medium-expert")]
    if args.dataset_dir:
        paths = {kind: os.path.join(args.dataset_dir, f"{args.env}-{kind}.hdf5") for kind in args.datasets}
        data_dir = args.dataset_dir
    else:
        if needs_expert and not args.expert:
            parser.error(f"--datasets {needs_expert}: expert and medium-expert need --expert MODEL.zip")
        paths = build_datasets(args.env, args.behaviour_steps, args.dataset_steps, args.data_dir, seed=0)
        if args.expert:
            add_expert(paths, args.env, args.expert, args.dataset_steps, args.data_dir, seed=0)
        data_dir = runner_data_dir(args.env, paths, args.data_dir)
    missing = [kind for kind in args.datasets if not os.path.exists(paths.get(kind, ""))]
    if missing:
        parser.error(f"--datasets {missing} not available; built: {sorted(paths)} (choose among them)")
    learners = args.learners or [f"frpo:{d}" for d in args.divergences] + ([] if args.no_d3rlpy else ["iql"])
    runs = tuple((kind, learner, tuple(args.seeds)) for kind in args.datasets for learner in learners)
    line = Comparison(
        runs, args.gradient_steps, args.eval_every, args.eval_episodes, args.frpo_kwargs, args.env, args.csv or ""
    )
    try:
        specs = comparison_specs(line)
    except ValueError as error:  # a schedule the runner refuses, named with its values
        parser.error(f"--gradient-steps {args.gradient_steps} and --eval-every {args.eval_every}: {error}")
    curve_csv = args.curve_csv or os.path.join(args.data_dir, "offline_curves.csv")
    for path in (curve_csv, args.csv):
        if path:
            os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    codes = run_all(specs, curve_csv, curve_csv, jobs=args.jobs, threads=args.threads, data_dir=data_dir)
    print("\n".join(provenance_lines(args, {kind: load_dataset(paths[kind]) for kind in args.datasets})))
    print("\n" + "\n".join(run_table(specs, curve_csv)), flush=True)
    if any(codes.values()):
        raise SystemExit(f"runs failed: {codes}")


if __name__ == "__main__":
    main()
