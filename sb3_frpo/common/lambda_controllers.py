"""
λ controllers: the objects FRPO calls at every gradient step with the mini-batch's clipping ratio C
(Algorithm 1, line 11).

The default, :class:`ClipRatioController`, moves λ by Eq. (31) so that C approaches C_target, with the sign rule of
Sec. 3.5. :class:`FixedLambda` keeps λ constant. A user's controller subclasses :class:`LambdaController`.
Controllers live on the model, so their state is pickled with it by ``save`` and restored by ``load``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import torch as th

from sb3_frpo.common.divergences import Divergence, lambda_sign
from sb3_frpo.common.objectives import check_finite_scalar, lambda_update

__all__ = ["ClipRatioController", "FixedLambda", "LambdaController"]


class LambdaController(ABC):
    """
    Base class of a λ controller.

    FRPO calls :meth:`setup` once when the model is built (and again after ``load``), reads :attr:`lambda_` to form
    ``y = (A - λ)/τ``, then calls :meth:`update` with the batch's clipping ratio at every gradient step. λ is a 0-dim
    tensor on the model's device, so the update never synchronizes with the host.

    :param lambda_init: initial λ
    """

    def __init__(self, lambda_init: float = 0.0):
        check_finite_scalar("lambda_init", lambda_init)
        self.lambda_init = float(lambda_init)
        self.lambda_ = th.tensor(self.lambda_init)
        self.sign = 0

    def setup(self, divergence: Divergence, device: th.device | str = "cpu") -> None:
        """
        Bind to the divergence (its clipping side sets the sign of Sec. 3.5) and move λ to ``device``.

        :param divergence: the model's divergence
        :param device: the model's device
        """
        self.sign = lambda_sign(divergence.domain)
        self.lambda_ = self.lambda_.to(device)

    @abstractmethod
    def update(self, clip_ratio: th.Tensor) -> th.Tensor:
        """
        Called at every gradient step (Algorithm 1, line 11).

        :param clip_ratio: C of the mini-batch, a 0-dim tensor
        :return: the new λ (also kept in :attr:`lambda_`)
        """

    def state_dict(self) -> dict[str, Any]:
        """State to save (a copy)."""
        return {"lambda_": self.lambda_.detach().cpu().clone(), "sign": self.sign}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`."""
        self.lambda_ = state["lambda_"].to(self.lambda_.device)
        self.sign = state["sign"]

    def __getstate__(self) -> dict[str, Any]:
        # Pickle λ on the CPU, so a model saved on a GPU loads anywhere.
        state = self.__dict__.copy()
        state["lambda_"] = self.lambda_.detach().cpu()
        return state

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

    def update(self, clip_ratio: th.Tensor) -> th.Tensor:
        self.lambda_ = lambda_update(self.lambda_, clip_ratio, self.target_clip_ratio, self.lambda_lr, self.sign)
        return self.lambda_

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

    def update(self, clip_ratio: th.Tensor) -> th.Tensor:
        return self.lambda_
