"""
The fast path computes what a plain implementation computes: fused twin critics, one optimizer, one backward and
foreach Polyak updates against separate nn.Linear critics, single-tensor Adams, a backward pass per loss and SB3's
polyak_update, on the same batch from the same weights: the replay step (Algorithm 1) and the per-state step.
"""

import copy

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.utils import polyak_update
from torch import nn

from sb3_frpo import FRPO
from sb3_frpo.common.frpo_base import ADVANTAGE_EMA_RATE
from sb3_frpo.common.objectives import (
    advantage,
    candidate_advantages,
    critic_loss,
    lambda_update,
    monte_carlo_value_loss,
    per_state_actor_loss,
    per_state_weights,
    q_target,
    regression_weights,
    scale_advantages,
    update_running_variance,
    weighted_log_likelihood_loss,
)
from sb3_frpo.common.policies import gaussian_log_prob
from sb3_frpo.frpo.policies import FusedContinuousCritic


def unfuse(critic: FusedContinuousCritic) -> list[nn.Sequential]:
    """The fused critic's members as separate nn.Linear MLPs with the same weights."""
    nets = []
    for i in range(critic.n_critics):
        layers = []
        for j, layer in enumerate(critic.layers):
            linear = nn.Linear(layer.in_features, layer.out_features)
            with th.no_grad():
                linear.weight.copy_(layer.weight[i].t())
                linear.bias.copy_(layer.bias[i, 0])
            layers.append(linear)
            if j < len(critic.layers) - 1:
                layers.append(nn.ReLU())
        nets.append(nn.Sequential(*layers))
    return nets


class PlainReference:
    """Algorithm 1 written out with separate networks and optimizers (the shape of SAC's train())."""

    def __init__(self, model: FRPO):
        self.model = model
        self.actor = copy.deepcopy(model.actor)
        self.q = unfuse(model.critic)
        self.q_target = unfuse(model.critic_target)
        self.v = copy.deepcopy(model.value_net)
        self.v_target = copy.deepcopy(model.value_target)
        lr = model.lr_schedule(1.0)
        self.opt_actor = th.optim.Adam(self.actor.parameters(), lr=lr)
        self.opt_q = th.optim.Adam([p for net in self.q for p in net.parameters()], lr=lr)
        self.opt_v = th.optim.Adam(self.v.parameters(), lr=lr)
        self.lam = model.lambda_controller.lambda_.clone()
        self.var, self.count = model.adv_running_var.clone(), model.adv_update_count.clone()

    def qs(self, nets, obs, actions):
        x = th.cat([obs, actions], dim=1)
        return th.cat([net(x) for net in nets], dim=1)

    def step(self, data):
        m = self.model
        values = self.v(data.observations)
        with th.no_grad():
            adv = advantage(self.qs(self.q_target, data.observations, data.actions), values)
            self.var, self.count = update_running_variance(self.var, self.count, adv, ADVANTAGE_EMA_RATE)
            w = regression_weights(
                adv / th.sqrt(self.var + 1e-8), self.lam, m.temperature, m.divergence, m.clip_margin, m.max_weight
            )
            self.lam = lambda_update(self.lam, w.clip_ratio, m.target_clip_ratio, m.lambda_lr, m.divergence.lambda_sign)
            next_v = self.v_target(data.next_observations)
            returns = data.returns.clone()
            for k, row in enumerate(data.bootstrap_rows.tolist()):
                returns[row] += data.bootstrap_discounts[k] * self.v_target(data.bootstrap_observations[k : k + 1])[0]
        value_loss = monte_carlo_value_loss(values, returns, data.returns_mask)
        self.opt_v.zero_grad()
        value_loss.backward()
        self.opt_v.step()

        target = q_target(data.rewards, data.dones, next_v, m.gamma)
        c_loss = critic_loss(self.qs(self.q, data.observations, data.actions), target)
        self.opt_q.zero_grad()
        c_loss.backward()
        self.opt_q.step()

        polyak_update(
            [p for net in self.q for p in net.parameters()], [p for net in self.q_target for p in net.parameters()], m.tau
        )
        polyak_update(self.v.parameters(), self.v_target.parameters(), m.tau)

        a_loss = weighted_log_likelihood_loss(self.actor.log_prob(data.observations, data.actions), w.weights)
        self.opt_actor.zero_grad()
        a_loss.backward()
        self.opt_actor.step()
        return value_loss.detach(), c_loss.detach(), a_loss.detach()


