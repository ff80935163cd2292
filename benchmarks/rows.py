"""
The rows of the benchmarks' runs: their columns (one :class:`RowFormat` per kind of run), reading them, and removing
or restoring a run's rows past a step (a resumed run measures those again). Every row is written by
``benchmarks._common.append_csv``.
"""

from __future__ import annotations

import csv
import dataclasses
import os

from benchmarks._common import append_csv, locked

#: The columns of docs/results/learning.csv.
FIELDS = ["commit", "algo", "divergence", "variant", "env", "seed", "step", "mean_return", "std_return", "wall_s"]
#: The diagnostics of each evaluation (empty cells where a learner has no such quantity).
DIAG_FIELDS = [
    "commit",
    "algo",
    "divergence",
    "variant",
    "env",
    "seed",
    "step",
    "rss_mb",
    "lambda",
    "clip_ratio",
    "weight_capped_ratio",
    "weight_mean",
    "policy_std",
    "advantage_scale",
    "temperature",
]
#: The offline rows (docs/results/offline_protocol/): D4RL normalized scores against gradient steps.
#: What identifies an offline row: the run and the gradient step it was measured at.
OFFLINE_IDS = ["commit", "learner", "divergence", "variant", "env", "dataset", "seed", "gradient_steps"]
OFFLINE_FIELDS = [*OFFLINE_IDS, "normalized_score", "normalized_std", "return_mean", "wall_s"]
OFFLINE_DIAG_FIELDS = [*OFFLINE_IDS, "rss_mb", "lambda", "clip_ratio", "weight_capped_ratio", "weight_mean", "temperature"]


@dataclasses.dataclass(frozen=True)
class RowFormat:
    """How a kind of run writes its rows: the columns, the columns that identify a run, the column of its step."""

    fields: tuple[str, ...]
    diag_fields: tuple[str, ...]
    key_fields: tuple[str, ...]
    step_field: str

    def key_of(self, row: dict) -> tuple[str, ...]:
        return tuple(str(row.get(k) or "") for k in self.key_fields)


#: The replay step's readings of each evaluation (sb3_frpo.common.diagnostics), in their own CSV beside
#: ``diag_csv`` (``step_diagnostics.csv``; the diagnostics' columns stay as their committed rows have them): the
#: correlation of the weights with G − V, the between-state share of the advantage's variance, the shares of
#: the policy's mean actions and of the replay actions at the bounds, and the correlation of the advantage's
#: within-state part ``A − b(s)`` with G − V (empty in the rows written before it was read).
STEP_DIAG_FIELDS = [
    *DIAG_FIELDS[:7],  # the row's identity: commit, algo, divergence, variant, env, seed, step
    "weight_return_corr",
    "between_state_share",
    "mean_action_at_bounds",
    "replay_action_at_bounds",
    "within_state_return_corr",
]
STEP_DIAG_FILE = "step_diagnostics.csv"


def step_diag_path(diag_csv_path: str) -> str:
    """Where the replay step's readings of the runs whose diagnostics go to ``diag_csv_path`` go."""
    return os.path.join(os.path.dirname(diag_csv_path), STEP_DIAG_FILE)


