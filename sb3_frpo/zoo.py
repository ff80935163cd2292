"""
RL Zoo (rl_zoo3) integration, the way SBX registers its algorithms: FRPO is added to the zoo's ``ALGOS`` and its
Optuna samplers at run time, without touching rl_zoo3's files::

    python -m sb3_frpo.zoo train --algo frpo --env Hopper-v5 -f logs/ --seed 1
    python -m sb3_frpo.zoo enjoy --algo frpo --env Hopper-v5 -f logs/
    python -m sb3_frpo.zoo train --algo frpo --env Pendulum-v1 -optimize --n-trials 20 \\
        --storage logs/frpo.log --study-name frpo-pendulum
    python -m sb3_frpo.zoo plot_train --algo frpo --env Hopper-v5 -f logs/

Every flag is rl_zoo3's own and goes to its ExperimentManager unchanged, except two of this wrapper's: with a
database ``--storage`` (``postgresql://...``, ``mysql://...``, ``sqlite:///...``) every worker sends Optuna a
heartbeat every ``--optuna-heartbeat`` seconds (default 60), and a trial whose worker died (no heartbeat for
``--optuna-grace`` seconds, default twice the interval) is marked FAILED by the next worker and run again once
(Optuna's ``RetryFailedTrialCallback``); rl_zoo3 itself would leave it RUNNING forever. When ``--algo frpo`` is given
without ``--conf-file``, the hyperparameters come from the ``frpo.yml`` shipped in this package.
"""

from __future__ import annotations

import inspect
import os
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from sb3_frpo.common.migration import MOVED_ARGUMENTS
from sb3_frpo.common.utils import optional_import

if TYPE_CHECKING:
    from sb3_frpo import FRPO

HYPERPARAMS_DIR = os.path.join(os.path.dirname(__file__), "hyperparams")
ZOO_ALGOS = {"frpo": "frpo.yml", "awr": "awr.yml"}

#: Keys of a zoo yaml entry that the ExperimentManager consumes itself (not FRPO arguments).
ZOO_KEYS = {
    "n_timesteps",
    "policy",
    "n_envs",
    "normalize",
    "normalize_kwargs",
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "env_kwargs",
    "eval_env_kwargs",
    "monitor_kwargs",
    "noise_type",
    "noise_std",
    "n_eval_envs",
}


