"""The per-state step's target policy π̂ (hard copy or Polyak), acting with it, and the mean's trust region (P7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch as th

from sb3_frpo import FRPO
from sb3_frpo.common.objectives import mean_trust_region_penalty

SMALL = dict(learning_starts=64, batch_size=32, buffer_size=1000, seed=0, policy_kwargs=dict(net_arch=[16]))


def same(a: th.nn.Module, b: th.nn.Module) -> bool:
    return all(th.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(target_policy_interval=10, target_policy_tau=0.01), ValueError, "choose one"),
        (dict(act_with_target_policy=True), ValueError, "act_with_target_policy needs a target policy"),
        (dict(mean_trust_region=0.01), ValueError, "mean_trust_region needs a target policy"),
        (dict(target_policy_interval=0), ValueError, "target_policy_interval must be a positive integer or None, got 0"),
        (dict(target_policy_tau=1.5), ValueError, r"target_policy_tau must lie in \(0, 1"),
        (dict(act_with_target_policy="yes", target_policy_interval=5), TypeError, "act_with_target_policy must be"),
    ],
)
def test_bad_target_policy_arguments_are_refused(kwargs, error, match):
    with pytest.raises(error, match=match):
        FRPO("MlpPolicy", "Pendulum-v1", policy_actions="policy", **SMALL, **kwargs)


def test_the_paper_step_and_discrete_actions_refuse_what_they_cannot_honour():
    with pytest.raises(ValueError, match="target_policy_interval controls the per-state policy step"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", target_policy_interval=10, **SMALL)
    with pytest.raises(ValueError, match="mean_trust_region holds the Gaussian policy's mean"):
        FRPO("MlpPolicy", "CartPole-v1", policy_actions="policy", target_policy_interval=10, mean_trust_region=0.01, **SMALL)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_hard_copy_every_k_gradient_steps(env_id):
    model = FRPO("MlpPolicy", env_id, policy_actions="policy", target_policy_interval=5, **SMALL)
    assert model.actor_target is not None and same(model.actor, model.actor_target)
    assert not any(p.requires_grad for p in model.actor_target.parameters())
    model.learn(80)  # 16 gradient steps after learning starts
    for _ in range(6):
        model.train(gradient_steps=1, batch_size=32)
        assert same(model.actor, model.actor_target) == (model._n_updates % 5 == 0)


def test_polyak_target_policy_and_acting_with_it(tmp_path):
    model = FRPO(
        "MlpPolicy", "Pendulum-v1", policy_actions="policy", target_policy_tau=0.1, act_with_target_policy=True, **SMALL
    )
    model.learn(80)
    before = {k: v.clone() for k, v in model.actor_target.state_dict().items()}
    model.train(gradient_steps=1, batch_size=32)
    actor = model.actor.state_dict()
    for k, v in model.actor_target.state_dict().items():
        assert th.allclose(v, before[k] + 0.1 * (actor[k] - before[k]), atol=1e-6)
    obs = np.zeros((1, 3), dtype=np.float32)
    expected = model.actor_target(th.as_tensor(obs), deterministic=True).detach().numpy()
    assert np.allclose(model.predict(obs, deterministic=True)[0], expected * 2.0)  # unscaled to Pendulum's [-2, 2]
    model.save(tmp_path / "m")
    loaded = FRPO.load(tmp_path / "m", device="cpu")
    assert loaded.act_with_target_policy and same(loaded.actor_target, model.actor_target)


def test_mean_trust_region_by_hand_and_in_training(tmp_path):
    mean = th.tensor([[0.5, 0.0], [0.1, 0.0]], requires_grad=True)
    prior = th.zeros(2, 2)
    log_std = th.log(th.tensor([0.5, 1.0]))
    penalty, log_alpha = mean_trust_region_penalty(mean, prior, log_std, th.zeros(2), 0.1, dual_lr=0.01)
    kl = th.tensor([(0.25 + 0.01) / 2 / (2 * 0.25), 0.0])  # E_s (μ - μ̂)² / (2σ̂²) per dimension
    assert th.allclose(log_alpha, 0.01 * (kl / 0.1 - 1.0))
    assert float(penalty) == pytest.approx(float((th.exp(log_alpha) * kl).sum()))
    penalty.backward()
    assert mean.grad is not None and float(mean.grad[0, 1]) == 0.0

    model = FRPO(
        "MlpPolicy", "Pendulum-v1", policy_actions="policy", target_policy_interval=20, mean_trust_region=1e-3, **SMALL
    )
    assert float(model.log_mean_multiplier[0]) == pytest.approx(math.log(10.0))
    model.learn(120)
    assert not th.equal(model.log_mean_multiplier, th.full((1,), math.log(10.0)))
    model.save(tmp_path / "m")
    assert th.equal(FRPO.load(tmp_path / "m", device="cpu").log_mean_multiplier, model.log_mean_multiplier)
