"""
The answer box at the top of the Results page, written from the committed CSVs alone, by the functions
that write the summaries it points to (the same scores, the same intervals):

- which setting to use online and offline;
- against SAC at 100k steps (the MuJoCo suite, rliable over 5 seeds × 3 envs);
- against SAC at 1M steps (the paper-budget runs; pending until they are in);
- Table 2 on AWR's recipe: Pearson against AWR per env, the other divergences, the weights' controls;
- offline against d3rlpy's IQL (Table 3's protocol).

    python -m benchmarks.answer            # writes docs/results/answer/answer.md
    python -m benchmarks.summaries         # writes it with every other summary (and --check compares it)
"""

from __future__ import annotations

import os

import numpy as np

from benchmarks._common import mean_sd

HERE = os.path.dirname(os.path.abspath(__file__))

RESULTS = os.path.join(os.path.dirname(HERE), "docs", "results")
#: where each line links to (the Results pages' section anchors)
LINKS = {
    "suite": "results_online.md#frpo-against-sac-the-mujoco-100k-suite",
    "table2": "results_online.md#the-paper-s-budget-hopper-v5-at-1m-steps-table-2-s-protocol",
    "offline": "results_offline.md#offline-with-the-paper-s-protocol-table-3-s-form-three-seeds",
    "modes": "results_online.md#which-mode-when",
    "campaign": "results_online.md#table-2-on-awr-s-recipe-with-awr-beside-each-cell-and-the-controls",
}
#: the weights' controls by a short name in the box (the campaign's table has their full labels)
CONTROL_NAMES = {
    "awr-recipe+uniform-weights": "w ≡ 1",
    "awr-recipe+state-weights": "w of b(s)",
    "awr-recipe+within-state-weights": "w of A − b(s)",
    "awr-recipe+shuffled-weights": "shuffled w",
}


def _ci(point: float, interval: tuple[float, float]) -> str:
    return f"{point:.3f} ({interval[0]:.3f}–{interval[1]:.3f})"


def suite_line(folder: str, reps: int = 2000) -> str:
    """FRPO against SAC at 100k: the suite's normalized IQM of each, P(FRPO > SAC) (``_suite``'s aggregates)."""
    from benchmarks._suite import SUITES, aggregates, score_matrices, summary_inputs

    _, random_returns, envs, scores = summary_inputs(
        os.path.join(folder, "learning.csv"), os.path.join(folder, "random.csv"), SUITES["mujoco-100k"]["steps"]
    )
    matrices = score_matrices(scores, random_returns, envs)
    frpo = [k for k in matrices if k.startswith("FRPO")]
    if "SAC" not in matrices or not frpo:
        return f"**Against SAC at 100k steps**: pending (the suite's runs are not all in). [→]({LINKS['suite']})"
    points, intervals, improvement = aggregates(matrices, reps=reps)  # as the suite's summary.md: the same draws
    ours, sac = frpo[0], "SAC"
    p, p_ci = improvement[f"{ours} > {sac}"]
    verdict = "behind" if points[ours][0] < points[sac][0] else "ahead of"
    runs = matrices[ours].shape[0]
    return (
        f"**Against SAC at 100k steps** ({runs} seeds × {len(envs)} envs, normalized by the zoo's SAC at 1M): "
        f"{verdict} SAC, IQM {_ci(points[ours][0], intervals[ours][0])} against "
        f"{_ci(points[sac][0], intervals[sac][0])}, P(FRPO > SAC) {_ci(p, p_ci)}. [→]({LINKS['suite']})"
    )


def _scores(folder: str, budget: int = 1_000_000) -> tuple[dict, dict]:
    from benchmarks.paper_table_report import runs_of, scores_of
    from benchmarks.runner import read_rows

    runs = runs_of(read_rows(os.path.join(folder, "learning.csv")))
    return runs, {key: scores_of(seeds, budget) for key, seeds in runs.items()}


