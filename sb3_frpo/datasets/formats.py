"""
Readers and writers of offline datasets: D4RL-style HDF5 and NPZ files, local Minari datasets, SB3 replay buffers;
:func:`load_dataset` picks the reader from what it is given. The container itself is
:class:`~sb3_frpo.datasets.core.Dataset`.
"""

from __future__ import annotations

import json
import os
import pathlib
import warnings
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_frpo.common.utils import optional_import, scale_action, unscale_action
from sb3_frpo.datasets.core import REQUIRED_KEYS, Dataset, DatasetError

__all__ = [
    "from_minari",
    "from_replay_buffer",
    "load_dataset",
    "save_dataset",
    "save_hdf5",
    "save_minari",
    "save_npz",
    "to_replay_buffer",
]


def _space_to_json(space: spaces.Space | None) -> str | None:
    if space is None:
        return None
    if isinstance(space, spaces.Discrete):
        return json.dumps({"type": "Discrete", "n": int(space.n), "start": int(space.start)})
    assert isinstance(space, spaces.Box), f"only Box and Discrete spaces are stored, got {space!r}"
    return json.dumps(
        {"shape": list(space.shape), "low": space.low.tolist(), "high": space.high.tolist(), "dtype": str(space.dtype)}
    )


def _space_from_json(text: str | bytes | None) -> spaces.Box | spaces.Discrete | None:
    if text is None:
        return None
    if isinstance(text, bytes):
        text = text.decode()
    if text in ("", "null", "None"):
        return None
    d = json.loads(text)
    if d.get("type") == "Discrete":
        return spaces.Discrete(d["n"], start=d.get("start", 0))
    return spaces.Box(
        low=np.asarray(d["low"], dtype=d["dtype"]).reshape(d["shape"]),
        high=np.asarray(d["high"], dtype=d["dtype"]).reshape(d["shape"]),
        dtype=np.dtype(d["dtype"]),
    )


def save_hdf5(dataset: Dataset, path: str | os.PathLike) -> str:
    """Write a D4RL-style HDF5 file (one HDF5 dataset per key; spaces, env id and metadata as attributes)."""
    import h5py

    path = str(path)
    tmp = path + ".tmp"
    with h5py.File(tmp, "w") as f:
        for key, arr in dataset.as_dict().items():
            f.create_dataset(key, data=arr, compression="gzip", compression_opts=1)
        f.attrs["env_id"] = dataset.env_id or ""
        f.attrs["observation_space"] = _space_to_json(dataset.observation_space) or ""
        f.attrs["action_space"] = _space_to_json(dataset.action_space) or ""
        f.attrs["metadata"] = json.dumps(dataset.metadata, default=str)
    os.replace(tmp, path)  # a crash while writing leaves any earlier file intact
    return path


def save_npz(dataset: Dataset, path: str | os.PathLike) -> str:
    """Write an ``.npz`` file with the D4RL keys and a ``_meta`` JSON entry."""
    path = str(path)
    if not path.endswith(".npz"):
        path += ".npz"
    meta = json.dumps(
        {
            "env_id": dataset.env_id,
            "observation_space": _space_to_json(dataset.observation_space),
            "action_space": _space_to_json(dataset.action_space),
            "metadata": dataset.metadata,
        },
        default=str,
    )
    tmp = path[: -len(".npz")] + ".tmp.npz"
    np.savez_compressed(tmp, _meta=np.array(meta), **dataset.as_dict())  # type: ignore[arg-type]  # numpy's stub
    os.replace(tmp, path)
    return path


