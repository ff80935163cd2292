"""
A benchmark suite in one command: every learner × env × seed of a suite as resumable runs (benchmarks/runner.py:
one process per run, checkpoints outside the repository, rows as they come), a random policy's return per env, and
the aggregates a reviewer reads, computed from the CSVs with rliable.

Suite ``mujoco-100k``: Hopper-v5, Walker2d-v5, HalfCheetah-v5 (``--envs`` adds Ant-v5), 100k env steps, learning
starts 10k for every learner (the RL Zoo's SAC MuJoCo setting), evaluation every 5k steps with 10 deterministic
episodes on a separate env, seeds 0-4 (TD3, as context, seeds 0-1). Learners:

- ``frpo``: FRPO in the setting the docs recommend online, a variant of the stability study (``--setting``) in
  float32 (since issue #43; the study's bf16 runs were adopted before it, and are no longer), or ``--frpo-kwargs``
  named by ``--variant``;
- ``sac``: SB3's SAC with the zoo's MuJoCo hyperparameters (SB3's defaults, learning starts 10k);
- ``td3``: SB3's TD3 with the zoo's MuJoCo hyperparameters (learning rate 1e-3, net [400, 300], Gaussian action
  noise 0.1, learning starts 10k).

Scores: a run's score is the mean of its last 5 evaluations (the paper's protocol); per env it is normalized as
(score - random) / (reference - random), the reference being the RL Zoo's SAC at 1M steps (REFERENCES.md: Hopper
2326, Walker2d 3863, HalfCheetah 9536, Ant 4616). ``summary.md`` gives the IQM and the mean over the suite with
stratified-bootstrap 95% intervals, P(FRPO > SAC) with its interval, per-env scores, a performance profile and
per-env curves (mean and min..max band over seeds).

    python -m benchmarks.suite --suite mujoco-100k --setting decided --jobs 2  # runs what is missing, then the summary
    python -m benchmarks.suite --summary-only                        # the summary from the CSVs
"""

from __future__ import annotations

import argparse
import json
import os

from benchmarks._suite import OUT, PER_STATE_BASE, SUITES, measure_random, suite_specs, write_summary
from benchmarks.runner import run_all
from benchmarks.stability import decided_setting, setting


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", default="mujoco-100k")
    parser.add_argument("--learners", nargs="+", default=["frpo", "sac", "td3"])
    parser.add_argument("--envs", nargs="+", default=None, help="replace the suite's envs (e.g. add Ant-v5)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="replace the suite's seeds")
    parser.add_argument(
        "--setting",
        default="base",
        help="FRPO's setting: one of the stability study's variants (benchmarks/stability.py), its arguments and "
        "name from there, its finished study runs adopted instead of run again, or 'decided': the variant the "
        "study's rule has made the default (an error while it has not decided; default: base)",
    )
    parser.add_argument("--frpo-kwargs", default=None, help="JSON: FRPO's setting instead of --setting (with --variant)")
    parser.add_argument("--variant", default=None, help="the name in the rows of the --frpo-kwargs setting")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=OUT)
    parser.add_argument("--reps", type=int, default=2000, help="bootstrap resamples")
    parser.add_argument("--summary-only", action="store_true")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    csv_path, random_path = os.path.join(args.out, "learning.csv"), os.path.join(args.out, "random.csv")
    cfg = SUITES.get(args.suite) or parser.error(f"unknown suite {args.suite!r}; choose one of {sorted(SUITES)}")
    if not args.summary_only:
        if args.frpo_kwargs is not None:
            if not args.variant:
                parser.error("--frpo-kwargs needs --variant NAME (the setting's name in the rows)")
            frpo_kwargs, variant = json.loads(args.frpo_kwargs), args.variant
        elif args.setting == "decided" and "frpo" not in args.learners:
            frpo_kwargs, variant = {}, ""  # no FRPO run: nothing to decide
        else:
            name = decided_setting() if args.setting == "decided" else args.setting
            frpo_kwargs, variant = setting(name, base=PER_STATE_BASE)
        measure_random(args.envs or cfg["envs"], random_path)
        specs = suite_specs(args.suite, args.learners, args.envs, args.seeds, frpo_kwargs, variant)
        diag_path = os.path.join(args.out, "diagnostics.csv")
        # The study's finished runs are no longer adopted (they were before issue #43): the study ran in bf16, the
        # suite runs float32 (PER_STATE_BASE), so no study run is the same run as a suite run.
        codes = run_all(specs, csv_path, diag_path, jobs=args.jobs)
        if any(codes.values()):
            raise SystemExit(f"runs failed: {codes}")
    print(write_summary(csv_path, random_path, args.out, cfg["steps"], reps=args.reps))


if __name__ == "__main__":
    main()
