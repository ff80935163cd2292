"""
The reading of the paper-budget runs (benchmarks/paper_table.py), written from their CSVs alone:

- ``table.md``: Table 2's form — each seed scored by the mean of its last 5 evaluations, mean ± std over seeds (std
  over seeds with ddof=0, as numpy's default) — beside the paper's Pearson, AWR and SAC figures and the RL Zoo's SAC;
  a run that has not reached its budget is listed with the step it is at and is not scored;
- ``curves_<env>.png``: the mean over seeds and the min..max band, with AWR's own 100k/300k/1M points (mean ± std);
- ``diagnostics_<env>.png``: λ, the clipping ratio C, σ and the advantage scale over the run, one line per seed;
- ``memory_<env>.png``: the process's resident memory at each evaluation (flat once the replay buffer is full).

    python benchmarks/paper_table.py --table-only
"""

from __future__ import annotations

import os
import sys
from collections import defaultdict

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from _common import plot_seed_band  # noqa: E402
from runner import read_rows  # noqa: E402

#: Table 2 of the paper (Hopper-v2, 1M steps, seeds 1-3, mean ± std over seeds of each seed's last-5 mean).
PAPER_TABLE2 = {
    "fRPO Pearson (paper, Hopper-v2)": (2862.0, 854.0),
    "AWR (paper's Table 2)": (1915.0, 744.0),
    "SAC (paper's Table 2)": (2769.0, None),
}
#: AWR's own logs (xbpeng/awr, 9 runs, REFERENCES.md): Hopper mean ± std at 100k, 300k and 1M steps.
AWR_CURVE = {100_000: (224.0, 119.0), 300_000: (458.0, 185.0), 1_000_000: (2604.0, 1043.0)}
#: The RL Zoo's SAC on Hopper-v3 at 1M steps (REFERENCES.md).
ZOO_SAC_HOPPER = 2326.0
#: The paper's mean minus one standard deviation: below it the issue asks why.
PAPER_FLOOR = PAPER_TABLE2["fRPO Pearson (paper, Hopper-v2)"][0] - PAPER_TABLE2["fRPO Pearson (paper, Hopper-v2)"][1]
LAST_N = 5
DIAG_KEYS = ("lambda", "clip_ratio", "policy_std", "advantage_scale")


def last_n_mean(points: list[tuple[int, float]], n: int = LAST_N) -> float:
    """The mean of the last ``n`` evaluations of one run (the paper's score of a seed)."""
    values = [v for _, v in sorted(points)[-n:]]
    return float(np.mean(values))


def learner_label(algo: str, divergence: str, variant: str) -> str:
    return f"{algo.upper()} {divergence} [{variant}]" if algo == "frpo" else algo.upper()


def runs_of(rows: list[dict]) -> dict[tuple[str, str, str, str], dict[int, list[tuple[int, float]]]]:
    """``(env, algo, divergence, variant) -> seed -> [(step, mean_return)]``."""
    runs: dict = defaultdict(lambda: defaultdict(list))
    for r in rows:
        key = (r["env"], r["algo"], r["divergence"], r.get("variant") or "")
        runs[key][int(r["seed"])].append((int(r["step"]), float(r["mean_return"])))
    return runs


def table(rows: list[dict], budget: int) -> str:
    """The Markdown table (no headings: the results page includes it)."""
    lines = [
        f"Each seed's score is the mean of its last {LAST_N} evaluations (every 10k steps, 10 deterministic "
        f"episodes); a run short of {budget:,} steps is not scored yet.",
        "",
        "| env | learner | seeds scored | score, mean ± std over seeds | per seed | runs in progress |",
        "|---|---|---|---|---|---|",
    ]
    for (env, algo, divergence, variant), seeds in sorted(runs_of(rows).items()):
        done = {s: last_n_mean(p) for s, p in sorted(seeds.items()) if max(st for st, _ in p) >= budget}
        going = {s: max(st for st, _ in p) for s, p in sorted(seeds.items()) if s not in done}
        scores = list(done.values())
        score = f"**{np.mean(scores):.0f} ± {np.std(scores):.0f}**" if scores else ""
        per_seed = ", ".join(f"{s}: {v:.0f}" for s, v in done.items())
        progress = ", ".join(
            f"seed {s} at {st // 1000}k (last {LAST_N} so far {last_n_mean(seeds[s]):.0f})" for s, st in going.items()
        )
        lines.append(
            f"| {env} | {learner_label(algo, divergence, variant)} | {len(done)} | {score} | {per_seed} | {progress} |"
        )
    for name, (mean, std) in PAPER_TABLE2.items():
        lines.append(f"| Hopper-v2 | {name} | | {mean:.0f}" + (f" ± {std:.0f}" if std is not None else "") + " | | |")
    lines.append(f"| Hopper-v3 | SAC (RL Zoo, one agent) | | {ZOO_SAC_HOPPER:.0f} | | |")
    awr = ", ".join(f"{step // 1000}k: {m:.0f} ± {s:.0f}" for step, (m, s) in AWR_CURVE.items())
    lines += [
        "",
        f"AWR's own logs (9 runs, REFERENCES.md): {awr}. The paper's mean minus one standard deviation is {PAPER_FLOOR:.0f}.",
    ]
    return "\n".join(lines) + "\n"


