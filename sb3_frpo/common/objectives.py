"""
The pure math of fRPO: advantages, clipping, regression weights, the four losses and the λ update.

Every function acts on tensors, holds no state and builds no agent, so each can be tested with hand-computed
values. Shapes: ``B`` is the mini-batch size; value-like tensors are ``(B, 1)`` or ``(B,)``, consistently within a
call. ``FRPO.train()`` and ``OfflineFRPO.train()`` only sample, call these, step optimizers and log.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch as th

from sb3_frpo.divergences import AlphaDivergence, Divergence, domain_clip_side, get_divergence

#: Default clip margin ε below an upper domain bound, where (f*)' diverges (a prototype of Algorithm 1 written before
#: this package, Pendulum-v1: 1e-2 and 1e-3 behaved alike online, 1e-1 left too little weight on the best actions).
DEFAULT_CLIP_MARGIN = 1e-2
#: AWR caps exp(A/τ) at 20 (Peng et al., 2019, xbpeng/awr); the online default.
AWR_MAX_WEIGHT = 20.0
#: IQL caps exp(β·A) at 100 (Kostrikov et al., 2022; CORL's EXP_ADV_MAX); the offline default.
IQL_MAX_WEIGHT = 100.0


class Weights(NamedTuple):
    """Output of :func:`regression_weights`."""

    #: ``(f*)'(clip(y))`` capped at ``max_weight``; carries no gradient.
    weights: th.Tensor
    #: ``y = (A - λ)/τ`` before clipping.
    y: th.Tensor
    #: Fraction of the batch whose ``y`` was clipped into the domain (C in Eq. 31), a 0-dim tensor.
    clip_ratio: th.Tensor
    #: Fraction of the batch whose weight hit ``max_weight``, a 0-dim tensor.
    capped_ratio: th.Tensor


def advantage(q_target_values: th.Tensor, values: th.Tensor) -> th.Tensor:
    """
    Eq. (32): ``A(s, a) = min_i Q̂_i(s, a) - V(s)``.

    :param q_target_values: target critics' values, shape ``(B, n_critics)``
    :param values: ``V(s)``, shape ``(B, 1)``
    :return: advantages, shape ``(B, 1)``
    """
    return q_target_values.min(dim=1, keepdim=True).values - values  # Eq. (32)


def matching_clip_margin(divergence: Divergence, max_weight: float) -> float:
    """
    The clip margin ε at which the clip of an upper-bounded domain and the weight cap agree (ours, docs/objective.md):
    ``(f*)'(h - ε) = max_weight``, i.e. ``ε = h - f'(max_weight)`` (``f'`` inverts ``(f*)'``). Then the clipping ratio
    C of Eq. (31) counts exactly the samples at the top weight. Reverse KL: ``1/max_weight``; Neyman:
    ``1/(2·max_weight²)``; Hellinger: ``2/√max_weight``.

    :param divergence: a divergence whose domain has a finite upper bound h
    :param max_weight: the weight cap, above ``(f*)'(0) = 1``
    :raises ValueError: for a domain without an upper bound (nothing clips there at the top)
    """
    high = divergence.domain[1]
    if high == float("inf"):
        raise ValueError(f"{divergence!r} has no upper domain bound: its clip margin does not meet the weight cap")
    return float(high - divergence.f_prime(th.tensor(float(max_weight), dtype=th.float64)))


def clip_bounds(domain: tuple[float, float], clip_margin: float) -> tuple[float | None, float | None]:
    """
    Where Algorithm 1, line 10 clips ``y``: ``(lower, upper)``, ``None`` on a side that does not clip.

    An upper bound ``h`` (reverse KL, Neyman, Hellinger) is open and ``(f*)'`` diverges there, so ``y`` is clipped to
    ``h - clip_margin``. A lower bound ``l`` (Pearson, α > 1) has a finite weight (0) at the bound, so ``y`` is
    clipped to ``l`` itself. An unbounded domain (KL) clips nothing. The algorithms compute this once per model.

    :param domain: ``(low, high)`` of the divergence
    :param clip_margin: ε > 0 kept below an upper bound
    """
    side = domain_clip_side(domain)
    return (domain[0] if side == "lower" else None, domain[1] - clip_margin if side == "upper" else None)


def clip_to_bounds(y: th.Tensor, bounds: tuple[float | None, float | None]) -> tuple[th.Tensor, th.Tensor]:
    """
    Algorithm 1, line 10: clip ``y`` to :func:`clip_bounds` and say which entries were clipped.

    :param y: ``(A - λ)/τ``, any shape
    :param bounds: ``(lower, upper)`` from :func:`clip_bounds`
    :return: ``(clipped y, boolean mask of clipped entries)``
    """
    lower, upper = bounds
    if upper is not None:
        return th.clamp(y, max=upper), y > upper
    if lower is not None:
        return th.clamp(y, min=lower), y < lower
    return y, th.zeros_like(y, dtype=th.bool)


def clip_into_domain(y: th.Tensor, domain: tuple[float, float], clip_margin: float) -> tuple[th.Tensor, th.Tensor]:
    """
    Algorithm 1, line 10: clip ``y`` into ``dom f*`` (see :func:`clip_bounds`) and say which entries were clipped.

    :param y: ``(A - λ)/τ``, any shape
    :param domain: ``(low, high)`` of the divergence
    :param clip_margin: ε > 0 kept below an upper bound
    :return: ``(clipped y, boolean mask of clipped entries)``
    """
    return clip_to_bounds(y, clip_bounds(domain, clip_margin))


def regression_weights(
    advantages: th.Tensor,
    lambda_: th.Tensor | float,
    temperature: float,
    divergence: Divergence,
    clip_margin: float = DEFAULT_CLIP_MARGIN,
    max_weight: float | None = None,
    bounds: tuple[float | None, float | None] | None = None,
) -> Weights:
    """
    The weight of Eq. (27): ``w = (f*)'(clip(y))`` with ``y = (A - λ)/τ`` (Eq. 22 with κ = 0, Sec. 3.5).

    :param advantages: ``A``, any shape (detached inside)
    :param lambda_: λ, the scalar dual variable of the normalization constraint
    :param temperature: τ > 0 of Eq. (19)
    :param divergence: the f-divergence
    :param clip_margin: ε below an upper domain bound (see :func:`clip_into_domain`)
    :param max_weight: cap on the final weight (AWR 20, IQL 100); ``None`` for no cap
    :param bounds: :func:`clip_bounds` of ``divergence.domain`` and ``clip_margin``, when the caller computed them once
    :return: :class:`Weights`
    """
    if bounds is None:
        bounds = clip_bounds(divergence.domain, clip_margin)
    with th.no_grad():
        y = (advantages - lambda_) / temperature  # Algorithm 1, line 9
        y_clipped, clipped = clip_to_bounds(y, bounds)  # Algorithm 1, line 10
        weights = divergence.conjugate_prime(y_clipped)  # Eq. (22): π*/π_k = (f*)'(y)
        if max_weight is not None:
            capped = weights > max_weight
            weights = th.clamp(weights, max=max_weight)
            capped_ratio = capped.float().mean()
        else:
            capped_ratio = th.zeros((), device=y.device)
        return Weights(weights, y, clipped.float().mean(), capped_ratio)


def weighted_log_likelihood_loss(log_prob: th.Tensor, weights: th.Tensor) -> th.Tensor:
    """
    Eq. (27), as a loss to minimize: ``-E[log π_θ(a|s) · w]`` with ``w`` carrying no gradient.

    :param log_prob: ``log π_θ(a|s)`` of the batch actions, shape ``(B,)`` or ``(B, 1)``
    :param weights: ``w`` of the same shape
    """
    return -(log_prob * weights.detach()).mean()  # Eq. (27)


def masked_mse(prediction: th.Tensor, target: th.Tensor, mask: th.Tensor | None = None) -> th.Tensor:
    """
    Mean squared error over the entries where ``mask`` is 1 (all entries without a mask); 0 when none is.

    :param prediction: shape ``(B, 1)``
    :param target: shape ``(B, 1)`` (detached inside)
    :param mask: ``(B, 1)`` of 0/1 floats, or ``None``
    """
    err = (prediction - target.detach()) ** 2
    if mask is None:
        return err.mean()
    return (err * mask).sum() / mask.sum().clamp(min=1.0)


def monte_carlo_value_loss(values: th.Tensor, returns: th.Tensor, mask: th.Tensor | None = None) -> th.Tensor:
    """
    Eq. (33): ``L_V(φ) = E_s[(V_φ(s) - G(s))²]``, the online value loss.

    :param values: ``V_φ(s)``, shape ``(B, 1)``
    :param returns: Monte-Carlo returns ``G(s)`` (bootstrapped at time-limit truncations), shape ``(B, 1)``
    :param mask: 1 where ``G(s)`` is known (the transition's episode has ended), shape ``(B, 1)``
    """
    return masked_mse(values, returns, mask)  # Eq. (33)


def q_target(rewards: th.Tensor, dones: th.Tensor, next_values: th.Tensor, gamma: float | th.Tensor) -> th.Tensor:
    """
    The bootstrap target of Eq. (34): ``r + γ·(1 - done)·V̂(s')``; ``done`` is 1 only for terminations
    (a time-limit truncation bootstraps).

    :param rewards: shape ``(B, 1)``
    :param dones: shape ``(B, 1)``
    :param next_values: ``V̂(s')`` from the value target network, shape ``(B, 1)``
    :param gamma: discount, a float or a ``(B, 1)`` tensor
    """
    return rewards + (1.0 - dones) * gamma * next_values  # Eq. (34)


def critic_loss(q_values: th.Tensor, target: th.Tensor) -> th.Tensor:
    """
    Eq. (34): ``L_Q = Σ_i E[(Q_ψi(s, a) - (r + γ V̂(s')))²]``.

    :param q_values: the critics' values, shape ``(B, n_critics)``
    :param target: :func:`q_target`, shape ``(B, 1)``
    :return: the sum over critics of each critic's mean squared error
    """
    return ((q_values - target.detach()) ** 2).mean(dim=0).sum()  # Eq. (34)


def scaled_critic_loss(q_values: th.Tensor, target: th.Tensor, scale: float | None) -> th.Tensor:
    """
    Eq. (34), or with ``scale`` in AWR's value units (``1/(1 − γ)``; xbpeng/awr ``learning/awr_agent.py``:
    ``_build_losses``, with its 0.5): ``0.5·Σ_i E[((Q_ψi(s, a) − y)/scale)²]``.
    """
    if scale is None:
        return critic_loss(q_values, target)  # Eq. (34)
    return 0.5 * critic_loss(q_values / scale, target / scale)  # Eq. (34) in AWR's value units


def expectile_loss(diff: th.Tensor, expectile: float) -> th.Tensor:
    """
    Eq. (35): ``L_ρ2(u) = |ρ - 1(u < 0)|·u²`` averaged, with ``u = min_i Q̂_i(s, a) - V(s)`` (IQL, Kostrikov et al.,
    2022, Eq. 5).

    :param diff: ``u``, shape ``(B, 1)``
    :param expectile: ρ in (0, 1); 0.5 is the mean squared error / 2
    """
    weight = th.abs(expectile - (diff < 0).float())  # Eq. (35)
    return (weight * diff**2).mean()


def lambda_update(
    lambda_: th.Tensor, clip_ratio: th.Tensor, target_clip_ratio: float, lambda_lr: float, sign: int
) -> th.Tensor:
    """
    Eq. (31) with the sign rule of Sec. 3.5: ``λ ← λ + sign·β·(C - C_target)/C_target``.

    ``sign`` is +1 where the domain has an upper bound, -1 where it has a lower bound (Pearson), 0 where nothing
    clips (KL), see :func:`sb3_frpo.divergences.lambda_sign`. With either sign, a clipping ratio above target moves
    λ so that fewer samples clip.

    :param lambda_: current λ (0-dim tensor)
    :param clip_ratio: C measured on the mini-batch (0-dim tensor)
    :param target_clip_ratio: C_target in (0, 1)
    :param lambda_lr: β > 0, the step size
    :param sign: +1, -1 or 0
    :return: the new λ
    """
    return lambda_ + sign * lambda_lr * (clip_ratio - target_clip_ratio) / target_clip_ratio  # Eq. (31)


def update_running_variance(
    running_var: th.Tensor, count: th.Tensor, batch: th.Tensor, rate: float
) -> tuple[th.Tensor, th.Tensor]:
    """
    Exponential moving average of the batch variance of the advantages, for advantage scaling (AWR z-scores its
    advantages over the buffer; this is a running stand-in). The first call takes the batch variance itself.

    :param running_var: current estimate (0-dim tensor)
    :param count: number of updates so far (0-dim tensor)
    :param batch: the batch of advantages
    :param rate: EMA rate in (0, 1]
    :return: ``(new running variance, new count)``
    """
    eff_rate = th.clamp(1.0 / (count + 1.0), min=rate)
    batch_var = batch.detach().var(unbiased=False)
    return running_var + eff_rate * (batch_var - running_var), count + 1.0


#: Bisection steps of :func:`per_state_weights`: the bracket [min A, max A] shrinks by 2^-24, so λ(s) is found to
#: ~6e-8 of the advantage range (float32's resolution); the final renormalization then makes the constraint hold to
#: rounding.
PER_STATE_ITERATIONS = 24


class PerStateDiagnostics(NamedTuple):
    """What :func:`per_state_weights` reports beside the weights; every statistic is a 0-dim tensor averaged over
    states except ``lambdas``."""

    #: ``λ(s)``, shape ``(B, 1)``
    lambdas: th.Tensor
    #: π_k-weighted share of the samples whose ``y`` was clipped into the domain
    clip_ratio: th.Tensor
    #: π_k-weighted share of the samples whose weight hit ``max_weight``
    capped_ratio: th.Tensor
    #: ``D_f(π*‖π_k) = Σ_i p_i f(w_i)``, the divergence the step's target keeps from π_k
    divergence: th.Tensor
    #: effective sample size over N, ``1 / (N Σ_i (p_i w_i)²)``, in (0, 1]
    ess: th.Tensor


class PerStateWeights(NamedTuple):
    """Output of :func:`per_state_weights`: ``(weights, extras)``, rlax-style; the diagnostics are also attributes
    (``out.lambdas``, ``out.clip_ratio``, ...)."""

    #: ``w(s, a_i) = π*(a_i|s)/π_k(a_i|s)``, shape ``(B, N)``, non-negative, ``Σ_i p_i w_i = 1`` per state; no gradient
    weights: th.Tensor
    extras: PerStateDiagnostics

    # The diagnostics as attributes too (properties: torch.compile traces them, it does not trace a __getattr__)
    @property
    def lambdas(self) -> th.Tensor:
        return self.extras.lambdas

    @property
    def clip_ratio(self) -> th.Tensor:
        return self.extras.clip_ratio

    @property
    def capped_ratio(self) -> th.Tensor:
        return self.extras.capped_ratio

    @property
    def divergence(self) -> th.Tensor:
        return self.extras.divergence

    @property
    def ess(self) -> th.Tensor:
        return self.extras.ess


def pearson_lambda(u: th.Tensor, p: th.Tensor) -> th.Tensor:
    """
    Pearson's λ(s)/τ in closed form (ours, (P2) for ``(f*)'(y) = max(0, 1 + y)``, the clip at the bound y = -1): the
    threshold of sparsemax. With the actions sorted by advantage, the top k active give
    ``Σ_{i≤k} p_i (1 + u_i - λ) = 1``, so ``λ_k = (Σ_{i≤k} p_i (1 + u_i) - 1) / Σ_{i≤k} p_i``; the support is the
    largest k whose k-th action keeps a positive weight, ``1 + u_(k) - λ_k > 0`` (k = 1 always does).

    :param u: ``A(s, a_i)/τ``, shape ``(B, N)``
    :param p: ``π_k(a_i|s)`` (or 1/N), shape ``(B, N)``, rows summing to 1
    :return: ``λ(s)/τ``, shape ``(B, 1)``
    """
    a, order = th.sort(u, dim=-1, descending=True)
    q = p.gather(-1, order)
    cp = th.cumsum(q, dim=-1)
    lam_k = (cp + th.cumsum(q * a, dim=-1) - 1.0) / cp  # (P2) with the top k active: λ_k/τ
    support = (1.0 + a - lam_k > 0).to(u.dtype).cumprod(dim=-1).sum(dim=-1, keepdim=True)  # the largest consistent k
    return lam_k.gather(-1, (support.long() - 1).clamp(min=0))


def per_state_weights(
    advantages: th.Tensor,
    divergence: Divergence | str | float,
    temperature: float | th.Tensor,
    clip_margin: float = DEFAULT_CLIP_MARGIN,
    probs: th.Tensor | None = None,
    max_weight: float | None = None,
    n_iterations: int = PER_STATE_ITERATIONS,
    closed_form: bool = True,
) -> PerStateWeights:
    """
    Eq. (22) without the paper's scalar-λ relaxation (Sec. 3.5), over N actions per state (ours; docs/objective.md):
    ``w_i = (f*)'(clip((A_i - λ(s))/τ))``, capped at ``max_weight``, with ``λ(s)`` solved per state so that the
    normalization constraint holds exactly, ``Σ_i p_i w_i = 1`` (``p_i = π_k(a_i|s)``, or ``1/N`` for N samples drawn
    from π_k).

    λ(s) has a closed form for KL, ``λ(s) = τ log Σ_i p_i e^(A_i/τ)``, used when the cap cannot bind (so that
    ``w = N·softmax(A/τ)`` for samples), and for Pearson, the sparsemax threshold after sorting the advantages
    (:func:`pearson_lambda`), used when the cap cannot bind and the clip is at the domain's bound (``closed_form``:
    use them; ``False`` bisects for every divergence). Neyman, reverse KL and Hellinger have none: they are solved by
    a batched bisection, the sum being monotone in λ, searched on ``[min_i A_i, max_i A_i] - τ·f'(1)``
    (``n_iterations`` halvings, in the advantages' dtype). Then each state's weights are divided by their
    ``Σ_i p_i w_i`` so the constraint holds to rounding. The clip of Algorithm 1, line 10 (``clip_margin`` below an
    upper bound, the bound itself below) is the same as in :func:`regression_weights`. No step synchronizes with the
    host.

    :param advantages: ``A(s, a_i)``, shape ``(B, N)`` (detached inside; any per-state shift cancels in λ(s))
    :param divergence: the f-divergence (a :class:`~sb3_frpo.divergences.Divergence`, or a name or α as
        :func:`~sb3_frpo.divergences.get_divergence` takes)
    :param temperature: τ > 0 (a float or a 0-dim tensor)
    :param clip_margin: ε below an upper domain bound
    :param probs: ``π_k(a_i|s)``, shape ``(B, N)``, rows summing to 1; ``None`` for N samples from π_k (uniform)
    :param max_weight: cap on the weight; ``None`` for no cap (it must be ≥ 1 for the constraint to be reachable)
    :param n_iterations: bisection steps
    :param closed_form: solve KL's and Pearson's λ(s) in closed form where the cap cannot bind (else bisect)
    :return: :class:`PerStateWeights`
    """
    if max_weight is not None and max_weight < 1.0:
        raise ValueError(f"max_weight must be at least 1 for the per-state normalization to hold, got {max_weight!r}")
    if isinstance(divergence, (str, int, float)):
        divergence = get_divergence(divergence)  # a name or α (agents pass the resolved instance)
    with th.no_grad():
        adv = advantages.detach()
        n = adv.shape[-1]
        p = th.full_like(adv, 1.0 / n) if probs is None else probs.detach().to(adv.dtype)
        tau = temperature.detach().to(adv.dtype) if isinstance(temperature, th.Tensor) else float(temperature)
        bounds = clip_bounds(divergence.domain, clip_margin)
        # (f*)'(y) = 1 at y = f'(1) (0 for every divergence normalized with f'(1) = 0): at λ = max A - τ·f'(1) every
        # weight is ≤ 1, at λ = min A - τ·f'(1) every weight is ≥ 1, so the root lies between.
        y_one = divergence.f_prime(th.ones((), dtype=adv.dtype, device=adv.device))  # a tensor: no graph break
        u = adv / tau

        def weights_at(lam: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
            """The weights at ``λ(s) = τ·lam`` (lam in units of τ)."""
            y, clipped = clip_to_bounds(u - lam, bounds)  # Algorithm 1, line 10
            w = divergence.conjugate_prime(y)  # Eq. (22) at λ(s), (P2)
            capped = th.zeros_like(clipped) if max_weight is None else w > max_weight
            return (w if max_weight is None else th.clamp(w, max=max_weight)), clipped, capped

        def constraint(w: th.Tensor) -> th.Tensor:
            return w.mean(dim=-1, keepdim=True) if probs is None else (p * w).sum(dim=-1, keepdim=True)

        cap_can_bind = max_weight is not None and (probs is not None or n > max_weight)
        alpha = divergence.alpha if isinstance(divergence, AlphaDivergence) else None
        if alpha == 1.0 and not cap_can_bind:
            lam = th.logsumexp(u + th.log(p), dim=-1, keepdim=True)  # (P2), KL's closed form: λ(s)/τ = log Σ_i p_i e^(A_i/τ)
        elif alpha == 2.0 and not cap_can_bind and bounds == (-1.0, None) and closed_form:
            lam = pearson_lambda(u, p)  # (P2), Pearson's closed form: the sparsemax threshold
        else:
            lo = u.min(dim=-1, keepdim=True).values - y_one
            hi = u.max(dim=-1, keepdim=True).values - y_one
            low_clip, high_clip = bounds
            for _ in range(n_iterations):  # the weights alone (no masks), as weights_at computes them
                mid = 0.5 * (lo + hi)
                y = u - mid if low_clip is None and high_clip is None else th.clamp(u - mid, min=low_clip, max=high_clip)
                w = divergence.conjugate_prime(y)
                if max_weight is not None:
                    w = th.clamp(w, max=max_weight)
                above = constraint(w) > 1.0  # the sum falls as λ grows
                lo, hi = th.where(above, mid, lo), th.where(above, hi, mid)
            lam = 0.5 * (lo + hi)
        w, clipped, capped = weights_at(lam)
        w = w / constraint(w).clamp(min=1e-30)  # (P2): Σ_i p_i w_i = 1 to rounding
        pw = p * w
        extras = PerStateDiagnostics(
            lambdas=lam * tau,
            clip_ratio=(p * clipped).sum(dim=-1).mean(),
            capped_ratio=(p * capped).sum(dim=-1).mean(),
            divergence=(p * divergence.f(w.clamp(min=1e-12))).sum(dim=-1).mean(),
            ess=(1.0 / (n * (pw * pw).sum(dim=-1))).mean(),
        )
        return PerStateWeights(weights=w, extras=extras)


# --- the state-update rules of the policy steps (returned, not written: FRPOBase.train applies them) --------------

#: Rate of the running advantage variance (an exponential average over ~1/rate gradient steps, a stand-in for AWR's
#: normalization over its 50k-sample buffer).
ADVANTAGE_EMA_RATE = 1e-3
#: How advantages are put on the scale where τ = 1 means what it means in AWR.
ADVANTAGE_NORMALIZATIONS = ("none", "batch_std", "running_std")
#: Step of the dual update of log τ in the constrained form of Eq. (19) (``target_divergence``): log τ moves by this
#: times the relative excess ``D_f / ε - 1`` per gradient step (τ doubles in ~70 steps when D_f = 2ε).
TEMPERATURE_DUAL_LR = 1e-2
#: log τ stays in [log 1e-3, log 1e3] under the dual update.
LOG_TEMPERATURE_BOUNDS = (-6.907755278982137, 6.907755278982137)
#: ``std_trust_region``: rate of the exponential average of log σ that the fit's σ is held near (the lagged π_old of
#: MPO's M-step; MPO copies its target policy every ~100 steps, this average lags by ~1/rate = 200 steps) ...
STD_REFERENCE_RATE = 5e-3
#: ... and the step of the dual update of the penalty's log multiplier (as for τ: log α moves by this times KL/ε - 1).
STD_TRUST_DUAL_LR = 1e-2
#: ``mean_trust_region``: log α_μ starts at log 10 (acme's MPO: α_μ = softplus(10) ≈ 10) and moves by this times
#: KL/ε - 1 per gradient step (as τ's and σ's duals here; acme takes Adam steps of 1e-2 on its softplus parameter).
MEAN_TRUST_INIT_LOG_MULTIPLIER = 2.302585092994046
MEAN_TRUST_DUAL_LR = 1e-2
_EPS = 1e-8


def scale_advantages(
    advantages: th.Tensor,
    normalization: str,
    running_var: th.Tensor,
    count: th.Tensor,
    update: bool = True,
    rate: float = ADVANTAGE_EMA_RATE,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    Advantage scaling before ``y = (A - λ)/τ`` (ours where the paper is silent, after AWR's z-scored advantages;
    the mean is not subtracted, λ shifts y): ``"running_std"`` divides by the running std, first moved by this batch
    (:func:`update_running_variance`; ``update=False`` reads it unmoved), ``"batch_std"`` by the batch's std,
    ``"none"`` leaves A as it is.

    :param advantages: any shape
    :param normalization: one of ``ADVANTAGE_NORMALIZATIONS``
    :param running_var: the running variance (0-dim)
    :param count: its number of updates (0-dim)
    :param update: move the running variance by this batch
    :param rate: the running variance's EMA rate
    :return: ``(scaled advantages, new running variance, new count)``
    """
    if normalization == "running_std":
        if update:
            running_var, count = update_running_variance(running_var, count, advantages, rate)
        return advantages / th.sqrt(running_var + _EPS), running_var, count
    if normalization == "batch_std":
        return advantages / (advantages.std(unbiased=False) + _EPS), running_var, count
    return advantages, running_var, count


def candidate_advantages(q: th.Tensor, probs: th.Tensor | None) -> th.Tensor:
    """
    (P1), ours: the advantage of each candidate action within its state, ``A(s, a_i) = Q̂(s, a_i) - V^{π_k}(s)``,
    with ``V^{π_k}(s)`` the mean of the N sampled actions' ``Q̂`` (``probs=None``) or the exact
    ``Σ_a π_k(a|s) Q̂(s, a)`` over every action.

    :param q: ``min_i Q̂_i(s, a_i)``, shape ``(B, N)``
    :param probs: ``π_k(a_i|s)``, shape ``(B, N)``, or None for samples
    :return: shape ``(B, N)``
    """
    if probs is None:
        return q - q.mean(dim=-1, keepdim=True)  # (P1) on samples
    return q - (probs * q).sum(dim=-1, keepdim=True)  # (P1) over every action


def per_state_actor_loss(log_prob: th.Tensor, weights: th.Tensor, probs: th.Tensor | None) -> th.Tensor:
    """
    (P3), ours: Eq. (27) on the candidate actions, ``-E_s Σ_i p_i w_i log π_θ(a_i|s)``, with ``p_i = 1/N`` for N
    samples and ``p_i = π_k(a_i|s)`` over every action (the fit of π* by cross-entropy).

    :param log_prob: ``log π_θ(a_i|s)``, ``(B, N)``, with gradient
    :param weights: the per-state weights ``w_i``, ``(B, N)``
    :param probs: ``π_k(a_i|s)``, ``(B, N)``, or None for samples
    :return: a scalar
    """
    p = 1.0 / log_prob.shape[-1] if probs is None else probs
    return -(p * weights * log_prob).sum(dim=-1).mean()  # (P3)


def temperature_dual_update(
    log_temperature: th.Tensor,
    divergence: th.Tensor,
    target_divergence: float,
    lr: float = TEMPERATURE_DUAL_LR,
    bounds: tuple[float, float] = LOG_TEMPERATURE_BOUNDS,
) -> th.Tensor:
    """
    (P5), ours: one dual step on log τ toward ``D_f(π*‖π_k) = ε`` (Eq. 19 in its constrained form, MPO's E-step for
    any f): ``log τ ← clip(log τ + lr·(D_f/ε - 1), bounds)``; τ grows when the step's target moves too far.

    :param log_temperature: log τ (0-dim)
    :param divergence: the batch's ``D_f(π*‖π_k)`` (0-dim)
    :param target_divergence: ε > 0
    :return: the new log τ
    """
    excess = divergence / target_divergence - 1.0  # (P5)
    return th.clamp(log_temperature + lr * excess, *bounds)


def std_trust_region_penalty(
    log_std: th.Tensor,
    reference: th.Tensor,
    log_multiplier: th.Tensor,
    epsilon: float,
    dual_lr: float = STD_TRUST_DUAL_LR,
    reference_rate: float = STD_REFERENCE_RATE,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    (P6), ours after MPO's decoupled covariance bound: ``α·KL(N(0, σ_ref²) ‖ N(0, σ_θ²))`` summed over action
    dimensions, with α = exp(log α) after its dual step toward ``KL = ε`` and σ_ref an exponential average of σ.

    :param log_std: log σ_θ, ``(d,)``, with gradient
    :param reference: log σ_ref, ``(d,)``
    :param log_multiplier: log α (0-dim)
    :param epsilon: the bound ε > 0
    :return: ``(penalty, new log σ_ref, new log α)``
    """
    kl = (log_std - reference + 0.5 * th.exp(2 * (reference - log_std)) - 0.5).sum()  # (P6): KL(N(0,σ_ref²)‖N(0,σ²))
    with th.no_grad():
        excess = kl.detach() / epsilon - 1.0  # (P6): α's dual step
        log_multiplier = th.clamp(log_multiplier + dual_lr * excess, -10.0, 10.0)
        reference = reference + reference_rate * (log_std.detach() - reference)
    return th.exp(log_multiplier) * kl, reference, log_multiplier


def mean_trust_region_penalty(
    mean: th.Tensor,
    prior_mean: th.Tensor,
    prior_log_std: th.Tensor,
    log_multiplier: th.Tensor,
    epsilon: float,
    dual_lr: float = MEAN_TRUST_DUAL_LR,
) -> tuple[th.Tensor, th.Tensor]:
    """
    (P7), ours after MPO's decoupled bound on the mean (acme): per action dimension d,
    ``KL_d = E_s[(μ_θ,d(s) - μ̂_d(s))² / (2 σ̂_d²)] = E_s KL(N(μ̂_d, σ̂_d²) ‖ N(μ_θ,d, σ̂_d²))``, with π̂ = N(μ̂, σ̂²)
    the target policy; the penalty is ``Σ_d α_d KL_d`` with each α_d after its dual step toward ``KL_d = ε``.

    :param mean: μ_θ(s), ``(B, d)``, with gradient
    :param prior_mean: μ̂(s), ``(B, d)``
    :param prior_log_std: log σ̂, ``(d,)``
    :param log_multiplier: log α, ``(d,)``
    :param epsilon: the bound ε_μ > 0 per dimension
    :return: ``(penalty, new log α)``
    """
    kl = ((mean - prior_mean.detach()) ** 2 / (2 * th.exp(2 * prior_log_std.detach()))).mean(dim=0)  # (P7), (d,)
    with th.no_grad():
        log_multiplier = th.clamp(log_multiplier + dual_lr * (kl.detach() / epsilon - 1.0), -18.0, 18.0)  # (P7)
    return (th.exp(log_multiplier) * kl).sum(), log_multiplier


# --- AWR's advantage: TD(λ) returns over the buffer, z-scored advantages ---------------------------------

#: AWR's λ of its TD(λ) value targets (xbpeng/awr, awr_configs.py: "td_lambda": 0.95)
AWR_TD_LAMBDA = 0.95
#: AWR adds this to the advantages' standard deviation before z-scoring them (awr_agent.py: ADV_EPS)
AWR_ADV_EPS = 1e-5


def td_lambda_returns(
    rewards: th.Tensor, next_values: th.Tensor, continues: th.Tensor, gamma: float, td_lambda: float
) -> th.Tensor:
    """
    TD(λ) returns of AWR (Peng et al., 2019; xbpeng/awr, ``learning/awr_agent.py``: ``_compute_return``), by one
    backward pass over rows in time order, each column its own stream (an env of a VecEnv):

    ``R_t = r_t + γ·(V(s_{t+1})·(1 − λ·c_t) + λ·c_t·R_{t+1})``,

    where ``c_t = 1`` if row ``t + 1`` continues row ``t``'s episode and 0 where the episode ends at ``t`` — then
    ``R_t = r_t + γ·V(s_{t+1})``, and ``V(s_{t+1})`` is 0 after a failure (a terminal state) and the value of the
    last observation after a time limit (AWR's ``_compute_batch_vals``). λ = 1 gives the Monte-Carlo return
    bootstrapped at time limits (Eq. 33's target), λ = 0 the one-step target.

    :param rewards: ``r_t``, ``(T, n)``
    :param next_values: ``V(s_{t+1})``, 0 where ``s_{t+1}`` is terminal, ``(T, n)``
    :param continues: ``c_t`` in {0, 1}, ``(T, n)``; the last row's must be 0 (an open episode ends there as a
        truncation)
    :param gamma: the discount γ
    :param td_lambda: λ in [0, 1]
    :return: ``R_t``, ``(T, n)``
    """
    # The recursion runs on the host, row by row, in the tensors' precision: the same operations in the same order as
    # on tensors (so the same values), without a tensor operation's dispatch per row of a 50k-row buffer.
    as_array = [x.detach().cpu().numpy() for x in (rewards, next_values, continues)]
    r, v, c = (a.tolist() if a.shape[1:] == (1,) else a for a in as_array)
    returns = np.empty(as_array[0].shape, dtype=as_array[0].dtype)
    if isinstance(r, list):  # one stream: Python's floats are the float64 arithmetic of the tensors
        if as_array[0].dtype != np.float64:
            return _td_lambda_returns_by_row(rewards, next_values, continues, gamma, td_lambda)
        following = 0.0
        for t in range(len(r) - 1, -1, -1):
            (ct,) = c[t]
            bootstrap = v[t][0] * (1.0 - td_lambda * ct) + td_lambda * ct * following
            following = r[t][0] + gamma * bootstrap  # AWR's _compute_return
            returns[t, 0] = following
    else:  # several streams: the rows in numpy, each row a vector over the streams
        following = np.zeros_like(r[0])
        for t in range(r.shape[0] - 1, -1, -1):
            bootstrap = v[t] * (1.0 - td_lambda * c[t]) + td_lambda * c[t] * following
            following = r[t] + gamma * bootstrap  # AWR's _compute_return
            returns[t] = following
    return th.as_tensor(returns, device=rewards.device)


def _td_lambda_returns_by_row(
    rewards: th.Tensor, next_values: th.Tensor, continues: th.Tensor, gamma: float, td_lambda: float
) -> th.Tensor:
    """:func:`td_lambda_returns` on tensors, one row at a time (for precisions other than float64)."""
    returns = th.empty_like(rewards)
    following = th.zeros_like(rewards[0])
    for t in range(rewards.shape[0] - 1, -1, -1):
        bootstrap = next_values[t] * (1.0 - td_lambda * continues[t]) + td_lambda * continues[t] * following
        following = rewards[t] + gamma * bootstrap  # AWR's _compute_return
        returns[t] = following
    return returns


def z_scored_advantages(returns: th.Tensor, values: th.Tensor, eps: float = AWR_ADV_EPS) -> th.Tensor:
    """
    AWR's advantage ``A = R^λ(s) − V(s)``, z-scored over the rows given (the whole buffer):
    ``(A − mean A) / (std A + eps)`` (``awr_agent.py``: ``_calc_adv``; std without Bessel's correction, as numpy's).
    """
    adv = returns - values
    return (adv - adv.mean()) / (adv.std(unbiased=False) + eps)


def action_bound_loss(mean: th.Tensor, low: float = -1.0, high: float = 1.0) -> th.Tensor:
    """
    AWR's penalty on a linear Gaussian mean outside the action bounds (xbpeng/awr, ``learning/rl_agent.py``:
    ``_action_bound_loss``; AWR weighs it by 10): ``0.5·E[Σ_d min(μ_d − low, 0)² + max(μ_d − high, 0)²]``.

    :param mean: ``μ(s)``, ``(B, d)``, in the scaled action space
    """
    violation = th.clamp(mean - low, max=0.0).pow(2).sum(-1) + th.clamp(mean - high, min=0.0).pow(2).sum(-1)
    return 0.5 * violation.mean()


def scaled_value_loss(values: th.Tensor, targets: th.Tensor, scale: float, mask: th.Tensor | None = None) -> th.Tensor:
    """
    AWR's critic loss on values normalized by ``scale`` (``1/(1 − γ)``; ``learning/awr_agent.py``: ``_build_losses``):
    ``0.5·E[((G − V)/scale)²]`` over the entries where ``mask`` is 1.
    """
    return 0.5 * masked_mse(values / scale, targets / scale, mask)