def sample_frpo_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler for FRPO's default (per-state) step: the divergence, the paper's τ and the usual off-policy knobs
    (the step solves λ per state, so the replay step's C_target is not sampled). Returned in the zoo's form
    (``convert_offpolicy_params``: gamma, batch size, net_arch, gradient_steps).
    """
    params = {
        "divergence": trial.suggest_categorical("divergence", ["pearson", "kl", "neyman", "reverse_kl", "hellinger"]),
        "temperature": trial.suggest_float("temperature", 0.05, 5.0, log=True),
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.0001, 0.03, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 2e-3, log=True),
        "batch_size_pow": trial.suggest_int("batch_size_pow", 6, 10),
        "train_freq": trial.suggest_int("train_freq", 1, 8),
        "tau": trial.suggest_float("tau", 0.001, 0.08, log=True),
        "net_arch": trial.suggest_categorical("net_arch", ["small", "medium", "big"]),
    }
    trial.set_user_attr("gamma", 1 - params["one_minus_gamma"])
    trial.set_user_attr("batch_size", 2 ** params["batch_size_pow"])
    return convert_frpo_params(params)


def convert_frpo_params(params: dict[str, Any]) -> dict[str, Any]:
    """A trial's parameters as FRPO arguments (the zoo's off-policy ones; τ the step's: ``policy_step_kwargs``)."""
    converted = optional_import("rl_zoo3.hyperparams_opt", "zoo").convert_offpolicy_params(dict(params))
    if "temperature" in converted:
        converted["policy_step_kwargs"] = {"temperature": converted.pop("temperature")}
    return converted


def sample_awr_params(trial: Any, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Optuna sampler for AWR: the actor's learning rate (AWR's configs use 1e-5 to 5e-4), the temperature, TD(λ)'s λ
    and the weight cap; the rest is AWR's recipe.
    """
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 5e-4, log=True),
        "temperature": trial.suggest_float("temperature", 0.1, 5.0, log=True),
        "td_lambda": trial.suggest_float("td_lambda", 0.8, 1.0),
        "max_weight": trial.suggest_categorical("max_weight", [5.0, 20.0, 100.0]),
    }


def convert_awr_params(params: dict[str, Any]) -> dict[str, Any]:
    """A stored AWR trial's parameters as AWR arguments (for ``--trial-id``): they are its arguments already."""
    return dict(params)


#: the Optuna sampler and converter of each algorithm the zoo gets (``--algo NAME``)
ZOO_SAMPLERS = {"frpo": (sample_frpo_params, convert_frpo_params), "awr": (sample_awr_params, convert_awr_params)}


def algorithm_class(algo: str) -> type[FRPO]:
    """The class ``--algo algo`` trains (``frpo``: FRPO, ``awr``: AWR)."""
    from sb3_frpo import AWR, FRPO

    classes: dict[str, type[FRPO]] = {"frpo": FRPO, "awr": AWR}
    return classes[algo]


def register() -> None:
    """Add FRPO and AWR to rl_zoo3's algorithms and Optuna samplers (idempotent)."""
    rl_zoo3 = optional_import("rl_zoo3", "zoo")
    hyperparams_opt = optional_import("rl_zoo3.hyperparams_opt", "zoo")

    # rl_zoo3.ALGOS is the dict that train, enjoy and the ExperimentManager all import: update it in place.
    for algo, (sampler, converter) in ZOO_SAMPLERS.items():
        rl_zoo3.ALGOS[algo] = algorithm_class(algo)
        hyperparams_opt.HYPERPARAMS_SAMPLER[algo] = sampler
        hyperparams_opt.HYPERPARAMS_CONVERTER[algo] = converter


#: Default seconds between a tuning worker's heartbeats to a database storage (Optuna's RDBStorage).
OPTUNA_HEARTBEAT_INTERVAL = 60


def _pop_flag(argv: list[str], name: str) -> str | None:
    """Remove ``name VALUE`` (or ``name=VALUE``) from ``argv``; return the value (None if absent)."""
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            value = argv[i + 1]
            del argv[i : i + 2]
            return value
        if arg.startswith(name + "="):
            del argv[i]
            return arg.split("=", 1)[1]
    return None


def use_heartbeat_storage(interval: float, grace_period: float, max_retry: int = 1) -> None:
    """
    Make rl_zoo3's ``optuna.create_study`` open a database URL as an ``RDBStorage`` with a heartbeat, so a trial of a
    dead worker ends FAILED (and is retried ``max_retry`` times) instead of staying RUNNING. Journal files and storage
    objects are passed through.

    :param interval: seconds between heartbeats
    :param grace_period: seconds without a heartbeat after which a running trial counts as failed
    :param max_retry: how many times a failed trial is enqueued again
    """
    optuna = optional_import("optuna", "zoo")
    if getattr(optuna.create_study, "_sb3_frpo_heartbeat", False):
        return
    original = optuna.create_study

    def create_study(*args: Any, storage: Any = None, **kwargs: Any) -> Any:
        if isinstance(storage, str) and "://" in storage:
            storage = optuna.storages.RDBStorage(
                storage,
                heartbeat_interval=interval,
                grace_period=grace_period,
                failed_trial_callback=optuna.storages.RetryFailedTrialCallback(max_retry=max_retry),
            )
        return original(*args, storage=storage, **kwargs)

    create_study._sb3_frpo_heartbeat = True  # type: ignore[attr-defined]
    optuna.create_study = create_study  # type: ignore[attr-defined]  # the heartbeat wrapper in optuna's place


def _flag_value(argv: Sequence[str], *names: str) -> str | None:
    for i, arg in enumerate(argv):
        for name in names:
            if arg == name and i + 1 < len(argv):
                return argv[i + 1]
            if arg.startswith(name + "="):
                return arg.split("=", 1)[1]
    return None


def check_yaml_entry(conf_file: str, env_id: str, algo: str = "frpo") -> None:
    """
    Check that the entry for ``env_id`` (or ``default``) names only the algorithm's arguments and zoo keys.

    :raises ValueError: naming the file, the entry and the unknown keys, with the allowed ones
    """
    cls = algorithm_class(algo) if algo in ZOO_ALGOS else algorithm_class("frpo")
    with open(conf_file) as f:
        entries = optional_import("yaml", "zoo").safe_load(f)
    if not isinstance(entries, dict):
        raise ValueError(f"{conf_file}: expected a mapping of env ids to hyperparameters, got {type(entries).__name__}")
    name = env_id if env_id in entries else "default"
    entry = entries.get(name)
    if entry is None:
        return  # the zoo reports the missing entry itself
    parameters = inspect.signature(cls).parameters
    allowed = set(parameters) - {"env", "_init_setup_model", "deprecated_arguments"}
    if "deprecated_arguments" in parameters:  # the flat step arguments of earlier versions (a DeprecationWarning)
        allowed |= {"policy_actions", *MOVED_ARGUMENTS}
    unknown = sorted(set(entry) - allowed - ZOO_KEYS)
    if unknown:
        raise ValueError(
            f"{conf_file} [{name}]: unknown hyperparameter(s) {unknown} for {algo}; "
            f"{cls.__name__} takes {sorted(allowed)}, and the zoo reads {sorted(ZOO_KEYS)}"
        )
    for key in ("temperature", "target_clip_ratio", "lambda_lr", "learning_rate"):
        if key in entry and isinstance(entry[key], str) and not entry[key].startswith("lin_"):
            raise ValueError(
                f"{conf_file} [{name}]: {key} is the string {entry[key]!r}; write a number (use !!float for 1e-3 forms)"
            )


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    scripts = ("train", "enjoy", "plot_train", "plot_from_file", "all_plots")
    if not argv or argv[0] not in scripts:
        print(__doc__)
        print(f"usage: python -m sb3_frpo.zoo {{{','.join(scripts)}}} [rl_zoo3 arguments]", file=sys.stderr)
        return 2
    script, args = argv[0], argv[1:]
    heartbeat = _pop_flag(args, "--optuna-heartbeat")
    grace = _pop_flag(args, "--optuna-grace")
    storage = _flag_value(args, "--storage")
    if script == "train" and storage is not None and "://" in storage:
        try:
            interval = float(heartbeat) if heartbeat is not None else OPTUNA_HEARTBEAT_INTERVAL
            grace_period = float(grace) if grace is not None else 2 * interval
        except ValueError:
            print(
                f"error: --optuna-heartbeat and --optuna-grace take seconds, got {heartbeat!r} and {grace!r}", file=sys.stderr
            )
            return 2
        if not (interval > 0 and grace_period > interval):
            print(
                f"error: need --optuna-heartbeat > 0 and --optuna-grace above it, got {interval:g} and {grace_period:g}",
                file=sys.stderr,
            )
            return 2
        use_heartbeat_storage(interval, grace_period)
    elif heartbeat is not None or grace is not None:
        print("error: --optuna-heartbeat/--optuna-grace apply to a database --storage (postgresql://...)", file=sys.stderr)
        return 2
    register()
    algo = _flag_value(args, "--algo")
    if script == "train" and algo in ZOO_ALGOS:
        conf = _flag_value(args, "--conf-file", "-conf", "--conf")
        if conf is None:
            conf = os.path.join(HYPERPARAMS_DIR, ZOO_ALGOS[algo])
            args += ["--conf-file", conf]
        env_id = _flag_value(args, "--env") or "CartPole-v1"
        if conf.endswith((".yml", ".yaml")) and os.path.isfile(conf):
            try:
                check_yaml_entry(conf, env_id, algo)
            except ValueError as e:
                print(f"error: {e}", file=sys.stderr)
                return 2

    if script in ("train", "enjoy") and _flag_value(args, "--num-threads", "-nt") is None:
        # one torch thread, as every figure of the docs was measured: torch's threads spin against each other on a
        # busy machine (an MLP policy on a CPU gains nothing from more); --num-threads N sets another count
        args += ["--num-threads", "1"]
        print("torch threads: 1 (--num-threads N to change)", file=sys.stderr)
    sys.argv = [f"rl_zoo3 {script}", *args]
    if script == "train":
        optional_import("rl_zoo3.train", "zoo").train()
    elif script == "enjoy":
        optional_import("rl_zoo3.enjoy", "zoo").enjoy()
    else:  # the zoo's plotting scripts (they need its plotting extras: matplotlib, seaborn, pandas)
        getattr(optional_import("rl_zoo3.plots", "zoo"), script)()
    return 0


if __name__ == "__main__":
    sys.exit(main())
