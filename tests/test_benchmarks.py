"""
The benchmarks end to end (tiny budgets): the studies' runs through the resumable runner (the code the experiments of
``python -m benchmarks run`` run), their summaries, and the tools (``python -m benchmarks.<tool> ...`` in a
subprocess, as a user runs them); the tests read what they wrote (CSV rows, saved models, plots). d3rlpy is not a
test dependency (it pins gymnasium): its parts run where it is installed (CI's benchmarks environment).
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
def test_learning_then_offline_with_its_model_as_expert(tmp_path, capsys):
    """A learning line's runs, their final models saved, then the offline comparison on datasets built from a short
    behaviour SAC with the learned SAC as its expert (medium-expert), through the runner, and its table."""
    from benchmarks.learning import Experiment, run_specs
    from benchmarks.offline import Comparison, add_expert, build_datasets, comparison_specs, runner_data_dir, summarize
    from benchmarks.runner import run_all

    curves, sanity, models, runs = tmp_path / "learning.csv", tmp_path / "sanity.csv", tmp_path / "models", tmp_path / "runs"
    line = Experiment(("Hopper-v5",), ("frpo", "sac"), (0,), 300, 150, eval_episodes=1, out=(str(curves), str(sanity)))
    codes = run_all(
        run_specs(line), str(curves), str(sanity), checkpoint_root=str(runs), diagnostics="sanity", save_dir=str(models)
    )
    assert not any(codes.values())
    rows = read_csv(curves)
    assert sorted((r["algo"], int(r["step"])) for r in rows) == [("frpo", 150), ("frpo", 300), ("sac", 150), ("sac", 300)]
    assert all(r["env"] == "Hopper-v5" and r["commit"] for r in rows)
    san = read_csv(sanity)
    assert [int(r["step"]) for r in san] == [300]  # recorded once the buffer holds more than a batch (256)
    assert 0.0 <= float(san[-1]["clip_ratio"]) <= 1.0 and float(san[-1]["policy_std"]) > 0
    expert = models / "sac---Hopper-v5-seed0-300.zip"
    assert expert.exists() and (models / "frpo-pearson-Hopper-v5-seed0-300.zip").exists()

    data, out_csv, out_curves = str(tmp_path / "data"), tmp_path / "offline.csv", tmp_path / "curves.csv"
    paths = build_datasets("Hopper-v5", 300, 300, data, seed=0)
    add_expert(paths, "Hopper-v5", str(expert), 300, data, seed=0)
    kinds = ("medium", "medium-replay", "medium-expert")
    comparison = Comparison(
        tuple((kind, "frpo:pearson", (0, 1)) for kind in kinds), 20, eval_episodes=1, csv=str(out_csv),
        curve_csv=str(out_curves),
    )  # fmt: skip
    specs = comparison_specs(comparison)
    codes = run_all(
        specs, str(out_curves), str(out_curves), checkpoint_root=str(runs), data_dir=runner_data_dir("Hopper-v5", paths, data)
    )
    assert not any(codes.values())
    rows = read_csv(out_csv)
    assert sorted((r["dataset"], r["seed"]) for r in rows) == sorted((d, s) for d in kinds for s in ("0", "1"))
    final = read_csv(out_curves)  # the runner's rows: the final evaluations
    assert sorted((r["dataset"], r["seed"], r["gradient_steps"]) for r in final) == sorted(
        (r["dataset"], r["seed"], "20") for r in rows
    )
    table = summarize(str(out_csv))
    assert "| Hopper-v5 | medium-expert | OfflineFRPO pearson |" in table and "| 0, 1 |" in table


def test_the_learning_study_declares_every_committed_run():
    """Every run of the learning study's committed CSVs (algo, divergence, variant, env, seed) is a line of its
    EXPERIMENTS writing that file, every line has rows there, and every line builds its runs (the step its variant
    names)."""
    import glob

    from benchmarks.learning import EXPERIMENTS, run_specs
    from benchmarks.runner import ONLINE

    results = os.path.join(ROOT, "docs", "results")
    files = [os.path.join(results, name) for name in ("learning.csv", "exploration/learning.csv")]
    files += [os.path.join(results, "per_state_speed", "learning.csv")]
    files += [p for p in glob.glob(os.path.join(results, "ablation", "*.csv")) if not p.endswith("_sanity.csv")]
    declared: dict[str, set] = {}
    for name, line in EXPERIMENTS.items():
        specs = run_specs(line)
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


def test_offline_comparison_runs_through_the_runner_and_skips_finished_runs(tmp_path, capsys):
    """A comparison's runs are the runner's: every evaluation a row of its curves CSV, each finished run a row of its
    CSV in the committed files' columns; run again, nothing runs; a schedule the runner cannot keep is refused with
    its values. With d3rlpy installed (the benchmarks extra), its IQL runs beside OfflineFRPO."""
    from benchmarks.offline import CSV_FIELDS, CURVE_FIELDS, Comparison, comparison_specs, summarize
    from benchmarks.runner import run_all

    runs, curves, final = str(tmp_path / "runs"), tmp_path / "curves.csv", tmp_path / "offline.csv"
    learners = ("frpo:kl", *(("iql",) if importlib.util.find_spec("d3rlpy") else ()))
    data = str(tmp_path / "data")
    line = Comparison(
        tuple(("medium", learner, (0,)) for learner in learners), 40, 20, 1, '{"batch_size": 32}', csv=str(final),
        curve_csv=str(curves), dataset_dir=data, build=(300, 300),
    )  # fmt: skip
    codes = run_all(comparison_specs(line), str(curves), str(curves), checkpoint_root=runs, data_dir=line.prepare())
    assert not any(codes.values())
    rows = read_csv(curves)
    frpo = [r for r in rows if r["learner"] == "OfflineFRPO kl"]
    assert list(rows[0]) == CURVE_FIELDS and [int(r["gradient_steps"]) for r in frpo] == [20, 40]
    assert {r["frpo_kwargs"] for r in frpo} == {'{"batch_size": 32}'}
    assert len(rows) == 2 * len(learners)
    run = next(r for r in read_csv(final) if r["learner"] == "OfflineFRPO kl")
    assert list(run) == CSV_FIELDS and run["normalized_score"] == frpo[-1]["normalized_score"]
    assert float(run["gradient_steps_per_s"]) > 0
    assert '| medium | OfflineFRPO kl {"batch_size": 32} |' in summarize(str(final))  # its arguments name it
    capsys.readouterr()
    run_all(comparison_specs(line), str(curves), str(curves), checkpoint_root=runs, data_dir=line.prepare())
    assert capsys.readouterr().out.count("finished") == len(learners) and read_csv(curves) == rows
    with pytest.raises(ValueError, match="30"):
        comparison_specs(Comparison((("medium", "frpo:kl", (0,)),), 40, 30, 1))


def test_learning_runs_through_the_runner_and_resumes_by_the_same_command(tmp_path, capsys):
    """A learning line's runs are the runner's: rows and FRPO's sanity rows per evaluation, the zoo's DQN beside
    FRPO, the final models saved, and the same runs again run nothing twice."""
    from benchmarks.learning import Experiment, run_specs
    from benchmarks.runner import run_all

    curves, sanity, runs = tmp_path / "learning.csv", tmp_path / "sanity.csv", str(tmp_path / "runs")
    line = Experiment(
        ("CartPole-v1",), ("frpo", "dqn"), (3,), 600, 300, divergences=("pearson", "kl"), eval_episodes=1,
        frpo_kwargs={"buffer_size": 2000, "policy_kwargs": {"net_arch": [16]}},
        baseline_kwargs={"learning_starts": 100, "policy_kwargs": {"net_arch": [16]}}, out=(str(curves), str(sanity)),
    )  # fmt: skip
    models = str(tmp_path / "models")
    run_all(run_specs(line), str(curves), str(sanity), checkpoint_root=runs, diagnostics="sanity", save_dir=models)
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
    capsys.readouterr()
    run_all(run_specs(line), str(curves), str(sanity), checkpoint_root=runs, diagnostics="sanity", save_dir=models)
    assert capsys.readouterr().out.count(": finished (its step-600 row is in") == 3 and len(read_csv(curves)) == 6


def test_learning_plots(tmp_path):
    pytest.importorskip("matplotlib")
    curves = tmp_path / "learning.csv"
    with open(curves, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["commit", "algo", "divergence", "env", "seed", "step", "mean_return", "std_return", "wall_s"])
        for seed, offset in ((0, 0.0), (1, 10.0)):
            for step in (100, 200):
                writer.writerow(["abc", "frpo", "pearson", "Pendulum-v1", seed, step, -1000 + step + offset, 1.0, 1.0])
    from benchmarks.learning import plot

    plot(str(curves), str(tmp_path / "none.csv"))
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
            for seed in (1, 0):  # in the order parallel runs may finish; the table lists seeds sorted
                for step, score in ((10, 20.0), (20, 40.0 + seed), (30, 50.0), (40, 60.0 + 10 * seed)):
                    row = ["abc", "Hopper-v5", "medium", learner, seed, step, score, 1.0, kwargs]
                    w_curves.writerow(row)
                w_final.writerow([*row, 100.0])
    from benchmarks.offline import plot_curves, summarize

    out = "\n".join(plot_curves(str(curves)))
    assert (tmp_path / "offline_Hopper-v5-medium.png").stat().st_size > 1000 and "offline_Hopper-v5-medium.png" in out
    table = summarize(str(final), str(curves))
    # compile_update alone is the same learner; another argument is a row of its own;
    # finals 60 and 70 (sample std 7.1); last three: (40 + s, 50, 60 + 10 s), means 50 and 53.7 (sample std 2.6)
    assert "| Hopper-v5 | medium | OfflineFRPO hellinger | 65.0 ± 7.1 | 51.8 ± 2.6 | 0, 1 |" in table
    assert '| OfflineFRPO hellinger {"clip_margin": "auto"} | 65.0 ± 7.1 |' in table and "| d3rlpy IQL |" in table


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

    assert frpo_arguments({}, "")["policy_actions"] == "replay"  # the rows' "" is the replay step
    assert frpo_arguments({"policy_actions": "policy"}, "policy+bf16")["policy_actions"] == "policy"
    with pytest.raises(SystemExit, match=r"variant 'bf16' with policy_actions='policy'"):
        frpo_arguments({"policy_actions": "policy"}, "bf16")
    with pytest.raises(SystemExit, match=r"variant 'policy' with policy_actions='replay'"):
        frpo_arguments({}, "policy")
    for name, kwargs in FRPO_VARIANTS.items():
        assert kwargs["policy_step"] == ("per_state" if "+policy" in name else "replay"), name


def test_behaviour_run_resumes_after_sigkill(tmp_path):
    """The behaviour run (the runner's ``BehaviourRunSpec``) killed after its first checkpoint continues from it:
    every checkpoint's row once and its model, the final buffer the whole run in order (never wrapped, no transition
    lost at the stop) with the episode the stop cut ended at the stop's transition; run again, it does nothing."""
    import glob
    import pickle
    import signal
    import time

    from benchmarks.behaviour import behaviour_spec
    from benchmarks.runner import run_all

    out, rows, runs = tmp_path / "behaviour", tmp_path / "behaviour.csv", tmp_path / "runs"
    spec = behaviour_spec("Hopper-v5", 1200, 200, seed=3, eval_episodes=1, learning_starts=100, out=str(out))
    args = ["--spec", spec.to_json(), "--csv", str(rows), "--diag-csv", str(rows), "--checkpoint-root", str(runs)]
    with open(rows, "w") as f:  # a row of another run, and one of a run of this one that left no checkpoint
        f.write("commit,env,seed,step,deterministic_return,stochastic_return,normalized_stochastic,wall_s\n")
        f.write("x,Hopper-v5,4,200,0,0,0,0\nx,Hopper-v5,3,200,0,0,0,0\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "SB3_FRPO_RUNS": str(runs)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "benchmarks.runner", *args],  # the process run_all starts for a run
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
    run_all([spec], str(rows), str(rows), checkpoint_root=str(runs))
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
    assert run_all([spec], str(rows), str(rows), checkpoint_root=str(runs)) == {spec.run_id: 0}  # finished: skipped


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


def test_an_offline_comparison_refuses_datasets_it_does_not_build(tmp_path):
    from benchmarks.offline import Comparison

    line = Comparison((("medium-expert", "frpo:kl", (0,)),), 20, dataset_dir=str(tmp_path), build=(200, 100))
    with pytest.raises(
        SystemExit, match=r"datasets \['medium-expert'\] are not built here; built: \['medium', 'medium-replay'\]"
    ):
        line.prepare()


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
    """policy_actions='replay' computes what commit 2892970 (before the step's redesign) computed, to the bit."""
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


def test_her_runs_through_the_runner_with_its_own_rows(tmp_path, capsys):
    """HER's runs are the runner's: HER rows (success rate, mean return) per evaluation, resumable, and the same
    runs again run nothing twice."""
    from benchmarks.her import her_specs
    from benchmarks.runner import run_all

    rows_path, runs = tmp_path / "her.csv", str(tmp_path / "runs")
    specs = her_specs(
        bits=4, steps=400, eval_freq=200, eval_episodes=3, seeds=(5,), algos=("frpo-replay", "sac"), learning_starts=100
    )
    run_all(specs, str(rows_path), str(rows_path), checkpoint_root=runs)
    rows = read_csv(rows_path)
    assert list(rows[0]) == ["commit", "algo", "bits", "seed", "step", "success_rate", "mean_return", "wall_s"]
    assert sorted((r["algo"], r["bits"], r["seed"], int(r["step"])) for r in rows) == [
        ("frpo-replay", "4", "5", 200),
        ("frpo-replay", "4", "5", 400),
        ("sac", "4", "5", 200),
        ("sac", "4", "5", 400),
    ]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 and -4.0 <= float(r["mean_return"]) <= 0.0 for r in rows)
    capsys.readouterr()
    run_all(specs, str(rows_path), str(rows_path), checkpoint_root=runs)
    assert capsys.readouterr().out.count(": finished (its step-400 row is in") == 2 and len(read_csv(rows_path)) == 4
