"""Sphinx configuration of the tsim manual (MyST Markdown, furo theme; builds offline).

Build it with: sphinx-build -W -b html docs docs/_build/html
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "_ext"))

from tsim import __version__  # noqa: E402

project = "tsim"
author = "the tsim authors"
release = __version__
version = __version__

extensions = ["myst_parser", "tsim_docs"]
source_suffix = {".md": "markdown"}
root_doc = "index"
# _generated/ is written by tsim_docs when a build starts and included by the pages that need it;
# figures/ holds the benchmarks' --markdown files, included by the pages that report them
exclude_patterns = ["_build", "_generated", "figures", "_ext"]

myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 4  # `page.md#a-heading` links, GitHub's slugs

html_theme = "furo"
html_title = f"tsim {__version__}"
html_static_path = []
# no intersphinx: the build must work offline
