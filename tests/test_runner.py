"""The resumable runner of the long benchmark runs (benchmarks/runner.py): kill -9, resume, skip, no duplicate rows."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

from benchmarks._common import package_env
from benchmarks.runner import (
    CLAIMED,
    FIELDS,
    RunSpec,
    drop_rows,
    is_finished,
    load_checkpoint,
    read_rows,
    row_key,
    run_all,
    run_one,
)

SPEC = RunSpec(
    algo="frpo",
    env="Pendulum-v1",
    seed=3,
    steps=800,
    eval_freq=100,
    eval_episodes=1,
    checkpoint_freq=200,
    divergence="pearson",
    variant="test",
    kwargs={"learning_starts": 50, "batch_size": 32},
)


def kill_when(cmd: list[str], ready, run_dir: str, timeout: float = 240) -> int:
    """Start ``cmd``, SIGKILL it once ``ready(latest checkpoint or None)``; the checkpoint's step after the kill."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=package_env())
    deadline = time.time() + timeout
    while time.time() < deadline and not ready(load_checkpoint(run_dir)):
        assert proc.poll() is None, proc.stdout.read().decode()
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    return load_checkpoint(run_dir)["num_timesteps"]


def runner_cmd(spec: RunSpec, csv_path: str, diag_path: str, root: str) -> list[str]:
    """The command that runs ``spec`` in a process of its own (benchmarks/runner.py)."""
    return [
        sys.executable,
        "-m",
        "benchmarks.runner",
        *("--spec", spec.to_json(), "--csv", csv_path, "--diag-csv", diag_path, "--checkpoint-root", root),
    ]


def rows_of(path: str) -> list[tuple[int, str]]:
    return [(int(r["step"]), r["mean_return"]) for r in read_rows(path)]


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(algo="ppo"), "algo must be one of"),
        (dict(steps=0), "steps must be a positive integer"),
        (dict(checkpoint_freq=150), "multiples of eval_freq"),
        (dict(algo="sac"), "divergence and variant name FRPO settings"),
    ],
)
def test_bad_specs_are_refused_with_the_value(changes, message):
    with pytest.raises(ValueError, match=message):
        RunSpec(**{**SPEC.__dict__, **changes})


def test_run_id_changes_with_any_argument():
    other = RunSpec(**{**SPEC.__dict__, "kwargs": {"learning_starts": 60, "batch_size": 32}})
    assert SPEC.run_id != other.run_id and SPEC.run_id.startswith("frpo-pearson-test-Pendulum-v1-s3-800-")
    assert RunSpec.from_json(SPEC.to_json()) == SPEC


def test_drop_rows_keeps_other_runs_and_earlier_steps(tmp_path):
    path = str(tmp_path / "rows.csv")
    rows = [
        dict(
            commit="c",
            algo="frpo",
            divergence="pearson",
            variant="test",
            env="Pendulum-v1",
            seed=seed,
            step=step,
            mean_return=1,
            std_return=0,
            wall_s=0,
        )
        for seed in (3, 4)
        for step in (100, 200, 300)
    ]
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    assert drop_rows(path, FIELDS, SPEC.key, 100) == 2
    left = [(r["seed"], int(r["step"])) for r in read_rows(path)]
    assert left == [("3", 100), ("4", 100), ("4", 200), ("4", 300)]


