"""Dataset tools: every format loads into identical transitions, conversions round-trip, bad data is named."""

import pickle

import gymnasium as gym
import h5py
import numpy as np
import pytest
from stable_baselines3 import SAC

from sb3_frpo import FRPO
from sb3_frpo.common.buffers import MonteCarloReplayBuffer
from sb3_frpo.datasets import (
    Dataset,
    DatasetError,
    collect,
    evaluate_normalized,
    from_replay_buffer,
    get_reference_scores,
    load_dataset,
    medium_expert,
    normalized_score,
    reference_scores,
    save_dataset,
    save_hdf5,
    save_minari,
    save_npz,
    to_replay_buffer,
)


@pytest.fixture(autouse=True)
def minari_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.fixture(scope="module")
def pendulum_data():
    return collect("Pendulum-v1", "random", 450, seed=0)


def assert_same(a: Dataset, b: Dataset, scaled_actions: bool = False):
    """Identical transitions; an SB3 buffer stores actions scaled to [-1, 1], so those round-trip to float precision."""
    assert len(a) == len(b)
    for key, arr in a.as_dict().items():
        if key == "actions" and scaled_actions:
            assert np.allclose(arr, b.actions, rtol=0, atol=1e-6), key
        else:
            assert np.array_equal(arr, b.as_dict()[key]), key


def test_collect_records_episodes(pendulum_data):
    ds = pendulum_data
    assert len(ds) == 450 and ds.env_id == "Pendulum-v1"
    # Pendulum truncates at 200: timeouts at 199, 399, and the cut at the end of the budget
    assert np.flatnonzero(ds.timeouts).tolist() == [199, 399, 449]
    assert not ds.terminals.any()
    assert np.array_equal(ds.observations[1:200], ds.next_observations[:199])
    assert len(ds.episode_returns()) == 3


@pytest.mark.parametrize("suffix", [".hdf5", ".npz"])
def test_file_roundtrip(tmp_path, pendulum_data, suffix):
    path = save_dataset(pendulum_data, str(tmp_path / f"data{suffix}"))
    back = load_dataset(path)
    assert_same(pendulum_data, back)
    assert back.env_id == "Pendulum-v1"
    assert back.action_space == pendulum_data.action_space
    assert back.observation_space == pendulum_data.observation_space


def test_minari_roundtrip(pendulum_data):
    save_minari(pendulum_data, "frpo-test/pendulum-random-v0")
    back = load_dataset("frpo-test/pendulum-random-v0")
    assert_same(pendulum_data, back)
    assert back.env_id == "Pendulum-v1"
    import minari

    obj = minari.load_dataset("frpo-test/pendulum-random-v0")
    assert_same(pendulum_data, load_dataset(obj))
    assert obj.recover_environment().spec.id == "Pendulum-v1"


def test_replay_buffer_roundtrip(tmp_path, pendulum_data):
    buffer = to_replay_buffer(pendulum_data)
    assert_same(pendulum_data, from_replay_buffer(buffer), scaled_actions=True)
    save_dataset(pendulum_data, str(tmp_path / "buffer.pkl"))
    assert_same(pendulum_data, load_dataset(str(tmp_path / "buffer.pkl")), scaled_actions=True)


def test_d4rl_file_without_next_observations(tmp_path, pendulum_data):
    """A D4RL file stores no next_observations: they come from the next row, and time-limit ends are dropped."""
    path = tmp_path / "d4rl.hdf5"
    with h5py.File(path, "w") as f:
        for key in ("observations", "actions", "rewards", "terminals", "timeouts"):
            f[key] = pendulum_data.as_dict()[key]
    with pytest.warns(UserWarning, match="3 transition"):
        ds = load_dataset(str(path))
    assert len(ds) == 447
    assert np.array_equal(ds.observations, np.delete(pendulum_data.observations, [199, 399, 449], axis=0))
    assert np.array_equal(ds.next_observations[:198], pendulum_data.next_observations[:198])
    # the episode now ends one step earlier, by time limit
    assert ds.timeouts[198] and ds.timeouts[397] and ds.timeouts[446]


def test_same_transitions_from_every_source(tmp_path, pendulum_data):
    sources = {
        "dict": pendulum_data.as_dict(),
        "hdf5": save_hdf5(pendulum_data, tmp_path / "a.hdf5"),
        "npz": save_npz(pendulum_data, tmp_path / "a.npz"),
        "buffer": to_replay_buffer(pendulum_data),
    }
    save_minari(pendulum_data, "frpo-test/all-v0")
    sources["minari"] = "frpo-test/all-v0"
    for name, src in sources.items():
        assert_same(pendulum_data, load_dataset(src), scaled_actions=name == "buffer")


def test_sb3_training_buffer_to_dataset():
    """medium-replay: an SB3 SAC buffer (scaled actions, timeouts) converts to env-unit transitions."""
    model = SAC("MlpPolicy", "Pendulum-v1", buffer_size=1000, learning_starts=250, policy_kwargs=dict(net_arch=[8]), seed=0)
    model.learn(250)
    ds = from_replay_buffer(model.replay_buffer)
    assert len(ds) == 250
    assert ds.actions.min() >= -2.0 and ds.actions.max() <= 2.0 and np.abs(ds.actions).max() > 1.0
    assert ds.timeouts[199] and ds.timeouts[-1] and not ds.terminals.any()


