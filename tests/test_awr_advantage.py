"""AWR's advantage (issue #45): TD(λ) returns and z-scored advantages, against values computed by hand."""

from __future__ import annotations

import pytest
import torch as th

from sb3_frpo.common.objectives import td_lambda_returns, z_scored_advantages


def column(*values: float) -> th.Tensor:
    return th.tensor(values, dtype=th.float64).unsqueeze(1)


def test_td_lambda_returns_by_hand_truncated_and_failed():
    rewards, continues = column(1, 2, 3), column(1, 1, 0)
    # γ = 0.5, λ = 0.5, V(s1) = 10, V(s2) = 20, V(s3) = 30 (a time limit: bootstrapped)
    # R2 = 3 + .5·30 = 18; R1 = 2 + .5·(20·.5 + .5·18) = 11.5; R0 = 1 + .5·(10·.5 + .5·11.5) = 6.375
    truncated = td_lambda_returns(rewards, column(10, 20, 30), continues, 0.5, 0.5)
    assert truncated.flatten().tolist() == pytest.approx([6.375, 11.5, 18.0])
    # the same path ending in a failure: V(s3) = 0. R2 = 3; R1 = 2 + .5·(10 + 1.5) = 7.75; R0 = 1 + .5·(5 + 3.875)
    failed = td_lambda_returns(rewards, column(10, 20, 0), continues, 0.5, 0.5)
    assert failed.flatten().tolist() == pytest.approx([5.4375, 7.75, 3.0])


def test_td_lambda_returns_reset_at_episode_ends_and_run_per_column():
    # column 0: an episode of one step that failed, then an open one of two steps; column 1: one open episode
    rewards = th.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]], dtype=th.float64)
    next_values = th.tensor([[0.0, 4.0], [5.0, 4.0], [6.0, 4.0]], dtype=th.float64)
    continues = th.tensor([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0]], dtype=th.float64)
    returns = td_lambda_returns(rewards, next_values, continues, 0.9, 1.0)  # λ = 1: Monte-Carlo, bootstrapped
    assert returns[:, 0].tolist() == pytest.approx([1.0, 2 + 0.9 * (3 + 0.9 * 6), 3 + 0.9 * 6])
    assert returns[:, 1].tolist() == pytest.approx([1 + 0.9 * (1 + 0.9 * (1 + 0.9 * 4)), 1 + 0.9 * (1 + 0.9 * 4), 4.6])
    one_step = td_lambda_returns(rewards, next_values, continues, 0.9, 0.0)  # λ = 0: r + γV(s')
    assert th.allclose(one_step, rewards + 0.9 * next_values)


def test_z_scored_advantages_by_hand():
    returns, values = th.tensor([3.0, 1.0, 2.0, 6.0]), th.tensor([1.0, 1.0, 1.0, 1.0])
    adv = th.tensor([2.0, 0.0, 1.0, 5.0])  # mean 2, population std sqrt((0 + 4 + 1 + 9) / 4) = sqrt(3.5)
    expected = (adv - 2.0) / (3.5**0.5 + 1e-5)
    assert th.allclose(z_scored_advantages(returns, values), expected)
    assert float(z_scored_advantages(returns, values).mean()) == pytest.approx(0.0, abs=1e-7)
