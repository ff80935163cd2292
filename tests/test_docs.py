"""
The docs as a reader sees them: no heading that a generated fragment did not mean to have, a navigation that lists
only the real pages, and equations rendered from the built files alone (MathJax bundled, no network).
"""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys
from html.parser import HTMLParser

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOCS = os.path.join(ROOT, "docs")
INCLUDE = re.compile(r"^```\{include\}\s+(\S+)", re.M)
TOCTREE = re.compile(r"^```\{toctree\}\n(.*?)^```", re.M | re.S)


def markdown_headings(text: str) -> list[str]:
    """The ATX heading lines of a Markdown text, outside fenced code blocks."""
    headings, fence = [], None
    for line in text.splitlines():
        stripped = line.lstrip()
        match = re.match(r"(`{3,}|~{3,})", stripped)
        if match:
            if fence is None:
                fence = match.group(1)[0] * len(match.group(1))
            elif stripped.startswith(fence):
                fence = None
            continue
        if fence is None and re.match(r"#{1,6}(\s|$)", stripped) and len(line) - len(stripped) < 4:
            headings.append(line)
    return headings


def included_fragments() -> list[str]:
    """Every file under docs/results/ that a docs page includes with ``{include}``."""
    found = set()
    for folder, _, files in os.walk(DOCS):
        if "_build" in folder:
            continue
        for name in files:
            if name.endswith(".md"):
                path = os.path.join(folder, name)
                with open(path) as f:
                    for target in INCLUDE.findall(f.read()):
                        found.add(os.path.normpath(os.path.join(folder, target)))
    return sorted(p for p in found if p.startswith(os.path.join(DOCS, "results") + os.sep))


def toctree_pages() -> list[str]:
    """The pages the home page's toctrees list, in order."""
    with open(os.path.join(DOCS, "index.md")) as f:
        text = f.read()
    pages = []
    for body in TOCTREE.findall(text):
        pages += [line.strip() for line in body.splitlines() if line.strip() and not line.strip().startswith(":")]
    return pages


def test_the_heading_check_sees_headings_and_skips_code():
    text = "# a heading\ntext\n```text\n# a comment in a code block\n```\n    # indented code\n## another"
    assert markdown_headings(text) == ["# a heading", "## another"]


def test_included_result_fragments_have_no_headings():
    fragments = included_fragments()
    assert os.path.join(DOCS, "results", "offline_hopper_small.md") in fragments
    offending = {}
    for path in fragments:
        with open(path) as f:
            headings = markdown_headings(f.read())
        if headings:
            offending[os.path.relpath(path, ROOT)] = headings
    assert not offending, f"generated fragments with heading lines (write provenance as a sentence): {offending}"


class _Links(HTMLParser):
    """The links of the ``li.toctree-l1`` items inside ``div.toctree-wrapper`` (the home page's contents)."""

    def __init__(self) -> None:
        super().__init__()
        self.depth = 0  # inside a toctree-wrapper div
        self.in_l1 = False
        self.links: list[str] = []

    def handle_starttag(self, tag, attrs):
        classes = (dict(attrs).get("class") or "").split()
        if tag == "div" and ("toctree-wrapper" in classes or self.depth):
            self.depth += 1
        if self.depth and tag == "li":
            self.in_l1 = "toctree-l1" in classes
        if self.depth and self.in_l1 and tag == "a":
            self.links.append(dict(attrs)["href"])
            self.in_l1 = False

    def handle_endtag(self, tag):
        if tag == "div" and self.depth:
            self.depth -= 1


@pytest.mark.slow
def test_docs_build_lists_only_real_pages_and_bundle_mathjax(tmp_path):
    """The build, then the reader's checks on it (headless Chromium: Debian's chromium, .ci/run installs it)."""
    out = tmp_path / "html"
    build = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", DOCS, str(out)],
        capture_output=True,
        text=True,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    parser = _Links()
    parser.feed((out / "index.html").read_text())
    assert [link.removesuffix(".html") for link in parser.links] == toctree_pages()
    # the equations render from the built files alone: MathJax is bundled and no page loads it from elsewhere
    assert (out / "_static" / "mathjax" / "tex-chtml.js").exists()
    for page in ("modules/frpo.html", "objective.html"):
        html = (out / page).read_text()
        assert "_static/mathjax/tex-chtml.js" in html and "cdn.jsdelivr" not in html, page
    assert "white-space: normal" in (out / "_static" / "custom.css").read_text()
    check_built_html(str(out))


def api_listing() -> list[str]:
    """The objects api.md documents, in the order it lists them (``automodule`` ``:members:`` lists)."""
    with open(os.path.join(DOCS, "api.md")) as f:
        text = f.read()
    names = []
    for module, members in re.findall(r"\.\. automodule:: (\S+)\n(?:   :[\w-]+:\n)*   :members: ([^\n]+)", text):
        names += [f"{module}.{m.strip()}" for m in members.split(",")]
    return names


