"""Sphinx configuration of the qrbench documentation (``make docs``).

Pages are Markdown (MyST); the API reference is read from the installed package's
docstrings (autodoc), the command-line reference from the CLI's own parser
(sphinx-argparse). The build treats every warning as an error: a broken link between
pages, a missing file or a docstring autodoc cannot parse fails ``make docs``.
"""

import qrbench

project = "qrbench"
author = "the qrbench maintainers"
copyright = f"2026, {author}"
release = version = qrbench.__version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinxarg.ext"]
source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

myst_heading_anchors = 3  # links to a page's sections by their titles, as GitHub makes them
myst_enable_extensions = ["dollarmath"]

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}

html_theme = "furo"
html_title = "qrbench"
html_static_path = ["_static"]
html_css_files = ["tables.css"]


def _plain_text(app, what, name, obj, options, lines):
    """The docstrings are plain text with ``code`` spans, not reStructuredText: one with
    indented lines (a list, a formula, the steps of a contract) is shown as written,
    preformatted; in the others a '|' (as in |v(L)|) is a character, not a substitution."""
    if any(line.startswith(" ") for line in lines):
        lines[:] = ["::", "", *("    " + line for line in lines)]
    else:
        lines[:] = [line.replace("|", "\\|") for line in lines]


def setup(app):
    app.connect("autodoc-process-docstring", _plain_text)
