"""
The built docs as a reader sees them in headless Chromium (Debian's chromium and chromium-driver):

- :func:`untitled_pages`: pages whose ``<title>`` is Sphinx's "<no title>";
- :func:`broken_local_anchors`: links to a local page or ``#fragment`` that is not there;
- :func:`wide_tables`: tables cut at the content column at a window width (1300 px): wider than the column and not
  inside a box of the column that scrolls sideways;
- :func:`broken_tokens`: words or numbers in a table cell broken across lines ("questi/on", "25/8");
- :func:`answer_on_first_screen`: whether the Results page's answer box starts within the first screen;
- :func:`screenshots`: PNGs of pages' first screens.

    python tests/html_check.py docs/_build/html --screenshots docs/screenshots   # the committed screenshots
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from html.parser import HTMLParser
from urllib.parse import unquote, urldefrag

WIDTH, HEIGHT = 1300, 900


class _Page(HTMLParser):
    """A page's title, the ids it defines and the links it holds."""

    def __init__(self) -> None:
        super().__init__()
        self.title, self.ids, self.links, self._in_title = "", set(), [], False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for key in ("id", "name"):
            if a.get(key):
                self.ids.add(a[key])
        if tag == "a" and a.get("href"):
            self.links.append(a["href"])
        self._in_title = tag == "title"

    def handle_endtag(self, tag):
        if tag == "title":
            self._in_title = False

    def handle_data(self, data):
        if self._in_title:
            self.title += data


def pages(html_dir: str, source_pages: bool = False) -> list[str]:
    """The site's pages (relative paths), without Sphinx's index pages; with ``source_pages``, the highlighted source
    pages (``_modules/``, whose "[docs]" links lead back to the API) too."""
    found = []
    skipped = ("_sources", "_static", "_images") + (() if source_pages else ("_modules",))
    for folder, _, files in os.walk(html_dir):
        rel = os.path.relpath(folder, html_dir)
        if rel.split(os.sep)[0] in skipped:
            continue
        found += [os.path.normpath(os.path.join(rel, f)) for f in files if f.endswith(".html")]
    return sorted(p for p in found if p not in ("genindex.html", "search.html", "py-modindex.html"))


def _parse(html_dir: str, page: str) -> _Page:
    parsed = _Page()
    with open(os.path.join(html_dir, page), encoding="utf-8") as f:
        parsed.feed(f.read())
    return parsed


def untitled_pages(html_dir: str) -> list[str]:
    return [p for p in pages(html_dir) if "<no title>" in _parse(html_dir, p).title]


def broken_local_anchors(html_dir: str) -> list[str]:
    """``page: href`` of each link to a local file that does not exist, or to a fragment its target does not define."""
    parsed: dict[str, _Page] = {}
    broken = []
    for page in pages(html_dir, source_pages=True):
        for href in _parse(html_dir, page).links:
            if re.match(r"^[a-z]+:", href) or href.startswith("//"):
                continue  # http(s), mailto: not local
            target, fragment = urldefrag(href)
            path = os.path.normpath(os.path.join(os.path.dirname(page), unquote(target))) if target else page
            if not os.path.exists(os.path.join(html_dir, path)):
                broken.append(f"{page}: {href} (no such file)")
                continue
            if fragment and path.endswith(".html"):
                if path not in parsed:
                    parsed[path] = _parse(html_dir, path)
                if unquote(fragment) not in parsed[path].ids:
                    broken.append(f"{page}: {href} (no such anchor)")
    return broken


