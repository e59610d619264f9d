"""Transparent huge pages for XLA:CPU's big per-step buffers (glibc's ``hugetlb`` tunable).

XLA:CPU allocates each execution's temporary buffer afresh and frees it after: 1.5 GB for
the paper's train step at 128x416, batch 4. glibc's ``malloc`` serves a request that large
with its own ``mmap`` and returns it with ``munmap`` on ``free``, so every step the kernel
maps and zeroes the same 1.5 GB again in 4 kB pages: 373,000 minor page faults and about
1 s of system time per step on this project's 2-core machine, a tenth of the step's CPU.

With ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1`` (glibc >= 2.35) ``malloc`` asks for
transparent huge pages (``madvise(MADV_HUGEPAGE)``) on the memory it maps, where the
kernel's THP mode is ``madvise`` (the common default; under ``always`` it gets them anyway,
under ``never`` not at all): the same step then takes 1,400-3,250 faults
(``experiments/bench.py``'s page-fault column) and a fifth of the system time, and memory
still goes back to the system after each step.

glibc reads its tunables once, when the process starts, so the setting has to be in the
environment of a fresh process: ``sdjax``'s command line, ``experiments/bench.py`` and the
experiment scripts that train call ``reexec()`` first thing, which starts the same command
again with it when it is missing (once; ``SDJAX_HUGE_PAGES=0`` turns it off). A notebook
or another script sets it in the environment it is launched from. Keeping freed memory
in the process instead (``mallopt``: one arena, no ``mmap``, no trimming) was measured as
fast but let a repeated call's heap grow by its buffer's size every few calls
(fragmentation): not safe for a long run.
"""

from __future__ import annotations

import os
import platform
import sys
from pathlib import Path

__all__ = ["TUNABLE", "reexec", "status", "thp_mode", "with_huge_pages"]

#: The glibc tunable this module sets.
TUNABLE = "glibc.malloc.hugetlb=1"
_DONE = "SDJAX_HUGE_PAGES_REEXEC"  # set in the restarted process: never restart twice
_THP = Path("/sys/kernel/mm/transparent_hugepage/enabled")


def thp_mode() -> str | None:
    """The kernel's transparent-huge-page mode (``always``, ``madvise``, ``never``), or None."""
    try:
        text = _THP.read_text()
    except OSError:
        return None
    return next((w[1:-1] for w in text.split() if w.startswith("[") and w.endswith("]")), None)


def _glibc_version() -> tuple[int, ...] | None:
    name, version = platform.libc_ver()
    if platform.system() != "Linux" or name != "glibc":
        return None
    try:
        return tuple(int(p) for p in version.split("."))
    except ValueError:
        return None


def _tunables(env) -> list[str]:
    return [t for t in env.get("GLIBC_TUNABLES", "").split(":") if t]


def _why_not(env) -> str | None:
    """Why the tunable would do nothing or is not wanted here; None where it helps."""
    if env.get("SDJAX_HUGE_PAGES", "1") == "0":
        return "SDJAX_HUGE_PAGES=0"
    glibc = _glibc_version()
    if glibc is None:
        return f"not glibc on Linux ({platform.system()})"
    if glibc < (2, 35):
        return f"glibc {'.'.join(map(str, glibc))} < 2.35 has no hugetlb tunable"
    mode = thp_mode()
    if mode not in ("madvise", "always"):
        return f"the kernel's transparent huge pages are {mode or 'unavailable'}"
    if any(t.startswith("glibc.malloc.hugetlb=") for t in _tunables(env)) and TUNABLE not in _tunables(env):
        return "GLIBC_TUNABLES sets glibc.malloc.hugetlb otherwise"
    return None


def with_huge_pages(env=None) -> dict:
    """A copy of ``env`` (default ``os.environ``) with :data:`TUNABLE` added to
    ``GLIBC_TUNABLES``, where it helps (module docstring); else an unchanged copy."""
    env = dict(os.environ if env is None else env)
    if _why_not(env) is None and TUNABLE not in _tunables(env):
        env["GLIBC_TUNABLES"] = ":".join([*_tunables(env), TUNABLE])
    return env


def reexec() -> None:
    """Restart this very command (``sys.orig_argv``) with :data:`TUNABLE` set, unless it is
    set already, would not help, or this process is the restart. Call it before any work:
    the process is replaced (its output so far is flushed first)."""
    env = with_huge_pages()
    if env.get("GLIBC_TUNABLES") == os.environ.get("GLIBC_TUNABLES") or os.environ.get(_DONE):
        return
    env[_DONE] = "1"
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], env)


def status() -> str:
    """One line for a run's header: whether this process's big buffers get huge pages."""
    if TUNABLE in _tunables(os.environ):
        return f"host memory: huge pages ({TUNABLE}; THP {thp_mode()})"
    why = _why_not(os.environ)
    return f"host memory: 4 kB pages ({why or f'GLIBC_TUNABLES lacks {TUNABLE}; see sdjax.hostmem'})"
