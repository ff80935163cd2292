"""
Every Python and shell example of the README and the docs pages runs in the test suite, as a reader pastes it:
in a fresh folder outside the repository, one namespace per page (a page's examples build on each other), with the
training budgets cut to ``DOCS_CAP`` steps (tests/docs_fast/sitecustomize.py: the only change to what runs). The
benchmark commands of the results pages run too, with ``pytest -m slow``, on the page's copy of the committed rows
(the runs those finish are skipped, the others trained for ``DOCS_CAP`` steps; checkpoints and data in the page's
folder). An example that cannot run here says why in the page, beside it
(``<!-- skip: next if(True, reason="...") -->``).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import tempfile
from typing import Any

import pytest
from sybil import Sybil
from sybil.integration.pytest import SybilItem
from sybil.parsers.myst import CodeBlockParser, PythonCodeBlockParser, SkipParser

ROOT = os.path.dirname(os.path.abspath(__file__))
FAST = os.path.join(ROOT, "tests", "docs_fast")
#: the most env steps (or gradient steps, or transitions collected) any example trains for
DOCS_CAP = 256


def _load_fast() -> Any:
    """tests/docs_fast/sitecustomize.py as a module of its own name (not the interpreter's ``sitecustomize``)."""
    spec = importlib.util.spec_from_file_location("sb3_frpo_docs_fast", os.path.join(FAST, "sitecustomize.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_FAST = _load_fast()


def _shell_env(folder: str) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": FAST,  # sitecustomize.py: the budgets capped in every Python process a command starts
        "SB3_FRPO_DOCS_CAP": str(DOCS_CAP),
        "OMP_NUM_THREADS": "1",
        "MPLBACKEND": "Agg",
        # the runner's checkpoints, the offline data and the lanes' logs in the page's folder, never the user's cache
        "SB3_FRPO_RUNS": os.path.join(folder, "runs"),
        "SB3_FRPO_DATA": os.path.join(folder, "data"),
        "SB3_FRPO_CACHE": os.path.join(folder, "cache"),
    }


def run_shell(example) -> None:
    """A shell block, run by bash in the page's folder (``set -e``: the first failing command fails the example)."""
    folder = example.namespace["__docs_dir__"]
    result = subprocess.run(
        ["bash", "-e", "-o", "pipefail", "-c", example.parsed],
        cwd=folder,
        env=_shell_env(folder),
        capture_output=True,
        text=True,
        timeout=900,
    )
    if result.returncode != 0:
        raise AssertionError(
            f"exit code {result.returncode}\n--- stdout\n{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-4000:]}"
        )


def setup(namespace: dict) -> None:
    """A fresh folder for the page, holding a link to the repository's benchmarks/ and examples/ (which the
    reproduce commands name) and the budgets capped in this process."""
    folder = tempfile.mkdtemp(prefix="sb3-frpo-docs-")
    for name in ("benchmarks", "examples"):
        os.symlink(os.path.join(ROOT, name), os.path.join(folder, name))
    # a copy of the committed rows: a benchmark command run here skips the runs they finish and writes only here
    shutil.copytree(os.path.join(ROOT, "docs", "results"), os.path.join(folder, "docs", "results"))
    namespace["__docs_dir__"], namespace["__cwd__"] = folder, os.getcwd()
    os.chdir(folder)
    _FAST.install(DOCS_CAP)


def teardown(namespace: dict) -> None:
    _FAST.uninstall()  # the tests that share this process train at their own budgets
    os.chdir(namespace["__cwd__"])
    shutil.rmtree(namespace["__docs_dir__"], ignore_errors=True)


def is_benchmark(example: Any) -> bool:
    """A shell block that runs the benchmarks (``python -m benchmarks run NAME``, ``python -m benchmarks.<tool>``)."""
    return isinstance(example.parsed, str) and "python -m benchmarks" in example.parsed


@pytest.hookimpl(tryfirst=True)  # before pytest's own hook deselects by marker
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """
    A page's examples run in order in one process: Sybil keeps a page's namespace and its skip directives in the
    process that runs them, so a page split between two pytest-xdist workers loses both (a ``skip: next`` run on one
    worker does not skip its block on the other). Each page is one ``xdist_group``, which ``--dist loadgroup``
    (pyproject.toml) sends to one worker.

    A benchmark command that no directive skips is ``slow`` (``pytest -m slow``): run on the page's copy of the
    committed rows with the budgets capped, it skips the runs those rows finish, trains the others for
    ``DOCS_CAP`` steps and writes its summaries there (what a reader's paste does on a clone, minus the hours).
    """
    previous: dict[str, Any] = {}
    for item in items:
        if not isinstance(item, SybilItem):
            continue
        page = os.path.relpath(str(item.path), ROOT)
        item.add_marker(pytest.mark.xdist_group(page))
        before = previous.get(page)
        skipped = before is not None and isinstance(before.parsed, tuple) and before.parsed[0] == "next"
        if is_benchmark(item.example) and not skipped:
            item.add_marker(pytest.mark.slow)
        previous[page] = item.example


pytest_collect_file = Sybil(
    parsers=[
        PythonCodeBlockParser(),
        CodeBlockParser(language="bash", evaluator=run_shell),
        SkipParser(),
    ],
    patterns=["README.md", "docs/*.md", "docs/guide/*.md", "docs/modules/*.md"],
    excludes=["docs/_build/*", "docs/results/*"],
    setup=setup,
    teardown=teardown,
).pytest()