def plots(rows: list[dict], diag: list[dict], out: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for env in sorted({r["env"] for r in rows}):
        fig, ax = plt.subplots(figsize=(8, 4.8))
        for (e, algo, divergence, variant), seeds in sorted(runs_of(rows).items()):
            if e == env:
                points = [p for pts in seeds.values() for p in pts]
                plot_seed_band(ax, points, learner_label(algo, divergence, variant))
        if env.startswith("Hopper"):
            steps = list(AWR_CURVE)
            ax.errorbar(
                steps,
                [AWR_CURVE[s][0] for s in steps],
                yerr=[AWR_CURVE[s][1] for s in steps],
                fmt="ks",
                capsize=4,
                label="AWR's logs (mean ± std, 9 runs)",
            )
            mean, std = PAPER_TABLE2["fRPO Pearson (paper, Hopper-v2)"]
            ax.errorbar(
                [1_000_000],
                [mean],
                yerr=[std],
                fmt="r*",
                markersize=12,
                capsize=4,
                label="paper: fRPO Pearson at 1M (Table 2)",
            )
            ax.axhline(ZOO_SAC_HOPPER, color="grey", ls=":", lw=1, label="RL Zoo SAC at 1M (Hopper-v3)")
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean evaluation return")
        ax.set_title(f"{env}: mean over seeds, band = min..max")
        ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        path = os.path.join(out, f"curves_{env}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

        sel = [r for r in diag if r["env"] == env]
        if not sel:
            continue
        fig, axes = plt.subplots(1, len(DIAG_KEYS), figsize=(5 * len(DIAG_KEYS), 3.6))
        for key, ax in zip(DIAG_KEYS, axes, strict=False):
            for variant in sorted({r.get("variant") or "" for r in sel}):
                for seed in sorted({int(r["seed"]) for r in sel}):
                    pts = [
                        (int(r["step"]), float(r[key]))
                        for r in sel
                        if (r.get("variant") or "") == variant and int(r["seed"]) == seed and r.get(key)
                    ]
                    if pts:
                        ax.plot(*zip(*sorted(pts), strict=False), label=f"{variant} s{seed}", alpha=0.8)
            ax.set_title(key)
            ax.set_xlabel("env steps")
        axes[1].axhline(0.15, color="k", ls="--", lw=0.8)
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(out, f"diagnostics_{env}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

        fig, ax = plt.subplots(figsize=(7, 3.6))
        for variant in sorted({r.get("variant") or "" for r in sel}):
            for seed in sorted({int(r["seed"]) for r in sel}):
                pts = [
                    (int(r["step"]), float(r["rss_mb"]))
                    for r in sel
                    if (r.get("variant") or "") == variant and int(r["seed"]) == seed
                ]
                ax.plot(*zip(*sorted(pts), strict=False), label=f"{variant} s{seed}")
        ax.set_xlabel("env steps")
        ax.set_ylabel("resident memory (MiB)")
        ax.set_title(f"{env}: the run's process at each evaluation")
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(out, f"memory_{env}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def cut_at(rows: list[dict], budget: int) -> list[dict]:
    """The rows of the longer runs up to ``budget`` steps, their variant named so (an investigation's comparison:
    the same seeds with the table's settings, scored by their last 5 evaluations up to ``budget``)."""
    to = f"{budget // 1000}k" if budget % 1000 == 0 else f"{budget} steps"
    return [{**r, "variant": f"{r.get('variant') or ''}, to {to}"} for r in rows if int(r["step"]) <= budget]


def write_report(
    csv_path: str, diag_path: str, out: str, budget: int = 1_000_000, reference_csv: str | None = None
) -> list[str]:
    """``table.md`` and the plots in ``out``; ``reference_csv``: the table's rows, cut at ``budget`` and shown beside
    (an investigation's runs against the same seeds with the table's settings)."""
    rows, diag = read_rows(csv_path), read_rows(diag_path)
    if reference_csv and os.path.exists(reference_csv):
        rows = rows + cut_at(read_rows(reference_csv), budget)
    path = os.path.join(out, "table.md")
    with open(path, "w") as f:
        f.write(table(rows, budget))
    print(open(path).read())
    return [path, *plots(rows, diag, out)]
