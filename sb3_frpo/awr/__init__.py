from sb3_frpo.awr.awr import AWR

__all__ = ["AWR"]
