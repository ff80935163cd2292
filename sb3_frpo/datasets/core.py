"""
Offline datasets: one flat D4RL-style container and the validation that names the bad key and row (the readers and
writers of HDF5, NPZ, Minari and SB3 replay buffers are in :mod:`sb3_frpo.datasets.formats`).

A dataset is a sequence of transitions in episode order with the D4RL keys:

- ``observations`` ``(N, *obs_shape)``, ``actions`` ``(N, act_dim)`` (in the env's action units),
  ``rewards`` ``(N,)``, ``terminals`` ``(N,)`` (the episode ended in a terminal state),
  ``timeouts`` ``(N,)`` (the episode was cut by a time limit; its last next observation bootstraps);
- ``next_observations`` ``(N, *obs_shape)``, optional in files: where it is missing it is ``observations[i + 1]``
  inside an episode. The last transition of a time-limited episode then has no next observation; such transitions
  are dropped with a warning that counts them, as ``d4rl.qlearning_dataset`` does.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium import spaces

__all__ = ["OPTIONAL_KEYS", "REQUIRED_KEYS", "Dataset", "DatasetError"]

REQUIRED_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
OPTIONAL_KEYS = ("next_observations",)
#: Tolerance on the action bounds (float32 round-off of actions written at the bound).
ACTION_BOUND_TOLERANCE = 1e-5


class DatasetError(ValueError):
    """A dataset that cannot be used as it is; the message names the key and the row."""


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
    observation_space: spaces.Space | None = None
    action_space: spaces.Space | None = None
    env_id: str | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_arrays(
        cls,
        data: dict[str, Any],
        observation_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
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
        arrays, has_next = _validated_arrays(data, source)
        obs = arrays["observations"]
        terminals = arrays["terminals"].astype(bool)
        timeouts = arrays["timeouts"].astype(bool)
        if has_next:
            next_obs, keep = arrays["next_observations"], np.ones(len(obs), dtype=bool)
        else:
            next_obs, keep, timeouts = _infer_next_observations(obs, terminals, timeouts, source)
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

    def infer_spaces(self) -> tuple[spaces.Space, spaces.Space]:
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
                    f"{source}: key 'actions' row {row} = {float(self.actions[row, 0]):g} "
                    f"is not an action of {action_space!r} "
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


def _validated_arrays(data: Any, source: str) -> tuple[dict[str, np.ndarray], bool]:
    """
    The D4RL keys of ``data`` as arrays (1-D rewards, terminals and timeouts; 2-D actions), checked: every required
    key present, one row per transition, numbers without NaN/inf, next observations shaped like the observations.

    :return: the arrays and whether ``next_observations`` was given
    :raises DatasetError: naming the key (and row) at fault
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
    arrays = {"observations": obs, "actions": np.asarray(data["actions"])}
    for key in ("rewards", "terminals", "timeouts"):
        arrays[key] = np.asarray(data[key]).reshape(-1) if np.ndim(data[key]) > 1 else np.asarray(data[key])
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
    return arrays, has_next


def _infer_next_observations(
    obs: np.ndarray, terminals: np.ndarray, timeouts: np.ndarray, source: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Next observations where a file has none: inside an episode the next row (after a terminal it is never used).
    A time-limit end, or the last row of an unfinished episode, has no next observation: such transitions are
    dropped with a warning that counts them (as ``d4rl.qlearning_dataset``), and the episode cut there ends one step
    earlier, by time limit.

    :return: the next observations, the rows kept, and the timeouts with those earlier ends marked
    """
    next_obs = np.empty_like(obs)
    next_obs[:-1] = obs[1:]
    next_obs[-1] = obs[-1]
    ends = terminals | timeouts
    next_obs[terminals] = obs[terminals]
    keep = ~timeouts.copy()
    if not ends[-1]:
        keep[-1] = False
    dropped = int((~keep).sum())
    if dropped:
        warnings.warn(
            f"{source}: no 'next_observations' key, so {dropped} transition(s) that end an episode by time "
            "limit (or end the file mid-episode) have no next observation and were dropped, as "
            "d4rl.qlearning_dataset does; store 'next_observations' to keep them",
            stacklevel=4,
        )
    prev_of_dropped = np.flatnonzero(~keep) - 1
    prev_of_dropped = prev_of_dropped[prev_of_dropped >= 0]
    prev_of_dropped = prev_of_dropped[keep[prev_of_dropped] & ~terminals[prev_of_dropped]]
    timeouts = timeouts.copy()
    timeouts[prev_of_dropped] = True
    return next_obs, keep, timeouts
