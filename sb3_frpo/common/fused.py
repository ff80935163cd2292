"""
The actor's gradient step of the replay step written out by hand, for AWR's data loop (``critic_gradient_steps`` and
``actor_gradient_steps``): a Gaussian policy's weighted log-likelihood (Eq. 27) and AWR's action-bound penalty
differentiated in closed form, back-propagated through the ReLU MLP of the mean, and SGD with momentum applied to the
parameters, with no autograd graph and no optimizer object in between.

On a CPU the actor's steps of AWR's recipe ([128, 64] networks, batch 256) spend most of their time around the
arithmetic: building the autograd graph, running its engine, the optimizer's per-parameter bookkeeping
(docs/performance.md measures it). The functions here do the same arithmetic in about a third of the time: the
same matrix products, the gradients of the same loss (equal to autograd's to float rounding, ``tests/test_fused.py``),
the same update as ``torch.optim.SGD`` (whose momentum buffers they read and write, so a model saved between the
two paths loads in either).

The pure parts (:func:`relu_mlp_forward`, :func:`relu_mlp_backward`, :func:`gaussian_mean_gradients`,
:func:`sgd_momentum_`) take tensors and return tensors; :class:`FusedActorUpdate` binds them to a model's actor and
optimizer, and :meth:`FusedActorUpdate.unsupported` says why a model cannot use it (it then trains with autograd).
"""

from __future__ import annotations

import math
from typing import Any

import torch as th
from torch import nn

from sb3_frpo.common.objectives import weighted_log_likelihood_loss

__all__ = [
    "FusedActorUpdate",
    "gaussian_mean_gradients",
    "relu_mlp_backward",
    "relu_mlp_forward",
    "sgd_momentum_",
]

_LOG_2PI = math.log(2 * math.pi)
Layers = list[tuple[th.Tensor, th.Tensor]]


def relu_mlp_forward(x: th.Tensor, layers: Layers) -> tuple[th.Tensor, list[th.Tensor]]:
    """
    ``y = L_n(relu(... relu(L_1(x))))`` with ``L_i(h) = h W_iᵀ + b_i``.

    :param x: the input, ``(B, in)``
    :param layers: ``(W_i, b_i)`` of each linear layer, first to last
    :return: the output and the input of each layer (``x`` first), for :func:`relu_mlp_backward`
    """
    inputs = [x]
    h = x
    for i, (weight, bias) in enumerate(layers):
        h = th.addmm(bias, h, weight.t())
        if i < len(layers) - 1:
            h = th.relu(h)
            inputs.append(h)
    return h, inputs


def relu_mlp_backward(grad_output: th.Tensor, inputs: list[th.Tensor], layers: Layers) -> Layers:
    """
    The gradients of a loss with respect to every ``(W_i, b_i)`` of :func:`relu_mlp_forward`, given its gradient with
    respect to the output: ``∂W_i = g_iᵀ h_{i-1}``, ``∂b_i = Σ_B g_i``, ``g_{i-1} = (g_i W_i)·[h_{i-1} > 0]``.

    :param grad_output: ``∂loss/∂y``, ``(B, out)``
    :param inputs: the layers' inputs that :func:`relu_mlp_forward` returned
    :param layers: the same layers
    :return: ``(∂W_i, ∂b_i)`` of each layer, first to last
    """
    grads: Layers = []
    g = grad_output
    for i in range(len(layers) - 1, -1, -1):
        h = inputs[i]
        grads.append((g.t().mm(h), g.sum(0)))
        if i > 0:
            g = th.ops.aten.threshold_backward(g.mm(layers[i][0]), h, 0.0)  # relu's gradient, where its output is positive
    return grads[::-1]


