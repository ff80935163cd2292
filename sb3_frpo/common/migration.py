"""
The arguments of earlier versions, in one place: FRPO took each policy step's arguments flat
(``FRPO(..., policy_actions="replay", temperature=0.5)``, ``n_policy_samples=8``); the step owns them now, chosen the way
SB3 chooses a replay buffer (``policy_step="replay", policy_step_kwargs=dict(temperature=0.5)``).

Code, zoo yaml files and saved models that use the old names keep working: :func:`upgrade_arguments` turns a
constructor's old arguments into the new ones with a ``DeprecationWarning`` that spells the new call (SB3's way of
retiring an argument), and :func:`saved_step_spec` rebuilds the step of a model file saved by an earlier version from
what that file holds.
"""

from __future__ import annotations

import inspect
import warnings
from typing import Any

from sb3_frpo.common.policy_steps import POLICY_STEPS, STEP_NAMES, PerStateStep, PolicyStep, ReplayStep, WeightedStep

__all__ = ["MOVED_ARGUMENTS", "saved_step_spec", "step_argument_aliases", "step_attribute", "upgrade_arguments"]

_BOTH = ("per_state", "replay")

#: The algorithm's arguments of earlier versions that a step owns now: the old name, the steps that take it (by
#: ``policy_step`` name) and the step's name for it.
MOVED_ARGUMENTS: dict[str, tuple[tuple[str, ...], str]] = {
    "n_policy_samples": (("per_state",), "n_samples"),
    "target_divergence": (("per_state",), "target_divergence"),
    "std_trust_region": (("per_state",), "std_trust_region"),
    "target_policy_interval": (("per_state",), "target_policy_interval"),
    "target_policy_tau": (("per_state",), "target_policy_tau"),
    "act_with_target_policy": (("per_state",), "act_with_target_policy"),
    "mean_trust_region": (("per_state",), "mean_trust_region"),
    "advantage_estimator": (("replay",), "advantage"),
    "td_lambda": (("replay",), "td_lambda"),
    "target_clip_ratio": (("replay",), "target_clip_ratio"),
    "lambda_lr": (("replay",), "lambda_lr"),
    "lambda_init": (("replay",), "lambda_init"),
    "lambda_controller": (("replay",), "lambda_controller"),
    "action_bound_penalty": (("replay",), "action_bound_penalty"),
    "temperature": (_BOTH, "temperature"),
    "clip_margin": (_BOTH, "clip_margin"),
    "max_weight": (_BOTH, "max_weight"),
    "advantage_normalization": (_BOTH, "advantage_normalization"),
}

#: Replay-step arguments that earlier versions took, and ignored, beside the per-state step: dropped with a warning
_IGNORED_BY_PER_STATE = ("target_clip_ratio", "lambda_lr", "lambda_init", "lambda_controller", "action_bound_penalty")

#: ``policy_actions`` (earlier versions) by the ``policy_step`` name of the step it chose
_POLICY_ACTIONS = {"policy": "per_state", "replay": "replay"}


def _step_name(step: Any) -> str | None:
    """The ``policy_step`` name of a built-in step (a name, class or instance); ``None`` for a user's step."""
    if isinstance(step, str):
        step = STEP_NAMES.get(step)
    if isinstance(step, PolicyStep):
        step = type(step)
    return {PerStateStep: "per_state", ReplayStep: "replay"}.get(step)  # type: ignore[call-overload]


#: The step's attribute that an old name reads where it is not the argument's: the clip margin as used
_READ_AS = {"clip_margin": "margin"}


def step_attribute(name: str) -> str:
    """The attribute of the step that the algorithm's old attribute ``name`` (one of :data:`MOVED_ARGUMENTS`) reads."""
    return _READ_AS.get(name, MOVED_ARGUMENTS[name][1])


def step_argument_aliases(arguments: dict[str, Any]) -> dict[str, str]:
    """The old names among ``arguments`` that the step calls otherwise, by the step's name (for its error messages)."""
    return {
        MOVED_ARGUMENTS[name][1]: name for name in arguments if name in MOVED_ARGUMENTS and MOVED_ARGUMENTS[name][1] != name
    }


