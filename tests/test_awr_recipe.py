"""AWR's recipe: each of its choices as an FRPO argument, by hand where it is math, and the preset."""

from __future__ import annotations

import copy
import os

import numpy as np
import pytest
import torch as th
import yaml

from sb3_frpo import AWR_RECIPE, FRPO
from sb3_frpo.common.objectives import action_bound_loss, scaled_value_loss
from sb3_frpo.common.torch_layers import ObservationNormalizer

SMALL_AWR = {**copy.deepcopy(AWR_RECIPE), "train_freq": 256, "critic_gradient_steps": 4, "actor_gradient_steps": 6}


def test_action_bound_loss_and_scaled_value_loss_by_hand():
    mean = th.tensor([[0.5, 1.5], [-2.0, 0.0]])  # violations: 0.5 above, 1.0 below
    assert float(action_bound_loss(mean)) == pytest.approx(0.5 * (0.25 + 1.0) / 2)
    assert float(action_bound_loss(th.zeros(3, 2))) == 0.0
    v, g = th.tensor([[100.0], [300.0]]), th.tensor([[200.0], [200.0]])
    assert float(scaled_value_loss(v, g, 100.0)) == pytest.approx(0.5 * (1.0 + 1.0) / 2)  # AWR's 0.5·E[((G−V)/s)²]


def test_the_observation_normalizer_is_awr_s():
    norm = ObservationNormalizer((2,), samples=5, eps=0.01)
    x = th.tensor([[1.0, 3.0], [3.0, 3.0], [2.0, 3.0]])
    assert th.equal(norm(x), x)  # mean 0, std 1 until the first update
    norm.record(x.numpy())
    norm.update()
    assert norm.mean.tolist() == pytest.approx([2.0, 3.0])
    assert norm.std.tolist() == pytest.approx([np.std([1, 3, 2]), 0.01])  # a constant dimension: the eps floor
    norm.record(np.array([[6.0, 3.0], [6.0, 3.0], [6.0, 3.0]]))  # under 5 recorded so far: recorded whole (AWR's)
    norm.update()
    assert float(norm.count) == 6 and norm.mean.tolist() == pytest.approx([(6 + 18) / 6, 3.0])
    norm.record(np.array([[100.0, 0.0]]))
    norm.update()  # frozen: 5 samples or more recorded
    assert float(norm.count) == 6


def test_the_recipe_trains_in_awr_s_phases_with_its_own_learning_rates(tmp_path):
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **SMALL_AWR)
    groups = {g["name"]: g for g in model.policy.optimizer.param_groups}
    assert isinstance(model.policy.optimizer, th.optim.SGD) and groups["actor"]["momentum"] == 0.9
    mu = model.actor.mu.weight.detach()
    assert float(mu.abs().max()) <= 0.01 and float(model.actor.mu.bias.abs().max()) == 0.0  # AWR's init scale
    actor_before = [p.detach().clone() for p in model.actor.parameters()]
    model.learn(256)  # one iteration: 4 critic steps, then 6 actor steps
    assert model._n_updates == 10
    assert {g["name"]: g["lr"] for g in model.policy.optimizer.param_groups} == {
        "actor": 1e-4,
        "critic": 1e-2,
        "value": 1e-2,
    }
    assert not all(th.equal(a, b) for a, b in zip(actor_before, model.actor.parameters(), strict=True))
    assert float(model.policy.obs_normalizer.count) == 256  # the iteration's observations folded in
    # Q and V in AWR's value units (1/(1 − γ) = 100): with SGD at 1e-2 on raw targets Hopper's critics diverged
    assert model.critic.output_scale == model.value_net.output_scale == 100.0
    x = th.as_tensor(model.replay_buffer.observations[:4, 0])
    a = th.as_tensor(model.replay_buffer.actions[:4, 0])
    scaled = model.critic.q_values(x, a)
    model.critic.output_scale = None  # the MLP's own output
    assert th.allclose(scaled, 100.0 * model.critic.q_values(x, a))
    model.critic.output_scale = 100.0
    stored = model.replay_buffer.actions[: model.replay_buffer.pos, 0]
    obs = th.as_tensor(model.replay_buffer.observations[:8, 0])
    mean, _ = model.actor.mean_log_std(obs)
    assert th.allclose(model.actor(obs, deterministic=True), mean)  # the linear mean, no tanh
    assert np.abs(stored).max() <= 10  # stored as drawn (σ = 0.4: a few beyond ±1 are expected)
    model.save(tmp_path / "awr")
    loaded = FRPO.load(tmp_path / "awr", device="cpu")
    assert th.equal(loaded.policy.obs_normalizer.std, model.policy.obs_normalizer.std)
    assert tuple(loaded.gradient_phases) == (4, 6) and loaded.critic_learning_rate == 1e-2


def test_a_phase_moves_only_its_networks():
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **{**SMALL_AWR, "actor_gradient_steps": 1})
    model.learn(256)
    actor = [p.detach().clone() for p in model.actor.parameters()]
    critic = [p.detach().clone() for p in model.critic.parameters()]
    for _ in range(3):
        model.policy_step.gradient_step(model, model.replay_buffer.sample(32), moves=("critic", "value"))
    assert all(th.equal(a, b) for a, b in zip(actor, model.actor.parameters(), strict=True))
    assert not all(th.equal(a, b) for a, b in zip(critic, model.critic.parameters(), strict=True))


def test_the_recipe_s_arguments_are_checked_by_name():
    with pytest.raises(ValueError, match=r"critic_gradient_steps .* go together"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", critic_gradient_steps=200)
    with pytest.raises(ValueError, match="actor_gradient_steps must be a positive integer"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_actions="replay", critic_gradient_steps=2, actor_gradient_steps=0)
    with pytest.raises(ValueError, match="advantage_estimator: an argument of the replay step"):
        FRPO("MlpPolicy", "Pendulum-v1", advantage_estimator="td_lambda")
    with pytest.raises(ValueError, match="init_output_scale must be a positive number"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(actor_init_output_scale=-1.0))


def test_the_zoo_entry_is_the_preset():
    path = os.path.join(os.path.dirname(__import__("sb3_frpo").__file__), "hyperparams", "frpo_awr.yml")
    with open(path) as f:
        entry = yaml.safe_load(f)["Hopper-v5"]
    policy_kwargs = eval(entry.pop("policy_kwargs"), {"th": th})  # as rl_zoo3 reads it
    for key in ("n_timesteps", "policy", "divergence"):
        entry.pop(key)
    assert {**entry, "policy_kwargs": policy_kwargs} == AWR_RECIPE
