"""
The offline table with the paper's protocol (Table 3): every learner × dataset × seed as a resumable run
(benchmarks/runner.py's offline runs: checkpoints outside the repository, rows as they come, never duplicated), an
evaluation every 5k gradient steps (10 deterministic episodes, D4RL normalized), a run scored by the **mean of its
last 10 evaluations** (55k-100k of 100k) beside its final one, and the aggregates computed from the CSV with rliable.

Learners: ``frpo:<divergence>`` (OfflineFRPO with its defaults: τ = 1/3 for KL, IQL's β = 3 inside FRPO, 1/15
otherwise), ``frpo:<divergence>+<variant>`` (one of ``VARIANTS``: LayerNorm critics, weight schemes), ``iql`` and
``td3bc`` (d3rlpy's, configured as benchmarks/_common.py says). Datasets: ``<data dir>/<env>-<kind>.hdf5`` built by
benchmarks/offline_datasets.py (D4RL's recipes; the checksums of the data these rows ran on are committed in
docs/results/offline_protocol/datasets.md, its own build), the data dir ``python -m benchmarks run --data-dir``,
``$SB3_FRPO_DATA`` or ``~/.cache/sb3-frpo/data/d4rl``.

    python -m benchmarks run offline-protocol --jobs 2           # reverse KL, KL and d3rlpy's IQL, seeds 1-3
    python -m benchmarks run offline-protocol-layernorm          # a variant (EXPERIMENTS names them all)
    python -m benchmarks run offline-protocol-confirm   # the defaults' rule: its best medium-expert passer on medium
    python -m benchmarks summarize offline-protocol

Rows in ``docs/results/offline_protocol/`` (``learning.csv``, ``diagnostics.csv``); ``summary.md`` and the curves are
written from them, with the reading of the rule that picks OfflineFRPO's defaults among the variants (``RULE_*``,
fixed before the rows came).
"""

from __future__ import annotations

import os
from collections import defaultdict

import numpy as np

from benchmarks._common import mean_sd
from benchmarks.runner import OfflineRunSpec, read_rows

OUT = os.path.join("docs", "results", "offline_protocol")
ENV = "Hopper-v5"
LAST_N = 10
#: OfflineFRPO settings measured beside its defaults, by name.
VARIANTS: dict[str, dict] = {
    # LayerNorm in Q and V (IDQL's IQL, ReBRAC's critic; an argument of the online suite's step)
    "layernorm": {"policy_kwargs": {"critic_layer_norm": True}},
    # a weight scheme that does not put the top C_target of each batch at the cap of 100: AWR's cap of 20 ...
    "cap20": {"max_weight": 20.0},
    # ... and the clip at the upper bound meeting that cap (clip_margin="auto"): C counts the capped samples
    "auto-margin+cap20": {"clip_margin": "auto", "max_weight": 20.0},
}
#: The paper's Table 3 (Hopper-v2; mean ± std over seeds 1-3 of the last-10 means) for the datasets built here.
PAPER_TABLE3 = {
    "medium": {"IQL (KL)": "55.8 ± 4.5", "reverse KL": "57.5 ± 4.5", "Pearson": "54.5 ± 5.0"},
    "medium-expert": {"IQL (KL)": "64.4 ± 34.2", "reverse KL": "102.1 ± 8.7", "Pearson": "107.0 ± 5.8"},
    "medium-replay": {"IQL (KL)": "64.4 ± 7.2", "reverse KL": "87.9 ± 7.4", "Pearson": "55.3 ± 6.4"},
}
D3RLPY_NAMES = {"iql": "d3rlpy IQL", "td3bc": "d3rlpy TD3+BC"}
#: The rule that picks OfflineFRPO's defaults among ``VARIANTS`` (fixed before the rows came; the online study's
#: rule, benchmarks/stability.py's ``pick_default``, on two datasets): a variant replaces the defaults of the
#: divergence it was measured with (reverse KL) when on medium-expert, the dataset of the late fall, the IQM of its
#: seeds' last-10 means is above the defaults' and P(variant > defaults) ≥ 2/3, and on medium, where the defaults do
#: not fall, P(variant > defaults) ≥ 1/2 (``offline-protocol-confirm`` runs it there); of several, the highest IQM
#: on medium-expert.
RULE_DIVERGENCE = "reverse_kl"
STUDY_DATASET, CONFIRM_DATASET = "medium-expert", "medium"
RULE_MIN_P = (2 / 3, 1 / 2)
RULE_SEEDS = 3
RULE_SEEDS_LIST = (1, 2, 3)
BOTH = ("medium", "medium-expert")
#: The protocol's committed lines, by experiment name (``python -m benchmarks run NAME``): ``(dataset, learner,
#: seeds)`` each; ``offline-protocol-confirm`` (benchmarks/registry.py) runs what the rule waits for.
EXPERIMENTS: dict[str, tuple[tuple[str, str, tuple[int, ...]], ...]] = {
    "offline-protocol": tuple((d, x, RULE_SEEDS_LIST) for d in BOTH for x in ("frpo:reverse_kl", "frpo:kl", "iql")),
    "offline-protocol-td3bc": tuple((d, "td3bc", (1,)) for d in BOTH),
    # the variants on the study's dataset (medium-expert); LayerNorm also on medium, where the rule confirmed it
    "offline-protocol-layernorm": tuple((d, "frpo:reverse_kl+layernorm", RULE_SEEDS_LIST) for d in BOTH),
    "offline-protocol-cap20": ((STUDY_DATASET, "frpo:reverse_kl+cap20", RULE_SEEDS_LIST),),
    "offline-protocol-auto-margin+cap20": ((STUDY_DATASET, "frpo:reverse_kl+auto-margin+cap20", RULE_SEEDS_LIST),),
}


