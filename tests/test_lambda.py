"""The λ update of Eq. (31), its sign rule (Sec. 3.5) and the controllers."""

import pickle
from statistics import NormalDist

import pytest
import torch as th

from sb3_frpo import ClipRatioController, FixedLambda, LambdaController
from sb3_frpo.common.objectives import lambda_update, regression_weights
from sb3_frpo.divergences import get_divergence


def test_eq31_hand_values():
    lam = th.tensor(1.0)
    # C above target with an upper bound: λ rises by β(C - Ct)/Ct = 0.1 * (0.3 - 0.15)/0.15 = 0.1
    assert float(lambda_update(lam, th.tensor(0.3), 0.15, 0.1, +1)) == pytest.approx(1.1)
    # C = 0: the largest fall is β
    assert float(lambda_update(lam, th.tensor(0.0), 0.15, 0.1, +1)) == pytest.approx(0.9)
    # C = 1: the largest rise is β(1 - Ct)/Ct
    assert float(lambda_update(lam, th.tensor(1.0), 0.15, 0.1, +1)) == pytest.approx(1 + 0.1 * 0.85 / 0.15)
    # lower bound (Pearson): the sign flips
    assert float(lambda_update(lam, th.tensor(0.3), 0.15, 0.1, -1)) == pytest.approx(0.9)
    # nothing clips (KL): no move
    assert float(lambda_update(lam, th.tensor(0.0), 0.15, 0.1, 0)) == pytest.approx(1.0)
    # at target: no move
    assert float(lambda_update(lam, th.tensor(0.15), 0.15, 0.1, +1)) == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["reverse_kl", "neyman", "hellinger", "pearson"])
def test_raising_clip_ratio_moves_lambda_to_clip_less(name):
    """Whatever the side, a step taken on C > C_target lowers the clipping ratio of the same batch."""
    div = get_divergence(name)
    gen = th.Generator().manual_seed(0)
    adv = th.randn(4096, generator=gen)
    ctrl = ClipRatioController(target_clip_ratio=0.15, lambda_lr=0.1)
    ctrl.setup(div)
    # Start where far too much clips
    start = {"reverse_kl": -2.0, "neyman": -2.0, "hellinger": -1.0, "pearson": 2.0}[name]
    ctrl.lambda_ = th.tensor(start)
    before = regression_weights(adv, ctrl.lambda_, 1.0, div).clip_ratio
    assert before > 0.15
    ctrl.update(before)
    after = regression_weights(adv, ctrl.lambda_, 1.0, div).clip_ratio
    assert after < before


@pytest.mark.parametrize(
    "name,boundary,side",
    [("neyman", 0.5, "upper"), ("reverse_kl", 1.0, "upper"), ("hellinger", 2.0, "upper"), ("pearson", -1.0, "lower")],
)
def test_controller_converges_on_synthetic_advantages(name, boundary, side):
    """On a stream of N(0, 1) advantages, C settles at C_target and λ at the quantile that makes it so."""
    div = get_divergence(name)
    margin = 1e-2
    ctrl = ClipRatioController(target_clip_ratio=0.15, lambda_lr=0.1)
    ctrl.setup(div)
    gen = th.Generator().manual_seed(1)
    ratios, lambdas = [], []
    for step in range(3000):
        adv = th.randn(256, generator=gen)
        w = regression_weights(adv, ctrl.lambda_, 1.0, div, clip_margin=margin)
        ctrl.update(w.clip_ratio)
        if step >= 1000:
            ratios.append(float(w.clip_ratio))
            lambdas.append(float(ctrl.lambda_))
    z = NormalDist().inv_cdf(0.85)
    # upper: P(A - λ > b - ε) = 0.15  =>  λ = z - (b - ε);  lower: P(A < λ + b) = 0.15  =>  λ = -z - b
    expected = z - (boundary - margin) if side == "upper" else -z - boundary
    assert sum(ratios) / len(ratios) == pytest.approx(0.15, abs=0.01)
    assert sum(lambdas) / len(lambdas) == pytest.approx(expected, abs=0.05)


def test_kl_keeps_lambda_fixed():
    ctrl = ClipRatioController(lambda_init=0.7)
    ctrl.setup(get_divergence("kl"))
    for _ in range(10):
        w = regression_weights(th.randn(64) * 100, ctrl.lambda_, 1.0, get_divergence("kl"))
        assert float(w.clip_ratio) == 0.0
        ctrl.update(w.clip_ratio)
    assert float(ctrl.lambda_) == pytest.approx(0.7)


def test_fixed_lambda():
    ctrl = FixedLambda(0.3)
    ctrl.setup(get_divergence("neyman"))
    ctrl.update(th.tensor(1.0))
    assert float(ctrl.lambda_) == pytest.approx(0.3)


def test_controller_state_roundtrip():
    ctrl = ClipRatioController(0.2, 0.05, 1.0)
    ctrl.setup(get_divergence("pearson"))
    ctrl.update(th.tensor(0.5))
    back = pickle.loads(pickle.dumps(ctrl))
    assert float(back.lambda_) == float(ctrl.lambda_) == pytest.approx(1.0 - 0.05 * (0.5 - 0.2) / 0.2)
    assert back.sign == -1 and back.target_clip_ratio == 0.2
    other = ClipRatioController()
    other.load_state_dict(ctrl.state_dict())
    assert float(other.lambda_) == float(ctrl.lambda_)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(target_clip_ratio=0.0), "target_clip_ratio"),
        (dict(target_clip_ratio=1.0), "target_clip_ratio"),
        (dict(lambda_lr=-0.1), "lambda_lr"),
        (dict(lambda_init=float("inf")), "lambda_init"),
    ],
)
def test_controller_bad_hyperparameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ClipRatioController(**kwargs)


def test_user_controller_subclass():
    class Halving(LambdaController):
        def update(self, clip_ratio):
            self.lambda_ = self.lambda_ / 2 + clip_ratio
            return self.lambda_

    ctrl = Halving(4.0)
    ctrl.setup(get_divergence("neyman"))
    assert float(ctrl.update(th.tensor(0.5))) == pytest.approx(2.5)


def test_reading_the_weights_moves_no_state():
    """``policy_step.weights(update=False)`` (the benchmarks' diagnostic read) gives the weights of the current λ and
    advantage scale and moves neither; the training path (``update=True``, its new state applied) moves both."""
    from sb3_frpo import FRPO
    from sb3_frpo.common.objectives import advantage

    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", learning_starts=100, buffer_size=1000, seed=0)
    model.learn(300)
    data = model.replay_buffer.sample(256)
    q_targets, values = model._target_q_values(data.observations, data.actions), model.value_net(data.observations)
    lam, var = model.lambda_controller.lambda_.clone(), model.adv_running_var.clone()
    _, read, _ = model.policy_step.weights(model, q_targets, values, model._get_step_state(), update=False)
    assert th.equal(model.lambda_controller.lambda_, lam) and th.equal(model.adv_running_var, var)
    scaled = advantage(q_targets, values.detach()) / th.sqrt(var + 1e-8)
    expected = regression_weights(scaled, lam, model.temperature, model.divergence, model.clip_margin, model.max_weight)
    assert th.allclose(read.weights, expected.weights)
    model._set_step_state(model.policy_step.weights(model, q_targets, values, model._get_step_state())[2])
    assert not th.equal(model.lambda_controller.lambda_, lam) and not th.equal(model.adv_running_var, var)
