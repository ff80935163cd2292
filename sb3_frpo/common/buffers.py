"""
Replay buffers that also keep the Monte-Carlo return of every transition, for the online value loss of Eq. (33).

The return ``G(s_t) = Σ_{k=t}^{T} γ^(k-t) r_k`` is computed per episode and per environment when the episode ends:

- a **termination** ends the sum: ``G(s_T) = r_T``;
- a **time-limit truncation** (``info["TimeLimit.truncated"]``) bootstraps from the state it stopped in:
  ``G(s_t) = Σ_{k=t}^{T} γ^(k-t) r_k + γ^(T-t+1)·V̂(s_{T+1})``. The reward sum is stored; the bootstrap is added
  at sampling time with the *current* value target network, from the episode's last ``next_observation``;
- transitions whose **episode has not ended yet** have no return: they are sampled as usual (for Eq. 34 and
  Eq. 27) with ``returns_mask = 0``, which removes them from Eq. (33) until their episode ends;
- when training restarts with a fresh environment reset (``learn`` after ``load``), the open episodes are closed as
  truncations at their last stored step (:meth:`truncate_open_episodes`), since a reset is one.

Each column of a ``VecEnv`` is its own sequence of episodes, so interleaved environments never mix.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer
from stable_baselines3.common.type_aliases import TensorDict
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.her.her_replay_buffer import HerReplayBuffer

from sb3_frpo.common.objectives import AWR_ADV_EPS, td_lambda_returns, z_scored_advantages

__all__ = [
    "BufferTensors",
    "DictMonteCarloReplayBuffer",
    "DictMonteCarloReplayBufferSamples",
    "HerMonteCarloReplayBuffer",
    "MonteCarloReplayBuffer",
    "MonteCarloReplayBufferSamples",
    "MonteCarloReturnsMixin",
    "buffer_tensors",
    "discounted_reward_sums",
]


class MonteCarloReplayBufferSamples(NamedTuple):
    observations: th.Tensor
    actions: th.Tensor
    next_observations: th.Tensor
    dones: th.Tensor
    rewards: th.Tensor
    #: discounted reward sum to the end of the episode, ``(B, 1)`` (0 where unknown)
    returns: th.Tensor
    #: the K rows of the batch whose episode was truncated (their return bootstraps), ``(K,)``
    bootstrap_rows: th.Tensor
    #: ``γ^(T-t+1)`` of those rows, ``(K, 1)``
    bootstrap_discounts: th.Tensor
    #: the observation ``s_{T+1}`` each of those rows bootstraps from, ``(K, *obs_shape)``
    bootstrap_observations: th.Tensor
    #: 1 where the return is known (episode ended), ``(B, 1)``
    returns_mask: th.Tensor
    discounts: th.Tensor | None = None
    #: AWR's TD(λ) return of each row and its z-scored advantage, ``(B, 1)`` each, where the buffer holds them
    #: (:meth:`MonteCarloReplayBuffer.compute_td_lambda`, ``ReplayStep(advantage="td_lambda")``); else None
    td_returns: th.Tensor | None = None
    td_advantages: th.Tensor | None = None


class DictMonteCarloReplayBufferSamples(NamedTuple):
    observations: TensorDict
    actions: th.Tensor
    next_observations: TensorDict
    dones: th.Tensor
    rewards: th.Tensor
    returns: th.Tensor
    bootstrap_rows: th.Tensor
    bootstrap_discounts: th.Tensor
    bootstrap_observations: TensorDict
    returns_mask: th.Tensor
    discounts: th.Tensor | None = None


def discounted_reward_sums(rewards: np.ndarray, gamma: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Reward sums of one episode, from its last step backwards.

    :param rewards: the episode's rewards in time order, shape ``(L,)``
    :param gamma: discount
    :return: ``(G, D)``, both ``(L,)`` in time order: ``G_t = Σ_{k=t}^{L-1} γ^(k-t) r_k`` and ``D_t = γ^(L-t)``,
        the discount of a bootstrap value at the end.
    """
    length = len(rewards)
    returns = np.empty(length, dtype=np.float64)
    discounts = np.empty(length, dtype=np.float64)
    g, d = 0.0, 1.0
    for t in range(length - 1, -1, -1):
        g = float(rewards[t]) + gamma * g
        d = gamma * d
        returns[t], discounts[t] = g, d
    return returns, discounts