@pytest.mark.slow
@pytest.mark.parametrize("wrap, broken", [("anywhere", True), ("normal", False)])
def test_html_check_finds_a_token_broken_in_a_narrow_column(tmp_path, wrap, broken):
    """The reader's check on a page like the Results page's summary: a long first column squeezes a short one."""
    import html_check

    css = (pathlib.Path(DOCS) / "_static" / "custom.css").read_text()
    if wrap == "anywhere":  # the cells' wrapping the docs had: any character may end a line
        css = css.replace("overflow-wrap: normal;", "overflow-wrap: anywhere;")
    long = "what the rows show about the weights and the recipe, read against the controls " * 6
    rows = "".join(f"<tr><td>question{i} Hopper-v5</td><td>{long}</td><td>3328.25</td></tr>" for i in range(3))
    (tmp_path / "custom.js").write_text((pathlib.Path(DOCS) / "_static" / "custom.js").read_text())
    page = (
        f'<html><head><title>t</title><style>{css}</style><script src="custom.js"></script></head><body>'
        '<div class="rst-content" style="width: 600px">'
        f'<div class="wy-table-responsive"><table class="docutils"><tr><th>question</th><th>answer</th><th>Hopper</th>'
        f"</tr>{rows}</table></div></div></body></html>"
    )
    (tmp_path / "index.html").write_text(page)
    found = html_check.broken_tokens(str(tmp_path))
    assert bool(found) == broken, found
    assert html_check.wide_tables(str(tmp_path)) == []  # wide or not, the table scrolls inside the column


def check_built_html(html_dir: str) -> None:
    """The built docs in headless Chromium at 1300 px (tests/html_check.py): every page titled, every local
    link landing, no table cut at the content column, no word or number broken across lines in a table, the Results
    page's answer on its first screen, and the API
    page in api.md's order."""
    import html_check

    assert html_check.untitled_pages(html_dir) == []
    assert html_check.broken_local_anchors(html_dir) == []
    with open(os.path.join(html_dir, "api.html")) as f:
        ids = re.findall(r'<dt class="sig sig-object py" id="([\w.]+)"', f.read())
    listed = api_listing()
    assert [i for i in ids if i in set(listed)] == listed
    driver = html_check.browser()
    try:
        assert html_check.wide_tables(html_dir, driver) == []
        assert html_check.broken_tokens(html_dir, driver) == []
        assert html_check.answer_on_first_screen(html_dir, driver)
    finally:
        driver.quit()


FENCE_BASH = re.compile(r"^```bash\n(.*?)^```", re.M | re.S)
SCRIPT = re.compile(r"python -m benchmarks\.(\w+)|bash (benchmarks/\w+\.sh)|python -m benchmarks (run|summarize|rows)\b")


def benchmark_commands(text: str) -> list[tuple[str, list[str]]]:
    """``(script, [--flags])`` of every ``python -m benchmarks.X ...`` / ``bash benchmarks/X.sh`` command in the bash
    blocks of a page (continuation lines joined, comments dropped); ``python -m benchmarks run NAME ...`` is
    ``("benchmarks run", [NAME ..., --flags])``: the experiments it names and its flags."""
    import shlex

    commands = []
    for block in FENCE_BASH.findall(text):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = line.split("  #")[0].split(" # ")[0]
            for part in re.split(r";\s*|&&", line):
                match = SCRIPT.search(part)
                if not match:
                    continue
                tokens = shlex.split(part[match.end() :], posix=True)
                if match.group(3):  # the experiments' command: the names before its first flag, then its flags
                    first = next((i for i, t in enumerate(tokens) if t.startswith("-")), len(tokens))
                    names = tokens[:first] if match.group(3) != "rows" else []
                    flags = [t.split("=")[0] for t in tokens if t.startswith("--")]
                    commands.append((f"benchmarks {match.group(3)}", [*names, *flags]))
                    continue
                script = f"benchmarks/{match.group(1)}.py" if match.group(1) else match.group(2)
                commands.append((script, [t.split("=")[0] for t in tokens if t.startswith("--")]))
    return commands


def test_the_command_reader_finds_scripts_and_flags():
    text = (
        "```bash\npython -m benchmarks.a --x 1 \\\n    --y '{\"k\": 1}'   # --not-a-flag\n"
        'for s in 0; do\n  python -m benchmarks.b --z "$s"; done\n```\n'
    )
    assert benchmark_commands(text) == [("benchmarks/a.py", ["--x", "--y"]), ("benchmarks/b.py", ["--z"])]
    text = "```bash\npython -m benchmarks run awr paper --env Hopper-v5 --seeds 1   # --no\n```\n"
    assert benchmark_commands(text) == [("benchmarks run", ["awr", "paper", "--env", "--seeds"])]