def train_step(model: FRPO, batch_size: int):
    """One gradient step of ``model.train`` on the batch the buffer samples next: that batch and the step's
    (value, critic, actor) losses."""
    state = np.random.get_state()
    data = model.replay_buffer.sample(batch_size)
    np.random.set_state(state)  # train() samples the same batch
    model._train_stats.reset()
    model.train(1, batch_size)
    stats = model._train_stats.read()
    return data, tuple(th.tensor(stats[key]) for key in ("value_loss", "critic_loss", "actor_loss"))


def trained_model(policy_step: str, divergence: str) -> FRPO:
    """A model of ``policy_step`` past 100 gradient steps: the buffer filled, every network away from its start."""
    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        policy_step=policy_step,
        divergence=divergence,
        learning_starts=200,
        batch_size=64,
        buffer_size=1000,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=0,
    )
    model.learn(300)
    return model


def flat(params):
    return th.cat([p.detach().reshape(-1) for p in params])


@pytest.mark.parametrize(
    "divergence, compile_update", [("neyman", False), ("pearson", False), ("kl", False), ("neyman", True)]
)
def test_fast_update_equals_plain_reference(divergence, compile_update):
    model = trained_model("replay", divergence)
    model.compile_update = compile_update  # the gradient steps below go through torch.compile
    model.policy.optimizer.state.clear()  # both sides start with fresh Adam moments
    ref = PlainReference(model)
    for step in range(5):
        data, fast_losses = train_step(model, 64)
        ref_losses = ref.step(data)
        for fast, plain in zip(fast_losses, ref_losses, strict=False):
            assert th.allclose(fast, plain, rtol=1e-5, atol=1e-6), (step, fast, plain)
    assert th.allclose(model.lambda_controller.lambda_, ref.lam, atol=1e-6)
    assert th.allclose(flat(model.actor.parameters()), flat(ref.actor.parameters()), atol=1e-5)
    assert th.allclose(flat(model.value_net.parameters()), flat(ref.v.parameters()), atol=1e-5)
    assert th.allclose(flat(model.value_target.parameters()), flat(ref.v_target.parameters()), atol=1e-5)
    for fused, plain in ((model.critic, ref.q), (model.critic_target, ref.q_target)):
        for i, net in enumerate(unfuse(fused)):
            assert th.allclose(flat(net.parameters()), flat(plain[i].parameters()), atol=1e-5)


BF16_LOSS_RTOL = 5e-2  # bfloat16 keeps 8 mantissa bits: ~0.4% per product, a few % on a loss
BF16_PARAM_ATOL = 3e-3  # 5 Adam steps of lr 3e-4 move a weight by at most 1.5e-3: bf16 may differ by twice that


def step_losses(model: FRPO, batch_size: int, rng: tuple) -> dict[str, float]:
    """The statistics of one step of ``model.train`` taken from the random state ``rng`` (numpy, torch)."""
    np.random.set_state(rng[0])
    th.set_rng_state(rng[1])
    model._train_stats.reset()
    model.train(1, batch_size)
    return model._train_stats.read()


@pytest.mark.parametrize("policy_actions", ["replay", "policy"])
def test_bf16_steps_stay_within_tolerance_of_float32(policy_actions):
    """precision='bf16' (matrix products in bfloat16, float32 weights and losses) against float32 from the same state
    on the same batches: losses within 5% at every step of 5, every parameter within 3e-3 after them."""
    from sb3_frpo.common.utils import native_bf16

    if not native_bf16(th.device("cpu")):
        pytest.skip("this CPU has no native bfloat16 (precision='bf16' falls back to float32 here)")
    kwargs = dict(
        learning_starts=200,
        batch_size=64,
        buffer_size=1000,
        policy_kwargs=dict(net_arch=[64, 64]),
        seed=0,
        policy_actions=policy_actions,
    )
    fp32 = FRPO("MlpPolicy", "Pendulum-v1", **kwargs)
    fp32.learn(300)
    bf16 = copy.deepcopy(fp32)
    bf16.precision = "bf16"
    bf16._autocast_dtype = th.bfloat16
    keys = ("value_loss", "critic_loss", "actor_loss") if policy_actions == "replay" else ("critic_loss", "actor_loss")
    for step in range(5):
        rng = (np.random.get_state(), th.get_rng_state())
        loss32, loss16 = step_losses(fp32, 64, rng), step_losses(bf16, 64, rng)
        for key in keys:
            assert loss16[key] == pytest.approx(loss32[key], rel=BF16_LOSS_RTOL, abs=1e-3), (step, key)
    for p32, p16 in zip(fp32.policy.parameters(), bf16.policy.parameters(), strict=False):
        assert th.allclose(p32, p16, atol=BF16_PARAM_ATOL)
    assert not th.equal(flat(fp32.actor.parameters()), flat(bf16.actor.parameters()))  # bf16 did run


