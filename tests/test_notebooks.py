"""Every notebook under notebooks/ runs top to bottom (with the tiny SDJAX_FAST setting)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ holds no notebook"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_executes(path, monkeypatch):
    monkeypatch.setenv("SDJAX_FAST", "1")
    # The kernel's own inline backend (not Agg): figures come out as image outputs, as a reader sees them.
    monkeypatch.delenv("MPLBACKEND", raising=False)
    nb = nbformat.read(path, as_version=4)
    # A failing cell raises CellExecutionError, naming the cell and the traceback.
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count is not None for c in code)  # every cell ran, none was skipped
    # What a reader looks at came out: each cell that shows a figure has an image, each
    # cell that prints has text.
    for i, cell in enumerate(code):
        kinds = {k for o in cell.outputs for k in o.get("data", {})} | {o.get("name") for o in cell.outputs}
        if "plt.show()" in cell.source or "imshow(" in cell.source:
            assert "image/png" in kinds, f"{path.name} code cell {i} draws a figure but shows none"
        if "print(" in cell.source:
            assert "stdout" in kinds, f"{path.name} code cell {i} prints but nothing came out"
