"""
Command line: ``sb3-frpo train`` trains FRPO on an environment with a progress bar, writes the model and tensorboard
logs, and prints a final evaluation; ``sb3-frpo evaluate`` evaluates a saved model.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from typing import Any

from sb3_frpo.divergences import available_divergences

#: ``sb3-frpo train --policy-actions``: the recommended online setting, or the paper's Algorithm 1 (the names of
#: ``sb3_frpo.common.policy_steps.POLICY_STEPS``, written out so that ``--help`` does not import torch; a test holds
#: them equal).
POLICY_ACTIONS = ("policy", "replay")


class UsageError(Exception):
    """A bad argument or file: ``main`` prints its message on one line and exits with 2, leaving nothing on disk."""


def set_threads(threads: int | None) -> int:
    """
    Torch's thread count for this process: ``threads``, or 1 where it is not given — every figure of the docs was
    measured with one thread, and on a busy machine torch's threads spin against each other (docs/performance.md:
    ``sb3-frpo train`` ran 5-6 env steps/s with torch's default threads beside another job, 28-32 with one).
    """
    import torch as th

    if threads is not None and threads < 1:
        raise UsageError(f"--threads must be a positive integer, got {threads}")
    th.set_num_threads(threads or 1)
    print(f"torch threads: {th.get_num_threads()} (--threads N to change)", flush=True)
    return th.get_num_threads()


def _check_env_id(env_id: str) -> None:
    import gymnasium as gym

    try:
        gym.spec(env_id)
    except gym.error.Error as e:
        raise UsageError(f"--env {env_id!r} is not a registered gymnasium environment ({e})") from None


def _load_model(path: str, algo: str = "frpo", **kwargs: Any) -> Any:
    from sb3_frpo import AWR, FRPO

    if not os.path.exists(path):
        raise UsageError(f"no model file at {path!r}")
    try:
        return (AWR if algo == "awr" else FRPO).load(path, **kwargs)
    except ValueError as e:  # FRPO.load names the file and what is wrong with it
        raise UsageError(str(e)) from None


def _train(args: argparse.Namespace) -> int:
    import gymnasium as gym
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    from sb3_frpo import AWR, FRPO
    from sb3_frpo.divergences import get_divergence

    set_threads(args.threads)
    _check_env_id(args.env)
    if args.algo == "awr":
        for flag, value in (("--divergence", args.divergence), ("--policy-actions", args.policy_actions)):
            if value is not None:
                raise UsageError(f"{flag} {value!r}: AWR is KL on its own step; give it with --algo frpo")
    args.divergence = "kl" if args.algo == "awr" else args.divergence or "pearson"
    args.policy_actions = args.policy_actions or "policy"
    try:
        get_divergence(args.divergence)
    except ValueError as e:
        raise UsageError(f"--divergence: {e}") from None
    try:
        hyperparams = json.loads(args.hyperparams) if args.hyperparams else {}
    except json.JSONDecodeError as e:
        raise UsageError(f"--hyperparams is not JSON ({e.msg} at column {e.colno}): {args.hyperparams!r}") from None
    if not isinstance(hyperparams, dict):
        raise UsageError(f"--hyperparams must be a JSON object, got {args.hyperparams!r}")
    run_name = args.name or f"{args.env}_{'awr' if args.algo == 'awr' else args.divergence}_seed{args.seed}"
    run_dir = os.path.join(args.log_dir, run_name)
    if args.algo == "awr":
        setting = awr_setting_of(args.env, hyperparams)
        print(f"Setting: AWR, its authors' config for Hopper ({describe_awr_setting(args.env, setting)})", flush=True)
    else:
        setting = setting_of(args.policy_actions, hyperparams)
        print(describe_setting("replay" if trains_the_replay_step(setting) else "policy", setting, args.device), flush=True)

    from sb3_frpo.common.checkpoints import ResumableCheckpointCallback, latest_checkpoint

    env = make_vec_env(args.env, n_envs=args.n_envs, seed=args.seed)
    checkpoint_dir = os.path.join(run_dir, "checkpoint")
    checkpoint = latest_checkpoint(checkpoint_dir) if args.resume else None
    if args.resume and checkpoint is None:
        print(f"--resume: no checkpoint in {checkpoint_dir}, starting from scratch", flush=True)
    if checkpoint is not None:
        model = _load_model(checkpoint["model"], args.algo, env=env, device=args.device, verbose=args.verbose)
        if checkpoint["replay_buffer"]:
            model.load_replay_buffer(checkpoint["replay_buffer"])
        print(
            f"Resuming from {checkpoint_dir} at step {model.num_timesteps} ("
            + ("" if model.lambda_controller is None or args.algo == "awr" else f"lambda {model.lambda_:.3f}, ")
            + f"{model._n_updates} gradient steps)",
            flush=True,
        )
    else:
        common = dict(seed=args.seed, device=args.device, verbose=args.verbose)
        common["tensorboard_log"] = os.path.join(args.log_dir, "tensorboard")
        try:
            if args.algo == "awr":
                model = AWR("MlpPolicy", env, **common, **setting)
            else:
                model = FRPO("MlpPolicy", env, divergence=args.divergence, **common, **setting)
        except (TypeError, ValueError) as e:  # an argument of --hyperparams that the algorithm refuses
            raise UsageError(f"--hyperparams {args.hyperparams!r}: {e}") from None
    os.makedirs(run_dir, exist_ok=True)
    callbacks: list[BaseCallback] = []
    if args.checkpoint_freq > 0:
        callbacks.append(ResumableCheckpointCallback(max(args.checkpoint_freq // args.n_envs, 1), checkpoint_dir))
    if args.eval_freq > 0:
        eval_env: Monitor = Monitor(gym.make(args.env))
        callbacks.append(
            EvalCallback(
                eval_env,
                eval_freq=max(args.eval_freq // args.n_envs, 1),
                n_eval_episodes=args.eval_episodes,
                best_model_save_path=run_dir,
                log_path=run_dir,
                verbose=0,
            )
        )
    remaining = max(args.timesteps - model.num_timesteps, 0)
    print(
        f"Training {type(model).__name__} ({model.divergence.name or repr(model.divergence)}) on {args.env} for "
        f"{remaining} steps; "
        f"logs in {run_dir}",
        flush=True,
    )
    model.learn(
        remaining,
        callback=callbacks,
        progress_bar=not args.no_progress_bar,
        tb_log_name=run_name,
        reset_num_timesteps=checkpoint is None,
    )
    model_path = os.path.join(run_dir, "model.zip")
    model.save(model_path)

    eval_env = Monitor(gym.make(args.env))
    eval_env.reset(seed=args.seed + 10_000)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=args.eval_episodes, deterministic=True)
    print(f"Saved model to {model_path}")
    print(f"Tensorboard logs in {os.path.join(args.log_dir, 'tensorboard')} (tensorboard --logdir {args.log_dir})")
    # the per-state step solves λ(s) for each state: only Algorithm 1 has one λ to report
    scalar_lambda = f"; lambda {model.lambda_:.3f}" if model.policy_actions == "replay" and args.algo != "awr" else ""
    print(
        f"Final evaluation over {args.eval_episodes} episodes (deterministic): mean return {mean:.1f} +/- {std:.1f}"
        f"{scalar_lambda}"
    )
    return 0


def setting_of(policy_actions: str, hyperparams: dict) -> dict:
    """
    FRPO's arguments for ``sb3-frpo train``: ``"policy"``, the setting the docs recommend online
    (:data:`~sb3_frpo.frpo.frpo.RECOMMENDED_ONLINE`), or ``"replay"``, the paper's Algorithm 1 as written;
    ``hyperparams`` on top of either.
    """
    from sb3_frpo.frpo.frpo import RECOMMENDED_ONLINE

    if policy_actions not in POLICY_ACTIONS:
        raise SystemExit(f"--policy-actions must be one of {list(POLICY_ACTIONS)}, got {policy_actions!r}")
    base = dict(RECOMMENDED_ONLINE) if policy_actions == "policy" else {"policy_step": "replay"}
    if "policy_step" in hyperparams or "policy_actions" in hyperparams:  # --hyperparams names the step: it wins
        base.pop("policy_step")
    return {**base, **hyperparams}


def trains_the_replay_step(setting: dict) -> bool:
    """Whether FRPO's arguments ``setting`` choose the replay step (by ``policy_step``, or the older ``policy_actions``)."""
    return setting.get("policy_step") == "replay" or setting.get("policy_actions") == "replay"


