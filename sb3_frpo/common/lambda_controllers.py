"""
λ controllers: the single owner of the scalar λ of Algorithm 1 (the dual variable of the normalization constraint,
Sec. 3.5), called at every gradient step with the mini-batch's clipping ratio C (line 11).

The default, :class:`ClipRatioController`, moves λ by Eq. (31) so that C approaches C_target, with the sign rule of
Sec. 3.5. :class:`FixedLambda` keeps λ constant. A user's controller subclasses :class:`LambdaController`.

A controller holds λ (a 0-dim tensor on the model's device), its own hyperparameters, and the sign of the update,
computed once from the divergence by :meth:`~LambdaController.setup`. The model reads everything from it (no copies)
and saves it the way SB3 saves a policy: the class and constructor arguments
(:meth:`~LambdaController.get_constructor_parameters`) with the model's attributes, the state (λ) once, through
:meth:`~LambdaController.state_dict` (SB3's ``_get_torch_save_params`` path).
"""

from __future__ import annotations

import inspect
from typing import Any

import torch as th

from sb3_frpo.common.objectives import lambda_update
from sb3_frpo.common.utils import check_finite_scalar
from sb3_frpo.divergences import Divergence, lambda_sign

__all__ = ["PAPER_LAMBDA_LR", "PAPER_TARGET_CLIP_RATIO", "ClipRatioController", "FixedLambda", "LambdaController"]

#: C_target and β of Eq. (31), the paper's online values: the replay step's λ controller's defaults
PAPER_TARGET_CLIP_RATIO = 0.15
PAPER_LAMBDA_LR = 0.1


class LambdaController:
    """
    Base class of a λ controller.

    The model calls :meth:`setup` once when it is built (and again after ``load``), reads :attr:`lambda_` to form
    ``y = (A - λ)/τ``, then at every gradient step asks :meth:`next_lambda` for the λ the batch's clipping ratio
    gives and applies it after the step (:meth:`update` does both). λ is a 0-dim tensor on the model's device, so the
    update never synchronizes with the host.

    :param lambda_init: initial λ
    """

    def __init__(self, lambda_init: float = 0.0):
        check_finite_scalar("lambda_init", lambda_init)
        self.lambda_init = float(lambda_init)
        self.lambda_ = th.tensor(self.lambda_init)
        self.sign = 0

    def setup(self, divergence: Divergence, device: th.device | str = "cpu") -> None:
        """
        Bind to the divergence (the side its domain clips on sets the sign of Sec. 3.5, once) and move λ to ``device``.

        :param divergence: the model's divergence
        :param device: the model's device
        """
        self.sign = lambda_sign(divergence.domain)
        self.lambda_ = self.lambda_.to(device)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.next_lambda is LambdaController.next_lambda and cls.update is LambdaController.update:
            raise TypeError(f"{cls.__name__} must implement next_lambda (or update, the older hook)")

    def next_lambda(self, clip_ratio: th.Tensor) -> th.Tensor:
        """
        The λ of the next gradient step given the mini-batch's clipping ratio (Algorithm 1, line 11), *without*
        changing this controller: the model applies it after the step (its losses are pure). Override this; a
        controller written for the older hook, :meth:`update` alone, is called on a saved λ, which is then restored.

        :param clip_ratio: C of the mini-batch, a 0-dim tensor
        :return: the new λ
        """
        saved = self.lambda_
        try:
            return self.update(clip_ratio)
        finally:
            self.lambda_ = saved

    def update(self, clip_ratio: th.Tensor) -> th.Tensor:
        """
        Move λ: :meth:`next_lambda`, kept in :attr:`lambda_`.

        :param clip_ratio: C of the mini-batch, a 0-dim tensor
        :return: the new λ (also kept in :attr:`lambda_`)
        """
        self.lambda_ = self.next_lambda(clip_ratio)
        return self.lambda_

    def get_constructor_parameters(self) -> dict[str, Any]:
        """
        The arguments that rebuild this controller (what ``load`` calls its class with before restoring
        :meth:`state_dict`): by default every ``__init__`` parameter, read from the attribute of the same name. A
        controller that stores an argument under another name overrides this.
        """
        params = {}
        for name in list(inspect.signature(type(self).__init__).parameters)[1:]:
            if not hasattr(self, name):
                raise TypeError(
                    f"{type(self).__name__} keeps its __init__ argument {name!r} under another name: override "
                    "get_constructor_parameters() to return the arguments that rebuild it"
                )
            params[name] = getattr(self, name)
        return params

    def state_dict(self) -> dict[str, th.Tensor]:
        """The controller's state, λ (on the CPU)."""
        return {"lambda_": self.lambda_.detach().cpu().clone()}

    def load_state_dict(self, state: dict[str, th.Tensor], strict: bool = True) -> None:
        """
        Restore :meth:`state_dict` (λ moves to the device λ is on now).

        :param state: a :meth:`state_dict`
        :param strict: raise when ``state`` has other keys than :meth:`state_dict`'s, or lacks one
        """
        expected = set(self.state_dict())
        if strict and set(state) != expected:
            raise KeyError(f"{type(self).__name__}.load_state_dict: expected keys {sorted(expected)}, got {sorted(state)}")
        if "lambda_" in state:
            self.lambda_ = state["lambda_"].to(self.lambda_.device)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(lambda_={float(self.lambda_):.4g})"


class ClipRatioController(LambdaController):
    """
    Eq. (31): ``λ ← λ ± β·(C - C_target)/C_target``, plus where the divergence's domain has an upper bound and minus
    where it has a lower bound (Sec. 3.5). For KL, whose domain clips nothing, the sign is 0 and λ stays at
    ``lambda_init``: the paper uses no C_target for KL, and a constant λ only rescales every weight by ``e^(-λ/τ)``.

    :param target_clip_ratio: C_target in (0, 1); the paper uses 0.15 online and offline
    :param lambda_lr: β > 0 of Eq. (31); the paper uses 0.1
    :param lambda_init: initial λ
    """

    def __init__(self, target_clip_ratio: float = 0.15, lambda_lr: float = 0.1, lambda_init: float = 0.0):
        super().__init__(lambda_init)
        check_finite_scalar("target_clip_ratio", target_clip_ratio, 0.0, 1.0)
        check_finite_scalar("lambda_lr", lambda_lr, 0.0)
        self.target_clip_ratio = float(target_clip_ratio)
        self.lambda_lr = float(lambda_lr)

    def next_lambda(self, clip_ratio: th.Tensor) -> th.Tensor:
        return lambda_update(self.lambda_, clip_ratio, self.target_clip_ratio, self.lambda_lr, self.sign)  # Eq. (31)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(target_clip_ratio={self.target_clip_ratio:g}, lambda_lr={self.lambda_lr:g}, "
            f"lambda_={float(self.lambda_):.4g})"
        )


class FixedLambda(LambdaController):
    """
    Keep λ constant at ``value`` (an ablation of Eq. 31, or KL as in AWR).

    :param value: the constant λ
    """

    def __init__(self, value: float = 0.0):
        super().__init__(value)

    def get_constructor_parameters(self) -> dict[str, Any]:
        return {"value": self.lambda_init}

    def next_lambda(self, clip_ratio: th.Tensor) -> th.Tensor:
        return self.lambda_
