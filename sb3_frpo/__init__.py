"""sb3-frpo: f-divergence-regularized policy optimization (fRPO) for Stable-Baselines3."""

import os

from sb3_frpo.awr import AWR
from sb3_frpo.common.buffers import DictMonteCarloReplayBuffer, MonteCarloReplayBuffer
from sb3_frpo.common.callbacks import LambdaControllerSchedule
from sb3_frpo.common.lambda_controllers import ClipRatioController, FixedLambda, LambdaController
from sb3_frpo.common.policy_steps import PerStateStep, PolicyStep, ReplayStep
from sb3_frpo.common.train_stats import NonFiniteTrainingError
from sb3_frpo.divergences import (
    KL,
    AlphaDivergence,
    Divergence,
    Hellinger,
    Neyman,
    Pearson,
    ReverseKL,
    available_divergences,
    get_divergence,
)
from sb3_frpo.frpo import AWR_ENV_SETTINGS, AWR_RECIPE, FRPO, RECOMMENDED_ONLINE, awr_recipe
from sb3_frpo.offline import OfflineFRPO

with open(os.path.join(os.path.dirname(__file__), "version.txt")) as file_handler:
    __version__ = file_handler.read().strip()

__all__ = [
    "AWR",
    "AWR_ENV_SETTINGS",
    "AWR_RECIPE",
    "FRPO",
    "KL",
    "RECOMMENDED_ONLINE",
    "AlphaDivergence",
    "ClipRatioController",
    "DictMonteCarloReplayBuffer",
    "Divergence",
    "FixedLambda",
    "Hellinger",
    "LambdaController",
    "LambdaControllerSchedule",
    "MonteCarloReplayBuffer",
    "Neyman",
    "NonFiniteTrainingError",
    "OfflineFRPO",
    "Pearson",
    "PerStateStep",
    "PolicyStep",
    "ReplayStep",
    "ReverseKL",
    "__version__",
    "available_divergences",
    "awr_recipe",
    "get_divergence",
]