def parse_learner(learner: str) -> tuple[str, str, str, dict]:
    """``frpo:<divergence>[+<variant>]``, ``iql`` or ``td3bc`` -> (learner, divergence, variant, kwargs)."""
    if learner in D3RLPY_NAMES:
        return learner, "-", "", {}
    if not learner.startswith("frpo:") or not learner[5:]:
        raise SystemExit(f"unknown learner {learner!r}; choose frpo:<divergence>[+<variant>], iql or td3bc")
    divergence, _, variant = learner[5:].partition("+")
    if variant and variant not in VARIANTS:
        raise SystemExit(f"unknown OfflineFRPO variant {variant!r}; choose among {sorted(VARIANTS)}")
    # Plain critics unless the variant says otherwise: the rows measured before OfflineFRPO's reverse-KL default became
    # LayerNorm critics measure, run again, what they measured.
    return "frpo", divergence, variant, {"policy_kwargs": {"critic_layer_norm": False}, **VARIANTS.get(variant, {})}


def protocol_specs(
    env_id: str, datasets: list[str], learners: list[str], seeds: list[int], gradient_steps: int = 100_000
) -> list[OfflineRunSpec]:
    """The runs: each dataset, learner and seed, evaluated every 5k gradient steps (10 episodes)."""
    specs = []
    for kind in datasets:
        for learner in learners:
            name, divergence, variant, kwargs = parse_learner(learner)
            specs += [
                OfflineRunSpec(
                    learner=name,
                    env=env_id,
                    dataset=kind,
                    seed=seed,
                    gradient_steps=gradient_steps,
                    eval_freq=5_000,
                    eval_episodes=10,
                    checkpoint_freq=10_000,
                    divergence=divergence,
                    variant=variant,
                    kwargs=kwargs,
                )
                for seed in seeds
            ]
    return specs


# --- the aggregates ------------------------------------------------------------------------------------------------


def learner_label(row: dict) -> str:
    if row["learner"] in D3RLPY_NAMES:
        return D3RLPY_NAMES[row["learner"]]
    return f"OfflineFRPO {row['divergence']}" + (f" +{row['variant']}" if row.get("variant") else "")


def run_scores(rows: list[dict], budget: int, last_n: int = LAST_N) -> dict[str, dict[str, dict[int, tuple[float, float]]]]:
    """
    ``learner -> "env dataset" -> seed -> (mean of the last ``last_n`` evaluations, the final one)`` for the runs
    whose final evaluation (at ``budget``) is in.
    """
    curves: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        curves[learner_label(r)][f"{r['env']} {r['dataset']}"][int(r["seed"])].append(
            (int(r["gradient_steps"]), float(r["normalized_score"]))
        )
    scores: dict = defaultdict(lambda: defaultdict(dict))
    for learner, tasks in curves.items():
        for task, seeds in tasks.items():
            for seed, points in seeds.items():
                points.sort()
                if points[-1][0] >= budget and len(points) >= last_n:
                    scores[learner][task][seed] = (float(np.mean([v for _, v in points[-last_n:]])), points[-1][1])
    return scores


