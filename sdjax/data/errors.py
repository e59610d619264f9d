"""The one error type of bad data on disk."""

from __future__ import annotations

import os
from pathlib import Path


class DataError(ValueError):
    """A file on disk is missing or not what KITTI's layout says it should be.

    The message names the file (and line, where there is one), what was found and what was
    expected. A ``ValueError``, so the CLI reports it as a usage error.
    """

    def __init__(self, path, problem: str, *, line: int | None = None):
        self.path = str(path)
        self.line = line
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {problem}")


def missing(path, what: str) -> DataError:
    """The error for a ``what`` (e.g. "pose file") that is not a file at ``path``, saying
    why: a folder there, a symbolic link to nothing, or nothing at all."""
    p = Path(path)
    if p.is_dir():
        return DataError(p, f"is a folder; expected a {what}")
    if p.is_symlink() and not p.exists():
        return DataError(p, f"is a symbolic link to {os.readlink(p)}, which does not exist (expected a {what})")
    return DataError(p, f"{what} not found")


def read_text(path, what: str) -> str:
    """The UTF-8 text of the ``what`` at ``path``; a ``DataError`` naming the file when it is
    not a file (``missing``) or not text (the first byte that is not UTF-8)."""
    p = Path(path)
    if not p.is_file():
        raise missing(p, what)
    try:
        return p.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise DataError(p, f"not a text {what}: byte {e.start} (0x{e.object[e.start]:02x}) is not UTF-8") from None
