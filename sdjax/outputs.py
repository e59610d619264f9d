"""The one rule every command that writes files follows: it writes only files it owns.

* A command replaces only files that sdjax wrote: each folder it writes into keeps a
  manifest (``.sdjax-outputs.json``: the names written there, by which command) and a file
  there that the manifest does not name is refused before anything is computed, unless
  ``force`` (``--force``) says to replace it.
* It never writes into one of its input folders (an image folder ``predict`` reads, the
  labelId tree ``convert-labels`` reads), and never over one of its input files, whatever
  ``force`` says.
* A path of the wrong kind (a file where a folder goes, or the other way) is refused.

``Outputs`` checks all that for the paths a command is about to write (``claim``) and
records what it wrote (``record``). A folder written by an sdjax that kept no manifest (a
training workdir with a readable ``config.json``) is adopted by its owner (``adopt``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

from sdjax.errors import ArgumentError

#: The manifest's file name, in each folder a command writes into.
MANIFEST = ".sdjax-outputs.json"
#: How many folders above its own a manifest may vouch for a file.
ANCESTORS = 2


def _listed(manifest: dict, parts: tuple) -> bool:
    return any("/".join(parts[:k]) in manifest["files"] for k in range(1, len(parts) + 1))


def _legacy_run(folder: Path) -> bool:
    """A training workdir written by an sdjax that kept no manifest: its ``config.json``
    is a run's config."""
    try:
        config = json.loads((folder / "config.json").read_text())
        return isinstance(config, dict) and {"depth", "loss", "steps"} <= set(config)
    except (OSError, ValueError, UnicodeDecodeError):
        return False


def _read_manifest(folder: Path) -> dict:
    path = folder / MANIFEST
    if not path.is_file():
        return {"files": {}}
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest.get("files"), dict):
            raise ValueError("no `files` table")
        return manifest
    except (ValueError, UnicodeDecodeError, AttributeError) as e:
        raise ArgumentError(f"{path}: not an sdjax output manifest ({e}); remove it if sdjax did not write it",
                            ) from None


class Outputs:
    """The files one command writes under ``folder``.

    Args:
      folder: the output folder (made by ``claim``).
      arg: the argument that named it (``out``, ``workdir``...), for the messages.
      command: the command's name, recorded beside each file.
      force: replace files sdjax did not write.
      inputs: the command's input paths (files or folders): never written into or over.
    """

    def __init__(self, folder, *, arg: str, command: str, force: bool = False, inputs: Iterable = ()):
        self.folder, self.arg, self.command, self.force = Path(folder), arg, command, force
        self.inputs = [Path(p).resolve() for p in inputs if p is not None]
        if self.folder.exists() and not self.folder.is_dir():
            raise ArgumentError(f"{{{arg}}}: exists and is not a folder", **{arg: self.folder})
        if self.folder.is_symlink() and not self.folder.exists():
            raise ArgumentError(f"{{{arg}}}: is a symbolic link to {os.readlink(self.folder)}, which does not "
                                "exist", **{arg: self.folder})
        here = self.folder.resolve()
        for p in self.inputs:
            if p.is_dir() and here.is_relative_to(p):
                what = "an input folder" if here == p else f"inside the input folder {p}"
            elif p.is_file() and here == p.parent:
                what = f"the folder of the input {p.name}"
            else:
                continue
            raise ArgumentError(f"{{{arg}}}: is {what} of this command; write the outputs to a folder of their "
                                "own", **{arg: self.folder})
        self.manifest = _read_manifest(self.folder) if self.folder.is_dir() else {"files": {}}
        if not (self.folder / MANIFEST).exists() and self.folder.is_dir() and _legacy_run(self.folder):
            self.adopt(p.name for p in self.folder.iterdir())

    def owned(self, name: str) -> bool:
        """Whether sdjax wrote ``name`` (a path relative to the folder) or a folder above it,
        by this folder's manifest or those of up to ``ANCESTORS`` folders above (a command
        writing ``figures/depth.png`` of a workdir that the main job owns)."""
        if _listed(self.manifest, Path(name).parts):
            return True
        here = self.folder.resolve()
        parts = Path(name).parts
        for _ in range(ANCESTORS):
            parts, here = (here.name, *parts), here.parent
            if here == here.parent:
                break
            try:
                if _listed(_read_manifest(here), parts):
                    return True
            except ArgumentError:  # someone else's folder above: not ours to judge
                return False
        return False

    def adopt(self, names: Iterable[str]) -> None:
        """Takes ``names`` as sdjax's (a folder the caller recognised as its own)."""
        for n in names:
            if (self.folder / n).exists():
                self.manifest["files"].setdefault(n, "adopted")

    def claim(self, files: Iterable[str] = (), *, folders: Iterable[str] = ()) -> None:
        """Checks, before anything is written, that the command may write ``files`` and
        ``folders`` (paths relative to the folder): each either absent or written by
        sdjax (or ``force``), of the right kind, and none an input. Makes the folder."""
        foreign, wrong = [], []
        for name, want_dir in [(f, False) for f in files] + [(f, True) for f in folders]:
            p = self.folder / name
            if p.resolve() in self.inputs:
                raise ArgumentError(f"{{{self.arg}}}: would write {name} over an input of this command",
                                    **{self.arg: self.folder})
            if not (p.exists() or p.is_symlink()):
                continue
            if p.is_dir() != want_dir:
                wrong.append(f"{p} is {'a folder' if p.is_dir() else 'a file'}, where this command writes a "
                             f"{'folder' if want_dir else 'file'}")
            elif not self.owned(name):
                foreign.append(name)
        if wrong:
            raise ArgumentError(f"{{{self.arg}}}: " + "; ".join(wrong) + "; move it, or use another folder",
                                **{self.arg: self.folder})
        if foreign and not self.force:
            shown = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
            raise ArgumentError(f"{{{self.arg}}}: holds {len(foreign)} file(s) that sdjax did not write and this "
                                f"command would replace ({shown}); move them, use another folder, or pass --force "
                                "to replace them", **{self.arg: self.folder})
        self.folder.mkdir(parents=True, exist_ok=True)

    def record(self, *names: str) -> None:
        """Adds ``names`` (relative paths, files or folders) to the folder's manifest."""
        for n in names:
            self.manifest["files"][str(n)] = self.command
        tmp = self.folder / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(self.manifest, indent=1, sort_keys=True))
        os.replace(tmp, self.folder / MANIFEST)


def claim_file(path, *, arg: str, command: str, force: bool = False, keep: Iterable = ()) -> Outputs:
    """Checks that one output file ``path`` may be written (absent, written by sdjax, or
    ``force``; never one of the input files ``keep``); returns its folder's ``Outputs``:
    call ``.record(path.name)`` once written."""
    path = Path(path)
    if path.is_dir():
        raise ArgumentError(f"{{{arg}}}: is a folder; expected a file name", **{arg: path})
    if path.resolve() in {Path(k).resolve() for k in keep if k is not None}:
        raise ArgumentError(f"{{{arg}}}: is an input of this command; write the output elsewhere", **{arg: path})
    out = Outputs(path.parent, arg=arg, command=command, force=force)
    if (path.exists() or path.is_symlink()) and not out.owned(path.name) and not force:
        raise ArgumentError(f"{{{arg}}}: exists and sdjax did not write it; choose another name, or pass --force "
                            "to replace it", **{arg: path})
    return out
