"""
f-divergences for fRPO (Table 1 of the paper) and the α-family that contains them.

Each divergence is a small object with the same verbs, all acting element-wise on torch tensors:

- ``f(x)``: the generator, convex with ``f(1) = 0`` (Eq. 8);
- ``f_prime(x)``: its derivative ``f'``;
- ``conjugate(y)``: the convex conjugate ``f*(y) = sup_x x·y − f(x)``;
- ``conjugate_prime(y)``: ``(f*)'(y) = (f')^{-1}(y)``, the ratio ``π*/π_k`` of Eq. (22) and the regression
  weight of Eq. (27);
- ``domain``: the open interval ``(low, high)`` of ``y`` where ``(f*)'`` is valid (``dom f*`` in Table 1),
  with ``±inf`` where it is unbounded.

Built-in divergences are found by name with :func:`get_divergence`, so yaml files and saved models can carry a
plain string. A user's own divergence subclasses :class:`Divergence` and implements the five members.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import torch as th

__all__ = [
    "ALIASES",
    "DIVERGENCES",
    "KL",
    "AlphaDivergence",
    "Divergence",
    "Hellinger",
    "Neyman",
    "Pearson",
    "ReverseKL",
    "available_divergences",
    "domain_clip_side",
    "get_divergence",
    "lambda_sign",
]

#: Members a divergence must provide to be used by FRPO.
REQUIRED_MEMBERS = ("f", "f_prime", "conjugate", "conjugate_prime", "domain")


def domain_clip_side(domain: tuple[float, float]) -> str | None:
    """
    Which bound of a domain clips ``y`` (Sec. 3.5, Algorithm 1 line 10).

    :param domain: ``(low, high)`` with ``±inf`` for an open side
    :return: ``"upper"`` (reverse KL, Neyman, Hellinger), ``"lower"`` (Pearson), or ``None`` when ``y`` ranges over
        all reals (KL: nothing clips)
    """
    low, high = domain
    if math.isfinite(low) and math.isfinite(high):
        raise ValueError(f"a domain bounded on both sides {domain} is not supported: Sec. 3.5 clips on one side")
    if math.isfinite(high):
        return "upper"
    if math.isfinite(low):
        return "lower"
    return None


def lambda_sign(domain: tuple[float, float]) -> int:
    """
    Sign of the λ update of Eq. (31), Sec. 3.5: ``+1`` where the domain has an upper bound (raising λ lowers
    ``y = (A - λ)/τ``, so fewer samples clip), ``-1`` where it has a lower bound (Pearson: the sign is flipped),
    and ``0`` where nothing can clip (KL: λ stays where it was initialized).
    """
    return {"upper": 1, "lower": -1, None: 0}[domain_clip_side(domain)]


class Divergence(ABC):
    """
    Base class of an f-divergence ``D_f(p || q) = E_q[f(p/q)]`` (Eq. 8).

    Subclasses implement :meth:`f`, :meth:`f_prime`, :meth:`conjugate`, :meth:`conjugate_prime` and the
    :attr:`domain` property. Everything else (which side clips, the sign of the λ update) is derived from
    :attr:`domain`.
    """

    #: Registry name (``None`` for user classes that are not registered).
    name: ClassVar[str | None] = None

    @abstractmethod
    def f(self, x: th.Tensor) -> th.Tensor:
        """Generator ``f(x)``, ``x > 0``."""

    @abstractmethod
    def f_prime(self, x: th.Tensor) -> th.Tensor:
        """Derivative ``f'(x)``."""

    @abstractmethod
    def conjugate(self, y: th.Tensor) -> th.Tensor:
        """Convex conjugate ``f*(y)``, valid for ``y`` in :attr:`domain`."""

    @abstractmethod
    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        """``(f*)'(y)``: the weight of Eq. (27), valid for ``y`` in :attr:`domain`."""

    @property
    @abstractmethod
    def domain(self) -> tuple[float, float]:
        """Open interval ``(low, high)`` of ``y`` where ``(f*)'`` is defined; ``±math.inf`` where unbounded."""

    @property
    def clip_side(self) -> str | None:
        """Which bound of :attr:`domain` clips (see :func:`domain_clip_side`)."""
        return domain_clip_side(self.domain)

    @property
    def lambda_sign(self) -> int:
        """Sign of the λ update of Eq. (31) (see :func:`lambda_sign`)."""
        return lambda_sign(self.domain)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class AlphaDivergence(Divergence):
    """
    The α-divergence family (Amari; Belousov & Peters, 2019) that contains every row of Table 1:

    ``f'_α(x) = (x^(α-1) - 1) / (α - 1)`` and ``(f*)'_α(y) = (1 + (α-1)·y)^(1/(α-1))``, valid where
    ``1 + (α-1)·y > 0``. Special points: α = 1 (limit) KL, α = 0 reverse KL, α = 2 Pearson χ², α = -1 Neyman χ²,
    α = 1/2 Hellinger.

    :param alpha: the α of the family, any real number
    """

    def __init__(self, alpha: float):
        if isinstance(alpha, bool) or not isinstance(alpha, (int, float)) or not math.isfinite(alpha):
            raise ValueError(f"alpha must be a finite real number, got {alpha!r}")
        self.alpha = float(alpha)

    @property
    def domain(self) -> tuple[float, float]:
        a = self.alpha
        if a == 1.0:
            return (-math.inf, math.inf)
        if a > 1.0:
            return (-1.0 / (a - 1.0), math.inf)
        return (-math.inf, 1.0 / (1.0 - a))

    def f(self, x: th.Tensor) -> th.Tensor:
        a = self.alpha
        if a == 1.0:
            return x * th.log(x) - (x - 1)
        if a == 0.0:
            return -th.log(x) + (x - 1)
        return (x.pow(a) - 1) / (a * (a - 1)) - (x - 1) / (a - 1)

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        a = self.alpha
        if a == 1.0:
            return th.log(x)
        return (x.pow(a - 1) - 1) / (a - 1)

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        a = self.alpha
        if a == 1.0:
            return th.exp(y) - 1
        u = 1 + (a - 1) * y
        if a == 0.0:
            return -th.log(u)
        # ∫ (f*)' dy with f*(0) = 0
        return (u.pow(a / (a - 1)) - 1) / a

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        a = self.alpha
        if a == 1.0:
            return th.exp(y)
        return (1 + (a - 1) * y).pow(1 / (a - 1))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(alpha={self.alpha:g})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, AlphaDivergence) and other.alpha == self.alpha

    def __hash__(self) -> int:
        return hash(("AlphaDivergence", self.alpha))

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # Saved models carry a plain name for the registered divergences.
        name = type(self).name
        if name is not None and DIVERGENCES.get(name) is type(self):
            return (get_divergence, (name,))
        return (AlphaDivergence, (self.alpha,))


