"""Helpers shared by the algorithms and the tools: argument checks, observation batching, optional imports."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["optional_import"]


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
