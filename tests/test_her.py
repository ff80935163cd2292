"""
Goal-conditioned tasks with SB3's HerReplayBuffer: in the paper's mode every sampled transition's Monte-Carlo return is
the one of the goal it is trained on (recomputed with compute_reward after relabelling), checked by hand; in the
per-state step SB3's buffer works as it is.
"""

import numpy as np
import pytest
import torch as th
from stable_baselines3 import HerReplayBuffer
from stable_baselines3.common.envs import BitFlippingEnv

from sb3_frpo import FRPO
from sb3_frpo.common.buffers import HerMonteCarloReplayBuffer

GAMMA = 0.9


def her_model(policy_actions="replay", **kwargs):
    env = BitFlippingEnv(n_bits=4, continuous=True, max_steps=6)
    return FRPO(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        gamma=GAMMA,
        policy_actions=policy_actions,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        seed=0,
        policy_kwargs=dict(net_arch=[32]),
        **kwargs,
    )


def test_relabelled_returns_match_a_hand_computation():
    model = her_model(learning_starts=10_000)  # collect only
    model.learn(400)
    buffer = model.replay_buffer
    assert isinstance(buffer, HerMonteCarloReplayBuffer) and buffer.gamma == GAMMA
    env = model.get_env().envs[0].unwrapped

    np.random.seed(123)
    data = buffer.sample(64)
    np.random.seed(123)  # the same draws, repeated by hand
    inds, envs = np.unravel_index(
        np.random.choice(np.flatnonzero(buffer.ep_length > 0), size=64, replace=True), buffer.ep_length.shape
    )
    n_virtual = int(buffer.her_ratio * 64)
    assert 0 < n_virtual < 64
    goals = buffer.observations["desired_goal"][inds, envs].copy()
    goals[:n_virtual] = buffer._sample_goals(inds[:n_virtual], envs[:n_virtual])

    bootstrap_rows = []
    for i, (t, e) in enumerate(zip(inds, envs, strict=False)):
        start, length = buffer.ep_start[t, e], buffer.ep_length[t, e]
        steps = [(start + k) % buffer.buffer_size for k in range((t - start) % buffer.buffer_size, length)]
        rewards = [
            float(np.asarray(env.compute_reward(buffer.next_observations["achieved_goal"][p, e], goals[i], {})).reshape(-1)[0])
            if i < n_virtual
            else float(buffer.rewards[p, e])
            for p in steps
        ]
        expected = sum(GAMMA**k * r for k, r in enumerate(rewards))
        assert float(data.returns[i]) == pytest.approx(expected, abs=1e-5), i
        assert float(data.rewards[i]) == pytest.approx(rewards[0])
        assert np.array_equal(data.observations["desired_goal"][i].numpy(), goals[i])
        assert np.array_equal(data.next_observations["desired_goal"][i].numpy(), goals[i])
        if buffer.timeouts[steps[-1], e]:  # a time-limit end bootstraps from s_{T+1}, with the sample's goal
            bootstrap_rows.append(i)
            k = len(bootstrap_rows) - 1
            assert float(data.bootstrap_discounts[k]) == pytest.approx(GAMMA ** len(steps))
            assert np.array_equal(data.bootstrap_observations["desired_goal"][k].numpy(), goals[i])
            assert np.array_equal(
                data.bootstrap_observations["observation"][k].numpy(), buffer.next_observations["observation"][steps[-1], e]
            )
    assert data.bootstrap_rows.tolist() == bootstrap_rows and len(bootstrap_rows) > 0
    assert th.all(data.returns_mask == 1)


@pytest.mark.parametrize("policy_actions", ["replay", "policy"])
def test_frpo_trains_with_her(policy_actions):
    model = her_model(policy_actions, learning_starts=50, batch_size=32)
    expected = HerMonteCarloReplayBuffer if policy_actions == "replay" else HerReplayBuffer
    assert type(model.replay_buffer) is expected
    model.learn(200)
    assert model._n_updates == 200 - 50
    action, _ = model.predict(model.get_env().reset())
    assert action.shape == (1, 4)


def test_a_buffer_without_returns_is_refused_in_the_paper_mode():
    from stable_baselines3.common.buffers import DictReplayBuffer

    with pytest.raises(TypeError, match="gives Monte-Carlo returns"):
        FRPO(
            "MultiInputPolicy",
            BitFlippingEnv(n_bits=4, continuous=True),
            policy_actions="replay",
            replay_buffer_class=DictReplayBuffer,
        )
    FRPO(
        "MultiInputPolicy",
        BitFlippingEnv(n_bits=4, continuous=True),
        replay_buffer_class=DictReplayBuffer,
        policy_actions="policy",
    )
