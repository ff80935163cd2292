"""The suite runner's aggregates (benchmarks/_suite.py): normalized last-5 scores, rliable's IQM and P(X > SAC)."""

from __future__ import annotations

import csv

import pytest

pytest.importorskip("rliable")  # the tests extra has it; CI runs these
from benchmarks._suite import RANDOM_FIELDS, ZOO_SAC_1M, measure_random, score_matrices, suite_specs, write_summary
from benchmarks.runner import FIELDS, read_rows

ENVS = ["Hopper-v5", "Walker2d-v5", "HalfCheetah-v5"]
RANDOM = {"Hopper-v5": 20.0, "Walker2d-v5": 0.0, "HalfCheetah-v5": -300.0}


def write_rows(path: str, normalized_of: dict[str, float], seeds=range(5), budget: int = 100) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        for (algo, variant), level in normalized_of.items():
            for env_id in ENVS:
                target = RANDOM[env_id] + level * (ZOO_SAC_1M[env_id] - RANDOM[env_id])
                for seed in seeds:
                    for step in range(10, budget + 1, 10):  # the last five evaluations average to the target
                        value = target + (step - 80) if step > 50 else 0.0
                        writer.writerow(
                            dict(
                                commit="c",
                                algo=algo,
                                divergence="pearson" if algo == "frpo" else "-",
                                variant=variant,
                                env=env_id,
                                seed=seed,
                                step=step,
                                mean_return=value,
                                std_return=0,
                                wall_s=0,
                            )
                        )