def test_sigkill_then_the_same_command_resumes_and_skips_when_finished(tmp_path):
    """
    A run killed with SIGKILL after a checkpoint resumes from it: the rows up to the checkpoint are kept as they were,
    the rows past it are measured again, each step appears once, and a finished run is skipped.
    """
    csv_path, diag_path, root = str(tmp_path / "rows.csv"), str(tmp_path / "diag.csv"), str(tmp_path / "runs")
    cmd = runner_cmd(SPEC, csv_path, diag_path, root)
    run_dir = os.path.join(root, SPEC.run_id)
    # kill once a checkpoint exists and a row past it was written
    ckpt_step = kill_when(cmd, lambda c: bool(c) and any(step > c["num_timesteps"] for step, _ in rows_of(csv_path)), run_dir)
    kept = [r for r in rows_of(csv_path) if r[0] <= ckpt_step]
    assert 200 <= ckpt_step < SPEC.steps and kept

    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=package_env())
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"resumed at step {ckpt_step}" in out.stdout and out.stdout.strip().endswith("resumed")
    rows = rows_of(csv_path)
    assert [step for step, _ in rows] == list(range(100, SPEC.steps + 1, 100))  # each step once, in order
    assert rows[: len(kept)] == kept  # the rows before the checkpoint are untouched
    diag = read_rows(diag_path)
    assert [int(r["step"]) for r in diag] == list(range(100, SPEC.steps + 1, 100))
    assert all(float(r["rss_mb"]) > 0 for r in diag) and diag[-1]["lambda"] != "" and diag[-1]["policy_std"] != ""
    assert is_finished(SPEC, csv_path) and load_checkpoint(run_dir) is None  # the large files are gone

    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=package_env())
    assert again.returncode == 0 and again.stdout.strip().endswith("finished")
    assert rows_of(csv_path) == rows


def test_a_run_claimed_by_another_process_is_waited_for_not_run_twice(tmp_path, capsys):
    """
    While another process holds a run's claim, the run started by hand is refused (exit code ``CLAIMED``) and
    ``run_all`` waits instead of starting it; once that process ends short of the run's end, ``run_all`` runs it.
    """
    csv_path, diag_path, root = str(tmp_path / "rows.csv"), str(tmp_path / "diag.csv"), str(tmp_path / "runs")
    short = RunSpec(**{**SPEC.__dict__, "steps": 200})
    run_dir = os.path.join(root, short.run_id)
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"import sys; from benchmarks.runner import claim; "
            f"fd = claim({run_dir!r}); print(fd is not None, flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env=package_env(),
    )
    assert holder.stdout.readline().strip() == "True"
    by_hand = subprocess.run(
        runner_cmd(short, csv_path, diag_path, root), capture_output=True, text=True, timeout=120, env=package_env()
    )
    assert by_hand.returncode == CLAIMED and "running in another process" in by_hand.stdout, by_hand.stdout
    assert read_rows(csv_path) == []

    release = threading.Timer(2.0, holder.stdin.close)  # the other process ends (short of the run's end)
    release.start()
    codes = run_all([short], csv_path, diag_path, jobs=1, checkpoint_root=root)
    release.join()
    holder.wait(timeout=10)
    assert codes == {short.run_id: 0}
    assert "running in another process; waiting for it" in capsys.readouterr().out
    assert [int(r["step"]) for r in read_rows(csv_path)] == [100, 200]


def test_the_checkpoint_of_step_t_holds_t_transitions_and_their_training(tmp_path, monkeypatch):
    """SB3 stores step t's transition and trains on it after step t's callback: the checkpoint of step t is the model
    after t steps' gradient updates with t transitions in its buffer, saved as step t (not one transition short)."""
    from stable_baselines3 import SAC

    import benchmarks.runner as runner

    monkeypatch.setattr(runner, "finish_run", lambda run_dir: None)  # keep the checkpoint to read it
    spec = RunSpec(
        algo="sac", env="Pendulum-v1", seed=0, steps=400, eval_freq=100, eval_episodes=1, checkpoint_freq=200,
        kwargs={"learning_starts": 50, "batch_size": 32, "policy_kwargs": {"net_arch": [16]}},
    )  # fmt: skip
    root, run_id = str(tmp_path / "runs"), spec.run_id
    assert run_one(spec, str(tmp_path / "rows.csv"), str(tmp_path / "diag.csv"), root) == "started"
    assert spec.run_id == run_id  # the learner built from the spec left its arguments as they were
    checkpoint = load_checkpoint(os.path.join(root, run_id))
    assert checkpoint is not None and checkpoint["num_timesteps"] == 200
    model = SAC.load(os.path.join(checkpoint["dir"], "model.zip"), device="cpu")
    model.load_replay_buffer(os.path.join(checkpoint["dir"], "replay_buffer.pkl"))
    assert model.num_timesteps == 200 and model.replay_buffer.pos == 200
    assert model._n_updates == 200 - 50  # one gradient step after each of steps 51..200


