"""What the benchmark scripts share: the commit stamp of their rows, the CSV appender, d3rlpy's IQL as configured."""

from __future__ import annotations

import csv
import fcntl
import os
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

#: RL Zoo entry keys that are not constructor arguments (learning.py and paper_table.py read zoo entries).
ZOO_ONLY_KEYS = frozenset({"n_timesteps", "policy", "n_envs", "env_wrapper", "frame_stack", "normalize", "callback"})


#: The repository's root: the benchmarks run from it (``python -m benchmarks run NAME``, ``python -m benchmarks.<tool>``).
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def package_env(**extra: str) -> dict[str, str]:
    """This process's environment, with the repository's root first on ``PYTHONPATH``: a child process started as
    ``python -m benchmarks.<module>`` finds the package whatever its working directory."""
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": ROOT + (os.pathsep + path if path else ""), **extra}


@contextmanager
def locked(path: str) -> Iterator[None]:
    """An exclusive lock on ``path + '.lock'`` (runs in other processes append to the same CSV)."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path + ".lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def git_commit() -> str:
    """
    The short commit of the code that runs, ``+dirty`` when tracked files other than the result files
    (``docs/results/``, which the benchmarks append to while they run) differ from it.
    """
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no", "--", ".", ":!docs/results"],
            capture_output=True,
            text=True,
            check=False,
        )
        return out.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def append_csv(path: str, fields: list[str], row: dict, echo: bool = False) -> None:
    """
    The benchmarks' one row writer: append ``row`` under the file's lock (other processes append to the same CSV),
    flushed to disk, Unix line ends, the header first when the file is new or empty; a file written with other
    columns (an older version) is first rewritten with ``fields``. ``echo``: print the row too, for the run's log.
    """
    with locked(path):
        new = not os.path.exists(path) or os.path.getsize(path) == 0
        if not new:
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                old_fields, old_rows = list(reader.fieldnames or []), list(reader)
            if old_fields != fields:
                with open(path, "w", newline="") as f:
                    writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
                    writer.writeheader()
                    writer.writerows({k: r.get(k, "") for k in fields} for r in old_rows)
        with open(path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
            if new:
                writer.writeheader()
            writer.writerow(row)
            f.flush()
            os.fsync(f.fileno())
    if echo:
        print(row, flush=True)


def mean_sd(values: Any, digits: int = 0, show_n: bool = False) -> str:
    """
    ``mean ± sd`` over seeds, the sample std (ddof=1), every table's spread; one seed's value alone (a spread of
    one value is not 0, it is unknown); with ``show_n``, `` (n = k)`` after it; empty for no values.
    """
    values = [float(v) for v in values]
    if not values:
        return ""
    n = f" (n = {len(values)})" if show_n else ""
    if len(values) == 1:
        return f"{values[0]:.{digits}f}{n}"
    return f"{np.mean(values):.{digits}f} ± {np.std(values, ddof=1):.{digits}f}{n}"


def plot_seed_band(ax: Any, points: list[tuple[int, float]], label: str, **plot_kwargs: Any) -> None:
    """On ``ax``: the mean over seeds at each step of ``points`` ((step, value) of every seed), a min..max band."""
    steps = sorted({step for step, _ in points})
    by_step = [[value for s, value in points if s == step] for step in steps]
    n = max(len(v) for v in by_step)
    ax.plot(steps, [np.mean(v) for v in by_step], label=f"{label} (n={n})", **plot_kwargs)
    ax.fill_between(steps, [np.min(v) for v in by_step], [np.max(v) for v in by_step], alpha=0.15)


def plot_bands(
    path: str,
    curves: dict[str, list[tuple[int, float]]],
    xlabel: str,
    ylabel: str,
    title: str,
    legend_size: int = 8,
    **plot_kwargs: Any,
) -> str:
    """
    One PNG at ``path``: each curve of ``curves`` (label -> (step, value) of every seed) as its mean over seeds with
    a min..max band (:func:`plot_seed_band`), labels sorted; returns ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label in sorted(curves):
        plot_seed_band(ax, curves[label], label, **plot_kwargs)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=legend_size)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def d3rlpy_iql(dataset: Any, steps: int, device: str = "cpu") -> tuple[Any, Any]:
    """
    d3rlpy's IQL configured as IQL's paper (expectile 0.7, β = 3, weight cap 100, rewards scaled by 1000/return range,
    cosine actor schedule over ``steps``; 256x256, batch 256) and the dataset as its ``MDPDataset``.
    """
    import d3rlpy

    mdp = d3rlpy.dataset.MDPDataset(
        observations=dataset.observations,
        actions=dataset.actions,
        rewards=dataset.rewards,
        terminals=dataset.terminals.astype(np.float32),
        timeouts=dataset.timeouts.astype(np.float32),
    )
    cosine = d3rlpy.optimizers.CosineAnnealingLRFactory(T_max=steps)
    iql = d3rlpy.algos.IQLConfig(
        batch_size=256,
        expectile=0.7,
        weight_temp=3.0,
        max_weight=100.0,
        reward_scaler=d3rlpy.preprocessing.ReturnBasedRewardScaler(multiplier=1000.0),
        actor_optim_factory=d3rlpy.optimizers.AdamFactory(lr_scheduler_factory=cosine),
    ).create(device="cuda:0" if device.startswith("cuda") else "cpu:0")
    return iql, mdp


def d3rlpy_learner(name: str, dataset: Any, steps: int, device: str = "cpu") -> tuple[Any, Any]:
    """
    d3rlpy's ``iql`` (:func:`d3rlpy_iql`) or ``td3bc`` (TD3+BC as its paper: α = 2.5, observations standardized;
    256x256, batch 256) and the dataset as its ``MDPDataset``.
    """
    import d3rlpy

    if name not in ("iql", "td3bc"):
        raise ValueError(f"unknown d3rlpy learner {name!r}; choose 'iql' or 'td3bc'")
    iql, mdp = d3rlpy_iql(dataset, steps, device)
    if name == "iql":
        return iql, mdp
    td3bc = d3rlpy.algos.TD3PlusBCConfig(
        batch_size=256, alpha=2.5, observation_scaler=d3rlpy.preprocessing.StandardObservationScaler()
    ).create(device="cuda:0" if device.startswith("cuda") else "cpu:0")
    return td3bc, mdp


def d3rlpy_fit(iql: Any, mdp: Any, steps: int) -> None:
    """``steps`` gradient steps, quietly (no progress bar, no logs, no model files)."""
    import d3rlpy

    iql.fit(
        mdp,
        n_steps=steps,
        n_steps_per_epoch=steps,
        show_progress=False,
        save_interval=10**9,
        logger_adapter=d3rlpy.logging.NoopAdapterFactory(),
    )
