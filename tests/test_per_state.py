"""
The per-state normalization of the sampled-action and discrete policy steps (``per_state_weights``): for every
divergence the π_k-weighted mean of the weights is 1, KL is softmax reweighting, Pearson is the sparse closed form,
the weights are non-negative and monotone in the advantage, and extreme inputs stay finite.
"""

import pytest
import torch as th

from sb3_frpo.common.objectives import per_state_weights
from sb3_frpo.divergences import AlphaDivergence, get_divergence

TOL = 1e-5


def random_probs(shape, seed):
    logits = th.randn(shape, generator=th.Generator().manual_seed(seed)) * 2
    return th.softmax(logits, dim=-1)


@pytest.mark.parametrize("uniform", [True, False])
@pytest.mark.parametrize("max_weight", [None, 20.0, 2.0])
def test_normalization_holds_for_every_divergence(divergence_name, uniform, max_weight):
    gen = th.Generator().manual_seed(1)
    adv = th.randn(64, 8, generator=gen) * 2.0
    probs = None if uniform else random_probs((64, 8), 2)
    p = th.full_like(adv, 1 / 8) if probs is None else probs
    out = per_state_weights(adv, get_divergence(divergence_name), 0.7, probs=probs, max_weight=max_weight)
    assert out.weights.shape == (64, 8) and out.lambdas.shape == (64, 1)
    assert th.allclose((p * out.weights).sum(-1), th.ones(64), atol=TOL)
    assert (out.weights >= 0).all()
    if max_weight is not None:
        assert (out.weights <= max_weight * (1 + 1e-4)).all()
    assert 0 < float(out.ess) <= 1 + 1e-6
    assert 0 <= float(out.clip_ratio) <= 1 and 0 <= float(out.capped_ratio) <= 1
    f = get_divergence(divergence_name).f(out.weights.double().clamp(min=1e-12))
    assert float(out.divergence) == pytest.approx(float((p * f).sum(-1).mean()), rel=1e-4, abs=1e-6)


def test_alpha_family_members_are_normalized_too():
    adv = th.randn(32, 6, generator=th.Generator().manual_seed(3))
    for alpha in (-2.0, 0.3, 1.5, 3.0):
        out = per_state_weights(adv, AlphaDivergence(alpha), 1.0, max_weight=50.0)
        assert th.allclose(out.weights.mean(-1), th.ones(32), atol=TOL), alpha


def test_kl_is_softmax_reweighting():
    adv = th.randn(16, 8, generator=th.Generator().manual_seed(4)) * 3
    tau = 0.5
    out = per_state_weights(adv, get_divergence("kl"), tau, max_weight=20.0)  # 8 samples: the cap cannot bind
    assert th.allclose(out.weights, 8 * th.softmax(adv / tau, dim=-1), rtol=1e-5, atol=1e-6)
    assert th.allclose(out.lambdas, tau * th.logsumexp(adv / tau - th.log(th.tensor(8.0)), -1, keepdim=True), atol=1e-5)
    # with π_k's probabilities: π* = π_k e^(A/τ) / Σ π_k e^(A/τ)
    probs = random_probs((16, 8), 5)
    out = per_state_weights(adv, get_divergence("kl"), tau, probs=probs)
    target = th.softmax(adv / tau + th.log(probs), dim=-1)
    assert th.allclose(probs * out.weights, target, rtol=1e-4, atol=1e-6)


def pearson_closed_form(adv: th.Tensor, probs: th.Tensor, tau: float) -> th.Tensor:
    """Σ_i p_i max(0, 1 + (A_i - λ)/τ) = 1 solved exactly by sorting (the sparsemax threshold)."""
    order = th.argsort(adv, dim=-1, descending=True)
    a, p = adv.gather(-1, order).double(), probs.gather(-1, order).double()
    cp, cpa = th.cumsum(p, -1), th.cumsum(p * a, -1)
    lam_k = (cp * tau + cpa - tau) / cp  # λ if the top k are active
    active = 1 + (a - lam_k) / tau > 0
    k = active.long().cumprod(-1).sum(-1, keepdim=True) - 1  # the largest consistent k
    lam = lam_k.gather(-1, k)
    return th.clamp(1 + (adv.double() - lam) / tau, min=0.0).float()


