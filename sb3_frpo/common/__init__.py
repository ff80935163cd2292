"""Pieces shared by FRPO and OfflineFRPO: divergences, objectives, λ controllers, buffers."""
