"""Sphinx configuration of the drumctl documentation (``python -m sphinx -W -b html docs
docs/_build/html``)."""

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
# document this checkout, whatever drumctl is installed
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")

import drumctl  # noqa: E402

project = "drumctl"
author = "drumctl developers"
copyright = "drumctl developers"
release = version = drumctl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "drumctl_cli",
]

# docs/paper, docs/peer and docs/timestep hold figures and data the README links to; they are
# not pages of this site
exclude_patterns = ["_build", "paper", "peer", "timestep"]
templates_path = ["_templates"]

autosummary_generate = True
autosummary_imported_members = False
# a package's __all__ says what it offers (drumctl.dem re-exports its engine)
autosummary_ignore_module_all = False
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # numpydoc's Parameters sections say the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_title = f"drumctl {release}"
html_static_path = []
html_theme_options = {"description": "Steerable rotating drums", "fixed_sidebar": True,
                      "page_width": "1100px", "sidebar_width": "230px"}
