"""
The per-state step's stability study (the online suite's issue, item 3): alternatives measured side by side on the
same seeds with the suite's protocol (benchmarks/suite.py: 100k env steps, learning starts 10k, evaluation every 5k
steps with 10 deterministic episodes, a run scored by the mean of its last 5 evaluations), resumable runs.

Variants (each beside today's defaults, ``base``: the per-state step with bf16):

- ``target``: a target policy π̂ copied every 100 gradient steps (acme's MPO), the N actions drawn from it;
- ``target+act``: the same, acting with π̂ too;
- ``target+mean1e-2`` / ``target+mean5e-2``: π̂ and MPO's decoupled trust region on the mean, ε_μ = 1e-2 and 5e-2
  (acme's 2.5e-3 may be too slow at 100k steps);
- ``layernorm``: LayerNorm in the critics (RLPD, SimBa, BRO);
- ``polyak``: π̂ as a Polyak average (rate 0.005) instead of a copy.

    python benchmarks/stability.py --env Hopper-v5 --seeds 0 1 2 --variants base target target+mean1e-2 layernorm
    python benchmarks/stability.py --env Walker2d-v5 --seeds 0 1 2 --variants base WINNER     # the confirmation
    python benchmarks/stability.py --summary-only

Rows in ``docs/results/stability/`` (``learning.csv``, ``diagnostics.csv``, ``random.csv``); ``summary.md`` is
benchmarks/suite.py's summary of them (IQM and mean with their intervals, P(variant > base), and whether each run
kept its gains: the drop from its best evaluation to its last-5 mean, the std of its last 5).

The rule that picks the default, fixed before the rows came: a variant replaces the base when, on Hopper-v5's three
seeds, its IQM (normalized) is above the base's and P(variant > base) ≥ 2/3, and on Walker2d-v5's three seeds
P(variant > base) ≥ 1/2; of several such variants, the one with the highest Hopper-v5 IQM. Otherwise the base stays.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from runner import run_all  # noqa: E402
from suite import PER_STATE_BASE, SUITES, measure_random, suite_specs, write_summary  # noqa: E402

OUT = os.path.join("docs", "results", "stability")
VARIANTS: dict[str, dict] = {
    "base": {},
    "target": {"target_policy_interval": 100},
    "target+act": {"target_policy_interval": 100, "act_with_target_policy": True},
    "target+mean1e-2": {"target_policy_interval": 100, "mean_trust_region": 1e-2},
    "target+mean5e-2": {"target_policy_interval": 100, "mean_trust_region": 5e-2},
    "layernorm": {"policy_kwargs": {"critic_layer_norm": True}},
    "polyak": {"target_policy_tau": 0.005},
}


#: What every variant is compared with (P(variant > base)).
BASELINE = "FRPO [per-state+base]"


def setting(name: str) -> tuple[dict, str]:
    """FRPO's arguments and the rows' label of the study's variant ``name`` (the suite's ``--setting`` reads it)."""
    if name not in VARIANTS:
        raise SystemExit(f"unknown variant {name!r}; choose among {sorted(VARIANTS)}")
    return {**PER_STATE_BASE, **VARIANTS[name]}, f"per-state+{name}"


def study_specs(env_id: str, seeds: list[int], variants: list[str]) -> list:
    """The runs of ``variants`` on ``env_id`` and ``seeds``, each the recommended setting plus its arguments."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise SystemExit(f"unknown variants {unknown}; choose among {sorted(VARIANTS)}")
    specs = []
    for name in variants:
        kwargs, label = setting(name)
        specs += suite_specs("mujoco-100k", ["frpo"], [env_id], seeds, kwargs, label)
    return specs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Hopper-v5")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--variants", nargs="+", default=["base", "target", "target+mean1e-2", "layernorm"])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=OUT)
    parser.add_argument("--summary-only", action="store_true")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    csv_path, random_path = os.path.join(args.out, "learning.csv"), os.path.join(args.out, "random.csv")
    if not args.summary_only:
        measure_random([args.env], random_path)
        codes = run_all(
            study_specs(args.env, args.seeds, args.variants),
            csv_path,
            os.path.join(args.out, "diagnostics.csv"),
            jobs=args.jobs,
        )
        if any(codes.values()):
            raise SystemExit(f"runs failed: {json.dumps(codes)}")
    summary = write_summary(csv_path, random_path, args.out, SUITES["mujoco-100k"]["steps"], baseline=BASELINE)
    print(summary)


if __name__ == "__main__":
    main()
