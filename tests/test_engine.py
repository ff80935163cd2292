"""
The benchmarks' engine (benchmarks/engine.py, Ray) as a user runs it: ``python -m benchmarks run`` on a local Ray,
and on a two-node Ray cluster on 127.0.0.1 (``ray start --head`` and a worker) with one run's worker killed mid-run:
every run finishes, with complete rows and none twice.
"""

from __future__ import annotations

import csv
import importlib.util
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
needs_ray = pytest.mark.skipif(
    importlib.util.find_spec("ray") is None, reason="the engine is Ray, the benchmarks extra's: pip install -e '.[benchmarks]'"
)
STEPS = [300, 600, 900, 1200, 1500]  # the smoke experiment's evaluations


def benchmarks(*args: str, **popen: object) -> subprocess.Popen:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT, "RAY_USAGE_STATS_ENABLED": "0"}
    return subprocess.Popen(
        [sys.executable, "-m", "benchmarks", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True, **popen,
    )  # fmt: skip


def rows_by_seed(path: str) -> dict[str, list[int]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    seeds: dict[str, list[int]] = {}
    for row in rows:
        seeds.setdefault(row["seed"], []).append(int(row["step"]))
    return seeds


def test_run_list_names_the_committed_studies_experiments():
    out = subprocess.run(
        [sys.executable, "-m", "benchmarks", "run", "--list"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    names = [line.split()[0] for line in out.splitlines()]
    names_of_studies = ("awr-recipe", "awr", "awr-recipe+uniform-weights", "learning-pendulum", "stability-base", "suite-frpo")
    names_of_studies += ("offline-protocol", "offline-protocol-confirm", "offline-100k", "her", "behaviour", "smoke")
    for name in names_of_studies:
        assert name in names, name
    assert len(names) == len(set(names))


#: Committed row files that no experiment writes, and why: their rows came from loops older than the runner, in
#: columns without a run's key (the ablations' variant, the small comparison's run columns) or beside a fix.
LEGACY = {
    "ablation/pendulum_buffer2000.csv": "written before the variant column (learning-ablation-buffer2000 reruns it)",
    "ablation/pendulum_temperature0.2.csv": "written before the variant column (learning-ablation-temperature0.2)",
    "offline.csv": "the first small comparison's loop, before the runner's run columns (wall_s, frpo_kwargs)",
    "suite/learning_bf16_before_fix.csv": "the suite's bf16 rows kept beside the fix that replaced them",
}


def test_every_committed_run_is_an_experiments_run():
    """Each committed row file of a run's format is some experiment's, and each of its runs (the row format's key:
    learner, env, seed, setting) is one of that experiment's runs (``python -m benchmarks run --list``)."""
    import glob

    from benchmarks.registry import registry

    declared: dict[str, set] = {}
    formats: dict[str, object] = {}
    for item in registry().values():
        if item.study == "engine":
            continue
        for spec in item.runs():
            # the learning rows, and a comparison's row per finished run (its run_csv, keyed as its curves)
            for rows in {item.csv, getattr(spec, "run_csv", "") or item.csv}:
                path = os.path.normpath(os.path.join(ROOT, rows))
                declared.setdefault(path, set()).add(tuple(map(str, spec.key)))
                formats[path] = spec.rows
    results = os.path.join(ROOT, "docs", "results")
    problems = []
    for path in sorted(glob.glob(os.path.join(results, "**", "*.csv"), recursive=True)):
        name = os.path.relpath(path, results)
        if name in LEGACY or "diagnostics" in name or "sanity" in name or name.endswith(("random.csv", "machines.csv")):
            continue  # diagnostics beside their learning rows; random returns and machines are no runs
        if path not in declared:
            problems.append(f"{name}: no experiment writes it")
            continue
        with open(path, newline="") as f:
            committed = {formats[path].key_of(row) for row in csv.DictReader(f)}  # type: ignore[attr-defined]
        problems += [f"{name}: {key} is no experiment's run" for key in sorted(committed - declared[path])]
    assert not problems, "\n".join(problems)


def test_without_ray_the_runs_go_to_local_processes(tmp_path):
    """A machine without Ray (the tests extra has none): ``run`` says so and runs the experiment in local processes,
    the same runs and rows (the smoke experiment's seed 0); run again, it finds the run finished."""
    code = "import sys; sys.modules['ray'] = None; from benchmarks.__main__ import main; sys.exit(main(sys.argv[1:]))"
    args = ["run", "smoke", "--seeds", "0", "--out", str(tmp_path / "rows"), "--runs", str(tmp_path / "runs")]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": ROOT}
    done = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and "Ray is not installed" in done.stdout, done.stdout[-2000:] + done.stderr[-2000:]
    assert rows_by_seed(str(tmp_path / "rows" / "runs" / "smoke" / "learning.csv")) == {"0": STEPS}
    again = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and "finished (its step-1500 row is in" in again.stdout and "Ray" not in again.stdout


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ray_cli(*args: str) -> int:
    """``ray ARGS`` in a session of its own, whose id it returns: the processes ``ray start`` leaves running (the
    node's GCS, raylet, agents and workers) stay in that session, so :func:`stop_sessions` stops this node alone."""
    ray = os.path.join(os.path.dirname(sys.executable), "ray")
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    cli = subprocess.Popen([ray, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                           start_new_session=True)  # fmt: skip
    output, _ = cli.communicate(timeout=300)
    assert cli.returncode == 0, output[-3000:]
    return cli.pid  # a session leader's id is its session's


def stop_sessions(sessions: set[int], grace: float = 10.0) -> None:
    """Stop every process of ``sessions`` (not ``ray stop``, which stops every Ray on the machine, a user's
    running experiments included): SIGTERM, then SIGKILL for those still there after ``grace`` seconds."""
    import psutil

    def members() -> list[psutil.Process]:
        found = []
        for pid in psutil.pids():
            try:
                if os.getsid(pid) in sessions:
                    found.append(psutil.Process(pid))
            except (OSError, psutil.Error):
                pass  # gone meanwhile
        return found

    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, grace)):
        procs = members()
        for proc in procs:
            try:
                proc.send_signal(sig)
            except psutil.Error:
                pass
        psutil.wait_procs(procs, timeout=wait)
    assert not members(), [proc.pid for proc in members()]


def test_the_backlog_names_experiments_and_their_runs(tmp_path):
    from benchmarks.__main__ import backlog
    from benchmarks.registry import experiment

    lines = backlog(os.path.join(ROOT, "benchmarks", "backlog.txt"))
    assert all(experiment(name).runs(envs, seeds) for name, envs, seeds in lines)  # each committed line picks runs
    good = tmp_path / "good.txt"
    good.write_text("# a comment\n\nawr --seeds 1 2  # AWR's seeds\nawr-recipe --env Walker2d-v5\n")
    assert backlog(str(good)) == [("awr", None, [1, 2]), ("awr-recipe", ["Walker2d-v5"], None)]
    bad = tmp_path / "backlog.txt"
    bad.write_text("awr --seeds 1\nawr-recipe --seed 2\n")
    with pytest.raises(SystemExit, match=r"backlog.txt:2: 'awr-recipe --seed 2': unknown \['--seed', '2'\]"):
        backlog(str(bad))
    bad.write_text("no-such-experiment\n")
    with pytest.raises(SystemExit, match="unknown experiment 'no-such-experiment'"):
        [experiment(name) for name, _, _ in backlog(str(bad))]


def test_table2_lists_every_run_of_the_table_each_finished_in_the_committed_rows():
    """benchmarks/table2.txt, the campaign as one backlog: every run the generated Table 2 scores (its cells, the
    controls, the runs set against the Pearson recipe, the contact-force table; read from the report's own lists) is
    one of its runs, and each of its runs has its budget row committed, so the command reruns none of them."""
    from benchmarks import paper_table
    from benchmarks import paper_table_report as report
    from benchmarks.__main__ import backlog
    from benchmarks.registry import experiment
    from benchmarks.specs import is_finished, read_rows

    lines = backlog(os.path.join(ROOT, "benchmarks", "table2.txt"))
    runs = [(experiment(name), spec) for name, envs, seeds in lines for spec in experiment(name).runs(envs, seeds)]
    unfinished = [spec.run_id for item, spec in runs if not is_finished(spec, os.path.join(ROOT, item.csv))]
    assert not unfinished, unfinished
    listed = {(spec.env, spec.divergence, spec.variant, spec.seed) for _, spec in runs}
    envs = report.CAMPAIGN_ENVS
    keys = {report.cell(env, d, v) for env in envs for _, d, v in (*report.CAMPAIGN_COLUMNS, *report.AGAINST_RECIPE)}
    keys |= {("Hopper-v5", "pearson", variant) for _, variant in report.CONTROLS}
    keys |= {("Humanoid-v5", d, v) for _, d, v in report.WITH_CONTACT_FORCES}
    scored = report.scored_runs(read_rows(os.path.join(ROOT, paper_table.OUT, "learning.csv")), 1_000_000)
    in_the_table = {(*key, seed) for key in keys for seed in scored.get(key, {})}
    assert len(in_the_table) > 50  # the committed table's runs (each cell at three seeds)
    assert in_the_table <= listed, sorted(in_the_table - listed)


def test_an_empty_backlog_says_nothing_is_left_to_run(tmp_path):
    empty = tmp_path / "backlog.txt"
    empty.write_text("# every run of the campaign has finished\n")
    done = benchmarks("run", "--backlog", str(empty))
    out, _ = done.communicate(timeout=120)
    assert done.returncode == 0 and out.strip().splitlines()[-1] == f"{empty}: no experiment left to run", out
    named = benchmarks("run")  # neither names nor a backlog: an error that says what to give
    out, _ = named.communicate(timeout=120)
    assert named.returncode != 0 and "name the experiments to run, or --backlog FILE" in out, out


@pytest.mark.slow
@needs_ray
def test_a_cluster_finishes_every_run_once_when_a_worker_is_killed(tmp_path):
    port = free_port()
    temp = f"/tmp/ray-{os.getpid()}"  # Ray's sockets live here: a short path
    rows, runs = tmp_path / "rows", tmp_path / "runs"
    # both nodes keep their files (and the address file a later ``ray.init()`` would read) in ``temp``, not /tmp/ray
    sessions = {ray_cli("start", "--head", "--node-ip-address=127.0.0.1", f"--port={port}", "--num-cpus=0",
                        f"--temp-dir={temp}", "--include-dashboard=false", "--disable-usage-stats")}  # fmt: skip
    try:
        sessions.add(ray_cli("start", f"--address=127.0.0.1:{port}", "--num-cpus=2", f"--temp-dir={temp}",
                             "--disable-usage-stats"))  # the worker node  # fmt: skip
        driver = benchmarks("run", "smoke", "--address", f"127.0.0.1:{port}", "--out", str(rows), "--runs", str(runs))
        killed = None
        deadline = time.time() + 600
        while killed is None and time.time() < deadline and driver.poll() is None:
            time.sleep(1.0)
            for run_dir in runs.glob("*") if runs.exists() else []:
                claim, latest = run_dir / "claim.lock", run_dir / "latest.json"
                if latest.exists() and claim.exists() and claim.read_text().strip():
                    killed = int(claim.read_text())
                    os.kill(killed, signal.SIGKILL)  # its worker dies mid-run, past its first checkpoint
                    break
        assert killed is not None, "no run reached a checkpoint"
        output, _ = driver.communicate(timeout=900)
        assert driver.returncode == 0, output[-3000:]
        seeds = rows_by_seed(str(rows / "runs" / "smoke" / "learning.csv"))
        assert seeds == {"0": STEPS, "1": STEPS, "2": STEPS}, seeds  # every row once, in order, each run complete
        assert output.count(": resumed") == 1 and output.count(": started") == 2, output[-3000:]  # the killed one continued
    finally:
        stop_sessions(sessions)  # this cluster's processes alone: another Ray on the machine runs on
        shutil.rmtree(temp, ignore_errors=True)


@needs_ray
def test_a_failed_run_says_what_it_raised_in_the_status_and_keeps_its_traceback_in_its_log(tmp_path):
    """A run that raises: its status line names the run's own error and message (not Ray's wrapper's first line,
    which names only the task), and the traceback is in the run's log.txt beside its rows."""
    from ray.exceptions import RayTaskError

    from benchmarks.engine import _run, failure
    from benchmarks.specs import RunSpec
    from sb3_frpo import NonFiniteTrainingError

    raised = NonFiniteTrainingError("training stopped at gradient step 7: non-finite train/actor_loss\nmore")
    wrapped = RayTaskError("frpo-run", "Traceback ...", raised, proctitle="ray::frpo-run", pid=1, ip="127.0.0.1")
    first = str(wrapped).splitlines()[0]  # what a status showed before: the task, not what it raised
    assert "ray::frpo-run" in first and "train/actor_loss" not in first
    expected = "failed: NonFiniteTrainingError: training stopped at gradient step 7: non-finite train/actor_loss"
    assert failure(wrapped) == expected  # the run's own error, its message's first line
    assert failure(RuntimeError("")) == "failed: RuntimeError"

    spec = RunSpec("frpo", "Pendulum-v1", 0, 600, 300, eval_episodes=1, checkpoint_freq=300, variant="bad",
                   kwargs={"learning_starts": 100, "temperature": -1.0})  # fmt: skip
    with pytest.raises(ValueError, match="temperature") as error:
        _run(spec.to_json(), str(tmp_path / "learning.csv"), str(tmp_path / "diagnostics.csv"), str(tmp_path), 1, "runs")
    log = (tmp_path / spec.run_id / "log.txt").read_text()
    assert "Traceback (most recent call last)" in log and str(error.value) in log
