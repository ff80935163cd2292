"""Monte-Carlo returns of the replay buffer on hand-made episodes (Eq. 33)."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from sb3_frpo.common.buffers import DictMonteCarloReplayBuffer, MonteCarloReplayBuffer, discounted_reward_sums

OBS = spaces.Box(-10, 10, (1,), np.float32)
ACT = spaces.Box(-1, 1, (1,), np.float32)
GAMMA = 0.5


def make(n_envs=1, size=100, **kwargs):
    return MonteCarloReplayBuffer(size, OBS, ACT, device="cpu", n_envs=n_envs, gamma=GAMMA, **kwargs)


def add(buf, t, rewards, dones, truncs):
    n = buf.n_envs
    obs = np.full((n, 1), t, dtype=np.float32)
    next_obs = obs + 100  # next_obs identifies the step: t + 100
    infos = [{"TimeLimit.truncated": bool(tr)} for tr in truncs]
    buf.add(obs, next_obs, np.zeros((n, 1)), np.asarray(rewards, np.float32), np.asarray(dones), infos)


def columns(buf, inds, env=0):
    """Per-row (return, bootstrap discount, bootstrap position or -1, known) of transitions ``inds`` of one env."""
    inds = np.asarray(inds)
    ret, mask, rows, disc, boot = buf._return_columns(inds, np.full(len(inds), env), None)
    full_disc = np.zeros(len(inds))
    full_disc[rows] = disc.ravel()
    full_boot = np.full(len(inds), -1)
    full_boot[rows] = boot
    return ret.ravel(), full_disc, full_boot, mask.ravel()


def test_discounted_reward_sums():
    g, d = discounted_reward_sums(np.array([1.0, 2.0, 4.0]), 0.5)
    assert np.allclose(g, [1 + 0.5 * 2 + 0.25 * 4, 2 + 0.5 * 4, 4])
    assert np.allclose(d, [0.125, 0.25, 0.5])


def test_termination_does_not_bootstrap():
    buf = make()
    for t, (r, done) in enumerate([(1, 0), (2, 0), (4, 1)]):
        add(buf, t, [r], [done], [False])
    ret, disc, _, mask = columns(buf, [0, 1, 2])
    assert np.allclose(ret, [3.0, 4.0, 4.0])
    assert np.allclose(disc, 0.0)
    assert np.all(mask == 1)


def test_truncation_bootstraps_from_the_state_it_stopped_in():
    buf = make()
    for t, (r, done, trunc) in enumerate([(1, 0, 0), (2, 0, 0), (4, 1, 1)]):
        add(buf, t, [r], [done], [trunc])
    ret, disc, boot, _mask = columns(buf, [0, 1, 2])
    assert np.allclose(ret, [3.0, 4.0, 4.0])
    assert np.allclose(disc, [0.125, 0.25, 0.5])  # γ^(T-t+1)
    assert np.all(boot == 2)  # the episode's last transition, whose next_obs is s_{T+1}
    samples = buf._get_samples(np.array([0, 1, 2]))
    assert samples.bootstrap_rows.tolist() == [0, 1, 2]
    assert th.allclose(samples.bootstrap_observations, th.full((3, 1), 102.0))
    # the sampled done of a truncation is 0 (as in SB3), so Eq. (34) bootstraps too
    assert th.all(samples.dones == 0)


def test_open_episode_is_masked_until_it_ends():
    buf = make()
    add(buf, 0, [1], [1], [False])  # one finished episode
    add(buf, 1, [2], [0], [False])  # an open one
    add(buf, 2, [3], [0], [False])
    ret, _, _, mask = columns(buf, [0, 1, 2])
    assert mask.tolist() == [1, 0, 0]
    samples = buf._get_samples(np.array([1, 2]))
    assert th.all(samples.returns_mask == 0)
    add(buf, 3, [4], [1], [False])
    ret, _, _, mask = columns(buf, [1, 2, 3])
    assert mask.tolist() == [1, 1, 1]
    assert np.allclose(ret, [2 + 0.5 * 3 + 0.25 * 4, 3 + 0.5 * 4, 4])


def test_two_envs_interleaved():
    buf = make(n_envs=2)
    # env 0: rewards 1, 1, 1 terminating at t=2; env 1: rewards 10 ending (truncated) at t=1, then 20 (open)
    add(buf, 0, [1, 10], [0, 0], [False, False])
    add(buf, 1, [1, 10], [0, 1], [False, True])
    add(buf, 2, [1, 20], [1, 0], [False, False])
    ret0, disc0, _, mask0 = columns(buf, [0, 1, 2], env=0)
    assert np.allclose(ret0, [1.75, 1.5, 1.0]) and np.allclose(disc0, 0) and np.all(mask0 == 1)
    ret1, disc1, boot1, mask1 = columns(buf, [0, 1, 2], env=1)
    assert mask1.tolist() == [1, 1, 0]
    assert np.allclose(ret1[:2], [15.0, 10.0]) and np.allclose(disc1[:2], [0.25, 0.5])
    assert boot1.tolist() == [1, 1, -1]


def test_circular_overwrite_and_long_episode():
    buf = make(size=4)
    # an episode of 6 steps in a buffer of 4: the first two steps are gone, the last four get their returns
    for t in range(6):
        add(buf, t, [1.0], [t == 5], [False])
    ret, _, _, mask = columns(buf, [0, 1, 2, 3])
    # positions hold steps 4, 5, 2, 3 -> returns over the remaining steps (2..5): 1.875, 1.75, 1.5, 1
    assert np.all(mask == 1)
    by_step = {4: ret[0], 5: ret[1], 2: ret[2], 3: ret[3]}
    assert np.allclose([by_step[s] for s in (2, 3, 4, 5)], [1.875, 1.75, 1.5, 1.0])
    # overwriting a finished transition with a new (open) one clears its return
    add(buf, 6, [1.0], [False], [False])
    _, _, _, mask = columns(buf, [2])
    assert mask.tolist() == [0]


def test_truncate_open_episodes():
    buf = make()
    add(buf, 0, [1.0], [0], [False])
    add(buf, 1, [2.0], [0], [False])
    buf.truncate_open_episodes()
    ret, disc, boot, mask = columns(buf, [0, 1])
    assert np.all(mask == 1) and np.allclose(ret, [2.0, 2.0]) and np.allclose(disc, [0.25, 0.5])
    assert boot.tolist() == [1, 1]


def test_timeouts_as_terminations_when_asked():
    buf = make(handle_timeout_termination=False)
    add(buf, 0, [1.0], [1], [True])
    _, disc, _, _ = columns(buf, [0])
    assert np.allclose(disc, 0.0)


@pytest.mark.parametrize("optimize", [False, True])
def test_both_layouts_give_the_same_samples(optimize):
    """SB3's memory-saving layout (each observation once, terminal observations aside) samples what the plain one does."""
    plain, compact = make(size=14, n_envs=2), make(size=14, n_envs=2, optimize_memory_usage=optimize)  # 7 slots per env
    rng = np.random.default_rng(0)
    current = np.zeros((2, 1), np.float32)
    for t in range(19):  # wraps around the 7 slots twice; a real env's observations follow each other
        rewards = rng.normal(size=2).astype(np.float32)
        dones = np.array([t % 5 == 4, t % 3 == 2])
        truncs = [t % 10 == 9, t % 3 == 2 and t % 2 == 0]
        next_obs = current + 1
        infos = [{"TimeLimit.truncated": bool(tr)} for tr in truncs]
        for buf in (plain, compact):
            buf.add(current.copy(), next_obs.copy(), np.zeros((2, 1)), rewards, dones, infos)
        current = np.where(dones[:, None], -100.0 - t, next_obs).astype(np.float32)  # reset after an episode end
    # slot `pos` of the memory-saving layout holds no complete transition (as in SB3)
    inds = np.array([i for i in range(7) if not (optimize and i == compact.pos)])
    for _env_idx in (0, 1):
        np.random.seed(1)
        a = plain._get_samples(inds)
        np.random.seed(1)
        b = compact._get_samples(inds)
        for field in a._fields:
            va, vb = getattr(a, field), getattr(b, field)
            if va is not None:
                assert th.allclose(va.float(), vb.float()), field


