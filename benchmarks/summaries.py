"""
Every committed summary of the benchmarks, written again from its CSVs alone (a stale summary fails CI).

    python -m benchmarks.summaries            # write them all in place
    python -m benchmarks.summaries --check    # write each into a copy of its folder and compare; exit 1 on a difference
    python -m benchmarks.summaries --staged   # write them from the rows staged in git (what the commit will hold)

``--staged`` is for committing rows while runs append more (``python -m benchmarks rows``): each summary is
written from the index's copy of its folder and copied back into the work tree, so the commit's summaries are the
commit's rows', whatever a run appended meanwhile.

Each entry names its folder under ``docs/results``, the Markdown files it writes there, and how (the same function
``python -m benchmarks summarize NAME`` calls for its experiments); the plots are written beside them and not compared.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
from collections.abc import Callable

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(os.path.dirname(HERE), "docs", "results")


def _suite(folder: str) -> None:
    from benchmarks._suite import SUITES, write_summary

    csv_path, random_path = os.path.join(folder, "learning.csv"), os.path.join(folder, "random.csv")
    write_summary(csv_path, random_path, folder, SUITES["mujoco-100k"]["steps"])


def _stability(folder: str) -> None:
    from benchmarks.stability import write_study_summary

    write_study_summary(folder)


def _paper_table(folder: str, budget: int = 1_000_000, reference: str | None = None) -> None:
    from benchmarks.paper_table_report import write_report

    csv_path, diag_path = os.path.join(folder, "learning.csv"), os.path.join(folder, "diagnostics.csv")
    write_report(csv_path, diag_path, folder, budget=budget, reference_csv=reference)


def _paper_table_investigation(folder: str) -> None:
    # beside it, the table's runs cut at 300k: the folder's sibling paper_table/ (in a staged copy), else the tree's
    sibling = os.path.join(os.path.dirname(folder), "paper_table", "learning.csv")
    reference = sibling if os.path.exists(sibling) else os.path.join(RESULTS, "paper_table", "learning.csv")
    _paper_table(folder, 300_000, reference)


def _offline_table(folder: str) -> None:
    from benchmarks.offline import write_table

    write_table(folder)


def _answer(folder: str) -> None:
    from benchmarks.answer import write_answer

    write_answer(folder)  # read from its sibling folders (suite, paper_table, offline_protocol)


def _offline_protocol(folder: str) -> None:
    from benchmarks.offline_protocol import write_summary

    write_summary(os.path.join(folder, "learning.csv"), folder)


#: folder under docs/results -> (the Markdown files compared, the writer)
SUMMARIES: dict[str, tuple[tuple[str, ...], Callable[[str], None]]] = {
    "suite": (("summary.md",), _suite),
    "stability": (("summary.md",), _stability),
    "paper_table": (("table.md", "table2.md"), _paper_table),
    "paper_table_investigation": (("table.md",), _paper_table_investigation),
    "offline_protocol": (("summary.md",), _offline_protocol),
    "offline_100k": (("table.md",), _offline_table),
    "offline_kl_temperature": (("table.md",), _offline_table),
    "answer": (("answer.md",), _answer),
}


def stale(names: list[str] | None = None) -> dict[str, list[str]]:
    """Each summary written into a copy of its folder: ``folder -> the files that came out different``."""
    different: dict[str, list[str]] = {}
    for name in names or list(SUMMARIES):
        files, write = SUMMARIES[name]
        with tempfile.TemporaryDirectory() as tmp:
            # the whole of docs/results: a summary may read its siblings' rows (the answer box reads three folders)
            shutil.copytree(RESULTS, os.path.join(tmp, "results"))
            copy = os.path.join(tmp, "results", name)
            write(copy)
            for file in files:
                with open(os.path.join(RESULTS, name, file)) as a, open(os.path.join(copy, file)) as b:
                    if a.read() != b.read():
                        different.setdefault(name, []).append(file)
    return different


def write_staged(names: list[str]) -> list[str]:
    """Each summary written from the index's copy of its folder, its files copied into the work tree."""
    import glob
    import subprocess

    root = os.path.dirname(os.path.dirname(RESULTS))
    written = []
    for name in names:
        files, write = SUMMARIES[name]
        with tempfile.TemporaryDirectory() as tmp:
            folder = os.path.join("docs", "results", name)
            tracked = subprocess.run(
                ["git", "ls-files", "-z", "--", os.path.join("docs", "results")],  # siblings too (the answer box)
                cwd=root,
                check=True,
                capture_output=True,
            ).stdout
            checkout = ["git", "checkout-index", "-z", "--stdin", f"--prefix={tmp}{os.sep}"]
            subprocess.run(checkout, cwd=root, check=True, input=tracked)
            copy = os.path.join(tmp, folder)
            write(copy)
            for path in [*files, *(os.path.basename(p) for p in glob.glob(os.path.join(copy, "*.png")))]:
                shutil.copyfile(os.path.join(copy, path), os.path.join(root, folder, path))
                written.append(os.path.join(folder, path))
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    parser.add_argument("--staged", action="store_true", help="write from the rows staged in git")
    parser.add_argument("names", nargs="*", help=f"some of {list(SUMMARIES)} (default: all)")
    args = parser.parse_args()
    unknown = set(args.names) - set(SUMMARIES)
    if unknown:
        raise SystemExit(f"unknown summaries {sorted(unknown)}; choose among {list(SUMMARIES)}")
    if args.check:
        different = stale(args.names)
        for name, files in different.items():
            print(f"docs/results/{name}: {', '.join(files)} differ from a regeneration (python -m benchmarks.summaries)")
        raise SystemExit(1 if different else 0)
    if args.staged:
        print("\n".join(write_staged(args.names or list(SUMMARIES))))
        return
    for name in args.names or list(SUMMARIES):
        SUMMARIES[name][1](os.path.join(RESULTS, name))


if __name__ == "__main__":
    main()