def awr_setting_of(env_id: str, hyperparams: dict) -> dict:
    """AWR's arguments for ``sb3-frpo train --algo awr``: its authors' settings for ``env_id`` where they differ from
    its defaults (``sb3_frpo.AWR_ENV_SETTINGS``: the actor's learning rate, σ on Ant), ``hyperparams`` on top."""
    from sb3_frpo import AWR_ENV_SETTINGS

    own = dict(AWR_ENV_SETTINGS.get(env_id.split("-")[0], {}))
    if "policy_kwargs" in hyperparams and "policy_kwargs" in own:
        hyperparams = {**hyperparams, "policy_kwargs": {**own["policy_kwargs"], **hyperparams["policy_kwargs"]}}
    return {**own, **hyperparams}


def describe_awr_setting(env_id: str, setting: dict) -> str:
    """What ``sb3-frpo train --algo awr`` changes of AWR's defaults, for its first line."""
    from sb3_frpo import AWR_ENV_SETTINGS

    name = env_id.split("-")[0]
    own = "" if name not in AWR_ENV_SETTINGS else f"their settings for {name}: {AWR_ENV_SETTINGS[name] or 'the same'}; "
    return own + (f"with {setting}" if setting else "nothing changed")


def describe_setting(policy_actions: str, setting: dict, device: str = "auto") -> str:
    """The first line ``sb3-frpo train`` prints: which setting it trains (``precision="auto"`` resolved on ``device``),
    and how to get the other."""
    from stable_baselines3.common.utils import get_device

    from sb3_frpo.common.utils import resolve_precision

    shown = dict(setting)
    if shown.get("precision") == "auto":
        where = get_device(device)
        shown["precision"] = f"auto: {resolve_precision('auto', where, 'FRPO')} on {where}"
    arguments = ", ".join(f"{k}={v!r}" for k, v in shown.items())
    if policy_actions != "replay":
        return (
            f"Setting: the recommended online setting, the per-state policy step ({arguments}); "
            "--policy-actions replay trains the paper's Algorithm 1"
        )
    return f"Setting: the paper's Algorithm 1 ({arguments}); --policy-actions policy trains the recommended setting"