def gaussian_mean_gradients(
    mean: th.Tensor,
    log_std: th.Tensor,
    actions: th.Tensor,
    weights: th.Tensor,
    bound_penalty: float | None = None,
) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
    """
    The loss ``-E[w·log N(a; μ, diag σ²)] + c·0.5·E[Σ_d min(μ_d + 1, 0)² + max(μ_d − 1, 0)²]`` (Eq. 27 with AWR's
    action-bound penalty of weight ``c``, ``learning/rl_agent.py``: ``_action_bound_loss``) and its gradients with
    respect to the mean and to ``log σ``:

    - ``∂/∂μ = (−w·(a − μ)/σ² + c·(min(μ + 1, 0) + max(μ − 1, 0)))/B``;
    - ``∂/∂log σ_d = −Σ_B w·((a_d − μ_d)²/σ_d² − 1)/B``.

    :param mean: ``μ(s)``, ``(B, d)``
    :param log_std: ``log σ``, ``(d,)``
    :param actions: ``a``, ``(B, d)``
    :param weights: ``w``, ``(B, 1)`` (no gradient)
    :param bound_penalty: ``c``; ``None``: no penalty
    :return: the loss, ``∂loss/∂μ`` ``(B, d)`` and ``∂loss/∂log σ`` ``(d,)``
    """
    n = mean.shape[0]
    inv_var = th.exp(-2.0 * log_std)
    diff = actions - mean
    z2 = diff.pow(2) * inv_var
    log_prob = (-0.5 * z2 - log_std - 0.5 * _LOG_2PI).sum(dim=-1, keepdim=True)
    loss = weighted_log_likelihood_loss(log_prob, weights)  # Eq. (27)
    grad_mean = (weights * diff) * (inv_var * (-1.0 / n))
    if bound_penalty is not None:
        violation = th.clamp(mean + 1.0, max=0.0) + th.clamp(mean - 1.0, min=0.0)
        loss = loss + bound_penalty * 0.5 * violation.pow(2).sum(-1).mean()  # action_bound_loss, from the violation
        grad_mean = grad_mean + violation * (bound_penalty / n)
    grad_log_std = (weights * (z2 - 1.0)).sum(0) * (-1.0 / n)
    return loss, grad_mean, grad_log_std


def sgd_momentum_(
    params: list[th.Tensor],
    grads: list[th.Tensor],
    buffers: list[th.Tensor | None],
    lr: float,
    momentum: float,
    dampening: float = 0.0,
) -> list[th.Tensor]:
    """
    ``torch.optim.SGD``'s step (no weight decay, no Nesterov), in place: ``b ← μ·b + (1 − dampening)·g`` (``b = g``
    at the first step), ``θ ← θ − lr·b``.

    :param params: the parameters, updated in place
    :param grads: their gradients
    :param buffers: their momentum buffers (``None`` before the first step); updated in place
    :param lr: the learning rate
    :param momentum: μ (0: plain SGD)
    :param dampening: SGD's dampening
    :return: the momentum buffers (the ones given, or the new ones)
    """
    if momentum == 0:
        th._foreach_add_(params, grads, alpha=-lr)
        return [b for b in buffers if b is not None]
    new = [b is None for b in buffers]
    started = [b for b in buffers if b is not None]
    if started:
        th._foreach_mul_(started, momentum)
        th._foreach_add_(started, [g for g, first in zip(grads, new, strict=True) if not first], alpha=1 - dampening)
    out = [th.clone(g).detach() if b is None else b for g, b in zip(grads, buffers, strict=True)]
    th._foreach_add_(params, out, alpha=-lr)
    return out


