from sb3_frpo.frpo.frpo import FRPO
from sb3_frpo.frpo.policies import CnnPolicy, FRPOPolicy, MlpPolicy, MultiInputPolicy

__all__ = ["FRPO", "CnnPolicy", "FRPOPolicy", "MlpPolicy", "MultiInputPolicy"]