def test_frpo_buffer_and_medium_expert(pendulum_data):
    model = FRPO("MlpPolicy", "Pendulum-v1", buffer_size=1000, learning_starts=300, seed=0)
    model.learn(300)
    replay = from_replay_buffer(model.replay_buffer)
    mixed = medium_expert(replay, pendulum_data)
    assert len(mixed) == 750 and mixed.metadata["kind"] == "medium-expert"
    # a round trip into FRPO's own buffer computes Monte-Carlo returns
    mc = to_replay_buffer(mixed, MonteCarloReplayBuffer, gamma=0.99)
    assert (mc.episode_ends[:750, 0] >= 0).all()


def good_arrays(n=10):
    rng = np.random.default_rng(0)
    return {
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "actions": rng.uniform(-1, 1, size=(n, 1)).astype(np.float32),
        "rewards": rng.normal(size=n).astype(np.float32),
        "terminals": np.zeros(n, bool),
        "timeouts": np.eye(1, n, n - 1, dtype=bool)[0],
        "next_observations": rng.normal(size=(n, 3)).astype(np.float32),
    }


@pytest.mark.parametrize(
    "mutate,match",
    [
        (lambda d: d.pop("rewards"), r"missing key\(s\) \['rewards'\]"),
        (lambda d: d.pop("timeouts"), r"missing key\(s\) \['timeouts'\]"),
        (lambda d: d.update(rewards=d["rewards"][:7]), "key 'rewards' has 7 rows but 'observations' has 10"),
        (lambda d: d["observations"].__setitem__((4, 1), np.nan), "key 'observations' has a NaN or infinite value at row 4"),
        (lambda d: d["rewards"].__setitem__(6, np.inf), "key 'rewards' has a NaN or infinite value at row 6"),
        (lambda d: d["actions"].__setitem__(3, 5.0), r"key 'actions' row 3 = \[5.0\] lies outside the action space"),
        (lambda d: [d.__setitem__(k, v[:0]) for k, v in list(d.items())], "empty"),
    ],
)
def test_bad_data_is_named(mutate, match):
    data = good_arrays()
    mutate(data)
    with pytest.raises(DatasetError, match=match):
        Dataset.from_arrays(data, action_space=gym.spaces.Box(-1, 1, (1,), np.float32))


def test_spaces_that_do_not_match_the_env(pendulum_data):
    with pytest.raises(DatasetError, match=r"observations have shape \(3,\) but the env's observation space"):
        load_dataset(pendulum_data, env=gym.make("MountainCarContinuous-v0"))


def test_bad_files(tmp_path):
    with pytest.raises(DatasetError, match="no dataset file"):
        load_dataset(str(tmp_path / "missing.hdf5"))
    truncated = tmp_path / "broken.hdf5"
    truncated.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 10)
    with pytest.raises(DatasetError, match="not a readable HDF5 file"):
        load_dataset(str(truncated))
    with h5py.File(tmp_path / "nokey.hdf5", "w") as f:
        f["observations"] = np.zeros((3, 2))
    with pytest.raises(DatasetError, match=r"missing key\(s\)"):
        load_dataset(str(tmp_path / "nokey.hdf5"))
    notbuffer = tmp_path / "x.pkl"
    with open(notbuffer, "wb") as f:
        pickle.dump({"a": 1}, f)
    with pytest.raises(DatasetError, match="expected an SB3 ReplayBuffer"):
        load_dataset(str(notbuffer))
    with open(tmp_path / "junk.pkl", "wb") as f:
        f.write(b"not a pickle")
    with pytest.raises(DatasetError, match="not a replay buffer"):
        load_dataset(str(tmp_path / "junk.pkl"))
    with pytest.raises(DatasetError, match="unknown dataset file type"):
        (tmp_path / "d.csv").write_text("1,2")
        load_dataset(str(tmp_path / "d.csv"))
    with pytest.raises(DatasetError, match="no local Minari dataset 'nobody/none-v0'"):
        load_dataset("nobody/none-v0")
    with pytest.raises(DatasetError, match="cannot load a dataset from int"):
        load_dataset(3)


def test_existing_file_survives_a_failed_write(tmp_path, pendulum_data):
    path = save_hdf5(pendulum_data, tmp_path / "keep.hdf5")
    before = open(path, "rb").read()
    bad = Dataset(**{**pendulum_data.as_dict(), "observations": object()}, env_id=None)  # cannot be written
    with pytest.raises(TypeError):
        save_hdf5(bad, path)
    assert open(path, "rb").read() == before


def test_normalized_scores():
    assert get_reference_scores("Hopper-v5") == (-20.272305, 3234.3)
    assert normalized_score("hopper-medium-v2", 3234.3) == pytest.approx(100.0)
    assert normalized_score("Walker2d-v5", 1.629008) == pytest.approx(0.0)
    assert normalized_score("HalfCheetah-v5", (12135.0 - 280.178953) / 2) == pytest.approx(50.0, abs=1e-6)
    with pytest.raises(KeyError, match="no reference scores for 'Pendulum-v1'"):
        normalized_score("Pendulum-v1", 0.0)


def test_reference_scores_for_other_envs():
    from pendulum_expert import swing_up

    low, high = reference_scores("Pendulum-v1", swing_up, n_episodes=3)
    assert high > low
    from sb3_frpo.datasets import register_reference_scores

    register_reference_scores("Pendulum-v1", low, high)
    model = FRPO("MlpPolicy", "Pendulum-v1", seed=0)
    out = evaluate_normalized(model, "Pendulum-v1", n_episodes=2)
    assert set(out) == {"return_mean", "return_std", "normalized_mean", "normalized_std"}
