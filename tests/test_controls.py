"""The replay step's controls of its weights (ReplayStep(weighting=...)) and the step chosen by name (policy_step=...)."""

import pytest
import torch as th

from sb3_frpo import FRPO, awr_recipe
from sb3_frpo.common.policy_steps import PerStateStep, ReplayStep

SMALL = {"train_freq": 256, "critic_gradient_steps": 3, "actor_gradient_steps": 5}


def _model(weighting: str) -> FRPO:
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0, **{**awr_recipe("Hopper-v5", weighting=weighting), **SMALL})
    model.learn(600)
    return model


def _batch(model: FRPO, n: int = 64) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """Each observation twice, with two different actions: what depends on the state alone is equal in a pair."""
    data = model.replay_buffer.sample(n)
    obs = data.observations.repeat_interleave(2, dim=0)
    actions = th.cat([data.actions, -data.actions.flip(0)], dim=1).reshape(2 * n, -1)
    with th.no_grad():
        return obs, actions, model.critic_target.q_values(obs, actions), model.value_net(obs)


def _weights(model: FRPO, obs, actions, q, values, seed: int = 0) -> th.Tensor:
    step = model.policy_step
    th.manual_seed(seed)  # the baseline's actions of the policy
    baseline = step.baseline_for(model, obs, values)
    _, weights, _ = step.weights(model, q, values, step.get_state(model), update=False, baseline=baseline)
    return weights.weights


def test_uniform_weights_are_one_and_keep_lambda():
    model = _model("uniform")
    _, _, q, values = _batch(model)
    state = model.policy_step.get_state(model)
    _, weights, new_state = model.policy_step.weights(model, q, values, state)
    assert th.equal(weights.weights, th.ones_like(weights.weights)) and float(weights.clip_ratio) == 0.0
    assert th.equal(new_state["lambda"], state["lambda"])


def test_state_weights_depend_on_the_state_alone():
    model = _model("state")
    obs, _, q, values = _batch(model)
    step, state = model.policy_step, model.policy_step.get_state(model)
    unique = slice(None, None, 2)  # b(s) estimated once per state, so that the pair shares one estimate
    baseline = step.state_baseline(model, obs[unique], values[unique]).repeat_interleave(2, dim=0)
    _, weights, _ = step.weights(model, q, values, state, update=False, baseline=baseline)
    pairs = weights.weights.reshape(-1, 2)
    assert th.equal(pairs[:, 0], pairs[:, 1])  # the two actions at each state weigh the same
    _, plain, _ = ReplayStep().weights(model, q, values, state, update=False)
    assert not th.equal(plain.weights.reshape(-1, 2)[:, 0], plain.weights.reshape(-1, 2)[:, 1])


def test_within_state_weights_do_not_read_v():
    """A − b(s) = min Q̂(s, a) − E_π[min Q̂(s, ·)]: V cancels, so shifting V changes no weight (it does Eq. 32's)."""
    model = _model("within_state")
    obs, actions, q, values = _batch(model)
    within = _weights(model, obs, actions, q, values)
    assert th.allclose(within, _weights(model, obs, actions, q, values + 3.0), atol=1e-4)  # V ≈ -600: float32's rounding
    plain = _model("advantage")
    assert not th.allclose(_weights(plain, obs, actions, q, values), _weights(plain, obs, actions, q, values + 3.0))


def test_shuffled_weights_are_the_advantage_s_permuted():
    shuffled = _model("shuffled")
    _, _, q, values = _batch(shuffled)
    state = shuffled.policy_step.get_state(shuffled)
    th.manual_seed(1)
    _, permuted, _ = shuffled.policy_step.weights(shuffled, q, values, state, update=False)
    _, original, _ = ReplayStep().weights(shuffled, q, values, state, update=False)
    assert th.equal(permuted.weights.flatten().sort().values, original.weights.flatten().sort().values)
    assert not th.equal(permuted.weights, original.weights)


def test_the_controls_are_refused_where_they_do_not_apply():
    with pytest.raises(ValueError, match=r"needs advantage='q'"):
        ReplayStep(advantage="td_lambda", weighting="state")
    with pytest.raises(ValueError, match=r"unknown weighting 'random'.*'uniform'"):
        ReplayStep(weighting="random")
    with pytest.raises(ValueError, match="needs Box actions"):
        FRPO("MlpPolicy", "CartPole-v1", policy_step="replay", policy_step_kwargs={"weighting": "state"})


def test_a_step_is_chosen_by_name_with_its_kwargs():
    model = FRPO("MlpPolicy", "Pendulum-v1", policy_step="per_state", policy_step_kwargs={"n_samples": 4}, learning_starts=50)
    assert isinstance(model.policy_step, PerStateStep) and model.policy_step.n_samples == 4
    model.learn(100)
    assert isinstance(FRPO("MlpPolicy", "Pendulum-v1", policy_step=ReplayStep).policy_step, ReplayStep)
    with pytest.raises(ValueError, match="unknown policy_step 'mpo'; choose one of \\['per_state', 'replay'\\]"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step="mpo")
    with pytest.raises(ValueError, match="policy_step_kwargs"):
        FRPO("MlpPolicy", "Pendulum-v1", policy_step=ReplayStep(), policy_step_kwargs={"advantage": "q"})
