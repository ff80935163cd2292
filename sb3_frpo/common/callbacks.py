"""
The callback side of the λ controller.

Eq. (31) moves λ at every gradient step, inside ``train()``, where SB3 calls no callback, and λ must be saved with the
model, which a callback is not: so the controller lives on the model (``model.lambda_controller``, saved by its
``state_dict``), not in a callback. What a callback can do is what users who think in callbacks want from one:
**schedule** the controller's hyperparameters over training (C_target, β, or any other attribute a controller of
theirs has) and **log** λ. :class:`LambdaControllerSchedule` does both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

__all__ = ["LambdaControllerSchedule"]


class LambdaControllerSchedule(BaseCallback):
    """
    Set hyperparameters of the model's λ controller from schedules of SB3's kind (functions of the progress
    remaining, 1 at the start of ``learn`` and 0 at its end, e.g. ``stable_baselines3.common.utils.get_linear_fn``),
    and log λ and each scheduled value (``train/lambda``, ``train/<name>``).

    The values are set every ``update_every`` env steps (and at the start). With ``compile_update=True`` each new value
    of a hyperparameter that the compiled step reads as a constant compiles the step again (tens of seconds): keep
    ``update_every`` large there, or use a schedule with few distinct values.

    :param schedules: the controller's attribute names (for :class:`~sb3_frpo.ClipRatioController`:
        ``"target_clip_ratio"``, ``"lambda_lr"``), each with a schedule or a constant
    :param update_every: env steps between two settings
    :param verbose: SB3's verbosity
    """

    def __init__(
        self,
        schedules: dict[str, Callable[[float], float] | float],
        update_every: int = 1000,
        verbose: int = 0,
    ):
        super().__init__(verbose)
        if not isinstance(schedules, dict) or not schedules:
            raise ValueError(f"schedules must be a non-empty dict of attribute name -> schedule, got {schedules!r}")
        if type(update_every) is not int or update_every < 1:
            raise ValueError(f"update_every must be a positive integer, got {update_every!r}")
        self.schedules = {name: value if callable(value) else _constant(float(value)) for name, value in schedules.items()}
        self.update_every = update_every
        self._last_update = -1

    def _init_callback(self) -> None:
        controller = getattr(self.model, "lambda_controller", None)
        if controller is None:
            raise TypeError(f"LambdaControllerSchedule needs an FRPO or OfflineFRPO model, got {type(self.model).__name__}")
        allowed = sorted(
            name for name, value in vars(controller).items() if isinstance(value, float) and not name.startswith("_")
        )
        unknown = sorted(set(self.schedules) - set(allowed))
        if unknown:
            raise ValueError(
                f"{type(controller).__name__} has no hyperparameter {', '.join(map(repr, unknown))}; it has {allowed}"
            )
        self._last_update = -1

    def _apply(self) -> None:
        controller: Any = getattr(self.model, "lambda_controller")  # noqa: B009  (an FRPO model: checked at init)
        progress = float(self.model._current_progress_remaining)
        for name, schedule in self.schedules.items():
            value = float(schedule(progress))
            if not math.isfinite(value):
                raise ValueError(f"the schedule of {name!r} gave {value!r} at progress remaining {progress:.3f}")
            arguments = controller.get_constructor_parameters()
            if name in arguments:  # the controller's own checks, on the new value (e.g. C_target in (0, 1))
                type(controller)(**{**arguments, name: value})
            setattr(controller, name, value)
            self.logger.record(f"train/{name}", value)
        self._last_update = self.num_timesteps

    def _on_training_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        if self.num_timesteps - self._last_update >= self.update_every:
            self._apply()
        return True

    def _on_rollout_end(self) -> None:
        # λ is read from the device once per rollout (not at every env step)
        model: Any = self.model
        self.logger.record("train/lambda", float(model.lambda_controller.lambda_))


def _constant(value: float) -> Callable[[float], float]:
    def schedule(_: float) -> float:
        return value

    return schedule