def test_the_reproduce_commands_name_scripts_and_flags_that_exist():
    """The benchmark commands of the Results and Performance pages (hours of compute: those a page does not skip run
    with ``-m slow`` on a copy of the committed rows, conftest.py) name a tool that exists with only flags it (or the
    modules it shares) defines, or experiments that ``python -m benchmarks run --list`` lists with that command's
    flags."""
    from benchmarks.registry import registry

    known = registry()
    with open(os.path.join(ROOT, "benchmarks", "__main__.py")) as f:
        command_source = f.read()

    helpers = ""
    for name in sorted(os.listdir(os.path.join(ROOT, "benchmarks"))):
        if name.startswith("_") and name.endswith(".py"):
            with open(os.path.join(ROOT, "benchmarks", name)) as f:
                helpers += f.read()
    pages = ["performance.md", "results.md", *sorted(p for p in os.listdir(DOCS) if p.startswith("results_"))]
    problems, seen = [], 0
    for page in pages:
        with open(os.path.join(DOCS, page)) as f:
            text = f.read()
        commands = benchmark_commands(text)
        for script, flags in commands:
            seen += 1
            if script.startswith("benchmarks "):  # experiments by name
                problems += [
                    f"{page}: no experiment {name!r}" for name in flags if not name.startswith("-") and name not in known
                ]
                problems += [
                    f"{page}: {script} has no flag {f}" for f in flags if f.startswith("--") and f'"{f}"' not in command_source
                ]
                continue
            path = os.path.join(ROOT, script)
            if not os.path.exists(path):
                problems.append(f"{page}: {script} does not exist")
                continue
            with open(path) as f:
                source = f.read() + helpers
            problems += [f"{page}: {script} has no flag {flag}" for flag in flags if f'"{flag}"' not in source]
    assert seen >= 30, seen
    assert not problems, "\n".join(problems)


def test_the_docs_fast_setting_caps_the_budgets_and_undoes_itself():
    """conftest.py runs the docs' examples with every training budget capped, then restores it for the other tests."""
    import importlib.util

    from stable_baselines3 import SAC

    from sb3_frpo.datasets import collect

    path = os.path.join(ROOT, "tests", "docs_fast", "sitecustomize.py")
    spec = importlib.util.spec_from_file_location("docs_fast_under_test", path)
    fast = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fast)
    fast.install(30)
    try:
        from sb3_frpo.datasets import collect as capped_collect

        model = SAC("MlpPolicy", "Pendulum-v1", learning_starts=10)
        assert model.learn(200).num_timesteps == 30
        assert len(capped_collect("Pendulum-v1", "random", 200)) == 30
    finally:
        fast.uninstall()
    from sb3_frpo.datasets import collect as restored

    assert restored is collect and len(restored("Pendulum-v1", "random", 60)) == 60
    assert SAC("MlpPolicy", "Pendulum-v1", learning_starts=10).learn(60).num_timesteps == 60


PAGE = """Each block needs the one before it, as a reader's paste would.

```python
x = 0
```
{steps}
<!-- skip: next if(True, reason="stands for a block that needs a machine of the reader's") -->
```python
raise SystemExit("a skipped block ran")
```
"""


def test_a_page_runs_in_one_worker_under_xdist(tmp_path):
    """The root conftest's hook keeps each page on one pytest-xdist worker: two pages of thirteen chained examples each
    and a ``skip: next`` pass with two workers (``--dist load`` alone splits them, and the chain and the skip break)."""
    step = "\n```python\nassert x == {i}\nx = {j}\n```\n"
    steps = "".join(step.format(i=i, j=i + 1) for i in range(12))
    for name in ("a.md", "b.md"):
        (tmp_path / name).write_text(PAGE.format(steps=steps))
    (tmp_path / "conftest.py").write_text(
        "import importlib.util\n"
        "from sybil import Sybil\n"
        "from sybil.parsers.myst import PythonCodeBlockParser, SkipParser\n"
        f"spec = importlib.util.spec_from_file_location('sb3_frpo_root_conftest', {os.path.join(ROOT, 'conftest.py')!r})\n"
        "root = importlib.util.module_from_spec(spec)\n"
        "spec.loader.exec_module(root)\n"
        "pytest_collection_modifyitems = root.pytest_collection_modifyitems\n"
        "pytest_collect_file = Sybil(parsers=[PythonCodeBlockParser(), SkipParser()], patterns=['*.md']).pytest()\n"
    )
    (tmp_path / "pytest.ini").write_text("[pytest]\naddopts = -p no:cacheprovider\n")
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-n", "2", "--dist", "loadgroup", "-q", "-rA", str(tmp_path)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-2000:]
    assert "28 passed, 2 skipped" in result.stdout, result.stdout[-2000:]