ONLINE = RowFormat(tuple(FIELDS), tuple(DIAG_FIELDS), ("algo", "divergence", "variant", "env", "seed"), "step")
OFFLINE = RowFormat(
    tuple(OFFLINE_FIELDS),
    tuple(OFFLINE_DIAG_FIELDS),
    ("learner", "divergence", "variant", "env", "dataset", "seed"),
    "gradient_steps",
)
#: The learning curves' diagnostics (benchmarks/learning.py's ``sanity.csv``; FRPO's runs only): λ, C, the capped
#: share and the mean weight on a fresh replay batch, the f-divergence between the policy at this evaluation and at
#: the previous one (:func:`policy_f_divergence`; NaN at a run's or a continuation's first), σ, and the per-state
#: step's effective sample size and τ.
SANITY_FIELDS = [
    *DIAG_FIELDS[:7],
    "lambda",
    "clip_ratio",
    "weight_capped_ratio",
    "weight_mean",
    "policy_divergence",
    "policy_std",
    "weight_ess",
    "temperature",
]
SANITY = RowFormat(tuple(FIELDS), tuple(SANITY_FIELDS), ONLINE.key_fields, "step")
#: The online runs' diagnostics by name (``run_all(..., diagnostics=NAME)``): the long runs' (``diag_csv`` in
#: :data:`DIAG_FIELDS`, and the replay step's readings beside it) and the learning curves' (:data:`SANITY_FIELDS`).
DIAGNOSTICS = {"runs": ONLINE, "sanity": SANITY}
#: The goal-conditioned runs' columns (benchmarks/her.py, docs/results/her.csv).
HER_FIELDS = ["commit", "algo", "bits", "seed", "step", "success_rate", "mean_return", "wall_s"]
HER = RowFormat(tuple(HER_FIELDS), (), ("algo", "bits", "seed"), "step")
#: The behaviour run's columns (benchmarks/behaviour.py, docs/results/behaviour.csv): one run per (env, seed).
BEHAVIOUR_FIELDS = [
    "commit", "env", "seed", "step", "deterministic_return", "stochastic_return", "normalized_stochastic", "wall_s",
]  # fmt: skip
BEHAVIOUR = RowFormat(tuple(BEHAVIOUR_FIELDS), (), ("env", "seed"), "step")
#: benchmarks/offline.py's columns: every evaluation (``--curve-csv``) and one row per finished run (``--csv``).
COMPARISON_FIELDS = [
    "commit", "env", "dataset", "learner", "seed", "gradient_steps", "normalized_score", "normalized_std", "wall_s",
    "frpo_kwargs",
]  # fmt: skip
COMPARISON_RUN_FIELDS = [
    "commit", "env", "dataset", "learner", "seed", "gradient_steps", "normalized_score", "gradient_steps_per_s",
    "wall_s", "frpo_kwargs",
]  # fmt: skip
COMPARISON = RowFormat(tuple(COMPARISON_FIELDS), (), ("env", "dataset", "learner", "seed", "frpo_kwargs"), "gradient_steps")
COMPARISON_RUN = RowFormat(tuple(COMPARISON_RUN_FIELDS), (), COMPARISON.key_fields, "gradient_steps")


def read_rows(path: str) -> list[dict]:
    if not os.path.exists(path):
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def row_key(row: dict) -> tuple[str, ...]:
    """The online run a row belongs to: (algo, divergence, variant, env, seed)."""
    return ONLINE.key_of(row)


def drop_rows(path: str, fields: list[str], key: tuple, after_step: int, fmt: RowFormat = ONLINE) -> int:
    """Remove the rows of run ``key`` with ``step > after_step`` (atomically, under the lock); how many went."""
    with locked(path):
        rows = read_rows(path)
        keep = [r for r in rows if not (fmt.key_of(r) == key and int(r[fmt.step_field]) > after_step)]
        if len(keep) == len(rows):
            return 0
        tmp = path + ".tmp"
        with open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n")
            writer.writeheader()
            writer.writerows({k: r.get(k, "") for k in fields} for r in keep)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    return len(rows) - len(keep)


def restore_rows(path: str, fields: list[str], own_copy: str, key: tuple, up_to_step: int, fmt: RowFormat = ONLINE) -> int:
    """
    Append to ``path`` the rows of run ``key`` up to ``up_to_step`` that its own copy (``own_copy``, written beside
    the checkpoint) has and ``path`` lacks: rows written before a stop but not committed, when the repository's work
    tree is laid anew. How many were restored.
    """
    step = fmt.step_field
    have = {int(r[step]) for r in read_rows(path) if fmt.key_of(r) == key}
    missing = [
        r for r in read_rows(own_copy) if fmt.key_of(r) == key and int(r[step]) <= up_to_step and int(r[step]) not in have
    ]
    for r in sorted(missing, key=lambda r: int(r[step])):
        append_csv(path, fields, {k: r.get(k, "") for k in fields}, echo=False)
    return len(missing)


def write_rows(run_dir: str, pairs: list[tuple[str, list[str], dict]]) -> None:
    """Append each ``(csv, fields, row)`` to its CSV and to the run's own copy beside its checkpoint."""
    for path, fields, values in pairs:
        append_csv(path, fields, values, echo=True)
        # the run's own copy: a work tree laid anew (rows not committed) loses none
        append_csv(os.path.join(run_dir, os.path.basename(path)), fields, values, echo=False)
