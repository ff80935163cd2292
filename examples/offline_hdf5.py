"""OfflineFRPO from a D4RL-style HDF5 file in three lines (here the file is made first, since D4RL is not reachable)."""

import os

from sb3_frpo import OfflineFRPO
from sb3_frpo.datasets import collect, evaluate_normalized, save_hdf5

if not os.path.exists("pendulum-medium.hdf5"):
    save_hdf5(collect("Pendulum-v1", "random", 20_000, seed=0), "pendulum-medium.hdf5")

model = OfflineFRPO("MlpPolicy", None, dataset="pendulum-medium.hdf5", divergence="reverse_kl")
model.learn(20_000, progress_bar=True)
model.save("offline_frpo_pendulum")

print(evaluate_normalized(model, "Pendulum-v1", n_episodes=10))
