"""V's objectives, the online/offline axis of the replay step (sb3_frpo.common.value_objectives)."""

from __future__ import annotations

from types import SimpleNamespace

import torch as th
from torch import nn

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.common.objectives import expectile_loss
from sb3_frpo.common.value_objectives import ExpectileValue, MonteCarloValue, ValueObjective


class SumOfObservations(nn.Module):
    def forward(self, obs: th.Tensor) -> th.Tensor:
        return obs.sum(dim=1, keepdim=True)


def test_monte_carlo_targets_bootstrap_the_truncated_rows_by_hand():
    # two rows; row 1's episode was truncated: its return gains γ^k·V̂(s_{T+1}) = 0.5·(3 + 4)
    data = SimpleNamespace(
        next_observations=th.tensor([[1.0, 1.0], [2.0, 0.0]]),
        bootstrap_observations=th.tensor([[3.0, 4.0]]),
        rewards=th.zeros(2, 1),
        returns=th.tensor([[10.0], [20.0]]),
        bootstrap_rows=th.tensor([1]),
        bootstrap_discounts=th.tensor([[0.5]]),
        returns_mask=th.ones(2, 1),
    )
    targets = MonteCarloValue().targets(SumOfObservations(), data)
    assert targets.next_values.flatten().tolist() == [2.0, 2.0]
    assert targets.value_targets.flatten().tolist() == [10.0, 23.5]
    # Eq. (33): the masked mean of squares; AWR's units: 0.5·((G − V)/s)²
    values = th.tensor([[9.0], [23.5]])
    assert float(MonteCarloValue().loss(values, th.zeros(2, 2), targets)) == 0.5  # (1 + 0) / 2
    assert float(MonteCarloValue(value_output_scale=2.0).loss(values, th.zeros(2, 2), targets)) == 0.0625


def test_expectile_value_is_eq_35_on_the_smaller_target_critic():
    values, q = th.tensor([[1.0], [2.0]]), th.tensor([[3.0, 0.0], [1.0, 4.0]])
    expected = expectile_loss(th.tensor([[0.0 - 1.0], [1.0 - 2.0]]), 0.7)
    assert th.equal(ExpectileValue(0.7).loss(values, q, None), expected)


class NoValueLoss(ValueObjective):
    """A user's objective: V is not trained at all."""

    def loss(self, values, q_targets, targets):
        return 0.0 * values.sum()


class FRPOWithoutValueLoss(FRPO):
    def _value_objective(self) -> ValueObjective:
        return NoValueLoss()


def test_the_replay_step_composes_with_any_value_objective():
    """The replay step takes V's targets and loss from the algorithm's objective, not from the algorithm's methods."""
    kwargs = dict(policy_actions="replay", learning_starts=50, batch_size=32, buffer_size=1000, seed=0)
    model = FRPOWithoutValueLoss("MlpPolicy", "Pendulum-v1", **kwargs)
    assert isinstance(model.value_objective, NoValueLoss)
    before = [p.detach().clone() for p in model.value_net.parameters()]
    model.learn(450)  # two of Pendulum-v1's 200-step episodes ended: their returns are known (Eq. 33)
    assert all(th.equal(a, b) for a, b in zip(before, model.value_net.parameters(), strict=True))
    trained = FRPO("MlpPolicy", "Pendulum-v1", **kwargs)
    start = [p.detach().clone() for p in trained.value_net.parameters()]
    trained.learn(450)
    assert not all(th.equal(a, b) for a, b in zip(start, trained.value_net.parameters(), strict=True))
    assert isinstance(trained.value_objective, MonteCarloValue)


def test_offline_frpo_builds_its_expectile_objective_from_its_argument():
    from sb3_frpo.datasets import collect

    model = OfflineFRPO("MlpPolicy", None, dataset=collect("Pendulum-v1", "random", 50, seed=0), expectile=0.9, seed=0)
    assert isinstance(model.value_objective, ExpectileValue) and model.value_objective.expectile == 0.9
