"""
V's objective in Algorithm 1's step (line 12) and the critics' bootstrap ``V̂(s')`` (Eq. 34): the axis on which FRPO
online and OfflineFRPO differ, an object of its own beside the policy step, so that the replay step composes
with either without calling back into its algorithm:

- :class:`MonteCarloValue` (FRPO online): V regresses on the Monte-Carlo return, Eq. (33), bootstrapped from V̂ where
  an episode was truncated; in AWR's value units with ``value_output_scale``;
- :class:`ExpectileValue` (OfflineFRPO): V by the expectile loss on ``min_i Q̂_i(s, a) − V(s)``, Eq. (35) (IQL).

Each algorithm builds its own in ``_setup_model`` from its arguments (nothing of it is saved: it is rebuilt on load).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch as th
from torch import nn

from sb3_frpo.common.objectives import advantage, expectile_loss, monte_carlo_value_loss, scaled_value_loss
from sb3_frpo.common.utils import concat_obs

__all__ = ["ExpectileValue", "MonteCarloValue", "Targets", "ValueObjective"]


class Targets(NamedTuple):
    """The no-grad regression targets of one batch (``PolicyStep.targets``, from :meth:`ValueObjective.targets`)."""

    #: the bootstrap value of s' in the critics' target ``r + γ(1 - done)·next_value`` (Eq. 34), ``(B, 1)``
    next_values: th.Tensor
    #: V's regression target where it has one (the Monte-Carlo return of Eq. 33), ``(B, 1)``, else None
    value_targets: th.Tensor | None = None
    #: 1 where ``value_targets`` is known, ``(B, 1)``, else None
    value_mask: th.Tensor | None = None
    #: the batch's advantages where the step takes them from the data (AWR's, ``ReplayStep(advantage="td_lambda")``),
    #: ``(B, 1)``; None: the step forms them itself (Eq. 32)
    advantages: th.Tensor | None = None


class ValueObjective:
    """V's targets and loss for the replay step (the per-state step has no V and uses neither)."""

    #: whether :meth:`loss` reads the target critics' ``Q̂_i(s, a)`` (a step may skip that forward where it does not)
    reads_q_targets: bool = True

    def targets(self, value_target: nn.Module, data: Any) -> Targets:
        """The batch's no-grad targets: ``V̂(s')`` for the critics (Eq. 34), and V's own target where it has one."""
        with th.no_grad():
            return Targets(value_target(data.next_observations))

    def loss(self, values: th.Tensor, q_targets: th.Tensor | None, targets: Targets) -> th.Tensor:
        """V's loss (Algorithm 1, line 12) from ``V(s)``, every target critic's ``Q̂_i(s, a)`` and the targets."""
        raise NotImplementedError


class MonteCarloValue(ValueObjective):
    """
    FRPO online: V regresses on the Monte-Carlo return ``G(s)``, Eq. (33) (or on AWR's R^λ, where the replay step
    puts it in the targets' place).

    :param value_output_scale: AWR's value units ``s`` (``policy_kwargs``): the loss ``0.5·E[((G − V)/s)²]``
        (xbpeng/awr, awr_agent.py, ``_build_losses``); None: Eq. (33) as written
    """

    reads_q_targets = False

    def __init__(self, value_output_scale: float | None = None):
        self.value_output_scale = None if value_output_scale is None else float(value_output_scale)

    def targets(self, value_target: nn.Module, data: Any) -> Targets:
        """
        ``V̂(s')`` for the critics (Eq. 34) and the Monte-Carlo return ``G(s)`` for V (Eq. 33): the stored reward sum,
        plus ``γ^(T-t+1)·V̂(s_{T+1})`` where the episode was truncated, with one forward of V̂ for the B rows of s' and
        the K truncated rows' s_{T+1}.
        """
        with th.no_grad():
            all_values = value_target(concat_obs(data.next_observations, data.bootstrap_observations))
            n = data.rewards.shape[0]
            next_values, bootstrap_values = all_values[:n], all_values[n:]
            returns = data.returns.index_add(0, data.bootstrap_rows, data.bootstrap_discounts * bootstrap_values)
        return Targets(next_values, returns, data.returns_mask)

    def loss(self, values: th.Tensor, q_targets: th.Tensor | None, targets: Targets) -> th.Tensor:
        assert targets.value_targets is not None
        if self.value_output_scale is not None:  # AWR's critic loss on normalized values
            return scaled_value_loss(values, targets.value_targets, self.value_output_scale, targets.value_mask)
        return monte_carlo_value_loss(values, targets.value_targets, targets.value_mask)  # Eq. (33)


class ExpectileValue(ValueObjective):
    """
    OfflineFRPO: V by the expectile loss on ``min_i Q̂_i(s, a) − V(s)``, Eq. (35) (IQL, Kostrikov et al., 2022).

    :param expectile: ρ in (0, 1) (IQL: 0.7)
    """

    def __init__(self, expectile: float):
        self.expectile = float(expectile)

    def loss(self, values: th.Tensor, q_targets: th.Tensor | None, targets: Targets) -> th.Tensor:
        assert q_targets is not None
        return expectile_loss(advantage(q_targets, values), self.expectile)  # Eq. (35)