def save_minari(dataset: Dataset, dataset_id: str, algorithm_name: str | None = None, **kwargs: Any) -> Any:
    """
    Write a local Minari dataset (under ``MINARI_DATASETS_PATH``, default ``~/.minari/datasets``).

    :param dataset: the data; its ``env_id`` (if any) is recorded so ``recover_environment()`` works
    :param dataset_id: Minari id such as ``"frpo/hopper-medium-v0"``
    :param kwargs: passed to ``minari.create_dataset_from_buffers`` (author, description, ref scores, ...)
    :return: the ``MinariDataset``
    """
    minari = optional_import("minari", "minari")
    EpisodeBuffer = optional_import("minari.data_collector.episode_buffer", "minari").EpisodeBuffer

    obs_space, act_space = dataset.infer_spaces()
    discrete = isinstance(act_space, spaces.Discrete)
    episodes = []
    for i, sl in enumerate(dataset.episode_slices()):
        obs = np.concatenate([dataset.observations[sl], dataset.next_observations[sl][-1:]])
        length = sl.stop - sl.start
        terms = np.zeros(length, bool)
        truncs = np.zeros(length, bool)
        terms[-1] = dataset.terminals[sl.stop - 1]
        truncs[-1] = not terms[-1]  # a time limit, or the dataset ended mid-episode
        episodes.append(
            EpisodeBuffer(
                id=i,
                observations=obs,
                actions=dataset.actions[sl, 0].astype(np.int64) if discrete else dataset.actions[sl],
                rewards=dataset.rewards[sl].astype(np.float64).tolist(),
                terminations=terms.tolist(),
                truncations=truncs.tolist(),
                infos={},
            )
        )
    env: Any = dataset.env_id
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is set to None.*")
        return minari.create_dataset_from_buffers(
            dataset_id,
            episodes,
            env=env,
            observation_space=None if env else obs_space,
            action_space=None if env else act_space,
            algorithm_name=algorithm_name or dataset.metadata.get("kind", "sb3-frpo"),
            **kwargs,
        )


def from_minari(minari_dataset: Any) -> Dataset:
    """Flatten a ``MinariDataset`` (or its id) into transitions; terminations and truncations keep their meaning."""
    minari = optional_import("minari", "minari")

    if isinstance(minari_dataset, str):
        try:
            minari_dataset = minari.load_dataset(minari_dataset)
        except Exception as e:
            raise DatasetError(
                f"no dataset file and no local Minari dataset {minari_dataset!r} ({e}); "
                f"local Minari ids: {sorted(minari.list_local_datasets())}"
            ) from e
    keys: dict[str, list[np.ndarray]] = {k: [] for k in (*REQUIRED_KEYS, "next_observations")}
    for ep in minari_dataset.iterate_episodes():
        obs = np.asarray(ep.observations)
        if isinstance(ep.observations, dict):
            raise DatasetError("Dict observations are not supported offline; flatten them first")
        length = len(ep.rewards)
        keys["observations"].append(obs[:length])
        keys["next_observations"].append(obs[1 : length + 1])
        keys["actions"].append(np.asarray(ep.actions)[:length])
        keys["rewards"].append(np.asarray(ep.rewards, dtype=np.float32))
        terms = np.asarray(ep.terminations, dtype=bool)
        truncs = np.asarray(ep.truncations, dtype=bool)
        if length and not (terms[-1] or truncs[-1]):
            truncs = truncs.copy()
            truncs[-1] = True
        keys["terminals"].append(terms)
        keys["timeouts"].append(truncs & ~terms)
    if not keys["observations"]:
        raise DatasetError(f"Minari dataset {minari_dataset.spec.dataset_id!r} is empty")
    arrays = {k: np.concatenate(v) for k, v in keys.items()}
    env_spec = minari_dataset.spec.env_spec
    obs_space = minari_dataset.observation_space if isinstance(minari_dataset.observation_space, spaces.Box) else None
    act_space = minari_dataset.action_space if isinstance(minari_dataset.action_space, (spaces.Box, spaces.Discrete)) else None
    return Dataset.from_arrays(
        arrays,
        observation_space=obs_space,
        action_space=act_space,
        env_id=env_spec.id if env_spec is not None else None,
        metadata={"minari_id": minari_dataset.spec.dataset_id},
        source=f"Minari dataset {minari_dataset.spec.dataset_id!r}",
    )


