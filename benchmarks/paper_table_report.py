"""
The reading of the paper-budget runs (benchmarks/paper_table.py), written from their CSVs alone:

- ``table.md``: Table 2's form — each seed scored by the mean of its last 5 evaluations, mean ± the sample std over
  seeds (ddof=1) — beside the paper's Pearson, AWR and SAC figures and the RL Zoo's SAC;
  a run that has not reached its budget is listed with the step it is at and is not scored;
- ``curves_<env>.png``: the mean over seeds and the min..max band, with AWR's own 100k/300k/1M points (mean ± std);
- ``diagnostics_<env>.png``: λ, the clipping ratio C, σ and the advantage scale over the run, one line per seed;
- ``memory_<env>.png``: the process's resident memory at each evaluation (flat once the replay buffer is full).

    python -m benchmarks summarize paper
"""

from __future__ import annotations

import os
from collections import defaultdict

import numpy as np

from benchmarks._common import mean_sd, plot_seed_band
from benchmarks.runner import read_rows

#: Table 2 of the paper (v2 envs, seeds 1-3, mean ± std over seeds of each seed's last-5 mean; its AWR and SAC columns
#: are "from AWR paper Peng et al. (2019)"; the paper states no budget, 1M env steps is ours).
PAPER_TABLE2 = {
    "Hopper": {"fRPO Pearson": (2862.0, 854.0), "AWR": (1915.0, 744.0), "SAC": (2769.0, None)},
    "Walker2d": {"fRPO Pearson": (6681.0, 569.0), "AWR": (6285.0, 703.0), "SAC": (5805.0, None)},
    "HalfCheetah": {"fRPO Pearson": (8780.0, 517.0), "AWR": (9290.0, 178.0), "SAC": (9297.0, None)},
}
#: AWR's own logs (xbpeng/awr, data/logs/*_awr_log*.txt) at 1M samples, mean ± std over runs. Hopper: REFERENCES.md
#: (9 runs; and at 100k and 300k, for the curve). Walker2d (9 distinct logs) and HalfCheetah (10): Test_Return at the
#: logged iteration nearest 1M samples, std with ddof=0 (computed from the fetched logs, 2026-12-20).
AWR_LOGS_1M = {"Hopper": (2604.0, 1043.0), "Walker2d": (1628.0, 807.0), "HalfCheetah": (3808.0, 440.0)}
AWR_CURVE = {100_000: (224.0, 119.0), 300_000: (458.0, 185.0), 1_000_000: (2604.0, 1043.0)}
#: The RL Zoo's SAC at 1M steps (v3 envs, one agent each; REFERENCES.md).
ZOO_SAC_1M = {"Hopper": 2326.0, "Walker2d": 3863.0, "HalfCheetah": 9536.0, "Ant": 4616.0}
#: ... and where the zoo's benchmark has no 1M agent, its budget's (Humanoid: 2M steps)
ZOO_SAC_OTHER = {"Humanoid": (6232.0, "2M")}
ZOO_SAC_HOPPER = ZOO_SAC_1M["Hopper"]
#: The paper's mean minus one standard deviation: below it the report asks why.
PAPER_FLOOR = PAPER_TABLE2["Hopper"]["fRPO Pearson"][0] - PAPER_TABLE2["Hopper"]["fRPO Pearson"][1]
#: The targets for the per-state step's mean over seeds at 1M: the paper's mean minus one std on Hopper, the
#: zoo's SAC on Walker2d.
TARGETS = {"Hopper": ("the paper's mean minus one std", PAPER_FLOOR), "Walker2d": ("the zoo's SAC at 1M", 3863.0)}
#: The per-state runs at the paper's budget, one learner whatever their precision label: seed 1 on Hopper-v5 ran
#: ``--precision bf16`` (bfloat16 to 150k on the first machine, before the float32-output fix; float32 after), the later runs
#: ``--precision float32``.
PER_STATE_VARIANTS = {"policy+compile+bf16", "policy+compile+float32"}
PER_STATE_LABEL = "FRPO pearson, per-state step (the docs' setting)"
LAST_N = 5
DIAG_KEYS = ("lambda", "clip_ratio", "policy_std", "advantage_scale")
IQM_REPS = 2000


