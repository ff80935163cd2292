"""Every committed summary is what its CSVs give today (issue #44): a summary left stale by new rows fails here."""

from __future__ import annotations

import os

import pytest

from benchmarks.summaries import SUMMARIES, stale


@pytest.mark.parametrize("name", sorted(SUMMARIES))
def test_the_committed_summary_is_its_csvs_regenerated(name):
    assert stale([name]) == {}, f"run: python -m benchmarks.summaries {name} (then commit the summary with its rows)"


def test_the_answer_box_has_five_lines_each_linking_to_its_section():
    """The Results page opens with the answer (issue #47): five lines or fewer, each with its section's link (the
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


def test_the_answer_names_issue_45_s_runs_and_reads_the_target_once_all_seeds_are_in():
    from benchmarks.answer import awr_parts

    b, a = "FRPO pearson [awr-recipe]", "FRPO kl [awr-recipe+td-lambda]"
    runs = {("Hopper-v5", b): {}, ("Hopper-v5", a): {}}
    two = awr_parts(runs, {("Hopper-v5", b): {1: 2500.0, 2: 1500.0}, ("Hopper-v5", a): {1: 3359.0}})
    assert two == [
        "AWR itself in FRPO (KL, AWR's advantage) 3359 (1 of 3 seeds)",
        "Algorithm 1 as written (Pearson, Eq. 32) on AWR's recipe 2000 ± 707 (2 of 3 seeds)",
    ]
    three = awr_parts(runs, {("Hopper-v5", b): {1: 2500.0, 2: 1500.0, 3: 1700.0}})
    assert three == [
        "AWR itself in FRPO (KL, AWR's advantage): running",
        "Algorithm 1 as written (Pearson, Eq. 32) on AWR's recipe 1900 ± 529 (3 of 3 seeds), **misses** the paper's "
        "mean minus one std (2008) by 108",
    ]


def test_every_table_gives_the_sample_std_and_one_seed_without_a_spread():
    """``mean_sd``, the spread of every generated table: the sample std (ddof=1), which for three seeds is
    sqrt(3/2) times the population std; one seed has no spread to show, and can say its n."""
    import numpy as np

    from benchmarks._common import mean_sd

    assert mean_sd([333.0, 617.0, 465.0]) == "472 ± 142"  # the population std would be 116
    assert mean_sd(np.array([14.9, 13.7, 15.7]), 1) == "14.8 ± 1.0"
    assert mean_sd([1055.0]) == "1055" and mean_sd([1055.0], show_n=True) == "1055 (n = 1)"
    assert mean_sd([3359.0, 3405.0, 3287.0], show_n=True) == "3350 ± 59 (n = 3)"
    assert mean_sd([]) == ""
