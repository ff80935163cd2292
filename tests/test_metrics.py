"""The summaries' IQM and P(X > Y) are rliable's to the last bit, ties and equal columns included."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rliable import metrics

from benchmarks._metrics import iqm, probability_of_improvement


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 7), st.integers(1, 4), st.data())
def test_iqm_is_rliables(runs, tasks, data):
    # scores on a coarse grid (ties, as rounded returns give), shifted so that their sums round
    grid = st.integers(-4, 4).map(lambda k: k * 0.25)
    scores = np.array([[data.draw(grid) for _ in range(tasks)] for _ in range(runs)]) + data.draw(st.floats(-1e3, 1e3))
    assert iqm(scores) == metrics.aggregate_iqm(scores)


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 6), st.integers(1, 6), st.integers(1, 4), st.data())
def test_probability_of_improvement_is_rliables(runs_x, runs_y, tasks, data):
    def matrix(runs):
        return np.array([[data.draw(st.sampled_from([-1.0, 0.0, 0.3, 1.0, 2.5])) for _ in range(tasks)] for _ in range(runs)])

    x, y = matrix(runs_x), matrix(runs_y)
    assert probability_of_improvement(x, y) == metrics.probability_of_improvement(x, y)
    assert probability_of_improvement(x, x) == metrics.probability_of_improvement(x, x) == 0.5


@pytest.mark.parametrize("seed", range(5))
def test_on_continuous_scores_both_agree_with_rliable(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.normal(0.5, 0.3, size=(5, 4)), rng.normal(0.4, 0.3, size=(5, 4))
    assert iqm(x) == metrics.aggregate_iqm(x)
    assert probability_of_improvement(x, y) == metrics.probability_of_improvement(x, y)
    assert probability_of_improvement(y, x) == pytest.approx(1 - probability_of_improvement(x, y))


def test_a_nan_score_is_left_to_rliable():
    x = np.array([[0.1, np.nan], [0.3, 0.2]])
    y = np.array([[0.0, 0.1], [0.2, 0.4]])
    ours, theirs = probability_of_improvement(x, y), metrics.probability_of_improvement(x, y)
    assert np.isnan(ours) == np.isnan(theirs)
    if not np.isnan(theirs):
        assert ours == theirs
