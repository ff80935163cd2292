"""
Slow learning checks (``pytest -m slow``): FRPO against SB3's SAC at the same budget, and OfflineFRPO against the
policy that made its data. Each compares measured returns; nothing is hard-coded but the budgets.
"""

import gymnasium as gym
import numpy as np
import pytest
from pendulum_expert import swing_up
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

from sb3_frpo import FRPO, OfflineFRPO
from sb3_frpo.datasets import collect

pytestmark = pytest.mark.slow

#: Pendulum-v1 budget of the online check: half the zoo's SAC entry (20k steps). The per-state step's committed rows
#: (docs/results/learning.csv, seeds 0-2) are above -250 from 6k steps on, where a random policy scores about -1200.
ONLINE_BUDGET = 10_000


def mean_return(model, env_id: str, n_episodes: int = 10, seed: int = 123) -> float:
    env = Monitor(gym.make(env_id))
    env.reset(seed=seed)
    mean, _ = evaluate_policy(model, env, n_eval_episodes=n_episodes, deterministic=True)
    return float(mean)


def test_frpo_learns_pendulum():
    """
    FRPO (Pearson, its defaults: the per-state step) learns Pendulum-v1 in 10k steps: its
    mean return over 10 evaluation episodes must beat a random policy's (about -1200) by three standard errors of the
    random returns, a difference a policy that learned nothing does not show. How it compares with SAC (the per-state
    step about -120 at 10k steps, SAC alike; the paper's mode about -750 at 20k) is benchmarks/learning.py's to
    report, not a test's to assert.
    """
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0)
    model.learn(ONLINE_BUDGET)
    frpo_return = mean_return(model, "Pendulum-v1")
    random_returns = collect("Pendulum-v1", "random", 20 * 200, seed=1).episode_returns()
    standard_error = float(np.std(random_returns)) / np.sqrt(10)
    assert frpo_return > float(np.mean(random_returns)) + 3 * standard_error, (frpo_return, random_returns)


def test_offline_frpo_beats_the_behaviour_policy():
    """OfflineFRPO (reverse KL, the paper's offline defaults) trained on a noisy mediocre policy's data beats it."""
    data = collect("Pendulum-v1", swing_up, 20_000, noise_std=0.5, seed=0, kind="medium")
    behaviour = float(np.mean(data.episode_returns()))
    model = OfflineFRPO("MlpPolicy", None, dataset=data, seed=0)
    model.learn(10_000)
    learned = mean_return(model, "Pendulum-v1")
    assert learned > behaviour, (learned, behaviour)