# The five rows of Table 1, written with the table's closed forms (exact and cheaper than the general power).


class KL(AlphaDivergence):
    """Kullback-Leibler, Table 1 row 1 (α = 1): ``(f*)'(y) = e^y`` on all reals: nothing ever clips (AWR, IQL)."""

    name = "kl"

    def __init__(self) -> None:
        super().__init__(1.0)

    def f(self, x: th.Tensor) -> th.Tensor:
        return x * th.log(x) - (x - 1)

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        return th.log(x)

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        return th.exp(y) - 1

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        return th.exp(y)


class ReverseKL(AlphaDivergence):
    """Reverse KL, Table 1 row 2 (α = 0): ``(f*)'(y) = 1/(1-y)``, ``y < 1``."""

    name = "reverse_kl"

    def __init__(self) -> None:
        super().__init__(0.0)

    def f(self, x: th.Tensor) -> th.Tensor:
        return -th.log(x) + (x - 1)

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        return -1 / x + 1

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        return -th.log(1 - y)

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        return 1 / (1 - y)


class Pearson(AlphaDivergence):
    """Pearson χ², Table 1 row 3 (α = 2): ``(f*)'(y) = y + 1``, ``y > -1`` (clipping at -1 gives weight 0)."""

    name = "pearson"

    def __init__(self) -> None:
        super().__init__(2.0)

    def f(self, x: th.Tensor) -> th.Tensor:
        return 0.5 * (x - 1) ** 2

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        return x - 1

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        return 0.5 * (y + 1) ** 2 - 0.5

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        return y + 1


class Neyman(AlphaDivergence):
    """Neyman χ², Table 1 row 4 (α = -1): ``(f*)'(y) = 1/sqrt(1-2y)``, ``y < 1/2``."""

    name = "neyman"

    def __init__(self) -> None:
        super().__init__(-1.0)

    def f(self, x: th.Tensor) -> th.Tensor:
        return (x - 1) ** 2 / (2 * x)

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        return -1 / (2 * x**2) + 0.5

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        return -th.sqrt(1 - 2 * y) + 1

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        return th.rsqrt(1 - 2 * y)