def last_n_mean(points: list[tuple[int, float]], n: int = LAST_N) -> float:
    """The mean of the last ``n`` evaluations of one run (the paper's score of a seed)."""
    values = [v for _, v in sorted(points)[-n:]]
    return float(np.mean(values))


def keeps_gains(points: list[tuple[int, float]], n: int = LAST_N) -> tuple[float, float]:
    """Whether a run keeps its gains: the drop from its best evaluation to its last-``n`` mean, and the std of those."""
    last = [v for _, v in sorted(points)[-n:]]
    return max(v for _, v in points) - float(np.mean(last)), float(np.std(last))


def env_family(env: str) -> str:
    return env.split("-")[0]


def learner_label(algo: str, divergence: str, variant: str) -> str:
    if algo == "frpo" and variant in PER_STATE_VARIANTS:
        return PER_STATE_LABEL
    if algo == "sac":
        return "SAC (the zoo's MuJoCo setting)"
    return f"{algo.upper()} {divergence} [{variant}]" if algo == "frpo" else algo.upper()


def runs_of(rows: list[dict]) -> dict[tuple[str, str], dict[int, list[tuple[int, float]]]]:
    """``(env, learner) -> seed -> [(step, mean_return)]`` (:func:`learner_label` groups the variants)."""
    runs: dict = defaultdict(lambda: defaultdict(list))
    for r in rows:
        key = (r["env"], learner_label(r["algo"], r["divergence"], r.get("variant") or ""))
        runs[key][int(r["seed"])].append((int(r["step"]), float(r["mean_return"])))
    return runs


def iqm_interval(scores: list[float], reps: int = IQM_REPS, seed: int = 0) -> tuple[float, float, float] | None:
    """rliable's IQM over the seeds with its 95% stratified-bootstrap interval (None under two seeds)."""
    if len(scores) < 2:
        return None
    from rliable import library as rly

    from benchmarks._metrics import iqm  # rliable's aggregate_iqm, without SciPy's per-call checks

    np.random.seed(seed)  # rliable's bootstrap draws from numpy's global generator
    points, intervals = rly.get_interval_estimates({"x": np.array(scores)[:, None]}, iqm, reps=reps)
    low, high = np.asarray(intervals["x"]).reshape(-1)[:2]
    return float(points["x"]), float(low), float(high)


def scores_of(seeds: dict[int, list[tuple[int, float]]], budget: int) -> dict[int, float]:
    return {s: last_n_mean(p) for s, p in sorted(seeds.items()) if max(st for st, _ in p) >= budget}


