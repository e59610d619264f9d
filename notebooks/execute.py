"""Runs every notebook here top to bottom at its full setting and saves it with its outputs
(what the repository and the documentation site show).

    .venv/bin/python notebooks/execute.py [NAME.ipynb ...]

The test suite runs them too, at the tiny ``SDJAX_FAST=1`` setting, without saving.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    paths = [HERE / a for a in argv] or sorted(HERE.glob("*.ipynb"))
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        print(f"execute.py: no such notebook: {', '.join(missing)}", file=sys.stderr)
        return 2
    env_fast = os.environ.pop("SDJAX_FAST", None)  # the full setting, whatever the shell has
    os.environ.pop("MPLBACKEND", None)  # the kernel's inline backend: figures as image outputs
    try:
        for path in paths:
            t0 = time.perf_counter()
            nb = nbformat.read(path, as_version=4)
            for cell in nb.cells:
                cell.metadata.pop("execution", None)  # no timestamps in the repository
            NotebookClient(nb, timeout=1800, kernel_name="python3", record_timing=False,
                           resources={"metadata": {"path": str(path.parent)}}).execute()
            nbformat.write(nb, path)
            print(f"execute.py: {path.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    finally:
        if env_fast is not None:
            os.environ["SDJAX_FAST"] = env_fast
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
