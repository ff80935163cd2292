"""Every committed summary is what its CSVs give today (issue #44): a summary left stale by new rows fails here."""

from __future__ import annotations

import os
import sys

import pytest

BENCH = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks")
sys.path.insert(0, BENCH)

from summaries import SUMMARIES, stale  # noqa: E402


@pytest.mark.parametrize("name", sorted(SUMMARIES))
def test_the_committed_summary_is_its_csvs_regenerated(name):
    assert stale([name]) == {}, f"run: python benchmarks/summaries.py {name} (then commit the summary with its rows)"
