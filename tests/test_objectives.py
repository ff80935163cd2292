"""The losses and weights of Eqs. (27), (32)-(35) on hand-computed values."""

import math

import pytest
import torch as th

from sb3_frpo.common.objectives import (
    advantage,
    clip_into_domain,
    critic_loss,
    expectile_loss,
    monte_carlo_value_loss,
    q_target,
    regression_weights,
    scaled_critic_loss,
    update_running_variance,
    weighted_log_likelihood_loss,
)
from sb3_frpo.divergences import get_divergence


def test_advantage_is_min_q_minus_v():
    q = th.tensor([[1.0, 2.0], [5.0, 3.0]])
    v = th.tensor([[0.5], [1.0]])
    assert th.equal(advantage(q, v), th.tensor([[0.5], [2.0]]))  # Eq. (32)


def test_clip_upper_with_margin():
    y = th.tensor([-1.0, 0.4, 0.495, 3.0])
    clipped, mask = clip_into_domain(y, (-math.inf, 0.5), 0.01)
    assert th.allclose(clipped, th.tensor([-1.0, 0.4, 0.49, 0.49]))
    assert mask.tolist() == [False, False, True, True]


def test_clip_lower_at_the_bound():
    y = th.tensor([-3.0, -1.0, 0.0])
    clipped, mask = clip_into_domain(y, (-1.0, math.inf), 0.01)
    assert th.equal(clipped, th.tensor([-1.0, -1.0, 0.0]))
    assert mask.tolist() == [True, False, False]


def test_clip_nothing_for_kl():
    y = th.tensor([-1e6, 0.0, 1e6])
    clipped, mask = clip_into_domain(y, (-math.inf, math.inf), 0.01)
    assert th.equal(clipped, y) and not mask.any()


def test_regression_weights_neyman_by_hand():
    div = get_divergence("neyman")
    adv = th.tensor([0.0, 1.0, 2.0, 10.0])
    w = regression_weights(adv, lambda_=1.0, temperature=2.0, divergence=div, clip_margin=0.01, max_weight=None)
    # y = (A - 1)/2 = [-0.5, 0, 0.5, 4.5] -> clip at 0.49 -> (1 - 2y)^(-1/2)
    assert th.allclose(w.y, th.tensor([-0.5, 0.0, 0.5, 4.5]))
    expected = th.tensor([1 / math.sqrt(2.0), 1.0, 1 / math.sqrt(0.02), 1 / math.sqrt(0.02)])
    assert th.allclose(w.weights, expected, rtol=1e-5)
    assert float(w.clip_ratio) == pytest.approx(0.5)
    assert float(w.capped_ratio) == 0.0


def test_regression_weights_pearson_clips_to_zero_and_caps():
    div = get_divergence("pearson")
    adv = th.tensor([-5.0, 0.0, 50.0])
    w = regression_weights(adv, lambda_=0.0, temperature=1.0, divergence=div, max_weight=20.0)
    assert th.allclose(w.weights, th.tensor([0.0, 1.0, 20.0]))
    assert float(w.clip_ratio) == pytest.approx(1 / 3)
    assert float(w.capped_ratio) == pytest.approx(1 / 3)


def test_weights_carry_no_gradient():
    adv = th.tensor([0.3, -0.2], requires_grad=True)
    w = regression_weights(adv, 0.0, 1.0, get_divergence("kl"))
    assert not w.weights.requires_grad


def test_weighted_log_likelihood_eq27():
    log_prob = th.tensor([[-1.0], [-2.0]], requires_grad=True)
    weights = th.tensor([[2.0], [0.5]])
    loss = weighted_log_likelihood_loss(log_prob, weights)
    assert loss.item() == pytest.approx(-(-1.0 * 2.0 + -2.0 * 0.5) / 2)
    loss.backward()
    assert th.allclose(log_prob.grad, -weights / 2)


def test_value_loss_eq33_with_mask():
    v = th.tensor([[1.0], [2.0], [3.0]])
    g = th.tensor([[2.0], [2.0], [0.0]])
    assert float(monte_carlo_value_loss(v, g)) == pytest.approx((1 + 0 + 9) / 3)
    mask = th.tensor([[1.0], [1.0], [0.0]])
    assert float(monte_carlo_value_loss(v, g, mask)) == pytest.approx(0.5)
    assert float(monte_carlo_value_loss(v, g, th.zeros(3, 1))) == 0.0


