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
        self._keys: tuple[str, ...] = ()
        self._sum: th.Tensor | None = None
        self._max_keys: tuple[str, ...] = ()
        self._max: th.Tensor | None = None
        self.count = 0

    def add(self, **values: th.Tensor) -> None:
        """
        Accumulate one gradient step's values, the same keys at every step: the mean is logged, except for keys
        ending in ``_max``, whose maximum is logged.
        """
        means = {k: v for k, v in values.items() if not k.endswith("_max")}
        maxima = {k: v for k, v in values.items() if k.endswith("_max")}
        stacked = th.stack([v.detach().float().reshape(()) for v in means.values()])
        if self._sum is None:
            self._keys, self._sum = tuple(means), stacked
        else:
            if tuple(means) != self._keys:
                raise KeyError(f"TrainStats.add got keys {tuple(means)}, expected {self._keys}")
            self._sum = self._sum + stacked
        if maxima:
            stacked_max = th.stack([v.detach().float().reshape(()) for v in maxima.values()])
            if self._max is None:
                self._max_keys, self._max = tuple(maxima), stacked_max
            else:
                self._max = th.maximum(self._max, stacked_max)
        self.count += 1

    def read(self) -> dict[str, float]:
        """Means and maxima since the last reset, as floats (one device-to-host copy)."""
        if self.count == 0 or self._sum is None:
            return {}
        parts = [self._sum / self.count] + ([self._max] if self._max is not None else [])
        values = th.cat(parts).cpu().tolist()
        return dict(zip(self._keys + (self._max_keys if self._max is not None else ()), values, strict=False))

    def check_finite(self, step: int) -> None:
        """
        Raise :class:`NonFiniteTrainingError` naming the quantities that are NaN or infinite since the last reset
        (one device-to-host read).
        """
        if self._sum is None:
            return
        values = th.cat([self._sum] + ([self._max] if self._max is not None else []))
        if bool(th.isfinite(values).all()):
            return
        keys = self._keys + (self._max_keys if self._max is not None else ())
        bad = [k for k, v in zip(keys, values.cpu().tolist(), strict=False) if not math.isfinite(v)]
        raise NonFiniteTrainingError(
            f"training stopped at gradient step {step}: non-finite "
            + ", ".join(f"train/{k}" for k in bad)
            + "; the model was not updated further (lower the learning rate, check the rewards' scale, or set max_weight)"
        )

    def reset(self) -> None:
        self._sum = self._max = None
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