def test_memory_saving_layout_costs_one_return_column_more_than_sb3s():
    from stable_baselines3.common.buffers import ReplayBuffer

    obs = spaces.Box(-1, 1, (348,), np.float32)
    act = spaces.Box(-1, 1, (17,), np.float32)
    ours = MonteCarloReplayBuffer(1000, obs, act, device="cpu", optimize_memory_usage=True)
    sb3 = ReplayBuffer(1000, obs, act, device="cpu", optimize_memory_usage=True, handle_timeout_termination=False)

    def nbytes(buf, names):
        return sum(getattr(buf, n).nbytes for n in names if getattr(buf, n, None) is not None)

    common = ["observations", "actions", "rewards", "dones", "timeouts"]
    extra = ["mc_returns", "episode_ends", "episode_truncated"]
    assert nbytes(ours, common + extra) <= nbytes(sb3, common) + 1000 * 4


def test_dict_buffer_returns():
    obs_space = spaces.Dict({"a": OBS, "b": spaces.Box(0, 1, (2,), np.float32)})
    buf = DictMonteCarloReplayBuffer(10, obs_space, ACT, device="cpu", gamma=GAMMA)
    for t, (r, done, trunc) in enumerate([(1, 0, 0), (2, 1, 1)]):
        obs = {"a": np.full((1, 1), t, np.float32), "b": np.zeros((1, 2), np.float32)}
        nxt = {"a": np.full((1, 1), t + 100, np.float32), "b": np.ones((1, 2), np.float32)}
        buf.add(obs, nxt, np.zeros((1, 1)), np.array([r], np.float32), np.array([done]), [{"TimeLimit.truncated": trunc}])
    s = buf._get_samples(np.array([0, 1]))
    assert th.allclose(s.returns, th.tensor([[2.0], [2.0]]))
    assert s.bootstrap_rows.tolist() == [0, 1]
    assert th.allclose(s.bootstrap_discounts, th.tensor([[0.25], [0.5]]))
    assert th.allclose(s.bootstrap_observations["a"], th.full((2, 1), 101.0))
