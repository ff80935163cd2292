"""AWR's advantage: TD(λ) returns and z-scored advantages, against values computed by hand."""

from __future__ import annotations

import pytest
import torch as th

from sb3_frpo.common.objectives import td_lambda_returns, z_scored_advantages


def column(*values: float) -> th.Tensor:
    return th.tensor(values, dtype=th.float64).unsqueeze(1)


def test_td_lambda_returns_by_hand_truncated_and_failed():
    rewards, continues = column(1, 2, 3), column(1, 1, 0)
    # γ = 0.5, λ = 0.5, V(s1) = 10, V(s2) = 20, V(s3) = 30 (a time limit: bootstrapped)
    # R2 = 3 + .5·30 = 18; R1 = 2 + .5·(20·.5 + .5·18) = 11.5; R0 = 1 + .5·(10·.5 + .5·11.5) = 6.375
    truncated = td_lambda_returns(rewards, column(10, 20, 30), continues, 0.5, 0.5)
    assert truncated.flatten().tolist() == pytest.approx([6.375, 11.5, 18.0])
    # the same path ending in a failure: V(s3) = 0. R2 = 3; R1 = 2 + .5·(10 + 1.5) = 7.75; R0 = 1 + .5·(5 + 3.875)
    failed = td_lambda_returns(rewards, column(10, 20, 0), continues, 0.5, 0.5)
    assert failed.flatten().tolist() == pytest.approx([5.4375, 7.75, 3.0])


def test_td_lambda_returns_reset_at_episode_ends_and_run_per_column():
    # column 0: an episode of one step that failed, then an open one of two steps; column 1: one open episode
    rewards = th.tensor([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]], dtype=th.float64)
    next_values = th.tensor([[0.0, 4.0], [5.0, 4.0], [6.0, 4.0]], dtype=th.float64)
    continues = th.tensor([[0.0, 1.0], [1.0, 1.0], [0.0, 0.0]], dtype=th.float64)
    returns = td_lambda_returns(rewards, next_values, continues, 0.9, 1.0)  # λ = 1: Monte-Carlo, bootstrapped
    assert returns[:, 0].tolist() == pytest.approx([1.0, 2 + 0.9 * (3 + 0.9 * 6), 3 + 0.9 * 6])
    assert returns[:, 1].tolist() == pytest.approx([1 + 0.9 * (1 + 0.9 * (1 + 0.9 * 4)), 1 + 0.9 * (1 + 0.9 * 4), 4.6])
    one_step = td_lambda_returns(rewards, next_values, continues, 0.9, 0.0)  # λ = 0: r + γV(s')
    assert th.allclose(one_step, rewards + 0.9 * next_values)


def test_z_scored_advantages_by_hand():
    returns, values = th.tensor([3.0, 1.0, 2.0, 6.0]), th.tensor([1.0, 1.0, 1.0, 1.0])
    adv = th.tensor([2.0, 0.0, 1.0, 5.0])  # mean 2, population std sqrt((0 + 4 + 1 + 9) / 4) = sqrt(3.5)
    expected = (adv - 2.0) / (3.5**0.5 + 1e-5)
    assert th.allclose(z_scored_advantages(returns, values), expected)
    assert float(z_scored_advantages(returns, values).mean()) == pytest.approx(0.0, abs=1e-7)