def table(rows: list[dict], budget: int, reps: int = IQM_REPS) -> str:
    """The Markdown tables (no headings: the results page includes them)."""
    lines = [
        f"Each seed's score is the mean of its last {LAST_N} evaluations (every 10k steps, 10 deterministic "
        f"episodes; Table 2's protocol); mean ± the sample std over the seeds scored; a run short of {budget:,} steps "
        "is not scored yet. Per seed: the score, then "
        f"whether it kept its gains (the drop from its best evaluation to the score; the std of its last {LAST_N}). "
        f"IQM: rliable's, with its 95% stratified-bootstrap interval over the seeds ({reps} resamples; over three "
        "seeds the IQM is their mean).",
        "",
        "| env | learner | seeds scored | mean ± sample std over seeds | IQM [95% CI] | per seed: score (drop, std of last 5) "
        "| runs in progress |",
        "|---|---|---|---|---|---|---|",
    ]
    runs = runs_of(rows)
    for (env, label), seeds in sorted(runs.items()):
        done = scores_of(seeds, budget)
        going = {s: max(st for st, _ in p) for s, p in sorted(seeds.items()) if s not in done}
        scores = list(done.values())
        score = f"**{mean_sd(scores)}**" if scores else ""
        iqm = iqm_interval(scores, reps)
        iqm_text = f"{iqm[0]:.0f} [{iqm[1]:.0f}, {iqm[2]:.0f}]" if iqm else ""
        per_seed = ", ".join(
            f"{s}: {v:.0f} ({keeps_gains(seeds[s])[0]:.0f}, {keeps_gains(seeds[s])[1]:.0f})" for s, v in done.items()
        )
        progress = ", ".join(
            f"seed {s} at {st // 1000}k (last {LAST_N} so far {last_n_mean(seeds[s]):.0f})" for s, st in going.items()
        )
        lines.append(f"| {env} | {label} | {len(done)} | {score} | {iqm_text} | {per_seed} | {progress} |")
    families = sorted({env_family(env) for env, _ in runs} & set(PAPER_TABLE2))
    lines += [
        "",
        "The published figures beside them, at 1M steps where a budget is known. The paper's Table 2 and AWR's logs ran "
        "the v2 envs (mujoco-py), the RL Zoo the v3 ones, these rows the v5 ones (the MuJoCo bindings; the same "
        "bodies and rewards up to v5's fixes): comparable in kind, not to the last digit.",
        "",
        "| env | paper: fRPO Pearson (v2) | paper: AWR (v2) | paper: SAC (v2) | AWR's logs at 1M (v2) | "
        "RL Zoo SAC at 1M (v3) |",
        "|---|---|---|---|---|---|",
    ]
    for fam in families:
        paper = PAPER_TABLE2[fam]
        cells = [f"{m:.0f}" + (f" ± {sd:.0f}" if sd is not None else "") for m, sd in paper.values()]
        awr_mean, awr_std = AWR_LOGS_1M[fam]
        lines.append(f"| {fam} | {' | '.join(cells)} | {awr_mean:.0f} ± {awr_std:.0f} | {ZOO_SAC_1M[fam]:.0f} |")
    awr = ", ".join(f"{step // 1000}k: {m:.0f} ± {s:.0f}" for step, (m, s) in AWR_CURVE.items())
    lines += ["", f"AWR's own Hopper logs (9 runs, REFERENCES.md): {awr}.", ""]
    for (env, label), seeds in sorted(runs.items()):
        target = TARGETS.get(env_family(env))
        if label != PER_STATE_LABEL or target is None:
            continue
        name, value = target
        scores = list(scores_of(seeds, budget).values())
        if len(scores) < 3:
            verdict = f"pending ({len(scores)} of 3 seeds at {budget // 1000}k)"
        else:
            mean = float(np.mean(scores))
            verdict = f"**met**, by {mean - value:.0f}" if mean >= value else f"**missed**, by {value - mean:.0f}"
        lines.append(f"- The per-state step's target on {env}: its mean over seeds at least {name}, {value:.0f}: {verdict}.")
    for (env, label), seeds in sorted(runs.items()):
        sac = runs.get((env, learner_label("sac", "", "")))
        if label != PER_STATE_LABEL or sac is None:
            continue
        ours, theirs = list(scores_of(seeds, budget).values()), list(scores_of(sac, budget).values())
        if ours and theirs:
            ahead = "ahead of" if np.mean(ours) > np.mean(theirs) else "behind"
            lines.append(
                f"- Against SAC on this machine, {env}: the per-state step {np.mean(ours):.0f} ({len(ours)} seeds) "
                f"{ahead} SAC's {np.mean(theirs):.0f} ({len(theirs)} seed{'s' if len(theirs) > 1 else ''}), by "
                f"{abs(np.mean(ours) - np.mean(theirs)):.0f}."
            )
    if any(r["algo"] == "frpo" and r.get("variant") == "policy+compile+bf16" for r in rows):
        lines.append(
            "- The per-state step's Hopper-v5 seed 1 ran `--precision bf16`: in bfloat16 up to 150k on the first "
            "machine (before the float32-output fix, Q and V rounded), in float32 (the AVX2 machine's fallback) after; its "
            "other seeds and Walker2d-v5's ran float32 throughout."
        )
    return "\n".join(lines) + "\n"


