"""OfflineFRPO from a D4RL-style HDF5 file in three lines (here the file is made first, since D4RL is not reachable)."""

import os

from sb3_frpo import OfflineFRPO
from sb3_frpo.datasets import collect, evaluate_normalized, save_hdf5


def budget(full: int, tiny: int) -> int:
    """The full budget; the tiny one when the test suite runs this example (SB3_FRPO_EXAMPLE_TINY=1)."""
    return tiny if os.environ.get("SB3_FRPO_EXAMPLE_TINY") == "1" else full


if not os.path.exists("pendulum-medium.hdf5"):
    save_hdf5(collect("Pendulum-v1", "random", budget(20_000, 500), seed=0), "pendulum-medium.hdf5")

model = OfflineFRPO("MlpPolicy", None, dataset="pendulum-medium.hdf5", divergence="reverse_kl")
model.learn(budget(20_000, 200), progress_bar=True)
model.save("offline_frpo_pendulum")

print(evaluate_normalized(model, "Pendulum-v1", n_episodes=budget(10, 1)))