def test_the_buffer_s_td_lambda_returns_follow_its_episodes():
    """compute_td_lambda over a buffer holding a failed episode and an open one: the returns of the pure function."""
    import gymnasium as gym
    import numpy as np

    from sb3_frpo.common.buffers import MonteCarloReplayBuffer

    obs_space = gym.spaces.Box(-10.0, 10.0, (1,), dtype=np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
    buffer = MonteCarloReplayBuffer(8, obs_space, act_space, device="cpu", gamma=0.5)
    # episode 1: s=1 -> s=2 -> fails at s=3 (terminal); episode 2: s=4 -> s=5, still open
    steps = [(1.0, 2.0, 1.0, True, False), (2.0, 3.0, 2.0, True, True), (4.0, 5.0, 3.0, False, False)]
    for s, s_next, r, _, done in steps:
        info = {"TimeLimit.truncated": False}
        buffer.add(np.array([[s]]), np.array([[s_next]]), np.zeros((1, 1)), np.array([r]), np.array([done]), [info])
    buffer.compute_td_lambda(lambda obs: obs[:, 0] * 10.0, td_lambda=0.5)  # V(s) = 10 s
    # episode 1: R1 = 2 (terminal: V(s') = 0); R0 = 1 + .5·(20·.5 + .5·2) = 6.5. Episode 2 cut at its newest row:
    # R2 = 3 + .5·V(5) = 28
    returns = buffer.td_returns[:3, 0]
    assert returns.tolist() == pytest.approx([6.5, 2.0, 28.0])
    adv = returns - np.array([10.0, 20.0, 40.0])
    expected = (adv - adv.mean()) / (adv.std() + 1e-5)
    assert buffer.td_advantages[:3, 0] == pytest.approx(expected, rel=1e-5)
    data = buffer.sample(16)
    assert data.td_returns is not None and set(data.td_returns.flatten().tolist()) <= {6.5, 2.0, 28.0}


def test_frpo_trains_algorithm_1_on_awr_s_advantage():
    from sb3_frpo import FRPO, ReplayStep

    model = FRPO(
        "MlpPolicy",
        "Pendulum-v1",
        policy_step=ReplayStep(advantage="td_lambda"),
        learning_starts=100,
        train_freq=200,
        gradient_steps=50,
        batch_size=32,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
    )
    model.learn(600)
    assert model._n_updates == 3 * 50  # trained after the rollouts ending at 200, 400 and 600 (past 100 learning starts)
    buffer = model.replay_buffer
    assert buffer.td_advantages is not None
    stored = buffer.td_advantages[: buffer.pos, 0]
    assert abs(float(stored.mean())) < 1e-5 and float(stored.std()) == pytest.approx(1.0, abs=1e-3)  # z-scored
    data = buffer.sample(32)
    targets = model.policy_step.targets(model, data)
    assert th.equal(targets.value_targets, data.td_returns) and th.equal(targets.advantages, data.td_advantages)
    # the evaluations' diagnostics read the weights of AWR's advantages, not Eq. (32)'s
    from benchmarks.runner import frpo_diagnostics

    th.manual_seed(0)
    read = frpo_diagnostics(model, n=256)
    data = buffer.sample(256)
    eq32 = model.policy_step.diagnostics(model, data.observations, data.actions)
    awr = model.policy_step.diagnostics(model, data.observations, data.actions, advantages=data.td_advantages)
    assert set(read) >= {"weight_mean", "clip_ratio"} and awr["weight_mean"] != eq32["weight_mean"]
    with pytest.raises(ValueError, match="unknown advantage 'gae'"):
        ReplayStep(advantage="gae")


def test_awr_s_advantages_are_not_scaled_twice():
    """AWR's advantages come z-scored over the buffer: advantage_normalization (Eq. 32's scaling) leaves them alone."""
    from sb3_frpo import FRPO, ReplayStep

    model = FRPO("MlpPolicy", "Pendulum-v1", policy_step=ReplayStep(advantage="td_lambda"), seed=0)
    assert model.advantage_normalization == "running_std"
    given = th.tensor([[2.0], [-1.0], [0.5]])
    state = model._get_step_state()
    q, v = th.zeros(3, 2), th.zeros(3, 1)
    advantages, _, new_state = model.policy_step.weights(model, q, v, state, given=given)
    assert th.equal(advantages, given) and th.equal(new_state["adv_running_var"], state["adv_running_var"])
    _, _, moved = model.policy_step.weights(model, q + 1.0, v, state)  # Eq. (32)'s path still scales
    assert not th.equal(moved["adv_update_count"], state["adv_update_count"])


@pytest.mark.parametrize("streams", [1, 3])
def test_td_lambda_returns_on_the_host_equal_the_tensor_recursion_bit_for_bit(streams):
    """The host loop does the tensor recursion's float64 operations in the same order: the same values, exactly."""
    from sb3_frpo.common.objectives import _td_lambda_returns_by_row

    g = th.Generator().manual_seed(streams)
    rewards, values = (
        th.randn(500, streams, dtype=th.float64, generator=g),
        th.randn(500, streams, dtype=th.float64, generator=g),
    )
    continues = (th.rand(500, streams, generator=g) > 0.05).double()
    continues[-1] = 0.0
    ours = td_lambda_returns(rewards, values, continues, 0.99, 0.95)
    assert ours.dtype == th.float64 and th.equal(ours, _td_lambda_returns_by_row(rewards, values, continues, 0.99, 0.95))
