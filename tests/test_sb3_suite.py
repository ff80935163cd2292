"""
SB3's own test suite as a standing check (opt-in: ``python -m pytest -m sb3suite``; ``.ci/run`` runs it).

The sdist of the installed stable-baselines3 ships its ``tests/`` folder. This test downloads it
(``pip download --no-deps --no-binary :all: stable-baselines3==<installed version>``), unpacks the tests into a
temporary folder, and runs :data:`SB3_TEST_FILES` there with FRPO in SAC's place: a ``conftest.py`` written next to them
sets ``stable_baselines3.SAC = FRPO`` before the test modules import it, and keeps the test cases that use SAC (those
parametrized with it, and those whose code names it). No SB3 code is copied into this repository.
:data:`NOT_APPLICABLE` (listed in docs/guide/sb3_parity.md) are the cases that exercise SAC-specific arguments or
attributes; everything else must pass.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import tarfile
import xml.etree.ElementTree as ET
from importlib.metadata import version

import pytest

pytestmark = pytest.mark.sb3suite

SB3_TEST_FILES = [
    "test_save_load.py",
    "test_predict.py",
    "test_callbacks.py",
    "test_dict_env.py",
    "test_cnn.py",
    "test_train_eval_mode.py",
    "test_deterministic.py",
    "test_tensorboard.py",
    "test_custom_policy.py",
    "test_vec_normalize.py",
    "test_run.py",
    "test_logger.py",
]

#: SB3 test cases that exercise what only SAC has, with the reason (docs/guide/sb3_parity.md lists the same).
NOT_APPLICABLE = {
    "test_save_load.py::test_save_load_pytorch_var": "reads SAC's entropy coefficient attribute log_ent_coef",
    "test_save_load.py::test_save_load_policy[True-MlpPolicy-FRPO]": "passes use_sde=True (SAC's gSDE exploration)",
    "test_save_load.py::test_save_load_policy[True-CnnPolicy-FRPO]": "passes use_sde=True (SAC's gSDE exploration)",
    "test_run.py::test_sac[auto]": "passes ent_coef (SAC's entropy coefficient)",
    "test_run.py::test_sac[0.01]": "passes ent_coef (SAC's entropy coefficient)",
    "test_run.py::test_sac[auto_0.01]": "passes ent_coef (SAC's entropy coefficient)",
    "test_run.py::test_offpolicy_multi_env[FRPO]": "passes use_sde=True and sde_sample_freq to SAC",
}

CONFTEST = """
import inspect

import stable_baselines3
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_frpo import FRPO

stable_baselines3.SAC = FRPO  # before the test modules run "from stable_baselines3 import SAC"
NOT_APPLICABLE = {not_applicable!r}


def pytest_collection_modifyitems(config, items):
    keep, drop = [], []
    for item in items:
        callspec = getattr(item, "callspec", None)
        params = callspec.params.values() if callspec else []
        classes = [v for v in params if isinstance(v, type) and issubclass(v, BaseAlgorithm)]
        uses_sac = FRPO in classes if classes else "SAC" in inspect.getsource(item.function)
        name = item.nodeid.split("/")[-1]
        (keep if uses_sac and name not in NOT_APPLICABLE else drop).append(item)
    items[:] = keep
    config.hook.pytest_deselected(items=drop)
"""


@pytest.fixture(scope="module")
def sb3_tests(tmp_path_factory) -> pathlib.Path:
    root = tmp_path_factory.mktemp("sb3")
    installed = version("stable-baselines3")
    download = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "download",
            "--quiet",
            "--no-deps",
            "--no-binary",
            ":all:",
            f"stable-baselines3=={installed}",
            "-d",
            str(root),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert download.returncode == 0, (
        f"could not download the sdist of stable-baselines3 {installed}: {download.stderr[-2000:]}"
    )
    (sdist,) = root.glob("stable_baselines3-*.tar.gz")
    with tarfile.open(sdist) as tar:
        members = [m for m in tar.getmembers() if "/tests/" in m.name]
        tar.extractall(root, members=members, filter="data")
    tests = next(root.glob("stable_baselines3-*/tests"))
    (tests / "conftest.py").write_text(CONFTEST.format(not_applicable=set(NOT_APPLICABLE)))
    return tests


def test_sb3_test_files_pass_with_frpo_in_sacs_place(sb3_tests):
    missing = [f for f in SB3_TEST_FILES if not (sb3_tests / f).exists()]
    assert not missing, f"the stable-baselines3 sdist has no {missing}"
    report = sb3_tests / "report.xml"
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONPATH="")
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "-n",  # two workers, as this project's own suite (SB3's tests extra has pytest-xdist too)
            "2",
            f"--junitxml={report}",
            *(f"tests/{f}" for f in SB3_TEST_FILES),
        ],
        cwd=sb3_tests.parent,
        env=env,
        capture_output=True,
        text=True,
        timeout=3000,
    )
    cases = ET.parse(report).getroot().iter("testcase")
    failed = [
        f"{c.get('classname')}::{c.get('name')}" for c in cases if c.find("failure") is not None or c.find("error") is not None
    ]
    assert result.returncode in (0, 1), result.stdout[-3000:] + result.stderr[-3000:]
    assert not failed, f"SB3 tests failing with FRPO in SAC's place: {failed}\n{result.stdout[-4000:]}"
    ran = sum(1 for _ in ET.parse(report).getroot().iter("testcase"))
    assert ran >= 50, f"only {ran} SB3 test cases ran with FRPO:\n{result.stdout[-2000:]}"
