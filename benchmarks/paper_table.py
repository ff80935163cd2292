"""
The paper's Table 2 at its budget: FRPO on Hopper-v5, 1M env steps, seeds 1-3, each seed scored by the mean of its
last 5 evaluations (evaluation every 10k steps, 10 deterministic episodes on a separate env).

Settings: the RL Zoo entry of ``hyperparams/frpo.yml`` for the env (the paper's τ = 1, C_target = 0.15, β = 0.1,
Pearson; learning starts 10k, batch 256, learning rate 3e-4), everything else FRPO's default; for speed
``compile_update=True`` (held to the eager step by tests/test_compile.py), in ``--precision float32`` (the default
since issue #43; the rows before it ran ``--precision bf16``, whose Q and V were rounded to bfloat16 on machines
with native bf16). ``--mode paper`` is Algorithm 1 (``policy_actions="replay"``); ``--mode per-state`` the
per-state step with the defaults the online suite settles on (``--per-state-setting decided``: the stability study's
reading, benchmarks/stability.py); ``--mode sac`` SAC in the RL Zoo's MuJoCo setting (SB3's defaults and learning
starts 10k), the same protocol: the same-machine context of the published SAC figures.

The runs are resumable (benchmarks/runner.py): run the same command again after a stop and it continues each
unfinished run from its last checkpoint (every 50k steps, in ``$SB3_FRPO_RUNS`` or ``~/.cache/sb3-frpo/runs``) and
skips the finished ones. Two at a time, one torch thread each:

    python -m benchmarks.paper_table --mode per-state --env Walker2d-v5 --seeds 1 2 3 --per-state-setting decided --jobs 2
    python -m benchmarks.paper_table --mode sac --env Walker2d-v5 --seeds 1 --jobs 1
    python -m benchmarks.paper_table --table-only     # the table, curves and diagnostics from the CSVs

An investigation's run (one choice where the paper is silent, one seed, 300k steps, rows of its own):

    python -m benchmarks.paper_table --mode paper --seeds 1 --steps 300000 --label fixed-std \\
        --extra-kwargs '{"policy_kwargs": {"fixed_std": 0.4}}' --out docs/results/paper_table_investigation

Rows: ``docs/results/paper_table/learning.csv`` (the columns of docs/results/learning.csv) and ``diagnostics.csv``
(resident memory, λ, C, σ, the advantage scale at each evaluation).
"""

from __future__ import annotations

import argparse
import os

import yaml

from benchmarks._common import ROOT, ZOO_ONLY_KEYS
from benchmarks.runner import RunSpec, read_rows, run_all

OUT = os.path.join("docs", "results", "paper_table")
ZOO_YAML = os.path.join(ROOT, "hyperparams", "frpo.yml")
SPEED = {"compile_update": True}
PRECISIONS = ("float32", "bf16")
MODES = ("paper", "per-state", "sac", "awr")
#: The RL Zoo's SAC on MuJoCo (rl_zoo3/hyperparams/sac.yml, Hopper-v4 and the others): SB3's defaults but these.
ZOO_SAC = {"learning_starts": 10_000}


def zoo_entry(env_id: str) -> dict:
    """
    The constructor arguments of ``env_id``'s entry in hyperparams/frpo.yml but those of the recommended online
    setting (``RECOMMENDED_ONLINE``, which the MuJoCo entries carry): the paper's settings, which each mode then
    completes with its own (so a change of the recommended setting changes no run of this table).
    """
    from sb3_frpo import RECOMMENDED_ONLINE

    with open(ZOO_YAML) as f:
        entries = yaml.safe_load(f)
    if env_id not in entries:
        raise SystemExit(f"hyperparams/frpo.yml has no entry for {env_id!r}; it has {sorted(entries)}")
    return {k: v for k, v in entries[env_id].items() if k not in ZOO_ONLY_KEYS and k not in RECOMMENDED_ONLINE}


def specs(
    mode: str,
    env_id: str,
    seeds: list[int],
    steps: int,
    eval_freq: int,
    eval_episodes: int,
    per_state_kwargs: dict | None = None,
    extra_kwargs: dict | None = None,
    label: str = "",
    precision: str = "float32",
    checkpoint_freq: int | None = None,
    divergence: str = "pearson",
    advantage: str = "q",
) -> list[RunSpec]:
    """
    The runs of ``mode`` on ``env_id``: the zoo entry's arguments, the mode's, then ``extra_kwargs`` (an
    investigation's choice, e.g. AWR's fixed σ ``{"policy_kwargs": {"fixed_std": 0.4}}``), its ``label`` appended
    to the variant's name. ``checkpoint_freq`` defaults to 50k where it divides the budget (the rows before issue
    #44), else ``eval_freq``.
    """
    if mode not in MODES:
        raise SystemExit(f"--mode must be one of {list(MODES)}, got {mode!r}")
    if precision not in PRECISIONS:
        raise SystemExit(f"--precision must be one of {list(PRECISIONS)}, got {precision!r}")
    every = checkpoint_freq or (50_000 if steps % 50_000 == 0 else eval_freq)
    base = dict(env=env_id, steps=steps, eval_freq=eval_freq, eval_episodes=eval_episodes, checkpoint_freq=every)
    if mode == "sac":
        if per_state_kwargs or extra_kwargs or label:
            raise SystemExit("--mode sac runs the zoo's SAC as it is: no --per-state-*, --extra-kwargs or --label")
        return [RunSpec(algo="sac", seed=seed, kwargs=dict(ZOO_SAC), **base) for seed in seeds]
    if mode == "awr":  # issue #45: Algorithm 1 on AWR's recipe (sb3_frpo.AWR_RECIPE), Eq. (32) or AWR's advantage
        if per_state_kwargs or label:
            raise SystemExit("--mode awr runs AWR's recipe: no --per-state-* or --label (--extra-kwargs adds to it)")
        if advantage not in ("q", "td_lambda"):
            raise SystemExit(f"--advantage must be 'q' (Eq. 32) or 'td_lambda' (AWR's), got {advantage!r}")
        kwargs = {**awr_recipe(env_id), "precision": precision, **(extra_kwargs or {})}
        variant = "awr-recipe"
        if advantage == "td_lambda":
            kwargs["advantage_estimator"] = "td_lambda"
            variant += "+td-lambda"
        return [
            RunSpec(algo="frpo", seed=seed, divergence=divergence, variant=variant, kwargs=kwargs, **base) for seed in seeds
        ]
    kwargs = zoo_entry(env_id)
    divergence = kwargs.pop("divergence", "pearson")
    if mode == "paper":
        kwargs.update(policy_actions="replay", **SPEED, precision=precision)
        variant = f"paper+compile+{precision}"
    else:
        kwargs.update(policy_actions="policy", **SPEED, precision=precision, **(per_state_kwargs or {}))
        variant = f"policy+compile+{precision}"
    kwargs.update(extra_kwargs or {})
    if label:
        variant = f"{variant}+{label}"
    return [RunSpec(algo="frpo", seed=seed, divergence=divergence, variant=variant, kwargs=kwargs, **base) for seed in seeds]