class Hellinger(AlphaDivergence):
    """Squared Hellinger, Table 1 row 5 (α = 1/2): ``(f*)'(y) = 4/(2-y)²``, ``y < 2``."""

    name = "hellinger"

    def __init__(self) -> None:
        super().__init__(0.5)

    def f(self, x: th.Tensor) -> th.Tensor:
        return 2 * (th.sqrt(x) - 1) ** 2

    def f_prime(self, x: th.Tensor) -> th.Tensor:
        return 2 - 2 / th.sqrt(x)

    def conjugate(self, y: th.Tensor) -> th.Tensor:
        return 2 * y / (2 - y)

    def conjugate_prime(self, y: th.Tensor) -> th.Tensor:
        return 4 / (2 - y) ** 2


#: Registered divergences by canonical name.
DIVERGENCES: dict[str, type[Divergence]] = {
    cls.name: cls
    for cls in (KL, ReverseKL, Pearson, Neyman, Hellinger)  # type: ignore[misc]
}

#: Other spellings accepted by :func:`get_divergence`.
ALIASES: dict[str, str] = {
    "forward_kl": "kl",
    "kullback_leibler": "kl",
    "reversed_kl": "reverse_kl",
    "rkl": "reverse_kl",
    "pearson_chi2": "pearson",
    "chi2": "pearson",
    "neyman_chi2": "neyman",
    "squared_hellinger": "hellinger",
}


def available_divergences() -> list[str]:
    """Canonical names accepted by :func:`get_divergence` (aliases in :data:`ALIASES` work too)."""
    return sorted(DIVERGENCES)


def _check_members(obj: object) -> None:
    missing = [m for m in REQUIRED_MEMBERS if not hasattr(obj, m)]
    if missing:
        raise TypeError(
            f"{type(obj).__name__} cannot be used as a divergence: it lacks {', '.join(missing)}; "
            f"a divergence must provide {', '.join(REQUIRED_MEMBERS)} (subclass sb3_frpo.divergences.Divergence)"
        )
    domain = obj.domain  # type: ignore[attr-defined]
    if not (isinstance(domain, tuple) and len(domain) == 2 and all(isinstance(v, (int, float)) for v in domain)):
        raise TypeError(f"{type(obj).__name__}.domain must be a tuple (low, high) of floats, got {domain!r}")
    if not domain[0] < domain[1]:
        raise ValueError(f"{type(obj).__name__}.domain must satisfy low < high, got {domain!r}")


def get_divergence(divergence: str | float | Divergence) -> Divergence:
    """
    Resolve a divergence given by name, α value, or instance.

    :param divergence: a registered name (``"kl"``, ``"reverse_kl"``, ``"pearson"``, ``"neyman"``,
        ``"hellinger"`` or an alias), ``"alpha:<a>"`` / a number for :class:`AlphaDivergence`, or an object that
        implements the :class:`Divergence` members.
    :return: a :class:`Divergence` instance
    """
    if isinstance(divergence, str):
        key = divergence.strip().lower().replace("-", "_").replace(" ", "_")
        key = ALIASES.get(key, key)
        if key in DIVERGENCES:
            return DIVERGENCES[key]()
        if key.startswith("alpha:") or key.startswith("alpha="):
            try:
                alpha = float(key[len("alpha:") :])
            except ValueError:
                raise ValueError(f"cannot read alpha from divergence {divergence!r}; write e.g. 'alpha:1.5'") from None
            return AlphaDivergence(alpha)
        raise ValueError(
            f"unknown divergence {divergence!r}; choose one of {available_divergences()} "
            f"(aliases: {sorted(ALIASES)}), 'alpha:<a>' for the α-family, or pass a Divergence instance"
        )
    if isinstance(divergence, bool):
        raise TypeError(f"divergence must be a name, an alpha value or a Divergence, got {divergence!r}")
    if isinstance(divergence, (int, float)):
        return AlphaDivergence(float(divergence))
    if isinstance(divergence, type):
        raise TypeError(f"divergence must be an instance, got the class {divergence.__name__}; write {divergence.__name__}()")
    _check_members(divergence)
    # A duck-typed object with the five members is accepted too; FRPO derives the clipping side from `domain`.
    return divergence  # type: ignore[return-value]
