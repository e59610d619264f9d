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
