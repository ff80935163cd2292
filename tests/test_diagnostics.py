"""The replay step's readings (sb3_frpo.common.diagnostics): hand-computed values, and the runner's CSV."""

from __future__ import annotations

import math

import pytest
import torch as th

from benchmarks.runner import STEP_DIAG_FIELDS, RunSpec, read_rows, run_one, step_diag_path
from sb3_frpo.common.diagnostics import between_state_share, correlation, share_at_bounds


def test_correlation_by_hand():
    x = th.tensor([1.0, 2.0, 3.0, 4.0])
    assert correlation(x, 2 * x + 1) == pytest.approx(1.0)
    assert correlation(x, -x) == pytest.approx(-1.0)
    # centred x = (-1.5, -0.5, 0.5, 1.5), y = (1, -1, -1, 1): Σ dx·dy = 0
    assert correlation(x, th.tensor([1.0, -1.0, -1.0, 1.0])) == pytest.approx(0.0, abs=1e-12)
    # y = (0, 0, 1, 0): dy = (-.25, -.25, .75, -.25); Σ dx·dy = 0.5; Σ dx² = 5, Σ dy² = 0.75
    assert correlation(x, th.tensor([0.0, 0.0, 1.0, 0.0])) == pytest.approx(0.5 / math.sqrt(5 * 0.75))
    assert math.isnan(correlation(x, th.ones(4)))
    with pytest.raises(ValueError, match="one length, got 4 and 3"):
        correlation(x, th.ones(3))


def test_between_state_share_by_hand():
    b = th.tensor([[1.0], [-1.0], [1.0], [-1.0]])  # Var(b) = 1
    within = th.tensor([[1.0], [1.0], [-1.0], [-1.0]])  # Var = 1
    assert between_state_share(b + within, b) == pytest.approx(0.5)
    assert between_state_share(b + 3 * within, b) == pytest.approx(1 / 10)  # 1 / (1 + 9)
    assert between_state_share(within, th.zeros_like(within)) == 0.0  # a V that is the policy's value
    assert between_state_share(b, b) == 1.0  # the advantage ranks states only
    assert between_state_share(b + 5.0, b) == pytest.approx(1.0)  # a constant offset is no variance
    with pytest.raises(ValueError, match=r"one shape, got \(4, 1\) and \(4,\)"):
        between_state_share(b, b.flatten())


def test_share_at_bounds_by_hand():
    actions = th.tensor([[1.0, 0.5], [-1.2, 0.9995]])  # on, inside, beyond, within the tolerance
    assert share_at_bounds(actions) == 0.75
    assert share_at_bounds(actions, tolerance=0.0) == 0.5
    assert share_at_bounds(th.zeros(3, 2)) == 0.0
    with pytest.raises(ValueError, match="tolerance must be in"):
        share_at_bounds(actions, tolerance=1.0)


@pytest.mark.parametrize("policy_actions, written", [("replay", True), ("policy", False)])
def test_the_runner_writes_the_replay_step_s_readings(tmp_path, policy_actions, written):
    """A replay-step run writes one reading per evaluation beside its diagnostics; the per-state step has no V."""
    spec = RunSpec(
        algo="frpo",
        env="Pendulum-v1",
        seed=0,
        steps=300,
        eval_freq=100,
        eval_episodes=1,
        checkpoint_freq=100,
        divergence="pearson",
        variant="test",
        kwargs={"learning_starts": 50, "batch_size": 32, "policy_actions": policy_actions},
    )
    diag_path = str(tmp_path / "diag.csv")
    run_one(spec, str(tmp_path / "rows.csv"), diag_path, str(tmp_path / "runs"))
    rows = read_rows(step_diag_path(diag_path))
    if not written:
        assert rows == []
        return
    assert [int(r["step"]) for r in rows] == [100, 200, 300]
    assert list(rows[0]) == STEP_DIAG_FIELDS
    # no episode of Pendulum-v1 (200 steps) has ended at step 100: no return is known, the correlation is NaN;
    # at step 300 the first episode's 200 returns are known
    assert math.isnan(float(rows[0]["weight_return_corr"])) and not math.isnan(float(rows[-1]["weight_return_corr"]))
    for r in rows[-1:]:
        assert -1.0 <= float(r["weight_return_corr"]) <= 1.0
        assert 0.0 <= float(r["between_state_share"]) <= 1.0
        assert 0.0 <= float(r["mean_action_at_bounds"]) <= 1.0
