"""
The docs as a reader sees them: no heading that a generated fragment did not mean to have, a navigation that lists
only the real pages, and equations rendered from the built files alone (MathJax bundled, no network).
"""

from __future__ import annotations

import os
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
