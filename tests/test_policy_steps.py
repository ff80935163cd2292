"""The policy step as an object: the pure state-update rules, the steps' public spelling, and losses that write nothing."""

from __future__ import annotations

import math

import pytest
import torch as th

from sb3_frpo import FRPO
from sb3_frpo.common.lambda_controllers import ClipRatioController, LambdaController
from sb3_frpo.common.objectives import (
    candidate_advantages,
    per_state_actor_loss,
    scale_advantages,
    std_trust_region_penalty,
    temperature_dual_update,
)
from sb3_frpo.common.policy_steps import PerStatePolicyStep, PolicyStep, ReplayPolicyStep, get_policy_step
from sb3_frpo.divergences import get_divergence

SMALL = dict(learning_starts=64, batch_size=32, buffer_size=1000, seed=0, policy_kwargs=dict(net_arch=[16]))


def test_scale_advantages_by_hand():
    adv = th.tensor([1.0, -1.0, 3.0, -3.0])  # batch variance 5
    scaled, var, count = scale_advantages(adv, "running_std", th.tensor(1.0), th.tensor(0.0))
    assert float(var) == pytest.approx(5.0) and float(count) == 1.0  # the first call takes the batch variance
    assert th.allclose(scaled, adv / math.sqrt(5.0))
    read, var2, count2 = scale_advantages(adv, "running_std", th.tensor(4.0), th.tensor(10.0), update=False)
    assert float(var2) == 4.0 and float(count2) == 10.0 and th.allclose(read, adv / 2.0)
    batch, _, _ = scale_advantages(adv, "batch_std", th.tensor(1.0), th.tensor(0.0))
    assert th.allclose(batch, adv / math.sqrt(5.0))
    assert th.equal(scale_advantages(adv, "none", th.tensor(1.0), th.tensor(0.0))[0], adv)


def test_candidate_advantages_and_the_per_state_actor_loss_by_hand():
    q = th.tensor([[1.0, 3.0], [0.0, 4.0]])
    assert th.allclose(candidate_advantages(q, None), th.tensor([[-1.0, 1.0], [-2.0, 2.0]]))  # minus the sample mean
    probs = th.tensor([[0.75, 0.25], [0.5, 0.5]])
    assert th.allclose(candidate_advantages(q, probs), th.tensor([[-0.5, 1.5], [-2.0, 2.0]]))  # minus Σ p Q
    log_prob, w = th.log(th.tensor([[0.5, 0.5], [0.25, 0.75]])), th.tensor([[2.0, 0.0], [1.0, 1.0]])
    # samples: -(1/2)·mean_s Σ_i w_i log π_i = -(1/2)·(2 log .5 + log .25 + log .75)/2
    expected = -(2 * math.log(0.5) + math.log(0.25) + math.log(0.75)) / 4
    assert float(per_state_actor_loss(log_prob, w, None)) == pytest.approx(expected)
    expected_p = -((0.75 * 2 * math.log(0.5)) + (0.5 * math.log(0.25) + 0.5 * math.log(0.75))) / 2
    assert float(per_state_actor_loss(log_prob, w, probs)) == pytest.approx(expected_p)


def test_temperature_dual_step_and_its_bounds():
    # D_f = 2ε: log τ grows by lr·(2 - 1)
    assert float(temperature_dual_update(th.tensor(0.0), th.tensor(0.1), 0.05, lr=0.01)) == pytest.approx(0.01)
    assert float(temperature_dual_update(th.tensor(0.0), th.tensor(0.0), 0.05, lr=0.01)) == pytest.approx(-0.01)
    assert float(temperature_dual_update(th.tensor(6.9), th.tensor(100.0), 0.05)) == pytest.approx(6.907755, abs=1e-5)


