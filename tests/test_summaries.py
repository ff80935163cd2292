"""Every committed summary is what its CSVs give today: a summary left stale by new rows fails here."""

from __future__ import annotations

import os

import numpy as np
import pytest

from benchmarks.summaries import SUMMARIES, stale


@pytest.mark.parametrize("name", sorted(SUMMARIES))
def test_the_committed_summary_is_its_csvs_regenerated(name):
    assert stale([name]) == {}, f"run: python -m benchmarks.summaries {name} (then commit the summary with its rows)"


def test_the_answer_box_has_five_lines_each_linking_to_its_section():
    """The Results page opens with the answer: five lines or fewer, each with its section's link (the
    committed box; the test above holds it to the CSVs)."""
    from benchmarks.answer import RESULTS

    with open(os.path.join(RESULTS, "answer", "answer.md")) as f:
        items = [line for line in f.read().splitlines() if line.startswith("- ")]
    assert 1 <= len(items) <= 5, items
    for line in items:
        assert "](results_" in line, line
    with open(os.path.join(os.path.dirname(RESULTS), "results.md")) as f:
        first_screen = f.read()[:600]
    assert "{include} results/answer/answer.md" in first_screen


def test_the_results_page_opens_in_under_250_words():
    """The Results page's opening, its answer box included, as a reader sees it before the first section: under
    250 words (link targets and the box's directive lines are not read)."""
    import re

    from benchmarks.answer import RESULTS

    with open(os.path.join(os.path.dirname(RESULTS), "results.md")) as f:
        opening = f.read().split("\n## ", 1)[0]
    with open(os.path.join(RESULTS, "answer", "answer.md")) as f:
        opening = opening.replace("```{include} results/answer/answer.md\n```", f.read())
    opening = re.sub(r"\]\([^)]*\)", "]", opening)  # a link's target
    opening = re.sub(r"^(:::|:class:|```).*$", "", opening, flags=re.M)
    words = len(opening.split())
    assert words < 250, f"the Results page opens with {words} words before its first section"


