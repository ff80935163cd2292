"""Public home of the f-divergences (Table 1) and the α-family; see :mod:`sb3_frpo.common.divergences`."""

from sb3_frpo.common.divergences import (
    ALIASES,
    DIVERGENCES,
    AlphaDivergence,
    Divergence,
    Hellinger,
    KL,
    Neyman,
    Pearson,
    ReverseKL,
    available_divergences,
    domain_clip_side,
    get_divergence,
    lambda_sign,
)

__all__ = [
    "ALIASES",
    "DIVERGENCES",
    "AlphaDivergence",
    "Divergence",
    "Hellinger",
    "KL",
    "Neyman",
    "Pearson",
    "ReverseKL",
    "available_divergences",
    "domain_clip_side",
    "get_divergence",
    "lambda_sign",
]
