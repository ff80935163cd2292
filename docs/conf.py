"""Sphinx configuration of the sb3-frpo docs (MyST Markdown, as SB3 and sb3-contrib)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))

with open(os.path.join(os.path.dirname(__file__), "..", "sb3_frpo", "version.txt")) as f:
    release = f.read().strip()

project = "sb3-frpo"
author = "sb3-frpo developers"
copyright = "2026, sb3-frpo developers"
version = release

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.viewcode",
    "sphinx.ext.mathjax",
    # MathJax bundled with the built docs (_static/mathjax/), so the equations render without a network
    "sphinx-mathjax-offline",
]
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
# docs/results/**.md are fragments the pages include ({include}); built on their own they were 17 untitled pages
exclude_patterns = ["_build", "results/**", "screenshots/**"]
autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_mock_imports = []
html_theme = "sphinx_rtd_theme"
html_static_path = ["_static"]
html_css_files = ["custom.css"]  # table cells wrap inside the page width, between words
html_js_files = ["custom.js"]  # and never inside one
nitpicky = False
suppress_warnings = ["myst.header"]


def hide_private_parameters(app, what, name, obj, options, signature, return_annotation):
    """SB3's ``_init_setup_model`` is an internal switch of ``load``: not part of the signature a user reads."""
    if signature and "_init_setup_model" in signature:
        parts = [p for p in signature.strip("()").split(", ") if not p.startswith("_init_setup_model")]
        signature = "(" + ", ".join(parts) + ")"
    return signature, return_annotation


def setup(app):
    app.connect("autodoc-process-signature", hide_private_parameters)