def from_replay_buffer(buffer: Any, source: str = "replay buffer") -> Dataset:
    """
    Transitions of an SB3 ``ReplayBuffer`` (also FRPO's), each env column in chronological order. Actions are stored
    scaled to [-1, 1] by SB3's off-policy algorithms and are unscaled to the buffer's action space. ``dones`` that are
    time-limit truncations become ``timeouts``; the open episode at the end of each column becomes a timeout too.
    """
    from stable_baselines3.common.buffers import DictReplayBuffer, ReplayBuffer

    if isinstance(buffer, DictReplayBuffer) or isinstance(getattr(buffer, "observations", None), dict):
        raise DatasetError(f"{source}: Dict observation buffers are not supported offline")
    if not isinstance(buffer, ReplayBuffer):
        raise DatasetError(f"{source}: expected an SB3 ReplayBuffer, got {type(buffer).__name__}")
    size = buffer.buffer_size if buffer.full else buffer.pos
    if size == 0:
        raise DatasetError(f"{source}: the replay buffer is empty")
    order = (np.arange(size) + buffer.pos) % buffer.buffer_size if buffer.full else np.arange(size)
    if buffer.optimize_memory_usage:
        # the slot at pos holds no valid transition
        order = order[1:] if buffer.full else order
    act_space = buffer.action_space
    parts: dict[str, list[np.ndarray]] = {k: [] for k in (*REQUIRED_KEYS, "next_observations")}
    for env_idx in range(buffer.n_envs):
        obs = buffer.observations[order, env_idx]
        envs = np.full(len(order), env_idx)
        if hasattr(buffer, "next_observations_at"):  # FRPO's Monte-Carlo buffer, in either layout
            next_obs = buffer.next_observations_at(order, envs)
        elif buffer.optimize_memory_usage:
            next_obs = buffer.observations[(order + 1) % buffer.buffer_size, env_idx]
        else:
            next_obs = buffer.next_observations[order, env_idx]
        stored = buffer.actions[order, env_idx].astype(np.float32)
        if isinstance(act_space, spaces.Box):
            actions = unscale_action(act_space, stored)  # SB3 stores Box actions scaled to [-1, 1]
        elif isinstance(act_space, spaces.Discrete):
            actions = stored.reshape(-1, 1)  # SB3 stores the index itself
        else:
            raise DatasetError(f"{source}: only Box and Discrete action spaces are supported offline, got {act_space!r}")
        if hasattr(buffer, "terminations_at"):
            terminals = buffer.terminations_at(order, envs).astype(bool)
            timeouts = buffer.timeouts_at(order, envs).astype(bool)  # type: ignore[attr-defined]  # ours, not SB3's
        else:
            dones = buffer.dones[order, env_idx].astype(bool)
            timeouts = buffer.timeouts[order, env_idx].astype(bool) & dones
            terminals = dones & ~timeouts
        timeouts = timeouts.copy()
        if not (terminals[-1] or timeouts[-1]):
            timeouts[-1] = True  # the column ends mid-episode: a cut, its next observation is stored
        parts["observations"].append(obs)
        parts["next_observations"].append(next_obs)
        parts["actions"].append(actions.astype(np.float32))
        parts["rewards"].append(buffer.rewards[order, env_idx])
        parts["terminals"].append(terminals)
        parts["timeouts"].append(timeouts)
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    obs_space = buffer.observation_space if isinstance(buffer.observation_space, spaces.Box) else None
    return Dataset.from_arrays(arrays, observation_space=obs_space, action_space=act_space, source=source)


def to_replay_buffer(dataset: Dataset, buffer_class: type | None = None, device: str = "cpu", **kwargs: Any) -> Any:
    """
    An SB3 replay buffer holding the dataset (Box actions scaled to [-1, 1] as SB3 stores them, Discrete ones as their
    index), with one env column.
    With a :class:`~sb3_frpo.common.buffers.MonteCarloReplayBuffer` class, the Monte-Carlo returns are computed too.

    :param buffer_class: ``ReplayBuffer`` (default) or a subclass
    :param kwargs: passed to the buffer's constructor (e.g. ``gamma`` for the Monte-Carlo buffer)
    """
    from stable_baselines3.common.buffers import ReplayBuffer

    from sb3_frpo.common.buffers import MonteCarloReturnsMixin

    buffer_class = buffer_class or ReplayBuffer
    obs_space, act_space = dataset.infer_spaces()
    n = len(dataset)
    buffer = buffer_class(n, obs_space, act_space, device=device, n_envs=1, **kwargs)
    buffer.observations[:n, 0] = dataset.observations
    buffer.next_observations[:n, 0] = dataset.next_observations
    if isinstance(act_space, spaces.Box):
        buffer.actions[:n, 0] = scale_action(act_space, dataset.actions)
    else:
        buffer.actions[:n, 0] = dataset.actions.reshape(n, -1)
    buffer.rewards[:n, 0] = dataset.rewards
    buffer.dones[:n, 0] = dataset.terminals | dataset.timeouts
    buffer.timeouts[:n, 0] = dataset.timeouts
    buffer.pos = 0
    buffer.full = True
    if isinstance(buffer, MonteCarloReturnsMixin):
        for sl in dataset.episode_slices():
            buffer.open_lengths[0] = sl.stop - sl.start
            buffer._close_episode(0, sl.stop - 1, truncated=bool(not dataset.terminals[sl.stop - 1]))
    return buffer


