"""
The benchmarks' runs on Ray (https://docs.ray.io): each run is a Ray task of one CPU. With no address a local Ray
starts on this machine (``jobs`` runs at a time; nothing to set up); with ``address`` the runs go to a running Ray
cluster (``ray start --head`` on one machine, ``ray start --address=HEAD:6379`` on the others). Where Ray is not
installed and no address is given, the runs go to local processes instead (:func:`benchmarks.runner.run_all`: the
same runs, claims and checkpoints), with a line saying so.

A run resumes from its checkpoint wherever it starts (``benchmarks.runner``: checkpoints in ``checkpoint_root``,
rows past the checkpoint dropped on resume), so a worker killed mid-run costs a restart from the last checkpoint when
Ray retries its task, never a wrong or a duplicated row. Two processes given the same run share it (the runner's
claim): the second waits for the first. On a cluster, the rows' folder and the checkpoints must be on storage every
node sees at the same path (``--out``, ``--runs``), and the repository too (the workers import ``benchmarks`` from
it).

Why Ray, not submitit or Dask: docs/benchmarks_cluster.md.
"""

from __future__ import annotations

import contextlib
import os
import time
import traceback
from typing import Any

from benchmarks.runner import (
    OfflineRunSpec,
    RunSpec,
    claim,
    default_checkpoint_root,
    is_finished,
    run_spec,
    spec_from_json,
)

__all__ = ["RETRIES", "Job", "execute", "failure"]

#: How many times Ray starts a run again whose worker died (each time from the run's last checkpoint)
RETRIES = 3
#: Seconds between looks at a run another process holds
WAIT_S = 5.0


def _run(
    spec_json: str, csv: str, diag_csv: str, root: str, threads: int, diagnostics: str, data_dir: str | None = None
) -> str:
    """
    One run to its end, in this process (a Ray worker): from its checkpoint if there is one; waits while another
    process holds the run (the runner's claim). Its output goes to ``<root>/<run id>/log.txt``.

    :return: the runner's status (``"finished"``, ``"resumed"`` or ``"started"``)
    """
    import torch as th

    spec = spec_from_json(spec_json)
    th.set_num_threads(threads)
    run_dir = os.path.join(root, spec.run_id)
    held = claim(run_dir)
    while held is None:  # another process runs it: it finishes it, or stops and this one continues
        if is_finished(spec, csv):
            return "finished"
        time.sleep(WAIT_S)
        held = claim(run_dir)
    os.ftruncate(held, 0)
    os.write(held, f"{os.getpid()}\n".encode())  # which process runs it (the claim's file, while it is held)
    try:
        with open(os.path.join(run_dir, "log.txt"), "a") as log, contextlib.redirect_stdout(log):
            try:
                return run_spec(spec, csv, diag_csv, root, diagnostics, data_dir)
            except BaseException:
                traceback.print_exc(file=log)  # why the run stopped, in its own log beside its rows
                raise
    finally:
        os.close(held)


def failure(error: BaseException) -> str:
    """
    A failed task's status line: ``"failed: "``, then what the run itself raised (its type and the first line of its
    message, not Ray's wrapper around it) where Ray carries it, else the Ray error's own first line.
    """
    cause = getattr(error, "cause", None)
    shown = cause if isinstance(cause, BaseException) else error
    message = str(shown).strip().splitlines()
    return f"failed: {type(shown).__name__}" + (f": {message[0]}" if message else "")


