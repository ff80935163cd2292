"""
Resumable learning runs: one process per run, checkpoints outside the repository, rows written as they come.

A run is a :class:`RunSpec` (learner, env, seed, budget, evaluation protocol, constructor arguments). Every
``eval_freq`` env steps the run is evaluated on its own env instance (``eval_episodes`` deterministic episodes, the
env reseeded from the run's seed and the step, so an evaluation depends on the model alone) and appends

- a row to ``csv`` in the columns of ``docs/results/learning.csv`` (the commit of the code that wrote it), and
- a row to ``diag_csv``: the process's resident memory and, for FRPO, λ, the clipping ratio C, σ and the advantage
  scale on a fresh replay batch (read without moving any of them).

Every ``checkpoint_freq`` env steps (a multiple of ``eval_freq``), after that step's rows, the model and its replay
buffer are written to ``<checkpoint_root>/<run id>/ckpt-<step>/``, each file atomically (``atomic_write``, as
``ResumableCheckpointCallback`` writes), and only then ``latest.json`` is pointed at it. SB3 stores a step's
transition after that step's callback and trains after it, so the checkpoint of step ``t`` is written at the
callback of step ``t + 1``: the model trained on and the buffer holding the first ``t`` transitions, as the run
continues from ``t`` (nothing of the stopped run is lost but the episode it cut, which the resumed one starts anew).
Run the same command again and each run

- whose final row is in ``csv`` is skipped (finished);
- with a checkpoint continues from it; its rows past the checkpoint's step, measured by the continuation that was
  lost, are removed first and measured again, so the CSV never holds two rows of one run and step, nor a row of a
  trajectory that no longer leads to the final one;
- without a checkpoint (never started, or the checkpoint was lost) starts from scratch; its rows, if any, are
  removed first. A lost checkpoint costs a restart, never a wrong row.

The run id names the learner, env, seed and budget, plus a hash of the whole spec: changing any argument makes a new
run. The checkpoint root is ``$SB3_FRPO_RUNS`` or ``~/.cache/sb3-frpo/runs``.

    python -m benchmarks.runner --spec '{"algo": "frpo", "env": "Pendulum-v1", "seed": 0, "steps": 2000, ...}' \
        --csv rows.csv --diag-csv diag.csv

runs one spec in this process; :func:`run_all` runs many, ``jobs`` processes at a time (the engine,
benchmarks/engine.py, runs each as a Ray task instead). The process running a run holds its claim (a lock on
``claim.lock`` in its directory, released when the process ends, however it ends); a run claimed by another process
is not started again but waited for, and continued from its checkpoint if that process stopped short. Two commands
given the same runs (two ``python -m benchmarks run`` commands) thus share them.

An :class:`OfflineRunSpec` is the same for a learner on a fixed dataset (OfflineFRPO, or d3rlpy's IQL and TD3+BC):
its budget, evaluations and checkpoints count gradient steps, its rows are D4RL normalized scores (``OFFLINE_FIELDS``),
its checkpoint is the model with its optimizers and learning-rate schedules (the dataset is read again from
``--data-dir``, ``$SB3_FRPO_DATA`` or ``~/.cache/sb3-frpo/data/d4rl``); ``offline_protocol.py`` runs them.

The runner is split by concern: :mod:`benchmarks.specs` (what a run is: its spec, run id and envs),
:mod:`benchmarks.rows` (the rows' columns, reading and trimming them), :mod:`benchmarks.checkpoints` (a run's
folder, checkpoints and claim), :mod:`benchmarks.readings` (what an evaluation measures besides returns); this module
is the run loop (:func:`run_one`, :func:`run_one_offline`, :func:`run_all`), and re-exports the parts' names.

The kinds of run differ in what they make and write, each a spec class: :class:`HerRunSpec` (her.py, goal-conditioned
rows), :class:`BehaviourRunSpec` (behaviour.py, the offline datasets' SAC run: its models and buffer),
:class:`ComparisonRunSpec` (offline.py, that script's columns and one row per finished run).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

from benchmarks._common import append_csv, git_commit, locked, package_env
from benchmarks.checkpoints import (
    CLAIM_FILE,
    CLAIMED,
    LATEST_FILE,
    ONLINE_FILES,
    claim,
    default_checkpoint_root,
    finish_run,
    is_claimed,
    load_checkpoint,
    prepare_run,
    resume_seed,
    save_checkpoint,
)
from benchmarks.readings import (
    SanityReadings,
    _Greedy,
    frpo_diagnostics,
    offline_frpo_diagnostics,
    policy_f_divergence,
    policy_std,
    replay_step_diagnostics,
    resident_memory_mb,
    step_readings,
)
from benchmarks.rows import (
    BEHAVIOUR,
    BEHAVIOUR_FIELDS,
    COMPARISON,
    COMPARISON_FIELDS,
    COMPARISON_RUN,
    COMPARISON_RUN_FIELDS,
    DIAG_FIELDS,
    DIAGNOSTICS,
    FIELDS,
    HER,
    HER_FIELDS,
    OFFLINE,
    OFFLINE_DIAG_FIELDS,
    OFFLINE_FIELDS,
    OFFLINE_IDS,
    ONLINE,
    SANITY,
    SANITY_FIELDS,
    STEP_DIAG_FIELDS,
    STEP_DIAG_FILE,
    RowFormat,
    drop_rows,
    read_rows,
    restore_rows,
    row_key,
    step_diag_path,
    write_rows,
)
from benchmarks.specs import (
    LEARNERS,
    OFFLINE_LEARNERS,
    BehaviourRunSpec,
    ComparisonRunSpec,
    HerRunSpec,
    OfflineRunSpec,
    RunSpec,
    adopt_rows,
    behaviour_model_path,
    behaviour_replay_path,
    check_schedule,
    dataset_path,
    default_data_dir,
    is_atari,
    is_finished,
    make_env,
    mark_the_stop,
    spec_from_json,
    zoo_schedule,
)

#: The runner re-exports its parts (``from benchmarks.runner import RunSpec`` keeps working).
__all__ = [
    "BEHAVIOUR",
    "BEHAVIOUR_FIELDS",
    "CLAIMED",
    "CLAIM_FILE",
    "COMPARISON",
    "COMPARISON_FIELDS",
    "COMPARISON_RUN",
    "COMPARISON_RUN_FIELDS",
    "DIAGNOSTICS",
    "DIAG_FIELDS",
    "FIELDS",
    "HER",
    "HER_FIELDS",
    "LATEST_FILE",
    "LEARNERS",
    "OFFLINE",
    "OFFLINE_DIAG_FIELDS",
    "OFFLINE_FIELDS",
    "OFFLINE_IDS",
    "OFFLINE_LEARNERS",
    "ONLINE",
    "ONLINE_FILES",
    "SANITY",
    "SANITY_FIELDS",
    "STEP_DIAG_FIELDS",
    "STEP_DIAG_FILE",
    "BehaviourRunSpec",
    "ComparisonRunSpec",
    "HerRunSpec",
    "OfflineRunSpec",
    "RowFormat",
    "RunSpec",
    "SanityReadings",
    "_Greedy",
    "adopt_rows",
    "algo_class",
    "append_csv",
    "behaviour_model_path",
    "behaviour_replay_path",
    "check_schedule",
    "claim",
    "dataset_path",
    "default_checkpoint_root",
    "default_data_dir",
    "drop_rows",
    "finish_run",
    "frpo_diagnostics",
    "is_atari",
    "is_claimed",
    "is_finished",
    "load_checkpoint",
    "locked",
    "main",
    "make_env",
    "make_model",
    "mark_the_stop",
    "offline_frpo_diagnostics",
    "policy_f_divergence",
    "policy_std",
    "prepare_run",
    "read_rows",
    "replay_step_diagnostics",
    "resident_memory_mb",
    "restore_rows",
    "resume_seed",
    "resumed_model",
    "row_key",
    "run_all",
    "run_one",
    "run_one_offline",
    "run_spec",
    "save_checkpoint",
    "spec_from_json",
    "step_diag_path",
    "step_readings",
    "write_rows",
    "zoo_schedule",
]


def make_model(spec: RunSpec) -> Any:
    """
    The learner of ``spec``, new (the zoo's ``lin_`` schedules read as the zoo reads them; ``action_noise_std``:
    Gaussian action noise of that std, the zoo's ``noise_type: normal``).
    """
    import copy

    import numpy as np

    from sb3_frpo import FRPO
    from sb3_frpo.common.migration import upgrade_arguments

    # a copy: SB3 writes into the dicts it is given (policy_kwargs["use_sde"]), and the spec's run id hashes them
    kwargs = {k: zoo_schedule(v) for k, v in copy.deepcopy(spec.kwargs).items()}
    noise_std = kwargs.pop("action_noise_std", None)
    if noise_std is not None:  # the zoo's noise_type 'normal' with noise_std, as a JSON-able argument
        import gymnasium as gym
        from stable_baselines3.common.noise import NormalActionNoise

        n_actions = gym.make(spec.env).action_space.shape[-1]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n_actions), noise_std * np.ones(n_actions))
    if isinstance(kwargs.get("replay_buffer_class"), str):  # a JSON-able spec names SB3's buffer ("HerReplayBuffer")
        import stable_baselines3

        kwargs["replay_buffer_class"] = getattr(stable_baselines3, kwargs["replay_buffer_class"])
    optimizer = (kwargs.get("policy_kwargs") or {}).get("optimizer_class")
    if isinstance(optimizer, str):  # a JSON-able spec names its optimizer (AWR's recipe: "SGD")
        import torch as th

        kwargs["policy_kwargs"] = {**kwargs["policy_kwargs"], "optimizer_class": getattr(th.optim, optimizer)}
    common = dict(seed=spec.seed, verbose=0)
    policy, env = spec.policy, spec.training_env(spec.seed)
    if spec.algo == "frpo":  # a spec may keep the flat step arguments of earlier versions: its run id hashes them
        kwargs = upgrade_arguments("FRPO", kwargs, default="per_state", warn=False)
        return FRPO(policy, env, divergence=spec.divergence, **common, **kwargs)
    return algo_class(spec.algo)(policy, env, **common, **kwargs)


def algo_class(algo: str) -> Any:
    from stable_baselines3 import DQN, SAC, TD3

    from sb3_frpo import FRPO

    if algo == "qrdqn":
        from sb3_contrib import QRDQN

        return QRDQN
    return {"frpo": FRPO, "sac": SAC, "td3": TD3, "dqn": DQN}[algo]


def resumed_model(spec: RunSpec, checkpoint_dir: str, start_step: int, env_for: Callable[[int], Any] | None = None) -> Any:
    """
    ``spec``'s model continued from its checkpoint of ``start_step`` in ``checkpoint_dir``: a fresh env and generators
    seeded from the run's seed and the step (the continuation is reproducible), the replay buffer loaded, the spec's
    own resumption done. ``env_for(seed)``: the env instead of ``spec.resumed_env(seed)``.
    """
    seed = resume_seed(spec.seed, start_step, spec.eval_freq)
    env = (env_for or spec.resumed_env)(seed)
    model = algo_class(spec.algo).load(os.path.join(checkpoint_dir, "model.zip"), env=env, device="cpu")
    model.set_random_seed(seed)
    model.load_replay_buffer(os.path.join(checkpoint_dir, "replay_buffer.pkl"))
    spec.resumed(model)
    return model


def run_one(
    spec: RunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None = None,
    diagnostics: str = "runs",
    save_dir: str | None = None,
) -> str:
    """
    Run ``spec`` to its end, from its checkpoint if there is one; ``"finished"`` (already done), ``"resumed"`` or
    ``"started"``. ``diagnostics``: which diagnostics go to ``diag_csv_path`` (:data:`DIAGNOSTICS`); ``save_dir``:
    where the final model is saved as ``<algo>-<divergence>-<env>-seed<seed>-<steps>.zip`` (offline.py takes one as
    its expert).
    """
    from stable_baselines3.common.callbacks import BaseCallback

    if diagnostics not in DIAGNOSTICS:
        raise ValueError(f"diagnostics must be one of {list(DIAGNOSTICS)}, got {diagnostics!r}")
    fmt = DIAGNOSTICS[diagnostics] if spec.rows is ONLINE else spec.rows  # a goal-conditioned run: its own rows
    if is_finished(spec, csv_path):
        return "finished"
    run_dir, checkpoint, start_step, wall_before = prepare_run(spec, csv_path, diag_csv_path, checkpoint_root, fmt)

    if checkpoint is None:
        model = make_model(spec)
        status = "started"
    else:
        model = resumed_model(spec, checkpoint["dir"], start_step)
        status = "resumed"
        print(f"{spec.run_id}: resumed at step {start_step} from {checkpoint['dir']}", flush=True)

    eval_env = spec.evaluation_env()
    sanity = SanityReadings() if fmt is SANITY else None
    commit = git_commit()
    start = time.perf_counter()

    pending: list[tuple[int, float]] = []  # the checkpoint of step t and its wall time, written at step t + 1

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            step = self.num_timesteps
            if pending and step == pending[0][0] + 1:
                # step t's transition is stored and trained on now (SB3 stores it after step t's callback): the
                # model and buffer as the run continues from t, saved under t
                at, wall_at = pending.pop()
                self.model.num_timesteps = at
                try:
                    save_checkpoint(run_dir, self.model, at, wall_at)
                finally:
                    self.model.num_timesteps = step
            if step % spec.eval_freq:
                return True
            eval_seed = int(10_000 + spec.seed * 100_003 + step)  # the evaluation depends on the model alone
            measured = spec.evaluate(self.model, eval_env, eval_seed)
            wall = round(wall_before + time.perf_counter() - start, 1)
            ids = spec.row_ids(commit, step)
            pairs = [(csv_path, list(fmt.fields), {**ids, **measured, "wall_s": wall})]
            if fmt is ONLINE:  # the long runs' diagnostics: every learner's memory, FRPO's state, the step's readings
                diag = frpo_diagnostics(self.model) if spec.algo == "frpo" else {}
                diag_row = {**{k: "" for k in DIAG_FIELDS}, **ids, "rss_mb": resident_memory_mb(), **diag}
                pairs.append((diag_csv_path, DIAG_FIELDS, diag_row))
                step_diag = replay_step_diagnostics(self.model) if spec.algo == "frpo" else {}
                if step_diag:
                    pairs.append((step_diag_path(diag_csv_path), STEP_DIAG_FIELDS, {**ids, **step_diag}))
            elif sanity is not None and spec.algo == "frpo":  # the learning curves': once the buffer holds a batch
                read = sanity(self.model, step)
                if read:
                    pairs.append((diag_csv_path, SANITY_FIELDS, {**{k: "" for k in SANITY_FIELDS}, **ids, **read}))
            write_rows(run_dir, pairs)
            spec.evaluated(self.model, step)
            if step % spec.checkpoint_freq == 0 and step < spec.steps:
                pending.append((step, wall))
            return True

    model.learn(spec.steps - start_step, callback=Evaluate(), reset_num_timesteps=checkpoint is None)
    spec.finished(model)
    if save_dir:
        os.makedirs(save_dir, exist_ok=True)
        model.save(os.path.join(save_dir, f"{spec.algo}-{spec.divergence}-{spec.env}-seed{spec.seed}-{spec.steps}"))
    finish_run(run_dir)
    return status


def run_one_offline(
    spec: OfflineRunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None = None,
    data_dir: str | None = None,
) -> str:
    """
    Run the offline ``spec`` to its end, from its checkpoint if there is one (``"finished"``, ``"resumed"`` or
    ``"started"``). The evaluation env is reseeded from the run's seed and the step, so an evaluation depends on the
    model alone; a continuation reseeds every generator from the run's seed and its step.
    """
    from sb3_frpo.datasets import evaluate_normalized, load_dataset

    if is_finished(spec, csv_path):
        return "finished"
    path = dataset_path(spec, data_dir)
    if not os.path.exists(path):
        raise SystemExit(
            f"{spec.run_id}: no dataset at {path}; build it with benchmarks/offline_datasets.py (--out "
            f"{os.path.dirname(path)}) or point $SB3_FRPO_DATA / --data-dir at it"
        )
    run_dir, checkpoint, start_step, wall_before = prepare_run(spec, csv_path, diag_csv_path, checkpoint_root)
    dataset = load_dataset(path)
    seed = spec.seed if checkpoint is None else resume_seed(spec.seed, start_step, spec.eval_freq)
    commit, start, fmt = git_commit(), time.perf_counter(), spec.rows

    def evaluate(policy: Any, step: int, diag: dict, writers: dict[str, Callable[[Any], Any]]) -> None:
        result = evaluate_normalized(policy, spec.env, n_episodes=spec.eval_episodes, seed=10_000 + spec.seed * 100_003 + step)
        wall = round(wall_before + time.perf_counter() - start, 1)
        ids = spec.row_ids(commit, step)
        row = {**ids, **spec.measured(result), "wall_s": wall}
        pairs = [(csv_path, list(fmt.fields), row)]
        if fmt.diag_fields:
            diag_row = {**{k: "" for k in fmt.diag_fields}, **ids, "rss_mb": resident_memory_mb(), **diag}
            pairs.append((diag_csv_path, list(fmt.diag_fields), diag_row))
        if step == spec.gradient_steps:
            pairs = spec.final_rows(row) + pairs  # before the row that finishes the run: a kill between re-writes them
        write_rows(run_dir, pairs)
        if step % spec.checkpoint_freq == 0 and step < spec.gradient_steps:
            save_checkpoint(run_dir, None, step, wall, writers)

    if spec.learner == "frpo":
        from stable_baselines3.common.callbacks import BaseCallback

        from sb3_frpo import OfflineFRPO

        if checkpoint is None:
            model = OfflineFRPO("MlpPolicy", None, dataset=dataset, divergence=spec.divergence, seed=seed, **spec.kwargs)
        else:
            model = OfflineFRPO.load(os.path.join(checkpoint["dir"], "model.zip"), dataset=dataset, device="cpu")
            model.set_random_seed(seed)

        class Evaluate(BaseCallback):
            def _on_step(self) -> bool:
                if self.num_timesteps % spec.eval_freq == 0:
                    evaluate(self.model, self.num_timesteps, offline_frpo_diagnostics(self.model), {"model.zip": model.save})
                return True

        model.learn(spec.gradient_steps - start_step, callback=Evaluate(), reset_num_timesteps=checkpoint is None)
    else:
        import d3rlpy
        from d3rlpy.algos.utility import build_scalers_with_transition_picker

        from benchmarks._common import d3rlpy_learner

        d3rlpy.seed(seed)
        algo, mdp = d3rlpy_learner(spec.learner, dataset, spec.gradient_steps)
        if checkpoint is not None:  # the networks, optimizers and learning-rate schedules; the scalers from the data
            build_scalers_with_transition_picker(algo, mdp)
            algo.build_with_dataset(mdp)
            algo.load_model(os.path.join(checkpoint["dir"], "model.pt"))
            algo.set_grad_step(start_step)

        def on_epoch(algo_: Any, epoch: int, total_step: int) -> None:
            evaluate(_Greedy(algo_), start_step + total_step, {}, {"model.pt": algo_._impl.save_model})

        algo.fit(
            mdp,
            n_steps=spec.gradient_steps - start_step,
            n_steps_per_epoch=spec.eval_freq,
            show_progress=False,
            save_interval=10**9,
            logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
            epoch_callback=on_epoch,
        )
    finish_run(run_dir)
    return "started" if checkpoint is None else "resumed"


# --- many runs, a few processes at a time --------------------------------------------------------------------------


def run_all(
    specs: list[RunSpec] | list[OfflineRunSpec],
    csv_path: str,
    diag_csv_path: str,
    jobs: int = 2,
    checkpoint_root: str | None = None,
    threads: int = 1,
    data_dir: str | None = None,
    diagnostics: str = "runs",
    save_dir: str | None = None,
) -> dict[str, int]:
    """
    Run every unfinished spec, each in its own process (its log in ``<checkpoint_root>/<run id>/log.txt``), at most
    ``jobs`` at a time; returns each run's exit code (0 for the finished ones skipped). ``diagnostics`` and
    ``save_dir``: online runs, as :func:`run_one` takes them.
    """
    if diagnostics not in DIAGNOSTICS:
        raise ValueError(f"diagnostics must be one of {list(DIAGNOSTICS)}, got {diagnostics!r}")
    if jobs < 1:
        raise ValueError(f"jobs must be a positive integer, got {jobs!r}")
    root = checkpoint_root or default_checkpoint_root()
    todo = [s for s in specs if not is_finished(s, csv_path)]
    codes = {s.run_id: 0 for s in specs if s not in todo}
    for s in specs:
        if s not in todo:
            print(f"{s.run_id}: finished (its step-{s.budget} row is in {csv_path})", flush=True)
    running: list[tuple[RunSpec, subprocess.Popen, Any]] = []
    elsewhere: list[RunSpec] = []  # runs another process holds (claim): waited for, taken over if it stops short
    while todo or running or elsewhere:
        while todo and len(running) < jobs:
            spec = todo.pop(0)
            if is_claimed(os.path.join(root, spec.run_id)):
                print(f"{spec.run_id}: running in another process; waiting for it", flush=True)
                elsewhere.append(spec)
                continue
            if is_finished(spec, csv_path):  # finished by another process since the list was made
                codes[spec.run_id] = 0
                continue
            os.makedirs(os.path.join(root, spec.run_id), exist_ok=True)
            log = open(os.path.join(root, spec.run_id, "log.txt"), "a")
            cmd = [sys.executable, "-m", "benchmarks.runner", "--spec", spec.to_json(), "--csv", csv_path]
            cmd += ["--diag-csv", diag_csv_path, "--checkpoint-root", root, "--threads", str(threads)]
            options = {"--data-dir": data_dir, "--diagnostics": diagnostics if diagnostics != "runs" else None}
            cmd += [x for flag, value in {**options, "--save-dir": save_dir}.items() if value for x in (flag, value)]
            print(f"{spec.run_id}: running (log {log.name})", flush=True)
            env = {**package_env(), "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
            running.append((spec, subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env), log))
        time.sleep(1.0)
        for item in list(running):
            spec, proc, log = item
            if proc.poll() is not None:
                log.close()
                running.remove(item)
                if proc.returncode == CLAIMED:  # another process claimed it between the look and the start
                    print(f"{spec.run_id}: running in another process; waiting for it", flush=True)
                    elsewhere.append(spec)
                    continue
                codes[spec.run_id] = proc.returncode
                print(f"{spec.run_id}: exit code {proc.returncode}", flush=True)
        for spec in list(elsewhere):
            if not is_claimed(os.path.join(root, spec.run_id)):
                elsewhere.remove(spec)
                if is_finished(spec, csv_path):
                    codes[spec.run_id] = 0
                    print(f"{spec.run_id}: finished in another process", flush=True)
                else:  # that process stopped before the end: this one continues the run from its checkpoint
                    todo.insert(0, spec)
    return codes


def run_spec(
    spec: RunSpec | OfflineRunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None = None,
    diagnostics: str = "runs",
    data_dir: str | None = None,
    save_dir: str | None = None,
) -> str:
    """Run ``spec`` in this process (the caller holds its claim): :func:`run_one_offline` or :func:`run_one`."""
    if isinstance(spec, OfflineRunSpec):
        return run_one_offline(spec, csv_path, diag_csv_path, checkpoint_root, data_dir)
    return run_one(spec, csv_path, diag_csv_path, checkpoint_root, diagnostics, save_dir)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--spec", required=True, help="the run, as RunSpec's JSON")
    parser.add_argument("--csv", required=True)
    parser.add_argument("--diag-csv", required=True)
    parser.add_argument("--checkpoint-root", default=None)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--data-dir", default=None, help="offline runs: where <env>-<dataset>.hdf5 lie")
    parser.add_argument("--diagnostics", default="runs", help=f"online runs: one of {list(DIAGNOSTICS)}")
    parser.add_argument("--save-dir", default=None, help="online runs: save the final model here")
    args = parser.parse_args()
    spec = spec_from_json(args.spec)
    import torch as th

    th.set_num_threads(args.threads)
    held = claim(os.path.join(args.checkpoint_root or default_checkpoint_root(), spec.run_id))
    if held is None:
        print(f"{spec.run_id}: running in another process (its {CLAIM_FILE} is held); not started", flush=True)
        sys.exit(CLAIMED)
    status = run_spec(spec, args.csv, args.diag_csv, args.checkpoint_root, args.diagnostics, args.data_dir, args.save_dir)
    print(f"{spec.run_id}: {status}", flush=True)


if __name__ == "__main__":
    main()
