"""The actor's step written out (sb3_frpo.common.fused) against autograd and torch.optim.SGD, and the buffer as tensors."""

import copy
import itertools

import numpy as np
import pytest
import torch as th
from torch import nn

from sb3_frpo import AWR_RECIPE, FRPO
from sb3_frpo.common.buffers import buffer_tensors
from sb3_frpo.common.fused import (
    FusedActorUpdate,
    gaussian_mean_gradients,
    relu_mlp_backward,
    relu_mlp_forward,
    sgd_momentum_,
)
from sb3_frpo.common.objectives import action_bound_loss, weighted_log_likelihood_loss
from sb3_frpo.common.policies import gaussian_log_prob


def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(itertools.pairwise(sizes)):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def test_the_mlp_backward_is_autograd_s():
    th.manual_seed(0)
    net = _mlp([5, 16, 8, 3])
    x, g = th.randn(32, 5), th.randn(32, 3)
    net(x).backward(g)
    layers = [(m.weight, m.bias) for m in net if isinstance(m, nn.Linear)]
    out, inputs = relu_mlp_forward(x, layers)
    assert th.allclose(out, net(x))
    for (dw, db), (w, b) in zip(relu_mlp_backward(g, inputs, layers), layers, strict=True):
        assert th.allclose(dw, w.grad, atol=1e-6) and th.allclose(db, b.grad, atol=1e-6)


@pytest.mark.parametrize("penalty", [None, 10.0])
def test_the_gaussian_gradients_are_autograd_s_at_means_beyond_the_bounds(penalty):
    th.manual_seed(1)
    mean = (th.randn(64, 3) * 1.5).requires_grad_()  # many components beyond [-1, 1]: the penalty is active
    log_std = th.tensor([-0.9, -0.5, 0.2], requires_grad=True)
    actions, weights = th.randn(64, 3), th.rand(64, 1) * 3
    loss = weighted_log_likelihood_loss(gaussian_log_prob(mean, log_std, actions), weights)
    if penalty is not None:
        loss = loss + penalty * action_bound_loss(mean)
    loss.backward()
    ours, grad_mean, grad_log_std = gaussian_mean_gradients(mean.detach(), log_std.detach(), actions, weights, penalty)
    assert th.allclose(ours, loss.detach(), rtol=1e-6)
    assert th.allclose(grad_mean, mean.grad, atol=1e-7)
    assert th.allclose(grad_log_std, log_std.grad, atol=1e-6)


@pytest.mark.parametrize("dampening", [0.0, 0.1])
def test_sgd_momentum_is_torch_s_bit_for_bit(dampening):
    th.manual_seed(2)
    ours = [th.randn(4, 3), th.randn(3)]
    theirs = [p.clone().requires_grad_() for p in ours]
    optimizer = th.optim.SGD(theirs, lr=0.1, momentum=0.9, dampening=dampening)
    buffers: list = [None, None]
    for _ in range(3):
        grads = [th.randn_like(p) for p in ours]
        for p, g in zip(theirs, grads, strict=True):
            p.grad = g.clone()
        optimizer.step()
        buffers = sgd_momentum_(ours, grads, buffers, 0.1, 0.9, dampening)
        for a, b in zip(ours, theirs, strict=True):
            assert th.equal(a, b.detach())
        for buffer, p in zip(buffers, theirs, strict=True):
            assert th.equal(buffer, optimizer.state[p]["momentum_buffer"])


def _recipe_model(**kwargs) -> FRPO:
    recipe = {**AWR_RECIPE, "train_freq": 256, "critic_gradient_steps": 3, "actor_gradient_steps": 5, **kwargs}
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=3, **recipe)
    model.learn(512)
    return model


@pytest.mark.parametrize("fixed_std", [0.4, None])
def test_a_fused_actor_step_equals_the_autograd_step(fixed_std):
    """The same batch, weights and state: the actor's parameters and SGD's momentum after one step of each path."""
    policy_kwargs = {**AWR_RECIPE["policy_kwargs"], "fixed_std": fixed_std}
    model = _recipe_model(policy_kwargs=policy_kwargs)
    assert FusedActorUpdate.unsupported(model) is None
    with th.no_grad():  # the mean beyond the action bounds: the penalty's gradient is part of the check
        model.actor.mu.bias.add_(1.5)
    twin = copy.deepcopy(model)
    data = buffer_tensors(model.replay_buffer).sample(64, th.Generator().manual_seed(0))
    state = model._get_step_state()

    loss, stats, new_state = model.policy_step.actor_losses(model, data, state)
    model.policy.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    model.policy.optimizer.step()

    fused = FusedActorUpdate.for_model(twin)
    assert fused is not None
    with th.no_grad():
        values = twin.value_net(data.observations)
    fused_stats, fused_state = twin.policy_step.fused_actor_step(
        twin, fused, data.observations, fused.features(data.observations), data.actions, values, None, twin._get_step_state()
    )
    assert th.allclose(fused_stats["actor_loss"], stats["actor_loss"], rtol=1e-5)
    assert set(fused_stats) == set(stats) and th.equal(fused_state["lambda"], new_state["lambda"])
    for (name, p), q in zip(model.actor.named_parameters(), twin.actor.parameters(), strict=True):
        assert th.allclose(p, q, atol=1e-6), name
        ours, theirs = model.policy.optimizer.state[p], twin.policy.optimizer.state[q]
        assert th.allclose(ours["momentum_buffer"], theirs["momentum_buffer"], atol=1e-6), name


def test_the_fused_path_is_declined_with_a_reason():
    policy_kwargs = {**AWR_RECIPE["policy_kwargs"], "optimizer_class": th.optim.Adam, "optimizer_kwargs": {}}
    model = _recipe_model(policy_kwargs=policy_kwargs)
    assert "Adam" in FusedActorUpdate.unsupported(model)
    assert FusedActorUpdate.for_model(model) is None
    model.learn(256)  # trains with autograd instead


def test_the_buffer_as_tensors_holds_what_sample_returns():
    """Every row of the buffer, with its Monte-Carlo return and its truncation's bootstrap spread to fixed shapes."""
    model = _recipe_model()
    buffer = model.replay_buffer
    tensors = buffer_tensors(buffer)
    assert tensors is not None and tensors.n_rows == buffer.size()
    rows = np.arange(buffer.size())
    direct = buffer.samples_at(rows, np.zeros_like(rows))
    assert th.equal(tensors.fields["observations"], direct.observations)
    assert th.equal(tensors.fields["returns"], direct.returns)
    assert len(direct.bootstrap_rows) > 0  # Pendulum's episodes end by the time limit: their returns bootstrap
    discounts = tensors.fields["bootstrap_discounts"]
    assert th.equal(discounts[direct.bootstrap_rows], direct.bootstrap_discounts)
    assert int((discounts > 0).sum()) == len(direct.bootstrap_rows)
    # the value target's Eq. (33) targets are the same from either form of the rows
    with th.no_grad():
        ours = model.value_objective.targets(model.value_target, tensors.gather(th.as_tensor(rows)))
        theirs = model.value_objective.targets(model.value_target, direct)
    assert th.allclose(ours.value_targets, theirs.value_targets) and th.equal(ours.next_values, theirs.next_values)
