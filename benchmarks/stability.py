"""
The per-state step's stability study: alternatives measured side by side on the
same seeds with the suite's protocol (benchmarks/_suite.py: 100k env steps, learning starts 10k, evaluation every 5k
steps with 10 deterministic episodes, a run scored by the mean of its last 5 evaluations), resumable runs.

Variants (each beside today's defaults, ``base``: the per-state step with bf16):

- ``target``: a target policy π̂ copied every 100 gradient steps (acme's MPO), the N actions drawn from it;
- ``target+act``: the same, acting with π̂ too;
- ``target+mean1e-2`` / ``target+mean5e-2``: π̂ and MPO's decoupled trust region on the mean, ε_μ = 1e-2 and 5e-2
  (acme's 2.5e-3 may be too slow at 100k steps);
- ``layernorm``: LayerNorm in the critics (RLPD, SimBa, BRO);
- ``polyak``: π̂ as a Polyak average (rate 0.005) instead of a copy.

    python -m benchmarks run stability-base stability-target stability-target+mean1e-2 stability-layernorm --env Hopper-v5
    python -m benchmarks run stability-confirm    # the confirmation: base and the best Hopper-v5 passer on Walker2d-v5
    python -m benchmarks summarize stability-base

Rows in ``docs/results/stability/`` (``learning.csv``, ``diagnostics.csv``, ``random.csv``); ``summary.md`` is
written from them (:func:`write_study_summary`): per env the IQM and mean of each variant with their intervals and
P(variant > base) (the suite's aggregates, benchmarks/_suite.py), the rule's reading of them (:func:`pick_default`),
and whether each run kept its gains (the drop from its best evaluation to its last-5 mean, the std of its last 5).

The rule that picks the default, fixed before the rows came: a variant replaces the base when, on Hopper-v5's three
seeds, its IQM (normalized) is above the base's and P(variant > base) ≥ 2/3, and on Walker2d-v5's three seeds
P(variant > base) ≥ 1/2; of several such variants, the one with the highest Hopper-v5 IQM. Otherwise the base stays.
"""

from __future__ import annotations

import os

from benchmarks._suite import (
    STUDY_BASE,
    SUITES,
    aggregate_lines,
    aggregates,
    finish_summary,
    learner_label,
    protocol_line,
    score_matrices,
    suite_specs,
    summary_inputs,
)

OUT = os.path.join("docs", "results", "stability")
VARIANTS: dict[str, dict] = {
    "base": {},
    "target": {"target_policy_interval": 100},
    "target+act": {"target_policy_interval": 100, "act_with_target_policy": True},
    "target+mean1e-2": {"target_policy_interval": 100, "mean_trust_region": 1e-2},
    "target+mean5e-2": {"target_policy_interval": 100, "mean_trust_region": 5e-2},
    "layernorm": {"policy_kwargs": {"critic_layer_norm": True}},
    "polyak": {"target_policy_tau": 0.005},
}


#: What every variant is compared with (P(variant > base)).
BASELINE = learner_label("frpo", "", "per-state+base")
#: The rule that picks the default (the module docstring), fixed before the rows came: the study's env and the
#: confirming one, the least P(variant > base) on each, and the number of seeds each comparison needs.
STUDY_ENV, CONFIRM_ENV = "Hopper-v5", "Walker2d-v5"
MIN_P = {STUDY_ENV: 2 / 3, CONFIRM_ENV: 1 / 2}
SEEDS = 3


def setting(name: str, base: dict | None = None) -> tuple[dict, str]:
    """
    FRPO's arguments and the rows' label of the study's variant ``name`` on ``base`` (the study's own,
    ``STUDY_BASE``, by default; the suite's ``--setting`` reads it on its float32 ``PER_STATE_BASE``).
    """
    if name not in VARIANTS:
        raise SystemExit(f"unknown variant {name!r}; choose among {sorted(VARIANTS)}")
    return {**(STUDY_BASE if base is None else base), **VARIANTS[name]}, f"per-state+{name}"


