"""
Normalized scores: ``100 · (return - random) / (expert - random)``.

For hopper, halfcheetah and walker2d the reference returns are D4RL's (``REF_MIN_SCORE`` / ``REF_MAX_SCORE`` in
``d4rl/infos.py`` of Farama-Foundation/D4RL, the same for every dataset of an env; Fu et al., 2020). For any other
env, :func:`reference_scores` measures them from a random policy and an expert policy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["D4RL_REFERENCE_SCORES", "evaluate_normalized", "get_reference_scores", "normalized_score", "reference_scores"]

#: (random, expert) returns from d4rl/infos.py (REF_MIN_SCORE, REF_MAX_SCORE), v2 datasets.
D4RL_REFERENCE_SCORES: dict[str, tuple[float, float]] = {
    "hopper": (-20.272305, 3234.3),
    "halfcheetah": (-280.178953, 12135.0),
    "walker2d": (1.629008, 4592.3),
}

_USER_REFERENCES: dict[str, tuple[float, float]] = {}


def _family(env_id: str) -> str:
    return env_id.split("/")[-1].split("-")[0].lower()


def register_reference_scores(env_id: str, random_return: float, expert_return: float) -> None:
    """Record reference returns for ``env_id`` (e.g. from :func:`reference_scores`)."""
    if not expert_return > random_return:
        raise ValueError(f"expert return {expert_return} must exceed random return {random_return} for {env_id!r}")
    _USER_REFERENCES[env_id] = (float(random_return), float(expert_return))


def get_reference_scores(env_id: str) -> tuple[float, float]:
    """
    (random, expert) reference returns of ``env_id``: registered ones first, then D4RL's by env family
    (``Hopper-v5`` → hopper).

    :raises KeyError: naming the envs that have references
    """
    if env_id in _USER_REFERENCES:
        return _USER_REFERENCES[env_id]
    family = _family(env_id)
    if family in D4RL_REFERENCE_SCORES:
        return D4RL_REFERENCE_SCORES[family]
    raise KeyError(
        f"no reference scores for {env_id!r}: D4RL has {sorted(D4RL_REFERENCE_SCORES)}; measure them with "
        "sb3_frpo.datasets.reference_scores(env_id, expert) and register_reference_scores(...)"
    )


def normalized_score(env_id: str, raw_return: float | np.ndarray) -> float | np.ndarray:
    """``100 · (raw - random) / (expert - random)`` with the references of :func:`get_reference_scores`."""
    low, high = get_reference_scores(env_id)
    return 100.0 * (np.asarray(raw_return, dtype=np.float64) - low) / (high - low)


def _run_episodes(env: Any, act: Callable[[np.ndarray], np.ndarray], n_episodes: int, seed: int) -> np.ndarray:
    returns = []
    for i in range(n_episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return np.asarray(returns)


def reference_scores(env_id: str, expert: Any, n_episodes: int = 10, seed: int = 0) -> tuple[float, float]:
    """
    Measure (random, expert) mean returns of ``env_id``: a uniformly random policy and ``expert`` (an SB3 model, or a
    callable ``obs -> action``) acting deterministically.
    """
    import gymnasium as gym

    env = gym.make(env_id)
    env.action_space.seed(seed)
    random_returns = _run_episodes(env, lambda _obs: env.action_space.sample(), n_episodes, seed)
    if hasattr(expert, "predict"):
        act = lambda obs: expert.predict(obs, deterministic=True)[0]  # noqa: E731
    else:
        act = expert
    expert_returns = _run_episodes(env, act, n_episodes, seed + 1000)
    env.close()
    return float(random_returns.mean()), float(expert_returns.mean())


def evaluate_normalized(model: Any, env_id: str, n_episodes: int = 10, seed: int = 0) -> dict[str, float]:
    """
    Evaluate ``model`` (deterministic actions) on ``env_id`` and report raw and normalized returns.

    :return: ``{"return_mean", "return_std", "normalized_mean", "normalized_std"}`` (normalized keys only when
        references are known)
    """
    import gymnasium as gym

    env = gym.make(env_id)
    returns = _run_episodes(env, lambda obs: model.predict(obs, deterministic=True)[0], n_episodes, seed)
    env.close()
    out = {"return_mean": float(returns.mean()), "return_std": float(returns.std())}
    try:
        scores = normalized_score(env_id, returns)
    except KeyError:
        return out
    out.update(normalized_mean=float(np.mean(scores)), normalized_std=float(np.std(scores)))
    return out