def sac_1m_line(folder: str) -> str:
    """The per-state step against SAC at 1M, per env where both have runs (paper_table's rows)."""
    from benchmarks.paper_table_report import PER_STATE_LABEL, learner_label

    runs, scores = _scores(folder)
    sac = learner_label("sac", "", "")
    parts = []
    for env in sorted({env for env, label in runs if label == PER_STATE_LABEL}):
        ours, theirs = list(scores.get((env, PER_STATE_LABEL), {}).values()), list(scores.get((env, sac), {}).values())
        if not ours or not theirs:
            parts.append(f"{env}: pending" + (f", per-state {mean_sd(ours, show_n=True)}" if ours else ""))
            continue
        verdict = "ahead of" if np.mean(ours) > np.mean(theirs) else "behind"
        parts.append(f"{env}: {mean_sd(ours)} ({len(ours)} seeds), {verdict} SAC's {mean_sd(theirs)}")
    return f"**Against SAC at 1M steps** (the per-state step): {'; '.join(parts) or 'pending'}. [→]({LINKS['table2']})"


#: The seeds of every Table 2 cell when done; the box names a count only where it differs.
TABLE2_SEEDS = 3


def _seeds_said(seeds: list[int]) -> str:
    """What the box says of a difference's seeds: nothing at the campaign's count, the seed where it is one."""
    if len(seeds) == TABLE2_SEEDS:
        return ""
    return f" (seed {seeds[0]})" if len(seeds) == 1 else f" (n = {len(seeds)})"


def table2_line(folder: str) -> str:
    """
    Table 2 on AWR's recipe: per env the Pearson recipe minus AWR itself paired by seed, its mean and 95% interval
    (one seed's difference where only one pairs, the scores where none does; the campaign's table has every score
    and p-value), the other divergences on Hopper-v5 and the weights' controls against the recipe on their seeds
    (the paper mode on SB3's off-policy defaults is the Summary's). A difference over the campaign's three seeds
    names no count, any other names its n (or its one seed).
    """
    from benchmarks.paper_table_report import (
        AWR_RUN,
        CAMPAIGN_COLUMNS,
        CAMPAIGN_ENVS,
        PEARSON_RUN,
        control_runs,
        one_seed,
        paired,
        pearson_and_awr,
        scored_runs,
    )
    from benchmarks.runner import read_rows

    scored = scored_runs(read_rows(os.path.join(folder, "learning.csv")), 1_000_000)
    envs, ahead, tested = [], 0, 0
    for env in CAMPAIGN_ENVS:
        ours, awr = pearson_and_awr(scored, env)
        if not ours and not awr:
            continue
        test, one = paired(ours, awr), one_seed(ours, awr)
        if one is not None:  # one seed in both: its difference, as a divergence's of one seed
            envs.append(f"{env.split('-')[0]} {one[1]:+.0f}{_seeds_said([one[0]])}")
            continue
        if test is None:  # the scores, where no seed is in both
            scores = (mean_sd(runs.values(), show_n=True) or "–" for runs in (ours, awr))
            envs.append(f"{env.split('-')[0]} {' vs '.join(scores)}")
            continue
        seeds, mean, (low, high), _ = test
        envs.append(f"{env.split('-')[0]} {mean:+.0f} [{low:+.0f}, {high:+.0f}]{_seeds_said(seeds)}")
        tested, ahead = tested + 1, ahead + (mean > 0)
    recipe = scored.get(("Hopper-v5", *PEARSON_RUN), {})
    divergences = []  # each against the recipe on its seeds, as the controls are
    for label, divergence, variant in CAMPAIGN_COLUMNS:
        runs = scored.get(("Hopper-v5", divergence, variant), {})
        if (divergence, variant) in (AWR_RUN, PEARSON_RUN):
            continue
        test, one = paired(runs, recipe), one_seed(runs, recipe)
        if test is not None:
            seeds, mean, (low, high), _ = test
            divergences.append(f"{label} {mean:+.0f} [{low:+.0f}, {high:+.0f}]{_seeds_said(seeds)}")
        elif one is not None:
            divergences.append(f"{label} {one[1]:+.0f}{_seeds_said([one[0]])}")
    controls = []
    for label, variant, _, test in control_runs(scored)[1]:
        if test is None or variant == "awr-recipe+fast-path":
            continue
        seeds, mean, (low, high), _ = test
        if len(seeds) >= TABLE2_SEEDS:  # the box: a control once it has its seeds
            name = CONTROL_NAMES.get(variant, label.split(" (")[0])
            controls.append(f"{name} {mean:+.0f} [{low:+.0f}, {high:+.0f}]{_seeds_said(seeds)}")
    parts = [
        "; ".join(envs) or "pending",
        f"Pearson ahead on {ahead} of {tested}" if tested else "",
        f"the other divergences on Hopper minus the recipe: {'; '.join(divergences)}" if divergences else "",
        f"Hopper controls minus the recipe: {'; '.join(controls)}" if controls else "",
    ]
    head = f"**Table 2** (AWR's recipe, 1M steps, n = {TABLE2_SEEDS} unless named; Pearson − AWR, paired by seed): "
    return head + f"{'; '.join(p for p in parts if p)}. [→]({LINKS['campaign']})"