class PlainPerStateReference:
    """
    The per-state step (FRPO's default, (P1)-(P4) of docs/objective.md) written out with separate networks and
    optimizers, in the order of SAC's train(): the critics' target from one action of π at s' (P4), the critics'
    loss (Eq. 34), N actions of π_k per state with their advantages within the state (P1), the weights with λ(s)
    solved per state (P2), the actor's weighted log-likelihood on them (P3, Eq. 27), the updates, the Polyak average.
    """

    def __init__(self, model: FRPO):
        step = model.policy_step
        self.model, self.n = model, step.n_samples
        self.actor = copy.deepcopy(model.actor)
        self.q = unfuse(model.critic)
        self.q_target = unfuse(model.critic_target)
        lr = model.lr_schedule(1.0)
        self.opt_actor = th.optim.Adam(self.actor.parameters(), lr=lr)
        self.opt_q = th.optim.Adam([p for net in self.q for p in net.parameters()], lr=lr)
        self.var, self.count = step.adv_running_var.clone(), step.adv_update_count.clone()
        self.temperature = th.exp(step.log_temperature.clone())

    def min_q(self, nets, obs, actions):
        """``min_i Q̂_i(s, a)`` over the critics, for actions of shape (B, d) or (B, N, d) (clipped as the env sees)."""
        if actions.dim() == 3:
            b, n = actions.shape[:2]
            x = th.cat([obs.repeat_interleave(n, dim=0), actions.clamp(-1.0, 1.0).reshape(b * n, -1)], dim=1)
            return th.cat([net(x) for net in nets], dim=1).min(dim=1).values.reshape(b, n)
        x = th.cat([obs, actions], dim=1)
        return th.cat([net(x) for net in nets], dim=1).min(dim=1, keepdim=True).values

    def step(self, data):
        m = self.model
        with th.no_grad():  # (P4): one action of π_θ at s'
            target = q_target(
                data.rewards,
                data.dones,
                self.min_q(self.q_target, data.next_observations, self.actor(data.next_observations)),
                m.gamma,
            )
        x = th.cat([data.observations, data.actions], dim=1)
        c_loss = critic_loss(th.cat([net(x) for net in self.q], dim=1), target)  # Eq. (34)

        mean, log_std = self.actor.mean_log_std(data.observations)
        with th.no_grad():
            sampled = self.actor.sample(mean.detach(), log_std.detach(), self.n)  # a_i ~ π_k(·|s)
        log_prob = gaussian_log_prob(mean.unsqueeze(1), log_std, sampled).squeeze(-1)
        with th.no_grad():
            advantages = candidate_advantages(self.min_q(self.q_target, data.observations, sampled), None)  # (P1)
            scaled, self.var, self.count = scale_advantages(advantages, m.advantage_normalization, self.var, self.count)
            weights = per_state_weights(scaled, m.divergence, self.temperature, m.clip_margin, max_weight=m.max_weight)
        a_loss = per_state_actor_loss(log_prob, weights.weights, None)  # (P2), (P3)

        self.opt_q.zero_grad()
        c_loss.backward()
        self.opt_q.step()
        self.opt_actor.zero_grad()
        a_loss.backward()
        self.opt_actor.step()
        polyak_update(
            [p for net in self.q for p in net.parameters()], [p for net in self.q_target for p in net.parameters()], m.tau
        )
        return c_loss.detach(), a_loss.detach()


@pytest.mark.parametrize("divergence", ["pearson", "kl", "neyman"])
def test_per_state_step_equals_plain_reference(divergence):
    model = trained_model("per_state", divergence)
    model.policy.optimizer.state.clear()  # both sides start with fresh Adam moments
    ref = PlainPerStateReference(model)
    for step in range(5):
        state = np.random.get_state()
        data = model.replay_buffer.sample(64)
        np.random.set_state(state)  # train() samples the same batch
        torch_state = th.get_rng_state()
        model._train_stats.reset()
        model.train(1, 64)
        stats = model._train_stats.read()
        th.set_rng_state(torch_state)  # the reference draws the same actions
        c_loss, a_loss = ref.step(data)
        assert np.isclose(stats["critic_loss"], float(c_loss), rtol=1e-5, atol=1e-6), (step, stats, c_loss)
        assert np.isclose(stats["actor_loss"], float(a_loss), rtol=1e-5, atol=1e-6), (step, stats, a_loss)
    assert th.allclose(flat(model.actor.parameters()), flat(ref.actor.parameters()), atol=1e-5)
    for fused, plain in ((model.critic, ref.q), (model.critic_target, ref.q_target)):
        for i, net in enumerate(unfuse(fused)):
            assert th.allclose(flat(net.parameters()), flat(plain[i].parameters()), atol=1e-5)
