"""
rliable's aggregate metrics (Agarwal et al., 2021, "Deep RL at the Edge of the Statistical Precipice"), the same
numbers computed without SciPy's per-call argument handling.

rliable's stratified bootstrap calls its metric once per resample (2000 resamples per interval here). Its
``aggregate_iqm`` is SciPy's ``trim_mean`` and its ``probability_of_improvement`` SciPy's ``mannwhitneyu`` per task;
on the few runs of a summary each call is about a millisecond of SciPy's input checks (``_axis_nan_policy``) around
microseconds of arithmetic, so a summary's intervals took most of a minute. The functions below return the same
floats as rliable's: the IQM by trim_mean's own steps in its order, P(X > Y) by counting the U statistic pair by pair
instead of from ranks (a sum of half-integers, exact in float64 either way, then the same division and mean);
``tests/test_metrics.py`` holds them equal, ties included. They are passed to rliable's own
``get_interval_estimates``, which does the resampling.
"""

from __future__ import annotations

import numpy as np


def iqm(scores: np.ndarray) -> float:
    """
    The interquartile mean over runs × tasks: rliable's ``aggregate_iqm``, SciPy's ``trim_mean(scores, 0.25,
    axis=None)``: the lowest and highest quarter of the flattened scores dropped (rounded down), the rest averaged.

    :param scores: ``(runs, tasks)``
    """
    flat = np.asarray(scores).ravel()
    low = int(0.25 * flat.size)
    high = flat.size - low
    part = np.partition(flat, (low, high - 1))  # trim_mean's partition, so the kept values are summed in its order
    return np.mean(part[low:high])


def probability_of_improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """
    P(X > Y) averaged over tasks: rliable's ``probability_of_improvement``. Per task, the Mann-Whitney U statistic of X
    over Y divided by ``n_x * n_y``, i.e. the share of (x, y) pairs with ``x > y``, a tie counting one half (0.5 where
    the two columns are equal, as rliable has it); with a NaN among the scores, rliable's own function (SciPy's NaN
    policy) answers.

    :param scores_x: ``(runs_x, tasks)``
    :param scores_y: ``(runs_y, tasks)``
    """
    x, y = np.asarray(scores_x), np.asarray(scores_y)
    if np.isnan(x).any() or np.isnan(y).any():
        from rliable import metrics

        return metrics.probability_of_improvement(x, y)
    per_task = []
    for task in range(x.shape[1]):
        a, b = x[:, task], y[:, task]
        if np.array_equal(a, b):
            per_task.append(0.5)
            continue
        greater = np.count_nonzero(a[:, None] > b[None, :])
        ties = np.count_nonzero(a[:, None] == b[None, :])
        per_task.append((greater + 0.5 * ties) / (a.size * b.size))  # U / (n_x n_y); U's half-integers are exact
    return np.mean(per_task)
