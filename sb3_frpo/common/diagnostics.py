"""
Readings of a policy step's state for the benchmarks' evaluations: pure functions of tensors, no agent.

None of these enters an objective; they say what the replay step's weights respond to:

- :func:`correlation`: Pearson's correlation, here of the weights with ``G − V`` (the Monte-Carlo return minus the
  value: what an advantage should track);
- :func:`between_state_share`: the share of an advantage's variance that belongs to the state rather than the
  action (ours, docs/objective.md, "Readings of the replay step");
- :func:`share_at_bounds`: the share of action components at or beyond the bounds of ``[-1, 1]``.
"""

from __future__ import annotations

import torch as th

__all__ = ["between_state_share", "correlation", "share_at_bounds"]


def correlation(x: th.Tensor, y: th.Tensor) -> float:
    """
    Pearson's correlation of two samples of the same length (flattened); NaN where either is constant.

    :param x: shape ``(B,)`` or ``(B, 1)``
    :param y: same number of elements
    """
    x, y = x.detach().double().flatten(), y.detach().double().flatten()
    if x.numel() != y.numel():
        raise ValueError(f"correlation needs samples of one length, got {x.numel()} and {y.numel()}")
    dx, dy = x - x.mean(), y - y.mean()
    denominator = th.sqrt((dx * dx).sum() * (dy * dy).sum())
    if x.numel() < 2 or float(denominator) == 0.0:
        return float("nan")
    return float((dx * dy).sum() / denominator)


def between_state_share(advantages: th.Tensor, state_parts: th.Tensor) -> float:
    """
    The between-state share of an advantage's variance (ours): with ``b(s)`` the part of ``A(s, a)`` that depends on
    the state alone (here ``E_{a~π}[min_i Q̂_i(s, a)] − V(s)``: zero for a ``V`` that is the policy's value),
    ``Var(b) / (Var(b) + Var(A − b))``, in [0, 1]. 0: the weights rank actions within each state; 1: they only rank
    states, which a weighted regression reads as "imitate the actions of the states V underestimates".

    :param advantages: ``A(s, a)`` at the batch's actions, shape ``(B, 1)``
    :param state_parts: ``b(s)`` at the batch's states, same shape
    """
    if advantages.shape != state_parts.shape:
        raise ValueError(
            f"advantages and state_parts need one shape, got {tuple(advantages.shape)} and {tuple(state_parts.shape)}"
        )
    a, b = advantages.detach().double().flatten(), state_parts.detach().double().flatten()
    between, within = b.var(unbiased=False), (a - b).var(unbiased=False)
    total = between + within
    return float("nan") if float(total) == 0.0 else float(between / total)


def share_at_bounds(actions: th.Tensor, tolerance: float = 1e-3) -> float:
    """
    The share of action components at or beyond the bounds of the scaled action space ``[-1, 1]``:
    ``|a_d| ≥ 1 − tolerance`` (an unclipped action beyond a bound counts: the env clips it onto the bound).

    :param actions: scaled actions, shape ``(B, d)``
    :param tolerance: how close to a bound counts as on it, in [0, 1)
    """
    if not 0.0 <= tolerance < 1.0:
        raise ValueError(f"tolerance must be in [0, 1), got {tolerance!r}")
    if actions.numel() == 0:
        raise ValueError("share_at_bounds needs at least one action")
    return float((actions.detach().abs() >= 1.0 - tolerance).double().mean())
