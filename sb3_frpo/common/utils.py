"""Helpers shared by the algorithms and the tools: argument checks, observation batching, optional imports."""

from __future__ import annotations

import importlib
import math
from types import ModuleType, SimpleNamespace
from typing import Any, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import PyTorchObs

__all__ = [
    "PRECISIONS",
    "check_action_space",
    "check_finite_scalar",
    "concat_obs",
    "optional_import",
    "resolve_precision",
    "scale_action",
    "unscale_action",
]

#: ``precision`` values: float32 everywhere, bfloat16 matrix products (float32 weights, optimizer state and losses),
#: or ``"auto"``: bf16 where the device has native bfloat16, float32 elsewhere (resolved on the machine that runs it).
PRECISIONS = ("float32", "bf16", "auto")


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


def scale_action(action_space: spaces.Box, action: np.ndarray) -> np.ndarray:
    """``[low, high] -> [-1, 1]``: SB3's own ``BasePolicy.scale_action``, for a Box space without a policy."""
    from stable_baselines3.common.policies import BasePolicy

    return BasePolicy.scale_action(cast(Any, SimpleNamespace(action_space=action_space)), action)


def unscale_action(action_space: spaces.Box, scaled_action: np.ndarray) -> np.ndarray:
    """``[-1, 1] -> [low, high]``: SB3's own ``BasePolicy.unscale_action``, for a Box space without a policy."""
    from stable_baselines3.common.policies import BasePolicy

    return BasePolicy.unscale_action(cast(Any, SimpleNamespace(action_space=action_space)), scaled_action)


def concat_obs(first: PyTorchObs, second: PyTorchObs) -> PyTorchObs:
    """Stack two batches of (possibly Dict) observations along the batch axis, for one forward pass."""
    if isinstance(first, dict):
        assert isinstance(second, dict)
        return {key: th.cat([first[key], second[key]], dim=0) for key in first}
    assert isinstance(second, th.Tensor)
    return th.cat([first, second], dim=0)


def native_bf16(device: th.device) -> bool:
    """Whether ``device`` computes bfloat16 matrix products natively (AVX512-BF16 or AMX on a CPU; CUDA's check)."""
    if device.type == "cuda":
        return bool(th.cuda.is_bf16_supported())
    if device.type == "cpu":
        amx = getattr(th.cpu, "_is_amx_tile_supported", lambda: False)
        avx512_bf16 = getattr(th.cpu, "_is_avx512_bf16_supported", lambda: False)
        return bool(amx() or avx512_bf16())
    return False


def resolve_precision(precision: str, device: th.device, algo: str) -> str:
    """
    Check ``precision`` and fall back to float32, with a warning that says why, where ``device`` has no native
    bfloat16 (emulated bfloat16 would be slower than float32, not faster); ``"auto"`` picks bf16 where it is native
    and float32 elsewhere, without a warning. Returns what is used: ``"float32"`` or ``"bf16"``.
    """
    if precision not in PRECISIONS:
        raise ValueError(f"unknown precision {precision!r} for {algo}; choose one of {list(PRECISIONS)}")
    if precision == "auto":
        return "bf16" if native_bf16(device) else "float32"
    if precision == "bf16" and not native_bf16(device):
        import warnings

        warnings.warn(
            f"{algo}(precision='bf16'): {device} has no native bfloat16 (AVX512-BF16/AMX, or a CUDA device that "
            "supports it), so it computes in float32",
            stacklevel=3,
        )
        return "float32"
    return precision
