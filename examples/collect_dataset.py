"""Collect D4RL-style datasets (random, medium, medium-replay, medium-expert) and write them as HDF5 and Minari."""

from sb3_frpo import FRPO
from sb3_frpo.datasets import collect, medium_expert, medium_replay, save_hdf5, save_minari

env_id = "Pendulum-v1"
random_data = collect(env_id, "random", 20_000, seed=0, kind="random")

# "medium": a partly trained agent; "medium-replay": its replay buffer up to then
agent = FRPO("MlpPolicy", env_id, seed=0)
agent.learn(10_000)
medium = collect(env_id, agent, 20_000, seed=1, kind="medium")
replay = medium_replay(agent, env_id)
mixed = medium_expert(medium, random_data)  # with a real expert in place of random_data

save_hdf5(medium, "pendulum-medium.hdf5")
save_minari(replay, "frpo-examples/pendulum-medium-replay-v0", author="sb3-frpo examples")
print(f"medium: {len(medium)} transitions, mean return {medium.metadata['episode_return_mean']:.1f}")
print(f"medium-replay: {len(replay)} transitions; mixed: {len(mixed)}")
