"""The offline table's protocol (benchmarks/offline_protocol.py): last-10 means, Table 3's form, rliable's aggregates."""

from __future__ import annotations

import csv

import pytest

pytest.importorskip("rliable")
from benchmarks.offline_protocol import VARIANTS, parse_learner, protocol_specs, read_defaults_rule, write_summary
from benchmarks.runner import OFFLINE_FIELDS


def test_learners_and_their_runs():
    assert parse_learner("iql") == ("iql", "-", "", {})
    plain = {"policy_kwargs": {"critic_layer_norm": False}}  # the rows' critics, whatever OfflineFRPO's default
    assert parse_learner("frpo:kl") == ("frpo", "kl", "", plain)
    assert parse_learner("frpo:reverse_kl") == ("frpo", "reverse_kl", "", plain)
    assert parse_learner("frpo:reverse_kl+layernorm") == ("frpo", "reverse_kl", "layernorm", VARIANTS["layernorm"])
    assert parse_learner("frpo:reverse_kl+cap20") == ("frpo", "reverse_kl", "cap20", {**plain, "max_weight": 20.0})
    with pytest.raises(SystemExit, match="unknown OfflineFRPO variant 'nope'"):
        parse_learner("frpo:kl+nope")
    with pytest.raises(SystemExit, match="unknown learner 'cql'"):
        parse_learner("cql")
    specs = protocol_specs("Hopper-v5", ["medium", "medium-expert"], ["frpo:reverse_kl", "frpo:kl", "iql"], [1, 2, 3])
    assert len(specs) == 18 and all(s.eval_freq == 5_000 and s.eval_episodes == 10 for s in specs)
    assert all(s.gradient_steps == 100_000 for s in specs) and len({s.run_id for s in specs}) == 18