def test_summary_normalizes_last_five_means_and_reports_iqm_and_improvement(tmp_path):
    csv_path, random_path = str(tmp_path / "learning.csv"), str(tmp_path / "random.csv")
    write_rows(csv_path, {("frpo", "recommended"): 0.8, ("sac", ""): 0.5})
    with open(random_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=RANDOM_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(dict(commit="c", env=e, episodes=10, mean_return=r, std_return=0) for e, r in RANDOM.items())
    text = write_summary(csv_path, random_path, str(tmp_path), budget=100, reps=200)
    assert "| FRPO [recommended] | 5 | **0.800** (0.800, 0.800) | 0.800 (0.800, 0.800) |" in text
    assert "| SAC | 5 | **0.500** (0.500, 0.500) |" in text
    assert "P(FRPO [recommended] > SAC) = **1.000** (95% CI 1.000, 1.000)" in text
    # the last five are target - 20, -10, 0, +10, +20: the best is 20 above their mean, their std is √200 ≈ 14
    assert "| Hopper-v5 | SAC | 5 | 0: 1173, 1: 1173, 2: 1173, 3: 1173, 4: 1173 | 1173 ± 0 | 0.500 | 20 | 14 |" in text
    assert not [line for line in text.splitlines() if line.startswith("#")]  # the results page includes it
    assert all((tmp_path / name).exists() for name in ("summary.md", "performance_profile.png", "curves_Hopper-v5.png"))


def test_unfinished_runs_are_not_scored(tmp_path):
    csv_path, random_path = str(tmp_path / "learning.csv"), str(tmp_path / "random.csv")
    write_rows(csv_path, {("sac", ""): 0.5}, budget=60)  # stopped at 60 of 100 steps
    with open(random_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=RANDOM_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(dict(commit="c", env=e, episodes=10, mean_return=r, std_return=0) for e, r in RANDOM.items())
    text = write_summary(csv_path, random_path, str(tmp_path), budget=100, reps=50)
    assert "No learner has finished runs on every env yet" in text


def test_a_suite_still_running_is_aggregated_over_its_whole_seeds():
    """A learner's matrix holds the seeds it has finished on every env, those alone; none: no matrix."""
    scores = {
        "FRPO": {"Hopper-v5": {0: 20.0, 1: 20.0, 2: 20.0}, "Walker2d-v5": {0: 0.0, 2: ZOO_SAC_1M["Walker2d-v5"]}},
        "SAC": {"Hopper-v5": {0: 20.0}},
    }
    matrices = score_matrices(scores, RANDOM, ["Hopper-v5", "Walker2d-v5"])
    assert list(matrices) == ["FRPO"] and matrices["FRPO"].tolist() == [[0.0, 0.0], [0.0, 1.0]]  # seeds 0 and 2


def test_the_suite_s_runs_and_the_random_policy(tmp_path):
    specs = suite_specs("mujoco-100k", ["frpo", "sac", "td3"], None, None, {"policy_actions": "policy"}, "recommended")
    assert len(specs) == 3 * (5 + 5 + 2)  # TD3 on two seeds as context
    frpo = [s for s in specs if s.algo == "frpo"]
    assert all(s.steps == 100_000 and s.eval_freq == 5_000 and s.eval_episodes == 10 for s in specs)
    assert all(s.kwargs["learning_starts"] == 10_000 for s in specs) and frpo[0].kwargs["policy_actions"] == "policy"
    assert {s.kwargs.get("action_noise_std") for s in specs if s.algo == "td3"} == {0.1}
    # seed by seed (a suite cut short has whole seeds), TD3 last
    assert [(s.seed, s.env, s.algo) for s in specs[:3]] == [
        (0, "Hopper-v5", "frpo"),
        (0, "Hopper-v5", "sac"),
        (0, "Walker2d-v5", "frpo"),
    ]
    assert [s.seed for s in specs[:30]] == sorted(s.seed for s in specs[:30]) and {s.algo for s in specs[30:]} == {"td3"}
    with pytest.raises(SystemExit, match="unknown suite 'atari'"):
        suite_specs("atari", ["sac"], None, None, {}, "")
    path = str(tmp_path / "random.csv")
    measure_random(["Pendulum-v1"], path, episodes=2)
    measure_random(["Pendulum-v1"], path, episodes=2)  # measured once
    rows = read_rows(path)
    assert len(rows) == 1 and float(rows[0]["mean_return"]) < -500  # a random pendulum stays down


def test_the_stability_study_s_runs():
    from benchmarks.stability import BASELINE, study_specs

    specs = study_specs("Hopper-v5", [0, 1, 2], ["base", "target+mean1e-2", "layernorm"])
    assert len(specs) == 9 and {s.variant for s in specs} == {
        "per-state+base",
        "per-state+target+mean1e-2",
        "per-state+layernorm",
    }
    by = {s.variant: s.kwargs for s in specs}
    assert by["per-state+base"]["policy_actions"] == "policy" and by["per-state+base"]["precision"] == "bf16"
    assert by["per-state+target+mean1e-2"]["target_policy_interval"] == 100
    assert by["per-state+target+mean1e-2"]["mean_trust_region"] == 1e-2
    assert by["per-state+layernorm"]["policy_kwargs"] == {"critic_layer_norm": True}
    assert BASELINE == "FRPO [per-state+base]"
    with pytest.raises(SystemExit, match="unknown variants"):
        study_specs("Hopper-v5", [0], ["nope"])


def test_the_suite_s_float32_setting_is_not_the_study_s_bf16_run_and_adopted_rows_come_once(tmp_path):
    from benchmarks._suite import PER_STATE_BASE
    from benchmarks.runner import DIAG_FIELDS, adopt_rows
    from benchmarks.stability import setting, study_specs

    kwargs, label = setting("target")
    (suite_spec,) = suite_specs("mujoco-100k", ["frpo"], ["Hopper-v5"], [1], kwargs, label)
    (study_spec,) = study_specs("Hopper-v5", [1], ["target"])
    assert suite_spec == study_spec and suite_spec.run_id == study_spec.run_id  # one run, whichever script asks
    # the suite's own setting: the same label, float32, so another run than the study's bf16 one
    float32_kwargs, float32_label = setting("target", base=PER_STATE_BASE)
    (float32_spec,) = suite_specs("mujoco-100k", ["frpo"], ["Hopper-v5"], [1], float32_kwargs, float32_label)
    assert float32_label == label and float32_spec.kwargs["precision"] == "float32" != study_spec.kwargs["precision"]
    assert float32_spec.run_id != study_spec.run_id
    with pytest.raises(SystemExit, match="unknown variant 'nope'"):
        setting("nope")

    study, suite = tmp_path / "study", tmp_path / "suite"
    study.mkdir(), suite.mkdir()
    ids = dict(algo="frpo", divergence="pearson", variant=label, env="Hopper-v5", seed=1, commit="c")
    for step in range(5_000, 100_001, 5_000):
        for path, fields, extra in (
            (study / "learning.csv", FIELDS, dict(mean_return=step / 100, std_return=0, wall_s=1)),
            (study / "diagnostics.csv", DIAG_FIELDS, dict(rss_mb=1)),
        ):
            new = not path.exists()
            with open(path, "a", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=fields, lineterminator="\n", restval="")
                if new:
                    writer.writeheader()
                writer.writerow(dict(**ids, step=step, **extra))
    pairs = [
        (str(study / "learning.csv"), str(suite / "learning.csv"), FIELDS),
        (str(study / "diagnostics.csv"), str(suite / "diagnostics.csv"), DIAG_FIELDS),
    ]
    assert adopt_rows(suite_spec, pairs)
    assert not adopt_rows(suite_spec, pairs)  # never twice
    rows = read_rows(str(suite / "learning.csv"))
    assert [int(r["step"]) for r in rows] == list(range(5_000, 100_001, 5_000)) and rows[-1]["mean_return"] == "1000.0"
    assert len(read_rows(str(suite / "diagnostics.csv"))) == 20
    (other,) = suite_specs("mujoco-100k", ["frpo"], ["Hopper-v5"], [2], kwargs, label)
    assert not adopt_rows(other, pairs)  # seed 2 never ran in the study: it runs


def test_the_study_s_rule_picks_the_best_variant_that_passes_both_envs():
    from benchmarks.stability import pick_default

    variants = ["base", "a", "b", "c"]
    iqm = {"base": 0.20, "a": 0.25, "b": 0.30, "c": 0.10}
    p_hopper = {"a": 6 / 9, "b": 5 / 9, "c": 1.0}  # a: exactly 2/3 passes; b: above in IQM, not in P; c: below in IQM
    default, reading, awaiting = pick_default(iqm, p_hopper, {"a": 0.5}, variants)
    assert default == "a" and reading["a"] == "passes on the study's env and the confirming env" and awaiting is None
    assert reading["b"].startswith("fails on the study's env: P(> base) 0.556")
    assert reading["c"].startswith("fails on the study's env: IQM 0.100 not above the base's 0.200")
    # the confirming env not run yet for the best passer: undecided; failing there: the base stays
    assert pick_default(iqm, p_hopper, {}, variants)[::2] == (None, "a")
    default, reading, _ = pick_default(iqm, p_hopper, {"a": 4 / 9}, variants)
    assert default == "base" and "fails on the confirming env" in reading["a"]
    # a variant whose runs are still going could pass with a higher IQM: undecided
    assert pick_default({k: v for k, v in iqm.items() if k != "b"}, p_hopper, {"a": 0.5}, variants)[::2] == (None, None)
    # of two passers, the higher IQM; it decides even while the lower one has no confirming rows
    iqm2, p2 = {"base": 0.2, "a": 0.25, "b": 0.3}, {"a": 1.0, "b": 1.0}
    assert pick_default(iqm2, p2, {"b": 0.5}, ["base", "a", "b"])[0] == "b"
    assert pick_default(iqm2, p2, {"b": 0.0, "a": 0.6}, ["base", "a", "b"])[0] == "a"
    assert pick_default(iqm2, p2, {"a": 0.6}, ["base", "a", "b"])[::2] == (None, "b")  # b first, though a passed


def test_the_study_s_summary_reads_the_rule_from_the_rows(tmp_path):
    from benchmarks.stability import decided_setting, read_study, write_study_summary

    random_path, csv_path = str(tmp_path / "random.csv"), str(tmp_path / "learning.csv")
    with open(random_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=RANDOM_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(dict(commit="c", env=e, episodes=10, mean_return=r, std_return=0) for e, r in RANDOM.items())
    levels = {  # (variant, env) -> each seed's normalized score
        ("base", "Hopper-v5"): [0.1, 0.2, 0.3],
        ("target", "Hopper-v5"): [0.15, 0.25, 0.35],  # above in IQM, P = 6/9
        ("layernorm", "Hopper-v5"): [0.5, 0.05, 0.06],  # above in IQM, P = 3/9
        ("base", "Walker2d-v5"): [0.1, 0.2, 0.3],
        ("target", "Walker2d-v5"): [0.1, 0.2, 0.3],  # the same: P = 1/2
    }
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        for (variant, env_id), per_seed in levels.items():
            for seed, level in enumerate(per_seed):
                value = RANDOM[env_id] + level * (ZOO_SAC_1M[env_id] - RANDOM[env_id])
                for step in range(10, 101, 10):
                    writer.writerow(
                        dict(commit="c", algo="frpo", divergence="pearson", variant=f"per-state+{variant}", env=env_id,
                             seed=seed, step=step, mean_return=value, std_return=0, wall_s=0)
                    )  # fmt: skip
    assert read_study(str(tmp_path), 50, ["base", "target", "layernorm"], 100)[:2] == ("target", None)
    text = write_study_summary(str(tmp_path), reps=50, variants=["base", "target", "layernorm"], budget=100)
    assert "**Its reading: `target`**" in text
    assert (
        "| target | passes on the study's env and the confirming env |" in text
        and "| layernorm | fails on the study's env: P(> base) 0.333" in text
    )
    assert "P(FRPO [per-state+target] > FRPO [per-state+base]) = **0.667**" in text
    assert text.index("**Hopper-v5**") < text.index("**Walker2d-v5**")
    text = write_study_summary(str(tmp_path), reps=50, budget=100)  # every variant of the study
    assert "**Not decided yet**" in text and "| polyak | waits for its runs on the study's env |" in text
    with pytest.raises(SystemExit, match="has not decided yet: it waits for its runs"):
        decided_setting(str(tmp_path))
    # the confirmation runs nothing while variants are still running on the study's env
    from benchmarks.stability import confirmation_specs

    assert confirmation_specs(str(tmp_path)) == []
