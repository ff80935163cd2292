"""
A run's checkpoints and claim: the folder ``<checkpoint_root>/<run id>/`` (``$SB3_FRPO_RUNS`` or
``~/.cache/sb3-frpo/runs``), each checkpoint's files written atomically and ``latest.json`` pointed at it only then,
the rows a resumed run drops or restores, and the lock (``claim.lock``) that the process running a run holds.
"""

from __future__ import annotations

import fcntl  # the claims
import json
import os
from collections.abc import Callable
from typing import Any

from benchmarks.rows import ONLINE, STEP_DIAG_FIELDS, RowFormat, drop_rows, restore_rows, step_diag_path
from benchmarks.specs import OfflineRunSpec, RunSpec

#: Names the run's last complete checkpoint (its step, the wall time so far, its directory, its files).
LATEST_FILE = "latest.json"


def default_checkpoint_root() -> str:
    return os.environ.get("SB3_FRPO_RUNS") or os.path.join(os.path.expanduser("~"), ".cache", "sb3-frpo", "runs")


# --- the result CSVs, shared by runs that write at the same time ---------------------------------------------------


#: The exit code of a run that another process is running (its claim is held): ``run_all`` waits for that process.
CLAIMED = 75
CLAIM_FILE = "claim.lock"


def claim(run_dir: str) -> int | None:
    """
    Claim the run of ``run_dir`` for this process: an exclusive lock on its ``claim.lock``, held as long as the
    returned descriptor is open (the process's end releases it, a SIGKILL too); ``None`` when another process holds it.
    Two lanes (or two commands) given the same runs thus share them instead of running one twice.
    """
    os.makedirs(run_dir, exist_ok=True)
    fd = os.open(os.path.join(run_dir, CLAIM_FILE), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def is_claimed(run_dir: str) -> bool:
    """Whether another process holds the run's claim (:func:`claim`) at this moment."""
    fd = claim(run_dir)
    if fd is None:
        return True
    os.close(fd)
    return False


#: The files of an online checkpoint (a latest.json without a "files" list names these).
ONLINE_FILES = ("model.zip", "replay_buffer.pkl")


def save_checkpoint(
    run_dir: str, model: Any, step: int, wall_s: float, writers: dict[str, Callable[[Any], Any]] | None = None
) -> None:
    """
    The run's files in ``ckpt-<step>/`` (each written atomically), then ``latest.json`` naming them (atomically
    too), then the older checkpoints removed: a kill at any point leaves one complete checkpoint that ``latest.json``
    names. ``writers``: file name -> a function writing it to a binary file; by default the model and its replay
    buffer (an online run).
    """
    import pickle
    import shutil

    from sb3_frpo.common.checkpoints import atomic_write

    if writers is None:
        writers = {
            "model.zip": model.save,
            "replay_buffer.pkl": lambda f: pickle.dump(model.replay_buffer, f, protocol=pickle.HIGHEST_PROTOCOL),
        }
    ckpt = os.path.join(run_dir, f"ckpt-{step}")
    os.makedirs(ckpt, exist_ok=True)
    for name, write in writers.items():
        atomic_write(os.path.join(ckpt, name), write)
    latest = {"num_timesteps": step, "wall_s": wall_s, "dir": ckpt}
    if tuple(writers) != ONLINE_FILES:
        latest["files"] = list(writers)
    atomic_write(os.path.join(run_dir, LATEST_FILE), lambda f: f.write(json.dumps(latest).encode()))
    for name in os.listdir(run_dir):
        if name.startswith("ckpt-") and os.path.join(run_dir, name) != ckpt:
            shutil.rmtree(os.path.join(run_dir, name), ignore_errors=True)


def load_checkpoint(run_dir: str) -> dict | None:
    """``{"num_timesteps", "wall_s", "dir"}`` of the run's last complete checkpoint, or ``None``."""
    path = os.path.join(run_dir, LATEST_FILE)
    if not os.path.exists(path):
        return None
    with open(path) as f:
        latest = json.load(f)
    files = [os.path.join(latest["dir"], name) for name in latest.get("files", ONLINE_FILES)]
    return latest if all(os.path.exists(p) for p in files) else None


def prepare_run(
    spec: RunSpec | OfflineRunSpec,
    csv_path: str,
    diag_csv_path: str,
    checkpoint_root: str | None,
    fmt: RowFormat | None = None,
) -> tuple:
    """
    The run's directory (with its spec), its last checkpoint (or ``None``), the step and wall time it continues
    from, with the rows past that step removed from the CSVs and the run's own copies, and the rows up to it that the
    CSVs lack restored from the copies. ``fmt``: the rows' format (default the spec's).
    """
    fmt = fmt or spec.rows
    run_dir = os.path.join(checkpoint_root or default_checkpoint_root(), spec.run_id)
    os.makedirs(run_dir, exist_ok=True)
    with open(os.path.join(run_dir, "spec.json"), "w") as f:
        f.write(spec.to_json())
    checkpoint = load_checkpoint(run_dir)
    start_step = 0 if checkpoint is None else int(checkpoint["num_timesteps"])
    wall_before = 0.0 if checkpoint is None else float(checkpoint["wall_s"])
    csvs = [(csv_path, list(fmt.fields))] + ([(diag_csv_path, list(fmt.diag_fields))] if fmt.diag_fields else [])
    if fmt is ONLINE:  # the replay step's readings, where a run writes them
        csvs.append((step_diag_path(diag_csv_path), STEP_DIAG_FIELDS))
    for path, fields in csvs:
        own = os.path.join(run_dir, os.path.basename(path))
        for target in (path, own):
            dropped = drop_rows(target, fields, spec.key, start_step, fmt)
            if dropped:
                print(
                    f"{spec.run_id}: removed {dropped} rows of {target} past step {start_step} (the lost continuation)",
                    flush=True,
                )
        restored = restore_rows(path, fields, own, spec.key, start_step, fmt)
        if restored:
            print(f"{spec.run_id}: restored {restored} rows of {path} from the run's own copy", flush=True)
    return run_dir, checkpoint, start_step, wall_before


def finish_run(run_dir: str) -> None:
    """The final row is written: the checkpoint's large files are no longer needed."""
    import shutil

    if os.path.exists(os.path.join(run_dir, LATEST_FILE)):
        os.remove(os.path.join(run_dir, LATEST_FILE))
    for name in os.listdir(run_dir):
        if name.startswith("ckpt-"):
            shutil.rmtree(os.path.join(run_dir, name), ignore_errors=True)


def resume_seed(seed: int, start_step: int, eval_freq: int) -> int:
    """The seed of a continuation from ``start_step``: fresh generators, reproducible from the run's seed and step."""
    return seed + 1_000_003 * (start_step // eval_freq)