def test_a_lost_checkpoint_costs_a_restart_not_a_wrong_row(tmp_path):
    """With the checkpoint gone, the run's rows are removed and it starts again: no row of the lost trajectory stays."""
    csv_path, diag_path, root = str(tmp_path / "rows.csv"), str(tmp_path / "diag.csv"), str(tmp_path / "runs")
    short = RunSpec(**{**SPEC.__dict__, "steps": 400})
    row = dict(
        commit="old",
        algo="frpo",
        divergence="pearson",
        variant="test",
        env="Pendulum-v1",
        seed=3,
        step=100,
        mean_return=12345,
        std_return=0,
        wall_s=0,
    )
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerow(row)
    shutil.rmtree(os.path.join(root, short.run_id), ignore_errors=True)
    assert run_one(short, csv_path, diag_path, root) == "started"
    rows = read_rows(csv_path)
    assert [int(r["step"]) for r in rows] == [100, 200, 300, 400]
    assert "12345" not in {r["mean_return"] for r in rows}


def test_paper_table_report_scores_finished_runs_by_their_last_five(tmp_path):
    """Table 2's form from the CSV: a seed's score is the mean of its last 5 evaluations; an unfinished run is listed."""
    from benchmarks.paper_table_report import write_report

    csv_path, diag_path = str(tmp_path / "learning.csv"), str(tmp_path / "diagnostics.csv")
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        for seed, last in ((1, 100), (2, 100), (3, 60)):
            for step in range(10, last + 1, 10):  # returns: seed 1 = step, seed 2 = 2 * step
                writer.writerow(
                    dict(
                        commit="c",
                        algo="frpo",
                        divergence="pearson",
                        variant="paper",
                        env="Hopper-v5",
                        seed=seed,
                        step=step,
                        mean_return=step * (2 if seed == 2 else 1),
                        std_return=0,
                        wall_s=0,
                    )
                )
    from benchmarks.runner import DIAG_FIELDS

    with open(diag_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=DIAG_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerow(
            {k: "" for k in DIAG_FIELDS}
            | dict(env="Hopper-v5", variant="paper", seed=1, step=10, rss_mb=500, **{"lambda": 0.1})
        )
    written = write_report(csv_path, diag_path, str(tmp_path), budget=100)
    text = (tmp_path / "table.md").read_text()
    # seed 1: mean(60..100) = 80, seed 2: 160 -> 120 ± 57 (the sample std); seed 3 stopped at 60 and is not scored.
    # Drops from the best (100 and 200) to the score: 20 and 40; std of the last 5: sqrt(200) = 14 and 28. The IQM of
    # two seeds is their mean, its interval the bootstrap's over them (80..160).
    assert (
        "| Hopper-v5 | FRPO pearson [paper] | 2 | **120 ± 57** | 120 [80, 160] | 1: 80 (20, 14), 2: 160 (40, 28) "
        "| seed 3 at 0k (last 5 so far 40) |"
    ) in text
    assert "| Hopper | 2862 ± 854 | 1915 ± 744 | 2769 | 2604 ± 1043 | 2326 |" in text
    assert not [line for line in text.splitlines() if line.startswith("#")]
    assert all(os.path.exists(p) for p in written) and len(written) == 4
    # an investigation's table shows the table's runs cut at its budget beside its own: seed 1 to 50 = mean(10..50)
    out = tmp_path / "investigation"
    out.mkdir()
    write_report(csv_path, diag_path, str(out), budget=50, reference_csv=csv_path)
    text = (out / "table.md").read_text()
    assert "| Hopper-v5 | FRPO pearson [paper, to 50 steps] | 3 | **40 ± 17** | 40 [30, 60] | 1: 30 (20, 14)" in text


def test_paper_table_report_groups_the_per_state_runs_and_reads_the_targets(tmp_path):
    """The paper table's report: the per-state seeds whatever their precision label are one learner, beside SAC,
    with the targets."""
    from benchmarks.paper_table_report import write_report

    csv_path, diag_path = str(tmp_path / "learning.csv"), str(tmp_path / "diagnostics.csv")
    runs = [  # (algo, divergence, variant, env, seed, constant return)
        ("frpo", "pearson", "policy+compile+bf16", "Hopper-v5", 1, 3000),
        ("frpo", "pearson", "policy+compile+float32", "Hopper-v5", 2, 1500),
        ("frpo", "pearson", "policy+compile+float32", "Hopper-v5", 3, 2100),
        ("sac", "", "", "Hopper-v5", 1, 2500),
        ("frpo", "pearson", "policy+compile+float32", "Walker2d-v5", 1, 3000),
    ]
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=FIELDS, lineterminator="\n")
        writer.writeheader()
        for algo, divergence, variant, env, seed, value in runs:
            for step in range(10, 101, 10):
                row = dict(commit="c", algo=algo, divergence=divergence, variant=variant, env=env, seed=seed, step=step)
                writer.writerow(row | dict(mean_return=value, std_return=0, wall_s=0))
    with open(diag_path, "w", newline="") as f:
        csv.DictWriter(f, fieldnames=["env"]).writeheader()
    write_report(csv_path, diag_path, str(tmp_path), budget=100)
    text = (tmp_path / "table.md").read_text()
    label = "FRPO pearson, per-state step (the docs' setting)"
    assert f"| Hopper-v5 | {label} | 3 | **2200 ± 755** |" in text  # 3000, 1500, 2100 as one learner
    assert "| Hopper-v5 | SAC (the zoo's MuJoCo setting) | 1 | **2500** |" in text
    assert "the paper's mean minus one std, 2008: **met**, by 192." in text
    assert "the zoo's SAC at 1M, 3863: pending (1 of 3 seeds at 0k)." in text
    assert "the per-state step 2200 (3 seeds) behind SAC's 2500 (1 seed), by 300." in text
    assert "seed 1 ran `--precision bf16`" in text


