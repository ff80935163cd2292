"""Helpers shared by the algorithms and the tools: argument checks, observation batching, optional imports."""

from __future__ import annotations

import importlib
import math
from types import ModuleType

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs

__all__ = ["check_action_space", "check_finite_scalar", "concat_obs", "optional_import"]


def optional_import(module: str, extra: str) -> ModuleType:
    """
    Import ``module``, which only an optional feature needs; when it is missing, raise an ImportError that names the
    extra that installs it (``pip install "sb3-frpo[extra]"``).

    :param module: dotted module name, e.g. ``"rl_zoo3.train"``
    :param extra: the ``setup.cfg`` extra that provides it (``zoo``, ``minari``, ``benchmarks``, ...)
    """
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ImportError(
            f"{module!r} is needed for this feature but could not be imported ({e}); "
            f'install it with: pip install "sb3-frpo[{extra}]"'
        ) from e


def check_finite_scalar(name: str, value: float, low: float = -math.inf, high: float = math.inf) -> None:
    """Raise a ValueError naming ``name`` unless ``low < value < high`` and finite."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if not low < value < high:
        raise ValueError(f"{name} must lie in ({low:g}, {high:g}), got {value!r}")


def check_action_space(action_space: spaces.Space | None, algo: str, supported: tuple[type[spaces.Space], ...]) -> None:
    """
    Raise a TypeError naming the supported spaces unless ``action_space`` is one of them, and a ValueError for a Box
    with an infinite bound (the Gaussian policy scales actions to ``[-1, 1]``).

    :param action_space: the space to check (``None``: nothing to check yet)
    :param algo: the algorithm's name, for the message
    :param supported: the algorithm's ``supported_action_spaces``
    """
    if action_space is None:
        return
    if not isinstance(action_space, supported):
        if supported == (spaces.Box,):
            raise TypeError(
                f"{algo} supports only continuous actions (gymnasium.spaces.Box), got {action_space!r}; "
                "for discrete actions use an SB3 algorithm such as DQN or PPO"
            )
        names = " and ".join(f"gymnasium.spaces.{cls.__name__}" for cls in supported)
        raise TypeError(f"{algo} supports only {names} action spaces, got {action_space!r}")
    if isinstance(action_space, spaces.Discrete) and int(action_space.start) != 0:
        raise ValueError(f"{algo} needs a Discrete action space that starts at 0, got {action_space!r}")
    if isinstance(action_space, spaces.Box) and not (
        np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))
    ):
        raise ValueError(
            f"{algo} needs a bounded action space (finite low and high) to scale actions to [-1, 1], got {action_space!r}"
        )


def concat_obs(first: PyTorchObs, second: PyTorchObs) -> PyTorchObs:
    """Stack two batches of (possibly Dict) observations along the batch axis, for one forward pass."""
    if isinstance(first, dict):
        assert isinstance(second, dict)
        return {key: th.cat([first[key], second[key]], dim=0) for key in first}
    assert isinstance(second, th.Tensor)
    return th.cat([first, second], dim=0)