def write_rows(path: str, levels: dict[tuple[str, str], float], datasets=("medium", "medium-expert")) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=OFFLINE_FIELDS, lineterminator="\n")
        writer.writeheader()
        for (learner, divergence), level in levels.items():
            for kind in datasets:
                for seed in (1, 2, 3):
                    for step in range(5_000, 100_001, 5_000):
                        # the last ten (55k-100k) alternate level - 10 and level + 10: their mean is the level; the
                        # final one is level + 10
                        score = 0.0 if step < 55_000 else level + (10 if (step // 5_000) % 2 == 0 else -10)
                        writer.writerow(
                            dict(
                                commit="c",
                                learner=learner,
                                divergence=divergence,
                                variant="",
                                env="Hopper-v5",
                                dataset=kind,
                                seed=seed,
                                gradient_steps=step,
                                normalized_score=score + seed,
                                normalized_std=0,
                                return_mean=1,
                                wall_s=1,
                            )
                        )


def test_summary_scores_the_last_ten_and_reports_iqm_and_improvement(tmp_path):
    csv_path = str(tmp_path / "learning.csv")
    write_rows(csv_path, {("frpo", "reverse_kl"): 60.0, ("iql", "-"): 40.0})
    text = write_summary(csv_path, str(tmp_path), reps=200)
    # seeds add 1, 2, 3: last-10 means 61, 62, 63 -> 62.0 ± 1.0 (sample std); finals 71, 72, 73
    assert (
        "| Hopper-v5 medium-expert | OfflineFRPO reverse_kl | 3 | **62.0 ± 1.0** | 1: 61.0, 2: 62.0, 3: 63.0 | "
        "72.0 ± 1.0 | 102.1 ± 8.7 |" in text
    )
    assert "| Hopper-v5 medium | d3rlpy IQL | 3 | **42.0 ± 1.0** |" in text and "55.8 ± 4.5 |" in text
    assert "| OfflineFRPO reverse_kl | 3 | **0.620** (" in text
    assert "P(OfflineFRPO reverse_kl > d3rlpy IQL) = **1.000**" in text
    # each dataset alone: every learner's interval there and P(X > IQL) on that dataset's seeds
    medium = text.split("Hopper-v5 medium alone")[1].split("Hopper-v5 medium-expert alone")[0]
    assert "| d3rlpy IQL | 3 | **0.420** (" in medium and "| OfflineFRPO reverse_kl | 3 | **0.620** (" in medium
    assert "P(OfflineFRPO reverse_kl > d3rlpy IQL) = **1.000**" in medium
    assert not [line for line in text.splitlines() if line.startswith("#")]
    assert (tmp_path / "summary.md").exists() and (tmp_path / "curves_Hopper-v5-medium-expert.png").exists()


def test_an_unfinished_run_is_not_scored(tmp_path):
    csv_path = str(tmp_path / "learning.csv")
    write_rows(csv_path, {("iql", "-"): 40.0})
    text = write_summary(csv_path, str(tmp_path), budget=200_000, reps=50)  # none reached 200k
    assert "No learner has finished 2+ seeds on every dataset yet" in text


def test_a_one_seed_learner_is_in_the_table_not_in_the_intervals(tmp_path):
    csv_path = str(tmp_path / "learning.csv")
    write_rows(csv_path, {("frpo", "reverse_kl"): 60.0, ("iql", "-"): 40.0, ("td3bc", "-"): 50.0})
    rows = [r for r in csv.DictReader(open(csv_path)) if r["learner"] != "td3bc" or r["seed"] == "1"]
    text = write_summary_of(tmp_path, rows)
    assert "| Hopper-v5 medium-expert | d3rlpy TD3+BC | 1 | **51.0** |" in text  # the context's one seed: no spread
    assert "| OfflineFRPO reverse_kl | 3 | **0.620** (" in text
    assert "TD3+BC | 1 | **" not in text.split("Over ")[1] and "P(d3rlpy TD3+BC" not in text


def rule_rows(levels: dict[tuple[str, str], list[float]]) -> list[dict]:
    """OfflineFRPO reverse KL's rows: ``(variant, dataset) -> each seed's score`` at every evaluation."""
    return [
        dict(commit="c", learner="frpo", divergence="reverse_kl", variant=variant, env="Hopper-v5", dataset=kind,
             seed=seed, gradient_steps=step, normalized_score=level, normalized_std=0, return_mean=1, wall_s=1)
        for (variant, kind), per_seed in levels.items()
        for seed, level in zip((1, 2, 3), per_seed, strict=True)
        for step in range(5_000, 100_001, 5_000)
    ]  # fmt: skip


def test_the_defaults_rule_reads_medium_expert_then_medium(tmp_path):
    """The rule fixed before the rows: IQM above the defaults' and P ≥ 2/3 on medium-expert, P ≥ 1/2 on medium."""
    levels = {
        ("", "medium-expert"): [30.0, 35.0, 40.0],
        ("layernorm", "medium-expert"): [36.0, 41.0, 46.0],  # IQM 41 > 35, P = 8/9: passes
        ("cap20", "medium-expert"): [50.0, 20.0, 21.0],  # IQM 30.3: fails
        ("auto-margin+cap20", "medium-expert"): [90.0, 20.0, 25.0],  # IQM 45 but P = 3/9: fails
        ("", "medium"): [50.0, 55.0, 60.0],
    }
    default, reading, awaiting = read_defaults_rule(rule_rows(levels), reps=50)
    assert (default, awaiting) == (None, "layernorm")  # the passer waits for medium
    assert reading["cap20"].startswith("fails on medium-expert: IQM 0.303 not above the base's 0.350")
    assert reading["auto-margin+cap20"].startswith("fails on medium-expert: P(> base) 0.333")
    assert read_defaults_rule(rule_rows({**levels, ("layernorm", "medium"): [50.0, 55.0, 60.0]}), reps=50)[0] == "layernorm"
    assert read_defaults_rule(rule_rows({**levels, ("layernorm", "medium"): [40.0, 45.0, 50.0]}), reps=50)[0] == "base"
    # a variant not finished on medium-expert: undecided, nothing awaited on medium yet
    unfinished = [r for r in rule_rows(levels) if not (r["variant"] == "cap20" and r["gradient_steps"] == 100_000)]
    assert read_defaults_rule(unfinished, reps=50)[::2] == (None, None)
    text = write_summary_of(tmp_path, rule_rows(levels))
    waits = "**Not decided yet**; it waits for `layernorm` on medium (`python -m benchmarks run offline-protocol-confirm`)."
    assert waits in text
    assert "| layernorm | passes on medium-expert; waits for medium |" in text


def write_summary_of(tmp_path, rows: list[dict]) -> str:
    csv_path = str(tmp_path / "learning.csv")
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=OFFLINE_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    return write_summary(csv_path, str(tmp_path), reps=50)
