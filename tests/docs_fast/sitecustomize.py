"""
The docs' examples at a fast setting: with ``SB3_FRPO_DOCS_CAP=N`` in the environment, every SB3 algorithm's
``learn`` (FRPO's, OfflineFRPO's, SAC's, the zoo's) trains at most N steps and a dataset collection records at most
N transitions; nothing else changes. The docs tests put this folder first on ``PYTHONPATH`` for the shell examples
(Python imports ``sitecustomize`` at start-up) and call :func:`install` for the Python ones.
"""

from __future__ import annotations

import functools
import importlib.abc
import importlib.util
import os
import sys
from typing import Any

#: module -> (function or class attribute to cap, the name of its budget argument)
_TARGETS = {"sb3_frpo.datasets.collect": ("collect", "n_steps")}


#: what :func:`install` changed, for :func:`uninstall`: (object, attribute, original or _MISSING)
_UNDO: list[tuple[Any, str, Any]] = []
_MISSING = object()
#: the capped functions, to find where they were imported by name
_WRAPPERS: list[Any] = []


def _set(obj: Any, name: str, value: Any) -> None:
    _UNDO.append((obj, name, obj.__dict__.get(name, _MISSING) if isinstance(obj, type) else getattr(obj, name)))
    setattr(obj, name, value)


def _capped_learn(learn: Any, cap: int) -> Any:
    @functools.wraps(learn)
    def learn_at_most(self: Any, total_timesteps: int | float, *args: Any, **kwargs: Any) -> Any:
        return learn(self, min(int(total_timesteps), cap), *args, **kwargs)

    learn_at_most._docs_capped = True  # type: ignore[attr-defined]
    return learn_at_most


def _cap_algorithms(base: type, cap: int) -> None:
    """``learn`` of ``base`` and of every subclass, those defined later included, capped at ``cap`` steps."""

    def cap_class(cls: type) -> None:
        learn = cls.__dict__.get("learn")
        if learn is not None and not getattr(learn, "_docs_capped", False):
            _set(cls, "learn", _capped_learn(learn, cap))

    original = base.__dict__.get("__init_subclass__")

    def init_subclass(cls: type, **kwargs: Any) -> None:
        if original is not None:
            original.__func__(cls, **kwargs)
        else:
            super(base, cls).__init_subclass__(**kwargs)
        cap_class(cls)

    _set(base, "__init_subclass__", classmethod(init_subclass))
    stack = [base]
    while stack:
        cls = stack.pop()
        cap_class(cls)
        stack.extend(cls.__subclasses__())


def _cap_function(module: Any, name: str, argument: str, cap: int) -> None:
    function = getattr(module, name)
    if getattr(function, "_docs_capped", False):
        return
    position = function.__code__.co_varnames.index(argument)

    @functools.wraps(function)
    def at_most(*args: Any, **kwargs: Any) -> Any:
        if argument in kwargs:
            kwargs[argument] = min(int(kwargs[argument]), cap)
        elif len(args) > position:
            args = (*args[:position], min(int(args[position]), cap), *args[position + 1 :])
        return function(*args, **kwargs)

    at_most._docs_capped = True  # type: ignore[attr-defined]
    _WRAPPERS.append(at_most)
    _set(module, name, at_most)
    for other in list(sys.modules.values()):  # where it was imported by name already (`from m import f`)
        try:
            names = [n for n, value in vars(other).items() if value is function]
        except TypeError:
            continue
        for n in names:
            _set(other, n, at_most)


class _AfterImport(importlib.abc.MetaPathFinder):
    """Runs ``patch(module)`` once ``name`` has been imported (without importing anything before it is asked for)."""

    def __init__(self, name: str, patch: Any):
        self.name, self.patch = name, patch

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> Any:
        if fullname != self.name:
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None:
            return spec
        exec_module = spec.loader.exec_module

        def exec_then_patch(module: Any) -> None:
            exec_module(module)
            self.patch(module)

        spec.loader.exec_module = exec_then_patch  # type: ignore[method-assign]
        return spec


def install(cap: int) -> None:
    """Cap every training budget at ``cap`` steps, in this process, from now on (or once the modules are imported)."""

    def patch_base(module: Any) -> None:
        _cap_algorithms(module.BaseAlgorithm, cap)

    def patch_target(name: str) -> Any:
        function, argument = _TARGETS[name]
        return lambda module: _cap_function(module, function, argument, cap)

    for name, patch in [("stable_baselines3.common.base_class", patch_base)] + [(n, patch_target(n)) for n in _TARGETS]:
        if name in sys.modules:
            patch(sys.modules[name])
        else:
            hook = _AfterImport(name, patch)
            sys.meta_path.insert(0, hook)
            _UNDO.append((sys.meta_path, "", hook))


def uninstall() -> None:
    """Every budget as it was before :func:`install` (the docs tests share their process with the other tests)."""
    while _UNDO:
        obj, name, original = _UNDO.pop()
        if obj is sys.meta_path:
            if original in sys.meta_path:
                sys.meta_path.remove(original)
        elif original is _MISSING:
            delattr(obj, name)
        else:
            setattr(obj, name, original)
    wrappers = {id(w): w for w in _WRAPPERS}
    for module in list(sys.modules.values()):  # where a capped function was imported by name (`from m import f`)
        try:
            names = [name for name, value in vars(module).items() if id(value) in wrappers]
        except TypeError:  # not a module-like object
            continue
        for name in names:
            setattr(module, name, vars(module)[name].__wrapped__)
    _WRAPPERS.clear()


if os.environ.get("SB3_FRPO_DOCS_CAP"):
    install(int(os.environ["SB3_FRPO_DOCS_CAP"]))
