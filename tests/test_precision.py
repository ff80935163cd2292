"""
``precision="bf16"`` at the magnitudes a trained agent has: the values the algorithm subtracts — the
advantage ``min_i Q̂_i(s, a) - V(s)`` (Eq. 32) and the per-state step's candidate values ``Q̂(s, a_i)`` within a
state ((P1)) — keep float32 resolution under the model's own bfloat16 autocast at Q ≈ 300, where a bfloat16 output
is spaced by 2. The hidden layers run in bfloat16 (emulated on a CPU without native bf16: the same rounding, slower),
the output layers in float32 (``sb3_frpo.common.torch_layers.float32_output``).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch as th
from pendulum_expert import swing_up

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.common.objectives import candidate_advantages
from sb3_frpo.common.torch_layers import BatchedMLP, Candidates, float32_output
from sb3_frpo.datasets import collect

Q_LEVEL = 300.0  # a trained Hopper critic sits at Q ≈ 100-300 (returns of 1000-3000)
SPREAD = 0.5  # the quantities' spread in float32: close actions' Q differ by ~0.5
ATOL = 1e-2  # the mean absolute difference from float32 (a bf16 output at 300 is off by up to 1, spaced by 2)
MIN_CORR = 0.999
N = 8  # candidate actions per state
DEVICES = ["cpu", pytest.param("cuda", marks=pytest.mark.skipif(not th.cuda.is_available(), reason="no CUDA device"))]


def output_layers(net: th.nn.Module) -> list[th.nn.Module]:
    """The output layer of each member of a critic (fused or SB3's) or of V."""
    if isinstance(net, BatchedMLP):
        return [net.layers[-1]]
    if hasattr(net, "q_networks"):
        return [q_net[-1] for q_net in net.q_networks]
    return [net.v_net[-1]]


def move(nets: list[th.nn.Module], measure, spread: float = SPREAD, level: float = Q_LEVEL) -> None:
    """
    Scale the output layers' weights of ``nets`` so that ``measure()`` (float32) has standard deviation ``spread``,
    then shift their biases so that each net's outputs average ``level``: ``measure()`` is linear in the scale.
    """
    with th.no_grad():
        scale = spread / float(measure()[0].std())
        for net in nets:
            for layer in output_layers(net):
                layer.weight.mul_(scale)
                layer.bias.mul_(scale)
        for net, mean in zip(nets, measure()[1], strict=True):
            for layer in output_layers(net):
                layer.bias.add_(level - mean)


def in_bf16(model, measure) -> th.Tensor:
    """``measure()`` under the model's own bf16 autocast (emulated where the CPU has no native bfloat16)."""
    dtype = model._autocast_dtype
    model._autocast_dtype = th.bfloat16
    try:
        with model.mixed_precision():
            return measure()[0]
    finally:
        model._autocast_dtype = dtype


def assert_float32_resolution(model, measure) -> None:
    with th.no_grad():
        exact = measure()[0]
        rounded = in_bf16(model, measure)
    assert rounded.dtype == th.float32
    error = (rounded - exact).abs()
    corr = np.corrcoef(rounded.flatten().cpu().numpy(), exact.flatten().cpu().numpy())[0, 1]
    note = f"mean |error| {float(error.mean()):.4f}, max {float(error.max()):.4f}, correlation {corr:.5f}"
    assert float(error.mean()) < ATOL, note
    assert corr > MIN_CORR, note


def replay_advantage(model, obs, actions):
    """Eq. (32) at replayed actions, with the means of Q̂ (the min over critics) and V for :func:`move`."""

    def measure():
        q = model.critic_target.q_values(obs, actions).min(dim=1, keepdim=True).values
        v = model.value_net(obs)
        return q - v, [float(q.mean()), float(v.mean())]

    return measure


def candidate_values(model, obs, candidates):
    """(P1): ``min_i Q̂_i(s, a_i)`` of the candidates, centred on the state's policy value; the mean of Q̂."""

    def measure():
        q = model.critic_target.candidate_q_values(obs, candidates).min(dim=-1).values
        return candidate_advantages(q, candidates.probs), [float(q.mean())]

    return measure


def states(model, n: int = 512) -> th.Tensor:
    generator = th.Generator().manual_seed(1)
    return th.randn((n, *model.observation_space.shape), generator=generator).to(model.device)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("fused", [True, False], ids=["fused", "sb3-critic"])
def test_continuous_advantage_and_candidates_keep_float32_resolution_at_q_300(device, fused):
    model = FRPO(
        "MlpPolicy", "Hopper-v5", policy_actions="replay", policy_kwargs=dict(fused_critic=fused), device=device, seed=0
    )
    obs = states(model)
    actions = th.rand((len(obs), 3), generator=th.Generator().manual_seed(2)).to(model.device) * 2 - 1
    advantage = replay_advantage(model, obs, actions)
    move([model.critic_target, model.value_net], advantage)
    assert_float32_resolution(model, advantage)

    model = FRPO(
        "MlpPolicy", "Hopper-v5", policy_actions="policy", policy_kwargs=dict(fused_critic=fused), device=device, seed=0
    )
    with th.no_grad():  # the actions of π_k, drawn once (in float32) for both precisions
        th.manual_seed(3)
        candidates = model.actor.candidates(obs, N)
    values = candidate_values(model, obs, candidates)
    move([model.critic_target], values)
    assert_float32_resolution(model, values)


@pytest.mark.parametrize("device", DEVICES)
def test_discrete_advantage_and_candidates_keep_float32_resolution_at_q_300(device):
    model = FRPO("MlpPolicy", "CartPole-v1", policy_actions="replay", device=device, seed=0)
    obs = states(model)
    actions = th.randint(0, 2, (len(obs), 1), generator=th.Generator().manual_seed(2)).to(model.device)
    advantage = replay_advantage(model, obs, actions)
    move([model.critic_target, model.value_net], advantage)
    assert_float32_resolution(model, advantage)

    model = FRPO("MlpPolicy", "CartPole-v1", policy_actions="policy", device=device, seed=0)
    with th.no_grad():
        candidates = model.actor.candidates(obs)  # every action, with π_k's probabilities
    values = candidate_values(model, obs, candidates)
    move([model.critic_target], values)
    assert_float32_resolution(model, values)


@pytest.mark.parametrize("device", DEVICES)
def test_offline_advantage_keeps_float32_resolution_at_q_300(device):
    data = collect("Pendulum-v1", swing_up, 200, noise_std=0.3, seed=0, kind="medium")
    model = OfflineFRPO("MlpPolicy", None, dataset=data, device=device, seed=0)
    obs = states(model)
    actions = th.rand((len(obs), 1), generator=th.Generator().manual_seed(2)).to(model.device) * 2 - 1
    advantage = replay_advantage(model, obs, actions)
    move([model.critic_target, model.value_net], advantage)
    assert_float32_resolution(model, advantage)


def test_a_fitted_critic_at_q_300_keeps_its_within_state_differences():
    """
    Not moved but fitted: FRPO's critic regressed onto a smooth Q ≈ 300 (spread 50 over states, a few units over
    actions) for 1500 Adam steps, so that 300 comes out of the hidden layers' weights, not a shifted bias. The hidden
    layers' bfloat16 rounding is then what is left (measured: a mean error of ~3% of the within-state spread, where
    rounding the output too gives ~20%): the centred candidate values correlate above 0.998 with float32's.
    """
    th.manual_seed(0)
    model = FRPO("MlpPolicy", "Hopper-v5", policy_actions="policy", seed=0)
    critic = model.critic_target.requires_grad_(True)  # the target's copy, fitted directly
    w_state, w_action = th.randn(11), th.randn(11, 3)

    def target(o, a):
        return Q_LEVEL + 50 * th.tanh(o @ w_state / 3) + 2 * ((o @ w_action) * a).sum(1) - (a**2).sum(1)

    optimizer = th.optim.Adam(critic.parameters(), lr=1e-3)
    for _ in range(1500):
        o, a = th.randn(256, 11), th.rand(256, 3) * 2 - 1
        loss = (critic.q_values(o, a) - target(o, a).unsqueeze(1)).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    obs = states(model)
    mean = th.rand(len(obs), 1, 3) * 1.6 - 0.8
    actions = mean + 0.2 * th.randn(len(obs), N, 3)
    candidates = Candidates(th.zeros(len(obs), N), None, actions)
    values = candidate_values(model, obs, candidates)
    with th.no_grad():
        exact = values()[0]
        rounded = in_bf16(model, values)
    assert abs(float(critic.q_values(obs, actions[:, 0]).mean()) - Q_LEVEL) < 30  # fitted to the level
    error = float((rounded - exact).abs().mean()) / float(exact.std())
    corr = np.corrcoef(rounded.flatten().numpy(), exact.flatten().numpy())[0, 1]
    assert error < 0.08 and corr > 0.998, f"mean |error| / spread {error:.3f}, correlation {corr:.5f}"


def test_float32_output_leaves_autocast_and_is_the_layer_without_it():
    layer = th.nn.Linear(16, 1)
    h = th.randn(64, 16)
    assert th.equal(float32_output(layer, h), layer(h))  # without autocast: the layer, the same arithmetic
    with th.autocast("cpu", dtype=th.bfloat16):
        inside = float32_output(layer, h.bfloat16())
        rounded = layer(h.bfloat16())
    assert inside.dtype == th.float32 and rounded.dtype == th.bfloat16
    assert th.allclose(inside, layer(h.bfloat16().float()), atol=1e-6, rtol=0)
