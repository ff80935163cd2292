"""
Offline datasets: one flat D4RL-style container, loaders and writers for HDF5, NPZ, Minari and SB3 replay buffers,
and validation that names the bad key and row.

A dataset is a sequence of transitions in episode order with the D4RL keys:

- ``observations`` ``(N, *obs_shape)``, ``actions`` ``(N, act_dim)`` (in the env's action units),
  ``rewards`` ``(N,)``, ``terminals`` ``(N,)`` (the episode ended in a terminal state),
  ``timeouts`` ``(N,)`` (the episode was cut by a time limit; its last next observation bootstraps);
- ``next_observations`` ``(N, *obs_shape)``, optional in files: where it is missing it is ``observations[i + 1]``
  inside an episode. The last transition of a time-limited episode then has no next observation; such transitions
  are dropped with a warning that counts them, as ``d4rl.qlearning_dataset`` does.
"""

from __future__ import annotations

import json
import os
import pathlib
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

from sb3_frpo.common.utils import optional_import

__all__ = [
    "REQUIRED_KEYS",
    "Dataset",
    "DatasetError",
    "from_minari",
    "from_replay_buffer",
    "load_dataset",
    "save_dataset",
    "save_hdf5",
    "save_minari",
    "save_npz",
    "to_replay_buffer",
]

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
OPTIONAL_KEYS = ("next_observations",)
#: Tolerance on the action bounds (float32 round-off of actions written at the bound).
ACTION_BOUND_TOLERANCE = 1e-5


class DatasetError(ValueError):
    """A dataset that cannot be used as it is; the message names the key and the row."""


def _space_to_json(space: spaces.Box | spaces.Discrete | None) -> str | None:
    if space is None:
        return None
    if isinstance(space, spaces.Discrete):
        return json.dumps({"type": "Discrete", "n": int(space.n), "start": int(space.start)})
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


def _first_bad_row(arr: np.ndarray) -> tuple[int, Any] | None:
    bad = ~np.isfinite(arr)
    if not bad.any():
        return None
    flat = bad.reshape(len(arr), -1)
    row = int(np.flatnonzero(flat.any(axis=1))[0])
    return row, arr[row]


