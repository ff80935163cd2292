"""The offline runs of benchmarks/runner.py: OfflineFRPO and d3rlpy's learners killed with SIGKILL and resumed."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest
from test_runner import kill_when

from benchmarks._common import package_env
from benchmarks.runner import (
    OFFLINE,
    OfflineRunSpec,
    is_finished,
    load_checkpoint,
    read_rows,
    run_one_offline,
    spec_from_json,
)
from sb3_frpo.datasets import collect, save_hdf5


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """A small Hopper-v5 dataset of a random policy, as ``<dir>/Hopper-v5-random.hdf5``."""
    path = tmp_path_factory.mktemp("data")
    save_hdf5(collect("Hopper-v5", "random", 3_000, seed=0, kind="random"), str(path / "Hopper-v5-random.hdf5"))
    return str(path)


def spec(learner: str = "frpo", **changes) -> OfflineRunSpec:
    base = dict(
        learner=learner,
        env="Hopper-v5",
        dataset="random",
        seed=1,
        gradient_steps=400,
        eval_freq=50,
        eval_episodes=1,
        checkpoint_freq=100,
        divergence="reverse_kl" if learner == "frpo" else "-",
        kwargs={"batch_size": 64} if learner == "frpo" else {},
    )
    if changes.get("learner", learner) != "frpo" and "divergence" not in changes:
        base.update(divergence="-", kwargs={})
    return OfflineRunSpec(**{**base, **changes})


@pytest.mark.parametrize(
    "changes, message",
    [
        (dict(learner="cql"), "learner must be one of"),
        (dict(gradient_steps=0), "gradient_steps must be a positive integer"),
        (dict(checkpoint_freq=75), "multiples of eval_freq"),
        (dict(learner="iql", divergence="kl"), "divergence, variant and kwargs name OfflineFRPO settings"),
        (dict(divergence="-"), "OfflineFRPO needs a divergence"),
    ],
)
def test_bad_offline_specs_are_refused_with_the_value(changes, message):
    with pytest.raises(ValueError, match=message):
        spec(**{"learner": "frpo", **changes})


def test_offline_and_online_specs_round_trip_and_differ():
    s = spec("frpo")
    assert spec_from_json(s.to_json()) == s and s.run_id.startswith("offline-frpo-reverse_kl-Hopper-v5-random-s1-400-")
    assert spec("frpo", seed=2).run_id != s.run_id and s.key == ("frpo", "reverse_kl", "", "Hopper-v5", "random", "1")


def test_a_missing_dataset_is_named_with_how_to_build_it(tmp_path):
    with pytest.raises(SystemExit, match=r"no dataset at .*Hopper-v5-random\.hdf5; build it with"):
        run_one_offline(spec("frpo"), str(tmp_path / "a.csv"), str(tmp_path / "d.csv"), str(tmp_path), str(tmp_path))


@pytest.mark.parametrize(
    "learner",
    [
        "frpo",
        pytest.param(
            "iql",
            marks=pytest.mark.skipif(
                importlib.util.find_spec("d3rlpy") is None,
                reason="d3rlpy is the benchmarks extra's (it pins gymnasium 1.0): pip install -e '.[benchmarks]'",
            ),
        ),
    ],
)
def test_offline_sigkill_then_the_same_command_resumes(tmp_path, data_dir, learner):
    """
    Killed after a checkpoint, the run resumes from it: rows up to it kept, rows past it measured again, each
    gradient step once, the diagnostics beside them, and a finished run skipped.
    """
    s = spec(learner)
    csv_path, diag_path, root = str(tmp_path / "rows.csv"), str(tmp_path / "diag.csv"), str(tmp_path / "runs")
    cmd = [sys.executable, "-m", "benchmarks.runner", "--spec", s.to_json(), "--csv", csv_path]
    cmd += ["--diag-csv", diag_path, "--checkpoint-root", root, "--data-dir", data_dir]
    run_dir = os.path.join(root, s.run_id)

    def steps() -> list[int]:
        return [int(r["gradient_steps"]) for r in read_rows(csv_path)]

    ckpt_step = kill_when(cmd, lambda c: bool(c) and any(step > c["num_timesteps"] for step in steps()), run_dir)
    kept = [r for r in read_rows(csv_path) if int(r["gradient_steps"]) <= ckpt_step]
    assert 100 <= ckpt_step < s.gradient_steps and kept

    out = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=package_env())
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert out.stdout.strip().endswith("resumed")
    rows = read_rows(csv_path)
    assert steps() == list(range(50, s.gradient_steps + 1, 50)) and rows[: len(kept)] == kept
    assert all(0 <= float(r["normalized_score"]) < 50 and float(r["return_mean"]) != 0 for r in rows)  # random data
    diag = read_rows(diag_path)
    assert [int(r["gradient_steps"]) for r in diag] == list(range(50, s.gradient_steps + 1, 50))
    assert all(float(r["rss_mb"]) > 0 for r in diag)
    assert (diag[-1]["lambda"] != "") == (learner == "frpo")  # OfflineFRPO's λ; d3rlpy's learners have none
    assert is_finished(s, csv_path) and load_checkpoint(run_dir) is None
    assert all(OFFLINE.key_of(r) == s.key for r in rows)

    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=package_env())
    assert again.returncode == 0 and again.stdout.strip().endswith("finished")
    assert read_rows(csv_path) == rows
