from sb3_frpo.frpo.frpo import AWR_RECIPE, FRPO, RECOMMENDED_ONLINE
from sb3_frpo.frpo.policies import CnnPolicy, FRPOPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["AWR_RECIPE", "FRPO", "RECOMMENDED_ONLINE", "CnnPolicy", "FRPOPolicy", "MlpPolicy", "MultiInputPolicy"]
