"""Training statistics kept on the device and read once per log dump (no host synchronization per gradient step)."""

from __future__ import annotations

import math

import torch as th
from stable_baselines3.common.logger import Logger


class NonFiniteTrainingError(FloatingPointError):
    """A trained quantity became NaN or infinite; raised instead of silently corrupting the model."""


class TrainStats:
    """
    Running sums (and maxima) of 0-dim tensors since the last :meth:`record`.

    ``add(actor_loss=t, ...)`` accumulates on the tensors' device; :meth:`record` moves everything to the host in one
    transfer, writes the means (and maxima) to an SB3 logger and starts again.
    """

    def __init__(self) -> None:
        self._sums: dict[str, th.Tensor] = {}
        self._maxes: dict[str, th.Tensor] = {}
        self.count = 0

    def add(self, **values: th.Tensor) -> None:
        """Accumulate one gradient step's values (their mean is logged)."""
        for key, value in values.items():
            value = value.detach().float()
            self._sums[key] = self._sums[key] + value if key in self._sums else value.clone()
        self.count += 1

    def add_max(self, **values: th.Tensor) -> None:
        """Accumulate values whose maximum is logged."""
        for key, value in values.items():
            value = value.detach().float()
            self._maxes[key] = th.maximum(self._maxes[key], value) if key in self._maxes else value.clone()

    def read(self) -> dict[str, float]:
        """Means and maxima since the last reset, as floats (one device-to-host copy)."""
        if self.count == 0:
            return {}
        keys = list(self._sums) + list(self._maxes)
        stacked = th.stack([*(s / self.count for s in self._sums.values()), *self._maxes.values()]).cpu().tolist()
        return dict(zip(keys, stacked))

    def reset(self) -> None:
        self._sums.clear()
        self._maxes.clear()
        self.count = 0

    def record(self, logger: Logger, prefix: str = "train/", step: int | None = None) -> dict[str, float]:
        """
        Write the means and maxima to ``logger`` under ``prefix`` and reset.

        :raises NonFiniteTrainingError: when a logged quantity is NaN or infinite, naming it
        """
        values = self.read()
        self.reset()
        for key, value in values.items():
            logger.record(prefix + key, value)
        bad = [key for key, value in values.items() if not math.isfinite(value)]
        if bad:
            where = "" if step is None else f" by gradient step {step}"
            raise NonFiniteTrainingError(
                f"non-finite training quantities{where}: " + ", ".join(f"{prefix}{k}={values[k]}" for k in bad)
            )
        return values
