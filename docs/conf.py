"""Sphinx configuration of the nsb_gym docs (``make docs``: warnings are errors)."""

from __future__ import annotations

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, ".."))
sys.path.insert(0, HERE)

import nsb_gym  # noqa: E402

import _generate  # noqa: E402

project = "nsb_gym"
author = "the nsb_gym developers"
copyright = "2026, the nsb_gym developers (MIT licence)"
release = version = nsb_gym.__version__
extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode",
              "sphinx.ext.mathjax"]
source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
myst_enable_extensions = ["colon_fence", "dollarmath", "html_image"]
myst_heading_anchors = 3
html_theme = "furo"
html_title = f"nsb_gym {release}"
html_static_path = ["_static"]
html_css_files = ["custom.css"]
exclude_patterns = ["_build", "baselines_table.md"]  # included by baselines.md
autodoc_member_order = "bysource"
autodoc_typehints = "description"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
nitpicky = False
suppress_warnings = ["myst.header"]

_generate.main()  # the mission pages, their pictures and the variants tables


def _norms(app, what, name, obj, options, lines):
    """Docstrings write norms as |x| (plain text), which reStructuredText reads as substitution
    references: escape the bars outside inline literals."""
    import re

    bar = re.compile(r"(?<![\\|])\|(?=[^\s|])([^|\n]*?[^\s\\|])\|(?!\|)")
    # the whole docstring at once: an inline literal may span two lines (the escort's reward)
    parts = re.split(r"(``.*?``|`[^`]*`)", "\n".join(lines), flags=re.S)
    text = "".join(p if p.startswith("`") else bar.sub(r"\\|\1\\|", p) for p in parts)
    lines[:] = text.split("\n")


def setup(app):
    app.connect("autodoc-process-docstring", _norms)
