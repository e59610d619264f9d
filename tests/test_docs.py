"""The documentation site's API reference covers the public surface: every module it
documents has an automodule entry in docs/api.md, and every name in their ``__all__``
has a docstring (autodoc leaves an undocumented one out without a word). ``.ci/run``
builds the site with warnings as errors."""

import importlib
import re
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
#: The public modules of the API reference.
MODULES = ("sdjax.geometry", "sdjax.sampling", "sdjax.losses", "sdjax.models", "sdjax.models.export",
           "sdjax.evaluation", "sdjax.train", "sdjax.data.pipeline", "sdjax.data.pointcloud", "sdjax.data.trajectory")


def test_the_api_page_documents_every_public_module():
    documented = re.findall(r"\.\. automodule:: ([\w.]+)", (DOCS / "api.md").read_text())
    assert sorted(documented) == sorted(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_every_public_name_has_a_docstring(name):
    module = importlib.import_module(name)
    public = getattr(module, "__all__", None)
    assert public, f"{name} has no __all__"
    undocumented = [n for n in public if callable(getattr(module, n)) and not (getattr(module, n).__doc__ or "").strip()]
    assert not undocumented, f"{name}: no docstring for {undocumented}"


#: The site's pages (docs/<name>.md), each in index.md's table of contents.
PAGES = ("getting_started", "cli", "kitti", "evaluation", "training", "reliability", "geometry", "losses", "world",
         "models", "results", "real_clips", "paper", "architecture", "performance", "measurements",
         "bench_layers_onednn", "testing", "api")


def test_every_page_exists_and_is_in_the_table_of_contents():
    index = (DOCS / "index.md").read_text()
    listed = re.findall(r"^(\w[\w/]*)$", index, flags=re.M)
    assert [p for p in PAGES if not (DOCS / f"{p}.md").is_file()] == []
    assert sorted(p for p in listed if not p.startswith("notebooks/")) == sorted(PAGES)
    assert sorted(p.stem for p in DOCS.glob("*.md") if p.stem != "index") == sorted(PAGES)


def test_getting_started_shows_the_readmes_tested_example():
    """The README's Python example runs in ``tests/test_readme.py``; this page shows the same."""
    readme = (DOCS.parent / "README.md").read_text()
    (example,) = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert re.findall(r"```python\n(.*?)```", (DOCS / "getting_started.md").read_text(), flags=re.S) == [example]