def test_the_per_state_run_takes_a_setting_of_the_stability_study():
    from benchmarks.paper_table import specs, with_study_setting

    kwargs, label = with_study_setting("target+mean1e-2", {}, "")
    (run,) = specs("per-state", "Hopper-v5", [1], 1_000_000, 10_000, 10, kwargs, None, label)
    assert run.variant == "policy+compile+float32+target+mean1e-2" and run.kwargs["policy_actions"] == "policy"
    assert run.kwargs["target_policy_interval"] == 100 and run.kwargs["mean_trust_region"] == 1e-2
    assert with_study_setting("base", {"n_action_samples": 4}, "n4") == ({"n_action_samples": 4}, "n4")
    with pytest.raises(SystemExit, match="unknown variant 'nope'"):
        with_study_setting("nope", {}, "")


def test_the_paper_table_runs_keep_their_ids():
    """
    The 1M-step runs resume by their id: the study's table must not change under them — the paper mode's rows (run
    with ``--precision bf16`` before the float32-output fix) and the campaign's runs (``python -m benchmarks run``), whose
    checkpoints wait outside the repository — and a command outside the table builds the same runs as its line.
    """
    from benchmarks.paper_table import EXPERIMENTS, specs

    ids = {name: {run.run_id for run in line.run_specs()} for name, line in EXPERIMENTS.items()}
    assert "frpo-pearson-paper+compile+bf16-Hopper-v5-s1-1000000-afe253d5e7" in ids["paper"]
    assert ids["per-state"] >= {
        "frpo-pearson-policy+compile+float32-Hopper-v5-s2-1000000-1b2dfb27d5",
        "frpo-pearson-policy+compile+float32-Walker2d-v5-s1-1000000-1033a7db3e",
    }
    assert "sac-Walker2d-v5-s1-1000000-9e7de67c2c" in ids["sac"]
    assert "frpo-kl-awr-recipe+td-lambda-Hopper-v5-s1-1000000-2a6b21ecca" in ids["awr"] and len(ids["awr"]) == 3
    assert "frpo-pearson-awr-recipe-Hopper-v5-s1-1000000-41dd42a137" in ids["awr-recipe"]
    assert ids["awr-recipe+td-lambda"] == {"frpo-pearson-awr-recipe+td-lambda-Hopper-v5-s1-1000000-331c49c88d"}
    (fixed,) = specs(
        "paper", "Hopper-v5", [1], 300_000, 10_000, 10, None, {"policy_kwargs": {"fixed_std": 0.4}}, "fixed-std", "bf16"
    )
    assert ids["fixed-std"] == {fixed.run_id} and fixed.variant == "paper+compile+bf16+fixed-std"
    assert fixed.kwargs["policy_kwargs"] == {"fixed_std": 0.4}
    (walker,) = EXPERIMENTS["per-state"].run_specs(["Walker2d-v5"], [1])
    assert walker.run_id.endswith("1033a7db3e") and walker.checkpoint_freq == 10_000


