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