def browser():
    """Headless Chromium at WIDTH × HEIGHT (Debian's chromium and chromedriver)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = "/usr/bin/chromium"
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--hide-scrollbars"):
        options.add_argument(arg)
    options.add_argument(f"--window-size={WIDTH},{HEIGHT}")
    driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)
    driver.set_window_size(WIDTH, HEIGHT)
    return driver


#: each table's overflow beyond the content column (px) where no box inside the column scrolls it, and its first
#: header cells, on the loaded page
_WIDE_TABLES_JS = """
const column = document.querySelector('div[itemprop="articleBody"]') || document.querySelector('.rst-content');
const right = column.getBoundingClientRect().left + column.clientWidth;
const scroller = t => {
  for (let e = t.parentElement; e && e !== column; e = e.parentElement) {
    if (['auto', 'scroll'].includes(getComputedStyle(e).overflowX)) return e;
  }
  return null;
};
return Array.from(column.querySelectorAll('table')).map(t => {
  const head = Array.from(t.querySelectorAll('th, td')).slice(0, 3).map(c => c.textContent.trim().slice(0, 20));
  const box = scroller(t);
  const r = (box || t).getBoundingClientRect();
  const width = box ? r.right : Math.max(r.left + t.scrollWidth, r.right);
  return [width - right, head.join(' | ')];
}).filter(x => x[0] > 1);
"""

#: every word or number of a table cell whose glyphs lie on more than one line, with the table's first cells
_BROKEN_TOKENS_JS = """
const column = document.querySelector('div[itemprop="articleBody"]') || document.querySelector('.rst-content');
const found = [];
for (const t of column.querySelectorAll('table')) {
  const head = Array.from(t.querySelectorAll('th, td')).slice(0, 3).map(c => c.textContent.trim().slice(0, 20));
  for (const cell of t.querySelectorAll('th, td')) {
    const walker = document.createTreeWalker(cell, NodeFilter.SHOW_TEXT);
    for (let node = walker.nextNode(); node; node = walker.nextNode()) {
      for (const m of node.textContent.matchAll(/\\S+/g)) {
        const range = document.createRange();
        range.setStart(node, m.index);
        range.setEnd(node, m.index + m[0].length);
        const tops = new Set(Array.from(range.getClientRects()).filter(r => r.width > 0).map(r => Math.round(r.top)));
        if (tops.size > 1) found.push([m[0], head.join(' | ')]);
      }
    }
  }
}
return found;
"""


def wait_for_math(driver) -> None:
    """Until MathJax has typeset the page (where it loads): rendered equations are wider than their TeX source."""
    driver.set_script_timeout(30)
    driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        "if (window.MathJax && MathJax.startup && MathJax.startup.promise) { MathJax.startup.promise.then(() => done()); }"
        "else { done(); }"
    )


def _on_every_page(html_dir: str, script: str, driver=None) -> list[tuple[str, list]]:
    """``(page, what script returns there)`` for every page, each loaded at WIDTH px with its equations typeset."""
    own = driver is None
    driver = driver or browser()
    try:
        found = []
        for page in pages(html_dir):
            driver.get("file://" + os.path.abspath(os.path.join(html_dir, page)))
            wait_for_math(driver)
            found.append((page, driver.execute_script(script)))
        return found
    finally:
        if own:
            driver.quit()


def wide_tables(html_dir: str, driver=None) -> list[str]:
    """``page: overflow px (first cells)`` of every table cut at the content column at WIDTH px (wider than the
    column, and not in a box of the column that scrolls sideways)."""
    return [
        f"{page}: {px:.0f} px ({head})" for page, tables in _on_every_page(html_dir, _WIDE_TABLES_JS, driver)
        for px, head in tables
    ]  # fmt: skip


def broken_tokens(html_dir: str, driver=None) -> list[str]:
    """``page: 'token' (first cells)`` of every word or number broken across lines in a table cell at WIDTH px."""
    return [
        f"{page}: {token!r} broken across lines ({head})"
        for page, tokens in _on_every_page(html_dir, _BROKEN_TOKENS_JS, driver)
        for token, head in tokens
    ]


def answer_on_first_screen(html_dir: str, driver=None) -> bool:
    """Whether the Results page's answer box (``.admonition.answer``) starts within the first HEIGHT px."""
    own = driver is None
    driver = driver or browser()
    try:
        driver.get("file://" + os.path.abspath(os.path.join(html_dir, "results.html")))
        top = driver.execute_script(
            "const a = document.querySelector('.admonition.answer'); return a ? a.getBoundingClientRect().top : null;"
        )
        return top is not None and 0 <= top < driver.execute_script("return window.innerHeight;")
    finally:
        if own:
            driver.quit()


def screenshots(
    html_dir: str,
    out: str,
    names: tuple[str, ...] = (
        "results",
        "results#summary",
        "results_online#table-2-on-awr-s-recipe-with-awr-beside-each-cell-and-the-controls",
        "guide/quickstart",
    ),
) -> list[str]:
    """PNGs at WIDTH × HEIGHT in ``out``: each page's first screen, or for ``page#id`` the screen from that section."""
    os.makedirs(out, exist_ok=True)
    driver = browser()
    written = []
    try:
        for name in names:
            page, _, anchor = name.partition("#")
            driver.get("file://" + os.path.abspath(os.path.join(html_dir, page + ".html")))
            wait_for_math(driver)
            if anchor:
                driver.execute_script(f"document.getElementById({anchor!r}).scrollIntoView();")
            stem = page.replace("/", "_") + (f"_{anchor[:24].rstrip('-')}" if anchor else "")
            path = os.path.join(out, stem + f"_{WIDTH}px.png")
            driver.save_screenshot(path)
            written.append(path)
    finally:
        driver.quit()
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("html_dir", help="the built docs (sphinx -b html docs DIR)")
    parser.add_argument("--screenshots", default=None, help="write the first screens' PNGs here")
    args = parser.parse_args()
    problems = untitled_pages(args.html_dir) + broken_local_anchors(args.html_dir)
    problems += wide_tables(args.html_dir) + broken_tokens(args.html_dir)
    if not answer_on_first_screen(args.html_dir):
        problems.append("results.html: the answer box is not on the first screen")
    print("\n".join(problems) or "the built docs pass")
    if args.screenshots:
        print("\n".join(screenshots(args.html_dir, args.screenshots)))
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