def test_a_runs_env_kwargs_make_all_its_envs_and_leave_the_other_runs_ids_alone():
    """A line with ``env_kwargs`` (the RL Zoo's): the training, resumed and evaluation envs are made with them, its
    runs' ids and JSON carry them; a run without any keeps the id and JSON it had before runs had them."""
    import dataclasses
    import json

    from benchmarks.paper_table import EXPERIMENTS
    from benchmarks.runner import spec_from_json

    (spec,) = EXPERIMENTS["awr-humanoid-no-contact-forces"].run_specs(["Humanoid-v5"], [1])
    assert spec.env_kwargs == {"include_cfrc_ext_in_observation": False}
    assert spec.variant == "awr-recipe+td-lambda+no-contact-forces" and spec_from_json(spec.to_json()) == spec
    made = [spec.training_env(0), spec.resumed_env(0), spec.evaluation_env()]
    assert [env.observation_space.shape for env in made] == [(270,)] * 3  # 348 less cfrc_ext's 78
    for env in made:
        env.close()
    plain = dataclasses.replace(spec, env_kwargs={})
    assert "env_kwargs" not in json.loads(plain.to_json()) and plain.run_id != spec.run_id
    (awr,) = EXPERIMENTS["awr-ant-humanoid"].run_specs(["Humanoid-v5"], [1])  # its checkpoint's id, from before
    assert awr.run_id == "frpo-kl-awr-recipe+td-lambda-Humanoid-v5-s1-1000000-45e9a6c356"


def test_a_resumed_env_takes_a_wrapper_around_each_env_with_the_specs_env_kwargs():
    """``resumed_env(seed, wrapper_class)`` (as ``benchmarks.contact_forces`` resumes with the contact forces zeroed):
    make_vec_env's wrapper around the env made with the spec's ``env_kwargs``; Atari's env takes none."""
    import dataclasses

    import gymnasium as gym
    import numpy as np
    import pytest

    from benchmarks.paper_table import EXPERIMENTS

    class Zeroed(gym.ObservationWrapper):
        def observation(self, observation):
            return np.zeros_like(observation)

    (spec,) = EXPERIMENTS["awr-humanoid-no-contact-forces"].run_specs(["Humanoid-v5"], [1])
    env = spec.resumed_env(0, wrapper_class=Zeroed)
    assert env.observation_space.shape == (270,) and not env.reset().any()
    env.close()
    with pytest.raises(ValueError, match="wrapper_class"):
        dataclasses.replace(spec, env="ALE/Pong-v5").resumed_env(0, wrapper_class=Zeroed)


def test_the_paper_table_declares_every_committed_run():
    """Every run with rows in the study's committed CSVs is a line of its table (a row nobody can rerun by name fails),
    in the folder the line writes to."""
    from benchmarks._common import ROOT
    from benchmarks.paper_table import EXPERIMENTS

    declared: dict[str, set] = {}
    for line in EXPERIMENTS.values():
        declared.setdefault(line.out, set()).update(run.key for run in line.run_specs())
    for out, keys in declared.items():
        committed = {row_key(row) for row in read_rows(os.path.join(ROOT, out, "learning.csv"))}
        assert committed and committed <= keys, f"{out}: runs not in the table: {sorted(committed - keys)}"