def test_std_trust_region_penalty_returns_its_new_state():
    log_std = th.tensor([0.0, 0.0], requires_grad=True)
    penalty, ref, mult = std_trust_region_penalty(log_std, th.zeros(2), th.tensor(0.0), 0.01)
    assert float(penalty) == 0.0 and th.equal(ref, th.zeros(2))  # σ = σ_ref: no KL, the reference stays
    assert float(mult) == pytest.approx(-0.01)  # KL 0 < ε: log α falls by the dual rate
    ref0 = th.log(th.tensor([2.0, 2.0]))
    penalty, ref, mult = std_trust_region_penalty(log_std, ref0, th.tensor(0.0), 0.01)
    kl = 2 * (0 - math.log(2) + 0.5 * 4 - 0.5)  # Σ_d log(σ/σ_ref) + σ_ref²/(2σ²) - 1/2
    assert float(penalty) == pytest.approx(math.exp(float(mult)) * kl, rel=1e-5)
    assert float(mult) == pytest.approx(0.01 * (kl / 0.01 - 1)) and th.allclose(ref, ref0 * (1 - 5e-3))
    penalty.backward()
    assert log_std.grad is not None and ref.grad_fn is None and mult.grad_fn is None


def test_next_lambda_is_pure_and_older_controllers_still_work():
    ctrl = ClipRatioController(0.15, 0.1, 0.0)
    ctrl.setup(get_divergence("neyman"))
    new = ctrl.next_lambda(th.tensor(0.3))
    assert float(ctrl.lambda_) == 0.0 and float(new) == pytest.approx(0.1)  # + β (0.3 - 0.15)/0.15 for an upper bound
    assert float(ctrl.update(th.tensor(0.3))) == pytest.approx(0.1) and float(ctrl.lambda_) == pytest.approx(0.1)

    class OldStyle(LambdaController):  # the hook of earlier versions: update() alone
        def update(self, clip_ratio):
            self.lambda_ = self.lambda_ + clip_ratio
            return self.lambda_

    old = OldStyle(1.0)
    assert float(old.next_lambda(th.tensor(0.5))) == 1.5 and float(old.lambda_) == 1.0
    with pytest.raises(TypeError, match="must implement next_lambda"):

        class Nothing(LambdaController):
            pass


def test_policy_actions_takes_a_name_or_a_step_and_names_bad_values():
    assert isinstance(FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", **SMALL).policy_step, ReplayPolicyStep)
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_actions=PerStatePolicyStep(), **SMALL)  # the earlier spelling
    assert model.policy_actions == "policy" and model.value_net is None
    assert isinstance(get_policy_step("policy"), PerStatePolicyStep)
    with pytest.raises(ValueError, match=r"unknown policy_actions 'sampled'; choose one of \['policy', 'replay'\]"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_actions="sampled", **SMALL)
    assert issubclass(ReplayPolicyStep, PolicyStep) and ReplayPolicyStep.uses_value_network


@pytest.mark.parametrize("policy_actions", ["replay", "policy"])
@pytest.mark.parametrize("env_id", ["Pendulum-v1", "CartPole-v1"])
def test_losses_write_nothing_and_train_applies_the_new_state(policy_actions, env_id):
    extra = (
        dict(target_divergence=0.05, std_trust_region=0.01) if policy_actions == "policy" and env_id == "Pendulum-v1" else {}
    )
    model = FRPO("MlpPolicy", env_id, policy_actions=policy_actions, **SMALL, **extra)
    model.learn(200)
    names = model.policy_step.state_names
    before = {k: v.clone() for k, v in model._get_step_state().items()}
    data = model.replay_buffer.sample(32)
    targets = model.policy_step.targets(model, data)
    _, _, new_state = model.policy_step.losses(
        model, data.observations, data.actions, data.rewards, data.dones, targets, model._get_step_state()
    )
    assert set(new_state) == set(names)
    assert all(th.equal(before[k], v) for k, v in model._get_step_state().items())  # losses moved nothing
    model._set_step_state(new_state)
    assert all(th.equal(model._get_step_state()[k], new_state[k]) for k in names)
    assert not th.equal(before["adv_running_var"], new_state["adv_running_var"])
