"""
The answer box at the top of the Results page, written from the committed CSVs alone, by the functions
that write the summaries it points to (the same scores, the same intervals):

- which setting to use online and offline;
- against SAC at 100k steps (the MuJoCo suite, rliable over 5 seeds × 3 envs);
- against SAC at 1M steps (the paper-budget runs; pending until they are in);
- Table 2: reproduced or not, by which mode;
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
        f"**Against SAC at 100k steps**: {verdict} SAC — IQM {_ci(points[ours][0], intervals[ours][0])} against "
        f"{_ci(points[sac][0], intervals[sac][0])}, P(FRPO > SAC) {_ci(p, p_ci)} ({runs} seeds × {len(envs)} envs, "
        f"normalized by the zoo's SAC at 1M). [→]({LINKS['suite']})"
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
            parts.append(
                f"{env}: pending (per-state {len(ours)} of 3 seeds, SAC {len(theirs)} of 1 at 1M)"
                + (f", per-state so far {mean_sd(ours)}" if ours else "")
            )
            continue
        verdict = "ahead of" if np.mean(ours) > np.mean(theirs) else "behind"
        parts.append(f"{env}: {mean_sd(ours)} ({len(ours)} seeds), {verdict} SAC's {mean_sd(theirs)}")
    return f"**Against SAC at 1M steps** (the per-state step): {'; '.join(parts) or 'pending'}. [→]({LINKS['table2']})"


def table2_line(folder: str) -> str:
    """Table 2 on Hopper: the paper mode's score, the per-state step's, AWR's recipe's, against the paper's."""
    from benchmarks.paper_table_report import PAPER_FLOOR, PAPER_TABLE2, PER_STATE_LABEL

    runs, scores = _scores(folder)
    paper_mean, paper_std = PAPER_TABLE2["Hopper"]["fRPO Pearson"]
    paper = [
        v
        for (env, label), s in scores.items()
        if env == "Hopper-v5" and label.endswith("[paper+compile+bf16]")
        for v in s.values()
    ]
    per_state = list(scores.get(("Hopper-v5", PER_STATE_LABEL), {}).values())
    parts = []
    if paper:
        parts.append(
            f"the paper mode (Algorithm 1 as written, on SB3's off-policy defaults) {mean_sd(paper)} ({len(paper)} "
            "seeds), **not reproduced**"
        )
    if per_state:
        reached = "above" if np.mean(per_state) >= PAPER_FLOOR else "below"
        parts.append(
            f"the per-state step (FRPO's default) {mean_sd(per_state)} ({len(per_state)} of 3 seeds), {reached} the "
            f"paper's mean minus one std ({PAPER_FLOOR:.0f})"
        )
    parts += awr_parts(runs, scores)
    return (
        f"**Table 2** (Hopper, 1M steps; paper {paper_mean:.0f} ± {paper_std:.0f}): {'; '.join(parts) or 'pending'}. "
        f"[→]({LINKS['table2']})"
    )


#: the runs on AWR's recipe (benchmarks/paper_table.py's lines), as the box names them
AWR_RUNS = {
    "awr": "AWR itself in FRPO (KL, AWR's advantage)",
    "awr-recipe": "Algorithm 1 as written (Pearson, Eq. 32) on AWR's recipe",
    "awr-recipe+td-lambda": "Pearson with AWR's advantage on AWR's recipe",
}


def awr_parts(runs: dict, scores: dict) -> list[str]:
    """
    The runs on AWR's recipe on Hopper-v5, each by what it is, with its seeds at 1M of the seeds its line of the table
    declares; once all are in, against the paper's mean minus one std (2008): reached or missed, by how much.
    """
    from benchmarks.paper_table import EXPERIMENTS
    from benchmarks.paper_table_report import PAPER_FLOOR, learner_label

    parts = []
    for name, what in AWR_RUNS.items():
        line = EXPERIMENTS[name]
        (spec, *_) = line.run_specs()
        label, planned = learner_label(spec.algo, spec.divergence, spec.variant), len(dict(line.runs)["Hopper-v5"])
        done = list(scores.get(("Hopper-v5", label), {}).values())
        if not done:
            if ("Hopper-v5", label) in runs:
                parts.append(f"{what}: running")
            continue
        text = f"{what} {mean_sd(done)} ({f'{len(done)} of {planned} seeds' if planned > 1 else '1 seed'})"
        if len(done) == planned and planned > 1:
            gap = np.mean(done) - PAPER_FLOOR
            verdict = "reaches" if gap >= 0 else "misses"
            text += f", **{verdict}** the paper's mean minus one std ({PAPER_FLOOR:.0f}) by {abs(gap):.0f}"
        parts.append(text)
    return parts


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
        f"**Offline** (Hopper-v5 data built here, 100k gradient steps, 3 seeds, D4RL-normalized / 100): "
        f"{'; '.join(parts) or 'pending'}. [→]({LINKS['offline']})"
    )


def answer(results: str = RESULTS) -> str:
    """The box's Markdown (a MyST admonition)."""
    lines = [
        '**Use** `FRPO("MlpPolicy", env)` online: its default, the per-state step (`policy_step="per_state"`); '
        "`policy_step=\"replay\"` is the paper's Algorithm 1 as written, far behind here on FRPO's off-policy "
        'defaults; `FRPO("MlpPolicy", env, divergence="pearson", **AWR_RECIPE)` runs it on AWR\'s implementation, '
        "the paper mode's recipe for Table 2 (below). Offline, "
        '`OfflineFRPO(..., divergence="reverse_kl")`, its default, with LayerNorm in Q and V. '
        f"[→]({LINKS['modes']})",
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