def score_matrices(scores: dict, tasks: list[str], min_seeds: int = 2) -> dict[str, np.ndarray]:
    """``learner -> (seeds, tasks)`` of last-10 means / 100 (rliable's layout), for learners finished on every task
    with the same seeds, ``min_seeds`` or more (one seed, the context's, has no interval to give)."""
    out = {}
    for learner, per_task in scores.items():
        seed_sets = {tuple(sorted(per_task.get(t, {}))) for t in tasks}
        if len(seed_sets) != 1 or len(next(iter(seed_sets))) < min_seeds:
            continue
        seeds = next(iter(seed_sets))
        out[learner] = np.array([[per_task[t][s][0] / 100.0 for t in tasks] for s in seeds])
    return out


def read_defaults_rule(
    rows: list[dict], env_id: str = "Hopper-v5", budget: int = 100_000, reps: int = 2000
) -> tuple[str | None, dict[str, str], str | None]:
    """
    The defaults' rule (``RULE_*``) on the rows: ``(default, reading, awaiting)`` of ``stability.pick_default``, the
    variants named as in ``VARIANTS`` (``"base"``: OfflineFRPO's defaults), each compared on the runs of a dataset
    whose ``RULE_SEEDS`` seeds have all finished.
    """
    from benchmarks._suite import aggregates
    from benchmarks.stability import pick_default

    base = f"OfflineFRPO {RULE_DIVERGENCE}"
    names = {base: "base", **{f"{base} +{v}": v for v in VARIANTS}}
    scores = run_scores(rows, budget)
    iqm: dict[str, float] = {}
    p: dict[str, dict[str, float]] = {STUDY_DATASET: {}, CONFIRM_DATASET: {}}
    for kind in (STUDY_DATASET, CONFIRM_DATASET):
        task = f"{env_id} {kind}"
        finished = {k: {task: v[task]} for k, v in scores.items() if k in names and len(v.get(task, {})) == RULE_SEEDS}
        matrices = score_matrices(finished, [task])
        if base not in matrices:
            continue
        points, _, improvement = aggregates(matrices, reps=reps, baseline=base)
        if kind == STUDY_DATASET:
            iqm = {names[k]: v[0] for k, v in points.items()}
        for pair, (value, _) in improvement.items():
            p[kind][names[pair.split(" > ")[0]]] = value
    return pick_default(
        iqm, p[STUDY_DATASET], p[CONFIRM_DATASET], ["base", *VARIANTS], (STUDY_DATASET, CONFIRM_DATASET), RULE_MIN_P
    )


def confirmation_specs(rows: list[dict], env_id: str = ENV) -> list[OfflineRunSpec]:
    """
    What the defaults' rule waits for on its confirming dataset, read from ``rows`` (the experiment
    ``offline-protocol-confirm``): the defaults and the variant awaited there; none once the rule has decided.
    """
    _, _, awaiting = read_defaults_rule(rows, env_id, reps=200)  # point estimates: few resamples suffice
    if awaiting is None:
        return []
    learners = [f"frpo:{RULE_DIVERGENCE}", f"frpo:{RULE_DIVERGENCE}+{awaiting}"]
    return protocol_specs(env_id, [CONFIRM_DATASET], learners, list(RULE_SEEDS_LIST))


def rule_lines(rows: list[dict], env_id: str, budget: int, reps: int) -> list[str]:
    """The summary's section on the defaults' rule: its statement, its reading and each variant's."""
    default, reading, awaiting = read_defaults_rule(rows, env_id, budget, reps)
    verdict = {None: "**Not decided yet**", "base": "**Its reading: the defaults stay** (no variant passes)"}.get(
        default, f"**Its reading: `{default}`**"
    )
    return [
        "",
        f"OfflineFRPO's defaults (the rule, fixed before the rows; benchmarks/offline_protocol.py): a variant replaces "
        f"the {RULE_DIVERGENCE} defaults when on {STUDY_DATASET} its IQM is above the defaults' and P(variant > "
        f"defaults) ≥ 2/3, and on {CONFIRM_DATASET} P(variant > defaults) ≥ 1/2; of several, the one with the highest "
        f"{STUDY_DATASET} IQM ({RULE_SEEDS} seeds each; the IQM of 3 seeds is their mean). {verdict}"
        + (
            f"; it waits for `{awaiting}` on {CONFIRM_DATASET} (`python -m benchmarks run offline-protocol-confirm`)."
            if awaiting
            else "."
        )
        + " The rows without a variant ran with plain critics (`critic_layer_norm=False`, pinned by the protocol's"
        " learner specs), whatever OfflineFRPO's default.",
        "",
        "| variant | the rule |",
        "|---|---|",
        *(f"| {v} | {r} |" for v, r in reading.items()),
    ]