def upgrade_arguments(
    algorithm: str, arguments: dict[str, Any], default: str, stacklevel: int = 3, warn: bool = True
) -> dict[str, Any]:
    """
    A constructor's arguments with those of earlier versions (``policy_actions`` and :data:`MOVED_ARGUMENTS`, where
    ``None`` and ``False`` meant "not given") moved to ``policy_step`` / ``policy_step_kwargs``, with a
    ``DeprecationWarning`` that spells the new call. ``default``: the step when none is named.

    :param algorithm: the class's name, for the messages
    :param arguments: the keyword arguments as given (not changed)
    :param warn: warn (``False``: for stored specs that keep the old spelling on purpose, e.g. a run id hashing them)
    :return: the keyword arguments in the new spelling
    """
    arguments = dict(arguments)
    old = {name: arguments.pop(name) for name in list(arguments) if name in MOVED_ARGUMENTS or name == "policy_actions"}
    if not old:
        return arguments
    policy_actions = old.pop("policy_actions", None)
    given = {name: value for name, value in old.items() if value is not None and value is not False}
    step, policy_actions = _named_step(arguments.get("policy_step"), policy_actions)
    if isinstance(step, PolicyStep) and given:
        raise ValueError(f"{', '.join(sorted(given))}: with policy_step={step!r}, give them to the step's constructor")
    step_kwargs = dict(arguments.get("policy_step_kwargs") or {})
    moved, ignored = _moved_to(_step_name(default if step is None else step), given, step_kwargs)
    if ignored and warn:
        warnings.warn(
            f"{', '.join(ignored)}: not used by PerStateStep, which solves λ per state; they steer the replay step's λ "
            "(Eq. 31, policy_step='replay', policy_step_kwargs=dict(...))",
            UserWarning,
            stacklevel=stacklevel,
        )
    if step is None and moved:
        step = default
    if step is not None:
        arguments["policy_step"] = step
    if step_kwargs or moved:
        arguments["policy_step_kwargs"] = {**step_kwargs, **moved}
    if warn and (policy_actions is not None or moved):
        was = {"policy_actions": policy_actions, **{k: v for k, v in given.items() if k not in ignored}}
        warnings.warn(_deprecation(algorithm, was, step, moved), DeprecationWarning, stacklevel=stacklevel)
    return arguments


def _named_step(step: Any, policy_actions: Any) -> tuple[Any, str | None]:
    """The step that ``policy_step`` and the older ``policy_actions`` name together (a conflict is an error)."""
    if isinstance(policy_actions, PolicyStep):  # earlier versions took a step instance here
        if step is not None:
            raise ValueError(f"policy_actions={policy_actions!r} and policy_step={step!r}: give the step once, as policy_step")
        return policy_actions, None
    if policy_actions is None:
        return step, None
    if policy_actions not in _POLICY_ACTIONS:
        raise ValueError(
            f"unknown policy_actions {policy_actions!r}; choose one of {list(_POLICY_ACTIONS)} "
            f"(now spelled policy_step={list(_POLICY_ACTIONS.values())})"
        )
    named = _POLICY_ACTIONS[policy_actions]
    if step is not None and _step_name(step) != named:
        raise ValueError(f"policy_actions={policy_actions!r} names another step than policy_step={step!r}: give one")
    return (named if step is None else step), policy_actions


