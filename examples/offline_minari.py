"""OfflineFRPO from a local Minari dataset: the env is recovered from the dataset, so none is passed."""

import os

from sb3_frpo import OfflineFRPO
from sb3_frpo.datasets import collect, save_minari


def budget(full: int, tiny: int) -> int:
    """The full budget; the tiny one when the test suite runs this example (SB3_FRPO_EXAMPLE_TINY=1)."""
    return tiny if os.environ.get("SB3_FRPO_EXAMPLE_TINY") == "1" else full


dataset_id = "frpo-examples/pendulum-random-v0"
try:
    import minari

    minari.load_dataset(dataset_id)
except Exception:
    save_minari(collect("Pendulum-v1", "random", budget(20_000, 500), seed=0), dataset_id, author="sb3-frpo examples")

model = OfflineFRPO("MlpPolicy", None, dataset=dataset_id, divergence="neyman", verbose=1)
model.learn(budget(20_000, 200), log_interval=budget(5_000, 100))
print(f"trained on {len(model.dataset)} transitions of {model.dataset.env_id}; lambda {model.lambda_:.3f}")