def test_an_experiment_runs_as_declared_and_names_the_bad_choice():
    from benchmarks.paper_table import EXPERIMENTS
    from benchmarks.registry import experiment

    assert [run.seed for run in EXPERIMENTS["awr-recipe"].run_specs(None, [2, 3])] == [2, 3]
    assert {run.env for run in EXPERIMENTS["sac"].run_specs(None, [1])} == {"Hopper-v5", "Walker2d-v5"}
    with pytest.raises(SystemExit, match=r"unknown experiment 'nope'"):
        experiment("nope")
    with pytest.raises(SystemExit, match=r"--env 'Ant-v5' is not one of this experiment's envs \['Hopper-v5'\]"):
        EXPERIMENTS["awr"].run_specs(["Ant-v5"])
    with pytest.raises(SystemExit, match=r"--seeds \[4\] are not this experiment's seeds on Hopper-v5: \[1, 2, 3\]"):
        EXPERIMENTS["awr-recipe"].run_specs(None, [4])


def test_rows_not_committed_come_back_from_the_run_s_own_copy(tmp_path):
    """A work tree laid anew loses the uncommitted rows; the resumed run restores those up to its checkpoint."""
    csv_path, diag_path, root = str(tmp_path / "rows.csv"), str(tmp_path / "diag.csv"), str(tmp_path / "runs")
    spec = RunSpec(**{**SPEC.__dict__, "seed": 4})
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.runner",
        "--spec",
        spec.to_json(),
        "--csv",
        csv_path,
        "--diag-csv",
        diag_path,
        "--checkpoint-root",
        root,
    ]
    run_dir = os.path.join(root, spec.run_id)
    ckpt_step = kill_when(cmd, lambda c: (c or {}).get("num_timesteps", 0) >= 400, run_dir)
    before = [r for r in rows_of(csv_path) if r[0] <= ckpt_step]
    os.remove(csv_path)  # the repository's copy of the rows is gone; the run's own copy is not
    os.remove(diag_path)
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=package_env())
    assert out.returncode == 0 and "restored" in out.stdout, out.stdout + out.stderr
    rows = rows_of(csv_path)
    assert [step for step, _ in rows] == list(range(100, spec.steps + 1, 100))
    assert rows[: len(before)] == before
    assert [int(r["step"]) for r in read_rows(diag_path)] == list(range(100, spec.steps + 1, 100))


def campaign_run(divergence, variant, seed, value, env="Hopper-v5", first=10_000, last=1_000_000):
    """A campaign run's rows: its evaluations every 10k steps from ``first`` to ``last``, each at ``value``."""
    return [
        dict(algo="frpo", divergence=divergence, variant=variant, env=env, seed=seed, step=step, mean_return=value)
        for step in range(first, last + 1, 10_000)
    ]


def test_campaign_table_pairs_pearson_with_awr_by_seed_and_reads_the_controls():
    """Table 2 on AWR's recipe from rows: sample std with n, the paired difference, its t-interval and p-value."""
    from benchmarks.paper_table_report import campaign_table

    rows = []
    for seed, awr, pearson in ((1, 3000, 3100), (2, 3100, 3300), (3, 2900, 3000)):
        rows += campaign_run("kl", "awr-recipe+td-lambda", seed, awr) + campaign_run("pearson", "awr-recipe", seed, pearson)
    rows += campaign_run("pearson", "awr-recipe+uniform-weights", 1, 1000)
    rows += campaign_run("pearson", "awr-recipe+uniform-weights", 2, 1400)
    rows += campaign_run("pearson", "awr-recipe+uniform-weights", 3, 5000, last=500_000)  # not at 1M: not scored
    ant = campaign_run("kl", "awr-recipe+td-lambda", 1, 1200) + campaign_run("kl", "awr-recipe+td-lambda", 2, 1300)
    rows += [dict(row, env="Ant-v5") for row in ant + campaign_run("pearson", "awr-recipe", 1, 900)]  # seed 1 in both
    text = campaign_table(rows)
    hopper = next(line for line in text.splitlines() if line.startswith("| Hopper-v5 | 3000"))
    # sample std (ddof 1), each beside the paper's value; a column without rows shows – beside the paper's
    assert "| 3000 ± 100 (n = 3) · 1915 ± 744 | 3133 ± 153 (n = 3) · 2862 ± 854 | – · 2386 ± 607 |" in hopper
    # differences +100, +200, +100: mean +133, sd 57.7, t(2) 4.30 -> ±143; t = 4.0, one-sided p = 0.029
    assert "| Hopper-v5 | 1, 2, 3 | +133 | [-10, +277] | 0.03 |" in text
    control = next(line for line in text.splitlines() if line.startswith("| w ≡ 1"))
    assert "1: 1000, 2: 1400 | 1200 ± 283 (n = 2) | -2000 [" in control and "(seeds [1, 2])" in control
    assert "| Walker2d-v5 | none in common |" in text
    assert "| Ant-v5 | 1 | -300 | one seed: none | |" in text  # one seed in both: its difference alone
    assert "None has a run at the budget yet." in text  # no other divergence, no per-state step on the recipe
    # the zoo's SAC beside each env: at 1M where its benchmark has a 1M agent, at its own budget said where not
    ant = next(line for line in text.splitlines() if line.startswith("| Ant-v5 | 1250"))
    assert ant.startswith("| Ant-v5 | 1250 ± 71 (n = 2) · 5295 ± 153 | 900 (n = 1) · 5894 ± 583 |"), ant
    assert ant.endswith("| ~1010 | 4616 |")
    assert next(line for line in text.splitlines() if line.startswith("| Humanoid-v5")).endswith("| 6232 (at 2M) |")