def _load_hdf5(path: str) -> Dataset:
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise DatasetError(f"{path}: not a readable HDF5 file ({e})") from e
    with f:
        data = {key: f[key][()] for key in f.keys() if isinstance(f[key], h5py.Dataset)}
        attrs = dict(f.attrs)
    meta = attrs.get("metadata")
    return Dataset.from_arrays(
        data,
        observation_space=_space_from_json(attrs.get("observation_space")),
        action_space=_space_from_json(attrs.get("action_space")),
        env_id=(attrs.get("env_id") or None)
        if not isinstance(attrs.get("env_id"), bytes)
        else attrs["env_id"].decode() or None,
        metadata=json.loads(meta) if meta else {},
        source=path,
    )


def _load_npz(path: str) -> Dataset:
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {key: f[key] for key in f.files}
    except (OSError, ValueError) as e:
        raise DatasetError(f"{path}: not a readable .npz file ({e})") from e
    meta = json.loads(str(data.pop("_meta"))) if "_meta" in data else {}
    return Dataset.from_arrays(
        data,
        observation_space=_space_from_json(meta.get("observation_space")),
        action_space=_space_from_json(meta.get("action_space")),
        env_id=meta.get("env_id"),
        metadata=meta.get("metadata") or {},
        source=path,
    )


def _load_buffer_file(path: str) -> Dataset:
    from stable_baselines3.common.save_util import load_from_pkl

    try:
        buffer = load_from_pkl(path)
    except Exception as e:
        raise DatasetError(f"{path}: not a replay buffer written by save_replay_buffer ({type(e).__name__}: {e})") from e
    return from_replay_buffer(buffer, source=path)


def load_dataset(source: Any, env: Any = None) -> Dataset:
    """
    Load a dataset from any supported source.

    :param source: a path to a ``.hdf5``/``.h5`` (D4RL-style) or ``.npz`` file, a file written by
        ``save_replay_buffer`` (``.pkl``), a local Minari dataset id or ``MinariDataset``, a dict of arrays with the
        D4RL keys, an SB3 ``ReplayBuffer``, or a :class:`Dataset`
    :param env: an env (or VecEnv) whose spaces the data must match; its spaces are then the dataset's
    :raises DatasetError: with the key and row of the problem
    """
    from stable_baselines3.common.buffers import ReplayBuffer

    if isinstance(source, Dataset):
        dataset = source
    elif isinstance(source, dict):
        dataset = Dataset.from_arrays(source, source="dict dataset")
    elif isinstance(source, ReplayBuffer):
        dataset = from_replay_buffer(source)
    elif isinstance(source, (str, pathlib.Path)):
        path = str(source)
        if os.path.isfile(path):
            suffix = pathlib.Path(path).suffix.lower()
            if suffix in (".hdf5", ".h5"):
                dataset = _load_hdf5(path)
            elif suffix == ".npz":
                dataset = _load_npz(path)
            elif suffix in (".pkl", ".pickle"):
                dataset = _load_buffer_file(path)
            else:
                raise DatasetError(f"{path}: unknown dataset file type {suffix!r}; use .hdf5, .h5, .npz or .pkl")
        elif path.lower().endswith((".hdf5", ".h5", ".npz", ".pkl", ".pickle")):
            raise DatasetError(f"no dataset file at {path!r}")
        else:
            dataset = from_minari(path)
    elif type(source).__name__ == "MinariDataset":
        dataset = from_minari(source)
    else:
        raise DatasetError(
            f"cannot load a dataset from {type(source).__name__}; pass a .hdf5/.npz/.pkl path, a Minari id or "
            "MinariDataset, a dict of arrays, an SB3 ReplayBuffer or a sb3_frpo Dataset"
        )
    if env is not None:
        dataset.check_spaces(env.observation_space, env.action_space, source="dataset vs env")
        dataset.observation_space = env.observation_space
        dataset.action_space = env.action_space
    return dataset


def save_dataset(dataset: Dataset, destination: str) -> Any:
    """Write to ``destination`` by its form: ``*.hdf5``/``*.h5``, ``*.npz``, ``*.pkl`` (SB3 buffer) or a Minari id."""
    from stable_baselines3.common.save_util import save_to_pkl

    lower = destination.lower()
    if lower.endswith((".hdf5", ".h5")):
        return save_hdf5(dataset, destination)
    if lower.endswith(".npz"):
        return save_npz(dataset, destination)
    if lower.endswith((".pkl", ".pickle")):
        save_to_pkl(destination, to_replay_buffer(dataset))
        return destination
    return save_minari(dataset, destination)
