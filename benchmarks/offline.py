"""
OfflineFRPO with each divergence against d3rlpy's IQL (and TD3+BC) on the same Hopper-v5 datasets: the offline
comparison's tables, each a :class:`Comparison` (its runs, budget, evaluations and OfflineFRPO's extra arguments) in
:data:`EXPERIMENTS`, run by name (``python -m benchmarks run offline-100k``). Every learner gets the same data, the
same gradient-step budget, batch 256 and 256x256 networks; d3rlpy's IQL is configured as IQL's paper (expectile 0.7,
β = 3, weight cap 100, reward scaling 1000/return range, cosine actor schedule). Scores are D4RL normalized (D4RL's
hopper references).

Each (dataset, learner, seed) is one process of the resumable runner (benchmarks/runner.py, ``ComparisonRunSpec``:
checkpoints outside the repository at every evaluation, a killed run resumed by the same command, a finished run
skipped). Every evaluation is a row of the table's curves CSV, each finished run a row of its CSV (with its gradient
steps per second, evaluations included). The committed tables ran on the D4RL-strength datasets of
``benchmarks/offline_datasets.py`` in ``benchmarks/data/d4rl`` (:data:`D4RL_DIR`):

    python -m benchmarks run offline-100k offline-100k-pearson --jobs 2
    python -m benchmarks summarize offline-100k     # its table (:func:`summarize`) and curves (:func:`plot_curves`)

``offline-small`` needs no prepared data: :func:`build_datasets` trains a short behaviour SAC (20k steps) and builds
``medium`` and ``medium-replay`` from it (D4RL's recipes, Fu et al., 2020) before the runs (about 15 minutes on two
cores); its rows go to ``runs/offline-small/``, never to the committed results. The paper's protocol (Table 3:
three seeds, an evaluation every 5k gradient steps, each run scored by the mean of its last 10 evaluations) is
benchmarks/offline_protocol.py's (``python -m benchmarks run offline-protocol``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os

import numpy as np
from stable_baselines3 import SAC

from benchmarks._common import mean_sd, plot_bands
from benchmarks.runner import COMPARISON_FIELDS, COMPARISON_RUN_FIELDS, ComparisonRunSpec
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
#: ``offline-small``'s rows and datasets (a user's folder, never the committed results)
SMALL = os.path.join("runs", "offline-small")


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
    #: ``(behaviour_steps, dataset_steps)``: the datasets are built into ``dataset_dir`` first (:meth:`prepare`)
    build: tuple[int, int] | None = None

    def prepare(self) -> str:
        """The folder the runs read ``<env>-<kind>.hdf5`` from: ``dataset_dir``, or the datasets :attr:`build` makes."""
        if self.build is None:
            return self.dataset_dir
        paths = build_datasets(self.env, *self.build, self.dataset_dir, seed=0)
        kinds = {kind for kind, _, _ in self.runs}
        if kinds - set(paths):
            raise SystemExit(f"datasets {sorted(kinds - set(paths))} are not built here; built: {sorted(paths)}")
        return runner_data_dir(self.env, paths, self.dataset_dir)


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
    # no prepared data: a short behaviour SAC's datasets, every divergence and d3rlpy's IQL, rows outside the results
    "offline-small": Comparison(
        tuple((d, x, (0, 1)) for d in ("medium", "medium-replay") for x in (*(f"frpo:{v}" for v in DIVERGENCES), "iql")),
        3_000, eval_episodes=5, csv=os.path.join(SMALL, "offline.csv"), curve_csv=os.path.join(SMALL, "curves.csv"),
        dataset_dir=os.path.join(SMALL, "data"), build=(20_000, 20_000),
    ),
}  # fmt: skip


def write_table(folder: str) -> str:
    """A comparison's folder: ``table.md`` from its ``offline.csv`` and ``curves.csv``; returns the table."""
    table = summarize(os.path.join(folder, "offline.csv"), os.path.join(folder, "curves.csv"))
    with open(os.path.join(folder, "table.md"), "w") as f:
        f.write(table)
    return table


def summarize(csv_path: str, curve_csv: str | None = None) -> str:
    """
    A Markdown table from ``--csv`` rows: mean ± sample std over seeds per (env, dataset, learner, extra arguments), with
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
        f"| env | dataset | learner | normalized score (mean ± sample std) |{last3} seeds | gradient steps | "
        "gradient steps/s | wall s per run | commit |",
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
            cell = f" {mean_sd(tails, 1)} |" if tails else " – |"
        wall = f"{np.nanmean(walls):.0f}" if not np.isnan(walls).all() else "–"  # rows before wall_s was kept
        lines.append(
            f"| {env} | {kind} | {learner} | {mean_sd(scores, 1)} |{cell} "
            f"{', '.join(sorted((r['seed'] for r in rs), key=int))} | "
            f"{', '.join(sorted({r['gradient_steps'] for r in rs}))} | {rates.mean():.1f} | {wall} | "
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