@pytest.mark.parametrize("uniform", [True, False])
def test_pearson_is_the_sparse_closed_form(uniform):
    adv = th.randn(32, 8, generator=th.Generator().manual_seed(6)) * 2
    probs = th.full_like(adv, 1 / 8) if uniform else random_probs((32, 8), 7)
    out = per_state_weights(adv, get_divergence("pearson"), 0.8, probs=None if uniform else probs)
    assert th.allclose(out.weights, pearson_closed_form(adv, probs, 0.8), atol=1e-4)
    assert (out.weights == 0).any()  # sparse: the worst actions get no weight


@pytest.mark.parametrize("uniform", [True, False])
def test_pearson_s_closed_form_is_the_bisection_s_root(uniform):
    """The closed form (the default) and 24 bisection halvings solve the same constraint: the same weights and λ(s)."""
    gen = th.Generator().manual_seed(11)
    adv = th.randn(256, 8, generator=gen) * 3
    adv[0] = 1.5  # ties: every action active, λ(s) at the mean
    adv[1, :7] = -50.0  # one action carries the whole weight
    probs = None if uniform else random_probs((256, 8), 12)
    closed = per_state_weights(adv, get_divergence("pearson"), 0.7, probs=probs)
    bisected = per_state_weights(adv, get_divergence("pearson"), 0.7, probs=probs, closed_form=False)
    assert th.allclose(closed.weights, bisected.weights, atol=1e-4)
    assert th.allclose(closed.lambdas, bisected.lambdas, atol=1e-4)
    reference = pearson_closed_form(adv, th.full_like(adv, 1 / 8) if uniform else probs, 0.7)
    assert th.allclose(closed.weights, reference, atol=1e-5)
    assert th.allclose(closed.weights[0], th.ones(8))
    assert closed.weights[1, 7] == pytest.approx(8.0 if uniform else 1 / probs[1, 7])
    for a, b in zip(closed.extras[1:], bisected.extras[1:], strict=True):
        assert th.allclose(a, b, atol=1e-4)


def test_weights_are_monotone_in_the_advantage(divergence_name):
    adv = th.randn(32, 16, generator=th.Generator().manual_seed(8))
    out = per_state_weights(adv, get_divergence(divergence_name), 1.0, max_weight=20.0)
    order = th.argsort(adv, dim=-1)
    assert (th.diff(out.weights.gather(-1, order), dim=-1) >= -1e-6).all()


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_extreme_advantages_and_ties_stay_finite(divergence_name, scale):
    adv = th.tensor([[1.0, -1.0, 0.0, 1.0], [0.5, 0.5, 0.5, 0.5], [1.0, -1.0, -1.0, -1.0]]) * scale
    out = per_state_weights(adv, get_divergence(divergence_name), 1.0, max_weight=20.0)
    for value in (out.weights, *out.extras):
        assert th.isfinite(value).all()
    assert th.allclose(out.weights.mean(-1), th.ones(3), atol=TOL)
    assert th.allclose(out.weights[1], th.ones(4))  # ties: π* = π_k


def test_cap_below_one_is_refused():
    with pytest.raises(ValueError, match="max_weight must be at least 1"):
        per_state_weights(th.zeros(2, 3), get_divergence("kl"), 1.0, max_weight=0.5)


def test_no_gradient_flows_through_the_weights():
    adv = th.randn(4, 8, requires_grad=True)
    out = per_state_weights(adv, get_divergence("neyman"), 1.0)
    assert not out.weights.requires_grad


def test_result_is_weights_and_extras_and_takes_a_name():
    """``(weights, extras)`` unpacks as rlax's outputs do; a divergence name or α resolves as FRPO's argument does."""
    adv = th.randn(8, 4, generator=th.Generator().manual_seed(9))
    by_object = per_state_weights(adv, get_divergence("pearson"), 1.0)
    weights, extras = per_state_weights(adv, "pearson", 1.0)
    assert th.equal(weights, by_object.weights) and th.equal(by_object[0], weights)
    assert th.equal(extras.lambdas, by_object.lambdas) and float(extras.ess) == float(by_object.ess)
    assert th.allclose(per_state_weights(adv, 1.0, 0.5).weights, per_state_weights(adv, "kl", 0.5).weights)
    with pytest.raises(ValueError, match="unknown divergence 'nope'"):
        per_state_weights(adv, "nope", 1.0)