def offline_line(folder: str, reps: int = 2000) -> str:
    """OfflineFRPO's default (reverse KL with LayerNorm) against d3rlpy's IQL per dataset (offline_protocol's rows)."""
    from benchmarks._suite import aggregates
    from benchmarks.offline_protocol import run_scores, score_matrices
    from benchmarks.runner import read_rows

    scores = run_scores(read_rows(os.path.join(folder, "learning.csv")), 100_000)
    tasks = sorted({t for per_task in scores.values() for t in per_task})
    ours, iql = "OfflineFRPO reverse_kl +layernorm", "d3rlpy IQL"
    parts = []
    for task in tasks:
        matrices = score_matrices(scores, [task])
        if ours not in matrices or iql not in matrices:
            continue
        points, intervals, improvement = aggregates(matrices, reps=reps, baseline=iql)  # as summary.md's per dataset
        p, _ = improvement[f"{ours} > {iql}"]
        verdict = "ahead of" if points[ours][0] > points[iql][0] else "behind"
        parts.append(
            f"{task.split(' ', 1)[1]}: IQM {_ci(points[ours][0], intervals[ours][0])}, {verdict} IQL's "
            f"{_ci(points[iql][0], intervals[iql][0])}, P(> IQL) {p:.2f}"
        )
    return (
        f"**Offline** (Hopper-v5 data built here, 100k steps, 3 seeds, D4RL score / 100): "
        f"{'; '.join(parts) or 'pending'}. [→]({LINKS['offline']})"
    )


def answer(results: str = RESULTS) -> str:
    """The box's Markdown (a MyST admonition)."""
    lines = [
        '**Use** `FRPO("MlpPolicy", env)` online; '
        '`FRPO("MlpPolicy", env, divergence="pearson", **AWR_RECIPE)` for the paper\'s Algorithm 1 on AWR\'s recipe; '
        f"`OfflineFRPO` offline. [→]({LINKS['modes']})",
        suite_line(os.path.join(results, "suite")),
        sac_1m_line(os.path.join(results, "paper_table")),
        table2_line(os.path.join(results, "paper_table")),
        offline_line(os.path.join(results, "offline_protocol")),
    ]
    body = "\n".join(f"- {line}" for line in lines)
    return f":::{{admonition}} The answer, from the committed rows\n:class: answer\n\n{body}\n:::\n"


def write_answer(folder: str) -> str:
    """``answer.md`` in ``folder`` (``docs/results/answer``), read from its sibling folders; returns the Markdown."""
    text = answer(os.path.dirname(os.path.abspath(folder)))
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, "answer.md"), "w") as f:
        f.write(text)
    return text


if __name__ == "__main__":
    print(write_answer(os.path.join(RESULTS, "answer")))
