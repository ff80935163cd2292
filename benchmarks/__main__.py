"""
The benchmarks by experiment name (benchmarks/registry.py), run on Ray (benchmarks/engine.py):

    python -m benchmarks run --list                          # every experiment, one a line
    python -m benchmarks run awr awr-recipe --jobs 2         # a local Ray on this machine, two runs at a time
    python -m benchmarks run awr-recipe-envs --env Walker2d-v5 --seeds 1
    python -m benchmarks run awr --address HEAD:6379 --out /shared/rows --runs /shared/runs   # a Ray cluster
    python -m benchmarks run --backlog benchmarks/backlog.txt --jobs 2   # the backlog: experiments in order
    python -m benchmarks summarize awr-recipe                # the experiment's summary, from its rows
    python -m benchmarks rows "Rows: ..."                    # commit the rows so far, with every summary of them

A run already finished (its final row in the CSV) is skipped; an unfinished one continues from its checkpoint
(``--runs``, default ``$SB3_FRPO_RUNS`` or ``~/.cache/sb3-frpo/runs``). The rows go to the experiment's own files
(the committed ones under docs/results), or under ``--out`` at the same relative paths.
"""

from __future__ import annotations

import argparse
import os
import sys

from benchmarks.engine import Job, execute
from benchmarks.registry import Experiment, experiment, registry

MACHINES = os.path.join("docs", "results", "machines.csv")


def record_machine(path: str = MACHINES) -> None:
    """
    A line of ``docs/results/machines.csv`` for this start: the date, the commit, the CPU, its cores and whether it has
    native bfloat16 (the CPU changes the floating point, so the same seed takes another trajectory, and the wall
    times: bf16 is emulated without AVX512-BF16/AMX).
    """
    import datetime
    import subprocess

    from benchmarks._common import append_csv

    with open("/proc/cpuinfo") as f:
        cpuinfo = f.read()
    model = next((line.split(":", 1)[1].strip() for line in cpuinfo.splitlines() if line.startswith("model name")), "?")
    flags = set(next((line.split(":", 1)[1].split() for line in cpuinfo.splitlines() if line.startswith("flags")), []))
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    row = {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "commit": commit,
        "cpu": model.replace(",", " "),
        "cores": len(os.sched_getaffinity(0)),
        "native_bf16": "yes" if flags & {"avx512_bf16", "amx_bf16"} else "no",
    }
    append_csv(path, list(row), row, echo=False)


def rows_at(path: str, out: str | None) -> str:
    """An experiment's rows file, under ``out`` (at its relative path) where given."""
    return path if out is None else os.path.join(out, os.path.relpath(path) if not os.path.isabs(path) else path[1:])


def backlog(path: str) -> list[tuple[str, list[str] | None, list[int] | None]]:
    """
    A backlog file: one experiment a line, ``NAME [--env ENV ...] [--seeds SEED ...]``, in the order to run them;
    ``#`` starts a comment.
    """
    parser = argparse.ArgumentParser(prog=path, add_help=False, exit_on_error=False, allow_abbrev=False)
    parser.add_argument("name")
    parser.add_argument("--env", nargs="+", default=None)
    parser.add_argument("--seeds", type=int, nargs="+", default=None)
    lines = []
    with open(path) as f:
        for number, text in enumerate(f, 1):
            words = text.split("#")[0].split()
            if not words:
                continue
            try:
                item, rest = parser.parse_known_args(words)
            except (argparse.ArgumentError, SystemExit) as e:
                raise SystemExit(f"{path}:{number}: {text.strip()!r}: {e}") from None
            if rest:
                raise SystemExit(f"{path}:{number}: {text.strip()!r}: unknown {rest} (NAME [--env ...] [--seeds ...])")
            lines.append((item.name, item.env, item.seeds))
    return lines