def plots(rows: list[dict], diag: list[dict], out: str) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for env in sorted({r["env"] for r in rows}):
        fig, ax = plt.subplots(figsize=(8, 4.8))
        for (e, label), seeds in sorted(runs_of(rows).items()):
            if e == env:
                points = [p for pts in seeds.values() for p in pts]
                plot_seed_band(ax, points, label)
                color = ax.get_lines()[-1].get_color()
                for pts in seeds.values():  # and each seed
                    ax.plot(*zip(*sorted(pts), strict=False), color=color, lw=0.6, alpha=0.45)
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
            mean, std = PAPER_TABLE2["Hopper"]["fRPO Pearson"]
            ax.errorbar(
                [1_000_000],
                [mean],
                yerr=[std],
                fmt="r*",
                markersize=12,
                capsize=4,
                label="paper: fRPO Pearson at 1M (Table 2)",
            )
        if env_family(env) in ZOO_SAC_1M:
            ax.axhline(ZOO_SAC_1M[env_family(env)], color="grey", ls=":", lw=1, label="RL Zoo SAC at 1M (v3)")
        ax.set_xlabel("env steps")
        ax.set_ylabel("mean evaluation return")
        ax.set_title(f"{env}: mean over seeds (thin: each seed), band = min..max")
        ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        path = os.path.join(out, f"curves_{env}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

        sel = [r for r in diag if r["env"] == env]
        if not sel:
            continue
        # 2 rows of 2: a strip of 4 in the page's column was ~150 px high, unreadable
        fig, grid = plt.subplots(2, 2, figsize=(11, 7.2))
        axes = grid.flatten()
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


#: The replay step's readings (benchmarks.runner.STEP_DIAG_FIELDS), in the order the table shows them.
READINGS = (
    "weight_return_corr",
    "within_state_return_corr",
    "between_state_share",
    "mean_action_at_bounds",
    "replay_action_at_bounds",
)
READING_STEPS = (100_000, 300_000)


def readings_table(step_rows: list[dict]) -> str:
    """The replay step's readings per run: at 100k and 300k (AWR's logs' points) and the mean of the last 5
    evaluations (Markdown; empty without rows)."""
    if not step_rows:
        return ""
    runs: dict = defaultdict(dict)
    for r in step_rows:
        key = (r["env"], learner_label(r["algo"], r["divergence"], r.get("variant") or ""), int(r["seed"]))
        runs[key][int(r["step"])] = r

    def cell(values: list[str]) -> str:
        numbers = [float(v) for v in values if v not in ("", "nan")]
        return f"{np.mean(numbers):.2f}" if numbers else "–"

    at = " / ".join(f"{s // 1000}k" for s in READING_STEPS)
    lines = [
        "",
        "The replay step's readings at each evaluation (`step_diagnostics.csv`, on a fresh replay batch of 1024): the "
        "correlation of the weights with G − V (rows whose episode ended), that of their within-state part A − b(s) with "
        "G − V, the between-state share of the advantage's "
        "variance (Var b / (Var b + Var(A − b)), b(s) = E_π[min Q̂(s, a)] − V(s)), the shares of the policy's mean "
        f"actions and of the replay actions at the bounds; each cell {at} / the mean of the last {LAST_N} "
        "evaluations so far.",
        "",
        "| env | learner | seed | at step | " + " | ".join(READINGS) + " |",
        "|---|---|---|---|" + "---|" * len(READINGS),
    ]
    for (env, label, seed), by_step in sorted(runs.items()):
        steps = sorted(by_step)
        last = [by_step[s] for s in steps[-LAST_N:]]
        cells = []
        for name in READINGS:
            points = [cell([by_step[s][name]]) if s in by_step else "–" for s in READING_STEPS]
            cells.append(" / ".join([*points, cell([r[name] for r in last])]))
        lines.append(f"| {env} | {label} | {seed} | {steps[-1] // 1000}k | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_readings(step_rows: list[dict], out: str) -> list[str]:
    """``readings_<env>.png``: the readings over the run, one panel each, one line per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    for env in sorted({r["env"] for r in step_rows}):
        cols = -(-len(READINGS) // 2)  # two rows of panels, as many columns as the readings need
        fig, grid = plt.subplots(2, cols, figsize=(16 / 3 * cols, 7.2))
        axes = grid.flatten()
        for ax in axes[len(READINGS) :]:
            ax.set_axis_off()
        for name, ax in zip(READINGS, axes, strict=False):
            runs = sorted({(r["divergence"], r.get("variant") or "", r["seed"]) for r in step_rows if r["env"] == env})
            for div, variant, seed in runs:
                pts = [
                    (int(r["step"]), float(r[name]))
                    for r in step_rows
                    if r["env"] == env
                    and (r["divergence"], r.get("variant") or "", r["seed"]) == (div, variant, seed)
                    and r[name] not in ("", "nan")
                ]
                if pts:
                    ax.plot(*zip(*sorted(pts), strict=False), label=f"{div} [{variant}] s{seed}", alpha=0.8)
            ax.set_title(name)
            ax.set_xlabel("env steps")
        grid[0][0].legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(out, f"readings_{env}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


#: The paper's Table 2 in full (v2 envs; fRPO's divergences and AWR (KL) with mean ± std over seeds 1-3, SAC from
#: the AWR paper without one).
PAPER_TABLE2_FULL = {
    "Ant": {"AWR (KL)": (5295, 153), "reverse_kl": (1199, 375), "neyman": (4509, 626), "hellinger": (1125, 138),
            "pearson": (5894, 583), "SAC": (5909, None)},
    "HalfCheetah": {"AWR (KL)": (9290, 178), "reverse_kl": (6912, 695), "neyman": (8904, 314), "hellinger": (5110, 882),
                    "pearson": (8780, 517), "SAC": (9297, None)},
    "Hopper": {"AWR (KL)": (1915, 744), "reverse_kl": (2386, 607), "neyman": (2525, 914), "hellinger": (2069, 1083),
               "pearson": (2862, 854), "SAC": (2769, None)},
    "Humanoid": {"AWR (KL)": (5507, 207), "reverse_kl": (651, 170), "neyman": (5824, 203), "hellinger": (556, 24),
                 "pearson": (6302, 113), "SAC": (8048, None)},
    "Walker2d": {"AWR (KL)": (6285, 703), "reverse_kl": (5226, 800), "neyman": (5269, 1004), "hellinger": (4163, 1205),
                 "pearson": (6681, 569), "SAC": (5805, None)},
}  # fmt: skip
#: AWR's logs at about 1M samples where only a rounded reading exists (REFERENCES.md: Ant ~1010, Humanoid ~650)
AWR_LOGS_1M_ABOUT = {"Ant": 1010.0, "Humanoid": 650.0}
CAMPAIGN_ENVS = ("Hopper-v5", "Walker2d-v5", "HalfCheetah-v5", "Ant-v5", "Humanoid-v5")
#: AWR itself and the Pearson recipe: (divergence, variant of the rows)
AWR_RUN, PEARSON_RUN = ("kl", "awr-recipe+td-lambda"), ("pearson", "awr-recipe")
#: Table 2's columns on AWR's recipe: (label, divergence, variant of the rows)
CAMPAIGN_COLUMNS = (
    ("AWR (KL)", *AWR_RUN),
    ("pearson", *PEARSON_RUN),
    ("reverse_kl", "reverse_kl", "awr-recipe"),
    ("neyman", "neyman", "awr-recipe"),
    ("hellinger", "hellinger", "awr-recipe"),
)
#: The envs whose Table 2 cells are runs of an env setting of their own, and the label it adds to the rows' variant:
#: Humanoid-v5 without its contact forces in the observation, as the paper's Humanoid-v2 had them (always 0 on
#: mujoco-py >= 2.0); with them the recipe's critics diverge (the runs with them: :data:`WITH_CONTACT_FORCES`).
CELL_LABEL = {"Humanoid-v5": "no-contact-forces"}
#: The runs on Humanoid-v5's default observation (with the contact forces): (label, divergence, variant)
WITH_CONTACT_FORCES = (("AWR (KL)", *AWR_RUN), ("pearson", *PEARSON_RUN))


def cell(env: str, divergence: str, variant: str) -> tuple[str, str, str]:
    """The key of ``scored_runs`` whose runs fill Table 2's cell of (``divergence``, ``variant``) on ``env``: the
    variant with the env's :data:`CELL_LABEL`, if it has one."""
    label = CELL_LABEL.get(env)
    return env, divergence, f"{variant}+{label}" if label else variant


#: the runs set against the Pearson recipe on their env: the other divergences, and the per-state step on the recipe
AGAINST_RECIPE = (
    *CAMPAIGN_COLUMNS[2:],
    ("the per-state step", "pearson", "awr-recipe+per-state"),
)
#: the controls of the Pearson recipe's weights (docs/objective.md), and its seed 1 again on the fast path
CONTROLS = (
    ("w ≡ 1 (behaviour cloning of the buffer)", "awr-recipe+uniform-weights"),
    ("w from b(s) alone", "awr-recipe+state-weights"),
    ("w from A − b(s) alone", "awr-recipe+within-state-weights"),
    ("the weights shuffled across the batch", "awr-recipe+shuffled-weights"),
    ("the same recipe on the fast path", "awr-recipe+fast-path"),
)


def run_curves(rows: list[dict]) -> dict[tuple[str, str, str], dict[int, list[tuple[int, float]]]]:
    """``(env, divergence, variant) -> seed -> [(step, mean return), ...]`` of the FRPO runs, in the rows' order."""
    runs: dict = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if r["algo"] == "frpo":
            runs[(r["env"], r["divergence"], r.get("variant") or "")][int(r["seed"])].append(
                (int(r["step"]), float(r["mean_return"]))
            )
    return runs


def scored_runs(rows: list[dict], budget: int) -> dict[tuple[str, str, str], dict[int, float]]:
    """``(env, divergence, variant) -> seed -> score`` (the last-5 mean) of the FRPO runs that reached ``budget``."""
    return {key: scores_of(seeds, budget) for key, seeds in run_curves(rows).items()}


def pearson_and_awr(scored: dict, env: str) -> tuple[dict[int, float], dict[int, float]]:
    """The Pearson recipe's and AWR's scores by seed on ``env`` (``scored``: :func:`scored_runs`)."""
    return scored.get(cell(env, *PEARSON_RUN), {}), scored.get(cell(env, *AWR_RUN), {})


def control_runs(scored: dict) -> tuple[dict[int, float], list[tuple[str, str, dict[int, float], tuple | None]]]:
    """The recipe's scores on Hopper-v5, and per control its label, variant, scores and :func:`paired` test
    against the recipe (None under two common seeds)."""
    base = scored.get(("Hopper-v5", *PEARSON_RUN), {})
    controls = []
    for label, variant in CONTROLS:
        mine = scored.get(("Hopper-v5", "pearson", variant), {})
        controls.append((label, variant, mine, paired(mine, base)))
    return base, controls


def paired(ours: dict[int, float], theirs: dict[int, float]) -> tuple[list[int], float, tuple[float, float], float] | None:
    """The seeds both have, the mean difference ours − theirs, its 95% t-interval and the one-sided paired t-test's
    p-value for "ours is higher" (None under two common seeds)."""
    from scipy import stats

    seeds = sorted(set(ours) & set(theirs))
    if len(seeds) < 2:
        return None
    diff = np.array([ours[s] - theirs[s] for s in seeds])
    half = stats.t.ppf(0.975, len(diff) - 1) * diff.std(ddof=1) / np.sqrt(len(diff))
    p = float(stats.ttest_rel([ours[s] for s in seeds], [theirs[s] for s in seeds], alternative="greater").pvalue)
    return seeds, float(diff.mean()), (float(diff.mean() - half), float(diff.mean() + half)), p


def one_seed(ours: dict[int, float], theirs: dict[int, float]) -> tuple[int, float] | None:
    """Where exactly one seed is in both: that seed and ours − theirs on it (None otherwise; two or more seeds are
    :func:`paired`'s)."""
    seeds = sorted(set(ours) & set(theirs))
    return (seeds[0], ours[seeds[0]] - theirs[seeds[0]]) if len(seeds) == 1 else None


def minus(ours: dict[int, float], theirs: dict[int, float]) -> str:
    """``ours`` − ``theirs`` on the seeds both have: the :func:`paired` mean and 95% interval from two seeds on, one
    seed's difference alone (:func:`one_seed`), empty for none."""
    test, one = paired(ours, theirs), one_seed(ours, theirs)
    if test is not None:
        seeds, mean, (low, high), _ = test
        return f"{mean:+.0f} [{low:+.0f}, {high:+.0f}] (seeds {seeds})"
    return "" if one is None else f"{one[1]:+.0f} (seed {one[0]} alone)"


def contact_forces_table(curves: dict, scored: dict) -> list[str]:
    """The Humanoid-v5 runs with the contact forces in the observation (its default, :data:`WITH_CONTACT_FORCES`),
    beside the same runs without them (Table 2's cells there): each seed's score (``scored``: :func:`scored_runs`),
    or the step of its last row (``curves``: :func:`run_curves`) where it has none."""
    lines = [
        "Humanoid-v5 with the contact forces in the observation (v5's default) and without them (Table 2's cells "
        "above): each seed's score, or the step of its last row where it has none at the budget.",
        "",
        "| run | with the contact forces | without them |",
        "|---|---|---|",
    ]
    for label, divergence, variant in WITH_CONTACT_FORCES:
        texts = []
        for key in (("Humanoid-v5", divergence, variant), cell("Humanoid-v5", divergence, variant)):
            seeds = curves.get(key, {})
            parts = [
                f"{seed}: {scored[key][seed]:.0f}"
                if seed in scored.get(key, {})
                else f"{seed}: last row at {max(step for step, _ in seeds[seed]) // 1000}k"
                for seed in sorted(seeds)
            ]
            texts.append(", ".join(parts) or "–")
        lines.append(f"| {label} | {texts[0]} | {texts[1]} |")
    return lines


def campaign_table(rows: list[dict], budget: int = 1_000_000) -> str:
    """
    Table 2 on AWR's recipe (Markdown, from the rows alone): envs by AWR and fRPO's divergences, each seed scored by
    the mean of its last 5 evaluations, mean ± sample std over the seeds at ``budget`` with n, each cell beside the
    paper's Table 2 value; AWR's logs at 1M and the zoo's SAC; Pearson against AWR paired by seed; the controls of the
    weights.
    """
    scored = scored_runs(rows, budget)
    labels = [label for label, _, _ in CAMPAIGN_COLUMNS]
    lines = [
        f"Each seed scored by the mean of its last {LAST_N} evaluations at {budget // 1000}k steps (10 deterministic "
        "episodes every 10k steps), seeds 1-3; mean ± sample std over the seeds that reached the budget, with n. "
        "Each cell: ours, then the paper's Table 2 (v2 envs) after the dot; –: not run yet. All on "
        "AWR's recipe (`sb3_frpo.awr_recipe(env_id)`: AWR's own settings per env), fRPO's columns Algorithm 1 as "
        "written with only the divergence changed.",
        "",
        "| env | " + " | ".join(f"{c}: ours · paper" for c in labels) + " | AWR's logs at 1M | zoo SAC at 1M |",
        "|---|" + "---|" * (len(labels) + 2),
    ]
    for env in CAMPAIGN_ENVS:
        family = env_family(env)
        paper = PAPER_TABLE2_FULL[family]
        cells = []
        for label, div, variant in CAMPAIGN_COLUMNS:
            ours = mean_sd(scored.get(cell(env, div, variant), {}).values(), show_n=True)
            theirs = f"{paper[label][0]} ± {paper[label][1]}"
            cells.append(f"{ours or '–'} · {theirs}")
        logs = AWR_LOGS_1M.get(family)
        logs_text = f"{logs[0]:.0f} ± {logs[1]:.0f}" if logs else f"~{AWR_LOGS_1M_ABOUT[family]:.0f}"
        sac = ZOO_SAC_1M.get(family)
        if sac is not None:
            sac_text = f"{sac:.0f}"
        else:
            sac_text = "{:.0f} (at {})".format(*ZOO_SAC_OTHER[family]) if family in ZOO_SAC_OTHER else ""
        mark = " †" if env in CELL_LABEL else ""
        lines.append(f"| {env}{mark} | " + " | ".join(cells) + f" | {logs_text} | {sac_text} |")
    lines += [
        "",
        "The paper states no sample budget: 1M env steps is ours (AWR's published table is at about 41M, its logs "
        "at 1M are the column above, mean ± the std over their runs, ddof = 0, as the logs were read). Ours: mean ± the "
        "sample std over seeds (ddof = 1), with n. The paper and AWR's logs ran the v2 envs (mujoco-py), the zoo the v3 ones, "
        "these rows v5: the same bodies and rewards up to v5's fixes, comparable in kind, not to the digit. "
        "†: without the contact forces in the observation (`include_cfrc_ext_in_observation=False`), as the v2 "
        "envs had them on mujoco-py 2 (always 0); the runs with them are in their own table below.",
        "",
        "Pearson against AWR, paired by seed (the paper's Table 2 marks a one-sided t-test of \"AWR's mean is lower\"; "
        "here paired, since both ran the same seeds). Three seeds give little power: a difference of one seed's "
        "spread can go either way.",
        "",
        "| env | seeds | Pearson − AWR (mean) | 95% interval | one-sided p (Pearson higher) |",
        "|---|---|---|---|---|",
    ]
    for env in CAMPAIGN_ENVS:
        ours, awr = pearson_and_awr(scored, env)
        test, one = paired(ours, awr), one_seed(ours, awr)
        if one is not None:  # one seed in both: its difference, no interval
            lines.append(f"| {env} | {one[0]} | {one[1]:+.0f} | one seed: none | |")
            continue
        if test is None:
            lines.append(f"| {env} | none in common | | | |")
            continue
        seeds, mean, (low, high), p = test
        lines.append(f"| {env} | {', '.join(map(str, seeds))} | {mean:+.0f} | [{low:+.0f}, {high:+.0f}] | {p:.2f} |")
    base, controls = control_runs(scored)
    lines += [
        "",
        "The controls on Hopper-v5: the Pearson recipe with only its weights changed (`ReplayStep(weighting=...)`, "
        "docs/objective.md), against the recipe itself on the same seeds.",
        "",
        "| control | per seed | mean ± sd (n) | minus the recipe on its seeds (mean, 95% interval) |",
        "|---|---|---|---|",
        f"| the recipe (Eq. 22 of Eq. 32's advantage) | {', '.join(f'{s}: {v:.0f}' for s, v in base.items())} | "
        f"{mean_sd(base.values(), show_n=True)} | |",
    ]
    for label, _, mine, _ in controls:
        per_seed = ", ".join(f"{s}: {v:.0f}" for s, v in mine.items())
        lines.append(f"| {label} | {per_seed} | {mean_sd(mine.values(), show_n=True)} | {minus(mine, base)} |")
    lines += ["", *contact_forces_table(run_curves(rows), scored)]
    lines += [
        "",
        'The other divergences and the per-state step (`policy_step="per_state"`, FRPO\'s default) on the same recipe, '
        "each against the Pearson recipe (Algorithm 1) on the same env and seeds: only the divergence or the step "
        "changed.",
        "",
    ]
    compared = [
        (env, label, mine)
        for label, divergence, variant in AGAINST_RECIPE
        for env in CAMPAIGN_ENVS
        for mine in [scored.get((env, divergence, variant), {})]
        if mine
    ]
    if not compared:
        return "\n".join([*lines, "None has a run at the budget yet."]) + "\n"
    lines += [
        "| env | run | per seed | mean ± sd (n) | minus the Pearson recipe on its seeds (mean, 95% interval) |",
        "|---|---|---|---|---|",
    ]
    for env, label, mine in compared:
        delta = minus(mine, scored.get((env, *PEARSON_RUN), {}))
        per_seed = ", ".join(f"{s}: {v:.0f}" for s, v in sorted(mine.items()))
        lines.append(f"| {env} | {label} | {per_seed} | {mean_sd(mine.values(), show_n=True)} | {delta} |")
    return "\n".join(lines) + "\n"


def write_report(
    csv_path: str, diag_path: str, out: str, budget: int = 1_000_000, reference_csv: str | None = None
) -> list[str]:
    """``table.md`` and the plots in ``out``; ``reference_csv``: the table's rows, cut at ``budget`` and shown beside
    (an investigation's runs against the same seeds with the table's settings)."""
    rows, diag = read_rows(csv_path), read_rows(diag_path)
    if reference_csv and os.path.exists(reference_csv):
        rows = rows + cut_at(read_rows(reference_csv), budget)
    step_csv = os.path.join(os.path.dirname(diag_path), "step_diagnostics.csv")
    step_rows = read_rows(step_csv)  # the replay step's readings, where the runs wrote them
    path = os.path.join(out, "table.md")
    with open(path, "w") as f:
        f.write(table(rows, budget) + readings_table(step_rows))
    print(open(path).read())
    written = [path]
    if budget == 1_000_000:  # Table 2 on AWR's recipe, the campaign's report
        written.append(os.path.join(out, "table2.md"))
        with open(written[-1], "w") as f:
            f.write(campaign_table(rows, budget))
    return [*written, *plots(rows, diag, out), *plot_readings(step_rows, out)]
