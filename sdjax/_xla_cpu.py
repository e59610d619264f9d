"""A workaround for an XLA:CPU miscompilation, applied when ``sdjax`` is imported.

XLA:CPU's YNNPACK reduce fusions (jaxlib 0.10.2; the option that controls them exists from
jaxlib 0.9) compute wrong derivatives in programs whose cotangent is batched:
``jax.jit(jax.jacrev(f))`` of an ``f`` with two outputs that samples an image bilinearly
(``sdjax.sampling.bilinear``, as every warp-based loss does) returned zeros for the second
output's row at 64x208 (10,000 pixels and more; 64x128 was right), while the same
``jax.jacrev`` run eagerly and ``jax.grad`` of each output were right, and so were the
programs with the YNN reduce fusions off. ``tests/test_xla_cpu.py`` holds the case. Training (one ``jax.grad`` of a scalar) was not affected as
measured: the objective's depth gradient with and without the fusions differed by 0.3 %,
on the few pixels where the auto-mask's comparison ties (the same as float32 against
float64 rounding does).

So on import, before JAX has started its CPU backend, ``sdjax`` adds
``--xla_cpu_experimental_ynn_fusion_type=-reduce`` (only that fusion type off) to
``XLA_FLAGS`` where jaxlib knows the option (>= 0.9) and ``XLA_FLAGS`` does not already
set it. ``SDJAX_YNN_REDUCE=1`` leaves XLA's default. Where the backend has already started
(JAX used before ``sdjax`` was imported) the flag cannot take effect: a warning says so.
XLA reads the flag for every backend (the option is CPU-only), so GPU runs are unchanged.
"""

from __future__ import annotations

import os
import warnings

__all__ = ["FLAG", "apply", "flags_with_workaround", "status"]

#: What is added to ``XLA_FLAGS``.
FLAG = "--xla_cpu_experimental_ynn_fusion_type=-reduce"
_OPTION = "xla_cpu_experimental_ynn_fusion_type"
_OPT_OUT = "SDJAX_YNN_REDUCE"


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
    effect; returns whether the environment now asks for it."""
    import jax
    import jaxlib

    if os.environ.get(_OPT_OUT) == "1":
        return False
    old = os.environ.get("XLA_FLAGS", "")
    new = flags_with_workaround(old, jaxlib.__version__)
    if new == old:
        return FLAG in old
    from jax._src import xla_bridge

    if xla_bridge.backends_are_initialized() and jax.default_backend() == "cpu":
        warnings.warn(f"sdjax: JAX's CPU backend started before sdjax was imported, so {FLAG} (a workaround for "
                      "wrong jit(jacrev) derivatives, sdjax._xla_cpu) is not in effect; import sdjax first or set it "
                      f"in XLA_FLAGS ({_OPT_OUT}=1 silences this)", RuntimeWarning, stacklevel=3)
        return False
    os.environ["XLA_FLAGS"] = new
    return True


def status() -> str:
    """One line for a run's header: whether this process's XLA flags turn the fusions off."""
    if FLAG in os.environ.get("XLA_FLAGS", ""):
        return "YNN reduce fusions: off (sdjax._xla_cpu)"
    why = f"{_OPT_OUT}=1" if os.environ.get(_OPT_OUT) == "1" else "XLA_FLAGS as given"
    return f"YNN reduce fusions: XLA's default ({why}; see sdjax._xla_cpu)"
