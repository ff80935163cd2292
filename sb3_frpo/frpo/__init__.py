from sb3_frpo.frpo.frpo import AWR_ENV_SETTINGS, AWR_RECIPE, FRPO, RECOMMENDED_ONLINE, awr_recipe
from sb3_frpo.frpo.policies import CnnPolicy, FRPOPolicy, MlpPolicy, MultiInputPolicy

__all__ = [
    "AWR_ENV_SETTINGS",
    "AWR_RECIPE",
    "FRPO",
    "RECOMMENDED_ONLINE",
    "CnnPolicy",
    "FRPOPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "awr_recipe",
]
