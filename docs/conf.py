"""Sphinx configuration of sdjax's documentation site (``sphinx-build -W docs docs/_build``)."""

import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

project = "sdjax"
author = "the sdjax authors"
extensions = ["myst_nb", "sphinx.ext.autodoc", "sphinx.ext.napoleon"]
# The notebooks are rendered from their committed outputs, never executed here (the test
# suite executes them); they are copied in from notebooks/ so that there is one copy.
nb_execution_mode = "off"
NOTEBOOKS = ("explore_losses.ipynb", "train_and_inspect.ipynb")
(Path(__file__).parent / "notebooks").mkdir(exist_ok=True)
for name in NOTEBOOKS:
    shutil.copyfile(ROOT / "notebooks" / name, Path(__file__).parent / "notebooks" / name)
exclude_patterns = ["_build", "real_clips/*.md", "results/*.md", "results/*/*.md"]  # tables the README and pages include
myst_heading_anchors = 3
html_theme = "sphinx_book_theme"
html_title = "sdjax"
autodoc_default_options = {"members": True, "undoc-members": False}
autodoc_member_order = "bysource"
autodoc_typehints = "description"  # the signatures' type hints, beside each parameter
napoleon_use_ivar = True  # "Attributes:" sections as fields, not a second copy of each dataclass field