def awr_recipe(env_id: str) -> dict:
    """``sb3_frpo.AWR_RECIPE`` as JSON (the optimizer by its name in ``torch.optim``, which the runner reads back), with
    AWR's actor learning rate for ``env_id`` (awr_configs.py: Hopper 1e-4, HalfCheetah and Walker2d 5e-5)."""
    import copy

    from sb3_frpo import AWR_RECIPE

    recipe = copy.deepcopy(AWR_RECIPE)
    recipe["policy_kwargs"]["optimizer_class"] = recipe["policy_kwargs"]["optimizer_class"].__name__
    if env_id.split("-")[0] in ("HalfCheetah", "Walker2d"):
        recipe["learning_rate"] = 5e-5
    return recipe


def with_study_setting(name: str, per_state_kwargs: dict, label: str) -> tuple[dict, str]:
    """The per-state step's arguments and the rows' label with the stability study's variant ``name`` (``"decided"``:
    the one its rule made the default) added; the base adds nothing."""
    from benchmarks.stability import VARIANTS, decided_setting, setting

    name = decided_setting() if name == "decided" else name
    setting(name)  # an unknown name is an error naming the study's variants
    return {**VARIANTS[name], **per_state_kwargs}, "+".join(p for p in (name if name != "base" else "", label) if p)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--mode",
        default="paper",
        help="'paper' (Algorithm 1), 'per-state', 'sac' (the zoo's SAC) or 'awr' (Algorithm 1 on AWR's recipe, #45)",
    )
    parser.add_argument("--divergence", default="pearson", help="--mode awr: the divergence (AWR itself: kl)")
    parser.add_argument("--advantage", default="q", help="--mode awr: 'q' (Eq. 32) or 'td_lambda' (AWR's)")
    parser.add_argument(
        "--precision",
        default="float32",
        help="FRPO's precision: 'float32' (default) or 'bf16' (the rows before issue #43; falls back to float32 with a "
        "warning where the CPU has no native bf16)",
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=int,
        default=None,
        help="env steps between checkpoints (default 50k where it divides --steps, else --eval-freq)",
    )
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--steps", type=int, default=1_000_000)
    parser.add_argument("--eval-freq", type=int, default=10_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=OUT)
    parser.add_argument("--per-state-kwargs", default="{}", help="JSON: the per-state step's arguments")
    parser.add_argument(
        "--per-state-setting",
        default=None,
        help="with --mode per-state: a variant of the stability study (benchmarks/stability.py) or 'decided' (the one "
        "its rule made the default), its arguments added to --per-state-kwargs and its name to the rows' variant",
    )
    parser.add_argument("--extra-kwargs", default="{}", help="JSON: more arguments, for an investigation (with --label)")
    parser.add_argument("--label", default="", help="appended to the variant's name in the rows")
    parser.add_argument("--table-only", action="store_true")
    args = parser.parse_args()
    csv_path, diag_path = os.path.join(args.out, "learning.csv"), os.path.join(args.out, "diagnostics.csv")
    if not args.table_only:
        import json

        per_state_kwargs, label = json.loads(args.per_state_kwargs), args.label
        if args.per_state_setting:
            per_state_kwargs, label = with_study_setting(args.per_state_setting, per_state_kwargs, label)
        todo = specs(
            args.mode,
            args.env,
            args.seeds,
            args.steps,
            args.eval_freq,
            args.eval_episodes,
            per_state_kwargs,
            json.loads(args.extra_kwargs),
            label,
            args.precision,
            args.checkpoint_freq,
            args.divergence,
            args.advantage,
        )
        codes = run_all(todo, csv_path, diag_path, jobs=args.jobs)
        if any(codes.values()):
            raise SystemExit(f"runs failed: {codes}")
    if read_rows(csv_path):
        from benchmarks.paper_table_report import write_report

        reference = None if os.path.abspath(args.out) == os.path.abspath(OUT) else os.path.join(OUT, "learning.csv")
        write_report(csv_path, diag_path, args.out, budget=args.steps, reference_csv=reference)


if __name__ == "__main__":
    main()