def test_the_answer_reads_table_2_per_env_pearson_against_awr_paired_and_the_controls(tmp_path):
    """The box's Table 2 line from rows alone: per env Pearson minus AWR itself (paired where two or more seeds are
    in both, the interval checked here against scipy's t; one seed's difference; the scores where no seed is in
    both), another divergence's run, a control against the recipe, nothing of unfinished runs."""
    import csv

    from scipy import stats

    from benchmarks.answer import table2_line

    scores = {
        ("pearson", "awr-recipe", "Hopper-v5"): {1: 2500.0, 2: 1500.0, 3: 1700.0},
        ("kl", "awr-recipe+td-lambda", "Hopper-v5"): {1: 3000.0, 2: 1000.0, 3: 2600.0},
        ("pearson", "awr-recipe+uniform-weights", "Hopper-v5"): {1: 50.0, 2: 60.0, 3: 40.0},
        ("pearson", "awr-recipe+state-weights", "Hopper-v5"): {1: 30.0, 2: 20.0},  # two seeds: not in the box
        ("neyman", "awr-recipe", "Hopper-v5"): {1: 2000.0},
        ("reverse_kl", "awr-recipe", "Hopper-v5"): {1: 2400.0, 2: 1600.0, 3: 1800.0},
        ("pearson", "awr-recipe", "Walker2d-v5"): {1: 600.0},
        ("kl", "awr-recipe+td-lambda", "Walker2d-v5"): {1: 900.0, 2: 800.0},
        ("pearson", "awr-recipe", "Ant-v5"): {2: 700.0},
        ("kl", "awr-recipe+td-lambda", "Ant-v5"): {1: 900.0},
        ("pearson", "awr-recipe+no-contact-forces", "Humanoid-v5"): {1: 500.0, 2: 600.0},
        ("kl", "awr-recipe+td-lambda+no-contact-forces", "Humanoid-v5"): {1: 600.0, 2: 650.0},
    }
    fields = ["commit", "algo", "divergence", "variant", "env", "seed", "step", "mean_return", "std_return", "wall_s"]
    with open(tmp_path / "learning.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fields)
        writer.writeheader()
        for (divergence, variant, env), seeds in scores.items():
            for seed, score in seeds.items():
                for step in range(960_000, 1_000_001, 10_000):  # the last 5 evaluations, each at the score
                    writer.writerow(dict(commit="c", algo="frpo", divergence=divergence, variant=variant, env=env,
                                         seed=seed, step=step, mean_return=score, std_return=0, wall_s=1))  # fmt: skip
        # a run short of 1M is no score
        writer.writerow(dict(commit="c", algo="frpo", divergence="kl", variant="awr-recipe+td-lambda",
                             env="HalfCheetah-v5", seed=1, step=500_000, mean_return=1, std_return=0, wall_s=1))  # fmt: skip
    line = table2_line(str(tmp_path))
    half = stats.t.ppf(0.975, 2) * np.std([-500, 500, -900], ddof=1) / np.sqrt(3)
    interval = f"[{-300 - half:+.0f}, {-300 + half:+.0f}]"
    assert "1M steps, n = 3 unless named;" in line
    assert f"Hopper -300 {interval};" in line  # the campaign's three seeds: no count named
    assert "Walker2d -300 (seed 1);" in line  # one seed in common: its difference, no test
    assert "Ant 700 (n = 1) vs 900 (n = 1);" in line  # no seed in common: the scores
    half = stats.t.ppf(0.975, 1) * np.std([-100, -50], ddof=1) / np.sqrt(2)
    assert f"Humanoid -75 [{-75 - half:+.0f}, {-75 + half:+.0f}] (n = 2);" in line  # not the campaign's count: named
    assert "Pearson ahead on 0 of 2;" in line
    half = stats.t.ppf(0.975, 2) * np.std([-100, 100, 100], ddof=1) / np.sqrt(3)  # reverse KL minus the recipe
    reverse_kl = f"reverse_kl +33 [{100 / 3 - half:+.0f}, {100 / 3 + half:+.0f}]"
    assert f"the other divergences on Hopper minus the recipe: {reverse_kl}; neyman -500 (seed 1);" in line
    assert "hellinger" not in line
    assert "Hopper controls minus the recipe: w ≡ 1 -1850 [" in line and "w of b(s)" not in line
    assert "HalfCheetah" not in line and "paper mode" not in line
    assert line.endswith("(results_online.md#table-2-on-awr-s-recipe-with-awr-beside-each-cell-and-the-controls)")


def test_every_table_gives_the_sample_std_and_one_seed_without_a_spread():
    """``mean_sd``, the spread of every generated table: the sample std (ddof=1), which for three seeds is
    sqrt(3/2) times the population std; one seed has no spread to show, and can say its n."""
    from benchmarks._common import mean_sd

    assert mean_sd([333.0, 617.0, 465.0]) == "472 ± 142"  # the population std would be 116
    assert mean_sd(np.array([14.9, 13.7, 15.7]), 1) == "14.8 ± 1.0"
    assert mean_sd([1055.0]) == "1055" and mean_sd([1055.0], show_n=True) == "1055 (n = 1)"
    assert mean_sd([3359.0, 3405.0, 3287.0], show_n=True) == "3350 ± 59 (n = 3)"
    assert mean_sd([]) == ""


def test_the_readings_table_gives_the_within_state_correlation_at_its_points_and_over_the_last_five():
    """The readings table's within-state column: the reading at 100k and 300k, then the mean of the last 5."""
    from benchmarks.paper_table_report import READINGS, readings_table

    base = {"algo": "frpo", "divergence": "pearson", "variant": "awr-recipe", "env": "Ant-v5", "seed": "1"}
    steps = range(100_000, 1_000_001, 100_000)
    rows = [
        {**base, "step": str(step), **{name: "0.5" for name in READINGS}, "within_state_return_corr": str(step / 1e6)}
        for step in steps
    ]
    header, _rule, line = readings_table(rows).strip().splitlines()[-3:]
    cells = dict(zip(header.strip("|").split(" | "), line.strip("|").split(" | "), strict=True))
    assert cells["within_state_return_corr"].strip() == "0.10 / 0.30 / 0.80"  # (0.6 + ... + 1.0) / 5
    assert cells["between_state_share"].strip() == "0.50 / 0.50 / 0.50"