def _run(args: argparse.Namespace) -> int:
    if args.list:
        print("\n".join(item.line() for item in registry().values()))
        return 0
    wanted = [(name, args.env, args.seeds) for name in args.names] + (backlog(args.backlog) if args.backlog else [])
    if not wanted and args.backlog:
        print(f"{args.backlog}: no experiment left to run")
        return 0
    if not wanted:
        raise SystemExit("name the experiments to run, or --backlog FILE (python -m benchmarks run --list lists them)")
    found: dict[str, Experiment] = {name: experiment(name) for name, _, _ in wanted}
    chosen = list(found.values())
    jobs: list[Job] = []
    for name, envs, seeds in wanted:
        item = found[name]
        specs = item.runs(envs, seeds)
        data_dir = args.data_dir or (item.prepare() if item.prepare is not None and specs else item.data_dir)
        jobs += [
            Job(spec, rows_at(item.csv, args.out), rows_at(item.diag_csv, args.out), item.diagnostics, data_dir)
            for spec in specs
        ]
    for job in jobs:
        os.makedirs(os.path.dirname(os.path.abspath(job.csv)), exist_ok=True)
    if args.out is None:  # the committed rows: which machine ran them (the CPU changes the floating point)
        record_machine()
    status = execute(jobs, parallel=args.jobs, address=args.address, checkpoint_root=args.runs, threads=args.threads)
    failed = {run: state for run, state in status.items() if state.startswith("failed")}
    if args.out is None and not args.no_summary:
        for item in chosen:
            if item.summarize is not None:
                print("\n".join(f"wrote {path}" for path in item.summarize()))
    if failed:
        print(f"{len(failed)} of {len(status)} runs failed: {failed}", file=sys.stderr)
        return 1
    return 0


def _summarize(args: argparse.Namespace) -> int:
    for name in args.names:
        item = experiment(name)
        if item.summarize is None:
            print(f"{name}: its rows are its summary ({item.csv})")
            continue
        print("\n".join(f"wrote {path}" for path in item.summarize()))
    return 0


def _rows(args: argparse.Namespace) -> int:
    """Commit the rows as they are now, with every summary written from exactly those rows (runs may go on appending
    meanwhile: the summaries are written from the staged copy, ``benchmarks/summaries.py --staged``)."""
    import subprocess

    subprocess.run(["git", "add", "docs/results"], check=True)
    summaries = subprocess.run(
        [sys.executable, "-m", "benchmarks.summaries", "--staged"], check=True, capture_output=True, text=True
    ).stdout
    written = [line for line in summaries.splitlines() if line.startswith("docs/results/")]
    if written:
        subprocess.run(["git", "add", "--", *written], check=True)
    subprocess.run(["git", "commit", "-q", "-m", args.message], check=True)
    subprocess.run(["git", "log", "--oneline", "-1"], check=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    run = commands.add_parser("run", help="run experiments by name (their unfinished runs)")
    run.add_argument("names", nargs="*", help="experiments (run --list)")
    run.add_argument("--list", action="store_true", help="list every experiment and exit")
    run.add_argument("--backlog", default=None, help="a file of experiments to run in order (NAME [--env ...] [--seeds ...])")
    run.add_argument("--env", nargs="+", default=None, help="only these of the experiments' envs")
    run.add_argument("--seeds", type=int, nargs="+", default=None, help="only these of the experiments' seeds")
    run.add_argument("--jobs", type=int, default=2, help="runs at a time on a local Ray (default 2)")
    run.add_argument("--address", default=None, help="a running Ray cluster's address (HEAD:6379); default: a local Ray")
    run.add_argument("--out", default=None, help="write the rows under this folder (shared storage on a cluster)")
    run.add_argument("--runs", default=None, help="the checkpoints' folder (default $SB3_FRPO_RUNS or ~/.cache/sb3-frpo/runs)")
    run.add_argument("--threads", type=int, default=1, help="torch threads per run (default 1)")
    run.add_argument(
        "--data-dir", default=None, help="offline runs: where <env>-<dataset>.hdf5 lie (default: each experiment's own)"
    )
    run.add_argument("--no-summary", action="store_true", help="do not write the experiments' summaries after the runs")
    summarize = commands.add_parser("summarize", help="write experiments' summaries from their rows")
    summarize.add_argument("names", nargs="+")
    rows = commands.add_parser("rows", help="commit the rows so far with every summary written from them")
    rows.add_argument("message", nargs="?", default="Rows")
    args = parser.parse_args(argv)
    return {"run": _run, "summarize": _summarize, "rows": _rows}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
