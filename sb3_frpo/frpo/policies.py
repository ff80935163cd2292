"""
The policy names users import for FRPO (``MlpPolicy``, ``CnnPolicy``, ``MultiInputPolicy``), as SB3's ``sac/policies.py``
offers SAC's. The classes live in :mod:`sb3_frpo.common.policies` and :mod:`sb3_frpo.common.torch_layers`, where
FRPO and OfflineFRPO both find them; the names below keep earlier imports (and model files) working.
"""

from sb3_frpo.common.policies import (
    CategoricalActor,
    CnnPolicy,
    FRPOPolicy,
    GaussianActor,
    MlpPolicy,
    MultiInputPolicy,
    ValueNetwork,
    gaussian_log_prob,
)
from sb3_frpo.common.torch_layers import BatchedLinear, FusedContinuousCritic, FusedDiscreteCritic

__all__ = [
    "BatchedLinear",
    "CategoricalActor",
    "CnnPolicy",
    "FRPOPolicy",
    "FusedContinuousCritic",
    "FusedDiscreteCritic",
    "GaussianActor",
    "MlpPolicy",
    "MultiInputPolicy",
    "ValueNetwork",
    "gaussian_log_prob",
]