def write_summary(csv_path: str, out: str, budget: int = 100_000, reps: int = 2000, baseline: str = "d3rlpy IQL") -> str:
    """``summary.md`` and the curves in ``out``, from the CSV alone; returns the Markdown."""
    from benchmarks._suite import aggregate_lines

    rows = read_rows(csv_path)
    scores = run_scores(rows, budget)
    tasks = sorted({t for per_task in scores.values() for t in per_task})
    lines = [
        f"Each run is scored by the mean of its last {LAST_N} evaluations (every 5k gradient steps, 10 deterministic "
        f"episodes; {budget - (LAST_N - 1) * 5_000}-{budget} of {budget}), beside its final evaluation; scores are "
        "D4RL normalized (D4RL's hopper references). Table 3's form: mean ± std over seeds of the last-10 means "
        "(here the sample std).",
        "",
        "| dataset | learner | seeds | last-10 mean (mean ± sample std) | per seed | final evaluation (mean ± sample std) "
        "| paper (Table 3) |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        kind = task.split(" ", 1)[1]
        for learner in sorted(scores):
            per_seed = scores[learner].get(task, {})
            if not per_seed:
                continue
            last = np.array([v[0] for v in per_seed.values()])
            final = np.array([v[1] for v in per_seed.values()])
            paper = PAPER_TABLE3.get(kind, {})
            ref = ""
            if learner == "d3rlpy IQL" or learner == "OfflineFRPO kl":
                ref = paper.get("IQL (KL)", "")
            elif learner == "OfflineFRPO reverse_kl":
                ref = paper.get("reverse KL", "")
            elif learner == "OfflineFRPO pearson":
                ref = paper.get("Pearson", "")
            each = ", ".join(f"{s}: {v[0]:.1f}" for s, v in sorted(per_seed.items()))
            lines.append(
                f"| {task} | {learner} | {len(per_seed)} | **{mean_sd(last, 1)}** | {each} | "
                f"{mean_sd(final, 1)} | {ref or '–'} |"
            )
    matrices = score_matrices(scores, tasks)
    if matrices and tasks:
        lines += [
            "",
            f"Over {', '.join(tasks)} (rliable, stratified bootstrap over seeds, 95%, {reps} resamples; normalized "
            "score / 100; learners with 2+ seeds on every dataset):",
            "",
            *aggregate_lines(matrices, reps, baseline, "seeds"),
        ]
    else:
        lines += ["", "No learner has finished 2+ seeds on every dataset yet: no aggregate."]
    # per dataset, every learner with two or more finished seeds there (the variants too): its interval and P(X > IQL)
    # on that dataset alone
    for task in tasks:
        single = score_matrices(scores, [task])
        if not single:
            continue
        lines += ["", f"{task} alone (rliable, the seeds of this dataset, 95%, {reps} resamples; learners with 2+ seeds):", ""]
        lines += aggregate_lines(single, reps, baseline, "seeds")
    envs = sorted({r["env"] for r in rows})
    if len(envs) == 1:
        lines += rule_lines(rows, envs[0], budget, reps)
    plot_curves(rows, out)
    text = "\n".join(lines) + "\n"
    with open(os.path.join(out, "summary.md"), "w") as f:
        f.write(text)
    return text


def plot_curves(rows: list[dict], out: str) -> None:
    """One PNG per dataset: each learner's normalized score against gradient steps, mean and min..max over seeds."""
    from benchmarks._common import plot_bands

    for env_id, kind in sorted({(r["env"], r["dataset"]) for r in rows}):
        curves: dict[str, list[tuple[int, float]]] = defaultdict(list)
        for r in rows:
            if r["env"] == env_id and r["dataset"] == kind:
                curves[learner_label(r)].append((int(r["gradient_steps"]), float(r["normalized_score"])))
        title = f"{env_id} {kind}: mean over seeds, band = min..max"
        path = os.path.join(out, f"curves_{env_id}-{kind}.png")
        plot_bands(path, curves, "gradient steps", "D4RL normalized score", title, legend_size=7, marker="o", ms=2)
