"""The one error type of bad data on disk."""

from __future__ import annotations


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