def _moved_to(name: str | None, given: dict[str, Any], step_kwargs: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """
    The flat arguments ``given`` by the step's names for them, for the step ``name`` (``None``: a user's step, which
    takes them by the same names), and those the per-state step ignores (the replay step's λ: checked, then dropped).
    """
    moved: dict[str, Any] = {}
    ignored: list[str] = []
    for key, value in given.items():
        steps, own = MOVED_ARGUMENTS[key]
        if name is not None and name not in steps:
            if name == "per_state" and key in _IGNORED_BY_PER_STATE:
                ReplayStep(**{own: value})  # unused, but a bad value is still an error naming it
                ignored.append(key)
                continue
            if steps[0] == "per_state":
                raise ValueError(f"{key} controls the per-state policy step: it needs policy_step='per_state'")
            raise ValueError(f"{key}: an argument of the replay step; it needs policy_step='replay'")
        if own in step_kwargs:
            raise ValueError(f"{key}={value!r} and policy_step_kwargs[{own!r}]={step_kwargs[own]!r}: give one")
        moved[own] = value
    return moved, ignored


def _deprecation(algorithm: str, was: dict[str, Any], step: Any, moved: dict[str, Any]) -> str:
    """The warning for a call in the old spelling ``was``: the same call in the new one."""
    old = ", ".join(f"{key}={value!r}" for key, value in was.items() if value is not None)
    now = f"policy_step={step.__name__ if isinstance(step, type) else repr(step)}"
    if moved:
        now += f", policy_step_kwargs=dict({', '.join(f'{key}={value!r}' for key, value in moved.items())})"
    return f"{algorithm}({old}) is deprecated: write {algorithm}({now}) (the step owns its arguments)"


#: What earlier versions saved on the algorithm that the step owns now (the file's attribute names)
_SAVED_ON_THE_ALGORITHM = ("temperature", "clip_margin", "max_weight", "advantage_normalization", "action_bound_penalty")


def saved_step_spec(saved: dict[str, Any]) -> tuple[type[PolicyStep], dict[str, Any]] | None:
    """
    The step of a model file as ``(class, constructor arguments)``, from the attributes SB3's ``load`` put on the
    model (``saved``: its ``__dict__``); the attributes of earlier versions it reads are removed from ``saved``. A file
    of this version has its step's spec whole (``policy_step_spec``); earlier files saved part of it on the algorithm:
    the step by name (``policy_actions``, ``policy_step_class``), its flat arguments, τ and the weights' arguments, the
    λ controller's class and arguments. Files from before the per-state step trained Algorithm 1 (``"replay"``).

    :return: the spec, or ``None`` where ``saved`` holds nothing of a step (a model being built, not loaded)
    """
    spec = saved.pop("policy_step_spec", None)
    known = ("policy_actions", "policy_step_class", *MOVED_ARGUMENTS, "lambda_controller_spec", "_clip_bounds")
    older = {key: saved.pop(key) for key in known if key in saved}
    if spec is None and not older:
        return None
    if spec is None:
        name = older.get("policy_actions") or ReplayStep.name
        cls = older.get("policy_step_class") or POLICY_STEPS[name]
        if cls.name != name:  # a file that names its step only by name
            cls = POLICY_STEPS[name]
        kwargs: dict[str, Any] = {}
    else:
        cls, kwargs = spec[0], dict(spec[1])
    accepted = set(inspect.signature(cls).parameters)
    if any(p.kind is p.VAR_KEYWORD for p in inspect.signature(cls).parameters.values()):
        # a user's step that passes its other arguments on to a built-in one takes that one's arguments too
        base = next((b for b in (ReplayStep, PerStateStep, WeightedStep) if issubclass(cls, b)), None)
        accepted |= set(inspect.signature(base).parameters) if base is not None else set()
    step_name = _step_name(cls)
    controller = older.get("lambda_controller_spec")
    for key, value in older.items():  # the flat arguments, and what the algorithm held for the step
        if key not in MOVED_ARGUMENTS or key == "lambda_controller":
            continue
        if controller is not None and key in ("target_clip_ratio", "lambda_lr", "lambda_init"):
            continue  # the controller's own
        steps, own = MOVED_ARGUMENTS[key]
        if key not in _SAVED_ON_THE_ALGORITHM and (value is None or value is False):
            continue
        if own in accepted and own not in kwargs and (step_name is None or step_name in steps):
            kwargs[own] = value
    if controller is not None and "lambda_controller" in accepted and "lambda_controller" not in kwargs:
        controller_class, controller_kwargs = controller
        kwargs["lambda_controller"] = controller_class(**controller_kwargs)
    return cls, kwargs
