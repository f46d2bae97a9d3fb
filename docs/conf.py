"""Sphinx configuration of the flowstruct documentation.

Build: ``.venv/bin/pip install -e ".[docs]"`` then
``.venv/bin/sphinx-build -W --keep-going -b html docs docs/_build/html`` (what CI runs).
The notebooks are rendered with the outputs the test suite's run left in them, or executed
here when they have none (below, "notebooks"; docs/developer.md, "Documentation").
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS / "_ext"))  # the scene-reference generator
sys.path.insert(0, str(DOCS.parent))    # the packages, when not installed

project = "flowstruct"
author = "the flowstruct developers"
copyright = "2026, the flowstruct developers"
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    release = _version("flowstruct")
except PackageNotFoundError:  # a source tree that is not installed
    release = "0.1.0"
version = release

extensions = [
    "myst_nb",                      # Markdown (MyST) pages and executed notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "scene_reference",              # docs/_ext/scene_reference.py: the scene key reference
    "notebook_figures",             # docs/_ext/notebook_figures.py: the notebooks' figures
]

# Pages are Markdown; the notebooks are symlinked in from notebooks/ (docs/notebooks).
# .rst first: autosummary writes its generated stubs with the first suffix, and they are
# reStructuredText.
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "notebooks/README.md",
                    "notebooks/out_*", "notebooks/.ipynb_checkpoints", "**.executed.ipynb"]
myst_enable_extensions = ["dollarmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

# -- notebooks
# They are executed once per CI run, by the test suite: .ci/run runs pytest --nbmake with
# --overwrite in its throwaway clone, so the notebooks there hold their executed outputs,
# at the small default size, and this build renders them as they are (executing them a
# second time would add minutes to CI: docs/developer.md, "Documentation"). A notebook
# without any output (a fresh checkout) is executed here instead, unless
# FLOWSTRUCT_DOCS_EXECUTE=0 (render without outputs: a quick look) or =1 (always execute).
NOTEBOOKS = sorted((DOCS.parent / "notebooks").glob("*.ipynb"))


def _has_outputs(path: Path) -> bool:
    import json

    cells = json.loads(path.read_text()).get("cells", [])
    return any(cell.get("outputs") for cell in cells if cell.get("cell_type") == "code")


_execute = os.environ.get("FLOWSTRUCT_DOCS_EXECUTE", "")
if _execute == "0":
    nb_execution_mode = "off"
elif _execute == "1" or not all(_has_outputs(p) for p in NOTEBOOKS):
    nb_execution_mode = "force"
else:
    nb_execution_mode = "off"
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

# -- API reference
autosummary_generate = True
autosummary_imported_members = True
autodoc_default_options = {"members": False}
autodoc_typehints = "none"          # the numpydoc sections say the types
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# The docstrings are numpydoc in spirit; strict validation (every section present) would
# reject many short, correct ones, so no check is enforced here (docs/developer.md).
numpydoc_validation_checks = set()
numpydoc_xref_param_type = False

intersphinx_mapping = {}  # CI has no network: no cross-project inventories

# -- HTML
html_theme = "pydata_sphinx_theme"
html_title = "flowstruct"
html_theme_options = {
    "navigation_depth": 3,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
}
html_static_path = ["_static"]
html_css_files = ["flowstruct.css"]
# Only the API reference has sub-pages to navigate; elsewhere the left column is empty.
html_sidebars = {"[!a]**": []}   # every page but api/**
