"""Compiling sdjax's optional C++ XLA FFI handlers on first use.

Two extensions are built this way: oneDNN's convolutions (``sdjax.models.onednn``) and the
smoothed label distance of ``L_ss`` (``sdjax.losses.native``). Each is one ``.cc`` file
beside its module, compiled with the C++ compiler (``$CXX``, else ``g++`` or ``c++``)
against jaxlib's FFI headers (``jax.ffi.include_dir()``) into ``$SDJAX_CACHE_DIR``
(default ``~/.cache/sdjax``), under a name that hashes the source, the command and the
versions that matter, so an upgrade rebuilds. Compiling at install time instead would put
jaxlib into every install's build environment; this way an install without a compiler is
unchanged (the pure-XLA paths run).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import jax

__all__ = ["cache_dir", "compile_shared", "compiler", "load"]

#: Flags of every build: optimised, position-independent, quiet (jaxlib's headers warn).
FLAGS = ("-O2", "-std=c++17", "-shared", "-fPIC", "-w")


def cache_dir() -> Path:
    """Where built extensions live: ``$SDJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/sdjax``."""
    env = os.environ.get("SDJAX_CACHE_DIR")
    return Path(env) if env else Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "sdjax"


def compiler() -> str | None:
    """The C++ compiler: ``$CXX``, else ``g++`` or ``c++`` on the path; None if none."""
    return os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")


def compile_shared(source: Path, *, name: str, args: Sequence[str] = (), link: Sequence[str] = (),
                   tag: Sequence[bytes] = (), error: type[Exception] = ValueError, hint: str = "",
                   force: bool = False) -> Path:
    """Compiles ``source`` into a shared library in the cache (once) and returns its path.

    Args:
      source: the ``.cc`` file.
      name: the library's file-name prefix (``<name>_<hash>.so``).
      args: compiler arguments before the source (include folders, defines); jaxlib's FFI
        include folder is always added.
      link: arguments after the source (libraries, rpath).
      tag: further bytes the cache name depends on (a library's version header).
      error: the exception raised, with the compiler's output, when the build fails.
      hint: what to install, added to the message when there is no compiler.
      force: rebuild even if the library is cached.
    """
    cxx = compiler()
    if cxx is None:
        raise error(f"no C++ compiler (set CXX, or install g++) to build {source.name}" + (f"; {hint}" if hint else ""))
    cmd_head = [cxx, *FLAGS, f"-I{jax.ffi.include_dir()}", *args]
    digest = hashlib.sha256(b"\0".join([source.read_bytes(), " ".join([*cmd_head, *link]).encode(), *tag,
                                        jax.lib.__version__.encode()])).hexdigest()[:16]
    out = cache_dir() / f"{name}_{digest}.so"
    if out.exists() and not force:
        return out
    # Several processes may build at once (multi-process training): each writes its own
    # file and renames it into place.
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=out.parent, suffix=".so.tmp")
    except OSError as e:
        raise error(f"cannot write the build folder {out.parent} ({e}); set SDJAX_CACHE_DIR") from e
    os.close(fd)
    cmd = [*cmd_head, str(source), *link, "-o", tmp]
    try:
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.TimeoutExpired) as e:
            raise error(f"building {source.name} failed ({' '.join(cmd)}): {e}") from e
        if done.returncode != 0:
            tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-15:])
            raise error(f"building {source.name} failed ({' '.join(cmd)}):\n{tail}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def load(build: Callable[[], Path], targets: Iterable[str], *, error: type[Exception]) -> ctypes.CDLL | Exception:
    """Builds (``build()``) and loads a library and registers its FFI handlers on the CPU
    (each target is the name of its exported symbol); returns the library, or the
    ``error`` that says why it could not be had (returned, not raised, so that a cache of
    this result keeps a failure too and the compiler does not rerun)."""
    try:
        path = build()
        try:
            so = ctypes.CDLL(str(path))
        except OSError as e:
            raise error(f"loading {path} failed: {e}") from e
    except error as e:
        return e
    for name in targets:
        jax.ffi.register_ffi_target(name, jax.ffi.pycapsule(getattr(so, name)), platform="cpu")
    return so