@dataclass
class Dataset:
    """
    A D4RL-style offline dataset (see the module docstring). Construct it with :meth:`from_arrays` (validates) or
    :func:`load_dataset`.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminals: np.ndarray
    timeouts: np.ndarray
    next_observations: np.ndarray
    observation_space: spaces.Box | None = None
    action_space: spaces.Box | spaces.Discrete | None = None
    env_id: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_arrays(
        cls,
        data: dict[str, Any],
        observation_space: spaces.Box | None = None,
        action_space: spaces.Box | None = None,
        env_id: str | None = None,
        metadata: dict[str, Any] | None = None,
        source: str = "dataset",
    ) -> Dataset:
        """
        Validate a dict of arrays with the D4RL keys and build a dataset.

        :param data: ``observations``, ``actions``, ``rewards``, ``terminals``, ``timeouts`` and optionally
            ``next_observations``; extra keys are ignored
        :param observation_space: the env's observation space, if known (checked against the data)
        :param action_space: the env's action space, if known (actions must lie inside it)
        :param env_id: the gymnasium id of the env the data comes from, if known
        :param metadata: free-form information kept with the dataset
        :param source: a name for error messages (e.g. the file path)
        :raises DatasetError: on missing keys, disagreeing lengths, NaN/inf, actions outside the action space or an
            empty dataset, naming the key and row
        """
        if not isinstance(data, dict) and not hasattr(data, "keys"):
            raise DatasetError(
                f"{source}: expected a mapping of arrays with keys {list(REQUIRED_KEYS)}, got {type(data).__name__}"
            )
        missing = [k for k in REQUIRED_KEYS if k not in data]
        if missing:
            raise DatasetError(
                f"{source}: missing key(s) {missing}; a dataset needs {list(REQUIRED_KEYS)} "
                f"(and optionally {list(OPTIONAL_KEYS)}), found {sorted(data.keys())}"
            )
        obs = np.asarray(data["observations"])
        arrays = {
            "observations": obs,
            "actions": np.asarray(data["actions"]),
            "rewards": np.asarray(data["rewards"]).reshape(-1)
            if np.ndim(data["rewards"]) > 1
            else np.asarray(data["rewards"]),
            "terminals": np.asarray(data["terminals"]).reshape(-1)
            if np.ndim(data["terminals"]) > 1
            else np.asarray(data["terminals"]),
            "timeouts": np.asarray(data["timeouts"]).reshape(-1)
            if np.ndim(data["timeouts"]) > 1
            else np.asarray(data["timeouts"]),
        }
        has_next = "next_observations" in data and data["next_observations"] is not None
        if has_next:
            arrays["next_observations"] = np.asarray(data["next_observations"])
        n = len(obs)
        if n == 0:
            raise DatasetError(f"{source}: the dataset is empty (0 transitions)")
        for key, arr in arrays.items():
            if arr.ndim == 0 or len(arr) != n:
                raise DatasetError(
                    f"{source}: key {key!r} has {len(arr) if arr.ndim else 0} rows but 'observations' has {n}; "
                    "every key must have one row per transition"
                )
        for key in ("observations", "actions", "rewards", "next_observations"):
            if key not in arrays:
                continue
            arr = arrays[key]
            if not np.issubdtype(arr.dtype, np.number):
                raise DatasetError(f"{source}: key {key!r} must hold numbers, got dtype {arr.dtype}")
            bad = _first_bad_row(arr.astype(np.float64, copy=False))
            if bad is not None:
                raise DatasetError(f"{source}: key {key!r} has a NaN or infinite value at row {bad[0]}: {bad[1]!r}")
        if arrays["actions"].ndim == 1:
            arrays["actions"] = arrays["actions"][:, None]
        if has_next and arrays["next_observations"].shape[1:] != obs.shape[1:]:
            raise DatasetError(
                f"{source}: 'next_observations' rows have shape {arrays['next_observations'].shape[1:]}, "
                f"'observations' rows {obs.shape[1:]}"
            )

        terminals = arrays["terminals"].astype(bool)
        timeouts = arrays["timeouts"].astype(bool)
        if has_next:
            next_obs = arrays["next_observations"]
            keep = np.ones(n, dtype=bool)
        else:
            # Inside an episode the next observation is the next row; after a terminal it is never used.
            next_obs = np.empty_like(obs)
            next_obs[:-1] = obs[1:]
            next_obs[-1] = obs[-1]
            ends = terminals | timeouts
            next_obs[terminals] = obs[terminals]
            # A time-limit end, or the last row of an unfinished episode, has no next observation in the file.
            keep = ~timeouts.copy()
            if not ends[-1]:
                keep[-1] = False
            dropped = int((~keep).sum())
            if dropped:
                warnings.warn(
                    f"{source}: no 'next_observations' key, so {dropped} transition(s) that end an episode by time "
                    "limit (or end the file mid-episode) have no next observation and were dropped, as "
                    "d4rl.qlearning_dataset does; store 'next_observations' to keep them",
                    stacklevel=3,
                )
            # The episode cut at a dropped step now ends one step earlier, by time limit.
            prev_of_dropped = np.flatnonzero(~keep) - 1
            prev_of_dropped = prev_of_dropped[prev_of_dropped >= 0]
            prev_of_dropped = prev_of_dropped[keep[prev_of_dropped] & ~terminals[prev_of_dropped]]
            timeouts = timeouts.copy()
            timeouts[prev_of_dropped] = True
        dataset = cls(
            observations=obs[keep].astype(np.float32, copy=False),
            actions=arrays["actions"][keep].astype(np.float32, copy=False),
            rewards=arrays["rewards"][keep].astype(np.float32, copy=False),
            terminals=terminals[keep],
            timeouts=timeouts[keep] & ~terminals[keep],
            next_observations=next_obs[keep].astype(np.float32, copy=False),
            observation_space=observation_space,
            action_space=action_space,
            env_id=env_id,
            metadata=dict(metadata or {}),
        )
        if len(dataset) == 0:
            raise DatasetError(f"{source}: no transition is left once those without a next observation are dropped")
        dataset.check_spaces(observation_space, action_space, source=source)
        return dataset

    def __len__(self) -> int:
        return len(self.observations)

    def as_dict(self) -> dict[str, np.ndarray]:
        """The arrays under their D4RL keys."""
        return {
            "observations": self.observations,
            "actions": self.actions,
            "rewards": self.rewards,
            "terminals": self.terminals,
            "timeouts": self.timeouts,
            "next_observations": self.next_observations,
        }

    def episode_slices(self) -> Iterator[slice]:
        """Slices of consecutive transitions, one per episode (an unfinished tail counts as one)."""
        ends = np.flatnonzero(self.terminals | self.timeouts)
        start = 0
        for end in ends:
            yield slice(start, int(end) + 1)
            start = int(end) + 1
        if start < len(self):
            yield slice(start, len(self))

    def episode_returns(self) -> np.ndarray:
        """Undiscounted return of each episode."""
        return np.array([float(self.rewards[s].sum()) for s in self.episode_slices()])

    def infer_spaces(self) -> tuple[spaces.Box, spaces.Box | spaces.Discrete]:
        """The stored spaces, or Boxes spanning the data where none is stored."""
        obs_space = self.observation_space or spaces.Box(-np.inf, np.inf, self.observations.shape[1:], np.float32)
        act_space = self.action_space
        if act_space is None:
            low, high = self.actions.min(axis=0), self.actions.max(axis=0)
            act_space = spaces.Box(np.minimum(low, -1.0), np.maximum(high, 1.0), dtype=np.float32)
        return obs_space, act_space

    def check_spaces(
        self, observation_space: spaces.Space | None, action_space: spaces.Space | None, source: str = "dataset"
    ) -> None:
        """
        Check the data against an env's spaces.

        :raises DatasetError: when shapes disagree or an action lies outside ``action_space``, naming the row
        """
        if observation_space is not None:
            if not isinstance(observation_space, spaces.Box):
                raise DatasetError(f"{source}: only Box observation spaces are supported offline, got {observation_space!r}")
            if self.observations.shape[1:] != observation_space.shape:
                raise DatasetError(
                    f"{source}: observations have shape {self.observations.shape[1:]} but the env's observation space "
                    f"is {observation_space!r}"
                )
        if isinstance(action_space, spaces.Discrete):
            if self.actions.shape[1:] != (1,):
                raise DatasetError(
                    f"{source}: actions have shape {self.actions.shape[1:]} but a Discrete action space takes one index "
                    f"per row, {action_space!r}"
                )
            index = self.actions[:, 0]
            start, n = int(action_space.start), int(action_space.n)
            invalid = (index != np.round(index)) | (index < start) | (index >= start + n)
            if invalid.any():
                row = int(np.flatnonzero(invalid)[0])
                raise DatasetError(
                    f"{source}: key 'actions' row {row} = {float(self.actions[row, 0]):g} is not an action of {action_space!r} "
                    f"(integers {start}..{start + n - 1}; {int(invalid.sum())} rows are not)"
                )
        elif action_space is not None:
            if not isinstance(action_space, spaces.Box):
                raise DatasetError(
                    f"{source}: only Box and Discrete action spaces are supported offline, got {action_space!r}"
                )
            if self.actions.shape[1:] != action_space.shape:
                raise DatasetError(
                    f"{source}: actions have shape {self.actions.shape[1:]} but the env's action space is {action_space!r}"
                )
            outside = (self.actions < action_space.low - ACTION_BOUND_TOLERANCE) | (
                self.actions > action_space.high + ACTION_BOUND_TOLERANCE
            )
            if outside.any():
                row = int(np.flatnonzero(outside.any(axis=1))[0])
                raise DatasetError(
                    f"{source}: key 'actions' row {row} = {self.actions[row].tolist()} lies outside the action space "
                    f"{action_space!r} ({int(outside.any(axis=1).sum())} rows do)"
                )

    def concatenate(self, *others: Dataset) -> Dataset:
        """This dataset followed by ``others`` (e.g. medium + expert = medium-expert)."""
        parts = [self, *others]
        for other in others:
            if (
                other.observations.shape[1:] != self.observations.shape[1:]
                or other.actions.shape[1:] != self.actions.shape[1:]
            ):
                raise DatasetError("cannot concatenate datasets whose observation or action shapes differ")
        # The last episode of each part ends where the part ends.
        arrays = {key: np.concatenate([p.as_dict()[key] for p in parts]) for key in self.as_dict()}
        offset = 0
        for p in parts[:-1]:
            offset += len(p)
            if not (arrays["terminals"][offset - 1] or arrays["timeouts"][offset - 1]):
                arrays["timeouts"][offset - 1] = True
        return Dataset(
            **arrays,
            observation_space=self.observation_space,
            action_space=self.action_space,
            env_id=self.env_id,
            metadata={"parts": [p.metadata for p in parts]},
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
    np.savez_compressed(tmp, _meta=np.array(meta), **dataset.as_dict())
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
        except Exception as e:  # noqa: BLE001  (minari raises several types for an unknown id)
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
            actions = act_space.low + 0.5 * (stored + 1.0) * (act_space.high - act_space.low)
        elif isinstance(act_space, spaces.Discrete):
            actions = stored.reshape(-1, 1)  # SB3 stores the index itself
        else:
            raise DatasetError(f"{source}: only Box and Discrete action spaces are supported offline, got {act_space!r}")
        if hasattr(buffer, "terminations_at"):
            terminals = buffer.terminations_at(order, envs).astype(bool)
            timeouts = buffer.timeouts_at(order, envs).astype(bool)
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
        buffer.actions[:n, 0] = 2.0 * (dataset.actions - act_space.low) / (act_space.high - act_space.low) - 1.0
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
    except Exception as e:  # noqa: BLE001  (pickle raises many types on a corrupt file)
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