def _run_locally(jobs: list[Job], parallel: int, root: str, threads: int) -> dict[str, str]:
    """Without Ray on this machine: the jobs by :func:`benchmarks.runner.run_all` (``parallel`` processes at a time,
    the same runs, claims and checkpoints), one call per rows file; each run's status as :func:`execute` gives it."""
    from benchmarks.runner import run_all

    status: dict[str, str] = {}
    groups: dict[tuple, list[Job]] = {}
    for job in jobs:
        groups.setdefault((job.csv, job.diag_csv, job.diagnostics, job.data_dir), []).append(job)
    for (csv, diag_csv, diagnostics, data_dir), group in groups.items():
        specs = [job.spec for job in group]
        codes = run_all(
            specs, csv, diag_csv, jobs=parallel, checkpoint_root=root, threads=threads, data_dir=data_dir,
            diagnostics=diagnostics,
        )  # type: ignore[arg-type]  # fmt: skip
        status.update({run: "finished" if code == 0 else f"failed: exit code {code}" for run, code in codes.items()})
    return status


class Job:
    """A run and where its rows go: ``spec``, the learning rows' ``csv``, the diagnostics' ``diag_csv``; an offline
    run's datasets in ``data_dir`` (``None``: the runner's default)."""

    def __init__(
        self, spec: RunSpec | OfflineRunSpec, csv: str, diag_csv: str, diagnostics: str = "runs", data_dir: str | None = None
    ):
        self.spec, self.csv, self.diag_csv, self.diagnostics = spec, csv, diag_csv, diagnostics
        self.data_dir = data_dir


def execute(
    jobs: list[Job],
    parallel: int = 2,
    address: str | None = None,
    checkpoint_root: str | None = None,
    threads: int = 1,
    retries: int = RETRIES,
) -> dict[str, str]:
    """
    Run every unfinished job on Ray: a local Ray of ``parallel`` CPUs, or the cluster at ``address``.

    :return: each run's status by run id (``"finished"`` for those skipped; ``"failed: ..."`` for a run that raised,
        or whose worker died more than ``retries`` times)
    """
    if parallel < 1:
        raise ValueError(f"parallel must be a positive integer, got {parallel!r}")
    root = os.path.abspath(checkpoint_root or default_checkpoint_root())
    status: dict[str, str] = {}
    todo = []
    for job in jobs:
        if is_finished(job.spec, job.csv):
            status[job.spec.run_id] = "finished"
            print(f"{job.spec.run_id}: finished (its step-{job.spec.budget} row is in {job.csv})", flush=True)
        else:
            todo.append(job)
    if not todo:
        return status
    try:
        import ray
    except ImportError:
        if address is not None:
            raise SystemExit("the benchmarks' engine is Ray: pip install -e '.[benchmarks]' (or pip install ray)") from None
        print("Ray is not installed (pip install -e '.[benchmarks]'): the runs go to local processes", flush=True)
        return {**status, **_run_locally(todo, parallel, root, threads)}
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))  # the repository: workers import from it
    path = os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)  # the caller's paths after it
    runtime_env = {"env_vars": {"PYTHONPATH": path, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}}
    if address is None:
        ray.init(num_cpus=parallel, include_dashboard=False, runtime_env=runtime_env, log_to_driver=False)
    else:
        ray.init(address=address, runtime_env=runtime_env, log_to_driver=False)
    try:
        # one CPU a run, a fresh worker process for each (max_calls=1), started again where its worker died
        task = ray.remote(num_cpus=1, max_calls=1, max_retries=retries, retry_exceptions=False)(_run)
        pending: dict[Any, Job] = {}
        for job in todo:
            data_dir = None if job.data_dir is None else os.path.abspath(job.data_dir)
            ref = task.options(name=job.spec.run_id).remote(
                job.spec.to_json(), os.path.abspath(job.csv), os.path.abspath(job.diag_csv), root, threads, job.diagnostics,
                data_dir,
            )  # fmt: skip
            pending[ref] = job
            print(f"{job.spec.run_id}: submitted (log {os.path.join(root, job.spec.run_id, 'log.txt')})", flush=True)
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                job = pending.pop(ref)
                try:
                    status[job.spec.run_id] = ray.get(ref)
                except ray.exceptions.RayError as e:
                    status[job.spec.run_id] = failure(e)
                print(f"{job.spec.run_id}: {status[job.spec.run_id]}", flush=True)
    finally:
        ray.shutdown()
    return status
