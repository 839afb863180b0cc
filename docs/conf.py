"""Sphinx configuration of the sb3_gasil documentation (``make docs``; the tests build it with ``-W``)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))  # the checkout's sb3_gasil, not an installed copy
os.environ.setdefault("OMP_NUM_THREADS", "1")

from sb3_gasil.version import __version__  # noqa: E402

project = "sb3_gasil"
author = "sb3_gasil contributors"
copyright = "sb3_gasil contributors"
version = release = __version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",  # Google / NumPy sections, where a docstring has them; SB3's :param: style is native
    "sphinx.ext.viewcode",
    "myst_parser",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3  # [text](page.md#a-section) links

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": True}
autoclass_content = "class"  # the class docstring holds the :param: list, as in SB3
napoleon_google_docstring = True
napoleon_numpy_docstring = False

html_theme = "sphinx_rtd_theme"
html_title = f"sb3_gasil {version}"
html_theme_options = {"navigation_depth": 3}
autodoc_inherit_docstrings = False  # the gymnasium / SB3 text of overridden methods is not this project's
