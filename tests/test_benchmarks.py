"""
The benchmark scripts run end to end (tiny budgets): the figures in docs/results come from these exact scripts.

They run as a user runs them, ``python benchmarks/<script>.py ...`` in a subprocess, and the tests read what they
wrote (CSV rows, saved models, plots). d3rlpy is not a test dependency (it pins gymnasium), so the d3rlpy parts are
left out here (``--no-d3rlpy``).
"""

from __future__ import annotations

import csv
import importlib.util
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_script(name: str, *args: str, timeout: int = 600, runs: str | None = None) -> str:
    """``python -m benchmarks.<name> args``; ``runs``: the runner's checkpoint root (default: the user's cache)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", **({"SB3_FRPO_RUNS": runs} if runs else {})}
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks." + name.removesuffix(".py"), *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        check=False,
    )
    assert proc.returncode == 0, f"{name} {' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def read_csv(path: str) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_learning_then_offline_with_its_model_as_expert(tmp_path):
    curves, sanity, models = tmp_path / "learning.csv", tmp_path / "sanity.csv", tmp_path / "models"
    run_script(
        "learning.py",
        "--envs",
        "Hopper-v5",
        "--algos",
        "frpo",
        "sac",
        "--divergences",
        "pearson",
        "--seeds",
        "0",
        "--steps",
        "300",
        "--eval-freq",
        "150",
        "--eval-episodes",
        "1",
        "--learning-starts",
        "100",
        "--csv",
        str(curves),
        "--sanity-csv",
        str(sanity),
        "--save-dir",
        str(models),
        runs=str(tmp_path / "runs"),
    )
    rows = read_csv(curves)
    assert sorted((r["algo"], int(r["step"])) for r in rows) == [("frpo", 150), ("frpo", 300), ("sac", 150), ("sac", 300)]
    assert all(r["env"] == "Hopper-v5" and r["commit"] for r in rows)
    san = read_csv(sanity)
    assert [int(r["step"]) for r in san] == [300]  # recorded once the buffer holds more than a batch (256)
    assert 0.0 <= float(san[-1]["clip_ratio"]) <= 1.0 and float(san[-1]["policy_std"]) > 0
    expert = models / "sac---Hopper-v5-seed0-300.zip"
    assert expert.exists() and (models / "frpo-pearson-Hopper-v5-seed0-300.zip").exists()

    out_csv = tmp_path / "offline.csv"
    out = run_script(
        "offline.py",
        "--behaviour-steps",
        "300",
        "--dataset-steps",
        "300",
        "--gradient-steps",
        "20",
        "--eval-episodes",
        "1",
        "--seeds",
        "0",
        "1",
        "--divergences",
        "pearson",
        "--no-d3rlpy",
        "--datasets",
        "medium",
        "medium-replay",
        "medium-expert",
        "--expert",
        str(expert),
        "--data-dir",
        str(tmp_path / "data"),
        "--csv",
        str(out_csv),
        runs=str(tmp_path / "runs"),
    )
    assert "| medium-expert | OfflineFRPO pearson |" in out
    assert not [line for line in out.splitlines() if line.startswith("#")]  # its output is included in the docs
    rows = read_csv(out_csv)
    assert sorted((r["dataset"], r["seed"]) for r in rows) == sorted(
        (d, s) for d in ("medium", "medium-replay", "medium-expert") for s in ("0", "1")
    )
    curves = read_csv(tmp_path / "data" / "offline_curves.csv")  # the runner's rows (#46): the final evaluations
    assert sorted((r["dataset"], r["seed"], r["gradient_steps"]) for r in curves) == sorted(
        (r["dataset"], r["seed"], "20") for r in rows
    )
    table = run_script("offline.py", "--csv", str(out_csv), "--table-only")
    assert "| Hopper-v5 | medium-expert | OfflineFRPO pearson |" in table and "| 0, 1 |" in table


def test_the_learning_study_declares_every_committed_run():
    """Every run of learning.py's committed CSVs (algo, divergence, variant, env, seed) is a line of its EXPERIMENTS
    writing that file, every line has rows there, and every line's command builds its runs (the step its variant
    names); a line not declared is refused by name."""
    import glob

    from benchmarks.learning import EXPERIMENTS, build_parser, experiment_argv, run_specs
    from benchmarks.runner import ONLINE

    results = os.path.join(ROOT, "docs", "results")
    files = [os.path.join(results, name) for name in ("learning.csv", "exploration/learning.csv")]
    files += [os.path.join(results, "per_state_speed", "learning.csv")]
    files += [p for p in glob.glob(os.path.join(results, "ablation", "*.csv")) if not p.endswith("_sanity.csv")]
    declared: dict[str, set] = {}
    for name, line in EXPERIMENTS.items():
        specs = run_specs(build_parser().parse_args(experiment_argv(["--experiment", name])))
        assert specs, name
        declared.setdefault(os.path.join(ROOT, line.out[0]), set()).update((name, s.key) for s in specs)
    problems = []
    for path in files:
        keys = {(k[0], k[1], k[2], k[3], k[4]) for _, k in declared.get(path, set())}
        committed = {ONLINE.key_of(row) for row in read_csv(path)}
        problems += [f"{os.path.relpath(path, ROOT)}: {key} is no line's run" for key in sorted(committed - keys)]
        lines = {name for name, _ in declared.get(path, set())}
        problems += [
            f"{name} has no row in {os.path.relpath(path, ROOT)}"
            for name in sorted(lines)
            if not any((name, key) in declared[path] for key in committed)
        ]
    assert not problems, "\n".join(problems)
    with pytest.raises(SystemExit, match="'nope': choose one of pendulum"):
        experiment_argv(["--experiment", "nope"])


def test_offline_comparison_runs_through_the_runner_and_skips_finished_runs(tmp_path):
    """offline.py's runs are the runner's (#46): every evaluation a row of --curve-csv, each finished run a row of
    --csv in the committed files' columns; the same command again runs nothing; a schedule the runner cannot keep is
    refused with its values."""
    from benchmarks.offline import CSV_FIELDS, CURVE_FIELDS

    runs, curves, final = str(tmp_path / "runs"), tmp_path / "curves.csv", tmp_path / "offline.csv"
    args = ["--behaviour-steps", "300", "--dataset-steps", "300", "--gradient-steps", "40", "--eval-every", "20"]
    args += ["--eval-episodes", "1", "--seeds", "0", "--learners", "frpo:kl", "--datasets", "medium"]
    args += ["--data-dir", str(tmp_path / "data"), "--csv", str(final), "--curve-csv", str(curves)]
    args += ["--frpo-kwargs", '{"batch_size": 32}']
    out = run_script("offline.py", *args, runs=runs)
    assert "| medium | OfflineFRPO kl |" in out
    rows = read_csv(curves)
    assert list(rows[0]) == CURVE_FIELDS and [int(r["gradient_steps"]) for r in rows] == [20, 40]
    assert {r["frpo_kwargs"] for r in rows} == {'{"batch_size": 32}'} and rows[0]["learner"] == "OfflineFRPO kl"
    (run,) = read_csv(final)
    assert list(run) == CSV_FIELDS and run["normalized_score"] == rows[-1]["normalized_score"]
    assert float(run["gradient_steps_per_s"]) > 0
    again = run_script("offline.py", *args, runs=runs)
    assert "finished" in again and read_csv(curves) == rows and len(read_csv(final)) == 1
    bad = subprocess.run(
        [sys.executable, "-m", "benchmarks.offline", *args[:6], "--eval-every", "30", *args[8:]],
        cwd=ROOT, capture_output=True, text=True, timeout=300, env={**os.environ, "SB3_FRPO_RUNS": runs},
    )  # fmt: skip
    assert bad.returncode == 2 and "--gradient-steps 40 and --eval-every 30" in bad.stderr, bad.stderr[-2000:]


def test_learning_runs_through_the_runner_and_resumes_by_the_same_command(tmp_path):
    """learning.py's runs are the runner's (#46): rows and FRPO's sanity rows per evaluation, the zoo's DQN beside
    FRPO, the final models saved, and the same command again runs nothing twice."""
    curves, sanity, runs = tmp_path / "learning.csv", tmp_path / "sanity.csv", str(tmp_path / "runs")
    args = ["--envs", "CartPole-v1", "--algos", "frpo", "dqn", "--divergences", "pearson", "kl", "--seeds", "3"]
    args += ["--steps", "600", "--eval-freq", "300", "--eval-episodes", "1", "--learning-starts", "100"]
    args += ["--frpo-kwargs", '{"buffer_size": 2000, "policy_kwargs": {"net_arch": [16]}}', "--csv", str(curves)]
    args += ["--sanity-csv", str(sanity), "--save-dir", str(tmp_path / "models"), "--baseline-kwargs"]
    args += ['{"learning_starts": 100, "policy_kwargs": {"net_arch": [16]}}']
    run_script("learning.py", *args, runs=runs)
    frpo = [("frpo", divergence, step) for divergence in ("kl", "pearson") for step in (300, 600)]
    rows = read_csv(curves)
    assert sorted((r["algo"], r["divergence"], int(r["step"])) for r in rows) == [("dqn", "-", 300), ("dqn", "-", 600), *frpo]
    san = read_csv(sanity)
    assert sorted((r["algo"], r["divergence"], int(r["step"])) for r in san) == frpo
    first, second = (r for r in san if r["divergence"] == "pearson")
    assert first["policy_divergence"] == "nan" and float(second["policy_divergence"]) >= 0.0
    assert first["lambda"] != second["lambda"] and 0.0 <= float(second["clip_ratio"]) <= 1.0  # λ moved between them
    assert sorted(os.listdir(tmp_path / "models")) == [
        "dqn---CartPole-v1-seed3-600.zip",
        "frpo-kl-CartPole-v1-seed3-600.zip",
        "frpo-pearson-CartPole-v1-seed3-600.zip",
    ]
    again = run_script("learning.py", *args, runs=runs)
    assert again.count(": finished (its step-600 row is in") == 3 and len(read_csv(curves)) == 6


def test_learning_plots(tmp_path):
    pytest.importorskip("matplotlib")
    curves = tmp_path / "learning.csv"
    with open(curves, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["commit", "algo", "divergence", "env", "seed", "step", "mean_return", "std_return", "wall_s"])
        for seed, offset in ((0, 0.0), (1, 10.0)):
            for step in (100, 200):
                writer.writerow(["abc", "frpo", "pearson", "Pendulum-v1", seed, step, -1000 + step + offset, 1.0, 1.0])
    run_script("learning.py", "--csv", str(curves), "--sanity-csv", str(tmp_path / "none.csv"), "--plot-only")
    assert (tmp_path / "learning_Pendulum-v1.png").stat().st_size > 1000
    summary = (tmp_path / "learning_summary.md").read_text()
    assert "| 200 | -795 (n=2) |" in summary


def test_offline_curves_and_table(tmp_path):
    pytest.importorskip("matplotlib")
    fields = ["commit", "env", "dataset", "learner", "seed", "gradient_steps", "normalized_score", "wall_s", "frpo_kwargs"]
    final, curves = tmp_path / "offline.csv", tmp_path / "curves.csv"
    with open(final, "w", newline="") as f_final, open(curves, "w", newline="") as f_curves:
        w_final, w_curves = csv.writer(f_final), csv.writer(f_curves)
        w_final.writerow([*fields, "gradient_steps_per_s"])
        w_curves.writerow(fields)
        for learner, kwargs in (
            ("OfflineFRPO hellinger", '{"compile_update": true}'),
            ("OfflineFRPO hellinger", '{"clip_margin": "auto"}'),
            ("d3rlpy IQL", ""),
        ):
            for seed in (0, 1):
                for step, score in ((10, 20.0), (20, 40.0 + seed), (30, 50.0), (40, 60.0 + 10 * seed)):
                    row = ["abc", "Hopper-v5", "medium", learner, seed, step, score, 1.0, kwargs]
                    w_curves.writerow(row)
                w_final.writerow([*row, 100.0])
    out = run_script("offline.py", "--curve-csv", str(curves), "--plot-only")
    assert (tmp_path / "offline_Hopper-v5-medium.png").stat().st_size > 1000 and "offline_Hopper-v5-medium.png" in out
    table = run_script("offline.py", "--csv", str(final), "--curve-csv", str(curves), "--table-only")
    # compile_update alone is the same learner; another argument is a row of its own;
    # last three: (40 + s, 50, 60 + 10 s), means 50 and 53.7
    assert "| Hopper-v5 | medium | OfflineFRPO hellinger | 65.0 ± 5.0 | 51.8 ± 1.8 | 0, 1 |" in table
    assert '| OfflineFRPO hellinger {"clip_margin": "auto"} | 65.0 ± 5.0 |' in table and "| d3rlpy IQL |" in table


def test_learning_reads_zoo_schedules(monkeypatch):
    """``lin_<x>`` in --frpo-kwargs and the zoo's entries: the runner reads them as the zoo does."""
    from benchmarks.runner import zoo_schedule

    kwargs = {k: zoo_schedule(v) for k, v in {"learning_rate": "lin_3e-4", "policy_actions": "policy"}.items()}
    assert kwargs["policy_actions"] == "policy"
    assert kwargs["learning_rate"](1.0) == pytest.approx(3e-4) and kwargs["learning_rate"](0.0) == 0.0


def test_the_benchmarks_label_the_step_they_train():
    """FRPO's default is the per-state step: a benchmark's label for Algorithm 1 must still train it."""
    from benchmarks.learning import frpo_arguments
    from benchmarks.throughput import FRPO_VARIANTS

    assert frpo_arguments("{}", "")["policy_actions"] == "replay"  # the rows' "" is the replay step
    assert frpo_arguments('{"policy_actions": "policy"}', "policy+bf16")["policy_actions"] == "policy"
    with pytest.raises(SystemExit, match=r"--variant 'bf16' with policy_actions='policy'"):
        frpo_arguments('{"policy_actions": "policy"}', "bf16")
    with pytest.raises(SystemExit, match=r"--variant 'policy' with policy_actions='replay'"):
        frpo_arguments("{}", "policy")
    for name, kwargs in FRPO_VARIANTS.items():
        assert kwargs["policy_step"] == ("per_state" if "+policy" in name else "replay"), name


def test_offline_provenance_is_no_markdown_heading(monkeypatch):
    """offline.py's output is pasted into the docs: its provenance lines must not be headings there."""
    import argparse

    from test_docs import markdown_headings

    from benchmarks.offline import provenance_lines
    from sb3_frpo.datasets import collect

    args = argparse.Namespace(env="Hopper-v5", behaviour_steps=300, gradient_steps=20, seeds=[0], datasets=["medium"])
    lines = provenance_lines(args, {"medium": collect("Hopper-v5", "random", 60, seed=0)})
    assert lines[0].startswith("Measured on Hopper-v5") and lines[-1].startswith("- medium: 60 transitions")
    assert markdown_headings("\n".join(lines)) == []


def test_behaviour_run_resumes_after_sigkill(tmp_path):
    """The behaviour run (the runner's ``BehaviourRunSpec``) killed after its first checkpoint continues from it:
    every checkpoint's row once and its model, the final buffer the whole run in order (never wrapped, no transition
    lost at the stop) with the episode the stop cut ended at the stop's transition; run again, it does nothing."""
    import glob
    import pickle
    import signal
    import time

    out, rows, runs = tmp_path / "behaviour", tmp_path / "behaviour.csv", tmp_path / "runs"
    args = ["--env", "Hopper-v5", "--steps", "1200", "--checkpoint-freq", "200", "--learning-starts", "100",
            "--eval-episodes", "1", "--seed", "3", "--out", str(out), "--csv", str(rows)]  # fmt: skip
    with open(rows, "w") as f:  # a row of another run, and one of a run of this one that left no checkpoint
        f.write("commit,env,seed,step,deterministic_return,stochastic_return,normalized_stochastic,wall_s\n")
        f.write("x,Hopper-v5,4,200,0,0,0,0\nx,Hopper-v5,3,200,0,0,0,0\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "SB3_FRPO_RUNS": str(runs)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.behaviour", *args],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # the run's own process with it
    )
    deadline = time.time() + 300
    while not glob.glob(str(runs / "*" / "latest.json")) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL, "the run ended before it could be killed"
    with open(rows, "a") as f:  # a row past the checkpoint, as a run stopped between a row and its checkpoint leaves
        f.write("x,Hopper-v5,3,999999,0,0,0,0\n")
    run_script("behaviour.py", *args, runs=str(runs))
    (log,) = glob.glob(str(runs / "*" / "log.txt"))
    with open(log) as f:
        resumed = f.read()
    assert "resumed at step" in resumed, resumed[-2000:]
    assert [(r["seed"], int(r["step"])) for r in read_csv(str(rows))] == [("4", 200)] + [
        ("3", step) for step in (200, 400, 600, 800, 1000, 1200)
    ]
    assert read_csv(str(rows))[1]["commit"] != "x"
    models = sorted(p.name for p in out.glob("*.zip"))
    assert models == sorted(f"Hopper-v5-sac-seed3-{step}.zip" for step in (200, 400, 600, 800, 1000, 1200))
    with open(out / "Hopper-v5-sac-seed3-replay.pkl", "rb") as f:
        buffer = pickle.load(f)
    assert buffer.full and buffer.pos == 0 and buffer.buffer_size == 1200  # all 1200 transitions, none overwritten
    stop = int(resumed.split("resumed at step ")[1].split()[0])
    assert buffer.dones[stop - 1].all()  # the cut episode ends at the stop (or had ended there)
    assert not glob.glob(str(runs / "*" / "ckpt-*"))  # the finished run's checkpoint is gone
    assert "finished" in run_script("behaviour.py", *args, runs=str(runs))


def test_offline_datasets_pick_the_checkpoints_by_d4rls_rule(monkeypatch):
    """The expert is the best checkpoint, the medium the earlier one nearest a third of its return (the old picks)."""
    from benchmarks.offline_datasets import pick_checkpoints

    rows = read_csv(os.path.join(ROOT, "docs", "results", "behaviour.csv"))
    assert pick_checkpoints(rows) == (260000, 300000)  # the steps behind docs/results/offline_datasets.md
    returns = {10: 100.0, 20: 1000.0, 30: 340.0, 40: 3000.0, 50: 2900.0}
    rows = [{"step": str(k), "stochastic_return": str(v)} for k, v in returns.items()]
    assert pick_checkpoints(rows) == (20, 40)  # |1000 - 1000| = 0 beats |340 - 1000|; 50 comes after the expert
    with pytest.raises(ValueError, match="step 10"):
        pick_checkpoints([{"step": "10", "stochastic_return": "9"}, {"step": "20", "stochastic_return": "1"}])


def test_offline_datasets_rebuild_from_the_kept_checkpoints(tmp_path):
    """A build keeps its two checkpoints and rows; a build from them alone gives the same arrays (no replay buffer:
    medium-replay is left out, said in the output)."""
    from stable_baselines3 import SAC

    behaviour = tmp_path / "behaviour"
    behaviour.mkdir()
    rows = [("1000", "5.0"), ("2000", "20.0"), ("3000", "60.0")]
    with open(behaviour / "rows.csv", "w") as f:
        f.write("commit,env,seed,step,deterministic_return,stochastic_return,normalized_stochastic,wall_s\n")
        for step, ret in rows:
            f.write(f"x,Hopper-v5,0,{step},{ret},{ret},0,0\n")
            SAC("MlpPolicy", "Hopper-v5", seed=int(step), policy_kwargs={"net_arch": [8]}).save(
                behaviour / f"Hopper-v5-sac-seed0-{step}.zip"
            )
    common = ["--env", "Hopper-v5", "--seed", "0", "--medium-step", "auto", "--expert-step", "auto", "--steps", "50"]
    out = run_script(
        "offline_datasets.py", *common, "--behaviour-dir", str(behaviour), "--behaviour-csv", str(behaviour / "rows.csv"),
        "--keep-checkpoints", str(tmp_path / "kept"), "--out", str(tmp_path / "a"), "--summary", str(tmp_path / "a.md"),
    )  # fmt: skip
    assert "medium 2000, expert 3000" in out and "medium-replay left out" in out
    assert sorted(os.listdir(tmp_path / "kept")) == [
        "Hopper-v5-sac-seed0-2000.zip", "Hopper-v5-sac-seed0-3000.zip", "rows.csv"
    ]  # fmt: skip
    run_script(
        "offline_datasets.py", *common, "--behaviour-dir", str(tmp_path / "kept"),
        "--behaviour-csv", str(tmp_path / "kept" / "rows.csv"), "--out", str(tmp_path / "b"),
        "--summary", str(tmp_path / "b.md"),
    )  # fmt: skip
    table = lambda path: [line for line in open(path) if line.startswith("| ")]  # noqa: E731
    assert table(tmp_path / "a.md") == table(tmp_path / "b.md")
    assert [line.split(" | ")[0] for line in table(tmp_path / "a.md")[1:]] == ["| medium", "| expert", "| medium-expert"]


def test_offline_refuses_medium_expert_without_an_expert(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "benchmarks.offline",
            "--behaviour-steps",
            "200",
            "--dataset-steps",
            "100",
            "--datasets",
            "medium-expert",
            "--no-d3rlpy",
            "--data-dir",
            str(tmp_path),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 2 and "medium-expert need --expert" in proc.stderr


def test_throughput_prints_the_ratios():
    out = run_script(
        "throughput.py",
        "--env",
        "Pendulum-v1",
        "--steps",
        "30",
        "--learning-starts",
        "100",
        "--repeats",
        "1",
        "--algos",
        "frpo",
        "sac",
        "td3",
    )
    assert "FRPO/SAC = " in out and "FRPO/TD3 = " in out and "| 256 |" in out


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("d3rlpy") is None,
    reason="its ratios are against d3rlpy's IQL, the benchmarks extra's (it pins gymnasium): pip install -e '.[benchmarks]'",
)
def test_throughput_offline_only_measures_the_defaults_compiled_and_plain_critics():
    out = run_script(
        "throughput.py", "--env", "Pendulum-v1", "--offline-steps", "5", "--repeats", "1", "--offline-only",
        "--data-dir", "/nonexistent",
    )  # fmt: skip
    for name in ("OfflineFRPO", "OfflineFRPO(compile_update=True)", "OfflineFRPO(critic_layer_norm=False)"):
        assert f"{name}/d3rlpy IQL = " in out
    assert "FRPO/SAC" not in out  # the online measurements are not run


@pytest.mark.slow
def test_replay_mode_is_bit_for_bit_the_pre_redesign_one():
    """policy_actions='replay' computes what commit 2892970 (before issue 14's redesign) computed, to the bit."""
    known = subprocess.run(["git", "cat-file", "-e", "2892970^{commit}"], cwd=ROOT, capture_output=True, check=False)
    if known.returncode != 0:
        pytest.skip("this checkout has no git history with commit 2892970")
    out = run_script("replay_identity.py", "--against", "2892970")
    assert out.count("identical") == 6 and "DIFFERENT" not in out


def test_per_state_profile_names_every_stage():
    out = run_script("profile_per_state.py", "--repeats", "2", "--warmup", "1", "--net", "16", timeout=300)
    for stage in (
        "env step",
        "SB3 action selection",
        "target critics on B·N",
        "λ(s) solve",
        "backward",
        "optimizer step",
        "Polyak",
        "paper mode, gradient step",
        "plain-torch floor, gradient step",
    ):
        assert f"| {stage}" in out, stage


def test_her_runs_through_the_runner_with_its_own_rows(tmp_path):
    """her.py's runs are the runner's (#46): HER rows (success rate, mean return) per evaluation, resumable, and the
    same command again runs nothing twice."""
    rows_path, runs = tmp_path / "her.csv", str(tmp_path / "runs")
    args = ["--bits", "4", "--steps", "400", "--eval-freq", "200", "--eval-episodes", "3", "--seeds", "5"]
    args += ["--algos", "frpo-replay", "sac", "--learning-starts", "100", "--csv", str(rows_path)]
    run_script("her.py", *args, runs=runs)
    rows = read_csv(rows_path)
    assert list(rows[0]) == ["commit", "algo", "bits", "seed", "step", "success_rate", "mean_return", "wall_s"]
    assert sorted((r["algo"], r["bits"], r["seed"], int(r["step"])) for r in rows) == [
        ("frpo-replay", "4", "5", 200),
        ("frpo-replay", "4", "5", 400),
        ("sac", "4", "5", 200),
        ("sac", "4", "5", 400),
    ]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 and -4.0 <= float(r["mean_return"]) <= 0.0 for r in rows)
    again = run_script("her.py", *args, runs=runs)
    assert again.count(": finished (its step-400 row is in") == 2 and len(read_csv(rows_path)) == 4
