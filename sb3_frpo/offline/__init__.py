from sb3_frpo.offline.offline_frpo import OfflineFRPO, OfflineSampler

__all__ = ["OfflineFRPO", "OfflineSampler"]
