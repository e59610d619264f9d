"""A workaround for an XLA:CPU miscompilation, applied on ``import sdjax`` where asked for.

XLA:CPU's YNNPACK reduce fusions (jaxlib 0.10.2; the option that controls them exists from
jaxlib 0.9) compute wrong derivatives in programs whose cotangent is batched:
``jax.jit(jax.jacrev(f))`` of an ``f`` with two outputs that samples an image bilinearly
(``sdjax.sampling.bilinear``, as every warp-based loss does) returned zeros for the second
output's row at 64x208 (10,000 pixels and more; 64x128 was right), while the same
``jax.jacrev`` run eagerly and ``jax.grad`` of each output were right, and so were the
programs with the YNN reduce fusions off (``tests/test_xla_cpu.py`` holds the case).
Training (one ``jax.grad`` of a scalar) was not affected as measured: the objective's
depth gradient at 64x208 differed by 0.3 % with the fusions on and off, on the few pixels
where the auto-mask's comparison ties; XLA's optimisation level 0 against 1 moves it by
5.8 %, the same way.

With ``SDJAX_YNN_REDUCE=0`` in the environment, ``import sdjax`` adds
``--xla_cpu_experimental_ynn_fusion_type=-reduce`` (only that fusion type off) to
``XLA_FLAGS`` before JAX starts its CPU backend, where jaxlib knows the option (>= 0.9) and
``XLA_FLAGS`` does not already set it: set it to compute Jacobians (``jax.jacrev``, a
``vmap`` of a ``vjp``) under ``jit`` on the CPU. Where the backend has already
started (JAX used before ``sdjax`` was imported) the flag cannot take effect: a warning
says so. XLA reads the flag for every backend (the option is CPU-only), so GPU runs are
unchanged. It is not the default: the suite's 300-step learned run
(``tests/train/test_learning.py``), trained with it at the suite's XLA flags, did not learn
(held-out abs_rel 0.386 against the constant depth's 0.393), where it learns without it
(and with it at XLA's default flags: 0.254); a change of rounding that moves a 300-step
run is not a reason to change every run's program.
"""

from __future__ import annotations

import os
import sys
import warnings

__all__ = ["FLAG", "apply", "flags_with_workaround", "status"]

#: What is added to ``XLA_FLAGS``.
FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"
_OPTION = "xla_cpu_experimental_ynn_fusion_type"
_OPT_IN = "SDJAX_YNN_REDUCE"  # "0": the fusions off


def flags_with_workaround(flags: str, jaxlib_version: str) -> str:
    """``flags`` (an ``XLA_FLAGS`` value) with ``FLAG`` added, or unchanged where they
    already set the option or jaxlib ``jaxlib_version`` predates it (< 0.9)."""
    try:
        major, minor = (int(p) for p in jaxlib_version.split(".")[:2])
    except ValueError:
        return flags
    if (major, minor) < (0, 9) or _OPTION in flags:
        return flags
    return f"{flags} {FLAG}".strip()


def apply() -> bool:
    """Puts ``FLAG`` in ``os.environ["XLA_FLAGS"]`` where it is wanted and can still take
    effect; returns whether the environment now asks for it. Imports nothing heavy (JAX
    only where it is already imported): ``import sdjax`` stays fast, and the command line
    installs its signal handlers before JAX loads."""
    if os.environ.get(_OPT_IN) != "0":
        return False
    import importlib.metadata  # here, not at the top: ~25 ms that an import without the opt-in need not pay

    old = os.environ.get("XLA_FLAGS", "")
    try:
        version = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return FLAG in old
    new = flags_with_workaround(old, version)
    if new == old:
        return FLAG in old
    bridge = sys.modules.get("jax._src.xla_bridge")
    if bridge is not None and bridge.backends_are_initialized() and "cpu" in bridge.backends():
        warnings.warn(f"sdjax: JAX's CPU backend started before sdjax was imported, so {FLAG} (a workaround for "
                      "wrong jit(jacrev) derivatives, sdjax._xla_cpu) is not in effect; import sdjax first or set it "
                      "in XLA_FLAGS", RuntimeWarning, stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = new
    return True


def status() -> str:
    """One line for a run's header: whether this process's XLA flags turn the fusions off."""
    if FLAG in os.environ.get("XLA_FLAGS", ""):
        return "YNN reduce fusions: off (sdjax._xla_cpu)"
    return f"YNN reduce fusions: XLA's default ({_OPT_IN}=0 turns them off for jitted Jacobians: sdjax._xla_cpu)"