#: Codes of ``dones`` in the memory-saving mode, at an episode's last step.
DONE_TERMINATED, DONE_TRUNCATED = 1.0, 2.0


def _reject_optimize_memory_usage(optimize_memory_usage: bool) -> None:
    if optimize_memory_usage:
        raise ValueError(
            "optimize_memory_usage=True is not supported by the Dict Monte-Carlo replay buffer (SB3's DictReplayBuffer "
            "has no memory-saving mode either); use optimize_memory_usage=False"
        )


class MonteCarloReturnsMixin:
    """
    The Monte-Carlo return bookkeeping shared by the flat and the Dict buffer (mixed into SB3's buffers, whose
    attributes it expects); ``isinstance(buffer, MonteCarloReturnsMixin)`` tells whether a buffer stores returns.
    """

    buffer_size: int
    n_envs: int
    pos: int
    full: bool
    rewards: np.ndarray
    handle_timeout_termination: bool
    optimize_memory_usage: bool
    observations: Any
    dones: np.ndarray
    timeouts: np.ndarray
    terminal_observations: dict[tuple[int, int], np.ndarray]

    def _init_returns(self, gamma: float, truncations_bootstrap: bool) -> None:
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
        self.gamma = float(gamma)
        #: time-limit truncations bootstrap (SB3's handle_timeout_termination); else they count as terminations
        self.truncations_bootstrap = truncations_bootstrap
        shape = (self.buffer_size, self.n_envs)
        self.mc_returns = np.zeros(shape, dtype=np.float32)
        # Position of the episode's last transition, -1 while the episode is still open.
        self.episode_ends = np.full(shape, -1, dtype=np.int32 if self.buffer_size < 2**31 else np.int64)
        # Whether each transition's episode ended by a time limit. The memory-saving mode keeps this in `dones`
        # instead (0 open, 1 terminated, 2 truncated, at the episode's last step), so it allocates nothing here.
        self.episode_truncated = None if self.optimize_memory_usage else np.zeros(shape, dtype=bool)
        # Steps stored so far of each environment's open episode (at most buffer_size are still in memory).
        self.open_lengths = np.zeros(self.n_envs, dtype=np.int64)

    def _record_step(self, written_pos: int, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        self.mc_returns[written_pos] = 0.0
        self.episode_ends[written_pos] = -1
        if self.episode_truncated is not None:
            self.episode_truncated[written_pos] = False
        self.open_lengths = np.minimum(self.open_lengths + 1, self.buffer_size)
        for env_idx in np.flatnonzero(done):
            truncated = self.truncations_bootstrap and bool(infos[env_idx].get("TimeLimit.truncated", False))
            self._close_episode(int(env_idx), written_pos, truncated)

    def _close_episode(self, env_idx: int, end: int, truncated: bool) -> None:
        length = int(self.open_lengths[env_idx])
        if length == 0:
            return
        positions = (end - np.arange(length - 1, -1, -1)) % self.buffer_size  # time order
        returns, _ = discounted_reward_sums(self.rewards[positions, env_idx], self.gamma)
        self.mc_returns[positions, env_idx] = returns
        self.episode_ends[positions, env_idx] = end
        if self.episode_truncated is not None:
            self.episode_truncated[positions, env_idx] = truncated
        else:
            self.dones[end, env_idx] = DONE_TRUNCATED if truncated else DONE_TERMINATED
        self.open_lengths[env_idx] = 0

    def truncate_open_episodes(self) -> None:
        """Close every open episode as a time-limit truncation at its last stored step (a reset is one)."""
        if not (self.full or self.pos > 0):
            return
        last = (self.pos - 1) % self.buffer_size
        for env_idx in range(self.n_envs):
            if self.open_lengths[env_idx] == 0:
                continue
            if self.optimize_memory_usage:
                # the slot after `last` is about to be overwritten by the reset observation: keep s_{T+1}
                self.terminal_observations[(last, env_idx)] = np.array(self.observations[self.pos, env_idx])
            else:
                self.timeouts[last, env_idx] = 1.0
                self.dones[last, env_idx] = 1.0
            self._close_episode(env_idx, last, truncated=True)

    def _return_columns(
        self, batch_inds: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        :return: ``(returns (B, 1), mask (B, 1), bootstrap rows (K,), their discounts (K, 1), their bootstrap positions
            (K,))``; only the K truncated rows need a value of ``s_{T+1}``, so only they are looked up.
        """
        ends = self.episode_ends[batch_inds, env_indices].astype(np.int64)
        known = ends >= 0
        if self.episode_truncated is not None:
            truncated = self.episode_truncated[batch_inds, env_indices]
        else:
            truncated = known & (self.dones[np.where(known, ends, 0), env_indices] == DONE_TRUNCATED)
        rows = np.flatnonzero(known & truncated)
        steps_to_end = (ends[rows] - batch_inds[rows]) % self.buffer_size + 1
        returns = self.mc_returns[batch_inds, env_indices]
        if env is not None and env.norm_reward:
            # VecNormalize scales rewards by 1/sqrt(var) at sampling time; the return is scaled alike (its per-reward
            # clipping is not applied to the sum).
            returns = returns / np.sqrt(env.ret_rms.var + env.epsilon)
        return (
            returns.astype(np.float32).reshape(-1, 1),
            known.astype(np.float32).reshape(-1, 1),
            rows,
            (self.gamma**steps_to_end).astype(np.float32).reshape(-1, 1),
            ends[rows],
        )


class MonteCarloReplayBuffer(MonteCarloReturnsMixin, ReplayBuffer):
    """
    SB3's :class:`~stable_baselines3.common.buffers.ReplayBuffer` plus the Monte-Carlo return of each transition
    (see the module docstring for terminations, truncations and open episodes).

    With ``optimize_memory_usage=True`` it stores each observation once (as SB3's memory-saving buffer does) and keeps
    the few terminal observations that the next episode's first observation overwrites in a side table, one per
    episode end, so time-limit truncations still bootstrap; ``dones`` then holds 0 (not an episode end),
    1 (terminated) or 2 (truncated) and no ``timeouts`` column is kept. Per transition this mode costs SB3's
    memory-saving buffer minus its ``timeouts`` column plus the return and the episode-end index.

    :param buffer_size: Max number of transitions
    :param observation_space: Observation space
    :param action_space: Action space
    :param device: PyTorch device
    :param n_envs: Number of parallel environments
    :param optimize_memory_usage: store each observation once (see above)
    :param handle_timeout_termination: treat time-limit truncations as non-terminal (bootstrap), as in SB3
    :param gamma: discount of the returns
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        gamma: float = 0.99,
    ):
        # SB3 refuses its memory-saving mode with timeout handling; this buffer handles timeouts itself in that mode.
        super().__init__(
            buffer_size,
            observation_space,
            action_space,
            device,
            n_envs,
            optimize_memory_usage,
            handle_timeout_termination and not optimize_memory_usage,
        )
        if optimize_memory_usage:
            self.timeouts = np.zeros((0, self.n_envs), dtype=np.float32)  # not kept in this mode
            self.terminal_observations: dict[tuple[int, int], np.ndarray] = {}
        self._init_returns(gamma, handle_timeout_termination)
        self.td_returns: np.ndarray | None = None
        self.td_advantages: np.ndarray | None = None

    def time_order(self) -> np.ndarray:
        """The stored positions, oldest first."""
        if self.full:
            return (self.pos + np.arange(self.buffer_size)) % self.buffer_size
        return np.arange(self.pos)

    def compute_td_lambda(
        self,
        values: Callable[[np.ndarray], np.ndarray],
        td_lambda: float,
        env: VecNormalize | None = None,
        eps: float = AWR_ADV_EPS,
    ) -> None:
        """
        AWR's value targets and advantages over every stored row, with the current V (xbpeng/awr,
        ``learning/awr_agent.py``: ``_update`` → ``_compute_batch_vals``, ``_compute_batch_new_vals``, ``_calc_adv``):
        the TD(λ) return ``R^λ(s_t)`` of each row (:func:`~sb3_frpo.common.objectives.td_lambda_returns`;
        ``V(s_{t+1}) = 0`` after a termination, the value of the last observation after a time limit, an open
        episode cut at the newest row as a truncation) and ``A = R^λ − V(s_t)`` z-scored over the buffer; kept for
        the samples of the iteration (``td_returns``, ``td_advantages`` of :meth:`sample`).

        :param values: ``V`` of a batch of (normalized) observations, ``(N, *obs_shape) -> (N,)``
        :param td_lambda: λ of the returns
        :param env: the VecNormalize whose statistics normalize the observations and rewards, if any
        :param eps: added to the advantages' std (AWR's ``ADV_EPS``)
        """
        order = self.time_order()
        t, n = len(order), self.n_envs
        envs = np.tile(np.arange(n), t)
        rows = np.repeat(order, n)
        obs = cast(np.ndarray, self._normalize_obs(self.observations[rows, envs], env))
        next_obs = cast(np.ndarray, self._normalize_obs(self.next_observations_at(rows, envs), env))
        v = np.asarray(values(obs), dtype=np.float64).reshape(t, n)
        next_v = np.asarray(values(next_obs), dtype=np.float64).reshape(t, n)
        next_v *= 1.0 - self.terminations_at(rows, envs).reshape(t, n)
        ends = self.episode_ends[order] == order[:, None]  # the row closes its episode
        continues = (~ends).astype(np.float64)
        continues[-1] = 0.0  # the newest row: its episode is cut there (a truncation)
        rewards = self._normalize_reward(self.rewards[order], env).astype(np.float64)
        to = th.as_tensor
        returns = td_lambda_returns(to(rewards), to(next_v), to(continues), self.gamma, td_lambda).numpy()
        advantages = z_scored_advantages(to(returns), to(v), eps).numpy()
        self.td_returns = np.zeros((self.buffer_size, n), dtype=np.float32)
        self.td_advantages = np.zeros((self.buffer_size, n), dtype=np.float32)
        self.td_returns[order] = returns
        self.td_advantages[order] = advantages

    def add(
        self,
        obs: np.ndarray,
        next_obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        written_pos = self.pos
        done = np.asarray(done)
        if not self.optimize_memory_usage:
            super().add(obs, next_obs, action, reward, done, infos)
        else:
            for env_idx in range(self.n_envs):  # the transition stored here before is gone
                self.terminal_observations.pop((written_pos, env_idx), None)
            # dones is rewritten to 1 or 2 when the episode is closed below
            super().add(obs, next_obs, action, reward, np.zeros_like(done, dtype=np.float32), infos)
            for done_env in np.flatnonzero(done):
                self.terminal_observations[(written_pos, int(done_env))] = np.array(next_obs[done_env])
        self._record_step(written_pos, done, infos)

    def next_observations_at(self, inds: np.ndarray, env_indices: np.ndarray) -> np.ndarray:
        """``s'`` of transitions ``inds`` (of envs ``env_indices``), unnormalized."""
        if not self.optimize_memory_usage:
            return self.next_observations[inds, env_indices]
        next_obs = self.observations[(inds + 1) % self.buffer_size, env_indices]
        for k in np.flatnonzero(self.episode_ends[inds, env_indices] == inds):
            key = (int(inds[k]), int(env_indices[k]))
            if key in self.terminal_observations:
                next_obs[k] = self.terminal_observations[key]
        return next_obs

    def terminations_at(self, inds: np.ndarray, env_indices: np.ndarray) -> np.ndarray:
        """1.0 where transition ``inds`` ended its episode in a terminal state (time-limit ends are not)."""
        if self.optimize_memory_usage:
            return (self.dones[inds, env_indices] == DONE_TERMINATED).astype(np.float32)
        return self.dones[inds, env_indices] * (1 - self.timeouts[inds, env_indices])

    def timeouts_at(self, inds: np.ndarray, env_indices: np.ndarray) -> np.ndarray:
        """1.0 where transition ``inds`` ended its episode by a time limit."""
        if self.optimize_memory_usage:
            return (self.dones[inds, env_indices] == DONE_TRUNCATED).astype(np.float32)
        return self.dones[inds, env_indices] * self.timeouts[inds, env_indices]

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> MonteCarloReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        return self.samples_at(batch_inds, env_indices, env)

    def samples_at(
        self, batch_inds: np.ndarray, env_indices: np.ndarray, env: VecNormalize | None = None
    ) -> MonteCarloReplayBufferSamples:
        """The transitions at rows ``batch_inds`` of envs ``env_indices`` (what :meth:`sample` draws), as tensors."""
        returns, mask, rows, discounts, bootstrap_inds = self._return_columns(batch_inds, env_indices, env)
        data = (
            self._normalize_obs(self.observations[batch_inds, env_indices, :], env),
            self.actions[batch_inds, env_indices, :],
            self._normalize_obs(self.next_observations_at(batch_inds, env_indices), env),
            # Only terminations are dones: time-limit truncations bootstrap (as in SB3)
            self.terminations_at(batch_inds, env_indices).reshape(-1, 1),
            self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env),
            returns,
            rows,
            discounts,
            self._normalize_obs(self.next_observations_at(bootstrap_inds, env_indices[rows]), env),
            mask,
        )
        samples = MonteCarloReplayBufferSamples(*(self.to_torch(x) for x in data))  # type: ignore[arg-type]  # arrays only
        if self.td_returns is None or self.td_advantages is None:
            return samples
        td = (self.td_returns[batch_inds, env_indices], self.td_advantages[batch_inds, env_indices])
        return samples._replace(
            td_returns=self.to_torch(td[0].reshape(-1, 1)), td_advantages=self.to_torch(td[1].reshape(-1, 1))
        )


class DictMonteCarloReplayBuffer(MonteCarloReturnsMixin, DictReplayBuffer):
    """
    SB3's :class:`~stable_baselines3.common.buffers.DictReplayBuffer` (Dict observations) plus the Monte-Carlo return
    of each transition; see :class:`MonteCarloReplayBuffer`.
    """

    def __init__(
        self,
        buffer_size: int,
        observation_space: spaces.Dict,
        action_space: spaces.Space,
        device: th.device | str = "auto",
        n_envs: int = 1,
        optimize_memory_usage: bool = False,
        handle_timeout_termination: bool = True,
        gamma: float = 0.99,
    ):
        _reject_optimize_memory_usage(optimize_memory_usage)
        super().__init__(buffer_size, observation_space, action_space, device, n_envs, False, handle_timeout_termination)
        self._init_returns(gamma, handle_timeout_termination)

    def add(  # type: ignore[override]
        self,
        obs: dict[str, np.ndarray],
        next_obs: dict[str, np.ndarray],
        action: np.ndarray,
        reward: np.ndarray,
        done: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        written_pos = self.pos
        super().add(obs, next_obs, action, reward, done, infos)
        self._record_step(written_pos, np.asarray(done), infos)

    def _get_samples(  # type: ignore[override]
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> DictMonteCarloReplayBufferSamples:
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        returns, mask, rows, discounts, bootstrap_inds = self._return_columns(batch_inds, env_indices, env)

        def obs_at(store: dict[str, np.ndarray], inds: np.ndarray, envs: np.ndarray = env_indices) -> TensorDict:
            normalized = self._normalize_obs({key: arr[inds, envs] for key, arr in store.items()}, env)
            assert isinstance(normalized, dict)
            return {key: self.to_torch(arr) for key, arr in normalized.items()}

        dones = self.dones[batch_inds, env_indices] * (1 - self.timeouts[batch_inds, env_indices])
        return DictMonteCarloReplayBufferSamples(
            observations=obs_at(self.observations, batch_inds),
            actions=self.to_torch(self.actions[batch_inds, env_indices]),
            next_observations=obs_at(self.next_observations, batch_inds),
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(self.rewards[batch_inds, env_indices].reshape(-1, 1), env)),
            returns=self.to_torch(returns),
            bootstrap_rows=self.to_torch(rows),
            bootstrap_discounts=self.to_torch(discounts),
            bootstrap_observations=obs_at(self.next_observations, bootstrap_inds, env_indices[rows]),
            returns_mask=self.to_torch(mask),
        )


class HerMonteCarloReplayBuffer(HerReplayBuffer):
    """
    SB3's :class:`~stable_baselines3.HerReplayBuffer` whose samples also carry the Monte-Carlo return of Eq. (33)
    *for the goal they are trained on*: a relabelled transition's return is recomputed over the rest of its stored
    episode with the env's ``compute_reward`` for the new goal (a real one's uses the stored rewards).

    For a batch whose sampled transitions lie ``m_i`` steps before their episode's end, one vectorized
    ``compute_reward`` call evaluates the ``Σ_i m_i ≤ B·T`` relabelled rewards (T the episode length: 256 × 50 =
    12 800 rows for FetchReach), so the cost grows with the episode length, not with the buffer. An episode that ended
    by a time limit bootstraps from ``V̂(s_{T+1})`` with ``s_{T+1}``'s desired goal set to the sample's goal. Only
    finished episodes are sampled (as SB3's HER does), so every return is known. FRPO selects this buffer when it is
    given ``replay_buffer_class=HerReplayBuffer`` with ``policy_step="replay"``.

    :param gamma: discount of the returns; the other arguments are HerReplayBuffer's
    """

    def __init__(self, *args: Any, gamma: float = 0.99, **kwargs: Any):
        super().__init__(*args, **kwargs)
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {gamma!r}")
        self.gamma = float(gamma)

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictMonteCarloReplayBufferSamples:  # type: ignore[override]
        is_valid = self.ep_length > 0
        if not np.any(is_valid):
            raise RuntimeError(
                "Unable to sample before the end of the first episode: choose learning_starts above the env's episode length"
            )
        flat = np.random.choice(np.flatnonzero(is_valid), size=batch_size, replace=True)
        batch_inds, env_inds = np.unravel_index(flat, is_valid.shape)
        obs = {key: arr[batch_inds, env_inds] for key, arr in self.observations.items()}
        next_obs = {key: arr[batch_inds, env_inds] for key, arr in self.next_observations.items()}
        goals = obs["desired_goal"].copy()
        # The first her_ratio of the batch is relabelled with goals of the same episode (SB3's strategies)
        n_virtual = int(self.her_ratio * batch_size)
        if n_virtual:
            goals[:n_virtual] = self._sample_goals(batch_inds[:n_virtual], env_inds[:n_virtual])
        obs["desired_goal"] = goals
        next_obs["desired_goal"] = goals
        relabelled = np.arange(batch_size) < n_virtual
        rewards, returns, rows, discounts, bootstrap = self._goal_returns(batch_inds, env_inds, goals, relabelled)

        def to_torch_obs(d: dict[str, np.ndarray]) -> TensorDict:
            normalized = self._normalize_obs(d, env)
            assert isinstance(normalized, dict)
            return {key: self.to_torch(arr) for key, arr in normalized.items()}

        if env is not None and env.norm_reward:  # as MonteCarloReplayBuffer: the return is scaled like the rewards
            returns = returns / np.sqrt(env.ret_rms.var + env.epsilon)
        dones = self.dones[batch_inds, env_inds] * (1 - self.timeouts[batch_inds, env_inds])
        return DictMonteCarloReplayBufferSamples(
            observations=to_torch_obs(obs),
            actions=self.to_torch(self.actions[batch_inds, env_inds]),
            next_observations=to_torch_obs(next_obs),
            dones=self.to_torch(dones.reshape(-1, 1)),
            rewards=self.to_torch(self._normalize_reward(rewards.reshape(-1, 1), env)),
            returns=self.to_torch(returns.astype(np.float32).reshape(-1, 1)),
            bootstrap_rows=self.to_torch(rows),
            bootstrap_discounts=self.to_torch(discounts.astype(np.float32).reshape(-1, 1)),
            bootstrap_observations=to_torch_obs(bootstrap),
            returns_mask=self.to_torch(np.ones((batch_size, 1), dtype=np.float32)),
        )

    def goal_returns(self, batch_inds: np.ndarray, env_inds: np.ndarray, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """
        The rewards and the Monte-Carlo returns (reward sums to the episode's end, before any bootstrap) of the
        stored transitions ``(batch_inds, env_inds)`` when their episode pursues ``goals``, every reward from
        ``compute_reward``.

        :return: ``(rewards (B,), returns (B,))``
        """
        rewards, returns, *_ = self._goal_returns(batch_inds, env_inds, goals, np.ones(len(batch_inds), dtype=bool))
        return rewards, returns

    def _goal_returns(
        self, batch_inds: np.ndarray, env_inds: np.ndarray, goals: np.ndarray, relabelled: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """
        :return: ``(rewards (B,), returns (B,), bootstrap rows (K,), their γ^(T-t+1) (K,), their s_{T+1} (K rows))``
        """
        batch = len(batch_inds)
        ep_start = self.ep_start[batch_inds, env_inds]
        ep_length = self.ep_length[batch_inds, env_inds]
        steps_left = ep_length - (batch_inds - ep_start) % self.buffer_size  # m_i ≥ 1, this step included
        row = np.repeat(np.arange(batch), steps_left)  # one entry per (sample, remaining step)
        offset = np.arange(len(row)) - np.repeat(np.cumsum(steps_left) - steps_left, steps_left)
        pos = (batch_inds[row] + offset) % self.buffer_size
        env_of = env_inds[row]
        step_rewards = self.rewards[pos, env_of].astype(np.float64)
        recompute = relabelled[row]
        if recompute.any():
            infos = list(self.infos[pos[recompute], env_of[recompute]]) if self.copy_info_dict else [{}] * int(recompute.sum())
            assert self.env is not None, "HerMonteCarloReplayBuffer needs the VecEnv to compute rewards for new goals"
            new = self.env.env_method(
                "compute_reward",
                self.next_observations["achieved_goal"][pos[recompute], env_of[recompute]],
                goals[row[recompute]],
                infos,
                indices=[0],
            )[0]
            step_rewards[recompute] = np.asarray(new, dtype=np.float64).reshape(-1)
        returns = np.bincount(row, weights=step_rewards * self.gamma**offset, minlength=batch)
        rewards = step_rewards[offset == 0]
        last = (ep_start + ep_length - 1) % self.buffer_size
        truncated = self.timeouts[last, env_inds].astype(bool) & self.dones[last, env_inds].astype(bool)
        rows = np.flatnonzero(truncated)
        bootstrap = {key: arr[last[rows], env_inds[rows]].copy() for key, arr in self.next_observations.items()}
        bootstrap["desired_goal"] = goals[rows]
        return rewards.astype(np.float32), returns, rows, self.gamma ** steps_left[rows].astype(np.float64), bootstrap


class BufferTensors:
    """
    Every transition a replay buffer holds, as tensors, for the many mini-batches drawn between two rollouts.

    AWR's data loop (``critic_gradient_steps`` and ``actor_gradient_steps``) takes hundreds of gradient steps while the
    buffer stays as it is; converting the buffer once per phase, then drawing each mini-batch as an index tensor,
    replaces a numpy gather and a host copy per field and per mini-batch (``docs/performance.md``). The transitions
    and their fields are exactly :meth:`~MonteCarloReplayBuffer.sample`'s (normalized by the VecNormalize statistics
    of the moment, which do not move during training), each drawn uniformly; the draws come from the torch
    ``generator`` given to :meth:`sample` instead of numpy's global stream.

    Of a truncated episode's return (Eq. 33), every row carries its bootstrap discount (0 where there is none) and
    observation, so a mini-batch has a fixed shape: the value target's bootstrap of a row without one adds exactly 0.

    :param fields: name -> tensor with the transitions along the first axis (``None`` for a field the buffer lacks)
    :param samples_class: the buffer's samples type, built from the gathered fields
    """

    def __init__(self, fields: dict[str, th.Tensor | None], samples_class: type[Any]):
        present = [value for value in fields.values() if value is not None]
        if not present or len({len(value) for value in present}) != 1:
            raise ValueError("BufferTensors needs fields with the same, non-zero number of rows")
        self.fields = fields
        self.samples_class = samples_class
        self.n_rows = len(present[0])

    @property
    def device(self) -> th.device:
        return next(value for value in self.fields.values() if value is not None).device

    def draw(self, batch_size: int, generator: th.Generator | None = None) -> th.Tensor:
        """The rows of a mini-batch: ``batch_size`` drawn uniformly with replacement (as SB3's ``sample``)."""
        return th.randint(0, self.n_rows, (batch_size,), generator=generator, device="cpu").to(self.device)

    def gather(self, rows: th.Tensor) -> Any:
        """The transitions at ``rows``, as the buffer's samples type."""
        gathered = {name: None if value is None else value[rows] for name, value in self.fields.items()}
        if "bootstrap_rows" in gathered:  # every row of the batch carries its (possibly zero) bootstrap
            gathered["bootstrap_rows"] = th.arange(len(rows), device=self.device)
        return self.samples_class(**gathered)

    def sample(self, batch_size: int, generator: th.Generator | None = None) -> Any:
        """``batch_size`` transitions drawn uniformly with replacement (as SB3's ``sample``)."""
        return self.gather(self.draw(batch_size, generator))


def buffer_tensors(buffer: Any, env: VecNormalize | None = None) -> BufferTensors | None:
    """
    The transitions of ``buffer`` as :class:`BufferTensors`, or ``None`` where its sampling is not a uniform draw of
    stored rows that this function knows (Dict observations, HER's relabelling, SB3's memory-saving layout): the
    caller then samples from the buffer as usual.
    """
    if type(buffer) not in (MonteCarloReplayBuffer, ReplayBuffer) or buffer.size() == 0:
        return None
    if type(buffer) is ReplayBuffer and buffer.optimize_memory_usage:  # SB3 skips the row its next obs overwrote
        return None
    n_rows, n_envs = buffer.size(), buffer.n_envs
    rows, envs = np.repeat(np.arange(n_rows), n_envs), np.tile(np.arange(n_envs), n_rows)
    if type(buffer) is ReplayBuffer:
        samples = _replay_samples_at(buffer, rows, envs, env)
        return BufferTensors(samples._asdict(), type(samples))
    samples = buffer.samples_at(rows, envs, env)
    fields: dict[str, th.Tensor | None] = samples._asdict()
    # the K truncated rows' bootstrap, spread to every row: discount 0 and the row's own s' where there is none
    discounts = th.zeros_like(samples.returns)
    discounts[samples.bootstrap_rows] = samples.bootstrap_discounts
    observations = samples.next_observations.clone()
    observations[samples.bootstrap_rows] = samples.bootstrap_observations
    fields.update(bootstrap_rows=None, bootstrap_discounts=discounts, bootstrap_observations=observations)
    return BufferTensors(fields, MonteCarloReplayBufferSamples)


def _replay_samples_at(buffer: ReplayBuffer, rows: np.ndarray, envs: np.ndarray, env: VecNormalize | None) -> Any:
    """SB3's ``ReplayBuffer._get_samples`` at given env indices (it draws them at random itself)."""
    from stable_baselines3.common.type_aliases import ReplayBufferSamples

    data = (
        buffer._normalize_obs(buffer.observations[rows, envs, :], env),
        buffer.actions[rows, envs, :],
        buffer._normalize_obs(buffer.next_observations[rows, envs, :], env),
        (buffer.dones[rows, envs] * (1 - buffer.timeouts[rows, envs])).reshape(-1, 1),
        buffer._normalize_reward(buffer.rewards[rows, envs].reshape(-1, 1), env),
    )
    return ReplayBufferSamples(*tuple(map(buffer.to_torch, data)))
