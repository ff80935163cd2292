"""
Every third-party module that ``sb3_frpo/`` imports is declared: eagerly imported ones in ``install_requires``, the
ones only an optional feature needs through ``optional_import(module, extra)`` with that extra in ``setup.cfg`` (so a
user without it gets an error naming ``pip install "sb3-frpo[extra]"``).
"""

from __future__ import annotations

import ast
import configparser
import pathlib
import re
import sys
from importlib.metadata import packages_distributions

import pytest

from sb3_frpo.common.utils import optional_import

ROOT = pathlib.Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "sb3_frpo"

#: Import names of distributions that are not installed here (packages_distributions() only knows installed ones).
KNOWN_IMPORT_NAMES = {
    "pyyaml": {"yaml"},
    "stable_baselines3": {"stable_baselines3"},
    "sb3_contrib": {"sb3_contrib"},
    "sbx_rl": {"sbx"},
    "psycopg": {"psycopg"},
    "gymnasium_robotics": {"gymnasium_robotics"},
    "ale_py": {"ale_py"},
}


def _dist_name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement.strip(), maxsplit=1)[0].lower().replace("-", "_").replace(".", "_")


def read_requirements(setup_cfg: pathlib.Path) -> tuple[set[str], dict[str, set[str]]]:
    """``(install_requires, {extra: requirements})`` as normalized distribution names."""
    cfg = configparser.ConfigParser()
    cfg.read(setup_cfg)
    lines = lambda text: {_dist_name(x) for x in text.splitlines() if x.strip() and not x.strip().startswith("#")}  # noqa: E731
    extras = {name: lines(value) for name, value in cfg["options.extras_require"].items()}
    return lines(cfg["options"]["install_requires"]), extras


def import_names(distributions: set[str]) -> set[str]:
    """Top-level module names the distributions provide."""
    provided: set[str] = set()
    for module, dists in packages_distributions().items():
        if any(_dist_name(d) in distributions for d in dists):
            provided.add(module)
    for dist in distributions:
        provided |= KNOWN_IMPORT_NAMES.get(dist, {dist})
    return provided


def imports_of(path: pathlib.Path) -> list[tuple[str, int, str | None]]:
    """``(module, line, extra)`` for every absolute import of ``path``; ``extra`` is set for ``optional_import`` calls."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[str, int, str | None]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.module, node.lineno, None))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Name)
            and node.func.id == "optional_import"
            and len(node.args) == 2
            and all(isinstance(a, ast.Constant) and isinstance(a.value, str) for a in node.args)
        ):
            found.append((node.args[0].value, node.lineno, node.args[1].value))
    return found


def undeclared_imports(files: list[pathlib.Path], setup_cfg: pathlib.Path) -> list[str]:
    """A line per import that no requirement of ``setup_cfg`` covers (an empty list when all are declared)."""
    required, extras = read_requirements(setup_cfg)
    required_names = import_names(required)
    problems = []
    for path in files:
        for module, line, extra in imports_of(path):
            top = module.split(".")[0]
            if top in sys.stdlib_module_names or top in ("__future__", "sb3_frpo"):
                continue
            where = f"{path.relative_to(path.parents[1])}:{line}"
            if extra is None:
                if top not in required_names:
                    problems.append(
                        f"{where}: imports {module!r}, which install_requires does not provide; declare it or use "
                        "optional_import(module, extra)"
                    )
            elif extra not in extras:
                problems.append(f"{where}: optional_import names the extra {extra!r}, which setup.cfg lacks")
            elif top not in import_names(extras[extra]) | required_names:
                problems.append(f"{where}: optional_import({module!r}, {extra!r}) but the extra {extra!r} does not provide it")
    return problems


def test_every_import_of_the_package_is_declared():
    files = sorted(PACKAGE.rglob("*.py"))
    assert len(files) > 10
    assert undeclared_imports(files, ROOT / "setup.cfg") == []


def test_the_check_finds_an_undeclared_import(tmp_path):
    (tmp_path / "pkg").mkdir()
    module = tmp_path / "pkg" / "mod.py"
    module.write_text(
        "import numpy\nimport pandas\n\n\ndef f():\n    import seaborn\n    return optional_import('rl_zoo3', 'zoo')\n"
        "\n\ndef g():\n    return optional_import('pandas', 'nope')\n"
    )
    setup_cfg = tmp_path / "setup.cfg"
    setup_cfg.write_text("[options]\ninstall_requires =\n    numpy\n\n[options.extras_require]\nzoo =\n    rl_zoo3\n")
    problems = undeclared_imports([module], setup_cfg)
    assert len(problems) == 3, problems
    assert "'pandas', which install_requires" in problems[0]
    assert "'seaborn'" in problems[1]
    assert "extra 'nope'" in problems[2]


def test_every_extra_is_a_list_of_installable_names():
    required, extras = read_requirements(ROOT / "setup.cfg")
    assert {"tests", "zoo", "minari", "benchmarks", "docs"} <= set(extras)
    # the default suite runs the zoo's -optimize (pandas) and the examples: tests must hold what they import
    assert {"pandas", "rl_zoo3", "optuna", "pyyaml", "minari", "matplotlib"} <= extras["tests"]
    assert "torch" in required


def test_optional_import_names_the_extra():
    with pytest.raises(ImportError, match=r'pip install "sb3-frpo\[zoo\]"'):
        optional_import("sb3_frpo_no_such_module", "zoo")
    assert optional_import("json", "zoo").dumps([1]) == "[1]"
