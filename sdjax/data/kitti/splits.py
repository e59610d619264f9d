"""Split files in monodepth2's line format, and the snippet index built from them.

A line is ``<folder> <frame> [<side>]``: for KITTI raw ``2011_09_26/2011_09_26_drive_0002_sync
69 l``, for the odometry benchmark ``9 0 l`` (sequence, frame); side ``l`` is camera 2, ``r``
camera 3 (``l`` when absent, as in monodepth2). The splits of the paper and its peers ship
with the package (``available_splits()``; their README credits KITTI, CC BY-NC-SA 3.0).
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path
from typing import Callable, Iterable

from sdjax.data.errors import DataError, read_text


@dataclasses.dataclass(frozen=True)
class SplitLine:
    """One line of a split file."""

    folder: str  # "2011_09_26/2011_09_26_drive_0002_sync" (raw) or "9" (odometry)
    frame: int
    side: str  # "l" or "r"
    source: str = ""  # the split file, for error messages
    line: int = 0  # its 1-based line number

    @property
    def where(self) -> str:
        return f"{self.source}:{self.line}"


def _package_dir() -> Path:
    return Path(str(resources.files("sdjax.data.kitti") / "splits"))


def _parts(folder: Path) -> dict[str, Path]:
    """``{part: file}`` of a split folder: ``train_files.txt`` is ``train``,
    ``test_files_09.txt`` is ``test_09``."""
    out = {}
    for p in folder.glob("*_files*.txt"):
        head, _, tail = p.stem.partition("_files")
        out[head + tail] = p
    return out


def available_splits() -> dict[str, list[str]]:
    """``{split name: [parts]}`` of the split files in the package, e.g.
    ``{"eigen": ["test"], "eigen_zhou": ["train", "val"], "odom": ["test_09", ...]}``."""
    root = _package_dir()
    return {d.name: sorted(_parts(d)) for d in sorted(root.iterdir()) if d.is_dir()}


def split_path(name_or_file, part: str = "train") -> Path:
    """Resolves a split: a file, a folder holding ``<part>_files.txt``, or the name of a
    split in the package (``eigen``, ``eigen_zhou``, ``odom``, ...)."""
    path = Path(name_or_file)
    if path.is_file():
        return path
    if path.is_dir():
        parts = _parts(path)
        if part not in parts:
            raise DataError(path, f"split folder has no {part} part (files: {', '.join(sorted(parts)) or 'none'})")
        return parts[part]
    splits = available_splits()
    name = str(name_or_file)
    if name in splits:
        if part not in splits[name]:
            raise ValueError(f"split {name!r} has no part {part!r}; it has {', '.join(splits[name])}")
        return _parts(_package_dir() / name)[part]
    known = ", ".join(f"{k} ({'/'.join(v)})" for k, v in splits.items())
    raise ValueError(f"split {name_or_file!r}: not a file, a folder, or a split of the package ({known})")


def parse_split_line(text: str, *, source: str = "", line: int = 0) -> SplitLine:
    parts = text.split()
    if len(parts) not in (2, 3):
        raise DataError(source, f"expected '<folder> <frame> [l|r]', got {text.strip()[:80]!r}", line=line)
    try:
        frame = int(parts[1])
    except ValueError:
        raise DataError(source, f"frame must be an integer, got {parts[1]!r} in {text.strip()[:80]!r}",
                        line=line) from None
    side = parts[2] if len(parts) == 3 else "l"
    if side not in ("l", "r") or frame < 0:
        raise DataError(source, f"expected side 'l' or 'r' and a frame >= 0, got {text.strip()[:80]!r}", line=line)
    return SplitLine(parts[0], frame, side, source, line)


def read_split(name_or_file, part: str = "train") -> list[SplitLine]:
    """The lines of a split (see ``split_path``), blank lines skipped; a malformed line is a
    ``DataError`` naming the file and line."""
    path = split_path(name_or_file, part)
    lines = []
    for i, text in enumerate(read_text(path, "split file").splitlines(), start=1):
        if text.strip():
            lines.append(parse_split_line(text, source=str(path), line=i))
    if not lines:
        raise DataError(path, "split file has no lines")
    return lines


def read_static_frames(path=None) -> set[tuple[str, int]]:
    """SfMLearner's static frames (the car stands still) as ``{(folder, frame)}``.

    Lines are ``<date> <drive> <frame>``; ``folder`` is ``<date>/<drive>`` as in the
    split files. The default is the list shipped with the package.
    """
    path = Path(path) if path is not None else _package_dir() / "static_frames.txt"
    out = set()
    for i, text in enumerate(path.read_text().splitlines(), start=1):
        parts = text.split()
        if not parts:
            continue
        if len(parts) != 3 or not parts[2].isdigit():
            raise DataError(path, f"expected '<date> <drive> <frame>', got {text.strip()[:80]!r}", line=i)
        out.add((f"{parts[0]}/{parts[1]}", int(parts[2])))
    return out


def snippet_index(lines: Iterable[SplitLine], frames_of: Callable[[str, str], set[int]], *,
                  offsets: tuple[int, ...] = (-1, 1), exclude: set[tuple[str, int]] = frozenset()
                  ) -> tuple[list[SplitLine], list[SplitLine]]:
    """Keeps the lines whose neighbours ``frame + offsets`` exist on disk.

    ``frames_of(folder, side)`` returns the frame numbers present. Lines in ``exclude``
    (e.g. ``read_static_frames()``) are dropped too. Returns ``(kept, dropped)``. A line
    whose own frame is missing is kept: loading it raises an error naming the file, so a
    missing image is never silently skipped.
    """
    kept, dropped = [], []
    for line in lines:
        have = frames_of(line.folder, line.side)
        ok = all(line.frame + o in have for o in offsets) and (line.folder, line.frame) not in exclude
        (kept if ok or line.frame not in have else dropped).append(line)
    return kept, dropped