def test_humanoid_cells_are_the_runs_without_contact_forces_and_the_runs_with_them_stand_beside():
    """Table 2's Humanoid-v5 cells and its pairing read the runs without the contact forces in the observation (their
    variant's ``+no-contact-forces``); the runs with them get a table of their own, a run without a row at the budget
    shown by its last row's step."""
    from benchmarks.paper_table_report import campaign_table

    rows = campaign_run("kl", "awr-recipe+td-lambda", 1, 700, env="Humanoid-v5", last=280_000)  # with them
    rows += campaign_run("pearson", "awr-recipe", 1, 500, env="Humanoid-v5")
    for seed, awr, pearson in ((1, 900, 800), (2, 1000, 700)):
        rows += campaign_run("kl", "awr-recipe+td-lambda+no-contact-forces", seed, awr, env="Humanoid-v5")
        rows += campaign_run("pearson", "awr-recipe+no-contact-forces", seed, pearson, env="Humanoid-v5")
    lines = campaign_table(rows).splitlines()
    cells = next(line for line in lines if line.startswith("| Humanoid-v5 †"))
    assert cells.startswith("| Humanoid-v5 † | 950 ± 71 (n = 2) · 5507 ± 207 | 750 ± 71 (n = 2) · 6302 ± 113 |"), cells
    # -100 and -300: mean -200, sd 141, t(1) 12.7 -> ±1271; t = -2, one-sided p = 0.85
    assert "| Humanoid-v5 | 1, 2 | -200 | [-1471, +1071] | 0.85 |" in lines
    assert "| AWR (KL) | 1: last row at 280k | 1: 900, 2: 1000 |" in lines
    assert "| pearson | 1: 500 | 1: 800, 2: 700 |" in lines


def test_campaign_table_sets_the_divergences_and_the_per_state_step_against_the_recipe():
    """Another divergence and the per-state step on the recipe, each against the Pearson recipe on its own seeds."""
    from benchmarks.paper_table_report import campaign_table

    rows = []
    for seed, pearson, neyman in ((1, 3100, 3000), (2, 3300, 2900), (3, 3000, 3200)):
        rows += campaign_run("pearson", "awr-recipe", seed, pearson, first=960_000)
        rows += campaign_run("neyman", "awr-recipe", seed, neyman, first=960_000)
    rows += campaign_run("pearson", "awr-recipe", 1, 600, first=960_000, env="Walker2d-v5")
    rows += campaign_run("pearson", "awr-recipe+per-state", 1, 900, first=960_000, env="Walker2d-v5")
    text = campaign_table(rows)
    # differences -100, -400, +200: mean -100, sd 300, t(2) 4.30 -> ±745
    assert (
        "| Hopper-v5 | neyman | 1: 3000, 2: 2900, 3: 3200 | 3033 ± 153 (n = 3) | -100 [-845, +645] (seeds [1, 2, 3]) |" in text
    )
    assert "| Walker2d-v5 | the per-state step | 1: 900 | 900 (n = 1) | +300 (seed 1 alone) |" in text
    assert "hellinger |" not in text and "None has a run" not in text
