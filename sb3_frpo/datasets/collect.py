"""
Collect offline datasets with D4RL's recipes (Fu et al., 2020, Sec. 5):

- **random**: a uniformly random policy;
- **medium**: a policy trained part of the way (D4RL: SAC stopped at about a third of expert return), acting
  stochastically;
- **expert**: a fully trained policy, acting stochastically;
- **medium-replay**: the replay buffer of the training run up to the medium policy (:func:`from_replay_buffer`);
- **medium-expert**: medium and expert data concatenated, 50/50.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_frpo.datasets.core import Dataset
from sb3_frpo.datasets.formats import from_replay_buffer

__all__ = ["collect", "load_policy", "medium_expert", "medium_replay"]

ALGOS = ("frpo", "sac", "td3", "ddpg", "ppo", "a2c")


def load_policy(path: str, algo: str = "frpo", device: str = "cpu") -> Any:
    """Load an SB3 model (``algo`` names its class: frpo, sac, td3, ddpg, ppo, a2c)."""
    algo = algo.lower()
    cls: Any
    if algo == "frpo":
        from sb3_frpo.frpo import FRPO

        cls = FRPO
    elif algo in ALGOS:
        import stable_baselines3

        cls = getattr(stable_baselines3, algo.upper())
    else:
        raise ValueError(f"unknown algo {algo!r}; choose one of {list(ALGOS)}")
    return cls.load(path, device=device)


def collect(
    env_id: str,
    policy: Any = "random",
    n_steps: int = 100_000,
    deterministic: bool = False,
    noise_std: float = 0.0,
    seed: int = 0,
    kind: str | None = None,
) -> Dataset:
    """
    Roll a policy out in ``env_id`` for ``n_steps`` transitions and record them D4RL-style (the last episode is cut
    by the step budget and recorded as a timeout, with its next observation).

    :param env_id: gymnasium id
    :param policy: ``"random"``, an SB3 model (``predict``), or a callable ``obs -> action``
    :param n_steps: number of transitions
    :param deterministic: use the model's deterministic action
    :param noise_std: std of Gaussian noise added to actions, as a fraction of the action range (then clipped)
    :param seed: seeds the env and the noise
    :param kind: a label stored in the metadata ("random", "medium", "expert", ...)
    """
    if n_steps <= 0:
        raise ValueError(f"n_steps must be positive, got {n_steps}")
    env: Any = gym.make(env_id)  # its spaces are checked below
    discrete = isinstance(env.action_space, gym.spaces.Discrete)
    if not (discrete or isinstance(env.action_space, gym.spaces.Box)):
        raise ValueError(f"collect supports Box and Discrete action spaces, {env_id} has {env.action_space!r}")
    if discrete and noise_std > 0:
        raise ValueError(f"noise_std perturbs continuous actions; {env_id} has {env.action_space!r} (use noise_std=0)")
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)

    act: Callable[[np.ndarray], np.ndarray]
    if isinstance(policy, str):
        if policy != "random":
            raise ValueError(f"policy must be 'random', an SB3 model or a callable, got {policy!r}")
        act = lambda _obs: env.action_space.sample()  # noqa: E731
    elif hasattr(policy, "predict"):
        act = lambda obs: policy.predict(obs, deterministic=deterministic)[0]  # noqa: E731
    elif callable(policy):
        act = policy
    else:
        raise TypeError(f"policy must be 'random', an SB3 model or a callable, got {type(policy).__name__}")

    obs_dim = env.observation_space.shape
    data = {
        "observations": np.empty((n_steps, *obs_dim), np.float32),
        "next_observations": np.empty((n_steps, *obs_dim), np.float32),
        "actions": np.empty((n_steps, *(env.action_space.shape or (1,))), np.float32),
        "rewards": np.empty(n_steps, np.float32),
        "terminals": np.zeros(n_steps, bool),
        "timeouts": np.zeros(n_steps, bool),
    }
    obs, _ = env.reset(seed=seed)
    returns, episode_return = [], 0.0
    for t in range(n_steps):
        action: int | np.ndarray
        if discrete:
            action = int(np.asarray(act(obs)).reshape(()))
        else:
            low, high = env.action_space.low, env.action_space.high
            box_action = np.asarray(act(obs), dtype=np.float32).reshape(env.action_space.shape)
            if noise_std > 0:
                box_action = box_action + rng.normal(0.0, noise_std, size=box_action.shape) * (high - low) / 2
            action = np.clip(box_action, low, high).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        data["observations"][t] = obs
        data["next_observations"][t] = next_obs
        data["actions"][t] = action
        data["rewards"][t] = reward
        data["terminals"][t] = terminated
        data["timeouts"][t] = truncated and not terminated
        episode_return += float(reward)
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
        else:
            obs = next_obs
    if not (data["terminals"][-1] or data["timeouts"][-1]):
        data["timeouts"][-1] = True  # the budget cut the last episode
    env.close()
    metadata = {
        "kind": kind or ("random" if isinstance(policy, str) else "policy"),
        "n_steps": n_steps,
        "deterministic": deterministic,
        "noise_std": noise_std,
        "seed": seed,
        "episode_return_mean": float(np.mean(returns)) if returns else None,
        "episodes": len(returns),
    }
    return Dataset.from_arrays(
        data,
        observation_space=env.observation_space if isinstance(env.observation_space, gym.spaces.Box) else None,
        action_space=env.action_space if isinstance(env.action_space, (gym.spaces.Box, gym.spaces.Discrete)) else None,
        env_id=env_id,
        metadata=metadata,
        source=f"collect({env_id})",
    )


def medium_replay(model: Any, env_id: str | None = None) -> Dataset:
    """D4RL's medium-replay: every transition in ``model``'s replay buffer (its training run up to now)."""
    dataset = from_replay_buffer(model.replay_buffer, source="medium-replay buffer")
    dataset.env_id = env_id
    dataset.metadata["kind"] = "medium-replay"
    return dataset


def medium_expert(medium: Dataset, expert: Dataset) -> Dataset:
    """D4RL's medium-expert: the medium dataset followed by the expert dataset."""
    mixed = medium.concatenate(expert)
    mixed.metadata["kind"] = "medium-expert"
    return mixed