def _evaluate(args: argparse.Namespace) -> int:
    import gymnasium as gym
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    set_threads(args.threads)
    _check_env_id(args.env)
    model: Any = _load_model(args.model, device=args.device)
    env: Monitor = Monitor(gym.make(args.env))
    env.reset(seed=args.seed)
    mean, std = evaluate_policy(model, env, n_eval_episodes=args.eval_episodes, deterministic=True)
    print(f"{args.model} on {args.env}: mean return {mean:.1f} +/- {std:.1f} over {args.eval_episodes} episodes")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sb3-frpo", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    train = sub.add_parser("train", help="train FRPO on a gymnasium environment")
    train.add_argument("--env", default="Pendulum-v1", help="gymnasium environment id (default: Pendulum-v1)")
    train.add_argument(
        "--algo", default="frpo", choices=("frpo", "awr"), help="frpo (default), or awr: AWR (KL, its own recipe)"
    )
    train.add_argument("--divergence", default=None, help=f"one of {available_divergences()} or alpha:<a> (default: pearson)")
    train.add_argument("--timesteps", type=lambda s: int(float(s)), default=20_000, help="environment steps")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--n-envs", type=int, default=1)
    train.add_argument("--log-dir", default="runs", help="where the model, evaluations and tensorboard logs go")
    train.add_argument("--name", default=None, help="run name (default: <env>_<divergence>_seed<seed>)")
    train.add_argument("--eval-freq", type=int, default=5_000, help="evaluate every N steps (0: never)")
    train.add_argument("--eval-episodes", type=int, default=10)
    train.add_argument(
        "--policy-actions",
        default=None,
        choices=POLICY_ACTIONS,
        help="policy (default): the setting the docs recommend online (the per-state policy step, bf16 where the CPU "
        "has it); replay: the paper's Algorithm 1 as written",
    )
    train.add_argument("--hyperparams", default=None, help="FRPO arguments as JSON, e.g. '{\"temperature\": 0.5}'")
    train.add_argument("--device", default="auto")
    train.add_argument("--threads", type=int, default=None, help="torch threads (default 1: see docs/performance.md)")
    train.add_argument("--verbose", type=int, default=0)
    train.add_argument("--no-progress-bar", action="store_true")
    train.add_argument(
        "--checkpoint-freq", type=int, default=10_000, help="write a resumable checkpoint every N steps (0: never)"
    )
    train.add_argument("--resume", action="store_true", help="continue from the run's last checkpoint, if any")
    train.set_defaults(func=_train)

    evaluate = sub.add_parser("evaluate", help="evaluate a saved FRPO model")
    evaluate.add_argument("model", help="path to a model .zip")
    evaluate.add_argument("--env", default="Pendulum-v1")
    evaluate.add_argument("--eval-episodes", type=int, default=10)
    evaluate.add_argument("--seed", type=int, default=0)
    evaluate.add_argument("--device", default="auto")
    evaluate.add_argument("--threads", type=int, default=None, help="torch threads (default 1)")
    evaluate.set_defaults(func=_evaluate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except UsageError as e:
        print(f"sb3-frpo: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