def test_q_target_and_loss_eq34():
    r = th.tensor([[1.0], [1.0]])
    done = th.tensor([[0.0], [1.0]])
    v_next = th.tensor([[10.0], [10.0]])
    target = q_target(r, done, v_next, 0.9)
    assert th.allclose(target, th.tensor([[10.0], [1.0]]))
    q = th.tensor([[9.0, 11.0], [1.0, 3.0]])
    # critic 1: ((9-10)^2 + 0)/2 = 0.5; critic 2: (1 + 4)/2 = 2.5
    assert float(critic_loss(q, target)) == pytest.approx(3.0)


def test_the_scaled_critic_loss_is_eq_34_in_awr_s_value_units():
    """With a scale s (AWR's 1/(1 − γ)) the loss is AWR's 0.5·Σ_i E[((Q − y)/s)²] = Eq. (34)'s / (2 s²); without one,
    Eq. (34) itself."""
    q = th.tensor([[300.0, 310.0], [290.0, 280.0]])
    target = th.tensor([[305.0], [285.0]])
    plain = float(critic_loss(q, target))  # Σ_i E[(Q_i − y)²] = (25 + 25)/2 + (25 + 25)/2 = 50
    assert plain == pytest.approx(50.0)
    assert float(scaled_critic_loss(q, target, None)) == pytest.approx(plain)
    assert float(scaled_critic_loss(q, target, 100.0)) == pytest.approx(plain / (2 * 100.0**2), rel=1e-6)


def test_expectile_loss_eq35():
    u = th.tensor([[1.0], [-2.0]])
    # |0.7 - 0|·1 + |0.7 - 1|·4 = 0.7 + 1.2, mean 0.95
    assert float(expectile_loss(u, 0.7)) == pytest.approx(0.95)
    assert float(expectile_loss(u, 0.5)) == pytest.approx(0.5 * (1 + 4) / 2)


def test_running_variance():
    var, count = th.tensor(1.0), th.tensor(0.0)
    batch = th.tensor([0.0, 2.0])  # variance 1
    var, count = update_running_variance(var, count, batch * 3, 0.1)  # first call takes the batch: 9
    assert float(var) == pytest.approx(9.0) and float(count) == 1.0
    var, count = update_running_variance(var, count, batch, 0.1)  # then an EMA with the larger of 1/(n+1), rate
    assert float(var) == pytest.approx(9.0 + 0.5 * (1.0 - 9.0))


@pytest.mark.parametrize(
    "name, cap, expected", [("reverse_kl", 20.0, 1 / 20), ("neyman", 20.0, 1 / (2 * 20.0**2)), ("hellinger", 100.0, 2 / 10.0)]
)
def test_matching_clip_margin_puts_the_clip_at_the_cap(name, cap, expected):
    from sb3_frpo.common.objectives import clip_bounds, matching_clip_margin

    div = get_divergence(name)
    eps = matching_clip_margin(div, cap)
    assert eps == pytest.approx(expected, rel=1e-6)
    upper = clip_bounds(div.domain, eps)[1]
    assert float(div.conjugate_prime(th.tensor(upper, dtype=th.float64))) == pytest.approx(cap, rel=1e-6)
    with pytest.raises(ValueError, match="no upper domain bound"):
        matching_clip_margin(get_divergence("pearson"), cap)


def test_auto_clip_margin_counts_the_capped_samples_in_c():
    """With clip_margin='auto' every weight at the cap is a clipped sample, so C of Eq. (31) sees them."""
    from sb3_frpo import FRPO

    adv = th.linspace(-3, 3, 1001)
    for name in ("reverse_kl", "neyman", "hellinger"):
        step_kwargs = dict(clip_margin="auto", max_weight=20.0)
        model = FRPO("MlpPolicy", "Pendulum-v1", divergence=name, policy_step="replay", policy_step_kwargs=step_kwargs)
        bounds = model.policy_step.clip_bounds
        w = regression_weights(adv, 0.0, 0.3, model.divergence, model.clip_margin, 20.0, bounds=bounds)
        assert float(w.capped_ratio) <= float(w.clip_ratio) + 1e-3  # nothing capped that C does not count
    with pytest.raises(ValueError, match="positive number or 'auto'"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step_kwargs=dict(clip_margin="tight"))