class FusedActorUpdate:
    """
    One actor step of Eq. (27) on a Gaussian actor with a ReLU MLP mean (``GaussianActor``), by hand: forward,
    closed-form gradients, back-propagation, and the SGD step of the actor's parameter group. Built for a model by
    :meth:`for_model`; the features (the normalized observations) are read precomputed, since the actor's features
    extractor has no parameters.
    """

    def __init__(self, actor: Any, optimizer: th.optim.Optimizer, group: dict[str, Any]):
        linears = [m for m in actor.latent_pi if isinstance(m, nn.Linear)] + [actor.mu]
        self.actor = actor
        self.optimizer = optimizer
        self.group = group
        self.layers: Layers = [(m.weight, m.bias) for m in linears]
        self.squash_mean = bool(actor.squash_mean)
        self.learned_std = actor.fixed_std is None
        self.params: list[th.Tensor] = [p for layer in self.layers for p in layer]
        if self.learned_std:
            self.params.append(actor.log_std)

    @staticmethod
    def unsupported(model: Any) -> str | None:
        """Why ``model``'s actor steps cannot be fused (its actor, optimizer or precision), or ``None`` if they can."""
        from sb3_frpo.common.policies import GaussianActor

        actor = getattr(model, "actor", None)
        if type(actor) is not GaussianActor:
            return f"the actor is a {type(actor).__name__}, not a GaussianActor"
        if getattr(model, "_autocast_dtype", None) is not None:
            return "the gradient step runs in bf16 (autocast)"
        modules = list(actor.latent_pi)
        if not all(isinstance(m, nn.Linear if i % 2 == 0 else nn.ReLU) for i, m in enumerate(modules)):
            return f"the mean's MLP is not Linear and ReLU layers: {actor.latent_pi}"
        if any(p.requires_grad for p in actor.features_extractor.parameters()):
            return "the actor's features extractor has trainable parameters"
        optimizer = model.policy.optimizer
        if type(optimizer) is not th.optim.SGD:
            return f"the optimizer is {type(optimizer).__name__}, not torch.optim.SGD"
        groups = [g for g in optimizer.param_groups if g.get("name") == "actor"]
        if len(groups) != 1:
            return "the optimizer has no single 'actor' parameter group"
        group = groups[0]
        if group["weight_decay"] != 0 or group["nesterov"] or group["maximize"]:
            return "SGD with weight decay, Nesterov momentum or maximize"
        expected = {id(p) for p in FusedActorUpdate(actor, optimizer, group).params}
        if {id(p) for p in group["params"]} != expected:
            return "the actor's parameter group holds other parameters than the mean's layers and log σ"
        return None

    @classmethod
    def for_model(cls, model: Any) -> FusedActorUpdate | None:
        """The fused update of ``model``'s actor, or ``None`` where :meth:`unsupported` gives a reason."""
        if cls.unsupported(model) is not None:
            return None
        group = next(g for g in model.policy.optimizer.param_groups if g.get("name") == "actor")
        return cls(model.actor, model.policy.optimizer, group)

    def features(self, observations: th.Tensor) -> th.Tensor:
        """The actor's features of ``observations`` (its extractor: the observation normalizer, flattening)."""
        with th.no_grad():
            return self.actor.extract_features(observations, self.actor.features_extractor)

    def step(
        self, features: th.Tensor, actions: th.Tensor, weights: th.Tensor, bound_penalty: float | None = None
    ) -> th.Tensor:
        """
        One gradient step of the weighted log-likelihood (Eq. 27, plus AWR's penalty) on a batch; returns the loss
        before the step (the value autograd's path logs).
        """
        with th.no_grad():
            out, inputs = relu_mlp_forward(features, self.layers)
            mean = th.tanh(out) if self.squash_mean else out
            raw_log_std = self.actor.log_std
            log_std = raw_log_std
            if self.learned_std:
                log_std = raw_log_std.clamp(self.actor.log_std_min, self.actor.log_std_max)
            loss, grad_mean, grad_log_std = gaussian_mean_gradients(mean, log_std, actions, weights, bound_penalty)
            grad_out = grad_mean * (1.0 - mean.pow(2)) if self.squash_mean else grad_mean
            grads = [g for layer in relu_mlp_backward(grad_out, inputs, self.layers) for g in layer]
            if self.learned_std:  # clamp's gradient: where log σ is inside its bounds (inclusive, as autograd's)
                inside = (raw_log_std >= self.actor.log_std_min) & (raw_log_std <= self.actor.log_std_max)
                grads.append(grad_log_std * inside)
            state = self.optimizer.state
            buffers = [state[p].get("momentum_buffer") for p in self.params]
            group = self.group
            buffers = sgd_momentum_(self.params, grads, buffers, group["lr"], group["momentum"], group["dampening"])
            if group["momentum"] != 0:
                for p, buffer in zip(self.params, buffers, strict=True):
                    state[p]["momentum_buffer"] = buffer
        return loss