def study_specs(env_id: str, seeds: list[int], variants: list[str]) -> list:
    """The runs of ``variants`` on ``env_id`` and ``seeds``, each the recommended setting plus its arguments."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variants {unknown}; choose among {sorted(VARIANTS)}")
    specs = []
    for name in variants:
        kwargs, label = setting(name)
        specs += suite_specs("mujoco-100k", ["frpo"], [env_id], seeds, kwargs, label)
    return specs


def label_of(variant: str) -> str:
    """The learner's name in the aggregates of the study's variant ``variant`` (its rows' label, :func:`setting`)."""
    return learner_label("frpo", "", f"per-state+{variant}")


def pick_default(
    iqm: dict[str, float],
    p_study: dict[str, float],
    p_confirm: dict[str, float],
    variants: list[str],
    where: tuple[str, str] = ("the study's env", "the confirming env"),
    min_p: tuple[float, float] = (MIN_P[STUDY_ENV], MIN_P[CONFIRM_ENV]),
) -> tuple[str | None, dict[str, str], str | None]:
    """
    The study's rule on its aggregates: a variant replaces the base when on the study's env (Hopper-v5) its IQM is
    above the base's and P(variant > base) ≥ 2/3, and on the confirming env (Walker2d-v5) P(variant > base) ≥ 1/2;
    of several, the one with the highest IQM on the study's env. The offline defaults' rule is the same on two
    datasets (benchmarks/offline_protocol.py): ``where`` names the two tasks in the reading, ``min_p`` the least
    P(variant > base) on each.

    :param iqm: variant -> its normalized IQM on the study's env (``"base"`` included), for the variants whose runs
        there have all finished
    :param p_study: variant -> P(variant > base) on the study's env
    :param p_confirm: variant -> P(variant > base) on the confirming env, for the variants run there
    :param variants: every variant of the study, ``"base"`` included
    :return: ``(default, reading, awaiting)``: the variant that is the default (``"base"`` when none passes), or
        ``None`` while the rows cannot decide yet; each variant's reading of the rule; and the variant whose runs on
        the confirming env decide next (``None`` unless the study's env has decided all it can)
    """
    reading: dict[str, str] = {}
    (study, confirm), (p_min_study, p_min_confirm) = where, min_p
    if "base" not in iqm:
        return None, {v: f"waits for the base's runs on {study}" for v in variants if v != "base"}, None
    eps = 1e-9  # P is a share of seed pairs (k/9 with three seeds): 6/9 passes 2/3
    passed = []
    for v in variants:
        if v == "base":
            continue
        if v not in iqm or v not in p_study:
            reading[v] = f"waits for its runs on {study}"
        elif not iqm[v] > iqm["base"]:
            reading[v] = f"fails on {study}: IQM {iqm[v]:.3f} not above the base's {iqm['base']:.3f}"
        elif p_study[v] < p_min_study - eps:
            reading[v] = f"fails on {study}: P(> base) {p_study[v]:.3f} < {p_min_study:.3f}"
        elif v not in p_confirm:
            passed.append(v)
            reading[v] = f"passes on {study}; waits for {confirm}"
        elif p_confirm[v] < p_min_confirm - eps:
            reading[v] = f"passes on {study}, fails on {confirm}: P(> base) {p_confirm[v]:.3f} < {p_min_confirm:.3f}"
        else:
            passed.append(v)
            reading[v] = f"passes on {study} and {confirm}"
    if any(r.startswith("waits") for r in reading.values()):
        return None, reading, None  # a variant still running could pass with the highest IQM
    for v in sorted(passed, key=lambda v: -iqm[v]):
        if v not in p_confirm:
            return None, reading, v  # the best of those passing the study's env decides on the confirming env
        return v, reading, None
    return "base", reading, None


def confirmation_specs(out: str = OUT, seeds: list[int] | None = None) -> list:
    """
    What the rule waits for on its confirming env, read from the rows in ``out`` (the experiment
    ``stability-confirm``): the base and the variant awaited there, on ``seeds`` (default the study's); none once the
    rule has decided, or while the study's env still has runs to go.
    """
    _, awaiting, _, _ = read_study(out, reps=200)  # the rule reads point estimates: few resamples suffice
    return [] if awaiting is None else study_specs(CONFIRM_ENV, seeds or list(range(SEEDS)), ["base", awaiting])


def read_study(
    out: str = OUT, reps: int = 2000, variants: list[str] | None = None, budget: int = SUITES["mujoco-100k"]["steps"]
) -> tuple[str | None, str | None, list[str], tuple]:
    """
    The study's rows in ``out`` read by the rule over ``variants`` (default: all of ``VARIANTS``).

    :return: ``(default, awaiting, lines, inputs)``: :func:`pick_default`'s default and awaited variant, the summary's
        Markdown lines up to the rule's table, and :func:`suite.summary_inputs`' reading of the CSVs
    """
    variants = list(VARIANTS) if variants is None else variants
    inputs = summary_inputs(os.path.join(out, "learning.csv"), os.path.join(out, "random.csv"), budget)
    _, random_returns, envs, scores = inputs
    lines = [
        protocol_line(random_returns, envs, reps)
        + f" With {SEEDS} seeds on one env the IQM trims no run (a quarter of {SEEDS} is under one): it is the mean.",
        "",
    ]
    iqm, p_by_env = {}, {env_id: {} for env_id in (STUDY_ENV, CONFIRM_ENV)}
    names = {label_of(v): v for v in VARIANTS}
    for env_id in envs:
        per_env = {k: v for k, v in scores.items() if len(v.get(env_id, {})) == SEEDS}
        matrices = score_matrices(per_env, random_returns, [env_id])
        if not matrices:
            continue
        results = aggregates(matrices, reps=reps, baseline=BASELINE)
        lines += [f"**{env_id}** (the runs of every variant with {SEEDS} finished seeds):", ""]
        lines += [*aggregate_lines(matrices, reps, BASELINE, "seeds", results), ""]
        points, _, improvement = results
        if env_id == STUDY_ENV:
            iqm = {names[k]: v[0] for k, v in points.items() if k in names}
        if env_id in p_by_env:
            for pair, (p, _) in improvement.items():
                if pair.split(" > ")[0] in names:
                    p_by_env[env_id][names[pair.split(" > ")[0]]] = p
    default, reading, awaiting = pick_default(iqm, p_by_env[STUDY_ENV], p_by_env[CONFIRM_ENV], variants)
    lines += [
        f"The rule (fixed before the rows; benchmarks/stability.py): a variant replaces the base when on {STUDY_ENV} "
        f"its IQM is above the base's and P(variant > base) ≥ 2/3, and on {CONFIRM_ENV} P(variant > base) ≥ 1/2; "
        f"of several, the one with the highest {STUDY_ENV} IQM. "
        + (f"**Its reading: `{default}`**" if default else "**Not decided yet**")
        + (" (no variant passes: the base stays)." if default == "base" else "."),
        "",
        "| variant | the rule |",
        "|---|---|",
        *(f"| {v} | {r} |" for v, r in reading.items()),
    ]
    return default, awaiting, lines, inputs


def write_study_summary(
    out: str = OUT, reps: int = 2000, variants: list[str] | None = None, budget: int = SUITES["mujoco-100k"]["steps"]
) -> str:
    """``summary.md`` and the curves in ``out`` from its CSVs alone: per env, the IQM and mean of each variant with
    their intervals and P(variant > base); the rule's reading; whether each run kept its gains."""
    _, _, lines, (rows, random_returns, envs, scores) = read_study(out, reps, variants, budget)
    return finish_summary(lines, rows, scores, envs, random_returns, budget, out)


def decided_setting(out: str = OUT) -> str:
    """The variant the rule has made the default (the suite's ``--setting decided``); an error while undecided."""
    default, awaiting, _, _ = read_study(out, reps=200)  # the rule reads point estimates: few resamples suffice
    if default is None:
        wait = f"{awaiting} on {CONFIRM_ENV} (python -m benchmarks run stability-confirm)" if awaiting else "its runs"
        raise SystemExit(f"the stability study has not decided yet: it waits for {wait}")
    return default
