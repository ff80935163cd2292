"""OfflineFRPO from a local Minari dataset: the env is recovered from the dataset, so none is passed."""

from sb3_frpo import OfflineFRPO
from sb3_frpo.datasets import collect, save_minari

dataset_id = "frpo-examples/pendulum-random-v0"
try:
    import minari

    minari.load_dataset(dataset_id)
except Exception:
    save_minari(collect("Pendulum-v1", "random", 20_000, seed=0), dataset_id, author="sb3-frpo examples")

model = OfflineFRPO("MlpPolicy", None, dataset=dataset_id, divergence="neyman", verbose=1)
model.learn(20_000, log_interval=5_000)
print(f"trained on {len(model.dataset)} transitions of {model.dataset.env_id}; lambda {model.lambda_:.3f}")
