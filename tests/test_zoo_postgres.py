"""
Distributed tuning on a real PostgreSQL server, started for this test from Debian's ``initdb``/``pg_ctl`` (a
throw-away cluster in a temporary folder, on a free localhost port, stopped at the end): two workers share one study,
and the trial of a worker killed mid-trial ends FAILED and is run again (the zoo wrapper's Optuna heartbeat).
``.ci/run`` installs the server where it is missing and sets SB3_FRPO_REQUIRE_POSTGRES=1, so there it cannot skip.
"""

import glob
import os
import pwd
import shutil
import socket
import subprocess
import sys
import tempfile
import time

import pytest

optuna = pytest.importorskip("optuna")

REQUIRED = os.environ.get("SB3_FRPO_REQUIRE_POSTGRES") == "1"


def _missing(reason: str) -> None:
    if REQUIRED:
        pytest.fail(f"{reason} (SB3_FRPO_REQUIRE_POSTGRES=1)")
    pytest.skip(reason)


def postgres_bindir() -> str | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    if found:
        return os.path.dirname(found[-1])
    pg_ctl = shutil.which("pg_ctl")
    return os.path.dirname(pg_ctl) if pg_ctl else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def postgres_url():
    bindir = postgres_bindir()
    if bindir is None:
        _missing("no PostgreSQL server binaries (initdb, pg_ctl); on Debian: apt-get install postgresql")
    try:
        import psycopg  # noqa: F401
    except ImportError:
        _missing("no psycopg (the tests extra installs psycopg[binary], SQLAlchemy's PostgreSQL driver)")
    root = tempfile.mkdtemp(prefix="sb3frpo-pg-")
    as_user: list[str] = []
    if os.geteuid() == 0:  # initdb refuses to run as root: the cluster belongs to the postgres system user
        user = pwd.getpwnam("postgres")
        os.chown(root, user.pw_uid, user.pw_gid)
        as_user = ["runuser", "-u", "postgres", "--"]
    data, port = os.path.join(root, "data"), free_port()
    run = lambda *cmd: subprocess.run([*as_user, *cmd], check=True, capture_output=True, text=True, timeout=120)  # noqa: E731
    run(os.path.join(bindir, "initdb"), "-D", data, "-A", "trust", "-U", "postgres", "--no-sync")
    options = f"-p {port} -k {root} -c listen_addresses=127.0.0.1 -c fsync=off"
    run(os.path.join(bindir, "pg_ctl"), "-D", data, "-o", options, "-l", os.path.join(root, "server.log"), "-w", "start")
    try:
        yield f"postgresql://postgres@127.0.0.1:{port}/postgres"
    finally:
        run(os.path.join(bindir, "pg_ctl"), "-D", data, "-m", "immediate", "stop")
        shutil.rmtree(root, ignore_errors=True)


def zoo_worker(cwd, storage: str, seed: int, steps: int = 150) -> subprocess.Popen:
    args = [
        "train",
        "--algo",
        "frpo",
        "--env",
        "Pendulum-v1",
        "-optimize",
        "--n-trials",
        "1",
        "--storage",
        storage,
        "--study-name",
        "frpo-pendulum",
        "-n",
        str(steps),
        "--sampler",
        "random",
        "--pruner",
        "none",
        "--n-evaluations",
        "1",
        "--eval-episodes",
        "1",
        "-f",
        "logs",
        "-params",
        "learning_starts:50",
        "--optuna-heartbeat",
        "1",
        "--optuna-grace",
        "3",
        "--seed",
        str(seed),
    ]
    env = dict(os.environ, PYTHONUNBUFFERED="1", OMP_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, "-m", "sb3_frpo.zoo", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def trials(storage: str):
    return optuna.load_study(study_name="frpo-pendulum", storage=storage).trials


def test_workers_share_a_postgresql_study_and_a_killed_workers_trial_fails(postgres_url, tmp_path):
    # The study is created once (as docs/guide/zoo.md says: two workers creating Optuna's tables at the same instant
    # race), then two workers at once, one trial each
    optuna.create_study(study_name="frpo-pendulum", storage=postgres_url, direction="maximize")
    workers = [zoo_worker(tmp_path, postgres_url, seed) for seed in (1, 2)]
    for w in workers:
        _out, err = w.communicate(timeout=400)
        assert w.returncode == 0, err[-3000:]
    complete = [t for t in trials(postgres_url) if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 2 and all("divergence" in t.params for t in complete)

    # A worker killed in the middle of a (long) trial
    victim = zoo_worker(tmp_path, postgres_url, seed=3, steps=1_000_000)
    deadline = time.time() + 300
    while not any(t.state == optuna.trial.TrialState.RUNNING for t in trials(postgres_url)):
        assert victim.poll() is None and time.time() < deadline, victim.stderr.read()[-3000:] if victim.poll() else "timeout"
        time.sleep(1)
    victim.kill()
    victim.wait()
    time.sleep(4)  # longer than the grace period: its heartbeat has stopped
    survivor = zoo_worker(tmp_path, postgres_url, seed=4)
    _out, err = survivor.communicate(timeout=400)
    assert survivor.returncode == 0, err[-3000:]

    states = [t.state for t in trials(postgres_url)]
    assert optuna.trial.TrialState.RUNNING not in states  # nothing left RUNNING forever
    failed = [t for t in trials(postgres_url) if t.state == optuna.trial.TrialState.FAIL]
    assert len(failed) == 1
    retried = [t for t in trials(postgres_url) if optuna.storages.RetryFailedTrialCallback.retried_trial_number(t) is not None]
    assert [optuna.storages.RetryFailedTrialCallback.retried_trial_number(t) for t in retried] == [failed[0].number]
