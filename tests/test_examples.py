"""
Every file in examples/ runs at a tiny budget, so the docs that include them cannot drift. Each runs from a copy
outside the repository, as a user who copies it from the docs runs it.
"""

import os
import pathlib
import shutil
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))


def test_examples_are_found():
    assert {"train_online.py", "custom_divergence.py", "offline_hdf5.py", "offline_minari.py"} <= set(SCRIPTS)


@pytest.mark.parametrize("script", SCRIPTS)
def test_example_runs(script, tmp_path):
    # as pasted, with every training budget capped (tests/docs_fast/sitecustomize.py, as for the docs' examples)
    env = dict(
        os.environ,
        PYTHONPATH=str(pathlib.Path(__file__).parent / "docs_fast"),
        SB3_FRPO_DOCS_CAP="256",
        MINARI_DATASETS_PATH=str(tmp_path / "minari"),
        OMP_NUM_THREADS="1",
    )
    copy = shutil.copy(EXAMPLES / script, tmp_path / script)  # alone: nothing else of examples/ next to it
    result = subprocess.run([sys.executable, copy], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
